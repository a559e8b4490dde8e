#!/usr/bin/env python3
"""Tune the baseline PID on the envelope suite, with the objective the GS-MPC is judged by.

The loop is the offline twin of the lockstep bench (``core.closed_loop.simulate``, sample
for sample the DDS run) with the plant of ``config/plant.yaml``; every scenario of the
suite (``config/suites/envelope.yaml``) is scored by ``analysis.record.summary``, the
scoreboard's figures. The objective, the smaller the better, is (doc/pid_tuning.md)

    J = mean_s ln(IAE_s / IAE0_s) + mean_s ln(RMS_s / RMS0_s)
        + W mean_s [ g(OS_s; 0.05 bar) + g(hold |e|_s; 0.03 bar) + g(hold p-p_s; 0.04 bar)
                     + g(hold sw/s_s; 2 /s) + g(rise/bound_s; 1.1) ]

over the scenarios s, with IAE0, RMS0 those of the reference PID (``config/pid_paper.yaml``,
Eq. 1 tuned on the paper's steps), g(x; goal) = ln(1 + max(0, x - goal) / goal) the
excess over the issue's goal (0 when met; n/a counts 0), W = 0.25. The two tracking terms
are the suite's geometric-mean ratios; the goal terms are those of issue 11, section 4.

Search: differential evolution over a box of the gains and aids (``SEARCH``), then
Nelder-Mead from its best point; ``nice -n 10`` and ``--workers`` processes (one scenario
each). ``--evaluate FILE`` only scores a parameter file; ``--holdout`` also scores the
held-out suite (``config/suites/envelope_holdout.yaml``) and the supply 5.0 and 7.0 bar
variants of the envelope suite (the PID as configured, and told the supply: its pilot fill
model's ``supply_pressure_gauge_bar``); ``--ablation`` scores the PID with each aid
switched off. Run:

    nice -n 10 .venv/bin/python tools/tune_pid.py [--generations 12] [--workers 2]
    .venv/bin/python tools/tune_pid.py --evaluate config/pid.yaml --holdout
"""

from __future__ import annotations

import argparse
import math
import time
from dataclasses import replace
from multiprocessing import Pool
from pathlib import Path

import numpy as np
from scipy.optimize import differential_evolution, minimize

from airbrake_ros.analysis import record as experiment
from airbrake_ros.analysis.suite import load_suite
from airbrake_ros.core.closed_loop import simulate
from airbrake_ros.core.control.pid import PidController, PidParameters
from airbrake_ros.core.parameters import load
from airbrake_ros.core.plant import PlantParameters
from airbrake_ros.core.reference import ReferenceProfile, ScenarioParameters
from airbrake_ros.core.units import PA_PER_BAR
from airbrake_ros.system import config as config_files

#: The searched parameters and their boxes; the others stay at the starting file's values.
SEARCH = (
    ("feedforward_gain", 0.6, 1.3),
    ("feedforward_lead_s", 0.0, 0.12),
    ("feedforward_vent_lead_s", 0.0, 0.12),
    ("feedforward_lead_filter_s", 0.005, 0.1),
    ("hold_release_band_bar", 0.01, 0.03),    # at most the goal for the hold error
    ("hold_band_share", 0.2, 1.0),            # hold_band_bar / hold_release_band_bar
    ("hold_settle_s", 0.0, 0.4),
    ("kp_per_bar", 0.0, 2.0),
    ("ki_per_bar_s", 0.0, 5.0),
    ("kd_s_per_bar", 0.0, 0.1),
    ("derivative_filter_time_constant_s", 0.0, 0.03),
    ("integral_band_bar", 0.02, 1.0),
)
#: Goals of issue 11, section 4: (summary key, goal) for the excess terms.
GOALS = (("worst_overshoot_bar", 0.05), ("hold_mean_abs_error_bar", 0.03),
         ("hold_ripple_bar", 0.04), ("hold_switchings_per_s", 2.0),
         ("worst_rise_ratio_to_bound", 1.1))
GOAL_WEIGHT = 0.25
#: Tracking terms: the suite's geometric-mean ratios to the reference PID.
TRACKING = ("iae_bar_s", "rms_error_bar")


def plant_parameters(supply_gauge_bar: float | None = None) -> PlantParameters:
    plant = load(PlantParameters, [config_files.path("plant.yaml")], "plant_sim")
    if supply_gauge_bar is not None:
        plant = replace(plant, supply_pressure_gauge_pa=supply_gauge_bar * PA_PER_BAR)
    return plant


def profile(scenario: str) -> ReferenceProfile:
    return ReferenceProfile.from_parameters(load(
        ScenarioParameters, [config_files.scenario(scenario)], "reference_generator"))


def score(job: tuple[PidParameters, str, PlantParameters]) -> dict:
    """The scoreboard's summary of one scenario run by one PID."""
    params, scenario, plant = job
    pid = PidController(params, atmospheric_pressure_pa=plant.atmospheric_pressure_pa)
    ref = profile(scenario)
    loop = simulate(plant, lambda t, r, y: pid.make_step(y / PA_PER_BAR, r / PA_PER_BAR),
                    ref, ref.duration_s)
    rec = experiment.record_from_loop(loop, "pid")
    rows = experiment.analyse(rec, plant)
    return experiment.summary(rec, rows, experiment.holds(rec))


