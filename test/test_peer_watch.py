"""PeerWatch's own deadline check (doc/performance.md section 7: DDS's deadline event is no
longer taken): a promising publisher that falls silent is reported its silence (the
promised 30 ms; a controller's watch of the samples SILENCE_S, 2.5 periods) after its
last message, not on a coarser grid, so within three periods of the fault; once per
silence without a message it is counted, a message resumes it, a
message waiting in the queue of a node that is itself late is no silence, and a watch
whose check is off (lockstep) says nothing."""

import time

import pytest


@pytest.fixture
def node(private_node):
    return private_node


def _watch_and_publisher(node, **kwargs):
    from sensor_msgs.msg import FluidPressure

    from airbrake_ros.ros.qos import PROMISED_QOS, PeerWatch

    events = []     # the deadline's (liveliness comes from DDS, not checked here)
    watch = PeerWatch(node, "brake/chamber_pressure", FluidPressure,
                      on_change=lambda e: e in ("silent", "resumed") and events.append(e),
                      **kwargs)
    pub = node.create_publisher(FluidPressure, "brake/chamber_pressure", PROMISED_QOS)
    return watch, pub, events, FluidPressure


def _spin_until(node, cond, timeout_s=10.0):
    from rclpy.executors import SingleThreadedExecutor

    executor = SingleThreadedExecutor(context=node.context)
    executor.add_node(node)
    deadline = time.monotonic() + timeout_s
    try:
        while not cond():
            assert time.monotonic() < deadline, "timed out"
            executor.spin_once(timeout_sec=0.005)
    finally:
        executor.remove_node(node)
        executor.shutdown()


def _spin_for(node, seconds):
    end = time.monotonic() + seconds
    _spin_until(node, lambda: time.monotonic() >= end, seconds + 5.0)


def test_silence_is_counted_per_deadline_and_a_message_resumes(node):
    from airbrake_ros.ros.qos import LIVENESS_PERIOD_S

    watch, pub, events, msg_type = _watch_and_publisher(node)
    _spin_until(node, lambda: pub.get_subscription_count() > 0)
    pub.publish(msg_type())
    _spin_until(node, lambda: watch._last_message_ns is not None)
    assert not watch.silent and watch.deadlines_missed == 0
    t0 = time.monotonic()
    _spin_until(node, lambda: watch.silent)
    assert time.monotonic() - t0 >= LIVENESS_PERIOD_S * 0.9 and events == ["silent"]
    _spin_until(node, lambda: watch.deadlines_missed >= 3)     # one per deadline passed
    assert events == ["silent"]
    pub.publish(msg_type())
    _spin_until(node, lambda: not watch.silent)
    assert events == ["silent", "resumed"]


def test_a_waiting_message_is_no_silence_and_a_watch_off_says_nothing(node):
    watch, pub, events, msg_type = _watch_and_publisher(node)
    _spin_until(node, lambda: pub.get_subscription_count() > 0)
    pub.publish(msg_type())
    _spin_until(node, lambda: watch._last_message_ns is not None)
    time.sleep(0.05)               # this node late: nothing spun, a message waits
    pub.publish(msg_type())
    time.sleep(0.01)               # delivered into the watch's queue
    watch._check_deadline()        # the check comes first: it takes what waits
    assert not watch.silent and watch.deadlines_missed == 0 and events == []
    watch.check_deadline(False)    # lockstep: no wall-clock deadline
    _spin_for(node, 0.2)
    assert not watch.silent and events == []


def test_silence_is_reported_from_the_last_message_within_three_periods(node):
    """The silence counts from the last message itself (a deadline per message), so a
    fault just after a message is seen 2.5 periods later (a controller's watch of the
    samples); the 10 ms check of a 30 ms age saw it 30-40 ms after the last message (a
    killed valve side 31-34 ms after the fault). The earliest of five silences is
    asserted (a loaded machine may delay any one)."""
    from airbrake_ros.ros.qos import LIVENESS_PERIOD_S, SILENCE_S

    watch, pub, _events, msg_type = _watch_and_publisher(node, silence_s=SILENCE_S)
    seen_at = []
    watch._on_change = lambda e: e == "silent" and seen_at.append(time.monotonic_ns())
    _spin_until(node, lambda: pub.get_subscription_count() > 0)
    delays = []
    for _ in range(5):
        for _period in range(3):          # a live peer first: no silence meanwhile
            pub.publish(msg_type())
            _spin_for(node, 0.01)
        assert not watch.silent
        last = len(seen_at)
        _spin_until(node, lambda: len(seen_at) > last)
        delays.append((seen_at[-1] - watch._last_message_ns) * 1e-9)
        pub.publish(msg_type())
        _spin_until(node, lambda: not watch.silent)
    assert min(delays) >= SILENCE_S
    assert min(delays) < LIVENESS_PERIOD_S, delays
