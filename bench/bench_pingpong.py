#!/usr/bin/env python3
"""The middleware's own floor: a bare rclpy ping-pong between two processes.

Two processes built like the bench's nodes (``airbrake_ros.ros.executor.run``: the same
executor, hence ``AIRBRAKE_EXECUTOR`` applies; the same ``CONTROL_QOS``; the same
message types):

* ``ping`` publishes a ``sensor_msgs/FluidPressure`` on ``/bench/ping`` from a 10 ms timer
  (like ``plant_sim``'s realtime tick), stamped with the wall clock;
* ``pong`` answers each one at once with an ``airbrake_msgs/ValveCommand`` on
  ``/bench/pong`` whose ``header.stamp`` is the ping's (like a controller answering a
  sample), no computation;
* ``ping`` takes the round trip with ``perf_counter_ns`` from just before its publish to
  the start of its pong callback. The one-way floor is round trip / 2.
* ``--back-to-back``: ``ping`` publishes the next ping as soon as a pong arrives instead
  of on its timer (the timer only starts the chain and restarts a lost one): the floor of
  a *lockstep* loop, whose nodes answer each other without waiting for a period, so that
  neither process sleeps for long and finds its caches cold (doc/performance.md 5).

This is the loop of ``pid_controller`` with the plant integration and the PID removed:
the PID loop's sample-to-command latency has two such one-way hops, the gs_mpc loop
three (plant -> kalman_estimator -> gs_mpc -> plant).

Run: ``.venv/bin/python bench/bench_pingpong.py [--duration 20] [--executor single|events]
[--rt-priority N]``; prints a table and one JSON line, exits 0.
"""

from __future__ import annotations

import argparse
import ctypes
import json
import os
import platform
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
PERIOD_S = 0.01

_PR_SET_PDEATHSIG = 1
_PR_SET_TIMERSLACK = 29
try:  # loaded in the parent: no dlopen between fork and exec
    _prctl = ctypes.CDLL("libc.so.6", use_errno=True).prctl
except OSError:  # pragma: no cover - not glibc
    _prctl = None


# --- process handling shared by the realtime benchmarks ---------------------------------
def ros_env(domain_id: int, executor: str) -> dict:
    """The environment of every process of a benchmark: loopback DDS, own domain."""
    env = dict(os.environ, ROS_DOMAIN_ID=str(domain_id),
               ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST",
               RMW_IMPLEMENTATION=os.environ.get("RMW_IMPLEMENTATION", "rmw_fastrtps_cpp"),
               PYTHONUNBUFFERED="1", AIRBRAKE_EXECUTOR=executor)
    prefix = str(Path(sys.executable).parent.parent)
    paths = [p for p in env.get("AMENT_PREFIX_PATH", "").split(":") if p]
    if prefix not in paths:
        env["AMENT_PREFIX_PATH"] = ":".join([prefix] + paths)
    return env


