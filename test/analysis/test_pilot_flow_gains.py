"""Issue 11, robustness: the GS-MPC on a valve whose solenoids pass more or less air per
duty than the valve file says (doc/mpc.md 12.10).

A bore or discharge coefficient 10-15 % off leaves the estimator's pilot wrong by that
share of every pulse; at a hold the pilot sits in the relay's dead band, where the chamber
does not show the error, and the hold stays 0.2 bar off or cycles. The estimator learns
the gains from the chamber's answer to the pulses (``flow_gain_spread``, a second filter
with the gains and the chamber's speed in its state), the MPC the gains the estimate's
pilot shows (``flow_gain_prior_bar``); on the valve of the file both keep the file's
gains, bit for bit.
"""

from dataclasses import replace

import numpy as np
import pytest

from airbrake_ros.analysis import comparison
from airbrake_ros.core.closed_loop import simulate
from airbrake_ros.core.control.designs import pilot_relay_controller
from airbrake_ros.core.control.pilot_kalman import PilotEstimate, PilotKalmanParameters
from airbrake_ros.core.control.pilot_mpc import PilotMpcParameters
from airbrake_ros.core.models.pilot_relay import PilotStage
from airbrake_ros.core.parameters import load
from airbrake_ros.core.plant import PlantParameters
from airbrake_ros.core.pwm import duties_from_u
from airbrake_ros.core.units import PA_PER_BAR
from airbrake_ros.system import config as config_files
from airbrake_ros.system.pilot_relay_files import load_pilot_relay

HOLD_BAR = 2.5
DURATION_S = 2.8


@pytest.fixture(scope="module")
def nominal():
    return load(PlantParameters, [config_files.path("plant.yaml")], "plant_sim")


def _valve(nominal, supply_gain, exhaust_gain):
    return replace(nominal,
                   supply_solenoid_area_m2=nominal.supply_solenoid_area_m2 * supply_gain,
                   exhaust_solenoid_area_m2=nominal.exhaust_solenoid_area_m2 * exhaust_gain)


def _law(plant, learning=True):
    """The shipped GS-MPC (config/gs_mpc.yaml), or it without the flow-gain learning."""
    files = [config_files.path("gs_mpc.yaml")]
    valve, relay, _v, _r = load_pilot_relay("plant.yaml", "relay_chamber_identified.yaml")
    mpc = load(PilotMpcParameters, files, "gs_mpc")
    kalman = load(PilotKalmanParameters, files, "kalman_estimator")
    assert mpc.flow_gain_prior_bar > 0.0 and kalman.flow_gain_spread > 0.0   # shipped on
    if not learning:
        mpc = replace(mpc, flow_gain_prior_bar=0.0)
        kalman = replace(kalman, flow_gain_spread=0.0)
    gs = pilot_relay_controller(valve, relay, mpc, kalman,
                                supply_gauge_pa=plant.supply_pressure_gauge_pa)
    return comparison.PreviewingLaw(gs, gs.mpc.P)


def _run(plant, law):
    """0 -> 1 bar, 1 -> 2.5 bar, the 2.5 bar hold; (rec, hold error, hold p-p) over the
    hold's last 0.5 s."""
    def reference(t):
        return (0.0 if t < 0.3 else 1.0 if t < 1.3 else HOLD_BAR) * PA_PER_BAR
    rec = simulate(plant, law, reference, DURATION_S,
                   reference_preview_samples=law.preview_samples)
    y = rec.pressure_pa[rec.t_s >= DURATION_S - 0.5] / PA_PER_BAR
    return rec, abs(float(np.mean(y)) - HOLD_BAR), float(np.ptp(y))


@pytest.mark.parametrize("gains", [(1.0, 1.13), (0.92, 1.12)])
def test_a_valve_with_other_solenoid_gains_holds_once_they_are_learnt(nominal, gains):
    plant = _valve(nominal, *gains)
    _rec, error_before, _pp = _run(plant, _law(plant, learning=False))
    # the pilot model's gain error: the 2.5 bar hold 0.18-0.24 bar short (the chamber
    # rests where the estimator's pilot is not)
    assert error_before > 0.1
    law = _law(plant)
    _rec, error, ripple = _run(plant, law)
    assert error < 0.03          # measured 0.005 / 0.013
    assert ripple < 0.02         # measured 0.002 (no limit cycle)
    learnt = law.controller.estimator.flow_gains
    for g, true in zip(learnt, gains):
        assert g == 1.0 if true == 1.0 else abs(g - true) < 0.1


def test_on_the_valve_of_the_file_the_learning_changes_nothing(nominal):
    with_learning = _law(nominal)
    rec, _e, _pp = _run(nominal, with_learning)
    before, _e, _pp = _run(nominal, _law(nominal, learning=False))
    assert np.array_equal(rec.u, before.u)
    assert with_learning.controller.estimator.flow_gains == (1.0, 1.0)
    assert with_learning.controller.mpc.flow_gains == (1.0, 1.0)


def test_the_scaled_stage_integrates_the_scaled_orifices(nominal):
    stage = PilotStage(nominal)
    scaled = stage.with_flow_gains(0.9, 1.15)
    exact = PilotStage(_valve(nominal, 0.9, 1.15))
    for pilot, duties in ((1.0, (1.0, 0.0)), (3.0, (0.4, 0.0)), (3.0, (0.0, 1.0)),
                          (0.5, (0.0, 0.3))):
        assert scaled.advance(pilot, 0.0, 0.0, *duties) == pytest.approx(
            exact.advance(pilot, 0.0, 0.0, *duties), abs=1e-12)
    # the tables to first order in C_d A: within 3 % of the stage built from the valve
    for pilot in (0.5, 2.0, 4.5):
        for got, want in zip(scaled.capacity(pilot), exact.capacity(pilot)):
            assert got == pytest.approx(want, rel=0.03)
        assert scaled.duty_for_increment(pilot, 0.2) == pytest.approx(
            exact.duty_for_increment(pilot, 0.2), rel=0.03)
    assert stage.with_flow_gains(1.0, 1.0) is stage


def test_the_mpc_learns_the_gains_the_estimate_shows_and_its_kernels_agree(nominal):
    law = _law(nominal)
    mpc = law.controller.mpc
    stage = mpc.pilot
    # estimates whose pilot moves 1.2 times what the file's stage says for the duties
    # the MPC applied (the relay's dead band: the chamber far from the pilot's side)
    pilot = 2.0
    a_s = a_e = 0.0
    for k in range(40):
        result = mpc.step(PilotEstimate(pilot, pilot - 0.01, 0.0, a_s, a_e, pilot, 0.0),
                          3.0 if k % 2 == 0 else 1.0)
        model, a_s, a_e = stage.advance(pilot, a_s, a_e, *duties_from_u(result.u, 0.1))
        pilot += 1.2 * (model - pilot)
    assert mpc.flow_gains[0] == pytest.approx(1.2, abs=0.041)
    assert mpc.flow_gains[1] == pytest.approx(1.2, abs=0.041)
    # the compiled kernels and the Python methods plan alike on the scaled stage
    plant = _valve(nominal, 0.92, 1.12)
    commands = []
    for compiled in (True, False):
        law = _law(plant)
        law.controller.mpc._apply_flow_gains((0.92, 1.12))
        law.controller.mpc.compiled = law.controller.mpc.compiled and compiled
        rec, _e, _pp = _run(plant, law)
        commands.append(rec.u)
    assert np.allclose(commands[0], commands[1], atol=1e-9)
