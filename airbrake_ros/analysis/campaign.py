"""Robustness as a distribution: a campaign of sampled plants on Dask (issue 11, section 5).

``airbrake robustness --samples N`` draws N plant variants from the distributions of
``config/robustness.yaml`` (:mod:`airbrake_ros.core.plant_distribution`) and runs every
scenario of a suite with each controller on each variant, on the ROS-free twin of the
lockstep bench (``analysis.comparison.offline_run``). One run -- (sample, scenario,
controller) -- is one task (:func:`run_task`, a pure function of its arguments); the tasks
go to a ``dask.distributed`` cluster: a :class:`~distributed.LocalCluster` of worker
processes on this machine, bound to 127.0.0.1, by default, or an existing cluster given by
its scheduler's address. With 0 workers they run one after the other in this process (the
floor of the scaling benchmark, and the reference the distributed run must equal sample
for sample).

Each run is scored on the chamber pressure itself (what a reference transducer on the
bench would record), while the controller sees the sampled sensor: the pressure plus the
sample's offset plus white noise. A hold whose target the variant's supply cannot reach
(the near-supply holds at a low supply) is left out of the hold figures and of the
stability verdict. Per sample and controller the runs of the suite are combined
(:data:`METRICS`: the suite's IAE, the geometric mean and the worst scenario of the IAE
ratio to the baseline controller on the same plant, the worst scenario of every other
figure); per controller and figure the campaign reports the 5th, 50th and 95th
percentile over the samples and the worst sample (which plant, which scenario).
"""

from __future__ import annotations

import hashlib
import json
import math
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable, Sequence

import numpy as np
import yaml

from airbrake_ros.analysis import comparison
from airbrake_ros.analysis import record as experiment
from airbrake_ros.core.parameters import load
from airbrake_ros.core.plant import PlantParameters
from airbrake_ros.core.plant_distribution import (
    DistributionError,
    PlantDistribution,
    PlantSample,
)
from airbrake_ros.core.units import PA_PER_BAR
from airbrake_ros.system import config as config_files

DEFAULT_CONFIG = "robustness.yaml"
CONFIG_SECTION = "airbrake_robustness"

#: A hold is reachable when its target is at least this far below the variant's supply.
REACH_MARGIN_BAR = 0.2
#: Holds of at least this much count for the hold figures (the issue's goals).
MIN_HOLD_TARGET_BAR = 0.3
#: Peak-to-peak of the chamber pressure over a settled hold above which the loop cycles
#: (the issue's goal: at most 0.04 bar, "no limit cycle").
LIMIT_CYCLE_RIPPLE_BAR = 0.04
#: A loop is stable when it finished with finite pressures and no reachable hold's
#: settled window swings more than this peak to peak: five times the limit cycle's
#: ripple, an oscillation across the hold rather than a ripple on it.
STABLE_RIPPLE_BAR = 0.2
#: The robustness goal of issue 11, section 4: stable, no limit cycle, overshoot at most
#: this (of the charges of 1 bar or more, :func:`big_charge_overshoot_percent`).
GOAL_OVERSHOOT_PERCENT = 5.0

PERCENTILES = (5, 50, 95)

#: The figures of one sample and controller over the suite: key, label, format, and how
#: the scenarios combine ("sum", "max"; the IAE ratios are computed against the baseline).
METRICS = (
    ("iae_bar_s", "IAE (bar s, suite)", ".3f", "sum"),
    ("iae_ratio", "IAE ratio (geo. mean)", ".3f", "ratio"),
    ("iae_ratio_max", "IAE ratio (worst)", ".3f", "ratio"),
    ("rms_error_bar", "RMS error (bar)", ".3f", "max"),
    ("big_charge_overshoot_percent", "OS % (charges >= 1 bar)", ".1f", "max"),
    ("worst_overshoot_percent", "OS % (any step)", ".1f", "max"),
    ("worst_overshoot_bar", "OS (bar)", ".3f", "max"),
    ("hold_mean_abs_error_bar", "hold |e| (bar)", ".3f", "max"),
    ("hold_ripple_bar", "hold p-p (bar)", ".3f", "max"),
    ("hold_switchings_per_s", "hold sw/s", ".1f", "max"),
    ("switchings_per_s", "sw/s", ".1f", "max"),
)


