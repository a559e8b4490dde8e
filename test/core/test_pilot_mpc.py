"""The pilot-relay MPC's reference preview at hold ends and its learnt relay dead band."""

from dataclasses import replace

import pytest

from airbrake_ros.core.control.designs import build_pilot_relay
from airbrake_ros.core.control.pilot_kalman import PilotEstimate
from airbrake_ros.core.control.pilot_mpc import PilotMpc, PilotMpcParameters
from airbrake_ros.system.pilot_relay_files import load_pilot_relay


@pytest.fixture(scope="module")
def models():
    valve, relay, _v, _r = load_pilot_relay("plant.yaml", "relay_chamber_identified.yaml")
    return build_pilot_relay(valve, relay)


def _at_rest(pilot_bar: float, chamber_bar: float) -> PilotEstimate:
    return PilotEstimate(pilot_bar, chamber_bar, 0.0, 0.0, 0.0, chamber_bar, 0.0)


@pytest.mark.parametrize("lead, shown", [(0, False), (1, True), (3, True)])
def test_a_holds_end_is_previewed_only_within_the_configured_samples(models, lead, shown):
    stage, chamber = models
    mpc = PilotMpc(stage, chamber, PilotMpcParameters(hold_end_preview_samples=lead))
    mpc.step(_at_rest(2.02, 2.0), 2.0, [2.0] * mpc.P)       # the reference holds
    # the reference steps at the next sample: the preview's first value
    r = mpc.horizon_reference(2.0, [3.0] * mpc.P)
    assert (r[0] == 3.0) is shown
    assert r == ([3.0] * mpc.P if shown else [2.0] * mpc.P)
    # it steps in three samples: only a preview of three samples or more shows it
    r3 = mpc.horizon_reference(2.0, [2.0, 2.0] + [3.0] * (mpc.P - 2))
    assert (r3[2] == 3.0) is (lead >= 3)
    # a moving reference (not a hold) is always previewed in full
    mpc.step(_at_rest(2.02, 2.0), 2.1, [2.2] * mpc.P)
    assert mpc.horizon_reference(2.2, [2.3] * mpc.P) == [2.3] * mpc.P


def test_rests_outside_the_modelled_dead_band_widen_it_and_only_the_mpcs(models):
    stage, chamber = models
    identified = (chamber.charge_deadband, chamber.exhaust_deadband)
    params = PilotMpcParameters(rest_learning_rate=0.5, rest_learning_after_samples=5)
    mpc = PilotMpc(stage, chamber, params)
    # the chamber rests 0.035 bar below the pilot (the model says it creeps up to 0.021)
    for _ in range(30):
        mpc.step(_at_rest(2.035, 2.0), 2.0, [2.0] * mpc.P)
    assert mpc.chamber.charge_deadband == pytest.approx(0.035, abs=1e-4)
    assert mpc.chamber.exhaust_deadband == identified[1]
    # the estimator's model (the one given) keeps the identified band
    assert (chamber.charge_deadband, chamber.exhaust_deadband) == identified
    # a rest inside the band says nothing: the band is not narrowed
    for _ in range(30):
        mpc.step(_at_rest(2.005, 2.0), 2.0, [2.0] * mpc.P)
    assert mpc.chamber.charge_deadband == pytest.approx(0.035, abs=1e-4)
    # above the pilot: the exhaust side; beyond the limit: not learnt at all
    for _ in range(30):
        mpc.step(_at_rest(1.97, 2.0), 2.0, [2.0] * mpc.P)
    assert mpc.chamber.exhaust_deadband == pytest.approx(0.03, abs=1e-4)
    for _ in range(30):
        mpc.step(_at_rest(1.8, 2.0), 2.0, [2.0] * mpc.P)
    assert mpc.chamber.exhaust_deadband == pytest.approx(0.03, abs=1e-4)
    # the landing goal follows the learnt band: the pilot goes to r + the band
    mpc.reset()
    assert (mpc.chamber.charge_deadband, mpc.chamber.exhaust_deadband) == identified


def test_no_rest_is_learnt_while_the_chamber_moves_or_the_reference_just_changed(models):
    stage, chamber = models
    params = PilotMpcParameters(rest_learning_rate=0.5, rest_learning_after_samples=10)
    mpc = PilotMpc(stage, chamber, params)
    identified = mpc.chamber.charge_deadband
    for k in range(40):                 # the chamber still rising 0.1 bar/s
        mpc.step(_at_rest(2.035, 2.0 + 0.001 * k), 2.04, [2.04] * mpc.P)
    assert mpc.chamber.charge_deadband == identified
    for k in range(9):                  # at rest, but the reference held only 9 samples
        mpc.step(_at_rest(2.035, 2.0), 2.0, [2.0] * mpc.P)
    assert mpc.chamber.charge_deadband == identified
    off = PilotMpc(stage, chamber, replace(params, rest_learning_rate=0.0))
    assert off.chamber is chamber
