#!/usr/bin/env python3
"""The shipped GS-MPC's closed-loop commands on the twin, recorded and compared sample by
sample: the check that a change of the controller's arithmetic (a faster set-up, a
reordering) does not change what it computes beyond rounding.

Record with one version of the code on the path, record again with the other, compare::

    PYTHONPATH=<old tree> .venv/bin/python bench/compare_commands.py record old.npz
    PYTHONPATH=<new tree> .venv/bin/python bench/compare_commands.py record new.npz
    .venv/bin/python bench/compare_commands.py compare old.npz new.npz

``compare`` prints the largest |u| difference per scenario and the first sample where it
exceeds ``--tolerance`` (a closed loop amplifies a rounding difference where the plan
choice is near a tie; ``airbrake compare --suite envelope`` then says what it costs).
"""

from __future__ import annotations

import argparse

import numpy as np

SCENARIOS = ("paper_steps", "complex_profile", "abs_sine_2bar_5hz", "staircase_0p25bar",
             "ramps_fast")


def shipped_plant():
    """The bench's plant (config/plant.yaml), as the twin runs it."""
    from airbrake_ros.core.parameters import load
    from airbrake_ros.core.plant import PlantParameters
    from airbrake_ros.system import config as config_files

    return load(PlantParameters, [config_files.path("plant.yaml")], "plant_sim")


def record_compare_parser(description: str):
    """(parser, compare sub-parser): ``record PATH`` and ``compare``, whose arguments the
    caller adds."""
    parser = argparse.ArgumentParser(description=description)
    sub = parser.add_subparsers(dest="command", required=True)
    sub.add_parser("record").add_argument("path")
    return parser, sub.add_parser("compare")


def record(path: str, scenarios=SCENARIOS) -> None:
    from airbrake_ros.analysis import comparison

    plant = shipped_plant()
    out = {}
    for name in scenarios:
        rec, _ = comparison.offline_run("gs_mpc", name, plant)
        out[f"{name}_u"] = rec.u
        out[f"{name}_y_pa"] = rec.pressure_pa
        print(f"{name}: {rec.u.size} samples", flush=True)
    np.savez(path, **out)


def compare(first: str, second: str, tolerance: float) -> float:
    a, b = np.load(first), np.load(second)
    worst = 0.0
    for key in a.files:
        if not key.endswith("_u"):
            continue
        if a[key].shape != b[key].shape:
            print(f"{key[:-2]}: different lengths {a[key].size} / {b[key].size}")
            worst = np.inf
            continue
        d = np.abs(a[key] - b[key])
        over = np.flatnonzero(d > tolerance)
        first_over = f", first above {tolerance:g} at sample {over[0]}" if over.size else ""
        print(f"{key[:-2]}: max |du| {d.max():.3e} over {d.size} samples{first_over}")
        worst = max(worst, float(d.max()))
    print(f"largest |du| {worst:.3e}")
    return worst


def main() -> None:
    parser, cmp_ = record_compare_parser(__doc__.split("\n")[0])
    cmp_.add_argument("first")
    cmp_.add_argument("second")
    cmp_.add_argument("--tolerance", type=float, default=1e-9)
    args = parser.parse_args()
    if args.command == "record":
        record(args.path)
    else:
        compare(args.first, args.second, args.tolerance)


if __name__ == "__main__":
    main()
