"""The robustness campaign (``airbrake robustness --samples``): the distributed run equals
the serial one sample for sample, the percentiles and worst cases, the command line."""

import json
import math

import pytest
import yaml

from airbrake_ros.analysis import campaign
from airbrake_ros.cli.main import build_parser, main
from airbrake_ros.core.plant_distribution import DistributionError, PlantDistribution

#: A short scenario (0 -> 2 bar, hold, vent) that exercises a charge, a hold and a release.
SCENARIO = {"reference_generator": {"ros__parameters": {
    "initial_value_gauge_bar": 0.0, "segment_kinds": ["hold", "hold", "hold"],
    "segment_values_gauge_bar": [0.0, 2.0, 0.0], "segment_durations_s": [0.1, 1.2, 0.5]}}}

#: Wide enough that the samples differ in every way, noise and offset included.
SPREAD = {"seed": 4, "distributions": {
    "supply_pressure_gauge_bar": {"distribution": "uniform", "low": 5.0, "high": 7.0},
    "chamber_volume_factor": {"distribution": "uniform", "low": 0.75, "high": 1.25},
    "relay_inlet_discharge_coefficient": {"distribution": "uniform", "low": 0.6, "high": 0.8},
    "sensor_noise_std_bar": {"distribution": "uniform", "low": 0.002, "high": 0.01},
    "sensor_offset_bar": {"distribution": "uniform", "low": -0.02, "high": 0.02}}}


@pytest.fixture(scope="module")
def scenario_file(tmp_path_factory):
    path = tmp_path_factory.mktemp("scenario") / "short_step.yaml"
    path.write_text(yaml.safe_dump(SCENARIO))
    return str(path)


@pytest.fixture(scope="module")
def serial(scenario_file):
    return campaign.run_campaign([scenario_file], ("pid", "gs_mpc"), samples=3,
                                 distribution=PlantDistribution.from_mapping(SPREAD),
                                 workers=0)


def same(a: dict, b: dict) -> bool:
    return a.keys() == b.keys() and all(
        x == y or (isinstance(x, float) and math.isnan(x) and math.isnan(y))
        for x, y in zip(a.values(), b.values()))


def test_a_local_cluster_gives_the_serial_results_sample_for_sample(serial, scenario_file):
    done = []
    distributed = campaign.run_campaign(
        [scenario_file], ("pid", "gs_mpc"), samples=3,
        distribution=PlantDistribution.from_mapping(SPREAD), workers=1,
        progress=lambda n, total, what: done.append((n, total)))
    assert distributed.executor == "local cluster, 1 worker processes"
    assert done[-1] == (6, 6)
    assert distributed.results.keys() == serial.results.keys()
    for key, result in serial.results.items():
        assert same(result, distributed.results[key]), key
    # and the samples really are different plants, with different outcomes
    iae = {serial.results[(i, scenario_file, "pid")]["iae_bar_s"] for i in range(3)}
    assert len(iae) == 3


def test_each_run_is_scored_on_the_chamber_not_on_the_sensor(serial, scenario_file):
    for (i, _sc, _c), r in serial.results.items():
        assert r["completed"] and r["stable"], (i, r)
        # the controller holds the *measured* pressure at 2 bar: the chamber sits off by
        # the sensor's offset, and the hold error shows it
        offset = abs(serial.samples[i].sensor_offset_bar)
        assert r["hold_mean_abs_error_bar"] >= 0.5 * offset


def fake_campaign(values: list[float]) -> campaign.Campaign:
    """Samples 0..n-1 on scenarios a and b, pid and gs_mpc: pid's IAE 1 on a and 4 on b,
    gs_mpc's 2 and 2 (ratios 2 and 0.5); rms and overshoot from ``values``."""
    dist = PlantDistribution.from_mapping({"seed": 0, "distributions": {
        "pilot_volume_factor": {"distribution": "fixed", "value": 1.0}}})
    samples = dist.samples(len(values), campaign.nominal_plant())
    c = campaign.Campaign(["a", "b"], ["pid", "gs_mpc"], dist, samples, {"pilot_volume_factor": 1})
    base = {key: 0.0 for key, _l, _f, how in campaign.METRICS if how != "ratio"}
    for i, v in enumerate(values):
        for sc, iae_pid in (("a", 1.0), ("b", 4.0)):
            for ctl in ("pid", "gs_mpc"):
                c.results[(i, sc, ctl)] = {
                    **base, "iae_bar_s": iae_pid if ctl == "pid" else 2.0,
                    # the worst scenario of the rms is b, of the overshoot a
                    "rms_error_bar": v if sc == "b" else v / 2,
                    "worst_overshoot_percent": (v / 10 if sc == "a" else 0.0),
                    "big_charge_overshoot_percent": (v / 10 if sc == "a" else 0.0),
                    "stable": not (ctl == "gs_mpc" and i == 7), "limit_cycle": i == 3,
                    "completed": True}
    return c


