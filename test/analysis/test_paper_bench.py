"""The paper-bench preset (config/plant_paper_bench.yaml) and the published controller on it.

Regressions of doc/paper_reproduction.md, on the ROS-free twin: the paper's identification
experiment is run on the preset and identified here (about 5 s per point), and the loops
are closed here; the bounds are the documented results with margins written beside them.
"""

import math

import pytest

from airbrake_ros.analysis import paper_bench as pb
from airbrake_ros.core.control.designs import GainScheduleSettings, build_designs
from airbrake_ros.core.control.kalman import PAPER_TABLE2_GAINS, KalmanParameters
from airbrake_ros.core.control.mpc import MpcParameters
from airbrake_ros.core.parameters import ParameterError, load
from airbrake_ros.core.plant import PlantParameters
from airbrake_ros.system import config as config_files
from airbrake_ros.system.lpv_file import load_paper_lpv

#: Pole distance to Table 1 at 3 and 4 bar the preset keeps (doc/paper_reproduction.md,
#: section 2: measured 0.0235 and 0.0093 with the pilot bleed; the issue's goal of 0.01 is
#: met at 4 bar, not at 3 bar).
POLE_BOUND = {3.0: 0.030, 4.0: 0.015}
#: Step-response NRMSE over 1 s the preset keeps per point (measured 91, 20, 37 %).
NRMSE_BOUND = {2.0: 0.97, 3.0: 0.25, 4.0: 0.42}


@pytest.fixture(scope="module")
def preset():
    return load(PlantParameters, [config_files.path("plant.yaml"),
                                  config_files.path("plant_paper_bench.yaml")], "plant_sim")


@pytest.fixture(scope="module")
def paper():
    return {m.operating_point_gauge_bar: m for m in load_paper_lpv().models}


def test_the_experiment_is_the_one_airbrake_identify_runs():
    from airbrake_ros.runner.identification import point_experiment
    for point in pb.PAPER_POINTS_BAR:
        exp = pb.paper_experiment(point)
        assert exp == point_experiment(point)
    # section 3.2: order 10, inverse repeat, 0.12 s bits, 0.8, output every 0.01 s
    assert (exp.prbs_order, exp.prbs_variant, exp.prbs_period_s, exp.prbs_magnitude,
            exp.output_period_s) == (10, "inverse_repeat", 0.12, 0.8, 0.01)


def test_the_preset_is_an_additional_file_with_the_paper_supply(preset):
    default = load(PlantParameters, [config_files.path("plant.yaml")], "plant_sim")
    assert preset != default
    assert preset.supply_pressure_gauge_pa == default.supply_pressure_gauge_pa == 5.8e5


@pytest.mark.parametrize("point", [3.0, 4.0])
def test_identified_poles_stay_near_table1(preset, paper, point):
    model = pb.identify_preset(preset, [point])[0]
    errors = pb.pole_errors(model, paper[point])
    assert errors.max() <= POLE_BOUND[point]
    score = pb.score_models([model], [paper[point]])[0]
    assert score.step_nrmse <= NRMSE_BOUND[point]


def test_the_pilot_bleed_is_what_brings_the_4bar_poles_to_table1(preset, paper):
    """Table 1's slow pole below 1 is a leak: the preset without its pilot bleed identifies
    a complex pair next to 1 at 4 bar (measured 0.069 from Table 1), with it 0.009."""
    from dataclasses import replace
    assert preset.pilot_bleed_effective_area_m2 > 0.0
    sealed = replace(preset, pilot_bleed_effective_area_m2=0.0)
    model = pb.identify_preset(sealed, [4.0])[0]
    assert pb.pole_errors(model, paper[4.0]).max() > 3 * POLE_BOUND[4.0]


def test_the_2bar_step_response_stays_near_table1(preset, paper):
    model = pb.identify_preset(preset, [2.0])[0]
    assert pb.step_nrmse(model, paper[2.0]) <= NRMSE_BOUND[2.0]


