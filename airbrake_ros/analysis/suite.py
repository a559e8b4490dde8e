"""A scenario suite, on the offline twin or the bench, and its scoreboard (``airbrake
compare --suite``).

A suite is a named list of scenarios, a parameter file in ``config/suites/`` (section
``airbrake_suite``, like the bench's ``airbrake_bench``). :func:`run_suite` runs every
scenario with each controller on the ROS-free twin of the lockstep bench
(``analysis.comparison.offline_run``, sample for sample the DDS run) and scores each run
with :func:`analysis.record.summary`, the same figures as the ``summary`` of a bench run's
``metrics.json``. The scoreboard puts them side by side with the ratio of every controller
to the first one (the baseline, the PID by default) and the geometric mean of the IAE
ratio over the suite; :func:`write_scoreboard` writes it as Markdown and JSON, and
:func:`run_suite` one plot per scenario. Given a ``run`` of its own, :func:`run_suite`
scores runs made elsewhere the same way: ``airbrake compare --suite S --bench sim`` passes
one that runs each scenario on the bench over DDS (the layer above this one) and reads
its bag back.
"""

from __future__ import annotations

import json
import math
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable, Sequence

from airbrake_ros.analysis import comparison
from airbrake_ros.analysis import record as experiment
from airbrake_ros.core.can.path_model import CanPathModel
from airbrake_ros.core.metrics import HoldMetrics, StepMetrics
from airbrake_ros.core.parameters import ParameterError, ParameterSet, load, param
from airbrake_ros.core.plant import PlantParameters
from airbrake_ros.core.units import PA_PER_BAR
from airbrake_ros.system import config as config_files

#: The scoreboard's columns: key of :func:`analysis.record.summary`, header, format.
SCORE_COLUMNS = (
    ("iae_bar_s", "IAE (bar s)", ".3f"),
    ("rms_error_bar", "RMS (bar)", ".3f"),
    ("worst_overshoot_bar", "OS (bar)", ".3f"),
    ("worst_overshoot_percent", "OS (%)", ".1f"),
    ("hold_mean_abs_error_bar", "hold abs e (bar)", ".3f"),
    ("hold_ripple_bar", "hold p-p (bar)", ".3f"),
    ("hold_switchings_per_s", "hold sw/s", ".1f"),
    ("switchings_per_s", "sw/s", ".1f"),
    ("worst_rise_ratio_to_bound", "rise/bound", ".2f"),
)


@dataclass(frozen=True)
class SuiteParameters(ParameterSet):
    """A suite file's ``airbrake_suite`` section."""

    description: str = param("", "what the suite covers")
    scenarios: list = param([], "scenario names (config/scenarios/) or files", item=str)

    def validate(self) -> None:
        if not self.scenarios:
            raise ParameterError("scenarios", "a suite needs at least one scenario")
        for name in self.scenarios:
            config_files.scenario(name)  # FileNotFoundError names the known scenarios


def suite_path(name_or_path: str) -> Path:
    """A suite by name (``config/suites/<name>.yaml``) or by file path."""
    candidate = Path(name_or_path)
    if candidate.suffix in (".yaml", ".yml") and candidate.is_file():
        return candidate.resolve()
    folder = config_files.config_dir() / "suites"
    p = folder / f"{name_or_path}.yaml"
    if not p.is_file():
        known = sorted(q.stem for q in folder.glob("*.yaml"))
        raise FileNotFoundError(f"unknown suite '{name_or_path}'; known: " + ", ".join(known))
    return p


def load_suite(name_or_path: str) -> SuiteParameters:
    return load(SuiteParameters, [suite_path(name_or_path)], "airbrake_suite")


def _ratio(value: float, baseline: float) -> float:
    if not (math.isfinite(value) and math.isfinite(baseline)) or baseline == 0.0:
        return math.nan
    return value / baseline


#: The bench of a scoreboard run by :func:`run_suite` without a ``run`` of its own.
TWIN = "offline twin"

#: One run of a suite: ``run(controller_spec, scenario) -> (record, step rows)``, the
#: record as :func:`analysis.record.load_record` or :func:`record_from_loop` make it.
SuiteRun = Callable[[str, str], tuple]


#: ... and of one run with ``can_path``: the twin of the CAN bench's loop.
TWIN_CAN = "offline twin with the CAN path's latency"


