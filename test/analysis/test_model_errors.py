"""Issue 11: the GS-MPC with a chamber faster than its table, and with the CAN path's
timing spread (doc/mpc.md 12.9).

* A chamber 25 % smaller fills a third faster than the identified table says: the MPC
  learns the chamber's charge speed while the relay's inlet is fully open
  (``speed_learning_prior_bar``) and takes the pilot's lead away in time; on the plant
  the table was identified on it keeps the table (``speed_tolerance``), bit for bit.
* Through the CAN path the command's delay varies by about a millisecond: every change of
  the duties may leave a pilot error the saturated relay does not show. With the spread
  known (``command_delay_noise_s``, ``timing_weight``), the plans of an approach change the
  duties less, and the 0 -> 1 bar charge lands instead of overshooting.
"""

from dataclasses import replace

import numpy as np
import pytest

from airbrake_ros.analysis import comparison
from airbrake_ros.analysis import record as experiment
from airbrake_ros.core.can.path_model import CanPathModel
from airbrake_ros.core.closed_loop import simulate
from airbrake_ros.core.control.designs import pilot_relay_controller
from airbrake_ros.core.control.pilot_kalman import PilotKalmanParameters
from airbrake_ros.core.control.pilot_mpc import PilotMpcParameters
from airbrake_ros.core.models.pilot_relay import RelayChamberModel
from airbrake_ros.core.parameters import load
from airbrake_ros.core.plant import PlantParameters
from airbrake_ros.core.units import PA_PER_BAR
from airbrake_ros.system import config as config_files
from airbrake_ros.system.pilot_relay_files import load_pilot_relay

STEP_AT_S = 0.3


@pytest.fixture(scope="module")
def nominal():
    return load(PlantParameters, [config_files.path("plant.yaml")], "plant_sim")


def _shipped(plant, **mpc_changes):
    """The shipped GS-MPC (config/gs_mpc.yaml) built for ``plant``'s supply, as a loop law."""
    files = [config_files.path("gs_mpc.yaml")]
    valve, relay, _v, _r = load_pilot_relay("plant.yaml", "relay_chamber_identified.yaml")
    gs = pilot_relay_controller(
        valve, relay, replace(load(PilotMpcParameters, files, "gs_mpc"), **mpc_changes),
        load(PilotKalmanParameters, files, "kalman_estimator"),
        supply_gauge_pa=plant.supply_pressure_gauge_pa)
    return comparison.PreviewingLaw(gs, gs.mpc.P)


def _charge(plant, law, **options):
    rec = simulate(plant, law, lambda t: PA_PER_BAR if t >= STEP_AT_S else 0.0, 0.8,
                   reference_preview_samples=law.preview_samples, **options)
    (step,) = [m for m in experiment.analyse(rec, plant) if m.direction == "charge"]
    return step, rec


def test_the_faster_table_is_the_table_of_the_scaled_time_constants():
    _valve, relay, _v, _r = load_pilot_relay("plant.yaml", "relay_chamber_identified.yaml")
    table = RelayChamberModel(relay)
    fast = table.with_speed(1.3, 0.8)
    built = RelayChamberModel(replace(
        relay, charge_time_constants_s=[t / 1.3 for t in relay.charge_time_constants_s],
        exhaust_time_constants_s=[t / 0.8 for t in relay.exhaust_time_constants_s]))
    for derived, direct in zip(fast.lag_table(1)[2:], built.lag_table(1)[2:]):
        assert np.max(np.abs(np.array(derived) - np.array(direct))) < 1e-9
    assert fast.time_constants(0.3) == pytest.approx(built.time_constants(0.3))
    # the inlet fully open: 30 % more travel per sample (to the schedule's slope over
    # the sample's travel), the exhaust's 20 % less
    assert fast.step(2.0, 3.6, 3.6) - 2.0 == pytest.approx(
        1.3 * (table.step(2.0, 3.6, 3.6) - 2.0), rel=0.01)
    assert 2.0 - fast.step(2.0, 1.0, 1.0) == pytest.approx(
        0.8 * (2.0 - table.step(2.0, 1.0, 1.0)), rel=0.01)
    # at the table's speed the table itself
    assert table.with_speed(1.0, 1.0).lag_table(1) == table.lag_table(1)