class Spawned:
    """Processes this benchmark started, each in its own process group; stopped by pid."""

    def __init__(self, log_dir: Path, env: dict, rt_priority: int = 0,
                 timer_slack_ns: int = 0, cpus: dict | None = None,
                 normal_priority: tuple = ()):
        self.log_dir = Path(log_dir)
        self.log_dir.mkdir(parents=True, exist_ok=True)
        self.env = env
        self.rt_priority = rt_priority
        self.timer_slack_ns = timer_slack_ns
        self.cpus = cpus or {}
        self.normal_priority = set(normal_priority)   # names kept out of SCHED_FIFO
        self.procs: dict[str, subprocess.Popen] = {}
        self._logs = {}

    def _preexec(self, name: str):
        rt, slack, cpus = self.rt_priority, self.timer_slack_ns, self.cpus.get(name)
        if name in self.normal_priority:
            rt = 0

        def setup():  # in the child, between fork and exec: inherited by every thread
            if _prctl is not None:
                _prctl(_PR_SET_PDEATHSIG, int(signal.SIGTERM))
                if slack:
                    _prctl(_PR_SET_TIMERSLACK, slack)
            if rt:
                os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(rt))
            if cpus:
                os.sched_setaffinity(0, cpus)
        return setup

    def start(self, name: str, argv: list[str]) -> subprocess.Popen:
        log = open(self.log_dir / f"{name}.log", "wb")
        self._logs[name] = log
        p = subprocess.Popen(argv, stdout=log, stderr=subprocess.STDOUT,
                             stdin=subprocess.DEVNULL, env=self.env, process_group=0,
                             preexec_fn=self._preexec(name))
        self.procs[name] = p
        return p

    def failed(self) -> list[str]:
        return [n for n, p in self.procs.items() if p.poll() is not None]

    def tail(self, name: str, lines: int = 15) -> str:
        try:
            text = (self.log_dir / f"{name}.log").read_text(errors="replace")
        except OSError:
            return ""
        return "\n".join(text.splitlines()[-lines:])

    def cpu_s(self) -> dict[str, float]:
        """User + system CPU seconds of each running process (all its threads)."""
        tick = os.sysconf("SC_CLK_TCK")
        out = {}
        for n, p in self.procs.items():
            try:
                fields = Path(f"/proc/{p.pid}/stat").read_text().rsplit(")", 1)[1].split()
                out[n] = (int(fields[11]) + int(fields[12])) / tick
            except (OSError, IndexError, ValueError):
                pass
        return out

    def stop(self, names: list[str] | None = None, grace_s: float = 5.0) -> dict[str, int]:
        """SIGINT, then SIGTERM, then SIGKILL to each one's own group (by its pid)."""
        targets = {n: p for n, p in self.procs.items() if names is None or n in names}
        for sig in (signal.SIGINT, signal.SIGTERM, signal.SIGKILL):
            alive = [p for p in targets.values() if p.poll() is None]
            if not alive:
                break
            for p in alive:
                try:
                    os.killpg(p.pid, sig)
                except ProcessLookupError:
                    pass
            deadline = time.monotonic() + grace_s
            while time.monotonic() < deadline and any(p.poll() is None for p in alive):
                time.sleep(0.02)
        codes = {n: p.wait() for n, p in targets.items()}
        for n in targets:
            log = self._logs.pop(n, None)
            if log is not None:
                log.close()
        return codes


def host_cpu() -> tuple[float, float]:
    """(busy, total) jiffies of the whole machine, from /proc/stat."""
    fields = [float(v) for v in Path("/proc/stat").read_text().split("\n")[0].split()[1:]]
    idle = fields[3] + fields[4]
    return sum(fields) - idle, sum(fields)


def loadavg() -> str:
    return " ".join(Path("/proc/loadavg").read_text().split()[:3])


def stats_ms(values_ns) -> dict:
    a = np.asarray(values_ns, dtype=float) / 1e6
    if a.size == 0:
        return {"n": 0, "median_ms": float("nan"), "p99_ms": float("nan"),
                "max_ms": float("nan")}
    return {"n": int(a.size), "median_ms": round(float(np.median(a)), 4),
            "p99_ms": round(float(np.percentile(a, 99)), 4),
            "max_ms": round(float(a.max()), 4), "min_ms": round(float(a.min()), 4)}


def executor_label(executor: str, rt_priority: int) -> str:
    return executor + (f"+FIFO{rt_priority}" if rt_priority else "")


# --- the two roles ----------------------------------------------------------------------
def _pong_node():
    from rclpy.node import Node
    from sensor_msgs.msg import FluidPressure

    from airbrake_msgs.msg import ValveCommand
    from airbrake_ros.ros.qos import CONTROL_QOS

    class Pong(Node):
        def __init__(self):
            super().__init__("bench_pong")
            self._pub = self.create_publisher(ValveCommand, "/bench/pong", CONTROL_QOS)
            self._seq = 0
            self.create_subscription(FluidPressure, "/bench/ping", self._on_ping,
                                     CONTROL_QOS)

        def _on_ping(self, msg):
            self._seq += 1
            self._pub.publish(ValveCommand(header=msg.header, sequence=self._seq, u=0.0,
                                           controller="bench_pong"))
    return Pong()


