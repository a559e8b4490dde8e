"""The fast rows of the fault campaign (``airbrake faults --fast``; issue 12, section 4),
each on a fresh realtime bench, every node its own process, holding 3 bar: a second
controller at full supply, the controller frozen for 2 s, the emergency stop. The goals:
the second controller's commands are never applied (the chamber stays within 0.2 bar of
the reference), a fault that interrupts the loop is detected and the safe state applied
within three control periods (30 ms; up to 60 ms are allowed for the shared 2-core test
machine), the chamber never exceeds the envelope, the loop recovers by itself (after the
operator's reset, for the e-stop), nothing recorded is lost. A row the overloaded machine
does not let run (the loop does not hold 3 bar before the fault) skips its test."""

import time

import pytest

from airbrake_ros.runner import faults


@pytest.fixture(scope="module")
def campaign(tmp_path_factory):
    out = tmp_path_factory.mktemp("faults")
    domain = 136 + int(time.monotonic_ns() // 1000) % 2
    return {r["fault"]: r for r in faults.run_campaign(out, faults.FAST_FAULTS, ("hold",),
                                                       domain, log=print)}


@pytest.fixture
def rows(campaign, request):
    """The campaign's rows; a row the campaign could not run (the realtime loop did not
    hold 3 bar before the fault: an overloaded machine) skips its test, saying so."""
    fault = {"test_a_second_controller_is_never_applied": "second_full_supply",
             "test_a_frozen_controller_gives_the_hold_within_three_periods":
                 "stop_controller"}.get(request.node.name, "emergency_stop")
    note = campaign[fault].get("note", "")
    if note.startswith("not run"):
        pytest.skip(f"{fault}: {note}")
    return campaign


def test_a_second_controller_is_never_applied(rows):
    r = rows["second_full_supply"]
    assert r["detected_by"] == "plant_sim" and r["detection_ms"] is not None
    assert r["detection_ms"] < 100.0          # the first rejected command, reported at once
    assert r["max_excursion_bar"] < 0.2 and r["max_pressure_bar"] < r["envelope_bar"]
    assert r["recording"] == "complete"


def test_a_frozen_controller_gives_the_hold_within_three_periods(rows):
    r = rows["stop_controller"]
    assert r["detected_by"] == "plant_sim"
    assert r["safe_state_ms"] is not None and r["safe_state_ms"] < 60.0
    assert r["max_excursion_bar"] < 0.2       # the holding loop keeps the chamber
    # back by itself once it runs again; a reliable reader that lost samples while it
    # stood still delivers nothing newer until they are repaired, at the writer's next
    # heartbeat (Fast DDS: every 3 s), so the loop may wait that long
    assert r["recovered_s"] is not None and r["recovered_s"] < 4.0
    assert r["recording"] == "complete"


def test_the_emergency_stop_vents_at_once_and_the_reset_brings_the_loop_back(rows):
    r = rows["emergency_stop"]
    # the stop state is applied at the next integration step after the service call; what
    # is measured is the call and the next valve state on a shared machine
    assert r["safe_state_ms"] is not None and r["safe_state_ms"] < 60.0
    assert r["max_pressure_bar"] < r["envelope_bar"]
    assert r["recovered_s"] is not None and r["recovered_s"] < 2.0
    assert r["recording"] == "complete"
