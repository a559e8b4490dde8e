"""The sampler of the robustness campaign: distributions, bounds, seeds, bad input."""

import math

import numpy as np
import pytest
from scipy.stats import truncnorm

from airbrake_ros.core.parameters import build
from airbrake_ros.core.plant import PlantParameters
from airbrake_ros.core.plant_distribution import (
    VARIABLES,
    DistributionError,
    PlantDistribution,
)

BASE = build(PlantParameters, {})


def population(spec: dict, n: int = 2000, seed: int = 3) -> dict[str, np.ndarray]:
    dist = PlantDistribution.from_mapping({"seed": seed, "distributions": spec})
    draws = [dist.draw_values(i) for i in range(n)]
    return {k: np.array([d[k] for d in draws]) for k in spec}


def test_uniform_fills_its_interval_evenly():
    x = population({"supply_pressure_gauge_bar": {"distribution": "uniform",
                                                  "low": 5.0, "high": 7.0}})[
        "supply_pressure_gauge_bar"]
    assert 5.0 <= x.min() < 5.01 and 6.99 < x.max() <= 7.0
    # each quarter of the interval holds a quarter of the draws (binomial sd ~ 1 %)
    counts = np.histogram(x, bins=4, range=(5.0, 7.0))[0] / x.size
    assert np.all(np.abs(counts - 0.25) < 0.04)


def test_truncated_normal_stays_in_its_bounds_with_the_truncated_moments():
    spec = {"distribution": "truncated_normal", "mean": 1.0, "std": 0.1, "low": 0.9,
            "high": 1.25}
    x = population({"chamber_spring_rate_factor": spec})["chamber_spring_rate_factor"]
    assert 0.9 <= x.min() and x.max() <= 1.25
    expected = truncnorm((0.9 - 1.0) / 0.1, (1.25 - 1.0) / 0.1, loc=1.0, scale=0.1)
    assert x.mean() == pytest.approx(expected.mean(), abs=0.005)
    assert x.std() == pytest.approx(expected.std(), rel=0.06)


def test_normal_and_fixed():
    x = population({"sensor_offset_bar": {"distribution": "normal", "mean": 0.01,
                                          "std": 0.005},
                    "relay_inlet_discharge_coefficient": {"distribution": "fixed",
                                                          "value": 0.65}})
    assert x["sensor_offset_bar"].mean() == pytest.approx(0.01, abs=5e-4)
    assert x["sensor_offset_bar"].std() == pytest.approx(0.005, rel=0.06)
    assert np.all(x["relay_inlet_discharge_coefficient"] == 0.65)


def test_the_seed_alone_decides_each_sample():
    spec = {"supply_pressure_gauge_bar": {"distribution": "uniform", "low": 5, "high": 7},
            "chamber_volume_factor": {"distribution": "uniform", "low": 0.75, "high": 1.25},
            "sensor_noise_std_bar": {"distribution": "uniform", "low": 0.0, "high": 0.01}}
    a = PlantDistribution.from_mapping({"seed": 5, "distributions": spec})
    reordered = PlantDistribution.from_mapping(
        {"seed": 5, "distributions": dict(reversed(list(spec.items())))})
    other = PlantDistribution.from_mapping({"seed": 6, "distributions": spec})
    five, three = a.samples(5, BASE), reordered.samples(3, BASE)
    assert five[:3] == three                      # independent of N and of the file's order
    assert five[3] != five[4]
    assert [s.values for s in other.samples(3, BASE)] != [s.values for s in three]
    assert len({s.noise_seed for s in five}) == 5


def test_variables_act_on_the_plant_as_named():
    spec = {"supply_pressure_gauge_bar": {"distribution": "fixed", "value": 6.5},
            "chamber_volume_factor": {"distribution": "fixed", "value": 1.2},
            "chamber_spring_rate_factor": {"distribution": "fixed", "value": 0.9},
            "relay_exhaust_area_factor": {"distribution": "fixed", "value": 1.1},
            "supply_solenoid_time_constant_s": {"distribution": "fixed", "value": 0.004},
            "sensor_noise_std_bar": {"distribution": "fixed", "value": 0.01},
            "sensor_offset_bar": {"distribution": "fixed", "value": -0.02}}
    s = PlantDistribution.from_mapping({"seed": 0, "distributions": spec}).sample(0, BASE)
    p = s.plant
    assert p.supply_pressure_gauge_pa == pytest.approx(6.5e5)
    assert p.chamber_dead_volume_m3 == pytest.approx(1.2 * BASE.chamber_dead_volume_m3)
    assert p.chamber_full_stroke_volume_m3 == pytest.approx(
        1.2 * BASE.chamber_full_stroke_volume_m3)
    # the stroke pressures stay with the volume factor; the spring factor moves them
    assert p.chamber_spring_rate_n_per_m == pytest.approx(
        BASE.chamber_spring_rate_n_per_m * 0.9 / 1.2)
    assert p.relay_exhaust_area_m2 == pytest.approx(1.1 * BASE.relay_exhaust_area_m2)
    assert p.supply_solenoid_time_constant_s == 0.004
    assert (s.sensor_noise_std_bar, s.sensor_offset_bar) == (0.01, -0.02)
    assert p.relay_inlet_area_m2 == BASE.relay_inlet_area_m2       # not configured