def _ping_factory(duration_s: float, warmup_s: float, result_path: str,
                  back_to_back: bool = False):
    import rclpy
    from rclpy.node import Node
    from sensor_msgs.msg import FluidPressure
    from std_msgs.msg import Header

    from airbrake_msgs.msg import ValveCommand
    from airbrake_ros.ros import stamps
    from airbrake_ros.ros.qos import CONTROL_QOS

    class Ping(Node):
        def __init__(self):
            super().__init__("bench_ping")
            self._pub = self.create_publisher(FluidPressure, "/bench/ping", CONTROL_QOS)
            self.create_subscription(ValveCommand, "/bench/pong", self._on_pong,
                                     CONTROL_QOS)
            self._sent: dict[int, int] = {}     # stamp -> perf_counter_ns before publish
            self._rtt: list[int] = []
            self._periods: list[int] = []
            self._last_tick = None
            self._t_start = None                # perf_counter_ns of the measured window
            self._matched_at = None
            self._sent_n = 0
            self._answered = 0
            self._last_pong_ns = 0              # back to back: a chain is running
            self.create_timer(PERIOD_S, self._tick)

        def _tick(self):
            now = time.perf_counter_ns()
            if self._matched_at is None:
                if (self._pub.get_subscription_count() >= 1
                        and self.count_publishers("/bench/pong") >= 1):
                    self._matched_at = now
                    self._t_start = now + int(warmup_s * 1e9)
                # publish anyway: the first answers also prove the path works
            measuring = self._t_start is not None and now >= self._t_start
            if measuring and now - self._t_start >= duration_s * 1e9:
                self._finish()
                return
            if measuring:
                if self._last_tick is not None:
                    self._periods.append(now - self._last_tick)
                self._last_tick = now
            if back_to_back and now - self._last_pong_ns < 5 * PERIOD_S * 1e9:
                return      # the chain runs (or a ping is on its way)
            self._last_pong_ns = now
            self._send(measuring)

        def _send(self, measuring: bool):
            stamp = time.time_ns()
            self._sent[stamp] = time.perf_counter_ns() if measuring else -1
            if measuring:
                self._sent_n += 1
            self._pub.publish(FluidPressure(
                header=Header(stamp=stamps.to_time_msg(stamp), frame_id="ping"),
                fluid_pressure=1.0e5))

        def _on_pong(self, msg):  # (rclpy 7.1's EventsExecutor has no message info)
            now = time.perf_counter_ns()
            t0 = self._sent.pop(stamps.stamp_ns(msg.header.stamp), None)
            if back_to_back and self._t_start is not None:
                self._last_pong_ns = now
                self._send(now >= self._t_start)
            if t0 is None or t0 < 0:
                return
            self._answered += 1
            self._rtt.append(now - t0)

        def _finish(self):
            rtt = np.asarray(self._rtt, dtype=float)
            periods = np.asarray(self._periods, dtype=float)
            out = {"sent": self._sent_n, "answered": self._answered,
                   "rtt": stats_ms(rtt), "one_way": stats_ms(rtt / 2.0),
                   "timer_period": stats_ms(periods),
                   "timer_late_periods_over_1_5": int((periods > 1.5 * PERIOD_S * 1e9).sum())}
            Path(result_path).write_text(json.dumps(out))
            self.get_logger().info("done")
            rclpy.shutdown()
    return Ping


def role_main(args) -> int:
    from airbrake_ros.ros.executor import run
    if args.role == "pong":
        return run(_pong_node, args=[sys.argv[0]])
    return run(_ping_factory(args.duration, args.warmup, args.result, args.back_to_back),
               args=[sys.argv[0]])