def test_scores_see_a_wrong_model():
    """The score is not blind: Table 1 scores 0 against itself, the 3 bar model against
    the 4 bar row does not."""
    models = {m.operating_point_gauge_bar: m for m in load_paper_lpv().models}
    assert pb.pole_errors(models[4.0], models[4.0]).max() == 0.0
    assert pb.step_nrmse(models[4.0], models[4.0]) == 0.0
    assert pb.step_nrmse(models[3.0], models[4.0]) > 0.2
    assert pb.pole_errors(models[3.0], models[4.0]).max() > 0.01


def test_table2_gains_are_given_per_design_point():
    settings = GainScheduleSettings(design="second_order", lpv_model_path="lpv_paper.yaml")
    kalman = KalmanParameters(form="plain", gain_mode="fixed",
                              fixed_gain_preset="paper_table2", state_for_mpc="predicted")
    designs = build_designs(settings, load_paper_lpv(), MpcParameters(), kalman)
    for design in designs:
        assert design.kalman.gain_vector() == PAPER_TABLE2_GAINS[design.point_bar]
    odd = GainScheduleSettings(design="second_order", design_points_bar=[2.0, 2.5, 4.0],
                               prediction_horizons=[50.0, 55.0, 68.0],
                               control_horizons=[10.0, 11.0, 14.0])
    with pytest.raises(ParameterError) as info:
        build_designs(odd, load_paper_lpv(), MpcParameters(), kalman)
    assert info.value.name == "design_points_bar"
    with pytest.raises(ParameterError):
        kalman.gain_vector()  # one filter alone has no design point to pick a row by


# ----------------------------------------------------- the published controller on the preset

#: IAE per step (bar s) of the published GS-MPC on the paper's steps (doc section 3),
#: kept within 15 %.
MPC_IAE = (0.632, 0.576, 0.836, 0.649, 1.137, 0.701)
IAE_MARGIN = 0.15


@pytest.fixture(scope="module")
def runs(preset):
    return pb.run_comparison(
        preset, ["pid:pid_paper_bench.yaml", "gs_mpc:gs_mpc_paper_bench.yaml"], "paper_steps")


@pytest.fixture(scope="module")
def steps(runs):
    rows, _records = runs
    return rows["pid:pid_paper_bench"], rows["gs_mpc:gs_mpc_paper_bench"]


def test_published_controller_keeps_its_iae_per_step(steps):
    _pid, mpc = steps
    assert len(mpc) == len(MPC_IAE) == 6
    for row, iae in zip(mpc, MPC_IAE):
        assert math.isfinite(row.iae_bar_s)
        assert abs(row.iae_bar_s - iae) <= IAE_MARGIN * iae, (row.index, row.iae_bar_s)


def test_published_controller_charges_faster_than_the_pid(steps):
    """Fig. 6's claim, step by step: the MPC charges faster at 2, 3 and 4 bar (measured
    0.120 / 0.209 / 0.240 s against the PID's 0.180 / 0.406 / 0.412 s: the valve's fully-open
    bound); it does not discharge faster (0.529 / 0.501 / 0.500 s against 0.502 / 0.486 /
    0.457 s), but stays within 12 % of the PID there (doc/paper_reproduction.md)."""
    pid, mpc = steps
    for row, p, m in zip(pb.faster_per_step(pid, mpc), pid, mpc):
        if p.direction == "charge":
            assert row["faster"], row
            assert m.rise_time_s <= 1.05 * m.physical_bound_rise_time_s
        else:
            assert m.rise_time_s <= 1.12 * p.rise_time_s, row


def test_published_controller_overshoots_as_documented(steps):
    """Eq. 15 unconstrained with Table 1's models: 47 / 18 / 11 % overshoot at 2 / 3 / 4 bar
    (the PID 2 / 0 / 1 %): the price of the faster charge on this plant."""
    pid, mpc = steps
    charges = [(p, m) for p, m in zip(pid, mpc) if p.direction == "charge"]
    for (p, m), documented in zip(charges, (46.6, 17.6, 10.5)):
        assert abs(m.overshoot_percent - documented) <= 5.0
        assert m.overshoot_percent > p.overshoot_percent