# ------------------------------------------------------------------- configuration

def config_path(name_or_path: str | Path | None = None) -> Path:
    """A robustness file by path, or by name in ``config/`` (default robustness.yaml)."""
    if name_or_path is None:
        return config_files.path(DEFAULT_CONFIG)
    p = Path(name_or_path)
    if p.is_file():
        return p.resolve()
    return config_files.path(str(name_or_path))


def load_distribution(name_or_path: str | Path | None = None, *,
                      seed: int | None = None) -> PlantDistribution:
    """The distributions of a robustness file (section ``airbrake_robustness``);
    ``seed`` replaces the file's. Bad content raises :class:`DistributionError`
    naming the file and the entry."""
    path = config_path(name_or_path)
    try:
        doc = yaml.safe_load(path.read_text())
    except yaml.YAMLError as exc:
        raise DistributionError(f"{path}: not YAML: {exc}") from exc
    if not isinstance(doc, dict) or CONFIG_SECTION not in doc:
        raise DistributionError(f"{path}: no '{CONFIG_SECTION}' section")
    section = doc[CONFIG_SECTION]
    if seed is not None and isinstance(section, dict):
        section = {**section, "seed": seed}
    return PlantDistribution.from_mapping(section, where=str(path))


def nominal_plant() -> PlantParameters:
    return load(PlantParameters, [config_files.path("plant.yaml")], "plant_sim")


# -------------------------------------------------------------------------- one run

class SensedController:
    """A loop controller behind the sample's pressure sensor: it sees the chamber
    pressure plus ``offset_pa`` plus white noise of ``noise_std_pa`` (its own stream,
    ``seed``); the reference preview passes through."""

    def __init__(self, law: Callable[..., float], noise_std_pa: float, offset_pa: float,
                 seed: int):
        self.law = law
        self.noise_std_pa = noise_std_pa
        self.offset_pa = offset_pa
        self.rng = np.random.default_rng(seed)
        self.preview_samples = getattr(law, "preview_samples", 0)

    def __call__(self, t_s: float, reference_pa: float, measured_pa: float, *preview):
        y = measured_pa + self.offset_pa
        if self.noise_std_pa > 0.0:
            y += self.rng.normal(0.0, self.noise_std_pa)
        return self.law(t_s, reference_pa, y, *preview)


def _reachable(holds, plant: PlantParameters):
    top = plant.supply_pressure_gauge_pa / PA_PER_BAR - REACH_MARGIN_BAR
    return [h for h in holds if h.target_bar <= top]


def _verdict(holds) -> tuple[bool, bool]:
    """(stable, limit cycle) from the reachable holds of a finished run, those of
    :data:`MIN_HOLD_TARGET_BAR` or more (the vented chamber's holds sit on the exhaust
    floor). A hold that settles off its target is stable: its offset is the hold error."""
    stable, cycling = True, False
    for h in holds:
        if h.target_bar < MIN_HOLD_TARGET_BAR or not math.isfinite(h.ripple_bar):
            continue  # the exhaust floor, or too short a hold to have a settled window
        if h.ripple_bar > STABLE_RIPPLE_BAR:
            stable = False
        if h.ripple_bar > LIMIT_CYCLE_RIPPLE_BAR:
            cycling = True
    return stable, cycling


def big_charge_overshoot_percent(rows) -> float:
    """The worst overshoot (% of the step) of the charges of
    ``analysis.record.RISE_GOAL_MIN_STEP_BAR`` (1 bar) or more: the issue's overshoot
    goals are about those; the percent of a 0.1 bar stair step is not a robustness
    figure. NaN without such a charge."""
    values = [m.overshoot_percent for m in rows if m.direction == "charge"
              and m.target_bar - m.start_pressure_bar >= experiment.RISE_GOAL_MIN_STEP_BAR
              and math.isfinite(m.overshoot_percent)]
    return max(values) if values else math.nan


