"""``bag_player`` over DDS: timing, rate, selection, remapping, offset/duration, loop,
/clock, recorded QoS offered again; bad bags end with one line and exit 1."""

from __future__ import annotations

import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
import yaml
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from rclpy.serialization import serialize_message
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import FluidPressure
from std_msgs.msg import String

from airbrake_ros.bag.writer import BagWriter
from airbrake_ros.interface import topics

BIN = Path(sys.executable).parent
T0 = 1_700_000_000_000_000_000
MS = 1_000_000
LATCHED = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE,
                     durability=DurabilityPolicy.TRANSIENT_LOCAL)


def make_bag(path: Path) -> Path:
    """/p: 50 samples 20 ms apart (values 0..49); /s: one latched string; /clock."""
    with BagWriter(path) as w:
        w.add_topic("/p", "sensor_msgs/msg/FluidPressure",
                    [QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)])
        w.add_topic("/s", "std_msgs/msg/String", [LATCHED])
        w.add_topic(topics.CLOCK, "rosgraph_msgs/msg/Clock")
        w.write("/s", serialize_message(String(data="hello")), T0)
        for i in range(50):
            t = T0 + i * 20 * MS
            msg = FluidPressure(fluid_pressure=float(i))
            msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(t, 1_000_000_000)
            w.write("/p", serialize_message(msg), t)
            w.write(topics.CLOCK, serialize_message(Clock()), t)
    return path


