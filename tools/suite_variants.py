"""The robustness variants of ``airbrake robustness`` on a whole suite (doc/mpc.md 12.9).

``airbrake robustness`` runs the six fixed variants on one scenario; this runs every
scenario of a suite on each of them with one controller and prints, per variant, the worst
overshoot of the charges of 1 bar or more, the worst hold error and peak-to-peak (holds of
0.3 bar or more, settled half), the worst rise against the physical bound and the suite's
IAE; on the nominal plant also the geometric mean of the IAE ratio to the PID.

    .venv/bin/python tools/suite_variants.py [--suite envelope] [--controller gs_mpc]
        [--can-latency [seed]]

``--can-latency``: the nominal plant through the CAN path's latency (the twin of the CAN
loop, ``airbrake compare --twin-can-latency``) with the given seed of the draws instead of
the variants.
"""

from __future__ import annotations

import argparse
import math
import time

from airbrake_ros.analysis import comparison, suite
from airbrake_ros.analysis import record as experiment
from airbrake_ros.core.can.path_model import CanPathModel
from airbrake_ros.core.parameters import load
from airbrake_ros.core.plant import PlantParameters
from airbrake_ros.system import config as config_files


def _worst(board: suite.Scoreboard, label: str) -> str:
    os_pct, os_bar, where, rise = 0.0, 0.0, "", 0.0
    for score in board.scores:
        for m in score.steps[label]:
            if m.direction != "charge" or m.target_bar - m.start_pressure_bar < 1.0 - 1e-6:
                continue
            if m.overshoot_percent > os_pct:
                os_pct, os_bar = m.overshoot_percent, m.overshoot_bar
                where = f"{score.scenario} {m.start_pressure_bar:.2f} -> {m.target_bar:.2f}"
            if math.isfinite(m.rise_time_ratio_to_bound):
                rise = max(rise, m.rise_time_ratio_to_bound)
    results = [s.results[label] for s in board.scores]
    line = (f"charge OS {os_pct:5.2f} % ({os_bar:.3f} bar, {where}), rise/bound {rise:.3f}, "
            f"hold |e| {max(r['hold_mean_abs_error_bar'] for r in results):.3f} bar, "
            f"p-p {max(r['hold_ripple_bar'] for r in results):.3f} bar, "
            f"IAE {sum(r['iae_bar_s'] for r in results):.3f} bar s")
    if len(board.controllers) > 1:
        line += f", geomean {board.iae_ratio_geometric_mean(label):.4f}"
    return line


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--suite", default="envelope")
    ap.add_argument("--controller", default="gs_mpc",
                    help="a controller spec as for airbrake compare (gs_mpc:FILE)")
    ap.add_argument("--can-latency", type=int, nargs="?", const=1, default=None,
                    metavar="SEED")
    args = ap.parse_args()
    base = load(PlantParameters, [config_files.path("plant.yaml")], "plant_sim")
    label = comparison.controller_label(args.controller)
    began = time.perf_counter()
    if args.can_latency is not None:
        board = suite.run_suite(args.suite, ["pid", args.controller],
                                can_path=CanPathModel(seed=args.can_latency))
        print(f"CAN latency, seed {args.can_latency}: {_worst(board, label)}")
    else:
        for variant in comparison.VARIANTS:
            plant = variant.plant(base)

            def run(spec, scenario, plant=plant, noise=variant.noise_std_bar):
                loop, rows = comparison.offline_run(spec, scenario, plant,
                                                    noise_std_bar=noise)
                return (experiment.record_from_loop(loop, comparison.controller_label(spec)),
                        rows)
            nominal = variant is comparison.VARIANTS[0]
            controllers = ["pid", args.controller] if nominal else [args.controller]
            board = suite.run_suite(args.suite, controllers, plant=plant, run=run)
            print(f"{variant.name}: {_worst(board, label)}", flush=True)
    print(f"({time.perf_counter() - began:.0f} s)")


if __name__ == "__main__":
    main()