def run_task(sample: PlantSample, scenario: str, controller: str) -> dict:
    """One scenario with one controller (a spec of ``comparison.controller_spec``) on one
    sampled plant: the figures of ``analysis.record.summary`` over the reachable holds,
    plus ``completed``, ``stable`` and ``limit_cycle``. A plant that cannot be integrated
    (the state diverged) gives ``completed: False``, unstable, the figures NaN."""
    name, files = comparison.controller_spec(controller)
    law = comparison.OFFLINE_CONTROLLERS[name](files, plant=sample.plant)
    sensed = SensedController(law, sample.sensor_noise_std_bar * PA_PER_BAR,
                              sample.sensor_offset_bar * PA_PER_BAR, sample.noise_seed)
    try:
        loop, rows = comparison.offline_run(sensed, scenario, sample.plant)
    except FloatingPointError as exc:
        out = {key: math.nan for key, _l, _f, how in METRICS if how != "ratio"}
        return {**out, "completed": False, "stable": False, "limit_cycle": False,
                "error": str(exc)}
    rec = experiment.record_from_loop(loop, controller)
    finite = bool(np.all(np.isfinite(loop.pressure_pa)))
    holds = _reachable(experiment.holds(rec), sample.plant)
    summary = experiment.summary(rec, rows, holds)   # hold figures: holds >= 0.3 bar
    summary["big_charge_overshoot_percent"] = big_charge_overshoot_percent(rows)
    stable, cycling = _verdict(holds)
    return {**summary, "completed": True, "stable": finite and stable,
            "limit_cycle": cycling, "error": ""}


# ------------------------------------------------------------------------- campaign

@dataclass
class Campaign:
    """Every run of a campaign and where it ran."""

    scenarios: list[str]
    controllers: list[str]          # labels (comparison.controller_label); [0] the baseline
    distribution: PlantDistribution
    samples: list[PlantSample]
    nominal: dict                   # each varied variable's nominal value
    results: dict = field(default_factory=dict)   # (sample index, scenario, label) -> dict
    wall_s: float = 0.0
    executor: str = ""

    @property
    def baseline(self) -> str:
        return self.controllers[0]


def _tasks(samples, scenarios, specs):
    return [(s, sc, spec) for s in samples for sc in scenarios for spec in specs]


def check_scheduler_address(address: str) -> str:
    """``tcp://host:port`` (or ``tls://``), else ValueError."""
    proto, sep, rest = address.partition("://")
    host, _c, port = rest.rpartition(":")
    if not sep or proto not in ("tcp", "tls") or not host or not port.isdigit():
        raise ValueError(f"--scheduler {address!r}: expected tcp://host:port")
    return address


def _source_fingerprint() -> str:
    """A hash of this airbrake_ros's sources and shipped configuration: the workers must
    run the same code on the same files as the process that reads their results."""
    import airbrake_ros
    digest = hashlib.sha256()
    roots = [Path(airbrake_ros.__file__).parent, config_files.config_dir()]
    for root in roots:
        for p in sorted(root.rglob("*")):
            if p.suffix in (".py", ".yaml") and "__pycache__" not in p.parts:
                digest.update(str(p.relative_to(root)).encode() + b"\0" + p.read_bytes())
    return digest.hexdigest()


def _run_serial(tasks, report) -> dict:
    out = {}
    for sample, scenario, spec in tasks:
        out[(sample.index, scenario, spec)] = run_task(sample, scenario, spec)
        report(f"{sample.name}, {scenario}, {spec}")
    return out


def _run_on(client, tasks, report) -> dict:
    from distributed import as_completed
    mine = _source_fingerprint()
    theirs = set(client.run(_source_fingerprint).values())
    if theirs != {mine}:
        raise RuntimeError("the cluster's workers run other airbrake_ros sources or "
                           "config/ files than this process: install the same commit on "
                           "every worker")
    futures = {}
    for sample, scenario, spec in tasks:
        key = f"airbrake-robustness-{sample.index}-{scenario}-{spec}"
        fut = client.submit(run_task, sample, scenario, spec, key=key, pure=False)
        futures[fut] = (sample.index, scenario, spec)
    out = {}
    try:
        for fut in as_completed(list(futures)):
            out[futures[fut]] = fut.result()
            index, scenario, spec = futures[fut]
            report(f"sample {index}, {scenario}, {spec}")
    finally:
        client.cancel(list(futures))
    return out


def _run_at(address: str, tasks, report) -> dict:
    from distributed import Client
    try:
        client = Client(address, timeout=30)
    except OSError as exc:
        raise ConnectionError(f"no Dask scheduler answers at {address}: {exc}") from exc
    with client:
        return _run_on(client, tasks, report)


