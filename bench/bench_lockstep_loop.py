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
* the floor: ``bench_pingpong.py`` (two bare rclpy processes, the nodes' executor), one
  hop one way. A lockstep period is at least its critical path of hops: the PID loop
  two (plant -> pid_controller -> plant; the reference generator publishes a period
  ahead), the GS-MPC loop three (plant -> kalman_estimator -> gs_mpc -> plant), so the
  floor-implied bound of the real-time factor is 10 ms / (hops x one-way median). The
  ratio says how near the loop comes to it (1 = only the middleware's hops).

The machine's load average is printed with every figure: on a shared machine the
absolute timings are noisy. Prints a table and one JSON line.
Run: ``.venv/bin/python bench/bench_lockstep_loop.py [--runs 2] [--loops pid,gs_mpc]
[--modes separate,composed] [--domain-id-base 90]``.
"""

from __future__ import annotations

import argparse
import json
import os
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


def lockstep_run(controller: str, composed: bool, domain_id: int) -> dict:
    with tempfile.TemporaryDirectory() as tmp:
        load_before = loadavg()
        t0 = time.perf_counter()
        argv = [str(Path(sys.executable).parent / "airbrake"), "bench", "--scenario",
                SCENARIO, "--controller", controller, "--out", tmp, "--domain-id",
                str(domain_id)] + (["--compose"] if composed else [])
        proc = subprocess.run(argv, capture_output=True, text=True)
        total = time.perf_counter() - t0
        if proc.returncode != 0:
            raise SystemExit(proc.stdout + proc.stderr)
        m = json.loads((Path(tmp) / "metrics.json").read_text())
        return {"real_time_factor": m["real_time_factor"], "simulated_s": m["simulated_s"],
                "loop_wall_s": m["wall_s"], "command_wall_s": total,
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
    floor = run_pingpong(args.floor_duration, "events", domain_id=domain, warmup_s=1.0)
    one_way_ms = floor["one_way"]["median_ms"]
    off = offline_rtf()
    rows = []
    for controller in loops:
        for mode in modes:
            runs = []
            for _ in range(args.runs):
                domain += 1
                runs.append(lockstep_run(controller, mode == "composed", domain))
            rtf = statistics.median(r["real_time_factor"] for r in runs)
            bound = CONTROL_PERIOD_S * 1e3 / (HOPS[controller] * one_way_ms)
            rows.append({"loop": controller, "mode": mode, "rtf_median": rtf,
                         "ms_per_period": CONTROL_PERIOD_S * 1e3 / rtf,
                         "floor_bound_rtf": bound, "ratio_to_bound": rtf / bound,
                         "runs": runs})
    print(f"floor: one hop one way {one_way_ms:.3f} ms median (ping-pong, events executor; "
          f"load {floor['loadavg_before']})")
    print(f"offline closed loop ({SCENARIO}, 1 ms plant, 10 ms PID): RTF {off:.0f}")
    print(f"{'loop':<8}{'mode':<10}{'RTF':>7}{'ms/period':>11}{'bound':>8}{'ratio':>7}"
          "  runs (RTF, load before)")
    for r in rows:
        runs = ", ".join(f"{x['real_time_factor']:.1f} ({x['loadavg_before']})"
                         for x in r["runs"])
        print(f"{r['loop']:<8}{r['mode']:<10}{r['rtf_median']:>7.1f}"
              f"{r['ms_per_period']:>11.2f}{r['floor_bound_rtf']:>8.1f}"
              f"{r['ratio_to_bound']:>7.2f}  {runs}")
    print(json.dumps({"bench": "lockstep_loop", "offline_rtf": off,
                      "floor_one_way_ms": one_way_ms, "floor": floor, "loops": rows}))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
