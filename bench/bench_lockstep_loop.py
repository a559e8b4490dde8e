#!/usr/bin/env python3
"""Real-time factor of the simulated bench: offline loop vs lockstep over DDS.

* offline: the ROS-free closed loop (``airbrake_ros.core.closed_loop``: plant at 1 ms,
  PID at 10 ms) on one core;
* lockstep: ``airbrake bench`` with every node in its own process over Fast DDS
  (plant_sim, reference_generator, pid_controller, mcap_recorder), simulated seconds per
  wall second once all are matched (start-up excluded, reported separately).

Prints a table and one JSON line. Run: ``.venv/bin/python bench/bench_lockstep_loop.py``.
"""

from __future__ import annotations

import json
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from airbrake_ros.system.config import config_dir
from airbrake_ros.core.closed_loop import simulate
from airbrake_ros.core.parameters import load
from airbrake_ros.core.control.pid import PidController, PidParameters
from airbrake_ros.core.plant import PlantParameters
from airbrake_ros.core.reference import ReferenceProfile, ScenarioParameters

SCENARIO = "paper_steps"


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


def lockstep_rtf(runs: int = 3) -> list[dict]:
    results = []
    for i in range(runs):
        with tempfile.TemporaryDirectory() as tmp:
            t0 = time.perf_counter()
            proc = subprocess.run(
                [str(Path(sys.executable).parent / "airbrake"), "bench", "--scenario",
                 SCENARIO, "--controller", "pid", "--out", tmp, "--domain-id",
                 str(90 + i)], capture_output=True, text=True)
            total = time.perf_counter() - t0
            if proc.returncode != 0:
                raise SystemExit(proc.stdout + proc.stderr)
            m = json.loads((Path(tmp) / "metrics.json").read_text())
            results.append({"real_time_factor": m["real_time_factor"],
                            "simulated_s": m["simulated_s"], "loop_wall_s": m["wall_s"],
                            "command_wall_s": total})
    return results


def main() -> int:
    off = offline_rtf()
    lock = lockstep_rtf()
    rtfs = sorted(r["real_time_factor"] for r in lock)
    print(f"offline closed loop ({SCENARIO}, 1 ms plant, 10 ms PID): RTF {off:.0f}")
    for r in lock:
        print(f"lockstep over DDS: RTF {r['real_time_factor']:.1f} "
              f"({r['simulated_s']:.1f} s simulated in {r['loop_wall_s']:.2f} s; whole "
              f"command incl. start-up and analysis {r['command_wall_s']:.1f} s)")
    print(json.dumps({"bench": "lockstep_loop", "offline_rtf": off,
                      "lockstep_rtf_median": rtfs[len(rtfs) // 2], "lockstep_runs": lock}))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