def test_percentiles_and_worst_cases_over_the_samples():
    values = [float(v) for v in range(101)]
    values[40], values[100] = 100.0, 40.0         # the worst is sample 40
    values[60] = math.nan                         # a figure that does not apply
    stats = campaign.statistics(fake_campaign(values))
    rms = stats["pid"]["rms_error_bar"]
    finite = sorted(v for v in values if math.isfinite(v))    # 0..100 without 60
    assert rms["samples"] == 100
    assert rms["p50"] == pytest.approx((finite[49] + finite[50]) / 2)
    assert rms["p5"] == pytest.approx(finite[4] + 0.95 * (finite[5] - finite[4]))
    assert rms["p95"] == pytest.approx(finite[94] + 0.05 * (finite[95] - finite[94]))
    assert (rms["worst"], rms["worst_sample"], rms["worst_scenario"]) == (100.0, 40, "b")
    over = stats["gs_mpc"]["worst_overshoot_percent"]
    assert (over["worst"], over["worst_sample"], over["worst_scenario"]) == (10.0, 40, "a")
    # IAE: the suite's total; the ratio to the PID: geometric mean 1, worst 2 on a
    assert stats["pid"]["iae_bar_s"]["p50"] == 5.0 and "iae_ratio" not in stats["pid"]
    assert stats["gs_mpc"]["iae_ratio"]["p50"] == pytest.approx(1.0)
    assert stats["gs_mpc"]["iae_ratio_max"]["worst"] == pytest.approx(2.0)
    assert stats["gs_mpc"]["iae_ratio_max"]["worst_scenario"] == "a"
    assert stats["gs_mpc"]["stable"] == {"count": 100, "of": 101, "exceptions": [7]}
    assert stats["pid"]["limit_cycle"] == {"count": 1, "of": 101, "exceptions": [3]}
    # the goal: stable, no limit cycle, overshoot at most 5 % (samples 51.. exceed it)
    outside = stats["gs_mpc"]["goal_met"]["exceptions"]
    assert 3 in outside and 7 in outside and 40 in outside and 50 not in outside


def test_the_table_names_every_controller_figure_and_the_worst_sample():
    c = fake_campaign([1.0, 3.0, 2.0])
    table = campaign.format_table(c)
    for _key, label, _f, _how in campaign.METRICS:
        assert label in table
    assert "pid                  RMS error (bar)" in table and "  1 (b)" in table
    assert "gs_mpc" in campaign.markdown(c) and "## Worst samples" in campaign.markdown(c)


def test_the_shipped_distributions_load_and_a_bad_file_is_named(tmp_path):
    shipped = campaign.load_distribution()
    assert "supply_pressure_gauge_bar" in shipped.distributions
    assert campaign.load_distribution(seed=99).seed == 99
    bad = tmp_path / "bad.yaml"
    bad.write_text("airbrake_robustness:\n  seed: 1\n  distributions:\n"
                   "    supply_pressure_gauge_bar: {distribution: uniform, low: 7, high: 5}\n")
    with pytest.raises(DistributionError, match=f"{bad}.*low 7.0 must be below high 5.0"):
        campaign.load_distribution(bad)
    bad.write_text("robustness: {}\n")
    with pytest.raises(DistributionError, match="no 'airbrake_robustness' section"):
        campaign.load_distribution(bad)


def test_the_command_line_writes_the_table_and_both_files(scenario_file, tmp_path, capsys):
    config = tmp_path / "spread.yaml"
    config.write_text(yaml.safe_dump({"airbrake_robustness": SPREAD}))
    out = tmp_path / "out"
    code = main(["robustness", "--samples", "2", "--scenario", scenario_file,
                 "--controllers", "pid", "--config", str(config), "--seed", "8",
                 "--workers", "0", "--out", str(out)])
    printed = capsys.readouterr().out
    assert code == 0
    assert "2 plant samples (seed 8) x 1 scenarios x 1 controllers = 2 runs" in printed
    assert "pid                  hold p-p (bar)" in printed
    doc = json.loads((out / "robustness.json").read_text())
    assert doc["seed"] == 8 and doc["controllers"] == ["pid"]
    assert [s["sample"] for s in doc["samples"]] == [0, 1]
    assert set(doc["statistics"]["pid"]["rms_error_bar"]) >= {"p5", "p50", "p95", "worst",
                                                              "worst_sample"}
    assert len(doc["runs"]) == 2
    assert "| pid | RMS error (bar) |" in (out / "robustness.md").read_text()


