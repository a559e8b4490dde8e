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
