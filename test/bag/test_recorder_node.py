"""``mcap_recorder`` as a process over DDS: selection, QoS, splitting, diagnostics,
SIGKILL at any moment, a full disk, a shortened load test (the 60 s one is
``bench/bench_recorder_load.py``)."""

from __future__ import annotations

import importlib.util
import os
import resource
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from airbrake_ros.bag.reader import bag_info, bag_summary, read_messages
from airbrake_ros.interface import topics

BIN = Path(sys.executable).parent
REPO = Path(__file__).resolve().parents[2]


def _bench():
    spec = importlib.util.spec_from_file_location(
        "bench_recorder_load", REPO / "bench" / "bench_recorder_load.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


class Graph:
    """An rclpy context of this test process: publishers, /diagnostics of the recorder."""

    def __init__(self):
        import rclpy
        from diagnostic_msgs.msg import DiagnosticArray
        from rclpy.context import Context
        from rclpy.executors import SingleThreadedExecutor

        self.rclpy = rclpy
        self.context = Context()
        rclpy.init(context=self.context)
        self.node = rclpy.create_node("recorder_test", context=self.context)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        self.recorder: dict = {}
        self.level = None

        def on_diag(msg):
            for status in msg.status:
                if status.name.startswith("mcap_recorder"):
                    self.recorder = {kv.key: kv.value for kv in status.values}
                    self.level = status.level[0] if isinstance(status.level, bytes) \
                        else status.level
                    self.message = status.message
        self.node.create_subscription(DiagnosticArray, topics.DIAGNOSTICS, on_diag, 10)

    def spin_until(self, predicate, timeout, proc=None):
        deadline = time.monotonic() + timeout
        while not predicate():
            if proc is not None and proc.poll() is not None:
                raise AssertionError(f"recorder exited with {proc.returncode}: "
                                     + proc.stdout.read().decode(errors="replace"))
            assert time.monotonic() < deadline, "timed out"
            self.executor.spin_once(timeout_sec=0.02)

    def spin_for(self, seconds):
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            self.executor.spin_once(timeout_sec=0.01)

    def close(self):
        self.executor.shutdown()
        self.node.destroy_node()
        self.rclpy.shutdown(context=self.context)


def start_recorder(bag, *params, preexec_fn=None):
    args = [str(BIN / "mcap_recorder"), "--ros-args", "-p", f"output_directory:={bag}",
            "-p", "diagnostics_period_s:=0.1", "-p", "discovery_period_s:=0.1"]
    for p in params:
        args += ["-p", p]
    return subprocess.Popen(args, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                            preexec_fn=preexec_fn)


def stop(proc, timeout=20):
    if proc.poll() is None:
        proc.send_signal(signal.SIGINT)
    try:
        proc.wait(timeout=timeout)
    except subprocess.TimeoutExpired:
        proc.kill()
        proc.wait()
    return proc.returncode, proc.stdout.read().decode(errors="replace")


def test_selection_qos_split_and_diagnostics(tmp_path, ros_domain_id):
    from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
    from sensor_msgs.msg import FluidPressure

    bag = tmp_path / "sel"
    proc = start_recorder(bag, "topics:=['/other/x']", "topic_regex:=^/sel/(a|c)$",
                          "max_bag_duration_s:=0.4")
    graph = Graph()
    try:
        # depth 100 >= the 60 messages: a reliable writer then keeps every sample until
        # acknowledged, also through a stall of the recorder (Fast DDS's shared-memory
        # port check sleeps 333 ms now and then, doc/can.md)
        qos = {"/sel/a": QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE),
               "/sel/b": QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE),
               "/sel/c": QoSProfile(depth=10, reliability=ReliabilityPolicy.BEST_EFFORT,
                                    durability=DurabilityPolicy.TRANSIENT_LOCAL),
               "/other/x": QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE)}
        pubs = {t: graph.node.create_publisher(FluidPressure, t, q) for t, q in qos.items()}
        wanted = ("/sel/a", "/sel/c", "/other/x")
        graph.spin_until(lambda: all(graph.recorder.get(f"matched_publishers:{t}") == "1"
                                     for t in wanted), 30, proc)
        assert "messages:/sel/b" not in graph.recorder
        for i in range(60):  # 1.2 s at 50 Hz
            for t, p in pubs.items():
                p.publish(FluidPressure(fluid_pressure=float(i)))
            graph.spin_for(0.02)
        graph.spin_until(lambda: graph.recorder.get("messages:/sel/a") == "60", 10, proc)
        assert graph.level == 0 and graph.recorder["dropped_messages"] == "0"
        assert graph.recorder["scheduling"] == "normal"
        assert int(graph.recorder["files"]) >= 3  # split every 0.4 s of log time
    finally:
        graph.close()
        code, out = stop(proc)
    assert code == 0, out
    summary = bag_summary(bag)
    assert set(summary["topics"]) == set(wanted)
    assert summary["counts"]["/sel/a"] == 60 and summary["counts"]["/other/x"] == 60
    assert len(summary["files"]) >= 3
    (offer,) = summary["topics"]["/sel/c"]["qos"]
    assert offer["reliability"] == "best_effort" and offer["durability"] == "transient_local"
    assert summary["topics"]["/sel/a"]["qos"][0]["reliability"] == "reliable"
    assert [m.fluid_pressure for t, _, _, m in read_messages(bag) if t == "/sel/a"] == [
        float(i) for i in range(60)]
    assert bag_info(bag)["problems"] == []


