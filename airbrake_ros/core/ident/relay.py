"""Identification of the relay-chamber lag of :mod:`airbrake_ros.core.models.pilot_relay`.

The experiment (``analysis.relay_identification``) holds the valve at rest, moves the
pilot by a known amount with one PWM pulse (the pilot change is known from the
first-principles :class:`~airbrake_ros.core.models.pilot_relay.PilotStage`, no pilot
sensor is needed) and records the chamber pressure at the controllers' sample time T.
With the pilot ramping from p(k) to p(k+1) over a sample the chamber follows the
first-order lag of ``RelayChamberModel.coefficients``,

.. math::

    p_b(k+1) = a\\, p_b(k) + (1 - a)\\,(p(k) \\mp \\delta) + c\\,(p(k+1) - p(k)),
    \\qquad a = e^{-T/\\tau},\\ c = 1 - (\\tau/T)(1 - a),

so every sample pair gives a *local* time constant :math:`\\tau_k` (the root of this
equation, monotone in :math:`\\tau`, found by bisection) at the pressure between the
two samples, and the rest pressure gives the dead band :math:`\\delta` (charge:
:math:`p - p_b(\\infty)`, exhaust: :math:`p_b(\\infty) - p`). Pulses from many starting
pressures cover the range; the table's value at each design point is the median of the
local estimates whose pressure lies nearer to that point than to its neighbours (robust
to the samples that straddle a break of the chamber's compliance, the push rod's stroke
limits). While the lead exceeds the relay's band the chamber rises at the saturated rate
:math:`B/\\tau(p_b)`, which gives the band :math:`B = \\tau\\, \\Delta p_b / T`.
"""

from __future__ import annotations

import math
from typing import Sequence

import numpy as np

__all__ = ["local_time_constants", "saturated_bands", "median_per_point"]


def _lag_step(tau: float, y0: float, q0: float, dq: float, sample_time_s: float) -> float:
    a = math.exp(-sample_time_s / tau)
    return a * y0 + (1.0 - a) * q0 + (1.0 - tau / sample_time_s * (1.0 - a)) * dq


def local_time_constants(chamber_bar: Sequence[float], pilot_bar: Sequence[float],
                         offset_bar: float, sample_time_s: float, *,
                         min_gap_bar: float = 0.005, min_gap_fraction: float = 0.15,
                         tau_range_s: tuple[float, float] = (1e-4, 30.0)
                         ) -> list[tuple[float, float]]:
    """(pressure, tau) of every sample pair of a lag response.

    Parameters
    ----------
    chamber_bar, pilot_bar : sequence of float
        The chamber pressure and the (modelled) pilot pressure at the sample instants.
    offset_bar : float
        The dead band with its sign: +delta_c for a charge, -delta_e for an exhaust; the
        chamber tends to pilot - offset.
    sample_time_s : float
        T.
    min_gap_bar, min_gap_fraction : float
        Pairs whose distance to pilot - offset is below ``min_gap_bar`` or below this
        fraction of the first pair's distance are left out (there the lag is dominated by
        what it does not model: heat exchange, the spool's own motion).
    tau_range_s : (float, float)
        The bracket of the bisection; a pair without a root in it is left out.

    Returns
    -------
    list of (float, float)
        The mean pressure of the pair and its local time constant (s).
    """
    y = [float(v) for v in chamber_bar]
    p = [float(v) for v in pilot_bar]
    if len(y) != len(p):
        raise ValueError(f"chamber and pilot records differ in length: {len(y)}, {len(p)}")
    if len(y) < 2:
        return []
    floor = max(min_gap_bar, min_gap_fraction * abs(y[0] - (p[0] - offset_bar)))
    lo_tau, hi_tau = tau_range_s
    out = []
    for k in range(len(y) - 1):
        q0 = p[k] - offset_bar
        dq = p[k + 1] - p[k]
        if abs(y[k] - q0) < floor or abs(y[k + 1] - (p[k + 1] - offset_bar)) < floor:
            continue
        # y(k+1) as a function of tau is monotone between the bracket's ends
        f_lo = _lag_step(lo_tau, y[k], q0, dq, sample_time_s) - y[k + 1]
        f_hi = _lag_step(hi_tau, y[k], q0, dq, sample_time_s) - y[k + 1]
        if f_lo * f_hi > 0.0:
            continue
        a, b = math.log(lo_tau), math.log(hi_tau)
        for _ in range(60):
            mid = 0.5 * (a + b)
            f_mid = _lag_step(math.exp(mid), y[k], q0, dq, sample_time_s) - y[k + 1]
            if (f_mid > 0.0) == (f_lo > 0.0):
                a, f_lo = mid, f_mid
            else:
                b = mid
        out.append((0.5 * (y[k] + y[k + 1]), math.exp(0.5 * (a + b))))
    return out


def saturated_bands(chamber_bar: Sequence[float], time_constant_s,
                    sample_time_s: float) -> list[float]:
    """B = tau(p) |delta p_b| / T of every sample pair of a saturated response.

    ``time_constant_s(p)`` is the identified lag at the pair's mean pressure.
    """
    y = [float(v) for v in chamber_bar]
    return [time_constant_s(0.5 * (a + b)) * abs(b - a) / sample_time_s
            for a, b in zip(y, y[1:])]


def median_per_point(points: Sequence[float], samples: Sequence[tuple[float, float]]
                     ) -> list[float]:
    """The median of the sample values nearest to each design point.

    Each sample (pressure, value) belongs to the design point nearest its pressure. A
    point without samples gets the value interpolated linearly from its neighbours (the
    end values beyond the first and last point that have samples).

    Raises ValueError when no sample lies near any point.
    """
    pts = np.asarray(points, dtype=float)
    buckets: list[list[float]] = [[] for _ in pts]
    for pressure, value in samples:
        buckets[int(np.argmin(np.abs(pts - pressure)))].append(value)
    known = [(p, float(np.median(b))) for p, b in zip(pts, buckets) if b]
    if not known:
        raise ValueError("no identification sample near any design point")
    xs, ys = zip(*known)
    return [float(np.interp(p, xs, ys)) for p in pts]