def _run_local_cluster(workers: int, tasks, report) -> dict:
    import logging

    from distributed import Client, LocalCluster
    # the workers' logs stay quiet below CRITICAL: at shutdown a worker's last heartbeat
    # can meet the closed scheduler and log a traceback at ERROR; a run that fails
    # raises its exception here, in the client, anyway
    with LocalCluster(n_workers=workers, threads_per_worker=1, processes=True,
                      host="127.0.0.1", scheduler_port=0, dashboard_address="127.0.0.1:0",
                      worker_dashboard_address=None,
                      silence_logs=logging.CRITICAL) as cluster, \
            Client(cluster) as client:
        return _run_on(client, tasks, report)


def run_campaign(scenarios: Sequence[str], controllers: Sequence[str] = ("pid", "gs_mpc"),
                 *, samples: int, distribution: PlantDistribution | None = None,
                 workers: int = 2, scheduler: str | None = None,
                 base: PlantParameters | None = None,
                 progress: Callable[[int, int, str], None] | None = None) -> Campaign:
    """Every scenario with each controller on ``samples`` plants of ``distribution``.

    ``workers``: processes of a local cluster (0: this process, no Dask); ``scheduler``:
    the address of an existing cluster instead (``workers`` unused). ``progress(done,
    total, what)`` after each run. The results do not depend on where the runs ran.
    """
    if not scenarios:
        raise ValueError("no scenario to run")
    if not controllers:
        raise ValueError("no controller given")
    for c in controllers:
        comparison.controller_spec(c)   # unknown names and files fail before anything runs
    for s in scenarios:
        config_files.scenario(s)
    labels = [comparison.controller_label(c) for c in controllers]
    if len(set(labels)) != len(labels):
        raise ValueError(f"controllers {list(controllers)} are not distinct")
    if isinstance(workers, bool) or not isinstance(workers, int) or workers < 0:
        raise ValueError(f"workers must be an integer >= 0, got {workers!r}")
    distribution = distribution or load_distribution()
    base = base or nominal_plant()
    drawn = distribution.samples(samples, base)
    campaign = Campaign(list(scenarios), labels, distribution, drawn,
                        distribution.nominal_values(base))
    tasks = _tasks(drawn, scenarios, controllers)
    done = [0]

    def report(what: str) -> None:
        done[0] += 1
        if progress is not None:
            progress(done[0], len(tasks), what)

    began = time.perf_counter()
    if scheduler is not None:
        raw = _run_at(check_scheduler_address(scheduler), tasks, report)
        campaign.executor = f"cluster at {scheduler}"
    elif workers == 0:
        raw = _run_serial(tasks, report)
        campaign.executor = "serial, in process"
    else:
        raw = _run_local_cluster(workers, tasks, report)
        campaign.executor = f"local cluster, {workers} worker processes"
    campaign.wall_s = time.perf_counter() - began
    label_of = dict(zip(controllers, labels))
    campaign.results = {(i, sc, label_of[spec]): r for (i, sc, spec), r in raw.items()}
    return campaign


# ---------------------------------------------------------------------- aggregation

def _max_with_where(values: dict) -> tuple[float, str | None]:
    finite = {k: v for k, v in values.items() if v is not None and math.isfinite(v)}
    if not finite:
        return math.nan, None
    where = max(finite, key=finite.get)
    return finite[where], where


def _ratio(value: float, base: float) -> float:
    if not (math.isfinite(value) and math.isfinite(base)) or base <= 0.0 or value <= 0.0:
        return math.nan
    return value / base


