#!/usr/bin/env python3
"""``airbrake identify`` against the middleware's floor measured in the same run (issue 14:
three points under 60 s; doc/performance.md section 8).

* identify: ``airbrake identify --bench sim --pressures 2 3 4`` (the paper's order-10
  PRBS, 250.5 s simulated per point: 25 050 lockstep periods each), its wall time, the
  user + system CPU seconds of it and every process below it, and per kind of process
  (the points' ``bench_container`` with ``plant_sim`` and ``prbs_exciter``, their
  ``mcap_recorder``, the session processes) the CPU per lockstep period, from
  ``/proc/<pid>/stat`` sampled every 0.2 s (the last sample of each process: up to 0.2 s
  of a process's end is not counted);
* the floor: the same messages in lockstep between bare rclpy nodes with the nodes'
  executor and QoS: in one process (as the container) a "plant" node that answers each
  ``ValveCommand`` with the next ``FluidPressure`` sample and a "controller" node that
  answers each sample with a ``ValveCommand`` and a ``ControllerStatus``, and in a second
  process a raw subscriber of the statuses (the recorder's take, no bag). No plant
  integration, no control law, no bag: what three points of 25 050 periods cost at the
  least over DDS on this machine. ``floor_wall_s`` = periods x floor CPU per period / 2
  cores; the ratios say how far identify is from it.

The load average is printed with every figure (a shared machine: CPU seconds are what the
load affects least). Prints a table and one JSON line.
Run: ``.venv/bin/python bench/bench_identify.py [--pressures 2 3 4] [--prbs-order 10]
[--floor-periods 5000] [--domain-id-base 70] [--separate-processes]``.
"""

from __future__ import annotations

import argparse
import json
import os
import re
import resource
import signal
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from bench_pingpong import ros_env  # noqa: E402  (a sibling script)

CONTROL_PERIOD_S = 0.01
CORES = os.cpu_count() or 2


def loadavg() -> str:
    return " ".join(Path("/proc/loadavg").read_text().split()[:3])


def children_cpu_s() -> float:
    r = resource.getrusage(resource.RUSAGE_CHILDREN)
    return r.ru_utime + r.ru_stime


# --- per-process CPU of the processes of some domains -----------------------------------
def _kind(cmdline: str) -> str | None:
    if "bench_container" in cmdline:
        return "container"
    if "mcap_recorder" in cmdline:
        return "recorder"
    if "plant_sim" in cmdline or "prbs_exciter" in cmdline:
        return "nodes (separate)"
    if "airbrake" in cmdline or "multiprocessing" in cmdline:
        return "session"
    return None


class ProcessCpu(threading.Thread):
    """Samples the CPU seconds of every process whose ROS_DOMAIN_ID is one of
    ``domains`` (or that descends from ``root_pid``), by kind; the last sample of each."""

    def __init__(self, domains: set[int], period_s: float = 0.2):
        super().__init__(daemon=True)
        self._want = {f"ROS_DOMAIN_ID={d}".encode() for d in domains}
        self._period_s = period_s
        self._tick = os.sysconf("SC_CLK_TCK")
        self.last: dict[int, tuple[str, float]] = {}
        self._halt = threading.Event()

    def _scan(self) -> None:
        for entry in os.listdir("/proc"):
            if not entry.isdigit():
                continue
            pid = int(entry)
            try:
                if pid not in self.last:
                    env = Path(f"/proc/{pid}/environ").read_bytes().split(b"\0")
                    if not self._want.intersection(env):
                        continue
                cmd = Path(f"/proc/{pid}/cmdline").read_bytes().replace(b"\0", b" ").decode()
                kind = _kind(cmd)
                if kind is None:
                    continue
                fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
                self.last[pid] = (kind, (int(fields[11]) + int(fields[12])) / self._tick)
            except (OSError, IndexError, ValueError):
                continue

    def run(self) -> None:
        while not self._halt.is_set():
            self._scan()
            self._halt.wait(self._period_s)

    def stop(self) -> dict[str, float]:
        self._halt.set()
        self.join()
        by_kind: dict[str, float] = {}
        for kind, cpu in self.last.values():
            by_kind[kind] = by_kind.get(kind, 0.0) + cpu
        return by_kind