# --- orchestration ----------------------------------------------------------------------
def run_pingpong(duration_s: float, executor: str = "single", rt_priority: int = 0,
                 timer_slack_ns: int = 0, domain_id: int = 211, warmup_s: float = 2.0,
                 log_dir: Path | None = None, back_to_back: bool = False) -> dict:
    """Start pong and ping, wait for ping's result, stop both; the result dict."""
    tmp = tempfile.TemporaryDirectory(prefix="bench_pingpong_")
    log_dir = Path(log_dir or tmp.name)
    result = Path(tmp.name) / "ping.json"
    procs = Spawned(log_dir, ros_env(domain_id, executor), rt_priority, timer_slack_ns)
    me = [sys.executable, str(Path(__file__).resolve())]
    load0, cpu0, wall0 = loadavg(), host_cpu(), time.monotonic()
    try:
        procs.start("pong", me + ["--role", "pong"])
        procs.start("ping", me + ["--role", "ping", "--duration", str(duration_s),
                                  "--warmup", str(warmup_s), "--result", str(result)]
                   + (["--back-to-back"] if back_to_back else []))
        deadline = time.monotonic() + duration_s + warmup_s + 60.0
        while not result.exists():
            if procs.procs["ping"].poll() is not None and not result.exists():
                raise RuntimeError("ping exited without a result:\n" + procs.tail("ping"))
            if "pong" in procs.failed():
                raise RuntimeError("pong exited:\n" + procs.tail("pong"))
            if time.monotonic() > deadline:
                raise RuntimeError("ping-pong timed out (no match?):\n" + procs.tail("ping"))
            time.sleep(0.1)
        cpu = procs.cpu_s()
        wall = time.monotonic() - wall0
        end = time.monotonic() + 5.0   # ping ends by itself once it wrote its result
        while procs.procs["ping"].poll() is None and time.monotonic() < end:
            time.sleep(0.05)
    finally:
        codes = procs.stop()
    cpu1 = host_cpu()
    out = json.loads(result.read_text())
    out.update(executor=executor_label(executor, rt_priority)
               + (" back-to-back" if back_to_back else ""), duration_s=duration_s,
               loadavg_before=load0, loadavg_after=loadavg(),
               host_busy_percent=round(100 * (cpu1[0] - cpu0[0]) / max(cpu1[1] - cpu0[1], 1), 1),
               process_cpu_percent={k: round(100 * v / wall, 1) for k, v in cpu.items()},
               exit_codes=codes)
    tmp.cleanup()
    return out


def print_table(results: list[dict]) -> None:
    print(f"{'ping-pong (2 processes)':<26}{'n':>6}{'RTT med':>9}{'RTT p99':>9}"
          f"{'1-way med':>10}{'1-way p99':>10}{'max RTT':>9}  ms; load")
    for r in results:
        print(f"{r['executor']:<26}{r['rtt']['n']:>6}{r['rtt']['median_ms']:>9.3f}"
              f"{r['rtt']['p99_ms']:>9.3f}{r['one_way']['median_ms']:>10.3f}"
              f"{r['one_way']['p99_ms']:>10.3f}{r['rtt']['max_ms']:>9.3f}  "
              f"{r['loadavg_before']}")


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--role", choices=("ping", "pong"), help=argparse.SUPPRESS)
    parser.add_argument("--result", help=argparse.SUPPRESS)
    parser.add_argument("--duration", type=float, default=20.0, help="measured seconds")
    parser.add_argument("--warmup", type=float, default=2.0)
    parser.add_argument("--executor", default="single",
                        help="comma-separated: single, events (AIRBRAKE_EXECUTOR)")
    parser.add_argument("--rt-priority", type=int, default=0,
                        help="SCHED_FIFO priority of both processes (0 = normal)")
    parser.add_argument("--timer-slack-ns", type=int, default=0)
    parser.add_argument("--domain-id", type=int, default=211)
    parser.add_argument("--back-to-back", action="store_true",
                        help="the next ping as soon as the pong came (lockstep's floor)")
    args = parser.parse_args()
    if args.role:
        return role_main(args)
    results = [run_pingpong(args.duration, ex.strip(), args.rt_priority,
                            args.timer_slack_ns, args.domain_id, args.warmup,
                            back_to_back=args.back_to_back)
               for ex in args.executor.split(",")]
    print_table(results)
    print(json.dumps({"bench": "pingpong", "python": platform.python_version(),
                      "results": results}))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