def per_sample(campaign: Campaign) -> dict[str, list[dict]]:
    """``{controller: [one dict per sample]}``: every figure of :data:`METRICS` over the
    suite, each worst-of-scenarios figure with the scenario (``<key>_scenario``), and
    ``stable``, ``limit_cycle``, ``goal_met`` (stable, no limit cycle, overshoot of the
    charges of 1 bar or more within :data:`GOAL_OVERSHOOT_PERCENT`)."""
    out = {}
    for c in campaign.controllers:
        rows = []
        for s in campaign.samples:
            runs = {sc: campaign.results[(s.index, sc, c)] for sc in campaign.scenarios}
            row = {"sample": s.index}
            for key, _l, _f, how in METRICS:
                if how == "sum":
                    row[key] = float(sum(r[key] for r in runs.values()))
                elif how == "max":
                    row[key], row[f"{key}_scenario"] = _max_with_where(
                        {sc: r[key] for sc, r in runs.items()})
            if c != campaign.baseline:
                ratios = {sc: _ratio(r["iae_bar_s"], campaign.results[
                    (s.index, sc, campaign.baseline)]["iae_bar_s"]) for sc, r in runs.items()}
                logs = [math.log(v) for v in ratios.values() if math.isfinite(v)]
                row["iae_ratio"] = math.exp(sum(logs) / len(logs)) if logs else math.nan
                row["iae_ratio_max"], row["iae_ratio_max_scenario"] = _max_with_where(ratios)
            row["stable"] = all(r["stable"] for r in runs.values())
            row["limit_cycle"] = any(r["limit_cycle"] for r in runs.values())
            os_pct = row["big_charge_overshoot_percent"]
            row["goal_met"] = bool(row["stable"] and not row["limit_cycle"] and (
                not math.isfinite(os_pct) or os_pct <= GOAL_OVERSHOOT_PERCENT))
            rows.append(row)
        out[c] = rows
    return out


def statistics(campaign: Campaign, rows: dict[str, list[dict]] | None = None) -> dict:
    """``{controller: {metric: {p5, p50, p95, worst, worst_sample, worst_scenario,
    samples}}, ...}`` over the samples (NaN left out; ``samples`` counts the finite
    ones), and per controller the counts and sample indices of the unstable, the cycling
    and the samples outside the goal."""
    rows = rows or per_sample(campaign)
    out = {}
    for c, per in rows.items():
        stats = {}
        for key, _l, _f, _how in METRICS:
            if key not in per[0]:
                continue   # the baseline has no ratio to itself
            values = np.array([r[key] for r in per], dtype=float)
            finite = values[np.isfinite(values)]
            entry = {f"p{q}": (float(np.percentile(finite, q)) if finite.size else math.nan)
                     for q in PERCENTILES}
            if finite.size:
                worst = int(np.nanargmax(values))
                entry.update(worst=float(values[worst]), worst_sample=per[worst]["sample"],
                             worst_scenario=per[worst].get(f"{key}_scenario"))
            else:
                entry.update(worst=math.nan, worst_sample=None, worst_scenario=None)
            entry["samples"] = int(finite.size)
            stats[key] = entry
        for flag, bad in (("stable", False), ("limit_cycle", True), ("goal_met", False)):
            which = [r["sample"] for r in per if r[flag] == bad]
            stats[flag] = {"count": sum(1 for r in per if r[flag]), "of": len(per),
                           "exceptions": which}
        out[c] = stats
    return out


def _cell(value, spec: str) -> str:
    return "n/a" if value is None or not math.isfinite(value) else format(value, spec)


def _flag_text(flag: str, entry: dict) -> str:
    words = {"stable": "stable", "limit_cycle": "limit cycle", "goal_met": "goal met"}
    listed = ", ".join(str(i) for i in entry["exceptions"][:12])
    more = "..." if len(entry["exceptions"]) > 12 else ""
    tail = {"stable": "unstable", "limit_cycle": "cycling", "goal_met": "outside"}[flag]
    return (f"{words[flag]}: {entry['count']}/{entry['of']}"
            + (f" ({tail}: samples {listed}{more})" if entry["exceptions"] else ""))


def format_table(campaign: Campaign, stats: dict | None = None) -> str:
    """Per controller and figure: p5, p50, p95 and the worst sample (with its scenario)."""
    stats = stats or statistics(campaign)
    lines = [f"{'controller':<20} {'figure':<22} {'p5':>8} {'p50':>8} {'p95':>8} "
             f"{'worst':>8}  worst sample (scenario)"]
    for c, per in stats.items():
        for key, label, spec, _how in METRICS:
            if key not in per:
                continue
            e = per[key]
            where = ("" if e["worst_sample"] is None else f"{e['worst_sample']}"
                     + (f" ({e['worst_scenario']})" if e["worst_scenario"] else ""))
            lines.append(f"{c:<20} {label:<22} {_cell(e['p5'], spec):>8} "
                         f"{_cell(e['p50'], spec):>8} {_cell(e['p95'], spec):>8} "
                         f"{_cell(e['worst'], spec):>8}  {where}")
        lines.append(f"{c:<20} " + "; ".join(_flag_text(f, per[f]) for f in (
            "stable", "limit_cycle", "goal_met")))
    return "\n".join(lines)


