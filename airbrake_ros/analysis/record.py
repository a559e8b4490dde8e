"""From a recorded bench bag to time series, metrics (``metrics.json``) and a plot."""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from airbrake_ros.bag.reader import read_messages
from airbrake_ros.core.closed_loop import LoopRecord
from airbrake_ros.core.metrics import (
    HoldMetrics,
    StepMetrics,
    duties_of_commands,
    format_table,
    hold_metrics,
    integral_absolute_error,
    root_mean_square_error_bar,
    step_metrics,
    summarise_holds,
    switchings_per_s,
)
from airbrake_ros.core.physical_bound import bound_rise_time_s
from airbrake_ros.core.plant import PlantParameters
from airbrake_ros.core.pwm import DEFAULT_DEADBAND
from airbrake_ros.core.units import PA_PER_BAR
from airbrake_ros.interface import topics

#: The rise-time goal concerns charges of at least this size (issue 11, section 4).
RISE_GOAL_MIN_STEP_BAR = 1.0


@dataclass
class ExperimentRecord:
    """Time series of one experiment; pressures gauge in Pa, times in s of the stamps."""

    t_s: np.ndarray
    pressure_pa: np.ndarray
    reference_pa: np.ndarray
    command_t_s: np.ndarray
    u: np.ndarray
    supply_duty: np.ndarray
    exhaust_duty: np.ndarray
    state_t_s: np.ndarray
    supply_opening: np.ndarray
    exhaust_opening: np.ndarray
    controller: str


def record_from_loop(loop: LoopRecord, controller: str,
                     pwm_deadband: float = DEFAULT_DEADBAND) -> ExperimentRecord:
    """An offline twin run as the bench would record it: the commands at the pressure
    samples, their duties by the PWM rule; the solenoid openings are not simulated
    outputs of the twin and stay empty."""
    supply, exhaust = duties_of_commands(loop.u, pwm_deadband)
    empty = np.zeros(0)
    return ExperimentRecord(
        t_s=loop.t_s, pressure_pa=loop.pressure_pa, reference_pa=loop.reference_pa,
        command_t_s=loop.t_s, u=loop.u, supply_duty=supply, exhaust_duty=exhaust,
        state_t_s=empty, supply_opening=empty, exhaust_opening=empty,
        controller=controller)


def _stamp_s(msg) -> float:
    return msg.header.stamp.sec + msg.header.stamp.nanosec * 1e-9


def load_record(bag_dir: str | Path, atmospheric_pressure_pa: float,
                namespace: str = "/", until_s: float | None = None) -> ExperimentRecord:
    """Read the pressure, reference, command and valve-state topics of a bench bag (of the
    bench in ``namespace``: a bag holds resolved names); with ``until_s``, only what is
    stamped up to that time (a lockstep scenario's end: the samples the bench took while
    it was being stopped are not the experiment's)."""
    series: dict[str, list] = {k: [] for k in (
        "p", "r", "cmd", "state")}
    controller = ""
    pressure, reference, command, state = (topics.resolve(t, namespace) for t in (
        topics.CHAMBER_PRESSURE, topics.REFERENCE_PRESSURE, topics.VALVE_COMMAND,
        topics.VALVE_STATE))
    for topic, _type, _log_ns, msg in read_messages(
            str(bag_dir), topics=[pressure, reference, command, state]):
        if topic == pressure:
            series["p"].append((_stamp_s(msg), msg.fluid_pressure))
        elif topic == reference:
            series["r"].append((_stamp_s(msg), msg.fluid_pressure))
        elif topic == command:
            series["cmd"].append((_stamp_s(msg), msg.u, msg.supply_duty, msg.exhaust_duty))
            controller = msg.controller
        else:
            series["state"].append((_stamp_s(msg), msg.supply_opening, msg.exhaust_opening))
    if len(series["p"]) < 2 or len(series["r"]) < 1:
        raise ValueError(f"{bag_dir}: too few pressure or reference samples to analyse "
                         f"({len(series['p'])} and {len(series['r'])})")

    def unique_sorted(rows, width):
        rows = sorted(dict((row[0], row) for row in rows
                           if until_s is None or row[0] <= until_s + 1e-9).values())
        return np.array(rows, dtype=float) if rows else np.zeros((0, width))

    p = unique_sorted(series["p"], 2)
    r = unique_sorted(series["r"], 2)
    cmd = unique_sorted(series["cmd"], 4)
    state = unique_sorted(series["state"], 3)
    # reference as a zero-order hold at the pressure stamps
    idx = np.clip(np.searchsorted(r[:, 0], p[:, 0], side="right") - 1, 0, len(r) - 1)
    return ExperimentRecord(
        t_s=p[:, 0], pressure_pa=p[:, 1] - atmospheric_pressure_pa,
        reference_pa=r[idx, 1] - atmospheric_pressure_pa,
        command_t_s=cmd[:, 0], u=cmd[:, 1], supply_duty=cmd[:, 2], exhaust_duty=cmd[:, 3],
        state_t_s=state[:, 0], supply_opening=state[:, 1], exhaust_opening=state[:, 2],
        controller=controller)


def analyse(record: ExperimentRecord, plant_params: PlantParameters) -> list[StepMetrics]:
    """Step metrics of the record, each with the valve's physical bound for that step."""
    rows = step_metrics(record.t_s, record.reference_pa, record.pressure_pa)
    for m in rows:
        bound = bound_rise_time_s(plant_params, m.start_pressure_bar * PA_PER_BAR,
                                  m.target_bar * PA_PER_BAR)
        m.physical_bound_rise_time_s = bound
        if math.isfinite(bound) and bound > 0 and math.isfinite(m.rise_time_s):
            m.rise_time_ratio_to_bound = m.rise_time_s / bound
    return rows


