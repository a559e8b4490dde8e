"""The relay-chamber model's saturated step through the push rod's stroke end (doc/mpc.md 12.8).

The identified charge time constant drops from 0.38 s to 0.06 s within 5 mbar at 0.49 bar
(the push rod reaches full stroke and the chamber's volume stops growing). A fully open
inlet's one-sample step taken with the time constant at the sample's start sees nothing of
that; ``travel_matched_lag`` makes the step the chamber's travel through the schedule.
"""

from dataclasses import replace

import pytest

from airbrake_ros.core.models.pilot_relay import RelayChamberModel
from airbrake_ros.system.pilot_relay_files import load_pilot_relay


@pytest.fixture(scope="module")
def relay():
    return load_pilot_relay("plant.yaml", "relay_chamber_identified.yaml")[1]


def _saturated_charge(model, pb, substeps):
    """One sample with the inlet fully open (the pilot far above the chamber)."""
    return model.step(pb, pb + 3.0, pb + 3.0, substeps)


@pytest.mark.parametrize("start_bar", [0.47, 0.48, 0.485, 0.49])
def test_a_saturated_charge_through_the_stroke_end_travels_as_the_fine_integration(
        relay, start_bar):
    matched = RelayChamberModel(relay)
    at_start = RelayChamberModel(replace(relay, travel_matched_lag=False))
    fine = _saturated_charge(at_start, start_bar, 400)   # 25 us sub-steps: the reference
    assert fine > 0.495, "the sample crosses the stroke end"
    assert _saturated_charge(matched, start_bar, 1) == pytest.approx(fine, abs=2e-3)
    # the time constant at the start misses most of the crossing (0.04-0.1 bar short)
    assert fine - _saturated_charge(at_start, start_bar, 1) > 0.03


@pytest.mark.parametrize("start_bar", [0.44, 0.485, 0.6])
def test_a_saturated_exhaust_through_the_stroke_end_slows_down(relay, start_bar):
    matched = RelayChamberModel(relay)
    at_start = RelayChamberModel(replace(relay, travel_matched_lag=False))
    fine = at_start.step(start_bar, 0.0, 0.0, 400)
    assert matched.step(start_bar, 0.0, 0.0, 1) == pytest.approx(fine, abs=2e-3)


def test_where_the_schedule_is_flat_and_in_the_band_nothing_changes(relay):
    matched = RelayChamberModel(relay)
    at_start = RelayChamberModel(replace(relay, travel_matched_lag=False))
    for pb in (1.0, 2.0, 3.0):
        # saturated: the schedule changes by < 2 % over the sample's travel
        assert _saturated_charge(matched, pb, 1) == pytest.approx(
            _saturated_charge(at_start, pb, 1), rel=0.02, abs=2e-3)
    for pb, lead in ((0.48, 0.3), (0.5, 0.05), (2.0, 0.5)):
        # a port in its proportional band: the lag at the sample's start, as before
        assert matched.step(pb, pb + lead, pb + lead, 1) == at_start.step(
            pb, pb + lead, pb + lead, 1)


def test_the_charge_lag_scales_with_the_supply_by_the_inlets_orifice_flow(relay):
    valve = load_pilot_relay("plant.yaml", "relay_chamber_identified.yaml")[0]
    assert relay.identified_supply_gauge_bar == pytest.approx(5.8)
    assert relay.at_supply(valve, 5.8) is relay
    assert replace(relay, identified_supply_gauge_bar=0.0).at_supply(valve, 7.0).\
        charge_time_constants_s == relay.charge_time_constants_s
    higher = relay.at_supply(valve, 7.0)
    atm_bar = valve.atmospheric_pressure_pa / 1e5
    choked = (5.8 + atm_bar) / (7.0 + atm_bar)   # a choked inlet: the supply's ratio
    for point, tau, scaled in zip(relay.design_points_bar, relay.charge_time_constants_s,
                                  higher.charge_time_constants_s):
        if point <= 2.5:      # chamber / supply below the critical ratio at both supplies
            assert scaled == pytest.approx(tau * choked, rel=1e-9)
        elif point >= 3.0:    # subsonic from 5.8 bar: the 7 bar supply gains more
            assert scaled < tau * choked
    assert higher.exhaust_time_constants_s == relay.exhaust_time_constants_s
    assert higher.charge_deadband_bar == relay.charge_deadband_bar
    lower = relay.at_supply(valve, 5.0)
    assert all(s >= t for s, t in zip(lower.charge_time_constants_s,
                                      relay.charge_time_constants_s))
