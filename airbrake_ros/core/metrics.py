"""Step-response metrics of a recorded experiment.

A scenario is cut into steps at every jump of the reference (a change larger than
``min_step_pa`` between two samples). Over the samples of each step, from the jump until
the next one (or the end), with y0 the pressure at the jump and r1 the new reference:

* 10-90 % rise time (fall time for a release): from the first crossing of
  ``y0 + 0.1 (r1 - y0)`` to the first crossing of ``y0 + 0.9 (r1 - y0)``;
* 2 % settling time: from the jump to the last sample outside ``|y - r1| <= 0.02 |r1 - y0|``;
* overshoot: how far y goes beyond r1, in percent of the step ``|r1 - y0|``;
* steady-state error: ``r1`` minus the mean of y over the last ``steady_window_s``;
* overshoot in bar: the same excursion beyond r1 in bar;
* IAE: the integral of ``|r - y|`` over the step (bar seconds).

Crossing times are interpolated linearly between samples. A quantity that is not reached
within the step (no 90 % crossing, never settled) is NaN so that it cannot pass for good.

Holds (:func:`hold_metrics`): a hold is a stretch of at least ``min_hold_s`` over which
the reference stays constant (within ``tolerance_pa`` from sample to sample), whether it
was reached by a jump or at the end of a ramp. Its *settled window* is the second half of
the hold: a fixed share of the hold rather than "after the 2 % band is entered", because
the 2 % band of a 0.1 bar step (2 mbar) is finer than one PWM pulse and a limit cycle
never enters it, while the second half of a 0.6-1.5 s hold is well after the rise of every
step this bench makes. Over the settled window:

* mean ``|r - y|`` (bar) and the peak-to-peak ``max y - min y`` (bar, the ripple);
* solenoid switchings per second (below); and over the whole hold the overshoot in bar,
  how far y goes beyond the hold value in the direction from which the reference came.

Solenoid switchings (:func:`solenoid_switchings`): a solenoid is *open* in a control
sample whose commanded duty is above 0 and *closed* otherwise; every change between open
and closed of the supply or of the exhaust solenoid from one control sample to the next
counts one switching (supply open -> exhaust open counts two). The duties are those of
the PWM rule (``core.pwm``, dead band 0.1, paper section 2.2) applied to the command u:
:func:`duties_of_commands`. The PWM carrier inside a sample is not counted: the plant
models the opening as the duty-averaged, lagged fraction of the solenoid.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass

import numpy as np

from airbrake_ros.core.pwm import DEFAULT_DEADBAND, duties_from_u
from airbrake_ros.core.units import PA_PER_BAR

#: Shortest constant stretch of the reference that counts as a hold (s).
MIN_HOLD_S = 0.6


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
    overshoot_bar: float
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


def find_steps(t: np.ndarray, r: np.ndarray, min_step_pa: float = 0.05 * PA_PER_BAR) -> list[int]:
    """Sample indices at which the reference jumps by more than ``min_step_pa``."""
    jumps = np.flatnonzero(np.abs(np.diff(r)) > min_step_pa) + 1
    return [int(i) for i in jumps]


def step_metrics(t, r, y, *, min_step_pa: float = 0.05 * PA_PER_BAR,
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
        overshoot_pa = max(0.0, float(np.max(beyond)))
        window = ts >= ts[-1] - steady_window_s
        sse = r1 - float(np.mean(ys[window]))
        seg = slice(max(i0 - 1, 0), i1)
        iae = integral_absolute_error(t[seg], r[seg] - y[seg]) / PA_PER_BAR
        out.append(StepMetrics(
            index=n, direction=direction, start_time_s=float(ts[0]),
            end_time_s=float(ts[-1]), start_pressure_bar=y0 / PA_PER_BAR,
            target_bar=r1 / PA_PER_BAR,
            rise_time_s=rise, settling_time_s=settling,
            overshoot_percent=overshoot_pa / abs(amplitude) * 100.0,
            overshoot_bar=overshoot_pa / PA_PER_BAR, steady_state_error_bar=sse / PA_PER_BAR,
            iae_bar_s=iae))
    return out


def root_mean_square_error_bar(r, y) -> float:
    """RMS of ``r - y`` over the samples, in bar (``r`` and ``y`` gauge pressures in Pa)."""
    e = (np.asarray(r, dtype=float) - np.asarray(y, dtype=float)) / PA_PER_BAR
    return float(np.sqrt(np.mean(e ** 2)))


def duties_of_commands(u, deadband: float = DEFAULT_DEADBAND
                       ) -> tuple[np.ndarray, np.ndarray]:
    """Supply and exhaust duties of every command by the PWM rule (``core.pwm``).

    Parameters
    ----------
    u : array_like
        Controller outputs in [-1, 1], one per control sample.
    deadband : float
        PWM dead band (paper section 2.2: 0.1).

    Returns
    -------
    supply_duty, exhaust_duty : ndarray
        Duties in [0, 1], as the controller publishes them.
    """
    pairs = [duties_from_u(v, deadband) for v in np.asarray(u, dtype=float)]
    duties = np.array(pairs, dtype=float).reshape(-1, 2)
    return duties[:, 0], duties[:, 1]


def solenoid_switchings(supply_duty, exhaust_duty) -> int:
    """Number of open/closed changes of the two solenoids over a command series.

    Parameters
    ----------
    supply_duty, exhaust_duty : array_like
        Commanded duties of consecutive control samples; a solenoid is open in a sample
        whose duty is above 0.

    Returns
    -------
    int
        Changes between open and closed, supply and exhaust together, from each sample
        to the next (closed -> open and open -> closed count one each).
    """
    count = 0
    for duty in (supply_duty, exhaust_duty):
        is_open = np.asarray(duty, dtype=float) > 0.0
        count += int(np.count_nonzero(is_open[1:] != is_open[:-1]))
    return count


def switchings_per_s(t_s, supply_duty, exhaust_duty) -> float:
    """Solenoid switchings (:func:`solenoid_switchings`) per second of command time.

    Parameters
    ----------
    t_s : array_like
        Time of each command (s), increasing.
    supply_duty, exhaust_duty : array_like
        The commanded duties at ``t_s``.

    Returns
    -------
    float
        Switchings divided by ``t_s[-1] - t_s[0]``; NaN with fewer than two commands.
    """
    t_s = np.asarray(t_s, dtype=float)
    if t_s.size < 2 or t_s[-1] <= t_s[0]:
        return math.nan
    return solenoid_switchings(supply_duty, exhaust_duty) / float(t_s[-1] - t_s[0])


@dataclass
class HoldMetrics:
    """One hold of the reference and the tracking over its settled window (bar, s)."""

    index: int
    target_bar: float
    start_time_s: float
    end_time_s: float
    settled_from_s: float       # the settled window is [settled_from_s, end_time_s)
    mean_abs_error_bar: float   # mean |r - y| over the settled window
    ripple_bar: float           # peak-to-peak of y over the settled window
    switchings_per_s: float     # solenoid switchings over the settled window
    overshoot_bar: float        # beyond the target, from the approach side, whole hold

    def to_dict(self) -> dict:
        return {k: (None if isinstance(v, float) and not math.isfinite(v) else v)
                for k, v in asdict(self).items()}


def _constant_runs(r: np.ndarray, tolerance_pa: float) -> list[tuple[int, int]]:
    """``[a, b)`` index ranges over which ``r`` moves less than ``tolerance_pa`` a sample."""
    breaks = np.flatnonzero(np.abs(np.diff(r)) > tolerance_pa) + 1
    edges = [0] + [int(i) for i in breaks] + [r.size]
    return list(zip(edges[:-1], edges[1:]))


def hold_metrics(t_s, r, y, *, command_t_s=None, supply_duty=None, exhaust_duty=None,
                 min_hold_s: float = MIN_HOLD_S, tolerance_pa: float = 1.0
                 ) -> list[HoldMetrics]:
    """Tracking over the settled window (the second half) of every hold of a record.

    Parameters
    ----------
    t_s : array_like
        Sample times (s), strictly increasing.
    r, y : array_like
        Reference and measured chamber pressure at ``t_s``, gauge, Pa.
    command_t_s, supply_duty, exhaust_duty : array_like, optional
        The command series (its own time stamps, e.g. those of the valve command topic);
        without it the switching rate is NaN.
    min_hold_s : float
        Shortest constant stretch of the reference that counts as a hold.
    tolerance_pa : float
        Largest change of the reference between two samples within one hold.

    Returns
    -------
    list of HoldMetrics
        One entry per hold in time order. A hold ends where the reference next moves
        (the next sample's time) or at the last sample of the record.
    """
    t = np.asarray(t_s, dtype=float)
    r = np.asarray(r, dtype=float)
    y = np.asarray(y, dtype=float)
    if not (t.shape == r.shape == y.shape) or t.ndim != 1 or t.size < 2:
        raise ValueError(f"t_s, r, y must be 1-D of one length >= 2, got {t.shape}, "
                         f"{r.shape}, {y.shape}")
    has_commands = command_t_s is not None
    if has_commands:
        tc = np.asarray(command_t_s, dtype=float)
        ds, de = np.asarray(supply_duty, dtype=float), np.asarray(exhaust_duty, dtype=float)
    out = []
    for a, b in _constant_runs(r, tolerance_pa):
        start, end = float(t[a]), float(t[b] if b < t.size else t[-1])
        if end - start < min_hold_s:
            continue
        target = float(r[a])
        settled_from = start + 0.5 * (end - start)
        window = slice(a + int(np.searchsorted(t[a:b], settled_from)), b)
        if window.stop - window.start < 2:
            continue  # sampled too coarsely to say anything about a ripple
        approach = np.sign(target - (r[a - 1] if a > 0 else y[a]))
        overshoot = max(0.0, float(np.max(approach * (y[a:b] - target)))) if approach else 0.0
        rate = math.nan
        if has_commands:
            inside = (tc >= settled_from) & (tc < end)
            rate = solenoid_switchings(ds[inside], de[inside]) / (end - settled_from)
        out.append(HoldMetrics(
            index=len(out), target_bar=target / PA_PER_BAR, start_time_s=start, end_time_s=end,
            settled_from_s=settled_from,
            mean_abs_error_bar=float(np.mean(np.abs(r[window] - y[window]))) / PA_PER_BAR,
            ripple_bar=float(np.ptp(y[window])) / PA_PER_BAR, switchings_per_s=rate,
            overshoot_bar=overshoot / PA_PER_BAR))
    return out


def summarise_holds(holds: list[HoldMetrics], min_target_bar: float = 0.3) -> dict:
    """The worst settled hold of a record, over holds at ``min_target_bar`` or more.

    Parameters
    ----------
    holds : list of HoldMetrics
        From :func:`hold_metrics`.
    min_target_bar : float
        Holds below this (the vented chamber, the exhaust floor) are left out.

    Returns
    -------
    dict
        ``holds`` (how many were counted), ``hold_mean_abs_error_bar`` and
        ``hold_ripple_bar`` (the largest over those holds), ``hold_switchings_per_s``
        (switchings over all their settled windows per second of those windows). NaN
        where no hold qualifies.
    """
    counted = [h for h in holds if h.target_bar >= min_target_bar]
    if not counted:
        return {"holds": 0, "hold_mean_abs_error_bar": math.nan, "hold_ripple_bar": math.nan,
                "hold_switchings_per_s": math.nan}
    windows = np.array([h.end_time_s - h.settled_from_s for h in counted])
    rates = np.array([h.switchings_per_s for h in counted])
    return {"holds": len(counted),
            "hold_mean_abs_error_bar": max(h.mean_abs_error_bar for h in counted),
            "hold_ripple_bar": max(h.ripple_bar for h in counted),
            "hold_switchings_per_s": float(np.sum(rates * windows) / np.sum(windows))}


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
