#!/usr/bin/env python3
"""Tune the baseline PID (paper Eq. 1) on the simulated plant for the paper's step tests.

The loop is the offline closed loop of ``airbrake_ros.core.closed_loop`` (the same
arithmetic as the lockstep bench) on ``config/scenarios/paper_steps.yaml`` with the plant of
``config/plant.yaml``. The cost, summed over the six steps (2, 3, 4 bar charges and their
releases), is

    J = sum IAE  +  2 * max(0, overshoot% - 2)  +  50 * max(0, |sse| - 0.02 bar)
        + 2 per step that never settles into the 2 % band
        + 0.01 * (PWM switchings of the solenoids while the reference holds, after settling)

i.e. the fastest response that still meets the bench's acceptance limits (overshoot at most
2 %, steady-state error at most 0.02 bar) without hunting. Gains (Kp, Ki, Kd, derivative
filter time constant, integral band) are searched by differential evolution over a box,
then polished by Nelder-Mead from its result and from several starting points; the best is
printed with its metrics and as YAML for ``config/pid.yaml``. Run:

    .venv/bin/python tools/tune_pid.py [--plant config/plant.yaml] [--evaluations 200]
"""

from __future__ import annotations

import argparse
import math
import time

import numpy as np
from scipy.optimize import differential_evolution, minimize

from airbrake_ros.system.config import config_dir
from airbrake_ros.core.closed_loop import simulate
from airbrake_ros.core.metrics import format_table, step_metrics
from airbrake_ros.core.parameters import build, load
from airbrake_ros.core.control.pid import PidController, PidParameters
from airbrake_ros.core.plant import PlantParameters
from airbrake_ros.core.reference import ReferenceProfile, ScenarioParameters

BAR = 1e5
# Search box of (Kp, Ki, Kd, derivative filter time constant, integral band)
BOUNDS = [(0.1, 2.0), (0.0, 8.0), (0.0, 0.2), (0.0, 0.02), (0.02, 1.0)]
# Nelder-Mead polishing starts (the cost is rough: the PWM dead band makes it jump)
STARTS = [(0.5, 2.0, 0.05, 0.005, 0.2), (0.8, 2.0, 0.08, 0.002, 0.1),
          (1.0, 4.0, 0.1, 0.005, 0.1), (0.8, 3.0, 0.09, 0.003, 0.1),
          (1.2, 5.0, 0.12, 0.005, 0.08), (0.7, 4.0, 0.07, 0.005, 0.15)]


def evaluate(plant, profile, gains):
    kp, ki, kd, tf, band = gains
    pid = PidController(build(PidParameters, dict(
        kp_per_bar=kp, ki_per_bar_s=ki, kd_s_per_bar=kd,
        derivative_filter_time_constant_s=tf, integral_band_bar=max(band, 1e-3))))
    rec = simulate(plant, lambda t, r, y: pid.make_step(y / BAR, r / BAR), profile,
                   profile.duration_s)
    return rec, step_metrics(rec.t_s, rec.reference_pa, rec.pressure_pa)


def cost(x, plant, profiles) -> float:
    return sum(cost_one(plant, p, x) for p in profiles)


def cost_one(plant, profile, x) -> float:
    gains = np.abs(x)
    try:
        rec, rows = evaluate(plant, profile, gains)
    except (ValueError, FloatingPointError):
        return 1e3
    j = 0.0
    for m in rows:
        j += m.iae_bar_s
        j += 2.0 * max(0.0, m.overshoot_percent - 2.0)
        j += 50.0 * max(0.0, abs(m.steady_state_error_bar) - 0.02)
        if math.isfinite(m.settling_time_s):
            settled = (rec.t_s >= m.start_time_s + m.settling_time_s) & (
                rec.t_s <= m.end_time_s)
            active = np.abs(rec.u[settled]) > 0.1
            j += 0.01 * np.count_nonzero(np.diff(active.astype(int)))
        else:
            j += 2.0
    return j


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--plant", default=str(config_dir() / "plant.yaml"))
    ap.add_argument("--scenario", action="append",
                    help="scenario files (default: paper_steps and step_4bar: the chained "
                         "steps and a step from rest)")
    ap.add_argument("--evaluations", type=int, default=200,
                    help="Nelder-Mead evaluations per start")
    ap.add_argument("--generations", type=int, default=12,
                    help="differential evolution generations (population 8 x 5)")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--seed", type=int, default=1)
    args = ap.parse_args()
    plant = load(PlantParameters, [args.plant], "plant_sim")
    scenarios = args.scenario or [str(config_dir() / "scenarios" / f"{n}.yaml")
                                  for n in ("paper_steps", "step_4bar")]
    profiles = [ReferenceProfile.from_parameters(
        load(ScenarioParameters, [f], "reference_generator")) for f in scenarios]
    t0 = time.time()
    best = differential_evolution(cost, BOUNDS, args=(plant, profiles), seed=args.seed,
                                  maxiter=args.generations, popsize=8, tol=1e-3,
                                  polish=False, workers=args.workers, updating="deferred")
    print(f"differential evolution -> {np.round(best.x, 4).tolist()} J={best.fun:.3f}",
          flush=True)
    for start in [tuple(best.x)] + STARTS:
        res = minimize(cost, start, args=(plant, profiles), method="Nelder-Mead",
                       options=dict(maxfev=args.evaluations, xatol=1e-4, fatol=1e-3))
        print(f"start {start} -> {np.round(np.abs(res.x), 4).tolist()} J={res.fun:.3f}",
              flush=True)
        if best is None or res.fun < best.fun:
            best = res
    kp, ki, kd, tf, band = np.abs(best.x)
    print(f"\nsearch took {time.time() - t0:.0f} s; best J = {best.fun:.3f}")
    for f, profile in zip(scenarios, profiles):
        _, rows = evaluate(plant, profile, (kp, ki, kd, tf, band))
        print(format_table(rows, f"best PID on {f} (offline loop):"))
    print("\npid_controller:\n  ros__parameters:\n"
          f"    kp_per_bar: {kp:.4f}\n    ki_per_bar_s: {ki:.4f}\n"
          f"    kd_s_per_bar: {kd:.4f}\n    derivative_filter_time_constant_s: {tf:.4f}\n"
          f"    integral_band_bar: {max(band, 1e-3):.4f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