def test_a_chamber_a_quarter_smaller_is_learnt_and_the_charge_stays_in_the_goal(nominal):
    small = comparison.Variant("chamber -25 %", chamber_volume_factor=0.75).plant(nominal)
    law = _shipped(small)
    learnt, _rec = _charge(small, law)
    table, _rec = _charge(small, _shipped(small, speed_learning_prior_bar=0.0))
    # measured 2.9 % (0.029 bar) learnt, 6.1 % with the table's speed; the goal 5 %
    assert learnt.overshoot_percent <= 4.0
    assert table.overshoot_percent > 5.0
    # the chamber fills 1/0.75 times as fast; the estimate's travel sees most of it
    # (measured 1.30: the filtered chamber follows the measurement with a gain below 1)
    assert 1.2 <= law.controller.mpc.speed <= 1.4


def test_a_larger_chamber_is_learnt_slower(nominal):
    large = comparison.Variant("chamber +25 %", chamber_volume_factor=1.25).plant(nominal)
    law = _shipped(large)
    step, _rec = _charge(large, law)
    assert law.controller.mpc.speed < 0.95          # measured 0.80
    assert step.overshoot_percent <= 4.0             # measured 1.7 %; the goal 5 %


def test_on_the_identified_plant_the_table_is_kept_bit_for_bit(nominal):
    """The learnt speed stays within the tolerance on the nominal plant: the commands are
    those of the MPC without speed learning."""
    law = _shipped(nominal)
    run = comparison.offline_run(law, "paper_steps", nominal)[0]
    without = comparison.offline_run(_shipped(nominal, speed_learning_prior_bar=0.0),
                                     "paper_steps", nominal)[0]
    assert law.controller.mpc.speed == 1.0
    assert np.array_equal(run.u, without.u)


def _can_charges(plant, spec, seeds):
    name, files = comparison.controller_spec(spec)
    files = comparison.can_controller_files(name, files)
    out = []
    for seed in seeds:
        law = comparison.OFFLINE_CONTROLLERS[name](files, plant=plant)
        step, _rec = _charge(plant, law, **CanPathModel(seed=seed).simulate_options(0.8))
        out.append(step.overshoot_percent)
    return np.array(out)


def test_through_the_can_latency_the_timing_aware_charge_lands(nominal, tmp_path):
    """Eight draws of the CAN path's latency, the 0 -> 1 bar charge: with the timing cost of
    controllers_can.yaml, against the same controller with timing_weight 0."""
    unaware_file = tmp_path / "gs_mpc_no_timing.yaml"
    unaware_file.write_text(config_files.path("gs_mpc.yaml").read_text().replace(
        "    stale_estimate_periods:", "    timing_weight: 0.0\n    stale_estimate_periods:"))
    seeds = range(1, 9)
    aware = _can_charges(nominal, "gs_mpc", seeds)
    unaware = _can_charges(nominal, f"gs_mpc:{unaware_file}", seeds)
    # measured: aware mean 1.9 %, worst 3.9 %; unaware mean 5.8 %, worst 14.5 %
    assert aware.max() <= 5.0
    assert aware.mean() <= 3.0
    assert unaware.max() > 8.0
    assert aware.mean() < 0.5 * unaware.mean()


@pytest.mark.parametrize("loop", ["chamber -25 %", "CAN latency"])
def test_the_python_fallback_learns_and_plans_as_the_kernels(nominal, loop):
    """Speed learning switches the tables of both the compiled kernels and the Python
    methods; the timing cost is added outside both: without numba the same commands."""
    from airbrake_ros.core.control import pilot_mpc_kernels
    if not pilot_mpc_kernels.load():
        pytest.skip("no numba")
    if loop == "CAN latency":
        plant = nominal
        files = comparison.can_controller_files("gs_mpc", [])
        options = CanPathModel(seed=4).simulate_options(0.8)
    else:
        plant = comparison.Variant(loop, chamber_volume_factor=0.75).plant(nominal)
        files, options = [config_files.path("gs_mpc.yaml")], {}
    commands = []
    for compiled in (True, False):
        law = comparison.OFFLINE_CONTROLLERS["gs_mpc"](files, plant=plant)
        law.controller.mpc.compiled = compiled
        _step, rec = _charge(plant, law, **options)
        commands.append(rec.u)
        if loop != "CAN latency":
            assert law.controller.mpc.speed > 1.1
    assert np.max(np.abs(commands[0] - commands[1])) < 1e-6
