"""Model predictive control in incremental form (paper section 4.1, Eq. 6-15), ROS-free.

The plant model is a SISO discrete state-space model
(:class:`~airbrake_ros.core.models.statespace.StateSpaceModel`, D = 0) in deviation
variables around an operating point :math:`(u_{op}, y_{op})`,

.. math::

    x(k+1) = A x(k) + B \\tilde u(k), \\qquad \\tilde y(k) = C x(k),

with :math:`\\tilde u = u - u_{op}` (u the dimensionless valve command in [-1, 1]) and
:math:`\\tilde y = y - y_{op}` (y the chamber pressure in bar, in the convention of the
reference and the measurement: bar gauge in this project), sample time 0.01 s.

Incremental model (Eq. 6) and the augmentation used here
---------------------------------------------------------
Eq. 6 differences the model, :math:`\\Delta x(k+1) = A \\Delta x(k) + B \\Delta u(k)`,
:math:`\\Delta y(k) = C \\Delta x(k)`. For the prediction of Eq. 12 to give the pressure
itself (not its increment) the output is appended to the state:

.. math::

    x_a(k) = \\begin{bmatrix} \\Delta x(k) \\\\ \\tilde y(k) \\end{bmatrix},\\quad
    A_a = \\begin{bmatrix} A & 0 \\\\ C A & 1 \\end{bmatrix},\\quad
    B_a = \\begin{bmatrix} B \\\\ C B \\end{bmatrix},\\quad
    C_a = \\begin{bmatrix} 0 & 1 \\end{bmatrix},

so that :math:`x_a(k+1) = A_a x_a(k) + B_a \\Delta u(k)` and
:math:`\\tilde y(k) = C_a x_a(k)` (because
:math:`\\tilde y(k+1) = \\tilde y(k) + C \\Delta x(k+1)`). The decision variables are the
moves :math:`\\Delta u`; the integrator in the y-state is what gives the controller its
integral action. With (A, B, C) of Eq. 13-14 read as :math:`(A_a, B_a, C_a)`:

.. math::

    Y = F x_a(k) + H \\Delta U \\quad (12), \\qquad
    F = \\begin{bmatrix} C_a A_a \\\\ \\vdots \\\\ C_a A_a^P \\end{bmatrix} \\quad (13),
    \\qquad H_{ij} = C_a A_a^{i-j} B_a \\ (j \\le i),\\ 0 \\text{ otherwise} \\quad (14)

(P x M, lower-triangular block Toeplitz; moves after the control horizon are zero).

Cost and solution
-----------------
Eq. 8: :math:`J = \\|Y - R\\|^2 + \\Delta U^T R_1 \\Delta U` with R the reference over the
prediction horizon (Eq. 9, in deviation from :math:`y_{op}`) and :math:`R_1 = r_1 I` by
default (a full symmetric positive definite matrix is accepted). Unconstrained optimum,
Eq. 15: :math:`\\Delta U = (H^T H + R_1)^{-1} H^T (R - F x_a)`. The gain
:math:`K = (H^T H + R_1)^{-1} H^T` is computed once, so a step is two matrix-vector
products; only the first move is applied (receding horizon), clamped to the command range
and the move limit.

The ``osqp`` solver minimises the same cost subject to

* :math:`|\\Delta u(k+j)| \\le \\Delta u_{max}`,
* :math:`u_{min} \\le u(k-1) + \\sum_{i \\le j} \\Delta u(k+i) \\le u_{max}` for every move
  of the control horizon,
* :math:`y(k+i) \\le p_{max} + s` for every predicted sample, with one slack
  :math:`s \\ge 0` penalised by :math:`\\rho_1 s + \\rho_2 s^2` (soft, so the QP is always
  feasible).

Absolute command
----------------
:math:`u(k) = u(k-1) + \\Delta u(k)`, where u(k-1) is the command actually applied at the
previous sample (``set_applied_input`` tells the controller when someone else decided it,
e.g. the gain-scheduled blend); the bounds ``u_min``/``u_max`` are on the absolute
command, i.e. :math:`u_{min} - u_{op} \\le \\tilde u \\le u_{max} - u_{op}`.

Failures (non-finite input, a solver that does not converge, a non-finite solution) give
the safe command of ``fallback_mode`` and say so in the result's status. The full
derivation is in ``doc/mpc.md``.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass
from typing import Any

import numpy as np

from airbrake_ros.core.models.statespace import StateSpaceModel
from airbrake_ros.core.parameters import ParameterError, ParameterSet, param

__all__ = [
    "MpcParameters", "MpcResult", "MpcController", "check_model", "incremental_model",
    "prediction_matrices", "move_weight_matrix", "STATUS_OK", "STATUS_SATURATED",
    "STATUS_FALLBACK", "STATUS_ERROR",
]

STATUS_OK = "ok"
STATUS_SATURATED = "saturated"  # a command or move bound is active in the applied move
STATUS_FALLBACK = "fallback"    # the solver failed: the safe command was applied
STATUS_ERROR = "error"          # the inputs were unusable: the safe command was applied

_SAT_TOL = 1e-9


# ----------------------------------------------------------------------------- parameters

@dataclass(frozen=True)
class MpcParameters(ParameterSet):
    """Horizons, weights, limits and solver of one MPC (paper Eq. 8, Table 2)."""

    prediction_horizon: int = param(68, "prediction horizon P of Eq. 8-14 (samples)",
                                    low=1, high=2000)
    control_horizon: int = param(14, "control horizon M of Eq. 8-14 (samples), <= P",
                                 low=1, high=500)
    move_weight: float = param(1.0, "r1 of R1 = r1 I in Eq. 8 (bar^2 per unit move^2)",
                               low=0.0, low_open=True)
    move_weight_matrix: list = param(
        [], "full R1 of Eq. 8, M x M row-major, symmetric positive definite; "
        "empty = move_weight * I")
    u_min: float = param(-1.0, "lower bound of the absolute valve command", low=-1.0,
                         high=1.0)
    u_max: float = param(1.0, "upper bound of the absolute valve command", low=-1.0,
                         high=1.0)
    du_max: float = param(2.0, "bound on |u(k) - u(k-1)| per sample; 2 = no bound",
                          low=0.0, low_open=True, high=2.0)
    pressure_max_bar: float = param(
        10.0, "soft upper bound on the predicted chamber pressure, bar in the convention "
        "of reference and measurement (gauge), not a deviation; osqp solver only",
        low=-1.0, high=100.0)
    soft_constraint_linear_weight: float = param(
        1000.0, "linear penalty on the pressure-bound slack (per bar)", low=0.0)
    soft_constraint_quadratic_weight: float = param(
        1.0e4, "quadratic penalty on the pressure-bound slack (per bar^2)", low=0.0)
    solver: str = param("closed_form", "Eq. 15 in closed form, or the constrained QP: "
                        "osqp (ADMM, sparse) or active_set (dense dual active set, exact)",
                        choices=("closed_form", "osqp", "active_set"))
    osqp_eps_abs: float = param(1e-4, "OSQP absolute tolerance (polishing then makes "
                                "the solution exact on its active set)", low=0.0,
                                low_open=True, high=1.0)
    osqp_eps_rel: float = param(1e-4, "OSQP relative tolerance", low=0.0, high=1.0)
    osqp_max_iter: int = param(4000, "OSQP iteration limit per step", low=1,
                               high=1000000)
    osqp_polish: bool = param(True, "OSQP solution polishing (exact active-set solve)")
    fallback_mode: str = param(
        "fixed_command", "safe command on failure: fixed_command (u = fallback_command), "
        "hold_previous (delta u = 0), closed_form (Eq. 15, clamped; fixed_command if the "
        "inputs are not finite)", choices=("fixed_command", "hold_previous", "closed_form"))
    fallback_command: float = param(
        0.0, "absolute valve command of the fixed_command fallback; 0 = both solenoids "
        "closed", low=-1.0, high=1.0)

    def validate(self) -> None:
        if self.control_horizon > self.prediction_horizon:
            raise ParameterError(
                "control_horizon", f"M={self.control_horizon} must not exceed the "
                f"prediction horizon P={self.prediction_horizon}")
        if self.u_min >= self.u_max:
            raise ParameterError("u_min", f"must be below u_max={self.u_max}")
        if not (self.u_min <= self.fallback_command <= self.u_max):
            raise ParameterError("fallback_command",
                                 f"must lie in [u_min, u_max] = [{self.u_min}, {self.u_max}]")
        if (self.soft_constraint_linear_weight == 0.0
                and self.soft_constraint_quadratic_weight == 0.0):
            raise ParameterError("soft_constraint_quadratic_weight",
                                 "the slack needs a positive linear or quadratic penalty")
        move_weight_matrix(self)


def move_weight_matrix(params: MpcParameters) -> np.ndarray:
    """R1 of Eq. 8 (M x M); raises ParameterError if it is not symmetric positive definite."""
    m = params.control_horizon
    if not params.move_weight_matrix:
        return params.move_weight * np.eye(m)
    values = params.move_weight_matrix
    if len(values) != m * m:
        raise ParameterError("move_weight_matrix",
                             f"needs M*M = {m * m} values (row-major), got {len(values)}")
    r1 = np.array(values, dtype=float).reshape(m, m)
    if not np.allclose(r1, r1.T, rtol=1e-9, atol=1e-12):
        raise ParameterError("move_weight_matrix", "must be symmetric")
    try:
        np.linalg.cholesky(r1)
    except np.linalg.LinAlgError:
        raise ParameterError("move_weight_matrix", "must be positive definite") from None
    return r1


# ---------------------------------------------------------------------------- the model

def check_model(model: StateSpaceModel) -> StateSpaceModel:
    """``model`` if it can be the plant model of the MPC and the Kalman filter.

    That is a :class:`~airbrake_ros.core.models.statespace.StateSpaceModel` with one
    output and no direct feed-through, :math:`y = C x` as in Eq. 5 (the prediction of
    Eq. 12-14 has no D term). Raises TypeError or ValueError naming the matrix.
    """
    if not isinstance(model, StateSpaceModel):
        raise TypeError(f"the plant model must be a StateSpaceModel, got "
                        f"{type(model).__name__}")
    if model.outputs != 1:
        raise ValueError(f"model matrix C must be (1, {model.order}) for a single output, "
                         f"got shape {model.C.shape}")
    if not model.is_strictly_proper:
        raise ValueError(f"model matrix D must be 0 (y = C x, Eq. 5), got {model.D[0, 0]!r}")
    return model


def check_operating_point(u_op: float, y_op_bar: float) -> tuple[float, float]:
    """(u_op, y_op_bar) as floats; ValueError unless both are finite."""
    if not (math.isfinite(u_op) and math.isfinite(y_op_bar)):
        raise ValueError("operating point must be finite")
    return float(u_op), float(y_op_bar)


def incremental_model(model: StateSpaceModel) -> StateSpaceModel:
    """The augmented incremental model of Eq. 6 with state ``[delta x; y]`` (module doc).

    .. math::

        A_a = \\begin{bmatrix} A & 0 \\\\ C A & 1 \\end{bmatrix},\\quad
        B_a = \\begin{bmatrix} B \\\\ C B \\end{bmatrix},\\quad
        C_a = \\begin{bmatrix} 0 & 1 \\end{bmatrix}

    (n+1 states); its input is the move delta u and its output the (deviation) output y.
    """
    check_model(model)
    A, B, C = model.A, model.B, model.C
    n = model.order
    aa = np.zeros((n + 1, n + 1))
    aa[:n, :n] = A
    aa[n, :n] = (C @ A).ravel()
    aa[n, n] = 1.0
    ba = np.vstack([B, C @ B])
    ca = np.zeros((1, n + 1))
    ca[0, n] = 1.0
    return StateSpaceModel(aa, ba, ca, sample_time_s=model.sample_time_s)


def prediction_matrices(model: StateSpaceModel, prediction_horizon: int,
                        control_horizon: int) -> tuple[np.ndarray, np.ndarray]:
    """F (P x n) and H (P x M) of Eq. 13-14 for ``model`` as given.

    Pass the augmented model of :func:`incremental_model` to get the matrices of Eq. 12
    (``Y = F x_a + H delta U``). Row i (0-based) of F is C A^(i+1); H[i, j] = C A^(i-j) B
    for j <= i and 0 above the diagonal.
    """
    check_model(model)
    A, B, C = model.A, model.B, model.C
    p, m = int(prediction_horizon), int(control_horizon)
    if not 1 <= m <= p:
        raise ValueError(f"need 1 <= M <= P, got M={m}, P={p}")
    n = model.order
    f = np.empty((p, n))
    markov = np.empty(p)  # C A^i B, i = 0..P-1
    row = C.copy()        # C A^i
    for i in range(p):
        markov[i] = (row @ B).item()
        row = row @ A
        f[i] = row.ravel()
    h = np.zeros((p, m))
    for j in range(m):
        h[j:, j] = markov[:p - j]
    return f, h


# ------------------------------------------------------------------------------ results

@dataclass(frozen=True, slots=True)
class MpcResult:
    """One MPC step.

    ``u`` is the absolute command to apply (clamped), ``delta_u`` = u - u(k-1) as applied.
    ``delta_u_sequence`` and ``predicted_output_bar`` (absolute pressure, bar, samples
    k+1..k+P) are the optimiser's plan (before clamping; empty for a failed step).
    ``iterations`` is -1 for the closed form, ``slack_bar`` the pressure-bound violation
    the QP accepted (0 for the closed form).
    """

    u: float
    delta_u: float
    u_unclamped: float
    delta_u_sequence: np.ndarray
    predicted_output_bar: np.ndarray
    status: str
    message: str
    iterations: int
    compute_time_s: float
    slack_bar: float = 0.0

    @property
    def ok(self) -> bool:
        """The optimiser's move was applied (possibly clamped)."""
        return self.status in (STATUS_OK, STATUS_SATURATED)