def test_published_controller_limit_cycles_at_the_holds(runs):
    """What does not reproduce: Table 1's models have a tenth of the preset's first-sample
    gain (theta1 0.015 against 0.12-0.15 identified), so Eq. 15 with R1 = I is far too
    aggressive here and the command chatters between the solenoids at every hold (measured
    0.96 bar peak to peak; the PID 0.07 bar). Kept as a regression of the documented
    finding: a fix would have to change this test on purpose."""
    from airbrake_ros.analysis.comparison import hold_ripple_bar
    _rows, records = runs
    assert hold_ripple_bar(records["gs_mpc:gs_mpc_paper_bench"]) > 0.5
    assert hold_ripple_bar(records["pid:pid_paper_bench"]) < 0.2


# ------------------------------------- why the preset cannot reach every goal (section 2.4)

def test_table1_itself_leaves_the_chamber_range_in_the_pipelines_experiment(paper):
    """Plant-independent: Table 1's own models in the experiment's P loop (0.3 /bar, the
    0.8 PRBS, command clamped, PWM dead band) run the chamber below atmosphere and above
    the 5.8 bar supply at every point, so no physical plant can answer that experiment as
    Table 1 does. A stiffer P (1.0 /bar) keeps them inside; the half-size PRBS narrows them."""
    models = list(paper.values())
    supply = 5.8
    for point, low, high, rate in pb.table1_experiment_swing(
            models, kp_per_bar=0.3, prbs_magnitude=0.8):
        assert low < 0.0 or high > supply, point
        assert rate > 25.0            # bar/s the relay would have to deliver (measured 30)
    swings = pb.table1_experiment_swing(models, kp_per_bar=1.0, prbs_magnitude=0.8)
    for point, low, high, _rate in swings:
        assert 0.0 < low < point < high < supply, point
    narrow = pb.table1_experiment_swing(models, kp_per_bar=0.3, prbs_magnitude=0.4)
    wide = pb.table1_experiment_swing(models, kp_per_bar=0.3, prbs_magnitude=0.8)
    for (_p, lo_n, hi_n, _r), (_q, lo_w, hi_w, _s) in zip(narrow, wide):
        assert hi_n - lo_n < 0.6 * (hi_w - lo_w)


def test_the_preset_relay_vents_within_a_sample_where_table1_lags_0p13s(preset, paper):
    """The structure behind theta1 (section 2.4): Table 1 reads as a pilot integrating at
    37-46 bar/s per unit command followed by a 0.12-0.13 s chamber lag. The preset's
    relay vents with a lag of about one 10 ms sample (its 0.17 bar exhaust band) and its
    pilot integrates 2-3.5 times faster, so the chamber follows the command within the
    first sample and theta1 comes out about ten times Table 1's."""
    for point in pb.PAPER_POINTS_BAR:
        table1 = pb.table1_path(paper[point])
        assert 0.11 < table1["relay_lag_s"] < 0.14
        assert 35.0 < table1["pilot_rate_bar_s"] < 47.0
        path = pb.linearised_path(preset, point)
        assert path["relay_lag_vent_s"] < 0.02 < 0.1 < table1["relay_lag_s"]
        assert path["relay_lag_charge_s"] < 0.7 * table1["relay_lag_s"]
        assert path["pilot_rate_supply_bar_s"] > 2.0 * table1["pilot_rate_bar_s"]


