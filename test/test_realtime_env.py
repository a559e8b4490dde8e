"""system/realtime.from_environment: AIRBRAKE_RT_PRIORITY asks a node for SCHED_FIFO and
locked memory, and the node says in one line what it got or why not."""

from airbrake_ros.system import realtime


def test_nothing_asked_nothing_done():
    assert realtime.from_environment({}) is None
    assert realtime.from_environment({realtime.RT_PRIORITY_ENV: "0"}) is None


def test_a_bad_value_is_named_and_scheduling_stays_normal():
    for value in ("fast", "150", "-3"):
        note = realtime.from_environment({realtime.RT_PRIORITY_ENV: value})
        assert value in note and "normal scheduling" in note


def test_what_is_not_permitted_is_said_in_one_line(monkeypatch):
    monkeypatch.setattr(realtime, "set_realtime_priority",
                        lambda p: f"SCHED_FIFO {p} not available (EPERM); normal scheduling")
    monkeypatch.setattr(realtime, "lock_memory", lambda: "memory not locked (ENOMEM)")
    note = realtime.from_environment({realtime.RT_PRIORITY_ENV: "40"})
    assert "\n" not in note
    assert "SCHED_FIFO 40 not available" in note and "memory not locked" in note


def test_granted_says_so(monkeypatch):
    monkeypatch.setattr(realtime, "set_realtime_priority", lambda p: None)
    monkeypatch.setattr(realtime, "lock_memory", lambda: None)
    assert realtime.from_environment({realtime.RT_PRIORITY_ENV: "40"}) == \
        "realtime: SCHED_FIFO 40, memory locked"
