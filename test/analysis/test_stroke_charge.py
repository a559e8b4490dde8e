"""Issue 11: the 0 -> 1 bar charge through the push rod's stroke on the twin (doc/mpc.md 12.8).

The charge crosses the stroke's end (0.49 bar), where the chamber's lag drops from 0.38 s to
0.06 s: the MPC must take the pilot's lead away before the chamber gets there. With the
saturated step of its model taken at the sample's start it saw the crossing a sample late
and overshot 2.6 % (0.026 bar); with the step matched to the chamber's travel
(``travel_matched_lag``) the charge stays within the goal (at most 2 % and 0.05 bar).
"""

from dataclasses import replace

import pytest

from airbrake_ros.analysis import comparison
from airbrake_ros.analysis import record as experiment
from airbrake_ros.core.closed_loop import simulate
from airbrake_ros.core.control.designs import pilot_relay_controller
from airbrake_ros.core.control.pilot_kalman import PilotKalmanParameters
from airbrake_ros.core.control.pilot_mpc import PilotMpcParameters
from airbrake_ros.core.parameters import load
from airbrake_ros.core.plant import PlantParameters
from airbrake_ros.core.units import PA_PER_BAR
from airbrake_ros.system import config as config_files
from airbrake_ros.system.pilot_relay_files import load_pilot_relay

STEP_AT_S = 0.3


@pytest.fixture(scope="module")
def nominal():
    return load(PlantParameters, [config_files.path("plant.yaml")], "plant_sim")


def _charge(plant, travel_matched_lag=True, supply_corrected=True, speed_learning=False):
    """The one 0 -> 1 bar step of the shipped GS-MPC (config/gs_mpc.yaml) on ``plant``,
    the controller built for its supply pressure (as the nodes measure it); without the
    chamber speed the MPC learns unless ``speed_learning`` (doc/mpc.md 12.9,
    test_chamber_speed.py): the table as it is."""
    files = [config_files.path("gs_mpc.yaml")]
    valve, relay, _v, _r = load_pilot_relay("plant.yaml", "relay_chamber_identified.yaml")
    relay = replace(relay, travel_matched_lag=travel_matched_lag)
    if not supply_corrected:
        relay = replace(relay, identified_supply_gauge_bar=0.0)
    mpc = load(PilotMpcParameters, files, "gs_mpc")
    if not speed_learning:
        mpc = replace(mpc, speed_learning_prior_bar=0.0)
    gs = pilot_relay_controller(
        valve, relay,
        mpc,
        load(PilotKalmanParameters, files, "kalman_estimator"),
        supply_gauge_pa=plant.supply_pressure_gauge_pa)
    law = comparison.PreviewingLaw(gs, gs.mpc.P)
    rec = simulate(plant, law, lambda t: PA_PER_BAR if t >= STEP_AT_S else 0.0, 0.8,
                   reference_preview_samples=law.preview_samples)
    (step,) = [m for m in experiment.analyse(rec, plant) if m.direction == "charge"]
    assert step.target_bar == pytest.approx(1.0)
    return step


def test_the_charge_into_the_stroke_region_overshoots_within_the_goal(nominal):
    step = _charge(nominal)
    # measured 0.0 % (no overshoot); the goal: at most 2 % and 0.05 bar
    assert step.overshoot_percent <= 1.0
    assert step.overshoot_bar <= 0.01
    assert step.rise_time_ratio_to_bound <= 1.25          # measured 1.157


def test_without_the_travel_matched_step_it_overshoots(nominal):
    step = _charge(nominal, travel_matched_lag=False)
    assert step.overshoot_percent > 2.0                   # measured 2.6 %


def test_a_chamber_a_quarter_smaller_overshoots_less_than_before(nominal):
    small = comparison.Variant("chamber -25 %", chamber_volume_factor=0.75).plant(nominal)
    after = _charge(small)
    before = _charge(small, travel_matched_lag=False)
    # measured 6.1 % after, 9.9 % before
    assert after.overshoot_percent <= 7.0
    assert before.overshoot_percent - after.overshoot_percent >= 2.0


@pytest.mark.parametrize("supply_bar, bound_percent", [
    (7.0, 2.0),    # measured 0.6 % (5.9 % with the 5.8 bar table as it is)
    (5.0, 4.0),    # measured 2.6 % (0.0 % uncorrected); the robustness goal is 5 %
])
def test_at_another_supply_the_charge_stays_within_the_robustness_goal(
        nominal, supply_bar, bound_percent):
    plant = comparison.Variant("supply", supply_gauge_bar=supply_bar).plant(nominal)
    assert _charge(plant).overshoot_percent <= bound_percent


def test_at_a_higher_supply_the_uncorrected_table_overshoots(nominal):
    """The inlet fills faster from a 7 bar supply than the 5.8 bar table says: the MPC
    takes the lead away too late unless the charge lag is scaled to the supply."""
    plant = comparison.Variant("supply 7 bar", supply_gauge_bar=7.0).plant(nominal)
    assert _charge(plant, supply_corrected=False).overshoot_percent > 4.0
