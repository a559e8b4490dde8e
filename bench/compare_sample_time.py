#!/usr/bin/env python3
"""The shipped GS-MPC's sample time, two versions of ``pilot_mpc.py`` in one process: the
ratio new / old that a loaded machine still measures.

``bench_controllers.py --only shipped_gs_mpc`` times the closed loop of one version;
on a machine that other jobs load, two runs differ by 10-20 % and more, and two benches
run side by side by the cores they get. Here both versions answer the same recorded
inputs (measurement, reference, preview of every sample of the closed loop of
``bench_controllers.SHIPPED_SCENARIOS``) sample after sample, in alternating order, and
each sample's thread CPU time is the minimum over ``--repeats`` replays: what the
machine's load adds to one version it adds to the other. The estimator (and everything
but ``pilot_mpc.py``) is the current tree's for both. The commands of the two versions
are compared too (the replay is open loop: inputs of the current version's closed loop).

Run (``--baseline``: a tree or a ``pilot_mpc.py`` of the old code, e.g. from
``git archive <commit> airbrake_ros | tar -x -C /tmp/old``)::

    .venv/bin/python bench/compare_sample_time.py record /tmp/inputs.pkl
    .venv/bin/python bench/compare_sample_time.py compare /tmp/inputs.pkl \\
        --baseline /tmp/old --repeats 5
"""

from __future__ import annotations

import importlib.util
import json
import os
import pickle
import sys
import time
from pathlib import Path

import numpy as np

from airbrake_ros.core.units import PA_PER_BAR

sys.path.insert(0, str(Path(__file__).resolve().parent))
from bench_controllers import SHIPPED_SCENARIOS  # noqa: E402
from compare_commands import record_compare_parser, shipped_plant  # noqa: E402


def _controller(plant):
    from airbrake_ros.analysis.twin import offline_controller

    return offline_controller(supply_gauge_pa=plant.supply_pressure_gauge_pa)


def record(path: str) -> None:
    """The inputs of every sample of the shipped controller's closed loop on the twin."""
    from airbrake_ros.analysis import comparison

    plant = shipped_plant()
    inputs = {}
    for name in SHIPPED_SCENARIOS:
        gs = _controller(plant)
        samples = []

        def law(t, r, y, preview=(), gs=gs, samples=samples):
            args = (y / PA_PER_BAR, r / PA_PER_BAR, [v / PA_PER_BAR for v in preview])
            samples.append(args)
            return gs.step(*args).u
        law.preview_samples = gs.mpc.P
        comparison.offline_run(law, name, plant)
        inputs[name] = samples
        print(f"{name}: {len(samples)} samples", flush=True)
    with open(path, "wb") as f:
        pickle.dump(inputs, f)


def _baseline_module(path: str):
    file = Path(path)
    if file.is_dir():
        file = file / "airbrake_ros" / "core" / "control" / "pilot_mpc.py"
    spec = importlib.util.spec_from_file_location("baseline_pilot_mpc", file)
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module      # (dataclasses look their module up)
    spec.loader.exec_module(module)
    return module


def _pair(plant, old_module):
    """(old, new): the current tree's controller and one with the baseline's MPC, each
    with its own estimator."""
    new = _controller(plant)
    estimator = _controller(plant).estimator
    mpc = new.mpc
    old_mpc = old_module.PilotMpc(mpc.pilot, estimator.chamber, mpc.params)
    old = old_module.PilotRelayController(estimator, old_mpc, pwm_deadband=new.pwm_deadband)
    return old, new


def replay(inputs: dict, old_module, repeats: int) -> dict:
    """Per version and scenario: per-sample minimum thread CPU time (us), commands and
    QPs solved."""
    plant = shipped_plant()
    clock = time.thread_time_ns
    out = {"old": {}, "new": {}}
    for name in SHIPPED_SCENARIOS:
        samples = inputs[name]
        n = len(samples)
        best = {key: np.full(n, np.inf) for key in out}
        for rep in range(repeats):
            old, new = _pair(plant, old_module)
            cpu = {key: np.empty(n) for key in out}
            u = {key: np.empty(n) for key in out}
            qp = np.empty(n, dtype=int)
            for k, args in enumerate(samples):
                order = (("old", old), ("new", new)) if (k + rep) % 2 else (
                    ("new", new), ("old", old))
                for key, ctl in order:
                    c0 = clock()
                    res = ctl.step(*args)
                    cpu[key][k] = clock() - c0
                    u[key][k] = res.u
                    if key == "new":
                        qp[k] = res.qp_solves
            for key in out:
                np.minimum(best[key], cpu[key], out=best[key])
                out[key][name] = {"cpu_us": best[key] / 1e3, "u": u[key], "qp": qp}
    return out


def summary(runs: dict) -> dict:
    """p50 / p99 / max of all samples and p50 / p99 by the number of QPs (of the new
    version's samples), per version."""
    qp = np.concatenate([runs["new"][s]["qp"] for s in SHIPPED_SCENARIOS])
    table = {}
    for key in ("old", "new"):
        cpu = np.concatenate([runs[key][s]["cpu_us"] for s in SHIPPED_SCENARIOS])
        row = {"p50": np.percentile(cpu, 50), "p99": np.percentile(cpu, 99),
               "max": cpu.max()}
        for k in sorted(set(qp.tolist())):
            m = qp == k
            if m.sum() >= 20:
                row[f"{k} QP p50"] = np.percentile(cpu[m], 50)
                row[f"{k} QP p99"] = np.percentile(cpu[m], 99)
        table[key] = {name: float(v) for name, v in row.items()}
    table["share_by_qps"] = {str(k): float((qp == k).mean()) for k in sorted(set(qp.tolist()))}
    table["max_du"] = float(max(np.abs(runs["old"][s]["u"] - runs["new"][s]["u"]).max()
                                for s in SHIPPED_SCENARIOS))
    return table


def main() -> None:
    parser, cmp_ = record_compare_parser(__doc__.split("\n")[0])
    cmp_.add_argument("inputs")
    cmp_.add_argument("--baseline", required=True,
                      help="the old code: a tree (its airbrake_ros/core/control/"
                      "pilot_mpc.py) or a pilot_mpc.py")
    cmp_.add_argument("--repeats", type=int, default=5)
    args = parser.parse_args()
    if args.command == "record":
        record(args.path)
        return
    with open(args.inputs, "rb") as f:
        inputs = pickle.load(f)
    load_before = os.getloadavg()[0]
    table = summary(replay(inputs, _baseline_module(args.baseline), args.repeats))
    load_after = os.getloadavg()[0]
    old, new = table["old"], table["new"]
    print(f"{'thread CPU, us':<16}{'old':>8}{'new':>8}{'new/old':>9}")
    for name in old:
        print(f"{name:<16}{old[name]:>8.0f}{new[name]:>8.0f}{new[name] / old[name]:>9.3f}")
    shares = ", ".join(f"{k} QPs {100 * v:.1f} %" for k, v in table["share_by_qps"].items())
    print(f"samples: {shares}; largest |u_new - u_old| {table['max_du']:.3e}")
    print(f"load average (1 min) {load_before:.1f} before, {load_after:.1f} after")
    table["load_average_1min"] = [load_before, load_after]
    print(json.dumps({"benchmark": "compare_sample_time", "repeats": args.repeats, **table}))


if __name__ == "__main__":
    main()