@pytest.mark.parametrize("argv, message", [
    (["--suite", "envelope"], "--suite applies to a campaign: give --samples N"),
    (["--workers", "2"], "--workers applies to a campaign"),
    (["--samples", "2"], "--samples needs --out DIR"),
    (["--samples", "0", "--out", "X"], "number of samples must be an integer >= 1"),
    (["--samples", "2", "--out", "X", "--suite", "envelope", "--scenario", "paper_steps"],
     "give --suite or --scenario, not both"),
    (["--samples", "2", "--out", "X", "--scheduler", "localhost:8786"],
     "expected tcp://host:port"),
    (["--samples", "2", "--out", "X", "--scheduler", "tcp://127.0.0.1:1", "--workers", "2"],
     "with --scheduler the cluster's own workers run the campaign"),
    (["--samples", "2", "--out", "X", "--suite", "no_such_suite"], "unknown suite"),
    (["--samples", "2", "--out", "X", "--controllers", "lqr"], "unknown controller 'lqr'"),
    (["--samples", "2", "--out", "X", "--workers", "-1"], "workers must be an integer >= 0"),
])
def test_bad_command_lines_fail_with_a_message(argv, message, capsys, tmp_path,
                                               monkeypatch):
    monkeypatch.chdir(tmp_path)
    assert main(["robustness", *argv]) == 1
    assert message in capsys.readouterr().err


def test_every_campaign_option_has_a_help_text():
    robust = next(a for a in build_parser()._actions if a.dest == "command").choices[
        "robustness"]
    helps = {a.option_strings[0]: a.help for a in robust._actions if a.option_strings}
    for option in ("--samples", "--suite", "--config", "--seed", "--workers", "--scheduler"):
        assert helps[option] and len(helps[option]) > 20, option


def hold(target, error, ripple):
    from airbrake_ros.core.metrics import HoldMetrics
    return HoldMetrics(index=0, target_bar=target, start_time_s=0.0, end_time_s=2.0,
                       settled_from_s=1.0, mean_abs_error_bar=error, ripple_bar=ripple,
                       switchings_per_s=0.0, overshoot_bar=0.0)


def test_limit_cycles_instability_and_unreachable_holds():
    assert campaign._verdict([hold(2.0, 0.01, 0.03)]) == (True, False)
    assert campaign._verdict([hold(2.0, 0.01, 0.06)]) == (True, True)     # cycling
    assert campaign._verdict([hold(0.2, 0.01, 0.06)]) == (True, False)    # below 0.3 bar
    assert campaign._verdict([hold(2.0, 0.3, 0.03)]) == (True, False)     # an offset
    assert campaign._verdict([hold(2.0, 0.05, 0.5)]) == (False, True)     # oscillates
    assert campaign._verdict([hold(0.0, 0.3, 0.5)]) == (True, False)      # exhaust floor
    assert campaign._verdict([hold(2.0, math.nan, math.nan)]) == (True, False)  # too short
    plant = campaign.nominal_plant()     # 5.8 bar supply: 5.6 bar is the last reachable
    reachable = campaign._reachable([hold(5.5, 0, 0), hold(5.7, 0, 0)], plant)
    assert [h.target_bar for h in reachable] == [5.5]


def test_the_overshoot_goal_counts_the_charges_of_a_bar_or_more():
    from types import SimpleNamespace as Step
    rows = [Step(direction="charge", start_pressure_bar=1.0, target_bar=1.1,
                 overshoot_percent=40.0),                       # a 0.1 bar stair step
            Step(direction="charge", start_pressure_bar=0.0, target_bar=2.0,
                 overshoot_percent=3.0),
            Step(direction="discharge", start_pressure_bar=4.0, target_bar=1.0,
                 overshoot_percent=9.0),
            Step(direction="charge", start_pressure_bar=1.0, target_bar=4.0,
                 overshoot_percent=math.nan)]
    assert campaign.big_charge_overshoot_percent(rows) == 3.0
    assert math.isnan(campaign.big_charge_overshoot_percent(rows[:1]))
