#!/usr/bin/env python3
"""Real-time factor of the simulated bench in lockstep over DDS, against the middleware's
floor measured in the same run (issue 14, doc/performance.md).

* offline: the ROS-free closed loop (``airbrake_ros.core.closed_loop``: plant at 1 ms,
  PID at 10 ms) on one core;
* lockstep: ``airbrake bench`` of the PID loop (plant_sim, reference_generator,
  pid_controller, mcap_recorder) and of the GS-MPC loop (plant_sim, reference_generator,
  kalman_estimator, gs_mpc, mcap_recorder), every node its own process (``separate``,
  the default and the reference for timing claims) and the loop's nodes in one
  ``bench_container`` (``composed``, ``--compose``); simulated seconds per wall second
  once all are matched (start-up excluded, reported separately);
* the floor: ``bench_pingpong.py --back-to-back`` (two bare rclpy processes, the nodes'
  executor, each answering the other at once as lockstep's nodes do), one hop one way,
  and the CPU one message costs there (a publish in one process and its take in the
  other). A lockstep period is at least its critical path of hops: the PID loop
  two (plant -> pid_controller -> plant; the reference generator publishes a period
  ahead), the GS-MPC loop three (plant -> kalman_estimator -> gs_mpc -> plant), so the
  floor-implied bound of the real-time factor is 10 ms / (hops x one-way median). The
  ratio says how near the loop comes to it (1 = only the middleware's hops).
  The loop's CPU per period (every process of the bench between the experiment's start
  and end, ``metrics.json``'s ``loop_cpu_ms_per_period``) is given in floor messages too:
  how many of the floor's publish-and-take pairs it costs.
  (Until session 7 the floor was the ping-pong on a 10 ms timer, whose processes sleep
  between pings and wake with cold caches: 4 times the back-to-back hop, and no bound of
  a lockstep loop.)

The machine's load average is printed with every figure: on a shared machine the
absolute timings are noisy. Prints a table and one JSON line.
Run: ``.venv/bin/python bench/bench_lockstep_loop.py [--runs 2] [--loops pid,gs_mpc]
[--modes separate,composed] [--domain-id-base 90]``.
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from airbrake_ros.core.closed_loop import simulate
from airbrake_ros.core.control.pid import PidController, PidParameters
from airbrake_ros.core.parameters import load
from airbrake_ros.core.plant import PlantParameters
from airbrake_ros.core.reference import ReferenceProfile, ScenarioParameters
from airbrake_ros.system.config import config_dir

sys.path.insert(0, str(Path(__file__).resolve().parent))
from bench_pingpong import run_pingpong  # noqa: E402  (a sibling script)

SCENARIO = "paper_steps"
CONTROL_PERIOD_S = 0.01
#: hops on each loop's critical path (module docstring)
HOPS = {"pid": 2, "gs_mpc": 3}


def loadavg() -> str:
    return " ".join(f"{v:.2f}" for v in os.getloadavg())


def offline_rtf() -> float:
    files = [config_dir() / "plant.yaml", config_dir() / "pid.yaml",
             config_dir() / "scenarios" / f"{SCENARIO}.yaml"]
    plant = load(PlantParameters, files, "plant_sim")
    pid = PidController(load(PidParameters, files, "pid_controller"))
    profile = ReferenceProfile.from_parameters(
        load(ScenarioParameters, files, "reference_generator"))
    start = time.perf_counter()
    simulate(plant, lambda t, r, y: pid.make_step(y / 1e5, r / 1e5), profile,
             profile.duration_s)
    return profile.duration_s / (time.perf_counter() - start)


def _children_cpu_s() -> float:
    ru = resource.getrusage(resource.RUSAGE_CHILDREN)
    return ru.ru_utime + ru.ru_stime


def lockstep_run(controller: str, composed: bool, domain_id: int) -> dict:
    with tempfile.TemporaryDirectory() as tmp:
        load_before = loadavg()
        cpu0 = _children_cpu_s()
        t0 = time.perf_counter()
        argv = [str(Path(sys.executable).parent / "airbrake"), "bench", "--scenario",
                SCENARIO, "--controller", controller, "--out", tmp, "--domain-id",
                str(domain_id)] + (["--compose"] if composed else [])
        proc = subprocess.run(argv, capture_output=True, text=True)
        total = time.perf_counter() - t0
        cpu = _children_cpu_s() - cpu0
        if proc.returncode != 0:
            raise SystemExit(proc.stdout + proc.stderr)
        m = json.loads((Path(tmp) / "metrics.json").read_text())
        periods = m["simulated_s"] / CONTROL_PERIOD_S
        return {"real_time_factor": m["real_time_factor"], "simulated_s": m["simulated_s"],
                "loop_wall_s": m["wall_s"], "command_wall_s": total,
                "cpu_ms_per_period": m["loop_cpu_ms_per_period"],
                "cpu_ms_per_period_with_start_up": 1e3 * cpu / periods,
                "loop_cpu_s": m["loop_cpu_s"],
                "loadavg_before": load_before, "loadavg_after": loadavg()}


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--runs", type=int, default=2, help="runs of each loop and mode")
    parser.add_argument("--loops", default="pid,gs_mpc")
    parser.add_argument("--modes", default="separate,composed")
    parser.add_argument("--floor-duration", type=float, default=8.0,
                        help="seconds of ping-pong for the floor")
    parser.add_argument("--domain-id-base", type=int, default=90,
                        help="ROS domain ids from here on (one per run)")
    args = parser.parse_args()
    loops, modes = args.loops.split(","), args.modes.split(",")
    domain = args.domain_id_base
    floor = run_pingpong(args.floor_duration, "events", domain_id=domain, warmup_s=1.0,
                         back_to_back=True)
    one_way_ms = floor["one_way"]["median_ms"]
    # CPU of one message: a publish in one process and its take in the other
    round_trips = floor["rtt"]["n"]
    cpu_per_message_ms = (sum(floor["process_cpu_percent"].values()) / 100.0
                          * floor["duration_s"] * 1e3 / (2 * round_trips))
    off = offline_rtf()
    rows = []
    for controller in loops:
        for mode in modes:
            runs = []
            for _ in range(args.runs):
                domain += 1
                runs.append(lockstep_run(controller, mode == "composed", domain))
            rtf = statistics.median(r["real_time_factor"] for r in runs)
            cpu = statistics.median(r["cpu_ms_per_period"] for r in runs)
            bound = CONTROL_PERIOD_S * 1e3 / (HOPS[controller] * one_way_ms)
            rows.append({"loop": controller, "mode": mode, "rtf_median": rtf,
                         "ms_per_period": CONTROL_PERIOD_S * 1e3 / rtf,
                         "floor_bound_rtf": bound, "ratio_to_bound": rtf / bound,
                         "cpu_ms_per_period": cpu,
                         "cpu_in_floor_messages": cpu / cpu_per_message_ms, "runs": runs})
    print(f"floor: one hop one way {one_way_ms:.3f} ms median, {cpu_per_message_ms:.3f} ms "
          "of CPU per message (back-to-back ping-pong, events executor; "
          f"load {floor['loadavg_before']})")
    print(f"offline closed loop ({SCENARIO}, 1 ms plant, 10 ms PID): RTF {off:.0f}")
    print(f"{'loop':<8}{'mode':<10}{'RTF':>7}{'ms/period':>11}{'bound':>8}{'ratio':>7}"
          f"{'CPU ms':>8}{'= msgs':>8}  runs (RTF, load before)")
    for r in rows:
        runs = ", ".join(f"{x['real_time_factor']:.1f} ({x['loadavg_before']})"
                         for x in r["runs"])
        print(f"{r['loop']:<8}{r['mode']:<10}{r['rtf_median']:>7.1f}"
              f"{r['ms_per_period']:>11.2f}{r['floor_bound_rtf']:>8.1f}"
              f"{r['ratio_to_bound']:>7.2f}{r['cpu_ms_per_period']:>8.2f}"
              f"{r['cpu_in_floor_messages']:>8.1f}  {runs}")
    print(json.dumps({"bench": "lockstep_loop", "offline_rtf": off,
                      "floor_one_way_ms": one_way_ms,
                      "floor_cpu_ms_per_message": cpu_per_message_ms, "floor": floor,
                      "loops": rows}))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