def excess(value: float, goal: float) -> float:
    """ln(1 + relative excess over the goal); 0 when met or undefined."""
    if value is None or not math.isfinite(value):
        return 0.0
    return math.log1p(max(0.0, value - goal) / goal)


def objective(results: list[dict], reference: list[dict]) -> tuple[float, dict]:
    """J and its terms (see the module docstring)."""
    terms = {}
    for key in TRACKING:
        terms[key] = float(np.mean([math.log(r[key] / b[key])
                                    for r, b in zip(results, reference)]))
    for key, goal in GOALS:
        terms[key] = GOAL_WEIGHT * float(np.mean([excess(r[key], goal) for r in results]))
    return sum(terms.values()), terms


def with_vector(base: PidParameters, x) -> PidParameters:
    values = dict(zip((name for name, _lo, _hi in SEARCH), (float(v) for v in x)))
    values["hold_band_bar"] = values.pop("hold_band_share") * values["hold_release_band_bar"]
    return replace(base, **values)


def vector_of(params: PidParameters) -> list[float]:
    out = []
    for name, lo, hi in SEARCH:
        v = (params.hold_band_bar / params.hold_release_band_bar
             if name == "hold_band_share" else getattr(params, name))
        out.append(min(max(v, lo), hi))
    return out


class Suite:
    """The scenarios of a suite on one plant, scored in ``workers`` processes."""

    def __init__(self, scenarios: list[str], plant: PlantParameters, pool: Pool | None):
        self.scenarios, self.plant, self.pool = scenarios, plant, pool

    def run(self, params: PidParameters) -> list[dict]:
        jobs = [(params, s, self.plant) for s in self.scenarios]
        return list(self.pool.map(score, jobs)) if self.pool else [score(j) for j in jobs]


def load_pid(path: str | Path) -> PidParameters:
    return load(PidParameters, [Path(path)], "pid_controller")


def search(suite: Suite, reference: list[dict], start: PidParameters, *, generations: int,
           sweeps: int, evaluations: int, seed: int, log) -> PidParameters:
    """Differential evolution (``generations``, none by default: random points of a
    12-dimensional box are rarely better than a physically reasoned start), then bounded
    Powell line searches from the best point (``sweeps`` over every direction), then
    Nelder-Mead (``evaluations`` runs). Every run is one scoring of the whole suite."""
    lows = np.array([lo for _n, lo, _h in SEARCH])
    highs = np.array([hi for _n, _l, hi in SEARCH])
    runs = [0]
    best = [math.inf, np.array(vector_of(start))]

    def cost(x) -> float:
        x = np.clip(x, lows, highs)
        try:
            j, _terms = objective(suite.run(with_vector(start, x)), reference)
        except (ValueError, FloatingPointError, ZeroDivisionError):
            j = 1e3
        runs[0] += 1
        if j < best[0]:
            best[:] = [j, x.copy()]
            log(f"  run {runs[0]}: J = {j:.4f} at {np.round(x, 4).tolist()}")
        elif runs[0] % 25 == 0:
            log(f"  run {runs[0]}: best J = {best[0]:.4f}")
        return j

    cost(best[1])
    bounds = list(zip(lows, highs))
    if generations > 0:
        differential_evolution(cost, bounds, seed=seed, maxiter=generations, popsize=6,
                               tol=1e-4, polish=False, x0=best[1], init="sobol")
        log(f"differential evolution: J = {best[0]:.4f} after {runs[0]} runs")
    if sweeps > 0:
        minimize(cost, best[1], method="Powell", bounds=bounds,
                 options=dict(maxiter=sweeps, xtol=1e-3, ftol=1e-4))
        log(f"Powell: J = {best[0]:.4f} after {runs[0]} runs")
    if evaluations > 0:
        minimize(cost, best[1], method="Nelder-Mead",
                 options=dict(maxfev=evaluations, xatol=1e-4, fatol=1e-4))
        log(f"Nelder-Mead: J = {best[0]:.4f} after {runs[0]} runs")
    return with_vector(start, best[1])