def test_linearised_path_scales_as_its_formula(preset):
    """tau = V B / (gamma R T q_full): twice the band, twice the lag; twice the seat area,
    half the lag and twice the slew; twice the pilot volume, half the pilot rate."""
    from dataclasses import replace
    base = pb.linearised_path(preset, 3.0)
    wide = pb.linearised_path(pb.with_values(preset, {"relay_exhaust_full_opening_m":
                                             pb.relay_band_opening_m(preset, 0.344)}), 3.0)
    assert wide["relay_band_exhaust_bar"] == pytest.approx(0.344)
    assert wide["relay_lag_vent_s"] == pytest.approx(2 * base["relay_lag_vent_s"], rel=1e-3)
    big = pb.linearised_path(replace(preset, relay_exhaust_area_m2=2 * preset.relay_exhaust_area_m2,
                                     pilot_volume_m3=2 * preset.pilot_volume_m3), 3.0)
    assert big["relay_lag_vent_s"] == pytest.approx(base["relay_lag_vent_s"] / 2)
    assert big["chamber_slew_vent_bar_s"] == pytest.approx(2 * base["chamber_slew_vent_bar_s"])
    assert big["pilot_rate_supply_bar_s"] == pytest.approx(base["pilot_rate_supply_bar_s"] / 2)


def test_pareto_front_keeps_only_the_rows_nothing_beats():
    def row(label, slow, ratio, nrmse, mag=0.8):
        return pb.ParetoRow(label, mag, slow, slow, ratio, nrmse, 0.0)
    rows = pb.mark_pareto([row("a", 0.01, 10.0, 0.9), row("b", 0.05, 1.1, 1.2),
                           row("c", 0.06, 1.2, 1.3), row("d", 0.02, 0.1, 0.5),
                           row("e", 0.001, 20.0, 2.0, mag=0.3), row("f", 0.001, -1.0, 0.4)])
    front = {r.label for r in rows if r.pareto}
    # c is beaten by b everywhere; d's tenth counts as much as a's tenfold theta1; f's
    # negative theta1 is infinitely far, but nothing beats its slow pole and NRMSE
    assert front == {"a", "b", "d", "e", "f"}
    assert not pb.mark_pareto([row("f", 0.001, -1.0, 0.4), row("g", 0.001, 1.0, 0.4)])[0].pareto


@pytest.fixture(scope="module")
def table1_path_plant(preset):
    return pb.with_values(preset, pb.TABLE1_PATH_VALUES)


def test_a_plant_with_table1s_path_identifies_table1s_numerator_small_signal(
        table1_path_plant, paper):
    """theta1 is not forced by the plant's structure: with a relay lag of 0.11 s on both
    seats and a 10 cm^3 pilot (TABLE1_PATH_VALUES) the experiment with a PRBS of 0.3
    identifies at 3 bar theta1 0.0148 / theta2 0.0162 (Table 1: 0.01482 / 0.01585), a zero
    near -1 like Table 1's, and a step NRMSE of 12 % (measured, section 2.4). Under the
    pipeline's 0.8 PRBS the same plant does not (NRMSE 89 %, theta1 of the wrong sign:
    `airbrake paper-bench pareto`, ~20 s a point, so not run here)."""
    path = pb.linearised_path(table1_path_plant, 3.0)
    assert 0.09 < path["relay_lag_vent_s"] < 0.14 and 0.09 < path["relay_lag_charge_s"] < 0.14
    model = pb.identify_preset(table1_path_plant, [3.0], prbs_magnitude=0.3)[0]
    theta1, theta2 = paper[3.0].theta[:2]
    assert model.theta[0] == pytest.approx(theta1, rel=0.2)
    assert model.theta[1] == pytest.approx(theta2, rel=0.2)
    assert -1.4 < -model.theta[1] / model.theta[0] < -0.8
    assert pb.step_nrmse(model, paper[3.0]) < 0.2



def test_pareto_command_prints_the_table1_swing(capsys):
    """`airbrake paper-bench pareto --swing-only` (instant): the table of section 2.4 (1)."""
    import argparse

    from airbrake_ros.cli import paper_bench as cli
    parser = argparse.ArgumentParser()
    cli.add_arguments(parser)
    args = parser.parse_args(["pareto", "--swing-only", "--kp", "0.3", "1.0"])
    assert cli.run(args) == 0
    rows = [line for line in capsys.readouterr().out.splitlines() if line.startswith("| 0.3 |")
            or line.startswith("| 1 |")]
    assert len(rows) == 2
    assert rows[0].count("(out)") == 3 and "(out)" not in rows[1]