def identify_run(args, domain: int) -> dict:
    with tempfile.TemporaryDirectory() as tmp:
        argv = [str(Path(sys.executable).parent / "airbrake"), "identify", "--bench", "sim",
                "--pressures", *[str(p) for p in args.pressures], "--prbs-order",
                str(args.prbs_order), "--out", tmp, "--domain-id", str(domain),
                "--parallel", str(args.parallel)]
        if args.separate_processes:
            argv.append("--separate-processes")
        probe = ProcessCpu({domain + i for i in range(len(args.pressures))})
        load_before, cpu0 = loadavg(), children_cpu_s()
        probe.start()
        t0 = time.perf_counter()
        proc = subprocess.run(argv, capture_output=True, text=True,
                              env=dict(os.environ, ROS_DOMAIN_ID=str(domain)))
        wall = time.perf_counter() - t0
        by_kind = probe.stop()
        cpu = children_cpu_s() - cpu0
        if proc.returncode != 0:
            raise SystemExit(proc.stdout + proc.stderr)
        report = (Path(tmp) / "report.md").read_text()
        timings = dict(re.findall(r"^- (.+ \(wall s\)): ([\d.]+)$", report, re.M))
        thetas = re.findall(r"^identify: ([\d.]+) bar: theta = ([^;]+);", proc.stdout, re.M)
        sim_s = [float(m) for m in re.findall(r"bar, ([\d.]+) s simulated", proc.stdout)]
    periods = round(sum(sim_s) / CONTROL_PERIOD_S)
    return {"wall_s": wall, "cpu_s": cpu, "periods": periods,
            "cpu_ms_per_period": 1e3 * cpu / periods,
            "cpu_ms_per_period_by_kind": {k: 1e3 * v / periods for k, v in by_kind.items()},
            "timings": timings, "theta": {p: t for p, t in thetas},
            "loadavg_before": load_before, "loadavg_after": loadavg()}


# --- the floor ------------------------------------------------------------------------
def _floor_loop(periods: int) -> None:
    """The container's messages between bare nodes in one process; prints JSON."""
    import rclpy
    from airbrake_msgs.msg import ControllerStatus, ValveCommand
    from rclpy.node import Node
    from sensor_msgs.msg import FluidPressure

    from airbrake_ros.ros.executor import make_executor
    from airbrake_ros.ros.qos import CONTROL_QOS, PROMISED_QOS

    rclpy.init()
    plant, ctrl = Node("floor_plant"), Node("floor_controller")
    state = {"k": 0, "t_end": None}
    sample = FluidPressure()
    pub_sample = plant.create_publisher(FluidPressure, "/floor/sample", PROMISED_QOS)
    pub_cmd = ctrl.create_publisher(ValveCommand, "/floor/command", PROMISED_QOS)
    pub_status = ctrl.create_publisher(ControllerStatus, "/floor/status", CONTROL_QOS)

    def publish_sample() -> None:
        k = state["k"]
        sample.header.stamp.sec, sample.header.stamp.nanosec = divmod(k * 10_000_000,
                                                                      1_000_000_000)
        sample.fluid_pressure = 1e5 + k
        pub_sample.publish(sample)

    def on_command(msg) -> None:
        state["k"] += 1
        if state["k"] >= periods:
            state["t_end"] = time.perf_counter()
            return
        publish_sample()

    def on_sample(msg) -> None:
        pub_cmd.publish(ValveCommand(header=msg.header, sequence=state["k"] + 1, u=0.1,
                                     controller="floor"))
        pub_status.publish(ControllerStatus(header=msg.header, sequence=state["k"] + 1,
                                            controller="floor",
                                            measured_pressure_pa=msg.fluid_pressure))

    plant.create_subscription(ValveCommand, "/floor/command", on_command, CONTROL_QOS)
    ctrl.create_subscription(FluidPressure, "/floor/sample", on_sample, CONTROL_QOS)
    executor = make_executor()
    executor.add_node(plant)
    executor.add_node(ctrl)
    deadline = time.monotonic() + 30.0
    while pub_status.get_subscription_count() < 1 and time.monotonic() < deadline:
        executor.spin_once(timeout_sec=0.05)     # the sink matched
    for _ in range(20):
        executor.spin_once(timeout_sec=0.01)
    r0, t0 = resource.getrusage(resource.RUSAGE_SELF), time.perf_counter()
    publish_sample()
    while state["t_end"] is None and time.perf_counter() - t0 < 600.0:
        executor.spin_once(timeout_sec=0.1)
    r1 = resource.getrusage(resource.RUSAGE_SELF)
    cpu = (r1.ru_utime + r1.ru_stime) - (r0.ru_utime + r0.ru_stime)
    print(json.dumps({"periods": state["k"], "wall_s": (state["t_end"] or time.perf_counter())
                      - t0, "cpu_s": cpu}), flush=True)
    rclpy.try_shutdown()


