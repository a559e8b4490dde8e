"""Pseudo-random binary sequences for identification (paper section 3.2).

Maximum-length sequences (MLS) from a Fibonacci linear feedback shift register of order n:
state bits :math:`s_1..s_n`, output :math:`s_n`, feedback :math:`s_{t_1} \\oplus \\cdots
\\oplus s_{t_k}` shifted in at :math:`s_1`. With the taps of a primitive polynomial the
register runs through all :math:`2^n - 1` non-zero states, so the sequence has period
:math:`N = 2^n - 1`, holds :math:`2^{n-1}` ones and :math:`2^{n-1} - 1` zeros, and the
+/-1 sequence has the two-valued circular autocorrelation :math:`R(0) = N`,
:math:`R(\\tau) = -1` for :math:`\\tau \\ne 0 \\pmod N`.

The paper's "inversed PRBS" (10th order) is read here as a sequence of period 2N made of
the MLS and its negation, in one of two ways:

``inverse_repeat`` (default)
    the inverse-repeat sequence (IRS): every other bit of the twice-repeated MLS negated,
    ``x(k) = (-1)^k s(k mod N)``;
``negated_repeat``
    the MLS followed by its negation, ``[s, -s]``.

Both have exactly zero mean and satisfy x(k + N) = -x(k), so that the responses to the two
halves, taken with their signs, cancel offsets, drift and even-order nonlinearities (the
reason for an inverse-repeat excitation on a nonlinear plant), and both excite only the odd
harmonics of the 2N period. They differ in how evenly: the IRS is the MLS shifted by half
the sampling frequency, so its power is the same (2 (N + 1) / N per bin, relative to the
levels) at every odd harmonic but the one at the Nyquist frequency, like the MLS's own flat
spectrum; ``[s, -s]`` samples the MLS's spectrum between its harmonics and is uneven (a
factor of about 400 between its weakest and strongest odd harmonic at order 8). Hence
the IRS is the default; ``[s, -s]`` is offered because it is the other common reading.

Multirate (section 3.2): the PRBS value is held for K output samples (0.12 s PRBS period,
0.01 s output period, K = 12).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from airbrake_ros.core.parameters import ParameterError, ParameterSet, param

# Taps (1-based register positions) of primitive feedback polynomials, one per order; the
# tests check that each gives the full period 2^n - 1.
PRIMITIVE_TAPS: dict[int, tuple[int, ...]] = {
    2: (2, 1), 3: (3, 2), 4: (4, 3), 5: (5, 3), 6: (6, 5), 7: (7, 6), 8: (8, 6, 5, 4),
    9: (9, 5), 10: (10, 7), 11: (11, 9), 12: (12, 6, 4, 1), 13: (13, 4, 3, 1),
    14: (14, 5, 3, 1), 15: (15, 14), 16: (16, 15, 13, 4), 17: (17, 14), 18: (18, 11),
    19: (19, 6, 2, 1), 20: (20, 17), 21: (21, 19), 22: (22, 21), 23: (23, 18),
    24: (24, 23, 22, 17),
}
VARIANTS = ("mls", "negated_repeat", "inverse_repeat")


def mls_bits(order: int, seed: int = 1) -> np.ndarray:
    """One period (2^order - 1 bits, 0/1) of the maximum-length sequence of ``order``.

    ``seed`` is the initial register content, an integer in [1, 2^order - 1]; different
    seeds give circular shifts of the same sequence.
    """
    if order not in PRIMITIVE_TAPS:
        raise ValueError(f"PRBS order {order} not supported; use 2..{max(PRIMITIVE_TAPS)}")
    period = (1 << order) - 1
    if not 1 <= seed <= period:
        raise ValueError(f"PRBS seed must be in [1, {period}] for order {order}, got {seed}")
    # bit i of `state` is register position i+1; output is position n
    mask = 0
    for tap in PRIMITIVE_TAPS[order]:
        mask |= 1 << (tap - 1)
    out = np.empty(period, dtype=np.uint8)
    state = seed
    top = order - 1
    for k in range(period):
        out[k] = (state >> top) & 1
        feedback = bin(state & mask).count("1") & 1
        state = ((state << 1) | feedback) & period
    return out


def sequence(order: int, magnitude: float = 1.0, seed: int = 1,
             variant: str = "inverse_repeat") -> np.ndarray:
    """One period of the PRBS with levels +/- ``magnitude`` (period N or 2N, see module)."""
    if variant not in VARIANTS:
        raise ValueError(f"PRBS variant {variant!r} unknown; use one of {', '.join(VARIANTS)}")
    s = np.where(mls_bits(order, seed) == 1, magnitude, -magnitude).astype(float)
    if variant == "mls":
        return s
    if variant == "negated_repeat":
        return np.concatenate([s, -s])
    twice = np.concatenate([s, s])
    return twice * np.where(np.arange(twice.size) % 2 == 0, 1.0, -1.0)


def hold(values: np.ndarray, samples: int) -> np.ndarray:
    """Each value repeated ``samples`` times: the PRBS at the output rate (multirate)."""
    if samples < 1:
        raise ValueError(f"hold samples must be >= 1, got {samples}")
    return np.repeat(np.asarray(values, dtype=float), samples)


@dataclass(frozen=True)
class PrbsParameters(ParameterSet):
    """The excitation of section 3.2 (defaults: the paper's)."""

    prbs_order: int = param(10, "order n of the maximum-length sequence (period 2^n - 1)",
                            low=2, high=max(PRIMITIVE_TAPS))
    prbs_magnitude: float = param(0.8, "PRBS level +/- magnitude, added to the valve "
                                  "command", low=0.0, low_open=True, high=1.0)
    prbs_period_s: float = param(0.12, "time each PRBS value is held", low=0.001,
                                 high=10.0)
    output_period_s: float = param(0.01, "output (control) sample period", low=0.001,
                                   high=1.0)
    prbs_variant: str = param("inverse_repeat", "inverse_repeat (the paper's inversed "
                              "PRBS, default), negated_repeat ([s, -s]) or mls",
                              choices=VARIANTS)
    prbs_seed: int = param(1, "initial LFSR register content (a circular shift)", low=1,
                           high=2**24 - 1)

    def validate(self) -> None:
        ratio = self.prbs_period_s / self.output_period_s
        if abs(ratio - round(ratio)) > 1e-9 or round(ratio) < 1:
            raise ParameterError("prbs_period_s", f"must be a whole multiple of "
                                 f"output_period_s={self.output_period_s} (got ratio "
                                 f"{ratio:.6g})")
        if self.prbs_seed > (1 << self.prbs_order) - 1:
            raise ParameterError("prbs_seed", f"must be <= 2^prbs_order - 1 = "
                                 f"{(1 << self.prbs_order) - 1}")

    @property
    def hold_samples(self) -> int:
        """K: output samples per PRBS value (12 in the paper)."""
        return round(self.prbs_period_s / self.output_period_s)


class PrbsSignal:
    """The held PRBS as a periodic function of the output sample index."""

    def __init__(self, params: PrbsParameters):
        self.params = params
        self.values = sequence(params.prbs_order, params.prbs_magnitude, params.prbs_seed,
                               params.prbs_variant)
        self.hold_samples = params.hold_samples

    @property
    def period_samples(self) -> int:
        """Output samples in one period of the (held) sequence."""
        return self.values.size * self.hold_samples

    @property
    def period_s(self) -> float:
        return self.period_samples * self.params.output_period_s

    def __call__(self, k: int) -> float:
        """Excitation at output sample ``k`` (k = 0 is the start of a period)."""
        return float(self.values[(k // self.hold_samples) % self.values.size])