def table(scenarios: list[str], results: list[dict]) -> str:
    cols = (("iae_bar_s", ".3f"), ("rms_error_bar", ".3f"), ("worst_overshoot_bar", ".3f"),
            ("worst_overshoot_percent", ".1f"), ("hold_mean_abs_error_bar", ".3f"),
            ("hold_ripple_bar", ".3f"), ("hold_switchings_per_s", ".1f"),
            ("switchings_per_s", ".1f"), ("worst_rise_ratio_to_bound", ".2f"))
    head = ("| scenario | IAE (bar s) | RMS (bar) | OS (bar) | OS (%) | hold abs e (bar) | "
            "hold p-p (bar) | hold sw/s | sw/s | rise/bound |")
    lines = [head, "|" + "---|" * 10]
    for s, r in zip(scenarios, results):
        cells = ["n/a" if r[k] is None or not math.isfinite(r[k]) else format(r[k], f)
                 for k, f in cols]
        lines.append(f"| {s} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def report(name: str, suite: Suite, params: PidParameters, reference: list[dict]) -> None:
    results = suite.run(params)
    j, terms = objective(results, reference)
    print(f"\n{name}: J = {j:.4f} (" + ", ".join(f"{k} {v:+.3f}" for k, v in terms.items())
          + ")")
    print(table(suite.scenarios, results))


def yaml_of(params: PidParameters) -> str:
    names = [n for n, _l, _h in SEARCH if n != "hold_band_share"]
    names.append("hold_band_bar")
    return "\n".join(f"    {n}: {getattr(params, n):.4f}" for n in names)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--start", default=str(config_files.path("pid.yaml")),
                    help="parameter file the search starts from (default config/pid.yaml)")
    ap.add_argument("--reference", default=str(config_files.path("pid_paper.yaml")),
                    help="the PID the tracking ratios are taken against")
    ap.add_argument("--suite", default="envelope")
    ap.add_argument("--generations", type=int, default=0,
                    help="differential evolution generations (population 6 x 12)")
    ap.add_argument("--sweeps", type=int, default=2, help="Powell sweeps")
    ap.add_argument("--evaluations", type=int, default=200, help="Nelder-Mead runs")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--evaluate", help="only score this parameter file")
    ap.add_argument("--ablation", action="store_true",
                    help="also score the tuned PID with each aid switched off")
    ap.add_argument("--holdout", action="store_true",
                    help="also score the held-out suite and the supply 5.0/7.0 bar variants")
    args = ap.parse_args()

    def log(text: str) -> None:
        print(text, flush=True)

    with Pool(args.workers) if args.workers > 1 else _NoPool() as pool:
        pool = pool if args.workers > 1 else None
        scenarios = load_suite(args.suite).scenarios
        suite = Suite(scenarios, plant_parameters(), pool)
        reference_pid = load_pid(args.reference)
        reference = suite.run(reference_pid)
        t0 = time.time()
        if args.evaluate:
            best = load_pid(args.evaluate)
        else:
            best = search(suite, reference, load_pid(args.start),
                          generations=args.generations, sweeps=args.sweeps,
                          evaluations=args.evaluations, seed=args.seed, log=log)
            log(f"search took {time.time() - t0:.0f} s\n\npid_controller:\n"
                f"  ros__parameters:\n{yaml_of(best)}")
        report(f"reference PID ({args.reference})", suite, reference_pid, reference)
        report("tuned PID" if not args.evaluate else args.evaluate, suite, best, reference)
        if args.ablation:
            ablation(suite, best, reference)
        if args.holdout:
            holdout(best, reference_pid, scenarios, pool)
    return 0


def holdout(best: PidParameters, reference_pid: PidParameters, scenarios: list[str],
            pool) -> None:
    held = Suite(load_suite("envelope_holdout").scenarios, plant_parameters(), pool)
    held_reference = held.run(reference_pid)
    report("held-out suite, reference PID", held, reference_pid, held_reference)
    report("held-out suite, tuned PID", held, best, held_reference)
    for supply in (5.0, 7.0):
        variant = Suite(scenarios, plant_parameters(supply), pool)
        variant_reference = variant.run(reference_pid)
        report(f"supply {supply} bar, reference PID", variant, reference_pid,
               variant_reference)
        report(f"supply {supply} bar, tuned PID (its fill model at "
               f"{best.supply_pressure_gauge_bar} bar)", variant, best, variant_reference)
        told = replace(best, supply_pressure_gauge_bar=supply)
        report(f"supply {supply} bar, tuned PID told the supply", variant, told,
               variant_reference)


#: What each aid is worth: the tuned PID with one aid switched off (or feedback added).
ABLATION = (
    ("without the leads", dict(feedforward_lead_s=0.0, feedforward_vent_lead_s=0.0)),
    ("without the vent lead", dict(feedforward_vent_lead_s=0.0)),
    ("without hold trims", dict(hold_settle_s=0.0)),
    ("without hold logic", dict(hold_band_bar=0.0, hold_release_band_bar=0.0)),
    ("with Kp = 0.1 /bar", dict(kp_per_bar=0.1)),
    ("with Kp = 0.3 /bar, Kd = 0.02 s/bar", dict(kp_per_bar=0.3, kd_s_per_bar=0.02)),
)


def ablation(suite: Suite, best: PidParameters, reference: list[dict]) -> None:
    print("\n| PID | J | IAE term | RMS term | goal terms |\n|---|---|---|---|---|")
    for name, change in (("tuned", {}),) + ABLATION:
        j, terms = objective(suite.run(replace(best, **change)), reference)
        goals = j - terms["iae_bar_s"] - terms["rms_error_bar"]
        print(f"| {name} | {j:+.3f} | {terms['iae_bar_s']:+.3f} | "
              f"{terms['rms_error_bar']:+.3f} | {goals:+.3f} |", flush=True)


class _NoPool:
    def __enter__(self):
        return None

    def __exit__(self, *exc):
        return False


if __name__ == "__main__":
    raise SystemExit(main())