def twin_run(plant: PlantParameters, can_path: CanPathModel | None = None) -> SuiteRun:
    """A :data:`SuiteRun` on the ROS-free twin of the lockstep bench with ``plant`` (with
    ``can_path``: of the CAN bench's loop, its latency drawn with the model's seed)."""
    def run(spec: str, scenario: str):
        loop, rows = comparison.offline_run(spec, scenario, plant, can_path=can_path)
        return experiment.record_from_loop(loop, comparison.controller_label(spec)), rows
    return run


@dataclass
class ScenarioScore:
    """Every controller's figures on one scenario."""

    scenario: str
    duration_s: float
    results: dict[str, dict] = field(default_factory=dict)   # controller -> summary
    steps: dict[str, list[StepMetrics]] = field(default_factory=dict)
    holds: dict[str, list[HoldMetrics]] = field(default_factory=dict)
    wall_s: dict[str, float] = field(default_factory=dict)

    def ratios(self, baseline: str) -> dict[str, dict[str, float]]:
        """``{controller: {metric: value / baseline's value}}`` for the other controllers;
        NaN where either is undefined or the baseline's is 0."""
        base = self.results[baseline]
        return {c: {key: _ratio(summary[key], base[key]) for key, _h, _f in SCORE_COLUMNS}
                for c, summary in self.results.items() if c != baseline}


@dataclass
class Scoreboard:
    suite: str
    description: str
    controllers: list[str]
    supply_pressure_gauge_bar: float
    scores: list[ScenarioScore] = field(default_factory=list)
    wall_s: float = 0.0
    bench: str = TWIN

    @property
    def baseline(self) -> str:
        return self.controllers[0]

    def iae_ratio_geometric_mean(self, controller: str) -> float:
        """Geometric mean over the suite of the controller's IAE over the baseline's."""
        ratios = [s.ratios(self.baseline)[controller]["iae_bar_s"] for s in self.scores]
        logs = [math.log(r) for r in ratios if math.isfinite(r) and r > 0.0]
        return math.exp(sum(logs) / len(logs)) if logs else math.nan


def run_suite(suite: str, controllers: Sequence[str] = ("pid", "gs_mpc"), *,
              plant: PlantParameters | None = None, plot_dir: Path | None = None,
              log: Callable[[str], None] | None = None, run: SuiteRun | None = None,
              bench: str | None = None, can_path: CanPathModel | None = None
              ) -> Scoreboard:
    """Every scenario of ``suite`` with each controller on the offline twin (with
    ``can_path``: the twin of the CAN bench's loop), or with ``run`` (a
    :data:`SuiteRun`; the CLI's runs the bench over DDS) on ``bench``.

    ``controllers`` name shipped controllers (``comparison.OFFLINE_CONTROLLERS``),
    optionally each with its own parameter file (``gs_mpc:gs_mpc_paper.yaml``,
    :func:`comparison.controller_spec`), each built fresh for every scenario; the first
    is the baseline of the ratios. The scoreboard names them by
    :func:`comparison.controller_label` (``gs_mpc:gs_mpc_paper``). ``plant`` defaults
    to ``config/plant.yaml`` (5.8 bar supply). With ``plot_dir``, one
    ``<scenario>.png`` per scenario (reference, pressures, commands).
    """
    if not controllers:
        raise ValueError("no controller given; known: "
                         + ", ".join(sorted(comparison.OFFLINE_CONTROLLERS)))
    for c in controllers:
        comparison.controller_spec(c)  # ValueError/FileNotFoundError before anything runs
    labels = [comparison.controller_label(c) for c in controllers]
    if len(set(labels)) != len(labels):
        raise ValueError(f"controllers {list(controllers)} are not distinct")
    params = load_suite(suite)
    plant = plant or load(PlantParameters, [config_files.path("plant.yaml")], "plant_sim")
    board = Scoreboard(suite=Path(suite).stem, description=params.description,
                       controllers=labels,
                       supply_pressure_gauge_bar=plant.supply_pressure_gauge_pa / PA_PER_BAR,
                       bench=bench or (TWIN if can_path is None else TWIN_CAN))
    run = run or twin_run(plant, can_path)
    began = time.perf_counter()
    for number, scenario in enumerate(params.scenarios, 1):
        records = {}
        score = None
        for spec, c in zip(controllers, labels):
            t0 = time.perf_counter()
            rec, rows = run(spec, scenario)
            hold_rows = experiment.holds(rec)
            if score is None:
                score = ScenarioScore(scenario, float(rec.t_s[-1] - rec.t_s[0]))
            score.results[c] = experiment.summary(rec, rows, hold_rows)
            score.steps[c], score.holds[c] = rows, hold_rows
            score.wall_s[c] = time.perf_counter() - t0
            records[c] = rec
        board.scores.append(score)
        if plot_dir is not None:
            # a scenario named by a path in config/scenarios/ (holdout/...) plots there
            plot = Path(plot_dir) / f"{score.scenario}.png"
            plot.parent.mkdir(parents=True, exist_ok=True)
            comparison.plot_comparison(
                records, plot,
                f"{score.scenario}: " + " vs ".join(labels) +
                f", supply {board.supply_pressure_gauge_bar:.1f} bar ({board.bench})")
        if log:
            log(f"suite {board.suite} [{number}/{len(params.scenarios)}]: "
                f"{score.scenario} ({score.duration_s:.1f} s) "
                + ", ".join(f"{c} IAE {score.results[c]['iae_bar_s']:.3f} bar s in "
                            f"{score.wall_s[c]:.1f} s" for c in labels))
    board.wall_s = time.perf_counter() - began
    return board


