"""Messages lost before they reach the recorder (issue 12, section 2): DDS's message-lost
event counted per topic, reported at once, written into the bag, and the bench refuses
the experiment."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from airbrake_ros.bag.reader import load_metadata, read_messages

BIN = Path(sys.executable).parent
SENT = 2000


@pytest.fixture
def domain(monkeypatch):
    """This file's ROS domain: 138 or 139."""
    domain = 138 + int(time.monotonic_ns() // 1000) % 2
    monkeypatch.setenv("ROS_DOMAIN_ID", str(domain))
    monkeypatch.setenv("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    return domain


def test_messages_lost_on_the_way_are_counted_reported_and_stored(tmp_path, domain):
    """A publisher that keeps only its last 5 messages sends 2000 of 10 kB while the
    recorder stands still (SIGSTOP): more than the transport buffers, so DDS cannot
    deliver most of them again, and tells the recorder."""
    import rclpy
    from diagnostic_msgs.msg import DiagnosticArray
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
    from std_msgs.msg import UInt8MultiArray

    bag = tmp_path / "bag"
    proc = subprocess.Popen(
        [str(BIN / "mcap_recorder"), "--ros-args", "-p", f"output_directory:={bag}",
         "-p", "topic_regex:=^/lossy_test$", "-p", "discovery_period_s:=0.1",
         "-p", "diagnostics_period_s:=0.2"],
        stdout=subprocess.PIPE, stderr=subprocess.STDOUT, process_group=0)
    context = rclpy.Context()
    rclpy.init(args=[], context=context)
    node = rclpy.create_node("lossy_publisher", context=context)
    executor = SingleThreadedExecutor(context=context)
    executor.add_node(node)
    statuses = []
    node.create_subscription(DiagnosticArray, "/diagnostics", lambda m: statuses.extend(
        s for s in m.status if s.name.startswith("mcap_recorder")), 100)
    qos = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=5,
                     reliability=ReliabilityPolicy.RELIABLE,
                     durability=DurabilityPolicy.VOLATILE)
    pub = node.create_publisher(UInt8MultiArray, "/lossy_test", qos)

    def spin_until(cond, timeout=20.0):
        deadline = time.monotonic() + timeout
        while not cond():
            assert time.monotonic() < deadline, "timed out"
            assert proc.poll() is None
            executor.spin_once(timeout_sec=0.02)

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
        node.destroy_node()
        context.try_shutdown()
        os.killpg(proc.pid, signal.SIGCONT)
        proc.send_signal(signal.SIGINT)
        proc.wait(15)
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