def holds(record: ExperimentRecord) -> list[HoldMetrics]:
    """Every hold of the record with its settled tracking (``core.metrics.hold_metrics``)."""
    return hold_metrics(record.t_s, record.reference_pa, record.pressure_pa,
                        command_t_s=record.command_t_s, supply_duty=record.supply_duty,
                        exhaust_duty=record.exhaust_duty)


def _worst(values) -> float:
    values = [v for v in values if math.isfinite(v)]
    return max(values) if values else math.nan


def summary(record: ExperimentRecord, rows: list[StepMetrics],
            hold_rows: list[HoldMetrics] | None = None) -> dict:
    """The figures of a whole run (the scoreboard's columns; NaN where none applies).

    ``iae_bar_s`` and ``rms_error_bar`` over the whole record; ``worst_overshoot_bar``
    over the steps and the holds (a hold reached by a ramp has no step),
    ``worst_overshoot_percent`` over the steps (percent of the step); the worst settled
    hold at 0.3 bar or more (``core.metrics.summarise_holds``); solenoid switchings per
    second of the whole run; the largest rise time over physical bound among the charges
    of at least 1 bar (``charges_not_risen``: how many of those never reach 90 %).
    """
    hold_rows = holds(record) if hold_rows is None else hold_rows
    big_charges = [m for m in rows if m.direction == "charge"
                   and m.target_bar - m.start_pressure_bar >= RISE_GOAL_MIN_STEP_BAR]
    e = record.reference_pa - record.pressure_pa
    return {
        "iae_bar_s": integral_absolute_error(record.t_s, e) / PA_PER_BAR,
        "rms_error_bar": root_mean_square_error_bar(record.reference_pa,
                                                    record.pressure_pa),
        "worst_overshoot_bar": _worst([m.overshoot_bar for m in rows]
                                      + [h.overshoot_bar for h in hold_rows] + [0.0]),
        "worst_overshoot_percent": _worst([m.overshoot_percent for m in rows]),
        **summarise_holds(hold_rows),
        "switchings_per_s": switchings_per_s(record.command_t_s, record.supply_duty,
                                             record.exhaust_duty),
        "worst_rise_ratio_to_bound": _worst([m.rise_time_ratio_to_bound
                                             for m in big_charges]),
        "charges_not_risen": sum(1 for m in big_charges if not math.isfinite(m.rise_time_s)),
        "steps_not_settled": sum(1 for m in rows if not math.isfinite(m.settling_time_s)),
    }


def finite_or_none(doc):
    """``doc`` with every NaN or infinity replaced by None (JSON has neither)."""
    if isinstance(doc, float) and not math.isfinite(doc):
        return None
    if isinstance(doc, dict):
        return {k: finite_or_none(v) for k, v in doc.items()}
    if isinstance(doc, (list, tuple)):
        return [finite_or_none(v) for v in doc]
    return doc


def write_metrics(path: Path, rows: list[StepMetrics], info: dict,
                  record: ExperimentRecord) -> None:
    """``metrics.json``: ``info``, the run's :func:`summary`, every hold and every step."""
    hold_rows = holds(record)
    doc = dict(info)
    doc["summary"] = summary(record, rows, hold_rows)
    doc["holds"] = [h.to_dict() for h in hold_rows]
    doc["steps"] = [m.to_dict() for m in rows]
    path.write_text(json.dumps(finite_or_none(doc), indent=2, allow_nan=False) + "\n")


def plot(record: ExperimentRecord, path: Path, title: str) -> None:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(3, 1, figsize=(10, 8), sharex=True,
                             gridspec_kw={"height_ratios": [3, 1.3, 1.3]})
    ax = axes[0]
    ax.plot(record.t_s, record.reference_pa / PA_PER_BAR, "k--", lw=1.2, label="reference")
    ax.plot(record.t_s, record.pressure_pa / PA_PER_BAR, "C0", lw=1.5,
            label=f"chamber pressure ({record.controller or 'controller'})")
    ax.set_ylabel("pressure [bar gauge]")
    ax.legend(loc="best")
    ax.grid(alpha=0.3)
    ax.set_title(title)
    axes[1].plot(record.command_t_s, record.u, "C1", lw=1.0)
    axes[1].axhline(0.1, color="grey", lw=0.6, ls=":")
    axes[1].axhline(-0.1, color="grey", lw=0.6, ls=":")
    axes[1].set_ylabel("controller\noutput u [-]")
    axes[1].set_ylim(-1.1, 1.1)
    axes[1].grid(alpha=0.3)
    axes[2].plot(record.state_t_s, record.supply_opening, "C2", lw=1.0,
                 label="supply solenoid")
    axes[2].plot(record.state_t_s, -record.exhaust_opening, "C3", lw=1.0,
                 label="exhaust solenoid (negative)")
    axes[2].set_ylabel("solenoid\nopening [-]")
    axes[2].set_xlabel("time [s]")
    axes[2].set_ylim(-1.1, 1.1)
    axes[2].legend(loc="upper right", fontsize=8)
    axes[2].grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


__all__ = ["ExperimentRecord", "record_from_loop", "load_record", "analyse", "holds",
           "summary", "finite_or_none", "write_metrics", "plot", "format_table"]