def _cell(value: float, spec: str) -> str:
    return "n/a" if value is None or not math.isfinite(value) else format(value, spec)


def markdown(board: Scoreboard) -> str:
    """The scoreboard as a Markdown table: per scenario a row per controller and a row of
    ratios to the baseline, then the geometric mean of the IAE ratios."""
    headers = ["scenario", "controller"] + [h for _k, h, _f in SCORE_COLUMNS]
    lines = ["| " + " | ".join(headers) + " |", "|" + "---|" * len(headers)]
    for s in board.scores:
        for c in board.controllers:
            cells = [_cell(s.results[c][k], f) for k, _h, f in SCORE_COLUMNS]
            lines.append(f"| {s.scenario} | {c} | " + " | ".join(cells) + " |")
        for c, ratios in s.ratios(board.baseline).items():
            cells = [_cell(ratios[k], ".2f") for k, _h, _f in SCORE_COLUMNS]
            lines.append(f"| {s.scenario} | {c}/{board.baseline} | " + " | ".join(cells)
                         + " |")
    lines.append("")
    for c in board.controllers[1:]:
        lines.append(f"Geometric mean over the suite of the IAE ratio {c}/{board.baseline}: "
                     f"{_cell(board.iae_ratio_geometric_mean(c), '.3f')}")
    lines.append(f"Suite '{board.suite}' ({len(board.scores)} scenarios, "
                 f"{sum(s.duration_s for s in board.scores):.1f} s each controller), "
                 f"supply {board.supply_pressure_gauge_bar:.1f} bar, {board.bench}: "
                 f"{board.wall_s:.1f} s wall")
    return "\n".join(lines)


def as_dict(board: Scoreboard) -> dict:
    """Everything of the scoreboard for ``scoreboard.json`` (NaN as None)."""
    return experiment.finite_or_none({
        "suite": board.suite, "description": board.description,
        "controllers": board.controllers, "baseline": board.baseline,
        "supply_pressure_gauge_bar": board.supply_pressure_gauge_bar,
        "bench": board.bench, "wall_s": board.wall_s,
        "iae_ratio_geometric_mean": {c: board.iae_ratio_geometric_mean(c)
                                     for c in board.controllers[1:]},
        "scenarios": [{
            "scenario": s.scenario, "duration_s": s.duration_s, "wall_s": s.wall_s,
            "results": s.results, "ratios": s.ratios(board.baseline),
            "holds": {c: [h.to_dict() for h in rows] for c, rows in s.holds.items()},
            "steps": {c: [m.to_dict() for m in rows] for c, rows in s.steps.items()},
        } for s in board.scores],
    })


def write_scoreboard(board: Scoreboard, out: Path) -> tuple[Path, Path]:
    """``scoreboard.md`` and ``scoreboard.json`` in ``out``; returns their paths."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    md, js = out / "scoreboard.md", out / "scoreboard.json"
    md.write_text(markdown(board) + "\n")
    js.write_text(json.dumps(as_dict(board), indent=2, allow_nan=False) + "\n")
    return md, js