def describe(campaign: Campaign) -> str:
    return (f"{len(campaign.samples)} plant samples (seed {campaign.distribution.seed}) x "
            f"{len(campaign.scenarios)} scenarios x {len(campaign.controllers)} controllers "
            f"= {len(campaign.results)} runs on the offline twin, {campaign.executor}: "
            f"{campaign.wall_s:.1f} s wall")


def markdown(campaign: Campaign, stats: dict | None = None) -> str:
    stats = stats or statistics(campaign)
    out = ["# Robustness campaign", "", describe(campaign), "",
           "Scenarios: " + ", ".join(campaign.scenarios) + ".", "",
           "| controller | figure | p5 | p50 | p95 | worst | worst sample (scenario) |",
           "|---|---|---|---|---|---|---|"]
    for c, per in stats.items():
        for key, label, spec, _how in METRICS:
            if key in per:
                e = per[key]
                where = "" if e["worst_sample"] is None else (
                    f"{e['worst_sample']}" + (f" ({e['worst_scenario']})"
                                              if e["worst_scenario"] else ""))
                out.append(f"| {c} | {label} | " + " | ".join(
                    _cell(e[k], spec) for k in ("p5", "p50", "p95", "worst"))
                    + f" | {where} |")
    out.append("")
    for c, per in stats.items():
        out.append(f"- {c}: " + "; ".join(_flag_text(f, per[f]) for f in (
            "stable", "limit_cycle", "goal_met")))
    out += ["", "## Distributions", "", "| variable | distribution | nominal |", "|---|---|---|"]
    for name, dist in campaign.distribution.distributions.items():
        params = ", ".join(f"{k} {v:g}" for k, v in dist.to_dict().items()
                           if k != "distribution")
        out.append(f"| {name} | {dist.kind} ({params}) | {campaign.nominal[name]:g} |")
    out += ["", "## Worst samples", ""]
    worst = sorted({e["worst_sample"] for per in stats.values() for k, e in per.items()
                    if isinstance(e, dict) and e.get("worst_sample") is not None})
    by_index = {s.index: s for s in campaign.samples}
    for i in worst:
        out.append(f"- sample {i}: " + ", ".join(
            f"{k} {v:.4g}" for k, v in by_index[i].values.items()))
    return "\n".join(out)


def as_dict(campaign: Campaign, stats: dict | None = None,
            rows: dict | None = None) -> dict:
    """Everything for ``robustness.json`` (NaN as None): the distributions, every sample's
    drawn values, the statistics, the per-sample figures and every run's figures."""
    rows = rows or per_sample(campaign)
    stats = stats or statistics(campaign, rows)
    return experiment.finite_or_none({
        "bench": "offline twin", "executor": campaign.executor, "wall_s": campaign.wall_s,
        "scenarios": campaign.scenarios, "controllers": campaign.controllers,
        "baseline": campaign.baseline, **campaign.distribution.to_dict(),
        "nominal": campaign.nominal,
        "samples": [{"sample": s.index, "values": s.values,
                     "supply_pressure_gauge_bar": s.plant.supply_pressure_gauge_pa / PA_PER_BAR}
                    for s in campaign.samples],
        "statistics": stats, "per_sample": rows,
        "runs": [{"sample": i, "scenario": sc, "controller": c, **r}
                 for (i, sc, c), r in sorted(campaign.results.items(),
                                             key=lambda kv: (kv[0][0], kv[0][1]))],
    })


def write(campaign: Campaign, out: Path) -> tuple[Path, Path]:
    """``robustness.json`` and ``robustness.md`` in ``out``; returns their paths."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    rows = per_sample(campaign)
    stats = statistics(campaign, rows)
    md, js = out / "robustness.md", out / "robustness.json"
    md.write_text(markdown(campaign, stats) + "\n")
    js.write_text(json.dumps(as_dict(campaign, stats, rows), indent=2, allow_nan=False) + "\n")
    return md, js
