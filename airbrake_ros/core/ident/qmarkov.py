"""Multirate q-Markov Cover identification from held-PRBS records (paper section 3.2).

The paper identifies second-order models (Eq. 3, Table 1) of the brake chamber at each
operating point with the multirate q-Markov Cover method of Zhu, Skelton and Li (1995)
from a PRBS added to the output of a P controller. This module does the whole chain on
the recorded excitation and output, without ROS. The method is written down in
``doc/identification.md``; the steps, one function each:

1. :func:`lift_record`: check the record (whole periods, hold structure, lengths, NaN)
   and lift it to the PRBS rate: slow sample j holds the PRBS value :math:`e_s(j)` and the
   K fast outputs :math:`Y(j) = [y(jK), \\ldots, y(jK+K-1)]^T` of that hold.
2. :func:`markov_parameters`: lifted Markov parameters :math:`H_i` (K x 1) from the
   cross-correlation of the output with the PRBS over whole periods, with the exact
   correction for the PRBS autocorrelation (a Toeplitz solve in the PRBS
   autocorrelation; :func:`mls_markov_closed_form` is its closed form for a
   maximum-length sequence).
3. :func:`output_covariances`: the output covariances :math:`R_i` the same system has
   under a white input of variance W.
4. :func:`data_matrix`: :math:`D_q = R_q - H_q (I_q \\otimes W) H_q^T`;
   :func:`check_psd`, its singular values, :func:`supported_order`, :func:`choose_q`.
5. :func:`qmarkov_cover`: the lifted realization :math:`(A_s, B_s, C_L, D_L)` (Liu and
   Skelton 1990) and the factor :math:`P` of :math:`D_q`;
   :func:`fast_from_factor` / :func:`fast_from_lifted`: the fast-rate (A, B, C, D).
6. :func:`open_loop_from_closed_loop`: the plant G from the identified loop T and the
   known P gain; Eq. 3's theta1..theta4 from it with
   :meth:`~airbrake_ros.core.models.second_order.SecondOrderModel.from_state_space`.
7. :func:`markov_error`, :func:`response_error`, :func:`covariance_error`: the
   quantities of the paper's Fig. 4.

:func:`identify` runs them all and returns an :class:`IdentificationResult`.

Conventions
-----------
Fast (output) rate, sample time :math:`T_s`, state space (every model here is a
:class:`~airbrake_ros.core.models.statespace.StateSpaceModel`, the lifted ones with K
outputs)

.. math::

    x(k+1) = A x(k) + B u(k), \\qquad y(k) = C x(k) + D u(k).

The excitation :math:`e(k)` is the PRBS value added to the controller output at sample k
and held for K samples: :math:`e(jK + i) = e_s(j)`, i = 0..K-1; fast sample jK is the
first sample of slow period j (the record must start at such a sample). The controller
of the experiment is :math:`u(k) = K_p (r - y(k)) + e(k)`, i.e. in deviations from the
operating point :math:`u = e - K_p y` (negative feedback, :math:`K_p \\ge 0` in command
per bar); the identified closed loop is :math:`T = G / (1 + K_p G)` from e to y.

References
----------
Liu, K.; Skelton, R.E. q-Markov covariance equivalent realizations (1990); journal form
"Q-Markov covariance equivalent realization and its application to flexible structure
identification", J. Guidance, Control, and Dynamics 1993.
Zhu, G.G.; Skelton, R.E.; Li, P. "Q-Markov Cover identification using pseudo-random
binary signals", Int. J. Control 1995, 62, 1273-1290 (paper ref. [27]).
Hu, D.; Li, G.; Deng, F. "Gain-Scheduled Model Predictive Control for a Commercial
Vehicle Air Brake System", Processes 2021, 9, 899, section 3.2.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace

import numpy as np
from scipy import linalg as sla

from airbrake_ros.core.models.second_order import SecondOrderModel
from airbrake_ros.core.models.statespace import StateSpaceModel

__all__ = [
    "IdentificationError", "LiftedRecord", "MarkovEstimate",
    "PsdCheck", "IdentificationResult", "lift_record", "cross_correlation",
    "autocorrelation", "markov_parameters", "mls_markov_closed_form",
    "output_covariances", "covariance_toeplitz", "markov_toeplitz", "data_matrix",
    "check_psd", "noise_floor", "supported_order", "choose_q", "qmarkov_cover",
    "default_markov_length", "settling_length", "COVARIANCE_METHODS",
    "lift_model", "fast_from_lifted", "fast_from_factor", "held_pulse_regressor",
    "closed_loop_from_open_loop", "open_loop_from_closed_loop",
    "open_loop_tf_from_closed_loop", "markov_error", "covariance_error",
    "response_error", "periodic_response", "check_saturation", "identify",
]

#: harmonics whose excitation power is below this fraction of the largest are "absent"
SUPPORT_RTOL = 1e-8
#: relative tolerance below which a negative eigenvalue of D_q is rounding, not a defect
PSD_RTOL = 1e-10
#: singular values below this fraction of the largest are numerically zero
NUMERIC_RTOL = 1e-9
#: upper bound of the automatic q (lifted lags); q K fast samples are matched
Q_MAX_AUTO = 16


class IdentificationError(ValueError):
    """The records or the options cannot give a model; the message says what to change."""


# --------------------------------------------------------------------------------------
# intermediate results (the models are core.models.statespace.StateSpaceModel)


@dataclass(frozen=True)
class LiftedRecord:
    """A record reduced to one period at the PRBS rate (see :func:`lift_record`).

    ``excitation`` (P,) is one period of the slow PRBS :math:`e_s` (its mean removed when
    ``remove_mean``), ``output`` (P, K) the lifted output deviation averaged over the
    ``n_periods`` periods, ``output_full`` (M P K,) the whole output deviation.
    """

    excitation: np.ndarray
    output: np.ndarray
    output_full: np.ndarray
    hold_samples: int
    period: int
    n_periods: int
    antiperiodic: bool
    input_variance: float
    output_mean: float
    excitation_mean: float
    noise_std: float | None


@dataclass(frozen=True)
class MarkovEstimate:
    """Lifted Markov parameters from the records (see :func:`markov_parameters`).

    ``h`` (L_s, m): :math:`H_0..H_{L_s-1}`, the impulse response assumed to have decayed
    by lag :math:`L_s`. ``spectrum`` (P, m): the raw ratio :math:`\\hat Y_k / \\hat e_k`
    at the harmonics the PRBS excites (used by the ``record`` covariances).
    ``noise_var``: variance of one element of ``h``, estimated from its second half
    (where the response has decayed); ``tail_ratio``: largest |h| there over the peak.
    """

    h: np.ndarray
    spectrum: np.ndarray
    antiperiodic: bool
    noise_var: float
    tail_ratio: float


@dataclass(frozen=True)
class PsdCheck:
    """Eigen-analysis of the symmetric D_q (eigenvalues in decreasing order)."""

    eigenvalues: np.ndarray
    eigenvectors: np.ndarray
    min_eigenvalue: float
    min_relative: float
    is_psd: bool
    n_negative: int


# --------------------------------------------------------------------------------------
# step 1: the record


def _finite(name: str, x: np.ndarray) -> None:
    bad = ~np.isfinite(x)
    if bad.any():
        first = int(np.flatnonzero(bad)[0])
        raise IdentificationError(
            f"{name} has {int(bad.sum())} NaN/inf samples (first at index {first}): "
            f"remove or interpolate them, or cut the record to whole periods without them")


def lift_record(excitation: np.ndarray, output: np.ndarray, *, hold_samples: int,
                sequence_period: int, remove_mean: bool = True,
                sample_time_s: float = 0.01) -> LiftedRecord:
    """Validate a fast-rate record and lift it to the PRBS rate.

    Parameters
    ----------
    excitation, output
        Fast-rate arrays of equal length, aligned sample for sample: ``excitation[k]`` is
        what was added to the controller output at sample k (the held PRBS,
        ``prbs.hold(values, K)``), ``output[k]`` the chamber pressure (bar, absolute or
        deviation). The record starts at the first sample of a hold and covers a whole
        number M of sequence periods after the settling part.
    hold_samples
        K, fast samples per PRBS value.
    sequence_period
        P, slow samples per period of the PRBS: N for ``mls``, 2N for ``negated_repeat``
        and ``inverse_repeat``.
    remove_mean
        Subtract the mean over the whole periods from the output (and from the
        excitation). For an antiperiodic PRBS (:math:`e_s(j + P/2) = -e_s(j)`, both
        two-period variants) the periodic steady state of a linear loop is antiperiodic
        about the operating point, so this mean *is* the operating point. For an MLS
        (mean :math:`a/N`) the mean of the excitation is removed too, which keeps the
        relation :math:`y - \\bar y = h * (e - \\bar e)` exact; the Markov parameters stay
        determined because their support is shorter than the period
        (:func:`markov_parameters`). With ``remove_mean=False`` ``output`` must already be
        the deviation from the operating point without excitation.

    Returns
    -------
    LiftedRecord
        :math:`Y(j)_i = y(jK + i)`, averaged over the M periods; the noise standard
        deviation is estimated from the spread between periods when M >= 2.
    """
    K = int(hold_samples)
    P = int(sequence_period)
    if K < 1:
        raise IdentificationError(f"hold_samples must be >= 1, got {hold_samples}")
    if P < 4:
        raise IdentificationError(f"sequence_period must be >= 4 slow samples, got "
                                  f"{sequence_period}")
    e = np.asarray(excitation, dtype=float).ravel()
    y = np.asarray(output, dtype=float).ravel()
    if e.size != y.size:
        if e.size * K == y.size:
            raise IdentificationError(
                f"excitation has {e.size} samples, output {y.size} = K x {e.size}: the "
                f"excitation looks like the PRBS at its own rate; pass it at the output "
                f"rate, held for K={K} samples (prbs.hold(values, {K}))")
        if y.size * K == e.size:
            raise IdentificationError(
                f"output has {y.size} samples, excitation {e.size} = K x {y.size}: the "
                f"output looks sampled at the PRBS rate; record it at the output rate "
                f"(every {sample_time_s} s)")
        raise IdentificationError(
            f"excitation ({e.size} samples) and output ({y.size} samples) differ in "
            f"length: pass both at the output rate, aligned sample for sample and cut to "
            f"the same whole periods")
    _finite("excitation", e)
    _finite("output", y)
    period_fast = P * K
    if e.size < period_fast:
        raise IdentificationError(
            f"record of {e.size} samples is shorter than one PRBS period of {period_fast} "
            f"samples at K={K} ({period_fast * sample_time_s:.6g} s): record longer or "
            f"use a lower PRBS order")
    if e.size % period_fast:
        M = e.size // period_fast
        raise IdentificationError(
            f"record of {e.size} samples is not a whole number of PRBS periods "
            f"({period_fast} samples at K={K}): keep the last {M * period_fast} samples "
            f"({M} period{'s' if M > 1 else ''}), dropping the first "
            f"{e.size - M * period_fast} as settling")
    M = e.size // period_fast
    holds = e.reshape(-1, K)
    inside = np.abs(holds - holds[:, :1]).max(axis=1) > 1e-12 * max(np.abs(e).max(), 1e-300)
    if inside.any():
        j = int(np.flatnonzero(inside)[0])
        row = holds[j]
        i = int(np.flatnonzero(np.abs(row - row[0]) > 1e-12 * np.abs(e).max())[0])
        raise IdentificationError(
            f"excitation changes inside a hold of K={K} samples (at sample {j * K + i}): "
            f"either hold_samples is wrong or the record does not start at the first "
            f"sample of a hold (drop the first {i % K} samples and trim the end to whole "
            f"periods)")
    es_all = holds[:, 0].reshape(M, P)
    es = es_all[0].copy()
    amp = np.abs(es).max()
    if amp == 0.0:
        raise IdentificationError("excitation is identically zero: record the PRBS that "
                                  "was added to the controller output")
    if M > 1 and np.abs(es_all - es).max() > 1e-9 * amp:
        if M % 2 == 0 and np.abs(es_all[1::2] + es_all[::2]).max() <= 1e-9 * amp:
            raise IdentificationError(
                f"excitation changes sign every {P} slow samples (an antiperiodic PRBS, "
                f"[s, -s]): its period is {2 * P}, pass sequence_period={2 * P}")
        raise IdentificationError(
            f"excitation does not repeat with the period of {P} slow samples given as "
            f"sequence_period: pass the PRBS's own period (N for mls, 2N for "
            f"negated_repeat / inverse_repeat)")
    antiperiodic = P % 2 == 0 and np.abs(es[P // 2:] + es[:P // 2]).max() <= 1e-9 * amp
    half_ok = P % 2 == 0 and np.abs(es[P // 2:] - es[:P // 2]).max() <= 1e-9 * amp
    if half_ok:
        raise IdentificationError(
            f"excitation repeats every {P // 2} slow samples, half of the sequence_period "
            f"{P}: pass sequence_period={P // 2} (and keep whole periods of that)")
    if np.ptp(y) <= 1e-12 * max(1.0, float(np.abs(y).max())):
        raise IdentificationError(
            f"output is constant ({y[0]:g}) over the whole record: the chamber pressure "
            f"did not respond to the excitation; check the recorded topic and its units, "
            f"and that the valve was driven (supply pressure, enable)")
    e_mean = float(es.mean()) if remove_mean else 0.0
    y_mean = float(y.mean()) if remove_mean else 0.0
    es = es - e_mean
    yd = y - y_mean
    lifted = yd.reshape(M, P, K)
    Y = lifted.mean(axis=0)
    noise_std = None
    if M >= 2:
        noise_std = float(np.sqrt(((lifted - Y) ** 2).sum() / ((M - 1) * P * K)))
    return LiftedRecord(es, Y, yd, K, P, M, bool(antiperiodic), float(np.mean(es ** 2)),
                        y_mean, e_mean, noise_std)


# --------------------------------------------------------------------------------------
# step 2: Markov parameters


def cross_correlation(e: np.ndarray, Y: np.ndarray) -> np.ndarray:
    """Circular cross-correlation over one period, shape (P, m).

    .. math:: R_{Ye}(\\tau) = \\frac{1}{P} \\sum_{k=0}^{P-1} Y(k + \\tau) e(k)
              \\quad (\\text{indices mod } P)
    """
    e = np.asarray(e, dtype=float)
    Y = np.asarray(Y, dtype=float).reshape(e.size, -1)
    E = np.fft.fft(e)
    return np.fft.ifft(np.fft.fft(Y, axis=0) * np.conj(E)[:, None], axis=0).real / e.size


def autocorrelation(e: np.ndarray) -> np.ndarray:
    """Circular autocorrelation :math:`R_{ee}(\\tau) = \\frac1P \\sum_k e(k+\\tau) e(k)`."""
    return cross_correlation(e, e)[:, 0]


def default_markov_length(period: int, antiperiodic: bool) -> int:
    """Default support :math:`L_s` of the Markov sequence: a quarter of the period for an
    antiperiodic PRBS (half its antiperiod N), half the period otherwise."""
    return max(4, (period // 2 if antiperiodic else period) // 2)


def markov_parameters(e: np.ndarray, Y: np.ndarray, *, length: int | None = None,
                      antiperiodic: bool | None = None) -> MarkovEstimate:
    """Lifted Markov parameters from the cross-correlation with the PRBS.

    In periodic steady state over whole periods, with an impulse response that has
    decayed by lag :math:`L_s` (``length``), the circular cross-correlation and the
    PRBS's circular autocorrelation satisfy exactly

    .. math::

        R_{Ye}(\\tau) = \\sum_{j=0}^{L_s - 1} H_j \\, R_{ee}(\\tau - j),
        \\qquad \\tau = 0, \\ldots, L_s - 1,

    a symmetric Toeplitz system in the PRBS autocorrelation (the Wiener-Hopf, i.e.
    least-squares FIR, equations), solved by Levinson recursion: the exact correction for
    the PRBS autocorrelation. For an MLS and :math:`L_s = N` it reduces to the closed form
    of :func:`mls_markov_closed_form`; for the antiperiodic variants
    (:math:`R_{ee}(\\tau + N) = -R_{ee}(\\tau)`) and :math:`L_s \\le N` it is the
    negacyclic deconvolution. Taking :math:`L_s` below the period (default
    :func:`default_markov_length`) does not need every harmonic to be excited (the DC of
    a mean-removed MLS, the even harmonics of an antiperiodic PRBS) and weights the
    harmonics by their power, so that the weak harmonics of a PRBS do not amplify the
    noise as a plain spectral division :math:`\\hat Y_k / \\hat e_k` would. The only
    approximation is the neglected response beyond :math:`L_s` (checked through
    ``tail_ratio``).
    """
    e = np.asarray(e, dtype=float)
    P = e.size
    Y = np.asarray(Y, dtype=float).reshape(P, -1)
    amp = np.abs(e).max()
    if antiperiodic is None:
        antiperiodic = bool(P % 2 == 0 and np.abs(e[P // 2:] + e[:P // 2]).max()
                            <= 1e-9 * amp)
    Ls = default_markov_length(P, antiperiodic) if length is None else int(length)
    limit = P // 2 if antiperiodic else P
    if not 2 <= Ls <= limit:
        raise IdentificationError(
            f"Markov length {Ls} must be in [2, {limit}] slow samples for this PRBS "
            f"(period {P}{', antiperiodic' if antiperiodic else ''})")
    E = np.fft.fft(e)
    power = np.abs(E) ** 2
    support = power > SUPPORT_RTOL * power.max()
    if int(support.sum()) < Ls:
        raise IdentificationError(
            f"the excitation excites only {int(support.sum())} harmonics of its period of "
            f"{P} slow samples, fewer than the {Ls} Markov parameters sought: use a "
            f"maximum-length PRBS (prbs.sequence) and give its own period as "
            f"sequence_period")
    Ree = autocorrelation(e)
    Rye = cross_correlation(e, Y)
    try:
        h = sla.solve_toeplitz(Ree[:Ls], Rye[:Ls])
    except np.linalg.LinAlgError as exc:
        raise IdentificationError(
            f"the PRBS autocorrelation matrix of size {Ls} is singular ({exc}): the "
            f"excitation is not a PRBS of period {P}; check sequence_period") from None
    h = np.asarray(h, dtype=float).reshape(Ls, -1)
    # raw spectral ratio at the excited harmonics (record covariances)
    k = np.arange(P)
    use = support & ((k % 2 == 1) if antiperiodic else np.ones(P, bool))
    Yf = np.fft.fft(Y, axis=0)
    H = np.zeros_like(Yf)
    H[use] = Yf[use] / E[use, None]
    if antiperiodic:
        # the odd harmonics alone are the antiperiodic part (h(t) - h(t + P/2)) / 2 of
        # the periodic response: doubled, the antiperiodic extension of h
        H *= 2.0
    elif not use[0]:
        H[0] = h.sum(axis=0)
    tail = h[Ls // 2:]
    noise_var = float(np.mean(tail ** 2))
    peak = float(np.abs(h).max())
    tail_ratio = float(np.abs(tail).max() / peak) if peak > 0 else 0.0
    return MarkovEstimate(h, H, bool(antiperiodic), noise_var, tail_ratio)


def mls_markov_closed_form(e: np.ndarray, Y: np.ndarray) -> np.ndarray:
    """Markov parameters from one period of an MLS input, closed-form correction.

    For an MLS of levels :math:`\\pm a` and period N (not mean-removed),
    :math:`R_{ee}(0) = a^2`, :math:`R_{ee}(\\tau \\ne 0) = -a^2/N`, so

    .. math::

        R_{Ye}(\\tau) = a^2 (1 + \\tfrac1N) \\bar H_\\tau - \\tfrac{a^2}{N} S, \\quad
        S = \\sum_j \\bar H_j = \\frac{N}{a^2} \\sum_\\tau R_{Ye}(\\tau),

        \\bar H_\\tau = \\frac{R_{Ye}(\\tau) + a^2 S / N}{a^2 (1 + 1/N)}

    (Zhu, Skelton and Li 1995). ``Y`` must be the deviation from the operating point
    without excitation. Equal to :func:`markov_parameters` on the same data.
    """
    e = np.asarray(e, dtype=float)
    N = e.size
    a2 = float(np.mean(e ** 2))
    R = cross_correlation(e, Y)
    S = N * R.sum(axis=0) / a2
    return (R + a2 * S / N) / (a2 * (1.0 + 1.0 / N))


# --------------------------------------------------------------------------------------
# steps 3-4: covariances and D_q


COVARIANCE_METHODS = ("truncated", "record")


def output_covariances(markov: MarkovEstimate, input_variance: float, lags: int, *,
                       method: str = "truncated") -> np.ndarray:
    """Output covariances :math:`R_i = E[Y(j+i) Y(j)^T]`, i < ``lags``, shape (lags, m, m).

    The covariances the identified system has under a white input of variance W,

    .. math:: R_i = W \\sum_{t \\ge 0} H_{t+i} H_t^T,

    from the record, two estimators:

    ``truncated`` (default)
        :math:`R_i = W \\sum_{t=0}^{L-1-i} H_{t+i} H_t^T`: the white-input covariances of
        the Markov sequence of one period, zero beyond it (the impulse response has
        decayed). Then :math:`D_q = W \\sum_{u=1}^{L-1} v_u v_u^T` with
        :math:`v_u = [H_u; \\ldots; H_{u+q-1}]` (zero past L-1): positive semidefinite
        by construction, and its singular values beyond the order sit at the noise floor.
    ``record``
        The record's own covariance over whole periods with the PRBS autocorrelation
        removed exactly: its periodogram divided by the PRBS's, normalised to W,
        :math:`\\hat R_k = W \\hat Y_k \\hat Y_k^H / |\\hat e_k|^2 = W \\hat{\\bar H}_k
        \\hat{\\bar H}_k^H`, i.e. circular over the period (for an antiperiodic PRBS the
        circular sum over P counts each lag twice, hence a factor 1/2). Identical to
        ``truncated`` on noise-free data; with noise the wrap-around products of the
        (noise-only) tail with the head make :math:`D_q` indefinite, by about
        :math:`\\|H\\| \\sigma_h`, and add spurious singular values: the classical
        behaviour of the q-Markov Cover on data covariances, kept for comparison.
    """
    if method == "truncated":
        h = markov.h
        L = h.shape[0]
        R = np.empty((lags, h.shape[1], h.shape[1]))
        for i in range(lags):
            R[i] = h[i:].T @ h[:L - i]
        return input_variance * R
    if method == "record":
        H = markov.spectrum
        R = np.fft.ifft(H[:, :, None] * np.conj(H[:, None, :]), axis=0).real[:lags]
        return input_variance * (0.5 if markov.antiperiodic else 1.0) * R
    raise IdentificationError(f"covariance method {method!r} unknown; use one of "
                              f"{', '.join(COVARIANCE_METHODS)}")


def covariance_toeplitz(R: np.ndarray, q: int) -> np.ndarray:
    """:math:`R_q`, block (r, c) :math:`= R_{r-c}` (r >= c), :math:`R_{c-r}^T` (r < c)."""
    m = R.shape[1]
    out = np.empty((q * m, q * m))
    for r in range(q):
        for c in range(q):
            out[r * m:(r + 1) * m, c * m:(c + 1) * m] = R[r - c] if r >= c else R[c - r].T
    return out


def markov_toeplitz(h: np.ndarray, q: int) -> np.ndarray:
    """:math:`H_q`, lower block triangular, block (r, c) :math:`= H_{r-c}` (m x 1)."""
    m = h.shape[1]
    out = np.zeros((q * m, q))
    for c in range(q):
        out[c * m:, c] = h[:q - c].ravel()
    return out


def data_matrix(R: np.ndarray, h: np.ndarray, input_variance: float, q: int) -> np.ndarray:
    """:math:`D_q = R_q - H_q (I_q \\otimes W) H_q^T` (Liu and Skelton).

    For a white input, :math:`Y_q(j) = O_q x(j) + H_q [e(j); ...; e(j+q-1)]` with x(j)
    independent of the future input, so :math:`R_q = O_q X O_q^T + H_q (I \\otimes W)
    H_q^T` and :math:`D_q = O_q X O_q^T \\succeq 0` of rank n (X the state covariance,
    :math:`O_q` the observability matrix of q blocks).
    """
    Hq = markov_toeplitz(h, q)
    Dq = covariance_toeplitz(R, q) - input_variance * (Hq @ Hq.T)
    return 0.5 * (Dq + Dq.T)


def check_psd(Dq: np.ndarray, rtol: float = PSD_RTOL) -> PsdCheck:
    """Eigenvalues of D_q; positive semidefinite if :math:`\\lambda_{min} \\ge -rtol
    \\lambda_{max}`."""
    lam, U = np.linalg.eigh(Dq)
    lam, U = lam[::-1], U[:, ::-1]
    top = max(abs(lam[0]), 1e-300)
    tol = rtol * top
    return PsdCheck(lam, U, float(lam[-1]), float(lam[-1] / top), bool(lam[-1] >= -tol),
                    int((lam < -tol).sum()))


def noise_floor(markov: MarkovEstimate, input_variance: float, q: int) -> float:
    """Level of the singular values of D_q that noise alone produces.

    Noise of variance :math:`\\sigma_h^2` per element of the L Markov parameters adds
    about :math:`W L \\sigma_h^2 I` to :math:`D_q` (qm x qm); its eigenvalues spread up to
    :math:`W L \\sigma_h^2 (1 + \\sqrt{qm/L})^2` (Marchenko-Pastur edge), doubled here.
    """
    L, m = markov.h.shape
    return 2.0 * input_variance * L * markov.noise_var * (1.0 + math.sqrt(q * m / L)) ** 2


def supported_order(singular_values: np.ndarray, floor: float) -> int:
    """Number of singular values above the noise floor and the numerical zero."""
    s = np.asarray(singular_values)
    thr = max(floor, NUMERIC_RTOL * s[0])
    return int((s > thr).sum())


def settling_length(markov: MarkovEstimate, *, minimum: int = 16) -> int:
    """Support :math:`L_s` the Markov sequence needs: twice the last lag (in its first
    half) whose energy exceeds 9 m sigma_h^2 (3 sigma), at least ``minimum``, at most
    its current length.

    Where the response is below the noise, estimating more lags only adds unknowns; at
    twice that lag it has decayed to about the square of the noise-to-signal ratio.
    """
    h = markov.h
    L, m = h.shape
    energy = (h[:L // 2] ** 2).sum(axis=1)
    significant = np.flatnonzero(energy > 9.0 * m * markov.noise_var)
    if significant.size == 0:
        return min(L, minimum)
    return int(min(L, max(minimum, 2 * (int(significant[-1]) + 1))))


def choose_q(markov: MarkovEstimate, *, order: int, hold_samples: int) -> int:
    """Number q of lifted lags (q K fast samples) matched by the cover.

    The smallest q that keeps 1 - 1e-6 of the energy of the Markov sequence (its first
    half) and every lag above 4 sigma of the noise, bounded to
    [max(2, ceil((order + 1) / K) + 1), min(16, L // 4)].
    """
    h = markov.h
    L, m = h.shape
    energy = (h[:L // 2] ** 2).sum(axis=1)
    total = energy.sum()
    q_lo = max(2, math.ceil((order + 1) / hold_samples) + 1)
    q_hi = max(q_lo, min(Q_MAX_AUTO, L // 4))
    if total <= 0:
        return q_lo
    cum = np.cumsum(energy) / total
    q_energy = int(np.searchsorted(cum, 1.0 - 1e-6) + 1)
    significant = np.flatnonzero(energy > 16.0 * m * markov.noise_var)
    q_noise = int(significant[-1] + 1) if significant.size else q_lo
    return int(min(q_hi, max(q_lo, min(q_energy, q_noise))))


# --------------------------------------------------------------------------------------
# step 5: realization


def qmarkov_cover(Dq: np.ndarray, h: np.ndarray, *, q: int, order: int,
                  psd: PsdCheck | None = None) -> tuple[StateSpaceModel, np.ndarray]:
    """q-Markov Cover realization of order n from D_q and the Markov parameters.

    With :math:`D_q = O_q X O_q^T` factor :math:`D_q \\approx P P^T`,
    :math:`P = U_n \\Lambda_n^{1/2}` (n largest eigenvalues, negative ones clipped to
    zero), which is :math:`O_q` in the basis where X = I. Then

    .. math::

        C = P_{1}, \\quad A = P_{1:q-1}^{+} P_{2:q}, \\quad
        B = P_{1:q-1}^{+} [H_1; \\ldots; H_{q-1}], \\quad D = H_0

    (:math:`P_{i:j}` block rows i..j, m rows each; least squares, exact for data of an
    order-n system). The realization reproduces the first q Markov parameters and the
    first q covariances; :func:`markov_error` and :func:`covariance_error` measure how
    well. Returns the lifted model (sample time unset) and P.
    """
    m = h.shape[1]
    if psd is None:
        psd = check_psd(Dq)
    if order > Dq.shape[0] - m:
        raise IdentificationError(
            f"order {order} needs D_q of more than {order + m} rows (q m = {Dq.shape[0]}): "
            f"use a larger q or a lower order")
    lam = np.clip(psd.eigenvalues[:order], 0.0, None)
    zero = NUMERIC_RTOL * max(lam[0], 0.0)
    if lam[0] <= 0 or (lam <= zero).any():
        k = int((lam > zero).sum())
        raise IdentificationError(
            f"D_q has only {k} eigenvalues above numerical zero ({NUMERIC_RTOL:g} of the "
            f"largest): the data are those of an order-{k} system and an order-{order} "
            f"realization does not exist; use order <= {max(k, 1)}"
            + ("" if k else " and check that the output responds to the excitation"))
    Pf = psd.eigenvectors[:, :order] * np.sqrt(lam)
    C = Pf[:m]
    top, bottom = Pf[:-m], Pf[m:]
    A = np.linalg.lstsq(top, bottom, rcond=None)[0]
    B = np.linalg.lstsq(top, h[1:q].reshape(-1, 1), rcond=None)[0]
    D = h[0].reshape(m, 1)
    return StateSpaceModel(A, B, C, D, float("nan")), Pf


def lift_model(model: StateSpaceModel, hold_samples: int) -> StateSpaceModel:
    """The fast model seen at the PRBS rate with the input held K samples.

    With :math:`x_s(j) = x(jK)`, :math:`e(jK+i) = e_s(j)` and
    :math:`\\Gamma_i = \\sum_{l<i} A^l` (:math:`\\Gamma_0 = 0`):

    .. math::

        x(jK+i) = A^i x_s(j) + \\Gamma_i B e_s(j), \\qquad
        y(jK+i) = C A^i x_s(j) + (D + C \\Gamma_i B) e_s(j),

        A_s = A^K, \\quad B_s = \\Gamma_K B, \\quad
        C_L = \\begin{bmatrix} C \\\\ C A \\\\ \\vdots \\\\ C A^{K-1} \\end{bmatrix}, \\quad
        D_L = \\begin{bmatrix} D \\\\ D + C B \\\\ \\vdots \\\\ D + C \\Gamma_{K-1} B
        \\end{bmatrix}.

    Row i of the lifted output is fast sample jK + i; row 0 is the sample at which the new
    PRBS value is applied (it sees it only through D).
    """
    A, B, C, D = model.A, model.B, model.C, model.D
    K = int(hold_samples)
    n = A.shape[0]
    rows_c, rows_d = [], []
    Ai = np.eye(n)
    Gi = np.zeros((n, n))
    for _ in range(K):
        rows_c.append(C @ Ai)
        rows_d.append(D + C @ Gi @ B)
        Gi = Gi + Ai
        Ai = Ai @ A
    return StateSpaceModel(Ai, Gi @ B, np.vstack(rows_c), np.vstack(rows_d),
                           model.sample_time_s * K)


def fast_from_lifted(lifted: StateSpaceModel, hold_samples: int, *,
                     feedthrough: bool = True,
                     sample_time_s: float = 0.01) -> StateSpaceModel:
    """Fast-rate (A, B, C, D) from a lifted model (inverse of :func:`lift_model`).

    :math:`C_L` is the fast observability matrix over one hold, so
    :math:`A = C_{L,0:K-1}^{+} C_{L,1:K}` (shift by one fast row; needs n <= K - 1),
    :math:`C = C_{L,0}`, :math:`D = D_{L,0}` and B from :math:`B_s = \\Gamma_K B`
    (:math:`\\Gamma_K = \\sum_{j<K} A^j`, invertible unless A has a non-trivial K-th root
    of unity as eigenvalue; well conditioned for the slow poles of this plant). With
    ``feedthrough=False`` D is set to 0.
    """
    K = int(hold_samples)
    Cl = lifted.C
    n = lifted.order
    if K < 2 or K - 1 < n:
        raise IdentificationError(
            f"fast-rate recovery from the lifted output map needs hold_samples >= order "
            f"+ 1 (K={K}, order {n}): use order <= {max(K - 1, 0)}")
    A = np.linalg.lstsq(Cl[:-1], Cl[1:], rcond=None)[0]
    G = sum(np.linalg.matrix_power(A, j) for j in range(K))
    B = np.linalg.solve(G, lifted.B)
    D = lifted.D[:1].copy() if feedthrough else np.zeros((1, 1))
    return StateSpaceModel(A, B, Cl[:1].copy(), D, sample_time_s)


def held_pulse_regressor(A: np.ndarray, C: np.ndarray, hold_samples: int,
                         count: int) -> np.ndarray:
    """Rows :math:`\\varphi(t) = C \\sum_{s=0}^{\\min(t,K)-1} A^{t-1-s}`, t < count.

    The response of (A, B, C, 0) to a unit pulse held K samples is
    :math:`g(t) = \\varphi(t) B`; the lifted Markov parameters are
    :math:`H_j[i] = g(jK + i) + D [j = 0]`.
    """
    n = A.shape[0]
    Z = np.zeros((n, n))
    out = np.empty((count, n))
    eye = np.eye(n)
    for t in range(count):
        out[t] = (C @ Z)[0]
        Z = A @ Z + (eye if t < hold_samples else 0.0)
    return out


def fast_from_factor(factor: np.ndarray, h: np.ndarray, *, hold_samples: int, q: int,
                     feedthrough: bool = False,
                     sample_time_s: float = 0.01) -> StateSpaceModel:
    """Fast-rate (A, B, C, D) from the factor P of D_q and the lifted Markov parameters.

    The block rows of :math:`P = O_q` are :math:`C_L A_s^j`, whose rows are
    :math:`C A^{jK+i}`: P is the fast observability matrix over the qK consecutive fast
    samples :math:`y(jK), \\ldots, y(jK + qK - 1)`. Hence (least squares over all qK rows,
    better conditioned than the K rows of :math:`C_L` alone)

    .. math:: C = P_0, \\qquad A = P_{0:qK-1}^{+} P_{1:qK}.

    B (and D with ``feedthrough``) by linear least squares on the qK samples of the held
    pulse response :math:`H_0..H_{q-1}`:
    :math:`H_j[i] = \\varphi(jK+i) B + D [j=0]` (:func:`held_pulse_regressor`).
    """
    K = int(hold_samples)
    n = factor.shape[1]
    C = factor[:1].copy()
    A = np.linalg.lstsq(factor[:-1], factor[1:], rcond=None)[0]
    g = h[:q].reshape(-1)
    Phi = held_pulse_regressor(A, C, K, g.size)
    if feedthrough:
        Phi = np.hstack([Phi, (np.arange(g.size) < K).astype(float)[:, None]])
    sol = np.linalg.lstsq(Phi, g, rcond=None)[0]
    B = sol[:n].reshape(n, 1)
    D = np.array([[sol[n]]]) if feedthrough else np.zeros((1, 1))
    return StateSpaceModel(A, B, C, D, sample_time_s)


# --------------------------------------------------------------------------------------
# step 6: closed loop <-> open loop


def closed_loop_from_open_loop(model: StateSpaceModel,
                               feedback_gain: float) -> StateSpaceModel:
    """T = G / (1 + Kp G): the loop u = e - Kp y around G = (A, B, C, D).

    With :math:`\\beta = 1 / (1 + K_p D)`:
    :math:`T = (A - K_p \\beta B C, \\beta B, \\beta C, \\beta D)`.
    """
    A, B, C, D = model.A, model.B, model.C, model.D
    beta = 1.0 / (1.0 + feedback_gain * float(D[0, 0]))
    return StateSpaceModel(A - feedback_gain * beta * B @ C, beta * B, beta * C, beta * D,
                           model.sample_time_s)


def open_loop_from_closed_loop(model: StateSpaceModel,
                               feedback_gain: float) -> StateSpaceModel:
    """The plant G from the identified loop T = G / (1 + Kp G): G = T / (1 - Kp T).

    Sign convention: the experiment's controller is :math:`u = K_p (r - y) + e`, so in
    deviations :math:`e = u + K_p y` and with :math:`T = (A_c, B_c, C_c, D_c)`,
    :math:`\\alpha = 1 / (1 - K_p D_c)`:

    .. math:: G = (A_c + K_p \\alpha B_c C_c, \\; \\alpha B_c, \\; \\alpha C_c, \\;
              \\alpha D_c),

    the same order, no cancellation (in transfer functions, T = N / D_c gives
    G = N / (D_c - K_p N), :func:`open_loop_tf_from_closed_loop`). Kp = 0 (open-loop
    data) is the identity.
    """
    A, B, C, D = model.A, model.B, model.C, model.D
    den = 1.0 - feedback_gain * float(D[0, 0])
    if abs(den) < 1e-12:
        raise IdentificationError(
            "1 - Kp D = 0: the identified loop has a direct feedthrough 1/Kp and the plant "
            "cannot be recovered; identify with feedthrough=False")
    alpha = 1.0 / den
    return StateSpaceModel(A + feedback_gain * alpha * B @ C, alpha * B, alpha * C,
                           alpha * D, model.sample_time_s)


def open_loop_tf_from_closed_loop(num: np.ndarray, den: np.ndarray,
                                  feedback_gain: float) -> tuple[np.ndarray, np.ndarray]:
    """G = N / (D_c - Kp N) from T = N / D_c (descending powers, same length padded)."""
    num = np.atleast_1d(np.asarray(num, dtype=float))
    den = np.atleast_1d(np.asarray(den, dtype=float))
    n = max(num.size, den.size)
    num = np.concatenate([np.zeros(n - num.size), num])
    den = np.concatenate([np.zeros(n - den.size), den])
    return num, den - feedback_gain * num


# --------------------------------------------------------------------------------------
# step 7: the quantities of Fig. 4


def markov_error(lifted: StateSpaceModel, h: np.ndarray, q: int) -> float:
    """Relative Markov-parameter error over the first q lifted lags (qK fast samples).

    .. math:: \\epsilon_M = \\frac{\\|\\hat H_{0:q} - H_{0:q}\\|_F}{\\|H_{0:q}\\|_F}

    with :math:`\\hat H` the model's and H the data's Markov parameters.
    """
    ref = h[:q]
    return float(np.linalg.norm(lifted.markov(q) - ref) / np.linalg.norm(ref))


def covariance_error(lifted: StateSpaceModel, R: np.ndarray, input_variance: float,
                     q: int) -> float:
    """Relative error of the model's first q output covariances against the data's.

    Model: :math:`X = A_s X A_s^T + W B_s B_s^T`, :math:`R_0 = C X C^T + W D D^T`,
    :math:`R_i = C A^i X C^T + C A^{i-1} B W D^T` (i >= 1). NaN if the model is unstable.
    """
    A, B, C, D = lifted.A, lifted.B, lifted.C, lifted.D
    if np.max(np.abs(np.linalg.eigvals(A))) >= 1.0:
        return float("nan")
    X = sla.solve_discrete_lyapunov(A, input_variance * B @ B.T)
    Rm = np.empty_like(R[:q])
    Rm[0] = C @ X @ C.T + input_variance * D @ D.T
    Ai = np.eye(A.shape[0])
    for i in range(1, q):
        Rm[i] = C @ (Ai @ A) @ X @ C.T + C @ Ai @ B * input_variance @ D.T
        Ai = Ai @ A
    return float(np.linalg.norm(Rm - R[:q]) / np.linalg.norm(R[:q]))


def periodic_response(lifted: StateSpaceModel, e_slow: np.ndarray) -> np.ndarray:
    """Periodic steady-state lifted response (P, m) to one period of ``e_slow``.

    Exact, by the DFT: :math:`\\hat Y_k = G_L(e^{2\\pi i k / P}) \\hat e_k`, with
    :math:`G_L(z) = C_L (zI - A_s)^{-1} B_s + D_L` (a pole on a harmonic gives inf).
    """
    P = e_slow.size
    E = np.fft.fft(e_slow)
    z = np.exp(2j * np.pi * np.arange(P) / P)
    with np.errstate(all="ignore"):
        G = lifted.frequency_response(z)
    return np.fft.ifft(G * E[:, None], axis=0).real


def response_error(lifted: StateSpaceModel, record: LiftedRecord) -> float:
    """Relative response error over the whole record.

    .. math:: \\epsilon_y = \\frac{\\|y - \\hat y\\|_2}{\\|y\\|_2}

    with y the measured output deviation (all M periods, not averaged) and
    :math:`\\hat y` the model's periodic steady-state response to the same PRBS.
    """
    try:
        yhat = periodic_response(lifted, record.excitation).reshape(-1)
    except np.linalg.LinAlgError:  # a pole exactly on a harmonic of the period
        return float("nan")
    yhat = np.tile(yhat, record.n_periods)
    y = record.output_full
    return float(np.linalg.norm(y - yhat) / np.linalg.norm(y))


# --------------------------------------------------------------------------------------
# data checks


def check_saturation(u_total: np.ndarray | None, y: np.ndarray | None,
                     u_limits: tuple[float, float] | None = (-1.0, 1.0),
                     y_limits: tuple[float, float] | None = None, *,
                     tolerance: float = 0.005) -> list[str]:
    """Warnings for a valve command or a chamber pressure at a limit during the test.

    A sample counts as saturated within ``tolerance`` x (range) of a limit. The linear
    analysis assumes neither happens: a clamped command does not carry the PRBS, and a
    chamber at supply (or atmospheric) pressure does not respond to it.

    Parameters
    ----------
    u_total
        The full valve command (controller output plus PRBS, after any clamp).
    y
        The chamber pressure in bar, absolute or gauge, matching ``y_limits``.
    u_limits, y_limits
        (low, high), either may be None (one-sided); ``y_limits`` typically (0 or
        atmospheric, supply pressure). The band is ``tolerance`` x (high - low), or
        ``tolerance`` x max(|limit|, 1) for a one-sided limit.
    """
    out: list[str] = []
    checks = [("valve command", u_total, u_limits,
               "lower the PRBS magnitude or Kp, or move the operating point away from the "
               "limit"),
              ("chamber pressure", y, y_limits,
               "the chamber is at the supply/exhaust pressure: lower the PRBS magnitude or "
               "move the target away from the supply pressure")]
    for name, x, lim, advice in checks:
        if x is None or lim is None:
            continue
        x = np.asarray(x, dtype=float).ravel()
        lo = None if lim[0] is None else float(lim[0])
        hi = None if lim[1] is None else float(lim[1])
        sides = []
        for side, value in (("upper", hi), ("lower", lo)):
            if value is None:
                continue
            if lo is not None and hi is not None:
                tol = tolerance * (hi - lo)
            else:
                tol = tolerance * max(abs(value), 1.0)
            sides.append((side, value, x >= value - tol if side == "upper"
                          else x <= value + tol))
        for side, lim_v, mask in sides:
            frac = float(mask.mean()) if x.size else 0.0
            if frac > 0.0:
                out.append(
                    f"{name} at its {side} limit {lim_v:g} in {100 * frac:.3g} % of the "
                    f"samples ({int(mask.sum())} of {x.size}): the data are not linear in "
                    f"the PRBS there; {advice}")
    return out


# --------------------------------------------------------------------------------------
# the entry point


@dataclass
class IdentificationResult:
    """Everything :func:`identify` found; :meth:`report` gives the Fig. 4 summary.

    ``model`` is the open-loop plant (fast rate, ``A, B, C, D`` shortcuts),
    ``closed_loop`` the identified T from the excitation to the output, ``lifted`` the
    q-Markov Cover of the lifted loop at the PRBS rate. ``q`` lifted lags = ``q_fast``
    fast samples were matched. ``singular_values`` are those of D_q (``dq_psd`` and
    ``dq_min_eigenvalue`` before clipping). ``markov_error``, ``response_error`` and
    ``covariance_error`` refer to the closed loop, which is what the data measure.
    """

    model: StateSpaceModel
    closed_loop: StateSpaceModel
    lifted: StateSpaceModel
    theta: tuple[float, float, float, float] | None
    order: int
    q: int
    q_fast: int
    singular_values: np.ndarray
    supported_order: int
    noise_floor: float
    dq_psd: bool
    dq_min_eigenvalue: float
    dq_min_relative: float
    markov_error: float
    response_error: float
    covariance_error: float
    lifting_residual: float
    markov: np.ndarray
    hold_samples: int
    sequence_period: int
    n_periods: int
    antiperiodic: bool
    feedback_gain: float
    sample_time_s: float
    output_mean: float
    noise_std: float | None
    warnings: list[str] = field(default_factory=list)

    @property
    def A(self) -> np.ndarray:
        return self.model.A

    @property
    def B(self) -> np.ndarray:
        return self.model.B

    @property
    def C(self) -> np.ndarray:
        return self.model.C

    @property
    def D(self) -> np.ndarray:
        return self.model.D

    def report(self, singular_values: int = 8) -> dict:
        """JSON-ready summary: q, singular values, PSD, Fig. 4 errors, theta, warnings."""
        s = self.singular_values
        return {
            "order": self.order, "q": self.q, "q_fast_samples": self.q_fast,
            "singular_values": [float(v) for v in s[:singular_values]],
            "singular_values_relative": [float(v / s[0]) for v in s[:singular_values]],
            "supported_order": self.supported_order, "noise_floor": self.noise_floor,
            "dq_psd": self.dq_psd, "dq_min_eigenvalue": self.dq_min_eigenvalue,
            "markov_error": self.markov_error, "response_error": self.response_error,
            "covariance_error": self.covariance_error,
            "lifting_residual": self.lifting_residual,
            "theta": None if self.theta is None else list(self.theta),
            "poles": [[float(p.real), float(p.imag)] for p in self.model.poles],
            "closed_loop_poles": [[float(p.real), float(p.imag)]
                                  for p in self.closed_loop.poles],
            "n_periods": self.n_periods, "noise_std": self.noise_std,
            "warnings": list(self.warnings),
        }


def identify(excitation: np.ndarray, output: np.ndarray, *, hold_samples: int,
             sequence_period: int, order: int = 2, q: int | None = None,
             feedback_gain: float = 0.0, sample_time_s: float = 0.01,
             feedthrough: bool = False, remove_mean: bool = True,
             covariances: str = "truncated", markov_length: int | None = None,
             valve_command: np.ndarray | None = None,
             valve_limits: tuple[float, float] | None = (-1.0, 1.0),
             chamber_pressure: np.ndarray | None = None,
             pressure_limits: tuple[float, float] | None = None) -> IdentificationResult:
    """Multirate q-Markov Cover identification of one operating point.

    Identifies the closed loop T from the held PRBS to the output at the PRBS rate
    (lifted, K outputs per PRBS value), recovers its fast-rate model, then the plant
    G = T / (1 - Kp T).

    Parameters
    ----------
    excitation, output
        See :func:`lift_record`: fast rate, equal length, aligned, whole periods after
        settling; ``output`` the chamber pressure (its mean over the whole periods is
        removed when ``remove_mean``).
    hold_samples
        K (12 in the paper: 0.12 s PRBS period, 0.01 s output period).
    sequence_period
        Slow samples per period of the PRBS (N = 2^n - 1 for ``mls``, 2N otherwise).
    order
        State dimension n (2 for Eq. 3).
    q
        Lifted lags matched (q K fast samples); default :func:`choose_q`.
    markov_length
        Support :math:`L_s` (slow lags) of the Markov sequence; default: a first pass on
        :func:`default_markov_length`, then :func:`settling_length` of it.
    covariances
        ``truncated`` (default) or ``record``, see :func:`output_covariances`.
    feedback_gain
        Kp of the P controller during the test, :math:`u = K_p (r - y) + e`; 0 for
        open-loop data (then T = G).
    feedthrough
        Estimate D (default: D = 0, the plant has a sample of delay through the hold).
    valve_command, chamber_pressure
        Optional absolute records for :func:`check_saturation`.

    Returns
    -------
    IdentificationResult

    Raises
    ------
    IdentificationError
        With a message that says what to change.
    """
    K = int(hold_samples)
    if order < 1:
        raise IdentificationError(f"order must be >= 1, got {order}")
    if feedback_gain < 0:
        raise IdentificationError(f"feedback_gain is Kp >= 0 of u = Kp (r - y) + e, got "
                                  f"{feedback_gain}")
    record = lift_record(excitation, output, hold_samples=K,
                         sequence_period=sequence_period, remove_mean=remove_mean,
                         sample_time_s=sample_time_s)
    warnings: list[str] = []
    warnings += check_saturation(valve_command, chamber_pressure, valve_limits,
                                 pressure_limits)
    est = markov_parameters(record.excitation, record.output, length=markov_length,
                            antiperiodic=record.antiperiodic)
    first = est
    if markov_length is None:
        # second pass on the support the response needs (shorter when noise hides the
        # tail); the noise level is kept from the longer first pass, whose tail is
        # noise only
        Ls = settling_length(est)
        if Ls < est.h.shape[0]:
            est = replace(markov_parameters(record.excitation, record.output, length=Ls,
                                            antiperiodic=record.antiperiodic),
                          noise_var=est.noise_var)
    h = est.h
    L, m = h.shape
    W = record.input_variance
    if first.tail_ratio > 0.05:
        L0 = first.h.shape[0]
        warnings.append(
            f"the Markov parameters at lags {L0 // 2}..{L0 - 1} (of {L0}) reach "
            f"{100 * first.tail_ratio:.3g} % of the peak: either the loop has not settled "
            f"within {L0 // 2} PRBS samples (use a higher PRBS order, a larger "
            f"markov_length or a faster loop: larger Kp) or the noise is high (use more "
            f"periods or a larger PRBS magnitude)")
    if q is None:
        q = choose_q(est, order=order, hold_samples=K)
    q = int(q)
    if q < 2:
        raise IdentificationError(f"q={q}: the q-Markov Cover needs q >= 2 lifted lags")
    if q * K < order + 2:
        raise IdentificationError(
            f"q={q} lifted lags ({q * K} fast samples) cannot fix an order-{order} model: "
            f"use q >= {math.ceil((order + 2) / K)}")
    if q > L // 2:
        raise IdentificationError(
            f"q={q} exceeds half the estimated Markov sequence ({L} lifted lags): use "
            f"q <= {L // 2}, a larger markov_length or a longer PRBS (higher order)")
    R = output_covariances(est, W, q, method=covariances)
    Dq = data_matrix(R, h, W, q)
    psd = check_psd(Dq)
    sv = np.abs(psd.eigenvalues)
    sv = np.sort(sv)[::-1]
    floor = noise_floor(est, W, q)
    n_sup = supported_order(sv, floor)
    thr = max(floor, NUMERIC_RTOL * sv[0])
    s1 = sv[0] if sv[0] > 0 else 1.0
    if not psd.is_psd:
        warnings.append(
            f"D_q is not positive semidefinite: {psd.n_negative} negative eigenvalues, the "
            f"smallest {psd.min_eigenvalue:.3e} ({psd.min_relative:.2e} of the largest); "
            f"clipped to zero before the factorization"
            + (" (they are at the noise level and do not enter the order-"
               f"{order} factor)" if -psd.min_eigenvalue <= thr else
               f": they exceed the noise level {thr:.3e} of the Markov parameters"
               + ("; with covariances='record' this is the wrap-around of the noise in "
                  "the record's covariances, use covariances='truncated'"
                  if covariances == "record" else
                  "; the records are not those of a linear loop driven by the PRBS: check "
                  "saturation, drift of the operating point and the alignment of "
                  "excitation and output")))
    if n_sup < order:
        noisy = ", ".join(f"s{i + 1}={sv[i]:.3e}" for i in range(n_sup, order))
        warnings.append(
            f"order {order} requested but only {n_sup} singular values of D_q are above "
            f"the noise level {thr:.3e} ({noisy} are at noise level, relative "
            f"{sv[n_sup] / s1:.2e}): the data support order <= {n_sup}; use "
            f"order={max(n_sup, 1)}, or more periods / a larger PRBS magnitude")
    elif n_sup > order:
        warnings.append(
            f"D_q has {n_sup} singular values above the noise level {thr:.3e}; the "
            f"order-{order} model neglects s{order + 1}/s1 = {sv[order] / s1:.2e} "
            f"(unmodelled dynamics or nonlinearity; a higher order may fit better)")
    lifted_cover, factor = qmarkov_cover(Dq, h, q=q, order=order, psd=psd)
    closed = fast_from_factor(factor, h, hold_samples=K, q=q, feedthrough=feedthrough,
                              sample_time_s=sample_time_s)
    lifted = lift_model(closed, K)
    # consistency of the fast model with the cover's own A_s (similarity invariant):
    # the largest distance between the eigenvalues of A^K and of A_s
    ev_fast = np.sort_complex(np.linalg.eigvals(lifted.A))
    ev_cover = np.sort_complex(np.linalg.eigvals(lifted_cover.A))
    lifting_residual = float(np.max(np.abs(ev_fast - ev_cover)))
    plant = open_loop_from_closed_loop(closed, feedback_gain)
    theta = (SecondOrderModel.from_state_space(plant).theta
             if order == 2 and not feedthrough else None)
    if np.max(np.abs(closed.poles)) >= 1.0:
        warnings.append(
            f"the identified closed loop is unstable (poles {np.round(closed.poles, 5)}): "
            f"the P loop of the experiment was stable, so the data or the order are wrong; "
            f"check saturation and try another order or q")
    m_err = markov_error(lifted, h, q)
    r_err = response_error(lifted, record)
    c_err = covariance_error(lifted, R, W, q)
    return IdentificationResult(
        model=plant, closed_loop=closed, lifted=lifted, theta=theta, order=order, q=q,
        q_fast=q * K, singular_values=sv, supported_order=n_sup, noise_floor=float(floor),
        dq_psd=psd.is_psd, dq_min_eigenvalue=psd.min_eigenvalue,
        dq_min_relative=psd.min_relative, markov_error=m_err, response_error=r_err,
        covariance_error=c_err, lifting_residual=lifting_residual, markov=h,
        hold_samples=K, sequence_period=int(sequence_period), n_periods=record.n_periods,
        antiperiodic=record.antiperiodic, feedback_gain=float(feedback_gain),
        sample_time_s=float(sample_time_s), output_mean=record.output_mean,
        noise_std=record.noise_std, warnings=warnings)
