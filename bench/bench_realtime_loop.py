#!/usr/bin/env python3
"""Real-time budget of the closed loop over DDS (issue 4, section 6), realtime clock.

The processes of ``airbrake bench --clock realtime --controller gs_mpc`` (and ``pid``),
each its own process with the same executables and parameter files: ``plant_sim``
(``clock_mode:=realtime``, a 10 ms wall-clock tick publishes the pressure sample),
``reference_generator`` (a staircase over 0.5-4 bar, so that the gain-scheduled MPC blends
two controllers most of the time), the controller (``kalman_estimator`` + ``gs_mpc``, or
``pid_controller``) and, as in ``airbrake bench``, ``mcap_recorder`` (``--no-recorder``
leaves it out). This script adds one observer node (its own process, a
SingleThreadedExecutor) that subscribes to the pressure, the state estimate, the command
and the controller status.

Pairing and clock. Every controller stamps its ``ValveCommand`` with the ``header.stamp``
of the sample it answers (``control_loop.py``; the estimate carries the sample's stamp to
``gs_mpc``), so a command is paired with its sample exactly. All times are
CLOCK_REALTIME, which every process shares: ``plant_sim`` stamps the sample with its ROS
clock (system time) at the tick, Fast DDS stamps each message with its publication time
(``source_timestamp``) and its reception by the observer (``received_timestamp``), and
the observer's callback reads ``time.time_ns()``. Reported, per sample:

* ``pub->pub``: sample published -> command published (the controller side alone);
* ``pub->recv``: sample published -> command received by a subscriber (DDS reception at the
  observer: what the valve driver could act on) -- the headline latency;
* ``tick->cb``: the sample's stamp (plant tick, before its integration step) -> the
  observer's Python callback for the command (the most conservative figure).

Missed control periods, over the measured window:

* ``missed``: samples whose command was not published before the next sample was (or
  never): the controller did not answer within its period (target: none);
* ``cmd gaps``: intervals between consecutive answering commands > 1.5 periods;
* ``tick gaps``: intervals between consecutive samples > 1.5 periods (the plant's own timer
  late: the sensor side, not the controller).

Also in the same run: the middleware's floor (``bench_pingpong.py``: two bare processes,
same QoS, executor and message types), and every latency as a ratio to its one-way
latency (round trip / 2). The PID loop has 2 such hops from sample to delivered command,
the gs_mpc loop 3 (plant -> estimator -> MPC -> plant).

``--executor events,single`` repeats everything with ``AIRBRAKE_EXECUTOR=single`` (the
default is rclpy's EventsExecutor, the nodes' own default in
``airbrake_ros.ros.executor.run``); ``--rt-priority N`` starts
every process of the loop (not the recorder) and the observer SCHED_FIFO N (needs root; the
notes' 1 kHz figures);
``--timer-slack-ns 1`` sets the timer slack of every process. ``--gs-solver`` overrides
``gs_mpc``'s solver (default: what ``config/gs_mpc.yaml`` says).

Run: ``.venv/bin/python bench/bench_realtime_loop.py [--duration 60]
[--controllers gs_mpc,gs_mpc:closed_form,pid] [--executor single,events]
[--rt-priority 50]``; prints a table and one JSON line, exits 0 (``--strict``: exit 1 if
a target is missed). About 75 s per loop and 25 s per ping-pong.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from bench_pingpong import (Spawned, executor_label, host_cpu, loadavg,  # noqa: E402
                            ros_env, run_pingpong, stats_ms)

from airbrake_ros.system import config as config_files  # noqa: E402
from airbrake_ros.runner.processes import find_executable  # noqa: E402

PERIOD_S = 0.01
#: issue 14: sample -> command p99 at most 1.5 ms and at most twice the floor of the loop's
#: hops (HOPS x the ping-pong's one-way p99), no missed period
TARGET_P99_MS = 1.5
TARGET_P99_TO_FLOOR = 2.0
CONTROLLER_NODES = {"pid": ["pid_controller"], "gs_mpc": ["kalman_estimator", "gs_mpc"]}
HOPS = {"pid": 2, "gs_mpc": 3}
STAIRCASE_BAR = (1.0, 2.5, 3.5, 2.0, 4.0, 0.5, 3.0, 1.5)


def write_scenario(path: Path, total_s: float) -> Path:
    """A staircase held 1.5 s per step, long enough for the whole run."""
    n = int(total_s / 1.5) + 2
    values = [STAIRCASE_BAR[i % len(STAIRCASE_BAR)] for i in range(n)]
    path.write_text(
        "reference_generator:\n  ros__parameters:\n    initial_value_gauge_bar: 0.0\n"
        f"    segment_kinds: [{', '.join(['hold'] * n)}]\n"
        f"    segment_values_gauge_bar: [{', '.join(f'{v:.1f}' for v in values)}]\n"
        f"    segment_durations_s: [{', '.join(['1.5'] * n)}]\n")
    return path


class Observer:
    """Records every sample, estimate, command and status with its DDS timestamps."""

    def __init__(self, context):
        from rclpy.node import Node
        from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
        from diagnostic_msgs.msg import DiagnosticArray
        from sensor_msgs.msg import FluidPressure

        from airbrake_msgs.msg import ControllerStatus, StateEstimate, ValveCommand
        from airbrake_ros.ros.stamps import stamp_ns
        from airbrake_ros.interface import topics

        qos = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1000,
                         reliability=ReliabilityPolicy.RELIABLE,
                         durability=DurabilityPolicy.VOLATILE)
        self.node = Node("bench_observer", context=context)
        self.samples: list[tuple] = []    # (stamp, source, received, callback)
        self.estimates: list[tuple] = []
        self.commands: list[tuple] = []
        self.status: list[tuple] = []     # (stamp, compute_time_s, status)
        self.diag: list[tuple] = []       # (callback time, name, {key: value})
        sn = stamp_ns

        def timed(store):
            def cb(msg, info):
                store.append((sn(msg.header.stamp), info["source_timestamp"],
                              info["received_timestamp"], time.time_ns()))
            return cb

        n = self.node
        n.create_subscription(FluidPressure, topics.CHAMBER_PRESSURE, timed(self.samples), qos)
        n.create_subscription(StateEstimate, topics.STATE_ESTIMATE, timed(self.estimates),
                              qos)
        n.create_subscription(ValveCommand, topics.VALVE_COMMAND, timed(self.commands), qos)
        n.create_subscription(
            ControllerStatus, topics.CONTROLLER_STATUS,
            lambda m: self.status.append((sn(m.header.stamp), m.compute_time_s, m.status)),
            qos)
        n.create_subscription(
            DiagnosticArray, topics.DIAGNOSTICS,
            lambda m: self.diag.extend(
                (time.time_ns(), s.name, {kv.key: kv.value for kv in s.values})
                for s in m.status), 100)

    def paired(self) -> bool:
        stamps = {s[0] for s in self.samples[-50:]}
        return any(c[0] in stamps for c in self.commands[-50:])


def analyse(obs: Observer, t_begin: int, t_end: int, controller: str) -> dict:
    period_ns = PERIOD_S * 1e9
    samples = sorted((s for s in obs.samples if t_begin <= s[1] < t_end), key=lambda s: s[1])
    seen, uniq = set(), []
    for s in samples:
        if s[0] not in seen:
            seen.add(s[0])
            uniq.append(s)
    samples = uniq
    sample_stamps = {s[0] for s in obs.samples}
    commands: dict[int, tuple] = {}
    extra = unmatched = 0
    for c in obs.commands:
        if c[0] not in sample_stamps:
            unmatched += t_begin <= c[1] < t_end  # e.g. gs_mpc's stale-estimate safe command
            continue
        if c[0] in commands:
            extra += 1
        else:
            commands[c[0]] = c
    estimates = {}
    for e in obs.estimates:
        estimates.setdefault(e[0], e)
    pub_pub, pub_recv, tick_cb, est_stage, mpc_stage = [], [], [], [], []
    missed = unanswered = 0
    answer_src = []
    for i, s in enumerate(samples):
        c = commands.get(s[0])
        nxt = samples[i + 1][1] if i + 1 < len(samples) else None
        if c is None:
            unanswered += 1
            missed += nxt is not None
            continue
        if nxt is not None and c[1] > nxt:
            missed += 1
        answer_src.append(c[1])
        pub_pub.append(c[1] - s[1])
        pub_recv.append(c[2] - s[1])
        tick_cb.append(c[3] - s[0])
        e = estimates.get(s[0])
        if e is not None:
            est_stage.append(e[1] - s[1])
            mpc_stage.append(c[1] - e[1])
    unanswered_last = int(bool(samples) and samples[-1][0] not in commands)
    ticks = np.diff([s[0] for s in samples]) if len(samples) > 1 else np.array([])
    gaps = np.diff(answer_src) if len(answer_src) > 1 else np.array([])
    window_stamps = {s[0] for s in samples}
    compute = [st[1] * 1e9 for st in obs.status if st[0] in window_stamps]
    out = {
        "controller": controller, "samples": len(samples),
        "answered": len(samples) - unanswered, "duplicate_commands": extra,
        "unmatched_commands": unmatched,
        "latency_pub_pub": stats_ms(pub_pub), "latency_pub_recv": stats_ms(pub_recv),
        "latency_tick_cb": stats_ms(tick_cb),
        "missed_periods": int(missed), "unanswered": int(unanswered - unanswered_last),
        "command_gaps_over_1_5": int((gaps > 1.5 * period_ns).sum()),
        "command_interval": stats_ms(gaps), "tick_gaps_over_1_5": int(
            (ticks > 1.5 * period_ns).sum()), "tick_interval": stats_ms(ticks),
        "controller_compute": stats_ms(compute),
        "samples_over_2ms_pub_recv": int((np.asarray(pub_recv) > 2e6).sum()),
    }
    if est_stage:
        out["stage_estimator_pub_pub"] = stats_ms(est_stage)
        out["stage_mpc_pub_pub"] = stats_ms(mpc_stage)
    # the estimator's own count of commands that were not in before the next sample
    ke = [(t, kv) for t, name, kv in obs.diag if name.startswith("kalman_estimator")
          and "missed_commands" in kv]
    inside = [kv for t, kv in ke if t_begin <= t <= t_end + 1.5e9]
    if len(inside) >= 2:
        out["estimator_missed_commands"] = int(inside[-1]["missed_commands"]) - int(
            inside[0]["missed_commands"])
    return out


def run_loop(controller: str, duration_s: float, executor: str, rt_priority: int,
             timer_slack_ns: int, domain_id: int, warmup_s: float, recorder: bool,
             log_root: Path, gs_solver: str = "") -> dict:
    import rclpy
    from rclpy.executors import SingleThreadedExecutor

    env = ros_env(domain_id, executor)
    log_dir = log_root / (f"{controller}{'_' + gs_solver if gs_solver else ''}_"
                          f"{executor_label(executor, rt_priority)}")
    scenario = write_scenario(log_dir.parent / f"scenario_{controller}.yaml",
                              duration_s + warmup_s + 120.0)
    files = [str(config_files.path(f)) for f in ("plant.yaml", "pid.yaml", "gs_mpc.yaml")]
    files.append(str(scenario))
    fargs = [a for f in files for a in ("--params-file", f)]
    wall = ["-p", "use_sim_time:=false"]
    # the recorder is not in the loop: it stays at normal priority (it compresses in bursts)
    procs = Spawned(log_dir, env, rt_priority, timer_slack_ns,
                    normal_priority=("mcap_recorder",))

    def start(name, extra):
        procs.start(name, [find_executable(name), "--ros-args", *fargs, *extra])

    # the bench process: its observer must see every message of the window
    os.environ.update({k: env[k] for k in ("ROS_DOMAIN_ID", "ROS_AUTOMATIC_DISCOVERY_RANGE",
                                           "RMW_IMPLEMENTATION")})
    if rt_priority:  # the observer is the valve side's stand-in: same priority as the loop
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(rt_priority))
    context = rclpy.Context()
    rclpy.init(args=[], context=context)   # its DDS threads inherit the policy
    obs = Observer(context)
    ex = SingleThreadedExecutor(context=context)
    ex.add_node(obs.node)

    def spin_for(seconds, until=None):
        deadline = time.monotonic() + seconds
        while time.monotonic() < deadline:
            ex.spin_once(timeout_sec=0.02)
            if until is not None and until():
                return True
            bad = procs.failed()
            if bad:
                raise RuntimeError(f"{bad[0]} exited:\n{procs.tail(bad[0])}")
        return False

    load0 = loadavg()
    try:
        if recorder:
            start("mcap_recorder", wall + ["-p", f"output_directory:={log_dir / 'bag'}"])
        start("plant_sim", ["-p", "clock_mode:=realtime"])
        for name in CONTROLLER_NODES[controller]:
            start(name, wall + (["-p", f"solver:={gs_solver}"]
                                if gs_solver and name == "gs_mpc" else []))
        start("reference_generator", wall + ["-p", "autostart:=true"])
        t_setup = time.monotonic()
        if not spin_for(90.0, obs.paired):
            raise RuntimeError("no command answering a sample after 90 s")
        setup_s = time.monotonic() - t_setup
        spin_for(warmup_s)
        cpu0, host0, w0 = procs.cpu_s(), host_cpu(), time.monotonic()
        t_begin = time.time_ns()
        spin_for(duration_s)
        t_end = time.time_ns()
        cpu1, host1, w1 = procs.cpu_s(), host_cpu(), time.monotonic()
        spin_for(1.5)   # the answers to the window's last samples, one more diagnostics
    finally:
        codes = procs.stop()
        ex.shutdown()
        obs.node.destroy_node()
        rclpy.try_shutdown(context=context)
        if rt_priority:
            os.sched_setscheduler(0, os.SCHED_OTHER, os.sched_param(0))
    out = analyse(obs, t_begin, t_end, controller)
    if controller == "gs_mpc":   # the solver gs_mpc says it uses (its start-up line)
        import re
        tail = procs.tail("gs_mpc", 400)
        found = re.search(r"gain-scheduled MPC at .*\((\w+)\) on", tail)
        out["gs_solver"] = found.group(1) if found else (
            "pilot_relay" if "pilot-relay MPC" in tail else "?")
    out.update(executor=executor_label(executor, rt_priority), duration_s=duration_s,
               recorder=recorder, setup_s=round(setup_s, 1), loadavg_before=load0,
               loadavg_after=loadavg(), exit_codes=codes,
               host_busy_percent=round(100 * (host1[0] - host0[0])
                                       / max(host1[1] - host0[1], 1), 1),
               process_cpu_percent={k: round(100 * (cpu1[k] - cpu0.get(k, 0.0)) / (w1 - w0), 1)
                                    for k in cpu1})
    # what the rest of the machine used meanwhile (the bench process itself included)
    ours = sum(out["process_cpu_percent"].values()) / (os.cpu_count() or 1)
    out["others_busy_percent"] = round(max(out["host_busy_percent"] - ours, 0.0), 1)
    return out


def loop_name(r: dict) -> str:
    solver = f"/{r['gs_solver']}" if "gs_solver" in r else ""
    return f"{r['controller']}{solver} {r['executor']}"


def print_tables(loops: list[dict], floors: dict[str, dict]) -> None:
    print(f"{'loop (10 ms, own processes)':<27}{'n':>6}{'pub->pub':>16}{'pub->recv':>22}"
          f"{'tick->cb':>16}{'missed':>7}{'gaps':>5}{'ticks':>6}")
    print(f"{'':<27}{'':>6}{'med/p99':>16}{'med/p99/max':>22}{'med/p99':>16}"
          f"{'':>7}{'cmd':>5}{'late':>6}")
    for r in loops:
        a, b, c = r["latency_pub_pub"], r["latency_pub_recv"], r["latency_tick_cb"]
        name = loop_name(r)
        print(f"{name:<27}{r['samples']:>6}{a['median_ms']:>8.3f}/{a['p99_ms']:<7.3f}"
              f"{b['median_ms']:>8.3f}/{b['p99_ms']:.3f}/{b['max_ms']:<6.2f}"
              f"{c['median_ms']:>8.3f}/{c['p99_ms']:<7.3f}{r['missed_periods']:>7}"
              f"{r['command_gaps_over_1_5']:>5}{r['tick_gaps_over_1_5']:>6}")
    print(f"\n{'ratio to ping-pong 1-way':<27}{'floor med/p99':>16}{'pub->recv med':>15}"
          f"{'p99':>7}{'per hop med':>13}{'p99/floor':>10}{'goal':>6}  load (1/5/15 min)")
    for r in loops:
        f = floors[r["executor"]]["one_way"]
        b = r["latency_pub_recv"]
        hops = HOPS[r["controller"]]
        rm, rp = b["median_ms"] / f["median_ms"], b["p99_ms"] / f["p99_ms"]
        r["ratio_to_one_way"] = {"median": round(rm, 2), "p99": round(rp, 2),
                                 "median_per_hop": round(rm / hops, 2), "hops": hops}
        to_floor = b["p99_ms"] / (hops * f["p99_ms"])
        r["p99_to_hops_floor"] = round(to_floor, 2)
        r["goal_met"] = bool(b["p99_ms"] <= TARGET_P99_MS and to_floor <= TARGET_P99_TO_FLOOR
                             and r["missed_periods"] == 0)
        name = loop_name(r)
        print(f"{name:<27}{f['median_ms']:>8.3f}/{f['p99_ms']:<7.3f}{rm:>15.2f}{rp:>7.2f}"
              f"{rm / hops:>13.2f}{to_floor:>10.2f}{'yes' if r['goal_met'] else 'NO':>6}  "
              f"{r['loadavg_before']}")
    stages = [r for r in loops if "stage_estimator_pub_pub" in r]
    for r in stages:
        e, m, cc = r["stage_estimator_pub_pub"], r["stage_mpc_pub_pub"], r["controller_compute"]
        print(f"{loop_name(r)} stages (med/p99 ms): sample->estimate "
              f"{e['median_ms']:.3f}/{e['p99_ms']:.3f}, estimate->command {m['median_ms']:.3f}/"
              f"{m['p99_ms']:.3f}; MPC compute {cc['median_ms']:.3f}/{cc['p99_ms']:.3f}; "
              f"estimator missed commands {r.get('estimator_missed_commands', '-')}")
    for r in loops:
        print(f"{loop_name(r)}: CPU % {r['process_cpu_percent']}, host busy "
              f"{r['host_busy_percent']} % (others {r['others_busy_percent']} %), unanswered "
              f"{r['unanswered']}, unmatched "
              f"{r['unmatched_commands']}, tick interval p99/max "
              f"{r['tick_interval']['p99_ms']:.2f}/{r['tick_interval']['max_ms']:.2f} ms")


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--duration", type=float, default=60.0, help="measured seconds per loop")
    parser.add_argument("--warmup", type=float, default=3.0)
    parser.add_argument("--pingpong-duration", type=float, default=20.0)
    parser.add_argument("--controllers", default="gs_mpc,pid",
                        help="comma-separated: pid, gs_mpc, gs_mpc:closed_form, gs_mpc:osqp, "
                             "gs_mpc:active_set")
    parser.add_argument("--executor", default="events",
                        help="comma-separated: events (the nodes' default), single")
    parser.add_argument("--rt-priority", type=int, default=0,
                        help="SCHED_FIFO priority of every node process (0 = normal)")
    parser.add_argument("--timer-slack-ns", type=int, default=0)
    parser.add_argument("--gs-solver", choices=("", "closed_form", "osqp", "active_set"),
                        default="",
                        help="override gs_mpc's solver (default: config/gs_mpc.yaml)")
    parser.add_argument("--no-recorder", action="store_true",
                        help="leave mcap_recorder out (airbrake bench always runs it)")
    parser.add_argument("--domain-id", type=int, default=214,
                        help="first ROS_DOMAIN_ID; each run takes the next one")
    parser.add_argument("--logs", default="", help="keep the node logs here")
    parser.add_argument("--strict", action="store_true", help="exit 1 if a target is missed")
    args = parser.parse_args()
    tmp = tempfile.TemporaryDirectory(prefix="bench_rt_loop_")
    log_root = Path(args.logs or tmp.name)
    log_root.mkdir(parents=True, exist_ok=True)
    domain = args.domain_id
    loops, floors = [], {}
    for executor in [e.strip() for e in args.executor.split(",")]:
        label = executor_label(executor, args.rt_priority)
        floors[label] = run_pingpong(args.pingpong_duration, executor, args.rt_priority,
                                     args.timer_slack_ns, domain,
                                     log_dir=log_root / f"pingpong_{label}")
        domain += 1
        for spec in [c.strip() for c in args.controllers.split(",")]:
            controller, _, solver = spec.partition(":")
            loops.append(run_loop(controller, args.duration, executor, args.rt_priority,
                                  args.timer_slack_ns, domain, args.warmup,
                                  not args.no_recorder, log_root,
                                  solver or args.gs_solver))
            domain += 1
    from bench_pingpong import print_table
    print_table(list(floors.values()))
    print()
    print_tables(loops, floors)
    print(json.dumps({"bench": "realtime_loop", "python": platform.python_version(),
                      "period_s": PERIOD_S, "pingpong": floors, "loops": loops}))
    ok = all(r["goal_met"] for r in loops)
    return 1 if args.strict and not ok else 0


if __name__ == "__main__":
    raise SystemExit(main())