def test_every_variable_has_a_unique_name_and_a_nominal_value():
    names = [v.name for v in VARIABLES]
    assert len(names) == len(set(names))
    for v in VARIABLES:
        assert math.isfinite(v.nominal(BASE))


@pytest.mark.parametrize("spec, message", [
    ({"chamber_size": {"distribution": "uniform", "low": 0.8, "high": 1.2}},
     "unknown variable 'chamber_size'; known: supply_pressure_gauge_bar"),
    ({"pilot_volume_factor": {"distribution": "lognormal", "low": 0.8, "high": 1.2}},
     "distribution 'lognormal' is not one of fixed, uniform, normal, truncated_normal"),
    ({"pilot_volume_factor": {"distribution": "uniform", "low": 0.8}},
     "takes low, high; missing: high"),
    ({"pilot_volume_factor": {"distribution": "uniform", "low": 0.8, "high": 1.2,
                              "std": 1}}, "unknown: std"),
    ({"pilot_volume_factor": {"distribution": "uniform", "low": 1.2, "high": 0.8}},
     "low 1.2 must be below high 0.8"),
    ({"pilot_volume_factor": {"distribution": "uniform", "low": "0.8", "high": 1.2}},
     "low must be a finite number"),
    ({"pilot_volume_factor": {"distribution": "truncated_normal", "mean": 1, "std": 0,
                              "low": 0.8, "high": 1.2}}, "std must be > 0"),
    ({"pilot_volume_factor": {"distribution": "truncated_normal", "mean": 1, "std": 0.01,
                              "low": 2.0, "high": 3.0}}, "holds no probability"),
    ({"supply_pressure_gauge_bar": {"distribution": "normal", "mean": 5.8, "std": 0.5}},
     "outside the physical range (0.0, 20.0]"),
    ({"relay_inlet_area_factor": {"distribution": "uniform", "low": 0.0, "high": 1.1}},
     "outside the physical range (0.0, inf]"),
    ({"relay_inlet_discharge_coefficient": {"distribution": "uniform", "low": 0.6,
                                            "high": 1.2}}, "outside the physical range"),
    ({"sensor_noise_std_bar": {"distribution": "fixed", "value": -0.01}},
     "outside the physical range [0.0, 1.0]"),
    ({"pilot_volume_factor": 1.1}, "expected a mapping with 'distribution'"),
    ({}, "'distributions' must name at least one variable"),
])
def test_bad_distributions_are_rejected_with_a_message(spec, message):
    with pytest.raises(DistributionError) as err:
        PlantDistribution.from_mapping({"seed": 1, "distributions": spec}, where="f.yaml")
    assert message in str(err.value)


def test_normal_on_a_bounded_variable_suggests_the_truncated_one():
    with pytest.raises(DistributionError, match="bound it with a truncated_normal"):
        PlantDistribution.from_mapping({"seed": 1, "distributions": {
            "chamber_volume_factor": {"distribution": "normal", "mean": 1, "std": 0.1}}})


@pytest.mark.parametrize("doc, message", [
    ({"seed": -1, "distributions": {}}, "seed must be an integer >= 0"),
    ({"seed": 1.5, "distributions": {}}, "seed must be an integer >= 0"),
    ({"distributions": {}}, "seed must be an integer >= 0"),
    ({"seed": 1, "distributions": {}, "samples": 3}, "unknown keys samples"),
    ([1, 2], "expected a mapping"),
])
def test_bad_campaign_settings_are_rejected(doc, message):
    with pytest.raises(DistributionError, match=message):
        PlantDistribution.from_mapping(doc)


def test_sample_count_must_be_positive():
    dist = PlantDistribution.from_mapping({"seed": 1, "distributions": {
        "pilot_volume_factor": {"distribution": "fixed", "value": 1.0}}})
    with pytest.raises(DistributionError, match="integer >= 1"):
        dist.samples(0, BASE)
