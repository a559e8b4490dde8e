"""Messages lost before they reach the recorder (issue 12, section 2): DDS's message-lost
event counted per topic, reported at once, written into the bag, and the bench refuses
the experiment."""

from __future__ import annotations

import os
import signal
import time

import pytest
from dds_harness import TestNode, start_node, stop_processes

from airbrake_ros.bag.reader import load_metadata, read_messages

SENT = 2000


def test_messages_lost_on_the_way_are_counted_reported_and_stored(tmp_path, domain):
    """A publisher that keeps only its last 5 messages sends 2000 of 10 kB while the
    recorder stands still (SIGSTOP): more than the transport buffers, so DDS cannot
    deliver most of them again, and tells the recorder."""
    from diagnostic_msgs.msg import DiagnosticArray
    from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
    from std_msgs.msg import UInt8MultiArray

    bag = tmp_path / "bag"
    proc = start_node("mcap_recorder", "-p", f"output_directory:={bag}",
                      "-p", "topic_regex:=^/lossy_test$", "-p", "discovery_period_s:=0.1",
                      "-p", "diagnostics_period_s:=0.2")
    test = TestNode("lossy_publisher", [proc])
    node, spin_until = test.node, test.spin_until
    statuses = []
    node.create_subscription(DiagnosticArray, "/diagnostics", lambda m: statuses.extend(
        s for s in m.status if s.name.startswith("mcap_recorder")), 100)
    qos = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=5,
                     reliability=ReliabilityPolicy.RELIABLE,
                     durability=DurabilityPolicy.VOLATILE)
    pub = node.create_publisher(UInt8MultiArray, "/lossy_test", qos)

    def value(key):
        for s in reversed(statuses):
            for kv in s.values:
                if kv.key == key:
                    return kv.value
        return None

    try:
        spin_until(lambda: value("matched_publishers:/lossy_test") == "1")
        os.killpg(proc.pid, signal.SIGSTOP)
        payload = UInt8MultiArray(data=bytes(10_000))
        for _ in range(SENT):
            pub.publish(payload)
        time.sleep(0.5)
        os.killpg(proc.pid, signal.SIGCONT)
        spin_until(lambda: int(value("lost:/lossy_test") or 0) > 0)
        lost = int(value("lost:/lossy_test"))
        status = statuses[-1]
        assert status.level in (b"\x01", 1) and "lost before they reached" in status.message
    finally:
        test.close()
        stop_processes([proc], timeout_s=15)
    log = proc.stdout.read().decode()
    assert proc.returncode == 0, log
    custom = load_metadata(bag)["custom_data"]
    assert int(custom["recorder.lost_messages"]) >= lost > 0
    assert custom["recorder.lost_by_topic"].startswith("/lossy_test=")
    recorded = sum(1 for _ in read_messages(str(bag)))
    assert recorded + int(custom["recorder.lost_messages"]) <= SENT
    # airbrake bench refuses such a bag
    from airbrake_ros.runner.session import BenchError, check_recording
    with pytest.raises(BenchError, match="lost .* messages on the way"):
        check_recording(bag)
