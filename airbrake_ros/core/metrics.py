"""Step-response metrics of a recorded experiment.

A scenario is cut into steps at every jump of the reference (a change larger than
``min_step_pa`` between two samples). Over the samples of each step, from the jump until
the next one (or the end), with y0 the pressure at the jump and r1 the new reference:

* 10-90 % rise time (fall time for a release): from the first crossing of
  ``y0 + 0.1 (r1 - y0)`` to the first crossing of ``y0 + 0.9 (r1 - y0)``;
* 2 % settling time: from the jump to the last sample outside ``|y - r1| <= 0.02 |r1 - y0|``;
* overshoot: how far y goes beyond r1, in percent of the step ``|r1 - y0|``;
* steady-state error: ``r1`` minus the mean of y over the last ``steady_window_s``;
* IAE: the integral of ``|r - y|`` over the step (bar seconds).

Crossing times are interpolated linearly between samples. A quantity that is not reached
within the step (no 90 % crossing, never settled) is NaN so that it cannot pass for good.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass

import numpy as np

BAR = 1.0e5


@dataclass
class StepMetrics:
    """Metrics of one step (pressures in bar gauge, times in seconds)."""

    index: int
    direction: str            # "charge" or "discharge"
    start_time_s: float
    end_time_s: float
    start_pressure_bar: float
    target_bar: float
    rise_time_s: float        # 10-90 % (fall time for a discharge)
    settling_time_s: float    # 2 % band
    overshoot_percent: float
    steady_state_error_bar: float
    iae_bar_s: float
    physical_bound_rise_time_s: float = math.nan  # fully open solenoid, same start
    rise_time_ratio_to_bound: float = math.nan

    def to_dict(self) -> dict:
        return {k: (None if isinstance(v, float) and math.isnan(v) else v)
                for k, v in asdict(self).items()}


def _first_crossing(t: np.ndarray, y: np.ndarray, level: float, rising: bool) -> float:
    hit = y >= level if rising else y <= level
    idx = np.flatnonzero(hit)
    if idx.size == 0:
        return math.nan
    i = int(idx[0])
    if i == 0:
        return float(t[0])
    y0, y1 = y[i - 1], y[i]
    if y1 == y0:
        return float(t[i])
    return float(t[i - 1] + (level - y0) / (y1 - y0) * (t[i] - t[i - 1]))


def rise_time(t: np.ndarray, y: np.ndarray, start: float, target: float,
              low: float = 0.1, high: float = 0.9) -> float:
    """10-90 % time of ``y`` going from ``start`` to ``target`` (either direction)."""
    rising = target > start
    t_low = _first_crossing(t, y, start + low * (target - start), rising)
    t_high = _first_crossing(t, y, start + high * (target - start), rising)
    return t_high - t_low


def integral_absolute_error(t, e) -> float:
    """Trapezoidal integral of |e| over t (units of e times seconds)."""
    a = np.abs(np.asarray(e, dtype=float))
    return float(np.sum(0.5 * (a[1:] + a[:-1]) * np.diff(np.asarray(t, dtype=float))))


def find_steps(t: np.ndarray, r: np.ndarray, min_step_pa: float = 0.05 * BAR) -> list[int]:
    """Sample indices at which the reference jumps by more than ``min_step_pa``."""
    jumps = np.flatnonzero(np.abs(np.diff(r)) > min_step_pa) + 1
    return [int(i) for i in jumps]


def step_metrics(t, r, y, *, min_step_pa: float = 0.05 * BAR,
                 steady_window_s: float = 0.2, settling_band: float = 0.02
                 ) -> list[StepMetrics]:
    """Metrics of every step of a record; t in s, r and y gauge pressures in Pa."""
    t = np.asarray(t, dtype=float)
    r = np.asarray(r, dtype=float)
    y = np.asarray(y, dtype=float)
    if not (t.shape == r.shape == y.shape) or t.ndim != 1:
        raise ValueError(f"t, r, y must be 1-D of one length, got {t.shape}, {r.shape}, "
                         f"{y.shape}")
    if t.size < 2 or np.any(np.diff(t) <= 0):
        raise ValueError("t must have at least two strictly increasing samples")
    starts = find_steps(t, r, min_step_pa)
    ends = starts[1:] + [t.size]
    out = []
    for n, (i0, i1) in enumerate(zip(starts, ends)):
        # a step's window is the hold that follows it: it ends where the reference next
        # changes at all (a ramp or a sine, not only the next jump)
        moved = np.flatnonzero(r[i0:i1] != r[i0])
        if moved.size:
            i1 = i0 + int(moved[0])
        ts, rs, ys = t[i0:i1], r[i0:i1], y[i0:i1]
        if ts[-1] - ts[0] < steady_window_s:
            continue  # not a step to a hold (e.g. the jump into a sine segment)
        y0 = float(y[i0 - 1]) if i0 > 0 else float(ys[0])
        r1 = float(rs[0])
        amplitude = r1 - y0
        if abs(amplitude) < 1e-9:
            continue
        direction = "charge" if amplitude > 0 else "discharge"
        rise = rise_time(ts, ys, y0, r1)
        outside = np.flatnonzero(np.abs(ys - r1) > settling_band * abs(amplitude))
        if outside.size == 0:
            settling = 0.0
        elif outside[-1] == ys.size - 1:
            settling = math.nan
        else:
            settling = float(ts[outside[-1] + 1] - ts[0])
        beyond = (ys - r1) if amplitude > 0 else (r1 - ys)
        overshoot = max(0.0, float(np.max(beyond))) / abs(amplitude) * 100.0
        window = ts >= ts[-1] - steady_window_s
        sse = r1 - float(np.mean(ys[window]))
        seg = slice(max(i0 - 1, 0), i1)
        iae = integral_absolute_error(t[seg], r[seg] - y[seg]) / BAR
        out.append(StepMetrics(
            index=n, direction=direction, start_time_s=float(ts[0]),
            end_time_s=float(ts[-1]), start_pressure_bar=y0 / BAR, target_bar=r1 / BAR,
            rise_time_s=rise, settling_time_s=settling, overshoot_percent=overshoot,
            steady_state_error_bar=sse / BAR, iae_bar_s=iae))
    return out


def format_table(rows: list[StepMetrics], title: str = "") -> str:
    """A fixed-width text table of step metrics for the terminal."""
    header = (f"{'step':>4} {'dir':<9} {'from':>5} {'to':>5} {'rise':>7} {'bound':>7} "
              f"{'ratio':>5} {'settle':>7} {'OS%':>5} {'sse':>7} {'IAE':>7}")
    units = (f"{'':>4} {'':<9} {'bar':>5} {'bar':>5} {'s':>7} {'s':>7} {'':>5} "
             f"{'s':>7} {'':>5} {'bar':>7} {'bar.s':>7}")

    def f(v, fmt):
        return "    n/a" if v is None or (isinstance(v, float) and math.isnan(v)) \
            else format(v, fmt)

    lines = ([title] if title else []) + [header, units]
    for m in rows:
        lines.append(
            f"{m.index:>4} {m.direction:<9} {m.start_pressure_bar:5.2f} {m.target_bar:5.2f} "
            f"{f(m.rise_time_s, '7.3f')} {f(m.physical_bound_rise_time_s, '7.3f')} "
            f"{f(m.rise_time_ratio_to_bound, '5.2f')} {f(m.settling_time_s, '7.3f')} "
            f"{m.overshoot_percent:5.2f} {m.steady_state_error_bar:7.4f} "
            f"{m.iae_bar_s:7.4f}")
    return "\n".join(lines)
