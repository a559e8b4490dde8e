"""GS-MPC against the PID: side-by-side metrics, Fig. 6 / Fig. 10 style plots, robustness.

``airbrake compare`` runs the same scenario on the bench once per controller (every node
its own process, as ``airbrake bench``) and puts the step metrics side by side, with each
rise time as a ratio to the valve's physical bound. ``airbrake robustness`` runs both
controllers on the ROS-free twin of the lockstep bench (``core.closed_loop``, the same
arithmetic sample for sample, a test checks it) for plant variants: supply pressure,
brake chamber volume, sensor noise.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Callable, Sequence

import numpy as np

from airbrake_ros.core.can.path_model import CanPathModel
from airbrake_ros.core.closed_loop import LoopRecord, simulate
from airbrake_ros.core.control.pid import PidController, PidParameters
from airbrake_ros.core.metrics import (
    StepMetrics,
    integral_absolute_error,
    root_mean_square_error_bar,
)
from airbrake_ros.core.parameters import load
from airbrake_ros.core.plant import PlantParameters
from airbrake_ros.core.reference import ReferenceProfile, ScenarioParameters
from airbrake_ros.core.units import PA_PER_BAR
from airbrake_ros.system import config as config_files

#: Goals of the comparison (issue: overshoot, steady-state error, rise against the bound).
GOAL_OVERSHOOT_PERCENT = 2.0
GOAL_SSE_BAR = 0.02
GOAL_RISE_RATIO = 1.3
#: Robustness: stable with overshoot below this in every variant.
ROBUST_OVERSHOOT_PERCENT = 5.0


def _fmt(v: float, spec: str) -> str:
    return "n/a" if v is None or not math.isfinite(v) else format(v, spec)


def side_by_side(rows: dict[str, list[StepMetrics]], title: str = "") -> str:
    """One line per step, each metric as ``controller_a / controller_b / ...``."""
    names = list(rows)
    n = min(len(r) for r in rows.values())
    head = " / ".join(names)
    lines = ([title] if title else []) + [
        f"{'step':<22} {'bound s':>7}  rise s ({head})  [ratio to bound]  settle s  "
        f"OS %  sse bar  IAE bar.s"]
    for i in range(n):
        first = rows[names[0]][i]
        label = f"{i} {first.direction} {first.start_pressure_bar:.1f}->{first.target_bar:.1f}"

        def col(attr, spec):
            return " / ".join(_fmt(getattr(rows[c][i], attr), spec) for c in names)
        lines.append(
            f"{label:<22} {_fmt(first.physical_bound_rise_time_s, '7.3f')}  "
            f"{col('rise_time_s', '.3f')}  [{col('rise_time_ratio_to_bound', '.2f')}]  "
            f"{col('settling_time_s', '.2f')}  {col('overshoot_percent', '.1f')}  "
            f"{col('steady_state_error_bar', '+.3f')}  {col('iae_bar_s', '.3f')}")
    return "\n".join(lines)


def tracking_errors(records: dict[str, object]) -> str:
    """Whole-record IAE and RMS tracking error per controller (ramps and sines too)."""
    parts = []
    for name, rec in records.items():
        iae = integral_absolute_error(rec.t_s, rec.reference_pa - rec.pressure_pa) / PA_PER_BAR
        rms = root_mean_square_error_bar(rec.reference_pa, rec.pressure_pa)
        parts.append(f"{name}: IAE {iae:.3f} bar s, RMS error {rms:.3f} bar")
    return "whole record: " + "; ".join(parts)


def markdown_side_by_side(rows: dict[str, list[StepMetrics]]) -> str:
    """The same table in Markdown (for the docs and the closing notes)."""
    names = list(rows)
    n = min(len(r) for r in rows.values())
    cells = ["step", "bound (s)"] + [f"{what} {c}" for what in (
        "rise (s)", "ratio") for c in names] + [f"{what} {c}" for what in (
        "settle (s)", "OS %", "sse (bar)", "IAE (bar s)") for c in names]
    out = ["| " + " | ".join(cells) + " |", "|" + "---|" * len(cells)]
    for i in range(n):
        first = rows[names[0]][i]
        row = [f"{first.start_pressure_bar:.1f} -> {first.target_bar:.1f} bar",
               _fmt(first.physical_bound_rise_time_s, ".3f")]
        for attr, spec in (("rise_time_s", ".3f"), ("rise_time_ratio_to_bound", ".2f"),
                           ("settling_time_s", ".2f"), ("overshoot_percent", ".2f"),
                           ("steady_state_error_bar", "+.3f"), ("iae_bar_s", ".3f")):
            row += [_fmt(getattr(rows[c][i], attr), spec) for c in names]
        out.append("| " + " | ".join(row) + " |")
    return "\n".join(out)


def plot_comparison(records: dict[str, object], path: Path, title: str) -> None:
    """Paper Fig. 6 / Fig. 10 style: reference and each controller's chamber pressure,
    below it each controller's command. ``records`` hold ``t_s``, ``reference_pa``,
    ``pressure_pa`` (gauge) and ``command_t_s``/``u`` or ``u`` on ``t_s``."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(2, 1, figsize=(10, 7), sharex=True,
                             gridspec_kw={"height_ratios": [3, 1.4]})
    first = next(iter(records.values()))
    axes[0].plot(first.t_s, first.reference_pa / PA_PER_BAR, "k--", lw=1.2, label="reference")
    styles = ("C3", "C0", "C2", "C1")
    for (name, rec), color in zip(records.items(), styles):
        axes[0].plot(rec.t_s, rec.pressure_pa / PA_PER_BAR, color, lw=1.4, label=name)
        t_u = getattr(rec, "command_t_s", rec.t_s)
        axes[1].plot(t_u, rec.u, color, lw=0.9, label=name)
    axes[0].set_ylabel("brake chamber pressure [bar gauge]")
    axes[0].set_title(title)
    axes[0].legend(loc="best")
    axes[0].grid(alpha=0.3)
    axes[1].axhline(0.1, color="grey", lw=0.6, ls=":")
    axes[1].axhline(-0.1, color="grey", lw=0.6, ls=":")
    axes[1].set_ylabel("valve command u [-]")
    axes[1].set_xlabel("time [s]")
    axes[1].set_ylim(-1.1, 1.1)
    axes[1].grid(alpha=0.3)
    axes[1].legend(loc="upper right", fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


# ------------------------------------------------------------------ offline controllers

def offline_pid(files: Sequence[str | Path] = (), plant: PlantParameters | None = None
                ) -> Callable[[float, float, float], float]:
    """The PID of ``pid_controller`` from ``config/pid.yaml`` as a loop controller."""
    pid = PidController(load(PidParameters, list(files) or [config_files.path("pid.yaml")],
                             "pid_controller"))
    return lambda t, r, y: pid.make_step(y / PA_PER_BAR, r / PA_PER_BAR)


class PreviewingLaw:
    """A loop controller that takes the reference preview (``simulate``'s
    ``reference_preview_samples``): ``(t_s, r_pa, y_pa, preview_pa) -> u``."""

    def __init__(self, controller, preview_samples: int):
        self.controller = controller
        self.preview_samples = preview_samples

    def __call__(self, t_s: float, reference_pa: float, measured_pa: float,
                 preview_pa: Sequence[float] = ()) -> float:
        return self.controller.make_step(measured_pa / PA_PER_BAR, reference_pa / PA_PER_BAR,
                                         [v / PA_PER_BAR for v in preview_pa])


def offline_gs_mpc(files: Sequence[str | Path] = (), plant: PlantParameters | None = None,
                   **options) -> Callable[..., float]:
    """Estimator(s) + gain-scheduled MPC of ``config/gs_mpc.yaml`` as a loop controller
    (``options``: those of :func:`airbrake_ros.analysis.twin.offline_controller`), built
    for the supply pressure of ``plant`` (the nodes measure it)."""
    from airbrake_ros.analysis.twin import offline_controller
    from airbrake_ros.core.control.pilot_mpc import PilotRelayController
    if plant is not None:
        options.setdefault("supply_gauge_pa", plant.supply_pressure_gauge_pa)
    gs = offline_controller(files, **options)
    if isinstance(gs, PilotRelayController):
        return PreviewingLaw(gs, gs.mpc.P)
    gs.reset(y_measured=0.0, u_applied=0.0)
    return lambda t, r, y: gs.make_step(y / PA_PER_BAR, r / PA_PER_BAR)


OFFLINE_CONTROLLERS = {"pid": offline_pid, "gs_mpc": offline_gs_mpc}


def controller_spec(spec: str) -> tuple[str, list[Path]]:
    """(controller, parameter files) of ``name`` or ``name:file``: a shipped controller,
    optionally with its own parameter file (a path, or a name in ``config/``) instead
    of its default one (``gs_mpc:gs_mpc_paper.yaml``)."""
    name, _sep, file = spec.partition(":")
    if name not in OFFLINE_CONTROLLERS:
        raise ValueError(f"unknown controller '{name}' in '{spec}'; known: "
                         + ", ".join(sorted(OFFLINE_CONTROLLERS)))
    if not file:
        return name, []
    path = Path(file)
    if not path.is_file():
        path = config_files.config_dir() / file
    if not path.is_file():
        raise FileNotFoundError(f"controller '{spec}': no parameter file {file}")
    return name, [path.resolve()]


def controller_label(spec: str) -> str:
    """How a controller spec is named in tables: ``gs_mpc:gs_mpc_paper`` (file stem)."""
    name, _sep, file = spec.partition(":")
    return f"{name}:{Path(file).stem}" if file else name


#: The controllers' parameter file of the CAN bench (``config/bench_can.yaml`` lists it in
#: its ``params_files``): what the controllers know of the CAN loop (its command delay).
CAN_CONTROLLERS_FILE = "controllers_can.yaml"
#: Each offline controller's default parameter file (its node's).
DEFAULT_FILES = {"pid": "pid.yaml", "gs_mpc": "gs_mpc.yaml"}


def can_controller_files(name: str, files: Sequence[Path]) -> list[Path]:
    """The parameter files of controller ``name`` on the CAN bench's twin, in the CAN
    bench's order (its node's file, the CAN file, the user's): the default file, then the
    CAN bench's controller file over it; a file of its own given instead of the default
    comes last and may override the CAN file (``command_delay_s: 0.0``: a controller that
    does not know the delay)."""
    can = config_files.path(CAN_CONTROLLERS_FILE)
    if files:
        return [can] + list(files)
    return [config_files.path(DEFAULT_FILES[name]), can]


def offline_run(controller: str | Callable[..., float], scenario: str,
                plant: PlantParameters, *, noise_std_bar: float = 0.0, seed: int = 1,
                can_path: CanPathModel | None = None
                ) -> tuple[LoopRecord, list[StepMetrics]]:
    """One scenario closed around the ROS-free plant, with the metrics of the bench.

    ``controller`` names a shipped controller, optionally with its own parameter file
    (:func:`controller_spec`; built fresh for the scenario) or is a loop controller
    ``(t_s, reference_gauge_pa, measured_gauge_pa) -> u`` itself (with a
    ``preview_samples`` attribute it gets the reference preview too). ``can_path``: the
    loop of the CAN bench instead of the lockstep one (its latency, the pressure frames'
    resolution, the reference's phase: :class:`~airbrake_ros.core.can.path_model.
    CanPathModel`), a named controller with the CAN bench's controller file as well
    (:func:`can_controller_files`: the controllers know the loop's delay).
    """
    from airbrake_ros.analysis import record as experiment
    ref = ReferenceProfile.from_parameters(load(
        ScenarioParameters, [config_files.scenario(scenario)], "reference_generator"))
    if isinstance(controller, str):
        name, files = controller_spec(controller)
        if can_path is not None:
            files = can_controller_files(name, files)
        law = OFFLINE_CONTROLLERS[name](files, plant=plant)
    else:
        law = controller
    options = can_path.simulate_options(ref.duration_s) if can_path is not None else {}
    rec = simulate(plant, law, ref, ref.duration_s,
                   measurement_noise_std_pa=noise_std_bar * PA_PER_BAR, seed=seed,
                   reference_preview_samples=getattr(law, "preview_samples", 0), **options)
    return rec, experiment.analyse(rec, plant)


# -------------------------------------------------------------------------- robustness

@dataclass(frozen=True)
class Variant:
    name: str
    supply_gauge_bar: float | None = None
    chamber_volume_factor: float = 1.0
    noise_std_bar: float = 0.0

    def plant(self, base: PlantParameters) -> PlantParameters:
        p = base
        if self.supply_gauge_bar is not None:
            p = replace(p, supply_pressure_gauge_pa=self.supply_gauge_bar * PA_PER_BAR)
        if self.chamber_volume_factor != 1.0:
            k = self.chamber_volume_factor
            # every volume of the chamber times k (dead and full-stroke volume); the
            # spring rate divided by k keeps the stroke between the same pressures
            p = replace(p, chamber_dead_volume_m3=p.chamber_dead_volume_m3 * k,
                        chamber_full_stroke_volume_m3=p.chamber_full_stroke_volume_m3 * k,
                        chamber_spring_rate_n_per_m=p.chamber_spring_rate_n_per_m / k)
        return p


VARIANTS = (
    Variant("nominal (5.8 bar supply)"),
    Variant("supply 5.0 bar", supply_gauge_bar=5.0),
    Variant("supply 7.0 bar", supply_gauge_bar=7.0),
    Variant("chamber volume -25 %", chamber_volume_factor=0.75),
    Variant("chamber volume +25 %", chamber_volume_factor=1.25),
    Variant("sensor noise 0.01 bar", noise_std_bar=0.01),
)


def hold_ripple_bar(rec: LoopRecord, last_s: float = 0.4) -> float:
    """Largest peak-to-peak pressure over the last ``last_s`` of each reference hold: a
    limit cycle shows here even when the step metrics look settled."""
    t, r, y = rec.t_s, rec.reference_pa, rec.pressure_pa
    edges = [0] + [i for i in range(1, r.size) if r[i] != r[i - 1]] + [r.size]
    worst = 0.0
    for a, b in zip(edges[:-1], edges[1:]):
        window = (t >= t[b - 1] - last_s) & (np.arange(t.size) >= a) & (
            np.arange(t.size) < b)
        if window.sum() > 5 and r[a] > 0.2 * PA_PER_BAR:  # holds above the exhaust floor
            worst = max(worst, float(np.ptp(y[window])) / PA_PER_BAR)
    return worst


def summarize(rows: list[StepMetrics], rec: LoopRecord) -> dict:
    charges = [m for m in rows if m.direction == "charge"]
    discharges = [m for m in rows if m.direction == "discharge"]

    def worst(values):
        values = [v for v in values if math.isfinite(v)]
        return max(values) if values else math.nan
    return {
        "max_overshoot_percent": worst([m.overshoot_percent for m in charges]),
        "max_abs_sse_charge_bar": worst([abs(m.steady_state_error_bar) for m in charges]),
        "max_rise_ratio_charge": worst([m.rise_time_ratio_to_bound for m in charges]),
        "mean_rise_s_charge": float(np.mean([m.rise_time_s for m in charges])),
        "mean_fall_s_discharge": float(np.mean([m.rise_time_s for m in discharges])),
        "unsettled_steps": sum(1 for m in rows if not math.isfinite(m.settling_time_s)),
        "hold_ripple_bar": hold_ripple_bar(rec),
    }


def robustness(scenario: str = "paper_steps", controllers: Sequence[str] = ("pid", "gs_mpc"),
               variants: Sequence[Variant] = VARIANTS,
               progress: Callable[[int, int, str], None] | None = None) -> list[dict]:
    """Every controller on every plant variant (``progress(done, total, what)`` after each
    run)."""
    base = load(PlantParameters, [config_files.path("plant.yaml")], "plant_sim")
    out = []
    total = len(variants) * len(controllers)
    for v in variants:
        plant = v.plant(base)
        for c in controllers:
            rec, rows = offline_run(c, scenario, plant, noise_std_bar=v.noise_std_bar)
            out.append({"variant": v.name, "controller": c, **summarize(rows, rec)})
            if progress is not None:
                progress(len(out), total, f"{v.name}, {c}")
    return out


def format_robustness(results: list[dict]) -> str:
    lines = [f"{'variant':<26} {'ctrl':<7} {'OS% max':>7} {'|sse| max':>9} "
             f"{'rise/bound':>10} {'rise s':>7} {'fall s':>7} {'unsettled':>9} "
             f"{'ripple bar':>10}"]
    for r in results:
        lines.append(
            f"{r['variant']:<26} {r['controller']:<7} {_fmt(r['max_overshoot_percent'], '7.2f')} "
            f"{_fmt(r['max_abs_sse_charge_bar'], '9.3f')} "
            f"{_fmt(r['max_rise_ratio_charge'], '10.2f')} "
            f"{_fmt(r['mean_rise_s_charge'], '7.3f')} {_fmt(r['mean_fall_s_discharge'], '7.3f')} "
            f"{r['unsettled_steps']:>9d} {_fmt(r['hold_ripple_bar'], '10.3f')}")
    return "\n".join(lines)


def write_json(path: Path, doc) -> None:
    from airbrake_ros.analysis.record import finite_or_none
    path.write_text(json.dumps(finite_or_none(doc), indent=2) + "\n")