def player(bag, *params):
    args = [str(BIN / "bag_player"), "--ros-args", "-p", f"bag_path:={bag}"]
    for p in params:
        args += ["-p", p]
    return subprocess.Popen(args, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


class Listener:
    def __init__(self, subscriptions: dict):
        import rclpy
        from rclpy.context import Context
        from rclpy.executors import SingleThreadedExecutor

        self.rclpy = rclpy
        self.context = Context()
        rclpy.init(context=self.context)
        self.node = rclpy.create_node("player_test", context=self.context)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        self.got = {t: [] for t in subscriptions}
        for topic, (msg_type, qos) in subscriptions.items():
            self.node.create_subscription(
                msg_type, topic,
                lambda m, t=topic: self.got[t].append((time.monotonic(), m)), qos)

    def spin_until(self, predicate, timeout):
        deadline = time.monotonic() + timeout
        while not predicate():
            assert time.monotonic() < deadline, {t: len(v) for t, v in self.got.items()}
            self.executor.spin_once(timeout_sec=0.01)

    def close(self):
        self.executor.shutdown()
        self.node.destroy_node()
        self.rclpy.shutdown(context=self.context)


def test_plays_with_timing_rate_remap_clock_and_qos(tmp_path, ros_domain_id):
    bag = make_bag(tmp_path / "b")
    listener = Listener({"/pp": (FluidPressure, 100), "/s": (String, LATCHED),
                         topics.CLOCK: (Clock, 100)})
    proc = player(bag, "rate:=2.0", "remap:=['/p:=/pp']", "publish_clock:=true",
                  "clock_period_s:=0.1", "wait_for_subscribers:=1", "delay_s:=0.3")
    try:
        listener.spin_until(lambda: len(listener.got["/pp"]) == 50, 20)
        info = listener.node.get_publishers_info_by_topic("/s")
        assert info and info[0].qos_profile.durability == DurabilityPolicy.TRANSIENT_LOCAL
        assert listener.node.get_publishers_info_by_topic("/p") == []  # remapped
        out, err = proc.communicate(timeout=20)
    finally:
        listener.close()
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 0, err
    got = listener.got["/pp"]
    assert [m.fluid_pressure for _, m in got] == [float(i) for i in range(50)]
    span = got[-1][0] - got[0][0]
    assert 0.49 - 0.1 < span < 0.49 + 0.15  # 0.98 s of bag time at rate 2
    assert [m.data for _, m in listener.got["/s"]] == ["hello"]
    clock = [m.clock.sec * 10**9 + m.clock.nanosec for _, m in listener.got[topics.CLOCK]]
    # only the player's ticks: bag time on a 0.1 s grid (the recorded /clock is not played)
    assert len(clock) >= 8 and clock == sorted(clock)
    assert all((c - T0) % (100 * MS) == 0 for c in clock) and clock[-1] == T0 + 900 * MS


def test_offset_duration_selection_and_loop(tmp_path, ros_domain_id):
    bag = make_bag(tmp_path / "b")
    listener = Listener({"/p": (FluidPressure, 100), "/s": (String, LATCHED)})
    proc = player(bag, "start_offset_s:=0.5", "duration_s:=0.2", "topics:=['/p']",
                  "loop:=true", "wait_for_subscribers:=1")
    try:
        listener.spin_until(lambda: len(listener.got["/p"]) >= 25, 20)
        proc.send_signal(signal.SIGINT)
        out, err = proc.communicate(timeout=20)
        listener.executor.spin_once(timeout_sec=0.2)
    finally:
        listener.close()
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 0, err
    assert "Traceback" not in err
    values = [m.fluid_pressure for _, m in listener.got["/p"]]
    assert values[:20] == [float(i) for i in range(25, 35)] * 2  # [0.5 s, 0.7 s), again
    assert listener.got["/s"] == []  # not selected


def _truncated(tmp_path):
    bag = make_bag(tmp_path / "t")
    mcap = bag / "t_0.mcap"
    mcap.write_bytes(mcap.read_bytes()[:-100])
    return bag


def _empty(tmp_path):
    with BagWriter(tmp_path / "e") as w:
        w.add_topic("/p", "sensor_msgs/msg/FluidPressure")
    return tmp_path / "e"


def _unknown_type(tmp_path):
    with BagWriter(tmp_path / "u") as w:
        w.add_topic("/thing", "nope_msgs/msg/Thing", message_definition_text="float64 x\n")
        w.write("/thing", b"\x00\x01\x00\x00" + b"\x00" * 8, T0)
        w.add_topic("/p", "sensor_msgs/msg/FluidPressure")
        w.write("/p", serialize_message(FluidPressure()), T0 + 1)
    return tmp_path / "u"


def _bad_metadata(tmp_path):
    bag = make_bag(tmp_path / "m")
    meta = bag / "metadata.yaml"
    doc = yaml.safe_load(meta.read_text())
    doc["rosbag2_bagfile_information"]["topics_with_message_count"][0]["topic_metadata"][
        "type"] = "sensor_msgs/msg/Temperature"
    meta.write_text(yaml.safe_dump(doc))
    return bag


@pytest.mark.parametrize("make,expect", [
    (lambda p: p / "missing", "does not exist"),
    (_truncated, "truncated"),
    (_empty, "holds no messages"),
    (_unknown_type, "nope_msgs"),
    (_bad_metadata, "disagree"),
])
def test_bad_bags_end_with_one_line_and_exit_1(tmp_path, ros_domain_id, make, expect):
    bag = make(tmp_path)
    result = subprocess.run([str(BIN / "bag_player"), "--ros-args", "-p",
                             f"bag_path:={bag}"], capture_output=True, text=True,
                            timeout=30)
    assert result.returncode == 1, result.stderr
    last = result.stderr.strip().splitlines()[-1]
    assert last.startswith("error: ") and expect in last, result.stderr
    assert "Traceback" not in result.stderr


def test_unknown_type_can_be_left_out_and_parameters_are_checked(tmp_path, ros_domain_id):
    bag = _unknown_type(tmp_path)
    ok = subprocess.run([str(BIN / "bag_player"), "--ros-args", "-p", f"bag_path:={bag}",
                         "-p", "exclude_regex:=^/thing$", "-p", "linger_s:=0.0"],
                        capture_output=True, text=True, timeout=30)
    assert ok.returncode == 0, ok.stderr
    bad = subprocess.run([str(BIN / "bag_player"), "--ros-args", "-p", "rate:=0.0"],
                         capture_output=True, text=True, timeout=30)
    assert bad.returncode == 2 and "rate" in bad.stderr and "Traceback" not in bad.stderr
