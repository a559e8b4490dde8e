"""Time of airbrake_ros.core.ident.qmarkov.identify on one operating point.

Usage::

    python bench/bench_qmarkov.py [--repeat R] [--noise-bar S] [--order N] [--hold K]

The data are the paper's experiment (section 3.2) in simulation: the 2 bar model of
Table 1 under a P controller (Kp = 1/bar) with the held PRBS (magnitude 0.8, the
two-period ``negated_repeat`` sequence) added to its output; one settling period is
dropped and one full period kept: 2 (2^10 - 1) x 12 = 24552 samples for the default
order 10 at K = 12. ``identify`` is timed on the noise-free and on the noisy record
(white noise of --noise-bar on y), median of --repeat runs each. Prints one JSON line;
the target is under 1 s.
"""

from __future__ import annotations

import argparse
import json
import time

import numpy as np
from scipy.signal import lfilter

from airbrake_ros.core.ident import prbs
from airbrake_ros.core.ident import qmarkov as qm

THETA_2BAR = (0.01497, 0.01529, -1.923, 0.9226)
KP = 1.0
TARGET_S = 1.0


def record(order: int, hold: int, noise_bar: float, seed: int = 0):
    """Excitation and output (bar, about a 2 bar operating point) of one full period."""
    t1, t2, t3, t4 = THETA_2BAR
    s = prbs.sequence(order, 0.8, 1, "negated_repeat")
    e = prbs.hold(np.tile(s, 2), hold)
    # loop u = Kp (r - y_meas) + e, y_meas = y + v: y_meas = T e + S v
    num = [0.0, t1, t2]
    den = [1.0, t3 + KP * t1, t4 + KP * t2]
    y = lfilter(num, den, e)
    if noise_bar:
        v = noise_bar * np.random.default_rng(seed).standard_normal(e.size)
        y = y + lfilter([1.0, t3, t4], den, v)
    cut = s.size * hold
    return e[cut:], 2.0 + y[cut:], s.size


def time_identify(e, y, period, hold, repeat):
    times = []
    res = None
    for _ in range(repeat):
        t0 = time.perf_counter()
        res = qm.identify(e, y, hold_samples=hold, sequence_period=period,
                          feedback_gain=KP)
        times.append(time.perf_counter() - t0)
    return float(np.median(times)), res


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeat", type=int, default=7)
    parser.add_argument("--noise-bar", type=float, default=0.01)
    parser.add_argument("--order", type=int, default=10)
    parser.add_argument("--hold", type=int, default=12)
    args = parser.parse_args()

    out = {"bench": "qmarkov_identify", "prbs_order": args.order, "hold_samples": args.hold,
           "variant": "negated_repeat", "repeat": args.repeat, "target_s": TARGET_S}
    worst = 0.0
    for name, noise in (("noise_free", 0.0), ("noisy", args.noise_bar)):
        e, y, period = record(args.order, args.hold, noise)
        out["samples"] = int(e.size)
        median, res = time_identify(e, y, period, args.hold, args.repeat)
        worst = max(worst, median)
        err = np.abs(np.array(res.theta) - THETA_2BAR) / np.abs(THETA_2BAR)
        out[name] = {"median_s": median, "noise_bar": noise, "q": res.q,
                     "theta": list(res.theta), "theta_rel_err_max": float(err.max()),
                     "markov_error": res.markov_error,
                     "response_error": res.response_error,
                     "warnings": len(res.warnings)}
    out["pass"] = worst < TARGET_S
    print(json.dumps(out))


if __name__ == "__main__":
    main()