_EMPTY = np.empty(0)
_EMPTY.flags.writeable = False


# --------------------------------------------------------------------------- controller

class MpcController:
    """Incremental MPC of Eq. 6-15 for one operating point.

    Parameters
    ----------
    model : StateSpaceModel
        Plant model in deviation variables (n states, single input and output, D = 0).
    params : MpcParameters
        Horizons, weights, limits, solver.
    u_op : float
        Absolute valve command at the operating point (the model's u = 0).
    y_op_bar : float
        Pressure at the operating point (the model's y = 0), bar, same convention as the
        reference and the measurement.
    u_initial : float, optional
        Command assumed applied before the first step (default ``u_op``: the paper's
        u(-1) = 0 in deviation).

    ``step(state, reference)`` takes the augmented state ``[delta x; y - y_op]`` (an array
    of n+1 values) or an estimate with a ``mpc_state`` attribute (``KalmanEstimate``), and
    the absolute reference in bar: a number (constant over the horizon, Eq. 9) or a
    sequence r(k+1), ..., r(k+P) (a shorter one is extended with its last value).
    """

    def __init__(self, model: StateSpaceModel, params: MpcParameters | None = None, *,
                 u_op: float = 0.0, y_op_bar: float = 0.0,
                 u_initial: float | None = None):
        params = params if params is not None else MpcParameters()
        self.params = params
        self.u_op, self.y_op_bar = check_operating_point(u_op, y_op_bar)
        #: the plant model, and the augmented incremental model of Eq. 6 the MPC predicts with
        self.model = check_model(model)
        self.augmented_model = incremental_model(self.model)
        self.n_aug = self.augmented_model.order
        p, m = params.prediction_horizon, params.control_horizon
        self.P, self.M = p, m
        self.F, self.H = prediction_matrices(self.augmented_model, p, m)
        self.R1 = move_weight_matrix(params)
        hessian = self.H.T @ self.H + self.R1
        #: K of Eq. 15: delta U = K (R - F x_a)
        self.gain = np.linalg.solve(hessian, self.H.T)
        self._kf = self.gain @ self.F            # K F
        self._ksum = self.gain.sum(axis=1)       # K 1 (constant reference)
        # absolute command range and move bound (u_prev is absolute too)
        self._du_max = params.du_max
        self._u_lo = params.u_min
        self._u_hi = params.u_max
        self._osqp = None
        self._dense = None
        if params.solver == "osqp":
            self._setup_osqp(hessian)
        elif params.solver == "active_set":
            self._setup_active_set(hessian)
        self.reset(u_initial)

    # ----------------------------------------------------------------------- state

    def reset(self, u_applied: float | None = None) -> None:
        """Forget the past; the previous command becomes ``u_applied`` (default u_op)."""
        u = self.u_op if u_applied is None else float(u_applied)
        if not math.isfinite(u):
            raise ValueError(f"applied command must be finite, got {u!r}")
        self.u_prev = u
        if self._osqp is not None:
            self._z_prev[:] = 0.0
            self._osqp.warm_start(x=self._z_prev, y=np.zeros(self._n_rows))

    def set_applied_input(self, u_applied: float) -> None:
        """Tell the controller the command actually applied at this sample.

        Its next move is taken from there (no wind-up when a supervisor, the PWM stage or
        a gain-scheduled blend applied something else than this controller's command).
        """
        u = float(u_applied)
        if not math.isfinite(u):
            raise ValueError(f"applied command must be finite, got {u!r}")
        self.u_prev = u

    # ---------------------------------------------------------------------- inputs

    def _state(self, state: Any) -> np.ndarray:
        x = getattr(state, "mpc_state", state)
        x = np.asarray(x, dtype=float)
        if x.shape != (self.n_aug,):
            x = x.reshape(-1)
            if x.shape != (self.n_aug,):
                raise ValueError(
                    f"MPC state must have {self.n_aug} entries ([delta x; y]), got {x.size}")
        return x

    def _reference(self, reference: Any) -> float | np.ndarray:
        """Reference in deviation: a float (constant) or an array of length P."""
        if isinstance(reference, (float, int)):
            return float(reference) - self.y_op_bar
        r = np.asarray(reference, dtype=float).reshape(-1)
        if r.size == 1:
            return float(r[0]) - self.y_op_bar
        if r.size == 0:
            raise ValueError("empty reference")
        if r.size >= self.P:
            return r[:self.P] - self.y_op_bar
        out = np.empty(self.P)
        out[:r.size] = r
        out[r.size:] = r[-1]
        return out - self.y_op_bar

    # ------------------------------------------------------------------------ step

    def step(self, state: Any, reference: Any) -> MpcResult:
        """One sample: the move of Eq. 15 (or the QP), first element applied."""
        t0 = time.perf_counter()
        try:
            x = self._state(state)
            r = self._reference(reference)
        except (TypeError, ValueError) as exc:
            return self._safe(t0, STATUS_ERROR, f"unusable input ({exc}); safe command",
                              allow_closed_form=False)
        finite_r = math.isfinite(r) if isinstance(r, float) else bool(np.isfinite(r).all())
        if not (finite_r and np.isfinite(x).all()):
            return self._safe(t0, STATUS_ERROR,
                              "non-finite state or reference; safe command",
                              allow_closed_form=False)
        if self._dense is not None:
            return self._solve_active_set(t0, x, r)
        if self._osqp is None:
            du_seq = self._closed_form(x, r)
            return self._apply(t0, x, du_seq, -1, "", 0.0)
        return self._solve_qp(t0, x, r)

    def make_step(self, state: Any, reference: Any) -> float:
        """do-mpc style: the absolute command for this sample."""
        return self.step(state, reference).u

    def safe_step(self, status: str = STATUS_FALLBACK,
                  message: str = "safe command requested") -> MpcResult:
        """The fallback command of ``fallback_mode`` without optimising (e.g. no sensor).

        ``closed_form`` mode has no state to work from here and gives the fixed command.
        """
        return self._safe(time.perf_counter(), status, message, allow_closed_form=False)

    def _closed_form(self, x: np.ndarray, r: float | np.ndarray) -> np.ndarray:
        if isinstance(r, float):
            return self._ksum * r - self._kf @ x
        return self.gain @ r - self._kf @ x

    def _apply(self, t0: float, x: np.ndarray, du_seq: np.ndarray, iterations: int,
               message: str, slack: float, status: str | None = None) -> MpcResult:
        u_prev = self.u_prev
        du = float(du_seq[0])
        u_raw = u_prev + du
        u = u_raw
        if u > self._u_hi:
            u = self._u_hi
        elif u < self._u_lo:
            u = self._u_lo
        dmax = self._du_max
        d = u - u_prev
        if d > dmax:
            d = dmax
        elif d < -dmax:
            d = -dmax
        u = u_prev + d
        if status is None:
            saturated = (abs(u - u_raw) > _SAT_TOL or u >= self._u_hi - _SAT_TOL
                         or u <= self._u_lo + _SAT_TOL or abs(d) >= dmax - _SAT_TOL)
            status = STATUS_SATURATED if saturated else STATUS_OK
        y_pred = self.F @ x
        y_pred += self.H @ du_seq
        y_pred += self.y_op_bar
        self.u_prev = u
        return MpcResult(u=u, delta_u=d, u_unclamped=u_raw, delta_u_sequence=du_seq,
                         predicted_output_bar=y_pred, status=status, message=message,
                         iterations=iterations, compute_time_s=time.perf_counter() - t0,
                         slack_bar=slack)

    def _safe(self, t0: float, status: str, message: str, *, x: np.ndarray | None = None,
              r: float | np.ndarray | None = None, iterations: int = -1,
              allow_closed_form: bool = True) -> MpcResult:
        """The fallback command of ``fallback_mode``; the status says what happened."""
        mode = self.params.fallback_mode
        if mode == "closed_form" and not (allow_closed_form and x is not None):
            mode = "fixed_command"
        if mode == "closed_form":
            du_seq = self._closed_form(x, r)
            if np.isfinite(du_seq).all():
                return self._apply(t0, x, du_seq, iterations,
                                   message + " (Eq. 15 clamped)", 0.0, status=status)
            mode = "fixed_command"
        if mode == "hold_previous":
            u = self.u_prev
            message += " (previous command held)"
        else:
            u = self.params.fallback_command
            message += f" (u = {u:g})"
        d = u - self.u_prev
        self.u_prev = u
        return MpcResult(u=u, delta_u=d, u_unclamped=u, delta_u_sequence=_EMPTY,
                         predicted_output_bar=_EMPTY, status=status, message=message,
                         iterations=iterations, compute_time_s=time.perf_counter() - t0)

    # ------------------------------------------------------------ QP, both solvers
    def _setup_qp_terms(self) -> None:
        """What both QP forms precompute: the gradient's factors and the bound reach."""
        # gradient 2 H' (F x - R): precompute 2 H' F and 2 H'
        self._q_x = 2.0 * self.H.T @ self.F
        self._q_r = 2.0 * self.H.T
        self._q_r_sum = self._q_r.sum(axis=1)
        # cumulative-move bounds relaxed to what the move bound can reach
        self._reach = self.params.du_max * np.arange(1, self.M + 1, dtype=float)
        self._y_max_dev = self.params.pressure_max_bar - self.y_op_bar

    def _gradient(self, x: np.ndarray, r: float | np.ndarray) -> np.ndarray:
        """Linear term of the QP in delta U: 2 H' (F x - R)."""
        if isinstance(r, float):
            return self._q_x @ x - self._q_r_sum * r
        return self._q_x @ x - self._q_r @ r

    def _command_bounds(self, lower: np.ndarray, upper: np.ndarray) -> None:
        """u_min <= u_prev + cumsum(delta U) <= u_max, written into ``lower``/``upper``.

        If u_prev lies outside the range (someone else applied it), each bound is relaxed
        to what the move bound can reach, so the QP stays feasible and moves back into
        range as fast as allowed.
        """
        u_prev = self.u_prev
        np.minimum(self._u_lo - u_prev, self._reach, out=lower)
        np.maximum(self._u_hi - u_prev, -self._reach, out=upper)

    # ------------------------------------------------------------------------ OSQP

    def _setup_osqp(self, hessian: np.ndarray) -> None:
        """QP in z = [delta U (M); s]: 1/2 z' Pq z + q' z, l <= Aq z <= u.

        Rows: M move bounds, M cumulative command bounds, P pressure rows
        (H delta U - s <= p_max - y_op - F x), one slack row (s >= 0). The sparsity is
        fixed; each step only updates q, l and u.
        """
        import osqp
        from scipy import sparse

        p, m = self.P, self.M
        prm = self.params
        pq = np.zeros((m + 1, m + 1))
        pq[:m, :m] = 2.0 * hessian
        pq[m, m] = 2.0 * prm.soft_constraint_quadratic_weight
        self._qp_P = sparse.triu(sparse.csc_matrix(pq), format="csc")
        rows = [
            sparse.hstack([sparse.eye(m), sparse.csc_matrix((m, 1))]),
            sparse.hstack([sparse.csc_matrix(np.tril(np.ones((m, m)))),
                           sparse.csc_matrix((m, 1))]),
            sparse.hstack([sparse.csc_matrix(self.H), -np.ones((p, 1))]),
            sparse.hstack([sparse.csc_matrix((1, m)), sparse.eye(1)]),
        ]
        self._qp_A = sparse.vstack(rows, format="csc")
        self._n_rows = 2 * m + p + 1
        self._q = np.zeros(m + 1)
        self._q[m] = prm.soft_constraint_linear_weight
        self._l = np.zeros(self._n_rows)
        self._u = np.zeros(self._n_rows)
        self._l[:m] = -prm.du_max
        self._u[:m] = prm.du_max
        self._l[2 * m:2 * m + p] = -np.inf
        self._l[-1] = 0.0
        self._u[-1] = np.inf
        self._setup_qp_terms()
        self._z_prev = np.zeros(m + 1)
        self._osqp = osqp.OSQP()
        self._osqp.setup(self._qp_P, self._q, self._qp_A, self._l, self._u,
                         eps_abs=prm.osqp_eps_abs, eps_rel=prm.osqp_eps_rel,
                         max_iter=prm.osqp_max_iter, polishing=prm.osqp_polish,
                         warm_starting=True, verbose=False)
        self._solved = (osqp.SolverStatus.OSQP_SOLVED,
                        osqp.SolverStatus.OSQP_SOLVED_INACCURATE)
        self._inaccurate = osqp.SolverStatus.OSQP_SOLVED_INACCURATE

    def _solve_qp(self, t0: float, x: np.ndarray, r: float | np.ndarray) -> MpcResult:
        m, p = self.M, self.P
        q = self._q
        q[:m] = self._gradient(x, r)
        lo = self._l
        hi = self._u
        self._command_bounds(lo[m:2 * m], hi[m:2 * m])
        np.subtract(self._y_max_dev, self.F @ x, out=hi[2 * m:2 * m + p])
        self._osqp.update(q=q, l=lo, u=hi)
        # warm start from the previous plan shifted by one sample (last move 0)
        zp = self._z_prev
        zp[:m - 1] = zp[1:m]
        zp[m - 1] = 0.0
        self._osqp.warm_start(x=zp)
        try:
            res = self._osqp.solve(raise_error=False)
        except Exception as exc:  # noqa: BLE001 - any solver error means: fall back
            return self._safe(t0, STATUS_FALLBACK, f"OSQP raised {exc!r}", x=x, r=r)
        info = res.info
        status_val = info.status_val
        iterations = int(info.iter)
        if status_val not in self._solved:
            return self._safe(t0, STATUS_FALLBACK,
                              f"OSQP did not solve: {info.status} after {iterations} "
                              "iterations", x=x, r=r, iterations=iterations)
        z = np.array(res.x, dtype=float)
        if not np.isfinite(z).all():
            return self._safe(t0, STATUS_FALLBACK, "OSQP returned a non-finite solution",
                              x=x, r=r, iterations=iterations)
        self._z_prev[:] = z
        slack = max(float(z[m]), 0.0)
        message = "solved inaccurate" if status_val == self._inaccurate else ""
        if slack > 1e-6:
            message = (message + "; " if message else "") + \
                f"pressure bound exceeded by {slack:.4g} bar in the prediction"
        return self._apply(t0, x, z[:m], iterations, message, slack)

    # ------------------------------------------------------------------ active set
    def _setup_active_set(self, hessian: np.ndarray) -> None:
        """The QP of :meth:`_setup_osqp`, dense, for the Goldfarb-Idnani dual active-set
        method (``quadprog``): exact on its active set in a few iterations, where ADMM
        needs hundreds on this ill-conditioned Hessian. Constraints as C^T z >= b:
        command bounds (two rows each), move bounds (only if du_max < 2, the full range),
        pressure rows, s >= 0.
        """
        import quadprog  # noqa: F401 - fail at construction, not at the first step

        p, m = self.P, self.M
        prm = self.params
        g = np.zeros((m + 1, m + 1))
        g[:m, :m] = 2.0 * hessian
        # a strictly convex QP is required: a purely linear slack penalty gets a tiny
        # quadratic term (1e-8 per bar^2, far below any weight that matters)
        g[m, m] = max(2.0 * prm.soft_constraint_quadratic_weight, 1e-8)
        lower = np.tril(np.ones((m, m)))
        rows = [np.hstack([lower, np.zeros((m, 1))]),          # cum >= u_min - u_prev
                np.hstack([-lower, np.zeros((m, 1))])]         # -cum >= u_prev - u_max
        self._dense_move = prm.du_max < 2.0
        if self._dense_move:
            rows += [np.hstack([np.eye(m), np.zeros((m, 1))]),
                     np.hstack([-np.eye(m), np.zeros((m, 1))])]
        rows += [np.hstack([-self.H, np.ones((p, 1))]),        # s - H dU >= F x - y_max
                 np.hstack([np.zeros((1, m)), np.ones((1, 1))])]
        self._dense_C = np.ascontiguousarray(np.vstack(rows).T)
        self._dense_G = g
        self._dense_b = np.zeros(self._dense_C.shape[1])
        self._dense_a = np.zeros(m + 1)
        self._dense_a[m] = -prm.soft_constraint_linear_weight
        self._setup_qp_terms()
        self._dense = True

    def _solve_active_set(self, t0: float, x: np.ndarray, r: float | np.ndarray
                          ) -> MpcResult:
        import quadprog

        m, p = self.M, self.P
        a = self._dense_a
        a[:m] = -self._gradient(x, r)          # quadprog maximises a' z - 1/2 z' G z
        b = self._dense_b
        self._command_bounds(b[:m], b[m:2 * m])
        np.negative(b[m:2 * m], out=b[m:2 * m])  # -cum >= -(upper bound)
        k = 2 * m
        if self._dense_move:
            b[k:k + 2 * m] = -self._du_max
            k += 2 * m
        b[k:k + p] = self.F @ x - self._y_max_dev
        b[k + p] = 0.0
        try:
            z, _f, _xu, iterations, _lagr, _active = quadprog.solve_qp(
                self._dense_G, a, self._dense_C, b, 0)
        except ValueError as exc:
            return self._safe(t0, STATUS_FALLBACK, f"active-set QP failed: {exc}", x=x,
                              r=r)
        if not np.isfinite(z).all():
            return self._safe(t0, STATUS_FALLBACK, "active-set QP returned a non-finite "
                              "solution", x=x, r=r)
        slack = max(float(z[m]), 0.0)
        message = (f"pressure bound exceeded by {slack:.4g} bar in the prediction"
                   if slack > 1e-6 else "")
        return self._apply(t0, x, np.array(z[:m]), int(iterations[0]), message, slack)
