"""GS-MPC against the PID on the nonlinear plant (ROS-free twin of the lockstep bench)."""

import math

import pytest

from airbrake_ros.analysis import comparison
from airbrake_ros.system import config as config_files
from airbrake_ros.core.parameters import load
from airbrake_ros.core.plant import PlantParameters, ValvePlant

BAR = 1e5


@pytest.fixture(scope="module")
def plant():
    return load(PlantParameters, [config_files.path("plant.yaml")], "plant_sim")


@pytest.fixture(scope="module")
def paper_steps(plant):
    return {c: comparison.offline_run(c, "paper_steps", plant) for c in ("pid", "gs_mpc")}


def test_gs_mpc_meets_the_goals_on_the_paper_steps(paper_steps):
    _rec, rows = paper_steps["gs_mpc"]
    assert [round(m.target_bar) for m in rows] == [2, 0, 3, 0, 4, 0]
    for m in rows:
        assert math.isfinite(m.settling_time_s), m
        if m.direction == "charge":
            # measured: 1.23 / 1.04 / 1.10 % overshoot, rise 1.24 / 1.16 / 1.25 x the bound
            assert m.overshoot_percent < 3.0, m
            assert abs(m.steady_state_error_bar) < 0.03, m
            assert m.rise_time_ratio_to_bound < 1.4, m


def test_gs_mpc_is_faster_than_the_pid_where_the_pid_is_not_at_the_bound(paper_steps, plant):
    # the PID as first tuned on the paper's steps (config/pid_paper.yaml); the baseline
    # retuned on the envelope suite (config/pid.yaml) releases at the physical bound
    # (doc/pid_tuning.md)
    paper_pid = comparison.offline_pid([config_files.path("pid_paper.yaml")])
    _r, pid = comparison.offline_run(paper_pid, "paper_steps", plant)
    _r, mpc = paper_steps["gs_mpc"]
    for p, g in zip(pid, mpc):
        if p.direction == "discharge" or p.target_bar > 2.5:
            # the PID's 0 -> 2 bar rise is at the physical bound already (ratio 1.0)
            assert g.rise_time_s < 0.8 * p.rise_time_s, (p, g)
        if p.direction == "discharge":
            # charging IAE is dominated by the chamber's stroke at the start: a wash
            assert g.iae_bar_s < 0.9 * p.iae_bar_s, (p, g)


def test_telling_the_estimators_the_realised_command_halves_the_overshoot(plant):
    """Inside the PWM dead band no air moves; filters told the computed command integrate
    a pilot pressure that is not there (measured on the second-order design as tuned
    before the pilot-relay design: 4.05 % overshoot and an unsettled step, against
    1.23 %)."""
    worst = {}
    files = [config_files.path("gs_mpc_second_order.yaml")]
    for deadband in (0.1, None):
        rec, rows = comparison.offline_run(
            comparison.offline_gs_mpc(files, pwm_deadband=deadband), "paper_steps", plant)
        worst[deadband] = comparison.summarize(rows, rec)
    assert worst[0.1]["max_overshoot_percent"] < 0.5 * worst[None]["max_overshoot_percent"]
    assert worst[0.1]["unsettled_steps"] == 0


def test_gs_mpc_stays_stable_under_5_percent_in_every_robustness_variant():
    """Supply 5 / 7 bar, chamber volume -/+25 %, 0.01 bar sensor noise (measured worst:
    4.08 %, chamber +25 %). Deterministic: the noise is seeded."""
    for r in comparison.robustness(controllers=("gs_mpc",)):
        assert r["unsettled_steps"] == 0, r
        assert r["max_overshoot_percent"] < comparison.ROBUST_OVERSHOOT_PERCENT, r
        assert r["max_abs_sse_charge_bar"] < 0.03, r


def test_variants_change_the_plant_as_named(plant):
    big = comparison.Variant("v", chamber_volume_factor=1.25).plant(plant)
    a, b = ValvePlant(plant), ValvePlant(big)
    for gauge_bar in (0.0, 0.3, 2.0, 4.0):
        p = plant.atmospheric_pressure_pa + gauge_bar * BAR
        assert b._geom.volume(p) == pytest.approx(1.25 * a._geom.volume(p), rel=1e-9)
    assert big.full_stroke_pressure_pa == pytest.approx(plant.full_stroke_pressure_pa)
    low = comparison.Variant("v", supply_gauge_bar=5.0).plant(plant)
    assert low.supply_pressure_gauge_pa == 5.0e5


def test_side_by_side_shows_every_controller(paper_steps):
    rows = {c: r for c, (_rec, r) in paper_steps.items()}
    text = comparison.side_by_side(rows)
    first = rows["pid"][0]
    assert f"{first.rise_time_s:.3f} / {rows['gs_mpc'][0].rise_time_s:.3f}" in text
    md = comparison.markdown_side_by_side(rows)
    assert md.count("\n") == 1 + len(rows["pid"])