def _floor_sink() -> None:
    """The recorder's take of the statuses (raw), no bag; prints its CPU at SIGINT."""
    import rclpy
    from airbrake_msgs.msg import ControllerStatus
    from rclpy.node import Node

    from airbrake_ros.ros.executor import make_executor
    from airbrake_ros.ros.qos import CONTROL_QOS

    stop = []
    signal.signal(signal.SIGINT, lambda *_: stop.append(1))
    rclpy.init(signal_handler_options=rclpy.signals.SignalHandlerOptions.NO)
    node = Node("floor_sink")
    count = [0]
    node.create_subscription(ControllerStatus, "/floor/status",
                             lambda data: count.__setitem__(0, count[0] + 1), CONTROL_QOS,
                             raw=True)
    executor = make_executor(node)
    r0 = None
    while not stop:
        executor.spin_once(timeout_sec=0.1)
        if r0 is None and count[0]:
            r0 = resource.getrusage(resource.RUSAGE_SELF)
    r1 = resource.getrusage(resource.RUSAGE_SELF)
    cpu = (r1.ru_utime + r1.ru_stime) - ((r0.ru_utime + r0.ru_stime) if r0 else 0.0)
    print(json.dumps({"messages": count[0], "cpu_s": cpu}), flush=True)
    rclpy.try_shutdown()


def floor_run(periods: int, domain: int) -> dict:
    env = ros_env(domain, os.environ.get("AIRBRAKE_EXECUTOR", "events"))
    me = [sys.executable, str(Path(__file__).resolve())]
    load_before = loadavg()
    sink = subprocess.Popen(me + ["--role", "floor-sink"], stdout=subprocess.PIPE, text=True,
                            env=env, process_group=0)
    try:
        loop = subprocess.run(me + ["--role", "floor-loop", "--floor-periods",
                                    str(periods)], capture_output=True, text=True, env=env,
                              timeout=900)
    finally:
        time.sleep(0.3)
        os.killpg(sink.pid, signal.SIGINT)
        sink_out, _ = sink.communicate(timeout=30)
    if loop.returncode != 0:
        raise SystemExit(loop.stdout + loop.stderr)
    a, b = json.loads(loop.stdout.strip().splitlines()[-1]), json.loads(sink_out.strip())
    n = a["periods"]
    return {"periods": n, "rtf": n * CONTROL_PERIOD_S / a["wall_s"],
            "loop_cpu_ms_per_period": 1e3 * a["cpu_s"] / n,
            "sink_cpu_ms_per_period": 1e3 * b["cpu_s"] / n,
            "cpu_ms_per_period": 1e3 * (a["cpu_s"] + b["cpu_s"]) / n,
            "loadavg_before": load_before}


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--role", choices=("bench", "floor-loop", "floor-sink"),
                        default="bench", help=argparse.SUPPRESS)
    parser.add_argument("--pressures", type=float, nargs="+", default=[2.0, 3.0, 4.0])
    parser.add_argument("--prbs-order", type=int, default=10)
    parser.add_argument("--parallel", type=int, default=3)
    parser.add_argument("--separate-processes", action="store_true")
    parser.add_argument("--floor-periods", type=int, default=5000,
                        help="lockstep periods of the floor (0: identify alone)")
    parser.add_argument("--domain-id-base", type=int, default=70,
                        help="ROS domain ids from here on (the floor, then one per point)")
    args = parser.parse_args()
    if args.role == "floor-loop":
        _floor_loop(args.floor_periods)
        return 0
    if args.role == "floor-sink":
        _floor_sink()
        return 0
    run = identify_run(args, args.domain_id_base + 1)
    if args.floor_periods <= 0:      # identify alone (comparisons within one session)
        print(json.dumps({"bench": "identify", "identify": run}))
        return 0
    floor = floor_run(args.floor_periods, args.domain_id_base)
    floor_wall = run["periods"] * floor["cpu_ms_per_period"] * 1e-3 / CORES
    print(f"floor: {floor['cpu_ms_per_period']:.3f} ms CPU per period (loop "
          f"{floor['loop_cpu_ms_per_period']:.3f}, status sink "
          f"{floor['sink_cpu_ms_per_period']:.3f}), RTF {floor['rtf']:.1f} alone (load "
          f"{floor['loadavg_before']})")
    print(f"identify {' '.join(f'{p:g}' for p in args.pressures)} bar, order "
          f"{args.prbs_order}: {run['periods']} periods, wall {run['wall_s']:.1f} s, CPU "
          f"{run['cpu_s']:.1f} s (load {run['loadavg_before']} -> {run['loadavg_after']})")
    print(f"  CPU per period {run['cpu_ms_per_period']:.3f} ms = "
          f"{run['cpu_ms_per_period'] / floor['cpu_ms_per_period']:.2f} x floor; by process: "
          + ", ".join(f"{k} {v:.3f}" for k, v in sorted(
              run["cpu_ms_per_period_by_kind"].items())))
    print(f"  floor-implied wall ({run['periods']} periods x floor CPU / {CORES} cores): "
          f"{floor_wall:.1f} s; identify's wall = {run['wall_s'] / floor_wall:.2f} x that")
    for k, v in run["timings"].items():
        print(f"  {k}: {v}")
    print(json.dumps({"bench": "identify", "floor": floor, "identify": run,
                      "floor_wall_s": floor_wall}))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
