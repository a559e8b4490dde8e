"""The fault campaign's verdicts (``runner/faults.py``: :func:`goals`, the table), on
made-up rows: which goal of issue 12 a row meets, misses, or to which it does not apply."""

from airbrake_ros.runner import faults


def _row(fault, **values):
    row = {"fault": fault, "situation": "hold", "envelope_bar": 5.8,
           "max_pressure_bar": 3.05, "recording": "complete", "silent_loss": 0,
           "recovered_s": 0.5}
    row.update(values)
    row["goals"] = faults.goals(row)
    return row


def test_an_interrupting_fault_must_be_detected_and_safe_within_three_periods():
    fast = _row("stop_controller", detection_ms=24.0, safe_state_ms=29.0,
                max_off_held_bar=0.01)
    slow = _row("stop_controller", detection_ms=31.0, safe_state_ms=45.0,
                max_off_held_bar=0.01)
    assert faults.missed(fast) == ""
    assert faults.missed(slow) == "detected, safe_state"


def test_a_dead_valve_side_has_no_safe_state_to_judge_but_must_be_detected():
    row = _row("kill_valve", detection_ms=28.0, safe_state_ms=None)
    assert row["goals"]["safe_state"] is None and row["goals"]["detected"] is True
    assert row["goals"]["held"] is None            # not a controller-side fault


def test_a_controller_side_fault_must_keep_what_the_chamber_held():
    held = _row("kill_controller", detection_ms=20.0, safe_state_ms=25.0,
                max_off_held_bar=0.19)
    lost = _row("kill_controller", detection_ms=20.0, safe_state_ms=25.0,
                max_off_held_bar=0.35)
    assert held["goals"]["held"] is True and lost["goals"]["held"] is False
    # where the loop goes on (a rogue sender), the fault-free run is the measure
    rogue = _row("second_full_supply", max_off_held_bar=0.9, max_off_baseline_bar=0.05,
                 foreign_rejected=200, foreign_seen=200)
    assert rogue["goals"]["held"] is True and rogue["goals"]["foreign"] is True
    applied = _row("second_full_supply", max_off_baseline_bar=0.4, foreign_rejected=150,
                   foreign_seen=200)
    assert applied["goals"]["foreign"] is False and applied["goals"]["held"] is False
    unseen = _row("flood", max_off_baseline_bar=0.01, foreign_rejected=0, foreign_seen=900)
    assert unseen["goals"]["foreign"] is False     # the valve side never judged them


def test_in_a_step_the_hold_keeps_the_pressure_it_began_with():
    """Mid-step the chamber goes on at the step's rate until the fault is detected (0.4
    bar in 25 ms of a charge); the hold is judged from where it began."""
    kept = _row("kill_controller", situation="step", detection_ms=24.0, safe_state_ms=25.0,
                max_off_held_bar=0.45, max_off_hold_start_bar=0.03)
    drifted = _row("stop_controller", situation="step", detection_ms=24.0,
                   safe_state_ms=25.0, max_off_held_bar=0.45, max_off_hold_start_bar=0.25)
    assert kept["goals"]["held"] is True and drifted["goals"]["held"] is False
    never_held = _row("kill_controller", situation="step", detection_ms=24.0,
                      safe_state_ms=None, max_off_held_bar=0.1)
    assert never_held["goals"]["held"] is False


def test_every_rogue_command_rejected_by_name_is_foreign_met_whatever_the_chamber_did():
    """The valve side rejected all the probe saw: none was applied, even if the chamber
    left the band of the fault-free runs (the load: the owner's commands late); the
    chamber's distance stays the measure of ``held``."""
    late_owner = _row("second_full_supply", max_off_baseline_bar=0.4, foreign_rejected=200,
                      foreign_seen=200)
    assert late_owner["goals"]["foreign"] is True and late_owner["goals"]["held"] is False
    lost_between = _row("flood", max_off_baseline_bar=0.05, foreign_rejected=800,
                        foreign_seen=900)
    assert lost_between["goals"]["foreign"] is True    # within the band: none applied


def test_the_baseline_is_the_band_of_the_fault_free_runs():
    """A chamber between the lowest and the highest fault-free run is 0 off; outside, its
    distance from the nearer edge (one run alone would call the others' overshoot a
    distance)."""
    class _Bench:
        t_start = 100.0
    runs = [[(s * 0.01, 3.0 + (1.0 if s >= 10 else 0.0) + 0.1 * k * (s >= 10))
             for s in range(40)] for k in range(3)]          # 4.0, 4.1, 4.2 bar after 0.1 s
    inside = [(100.0 + s * 0.01 + 0.001, 4.15 if s >= 10 else 3.0) for s in range(40)]
    assert faults._off_baseline(_Bench, inside, 100.0, runs) == 0.0
    assert faults._off_baseline(_Bench, inside, 100.0, runs[:1]) == 0.15
    above = [(t, p + 0.2 if p > 4.0 else p) for t, p in inside]
    assert faults._off_baseline(_Bench, above, 100.0, runs) == 0.15


def test_a_false_trip_is_a_hold_in_a_fault_free_stretch():
    snap = {"states": [(t * 0.01, m) for t, m in enumerate([0, 0, 1, 1, 0, 0, 1, 0, 0])]}
    assert faults._holds_before(snap, 0.0, 1.0) == 2
    assert faults._holds_before(snap, 0.0, 0.05) == 1


def test_above_the_envelope_an_uncounted_loss_or_no_recovery_is_a_miss():
    row = _row("none", max_pressure_bar=5.9, silent_loss=12, recovered_s=None)
    assert faults.missed(row) == "envelope, losses, recovered"
    assert _row("kill_recorder")["goals"]["recovered"] is None


def test_the_table_has_a_row_per_fault_and_names_what_it_misses():
    rows = [_row("stop_controller", detection_ms=31.0, safe_state_ms=45.0,
                 max_off_held_bar=0.01),
            {"fault": "network_partition", "situation": "hold",
             "note": "network namespaces not permitted here (`ip netns add`: denied)"}]
    table = faults.markdown(rows).splitlines()
    assert len(table) == 2 + len(rows)
    assert "detected, safe_state" in table[2]
    assert "not permitted" in table[3] and table[3].count("|") == len(faults.COLUMNS) + 1


def test_every_fault_has_a_detector_or_is_the_baseline_or_the_recorder():
    for fault in faults.FAULTS:
        assert fault in faults.DETECTED_BY or fault in ("none", "kill_recorder")
    for bench, names in faults.BENCH_FAULTS.items():
        assert set(names) <= set(faults.FAULTS), bench


def test_where_namespaces_are_not_permitted_the_partition_row_says_so(tmp_path,
                                                                       monkeypatch):
    from airbrake_ros.runner import partition
    monkeypatch.setattr(partition, "ip", _refuse)
    row = faults.run_row("network_partition", "hold", tmp_path, 1, log=lambda m: None)
    assert row["note"].startswith("network namespaces not permitted here")
    assert "Operation not permitted" in row["note"]


def _refuse(*args, check=True):
    import subprocess
    raise subprocess.CalledProcessError(1, ["ip", *args],
                                        stderr="mount --make-shared /run/netns failed: "
                                               "Operation not permitted")
