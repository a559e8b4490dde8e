"""Kalman filter state estimation for the MPC (paper section 4.2, Eq. 16-18), ROS-free.

The paper's observer in predictor form, Eq. 16-18:

.. math::

    \\hat x(k+1) = A \\hat x(k) + B v(k) + L(k) (y_m(k) - C \\hat x(k)) \\qquad (16)

    L(k) = A P(k) C^T (V + C P(k) C^T)^{-1} \\qquad (17)

    P(k+1) = A P(k) A^T + W - L(k) C P(k) A^T \\qquad (18)

with W the process and V the measurement noise covariance (Eq. 7), :math:`\\hat x(k)` the
estimate of x(k) from the measurements up to k-1 and P(k) its error covariance. Writing
:math:`L = A M` with :math:`M = P C^T (V + C P C^T)^{-1}` splits Eq. 16 into a measurement
update :math:`\\hat x(k|k) = \\hat x(k|k-1) + M e(k)`, :math:`e = y_m - C \\hat x(k|k-1)`
(:meth:`KalmanFilter.correct`), and a time update
:math:`\\hat x(k+1|k) = A \\hat x(k|k) + B v(k)` (:meth:`KalmanFilter.predict`), so that
the MPC can use the filtered estimate :math:`\\hat x(k|k)`, which already contains y_m(k),
instead of the one-sample-old :math:`\\hat x(k|k-1)` (``state_for_mpc``; "predicted" is
the paper's literal arrangement).

Which model the filter runs on (``form``)
-----------------------------------------
* ``"augmented"`` (default): the incremental model of the MPC
  (:func:`airbrake_ros.core.control.mpc.incremental_model`), state :math:`[\\Delta x; y - y_{op}]`
  (n+1 values), input :math:`v = \\Delta u(k) = u(k) - u(k-1)`, measurement
  :math:`y_m - y_{op}`. Its estimate is the MPC's state as it is. Process noise on the
  y-state is an output random walk: the filter then attributes a persistent model error to
  it, which together with the MPC's integrating y-state removes steady-state offsets.
* ``"plain"``: the model (A, B, C) itself, state x (n values), input :math:`u - u_{op}`.
  This is Eq. 16 as printed on the Eq. 5 realisation: by linearity, the filter on
  :math:`(\\Delta x, \\Delta u, \\Delta y_m)` of Eq. 6 has the same gain L and its
  estimate is the increment of this one. The MPC's state is then
  :math:`[\\hat x_s(k) - \\hat x_s(k-1);\\ y_m(k) - y_{op}]` (the measured output, which
  keeps the integral action). This is the form the paper's Table 2 gains apply to.

Gains (``gain_mode``)
---------------------
* ``"riccati"``: the time-varying recursion (17)-(18) from P(0) = ``initial_covariance`` I.
  It does not depend on the data, so the sequence of gains is computed once at
  construction until it converges (then the last gain is used for ever);
* ``"steady_state"``: the limit, from the discrete algebraic Riccati equation
  (``scipy.linalg.solve_discrete_are``);
* ``"fixed"``: a given predictor gain L (``fixed_gain``, or ``fixed_gain_preset``: the
  paper's Table 2, [5.5, 4.3], [9.2, 7.3], [9.6, 8.4] at 2, 3, 4 bar; ``paper_table2``
  gives each design point of the gain-scheduled MPC its own row,
  :func:`table2_gain_preset`). **The Table 2 gains
  are in the state coordinates of the paper's Eq. 5 realisation** (A = [[-a1, 0.48 a1],
  [1, 0]], B = [1, 0]^T, C = [-0.0078 a1, a2]) and for the ``"plain"`` form: with any other
  realisation or model they are meaningless. A fixed gain for which A - L C is not stable
  is rejected.

The per-step arithmetic is plain Python on tuples (for 2-3 states much faster than numpy).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from airbrake_ros.core.control.mpc import check_model, check_operating_point, incremental_model
from airbrake_ros.core.models.statespace import StateSpaceModel
from airbrake_ros.core.parameters import ParameterError, ParameterSet, param

__all__ = [
    "KalmanParameters", "KalmanEstimate", "KalmanFilter", "PAPER_TABLE2_GAINS",
    "kalman_gain", "riccati_step", "steady_state_covariance", "observer_spectral_radius",
    "TABLE2_PER_POINT", "table2_gain_preset",
]

#: Table 2 of the paper: Kalman gain L per operating point (bar gauge). Eq. 5 coordinates,
#: ``form="plain"`` only (see the module docstring).
PAPER_TABLE2_GAINS = {2.0: (5.5, 4.3), 3.0: (9.2, 7.3), 4.0: (9.6, 8.4)}
_PRESETS = {"paper_2bar": PAPER_TABLE2_GAINS[2.0], "paper_3bar": PAPER_TABLE2_GAINS[3.0],
            "paper_4bar": PAPER_TABLE2_GAINS[4.0]}
#: ``fixed_gain_preset`` value: each design point of the gain-scheduled MPC takes its own
#: Table 2 row (resolved per point by :func:`table2_gain_preset`).
TABLE2_PER_POINT = "paper_table2"


def table2_gain_preset(point_bar: float) -> str:
    """The ``fixed_gain_preset`` of Table 2's row at ``point_bar`` (2, 3 or 4 bar);
    ParameterError naming ``design_points_bar`` for any other point."""
    for point, name in ((2.0, "paper_2bar"), (3.0, "paper_3bar"), (4.0, "paper_4bar")):
        if abs(point_bar - point) < 1e-9:
            return name
    raise ParameterError("design_points_bar", f"Table 2 has gains at 2, 3 and 4 bar only, "
                         f"not at {point_bar:g} bar (fixed_gain_preset {TABLE2_PER_POINT})")


@dataclass(frozen=True)
class KalmanParameters(ParameterSet):
    """Noise covariances (Eq. 7), gain computation and model form of the estimator."""

    form: str = param("augmented", "model the filter runs on: the MPC's incremental "
                      "model [delta x; y] or the plain model x (paper Eq. 16 / Table 2)",
                      choices=("augmented", "plain"))
    gain_mode: str = param("riccati", "time-varying Riccati recursion (Eq. 17-18), its "
                           "steady state (DARE), or a fixed gain",
                           choices=("riccati", "steady_state", "fixed"))
    process_noise_variance: float = param(
        1e-4, "W = this * I (Eq. 7), bar^2 (the states are in the model's units)",
        low=0.0)
    process_noise_covariance: list = param(
        [], "full W, n_f x n_f row-major (n_f = n+1 for the augmented form, n for the "
        "plain one), symmetric positive semidefinite; empty = process_noise_variance * I")
    measurement_noise_variance: float = param(
        1e-4, "V of Eq. 7, bar^2, the pressure sensor's noise variance", low=0.0,
        low_open=True)
    initial_covariance: float = param(1.0, "P(0) = this * I for the Riccati recursion",
                                      low=0.0)
    fixed_gain: list = param([], "predictor gain L of Eq. 16 for gain_mode = fixed "
                             "(n_f values, in the filter's state coordinates)")
    fixed_gain_preset: str = param(
        "none", "the paper's Table 2 gain for gain_mode = fixed (Eq. 5 realisation, "
        "plain form only; paper_table2: each design point its own row)",
        choices=("none", "paper_2bar", "paper_3bar", "paper_4bar", TABLE2_PER_POINT))
    state_for_mpc: str = param(
        "filtered", "estimate given to the MPC: filtered x(k|k) (uses y_m(k)) or "
        "predicted x(k|k-1) (the paper's Eq. 16 literally)",
        choices=("filtered", "predicted"))
    riccati_tolerance: float = param(
        1e-12, "the recursion has converged when P changes by less than this "
        "(relative, max norm)", low=0.0, low_open=True, high=1e-3)
    riccati_max_steps: int = param(200000, "give up the recursion after this many steps",
                                   low=1, high=10000000)

    def validate(self) -> None:
        if self.gain_mode == "fixed":
            if bool(self.fixed_gain) == (self.fixed_gain_preset != "none"):
                raise ParameterError(
                    "fixed_gain", "gain_mode 'fixed' needs exactly one of fixed_gain "
                    "(a list) or fixed_gain_preset")
            if self.fixed_gain_preset != "none" and self.form != "plain":
                raise ParameterError(
                    "fixed_gain_preset", "the paper's Table 2 gains are for the plain "
                    "Eq. 5 model (form = 'plain')")
        elif self.fixed_gain or self.fixed_gain_preset != "none":
            raise ParameterError("fixed_gain",
                                 f"only used with gain_mode 'fixed', not '{self.gain_mode}'")

    def gain_vector(self) -> tuple[float, ...]:
        """The fixed gain (preset or list); empty unless gain_mode is fixed."""
        if self.fixed_gain_preset == TABLE2_PER_POINT:
            raise ParameterError("fixed_gain_preset", f"{TABLE2_PER_POINT} picks a gain per "
                                 "design point: resolve it with table2_gain_preset (the "
                                 "gain-scheduled designs do)")
        if self.fixed_gain_preset != "none":
            return tuple(_PRESETS[self.fixed_gain_preset])
        return tuple(float(v) for v in self.fixed_gain)


# ------------------------------------------------------------------ Riccati arithmetic

def kalman_gain(A: np.ndarray, C: np.ndarray, P: np.ndarray, V: float) -> np.ndarray:
    """Predictor gain of Eq. 17, L = A P C^T (V + C P C^T)^-1, shape (n, 1)."""
    C = np.asarray(C, dtype=float).reshape(1, -1)
    s = float(V) + (C @ P @ C.T).item()
    return A @ P @ C.T / s


def riccati_step(A: np.ndarray, C: np.ndarray, P: np.ndarray, W: np.ndarray,
                 V: float) -> np.ndarray:
    """P(k+1) of Eq. 18, A P A^T + W - L C P A^T with L of Eq. 17 (symmetrised)."""
    C = np.asarray(C, dtype=float).reshape(1, -1)
    L = kalman_gain(A, C, P, V)
    nxt = A @ P @ A.T + W - L @ C @ P @ A.T
    return 0.5 * (nxt + nxt.T)


def steady_state_covariance(A: np.ndarray, C: np.ndarray, W: np.ndarray,
                            V: float) -> np.ndarray:
    """The fixed point of Eq. 18 (prior covariance), from the DARE of the dual problem."""
    from scipy.linalg import solve_discrete_are
    C = np.asarray(C, dtype=float).reshape(1, -1)
    P = solve_discrete_are(A.T, C.T, W, np.array([[float(V)]]))
    return 0.5 * (P + P.T)


def observer_spectral_radius(A: np.ndarray, C: np.ndarray, L: Any) -> float:
    """Spectral radius of A - L C (the observer error dynamics); < 1 means stable."""
    A = np.asarray(A, dtype=float)
    L = np.asarray(L, dtype=float).reshape(-1, 1)
    C = np.asarray(C, dtype=float).reshape(1, -1)
    return float(max(abs(np.linalg.eigvals(A - L @ C))))


# ---------------------------------------------------------------------------- estimate

@dataclass(frozen=True, slots=True)
class KalmanEstimate:
    """The estimator's output at sample k (filter coordinates; pressures absolute, bar).

    ``mpc_state`` is the augmented state ``[delta x; y - y_op]`` for
    :class:`airbrake_ros.core.control.mpc.MpcController` (chosen by ``state_for_mpc``).
    ``state_next`` / ``output_next_bar`` (x(k+1|k), Eq. 16's result) are None until the
    time update (:meth:`KalmanFilter.predict`, or :meth:`KalmanFilter.step`).
    """

    mpc_state: np.ndarray
    state_prior: tuple
    state_filtered: tuple | None
    output_prior_bar: float
    output_filtered_bar: float
    innovation_bar: float
    measurement_used: bool
    state_next: tuple | None = None
    output_next_bar: float | None = None

    @property
    def state(self) -> tuple:
        """x(k+1|k) after a time update, else the estimate the MPC uses at k."""
        if self.state_next is not None:
            return self.state_next
        return self.state_filtered if self.state_filtered is not None else self.state_prior


# ------------------------------------------------------------------------------ filter

def _tuple_matrix(m: np.ndarray) -> tuple[tuple[float, ...], ...]:
    return tuple(tuple(float(v) for v in row) for row in np.asarray(m, dtype=float))


def _tuple_vector(v: np.ndarray) -> tuple[float, ...]:
    return tuple(float(x) for x in np.asarray(v, dtype=float).reshape(-1))


class KalmanFilter:
    """Kalman filter of Eq. 16-18 on the augmented (default) or plain model.

    Parameters
    ----------
    model : StateSpaceModel
        Plant model in deviation variables (n states, D = 0), the same as the MPC's.
    params : KalmanParameters
    u_op, y_op_bar : float
        Operating point (absolute command and pressure where the model's u = y = 0).

    Use per sample: ``est = kf.correct(y_m)``; the MPC uses ``est`` (``est.mpc_state``);
    ``kf.predict(u_applied)`` with the command actually applied. ``step(y_m, u_applied)``
    does both (Eq. 16 in one go) and ``make_step`` returns x(k+1|k).
    """

    def __init__(self, model: StateSpaceModel, params: KalmanParameters | None = None, *,
                 u_op: float = 0.0, y_op_bar: float = 0.0):
        params = params if params is not None else KalmanParameters()
        self.params = params
        self.u_op, self.y_op_bar = check_operating_point(u_op, y_op_bar)
        #: the plant model (the MPC's), and the model the filter runs on (``form``)
        self.model = check_model(model)
        self.n = model.order
        self.augmented = params.form == "augmented"
        self.filter_model = incremental_model(model) if self.augmented else model
        af, bf, cf = self.filter_model.A, self.filter_model.B, self.filter_model.C
        nf = af.shape[0]
        self.n_f = nf
        self.W = self._process_covariance(nf)
        self.V = params.measurement_noise_variance
        self._build_gains()
        self._A = _tuple_matrix(af)
        self._B = _tuple_vector(bf)
        self._C = _tuple_vector(cf)
        self._rows = range(nf)
        self.reset()

    # -------------------------------------------------------------- construction

    def _process_covariance(self, nf: int) -> np.ndarray:
        p = self.params
        if not p.process_noise_covariance:
            return p.process_noise_variance * np.eye(nf)
        values = p.process_noise_covariance
        if len(values) != nf * nf:
            raise ParameterError("process_noise_covariance",
                                 f"needs {nf}*{nf} = {nf * nf} values for the "
                                 f"{p.form} form, got {len(values)}")
        w = np.array(values, dtype=float).reshape(nf, nf)
        if not np.allclose(w, w.T, rtol=1e-9, atol=1e-15):
            raise ParameterError("process_noise_covariance", "must be symmetric")
        lowest = float(np.linalg.eigvalsh(w).min())
        if lowest < -1e-12 * max(1.0, float(np.abs(w).max())):
            raise ParameterError("process_noise_covariance",
                                 f"must be positive semidefinite (eigenvalue {lowest:.3g})")
        return w

    def _build_gains(self) -> None:
        p = self.params
        af, cf, nf = self.filter_model.A, self.filter_model.C, self.n_f
        self._m_seq: list[tuple[float, ...]] = []
        self._l_seq: list[tuple[float, ...]] = []
        self._p_seq: list[np.ndarray] = []
        if p.gain_mode == "fixed":
            gain = p.gain_vector()
            if len(gain) != nf:
                raise ParameterError(
                    "fixed_gain_preset" if p.fixed_gain_preset != "none" else "fixed_gain",
                    f"needs {nf} values for the {p.form} form of this model, got "
                    f"{len(gain)}")
            rho = observer_spectral_radius(af, cf, gain)
            if not rho < 1.0:
                raise ParameterError(
                    "fixed_gain", f"A - L C has spectral radius {rho:.4g} >= 1: the "
                    "observer error would not decay")
            l_inf = np.array(gain).reshape(nf, 1)
            if abs(np.linalg.det(af)) > 1e-12:
                m_inf = np.linalg.solve(af, l_inf)
            else:
                if p.state_for_mpc == "filtered":
                    raise ParameterError(
                        "state_for_mpc", "a fixed predictor gain with a singular A gives "
                        "no filtered estimate; use 'predicted'")
                m_inf = None
            self.covariance_steady = None
        else:
            try:
                p_inf = steady_state_covariance(af, cf, self.W, self.V)
            except (np.linalg.LinAlgError, ValueError) as exc:
                raise ValueError(
                    "no steady-state Kalman filter for this model and noise covariances "
                    f"(is (A, C) detectable and W large enough?): {exc}") from None
            self.covariance_steady = p_inf
            m_inf = p_inf @ cf.T / (self.V + (cf @ p_inf @ cf.T).item())
            l_inf = af @ m_inf
            if p.gain_mode == "riccati":
                self._riccati_sequence(p_inf)
            rho = observer_spectral_radius(af, cf, l_inf)
            if not rho < 1.0:
                raise ValueError(f"the steady-state observer is not stable "
                                 f"(spectral radius {rho:.4g})")
        self.gain_steady = l_inf.reshape(-1).copy()
        self.spectral_radius = rho
        self._l_inf = _tuple_vector(l_inf)
        self._m_inf = None if m_inf is None else _tuple_vector(m_inf)

    def _riccati_sequence(self, p_inf: np.ndarray) -> None:
        """Gains M(k), L(k) of Eq. 17 along Eq. 18 until P(k) settles."""
        p = self.params
        af, cf, w, v = self.filter_model.A, self.filter_model.C, self.W, self.V
        cov = p.initial_covariance * np.eye(self.n_f)
        for _ in range(p.riccati_max_steps):
            s = v + (cf @ cov @ cf.T).item()
            m = cov @ cf.T / s
            lk = af @ m
            self._m_seq.append(_tuple_vector(m))
            self._l_seq.append(_tuple_vector(lk))
            self._p_seq.append(cov)
            nxt = af @ cov @ af.T + w - lk @ cf @ cov @ af.T
            nxt = 0.5 * (nxt + nxt.T)
            change = float(np.abs(nxt - cov).max())
            cov = nxt
            if change <= p.riccati_tolerance * max(1.0, float(np.abs(cov).max())):
                break
        else:
            raise ValueError(f"the Riccati recursion did not settle in "
                             f"{p.riccati_max_steps} steps")
        self._p_last = cov

    # --------------------------------------------------------------------- state

    def reset(self, state: Any = None, *, y_measured: float | None = None,
              u_applied: float | None = None) -> None:
        """Restart at sample 0 with x(0|-1) = ``state`` (default 0, the paper's x(-1) = 0).

        ``y_measured`` (augmented form) sets the y-state to the measured pressure, so that
        a filter started away from its operating point does not begin with a large
        innovation. ``u_applied`` is the command in force before the first sample
        (default u_op).
        """
        nf = self.n_f
        if state is None:
            x = [0.0] * nf
        else:
            x = [float(v) for v in np.asarray(state, dtype=float).reshape(-1)]
            if len(x) != nf:
                raise ValueError(f"state must have {nf} entries, got {len(x)}")
        if y_measured is not None and self.augmented:
            x[nf - 1] = float(y_measured) - self.y_op_bar
        self._x = tuple(x)                      # x(k|k-1)
        self._xf: tuple | None = None           # x(k|k) after correct()
        self._e = 0.0
        self._k = 0
        self._u_prev = self.u_op if u_applied is None else float(u_applied)
        self._sel_prev: tuple | None = None     # plain form: previous selected estimate
        self._last: KalmanEstimate | None = None

    @property
    def covariance(self) -> np.ndarray | None:
        """P(k) of Eq. 18 (prior error covariance) at the current sample."""
        if self.params.gain_mode == "fixed":
            return None
        if self.params.gain_mode == "steady_state":
            return self.covariance_steady
        if self._k < len(self._p_seq):
            return self._p_seq[self._k]
        return self._p_last

    def gain(self) -> tuple[float, ...]:
        """The predictor gain L(k) of Eq. 17 at the current sample."""
        if self._k < len(self._l_seq):
            return self._l_seq[self._k]
        return self._l_inf

    # ---------------------------------------------------------------------- step

    def correct(self, y_measured: float) -> KalmanEstimate:
        """Measurement update with y_m(k) (absolute, bar): x(k|k) and the innovation.

        A non-finite measurement is skipped (x(k|k) = x(k|k-1), ``measurement_used``
        False); the time-varying gain sequence still advances.
        """
        x = self._x
        c = self._C
        yhat = 0.0
        for ci, xi in zip(c, x):
            yhat += ci * xi
        y = float(y_measured)
        used = math.isfinite(y)
        e = (y - self.y_op_bar) - yhat if used else 0.0
        k = self._k
        m = self._m_seq[k] if k < len(self._m_seq) else self._m_inf
        if m is not None:
            xf = tuple([xi + mi * e for xi, mi in zip(x, m)])
            yf = 0.0
            for ci, xi in zip(c, xf):
                yf += ci * xi
        else:
            xf = None
            yf = yhat
        self._xf = xf
        self._e = e
        sel = xf if self.params.state_for_mpc == "filtered" else x
        if self.augmented:
            mpc_state = np.array(sel)
        else:
            prev = self._sel_prev if self._sel_prev is not None else sel
            y_dev = (y - self.y_op_bar) if used else yf
            mpc_state = np.array([a - b for a, b in zip(sel, prev)] + [y_dev])
            self._sel_prev = sel
        y_op = self.y_op_bar
        est = KalmanEstimate(mpc_state=mpc_state, state_prior=x, state_filtered=xf,
                             output_prior_bar=yhat + y_op, output_filtered_bar=yf + y_op,
                             innovation_bar=e if used else math.nan, measurement_used=used)
        self._last = est
        return est

    def predict(self, u_applied: float) -> tuple[float, ...]:
        """Time update with the command applied at k (absolute): x(k+1|k) of Eq. 16."""
        u = float(u_applied)
        if not math.isfinite(u):
            raise ValueError(f"applied command must be finite, got {u!r}")
        if self.augmented:
            v = u - self._u_prev
        else:
            v = u - self.u_op
        self._u_prev = u
        x = self._x
        k = self._k
        gain = self._l_seq[k] if k < len(self._l_seq) else self._l_inf
        e = self._e
        nxt = []
        for row, bi, li in zip(self._A, self._B, gain):
            acc = bi * v + li * e
            for aij, xj in zip(row, x):
                acc += aij * xj
            nxt.append(acc)
        self._x = tuple(nxt)
        self._xf = None
        self._e = 0.0
        self._k = k + 1
        return self._x

    def step(self, y_measured: float, u_applied: float) -> KalmanEstimate:
        """Eq. 16 in one go with y_m(k) and the command u(k) applied at k."""
        est = self.correct(y_measured)
        nxt = self.predict(u_applied)
        yn = 0.0
        for ci, xi in zip(self._C, nxt):
            yn += ci * xi
        return KalmanEstimate(
            mpc_state=est.mpc_state, state_prior=est.state_prior,
            state_filtered=est.state_filtered, output_prior_bar=est.output_prior_bar,
            output_filtered_bar=est.output_filtered_bar, innovation_bar=est.innovation_bar,
            measurement_used=est.measurement_used, state_next=nxt,
            output_next_bar=yn + self.y_op_bar)

    def make_step(self, y_measured: float, u_applied: float) -> np.ndarray:
        """do-mpc style: x(k+1|k) (filter coordinates) after y_m(k) and u(k)."""
        self.step(y_measured, u_applied)
        return np.array(self._x)

    @property
    def state_prior(self) -> tuple[float, ...]:
        """x(k|k-1): the estimate before this sample's measurement."""
        return self._x

    @property
    def last_estimate(self) -> KalmanEstimate | None:
        return self._last