# SCHED_FIFO for the recorder: other processes on these 2 cores (other test runs) can
# otherwise delay it by several tenths of a second, data then waits in DDS queues and a
# kill loses it (measured: bench/bench_recorder_load.py --kill-test --load-loops 8).
REALTIME = ["-p", "realtime_priority:=20"]


@pytest.mark.parametrize("kill_after_s", [0.4, 1.13])
def test_sigkill_at_any_moment_loses_at_most_a_tenth_of_a_second(tmp_path, ros_domain_id,
                                                                 kill_after_s):
    result = _bench().run_kill(2000.0, kill_after_s, domain_id=ros_domain_id,
                               workdir=tmp_path, tail_s=0.3, recorder_args=REALTIME)
    assert result["recovered_files"] == ["repaired"]
    assert result["gaps"] == 0  # what is there has no holes
    assert result["recorded"] > 0.5 * kill_after_s * 2000
    assert result["lost_window_s"] <= 0.1, result


def test_load_5000_per_second_none_missing(tmp_path, ros_domain_id):
    """The issue's load test, shortened: 5 publishers, 5,000 messages per second in all,
    for 20 s (100,000 messages; the 60 s of the issue: bench/bench_recorder_load.py, whose
    default it is, so that `make test` stays under its 15 minutes)."""
    result = _bench().run_load(5000.0, 20.0, publishers=5, domain_id=ros_domain_id,
                               workdir=tmp_path, recorder_args=REALTIME)
    assert result["sent"] == 100_000 and result["achieved_rate"] > 4000
    assert result["missing"] == 0 and result["duplicates"] == 0, result
    assert result["out_of_order"] == 0
    assert result["recorder_exit"] == 0


def _limit_file_size():
    signal.signal(signal.SIGXFSZ, signal.SIG_IGN)  # write() fails with EFBIG instead
    resource.setrlimit(resource.RLIMIT_FSIZE, (300_000, 300_000))


def test_storage_failure_is_reported_and_what_was_written_stays(tmp_path, ros_domain_id):
    from std_msgs.msg import UInt8MultiArray

    bag = tmp_path / "full"
    proc = start_recorder(bag, "write_retry_period_s:=60.0", "chunk_size_bytes:=16384",
                          "topic_regex:=^/big$", preexec_fn=_limit_file_size)
    graph = Graph()
    try:
        pub = graph.node.create_publisher(UInt8MultiArray, "/big", 100)
        graph.spin_until(lambda: graph.recorder.get("matched_publishers:/big") == "1", 30,
                         proc)
        sent = 0
        deadline = time.monotonic() + 15
        while graph.level != 2:
            pub.publish(UInt8MultiArray(data=list(os.urandom(8000))))
            sent += 1
            graph.spin_for(0.004)
            assert time.monotonic() < deadline, graph.recorder
        assert "File too large" in graph.recorder["write_error"]
        for _ in range(20):  # refused now: counted as dropped
            pub.publish(UInt8MultiArray(data=list(os.urandom(8000))))
            graph.spin_for(0.01)
        graph.spin_for(0.3)
        assert int(graph.recorder["dropped_messages"]) > 0
        assert "everything before is on disk" in graph.message
        recorded = int(graph.recorder["messages:/big"])
    finally:
        graph.close()
        code, out = stop(proc)
    assert code == 0, out
    assert "Traceback" not in out
    summary = bag_summary(bag)
    # what reached the disk before the failure: all but the chunk that failed
    assert recorded - 16384 // 8000 - 2 <= summary["counts"]["/big"] <= recorded
    assert summary["counts"]["/big"] > 10
    assert bag_info(bag)["problems"] == []


def test_output_directory_that_cannot_be_created(tmp_path, ros_domain_id):
    (tmp_path / "afile").write_text("x")
    result = subprocess.run([str(BIN / "mcap_recorder"), "--ros-args", "-p",
                             f"output_directory:={tmp_path / 'afile' / 'bag'}"],
                            capture_output=True, text=True, timeout=30)
    assert result.returncode == 2
    assert "output_directory" in result.stderr and "Not a directory" in result.stderr
    assert "Traceback" not in result.stderr
