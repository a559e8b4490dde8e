"""Gain-scheduled MPC by convex interpolation between design points (paper section 4.3).

One controller, an :class:`~airbrake_ros.core.control.mpc.MpcController` with its
:class:`~airbrake_ros.core.control.kalman.KalmanFilter`, is designed at each design point
(2, 3 and 4 bar in the paper), each on its own model in deviation variables around its
operating point. With the scheduling variable :math:`\\rho` (the reference pressure by
default, the estimated pressure as an option) and neighbouring design points
:math:`p_i \\le \\rho \\le p_{i+1}`, the applied command is the convex combination

.. math::

    u(k) = w_i u_i(k) + w_{i+1} u_{i+1}(k), \\qquad
    w_i = \\frac{p_{i+1} - \\rho}{p_{i+1} - p_i}, \\quad w_{i+1} = 1 - w_i

(the paper's rule: "the difference between the reference pressure and 3 bar multiplied by
the parameters for the 2 bar controller", so 2.6 bar gives 40 % of the 2 bar and 60 % of
the 3 bar controller; the paper's worked example states the reverse, which would jump at
every design point, and is taken as a slip); at a design point and outside the range the
weights are one-hot, the end controllers being used outside.

Bumpless switching
------------------
* every estimator runs at every sample, each with its own model, so a controller that
  becomes active has a converged estimate;
* every controller (estimator and MPC) is told the command actually applied, the blended
  one: the incremental MPCs all move from the same u(k-1), so none winds up, and the
  weights vary continuously with :math:`\\rho`, so a reference crossing a design point does
  not make the command jump;
* controllers with weight 0 skip their optimisation (only their estimator runs).

``blending="hard"`` (one-hot on the nearest design point) and ``bumpless=False``
(inactive controllers frozen: no estimation, not told the applied command) are there for
comparison. Because the MPCs are incremental and start every move from the applied
u(k-1), hard switching of bumpless controllers already gives only a small step in the
command; the jump of textbook hard switching comes from the stale states of frozen
controllers (``test/core/test_scheduling.py`` measures both).
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass
from typing import Any, Callable, Sequence

import numpy as np

from airbrake_ros.core.control.kalman import KalmanEstimate, KalmanFilter, KalmanParameters
from airbrake_ros.core.control.mpc import (
    STATUS_ERROR,
    STATUS_FALLBACK,
    STATUS_OK,
    STATUS_SATURATED,
    MpcController,
    MpcParameters,
    MpcResult,
)
from airbrake_ros.core.models.lpv import bracket
from airbrake_ros.core.models.statespace import StateSpaceModel
from airbrake_ros.core.parameters import ParameterSet, param
from airbrake_ros.core.pwm import DEFAULT_DEADBAND, realised_command

__all__ = [
    "interpolation_weights", "nearest_weights", "SchedulingParameters", "ControllerDesign",
    "GainScheduledResult", "GainScheduledMpc", "EstimatorBank", "ControllerBank",
    "STATUS_INACTIVE",
]

STATUS_INACTIVE = "inactive"  # weight 0 at this sample: estimator only


def _check_points(points: Sequence[float]) -> list[float]:
    pts = [float(p) for p in points]
    if not pts:
        raise ValueError("need at least one design point")
    if not all(math.isfinite(p) for p in pts):
        raise ValueError(f"design points must be finite, got {pts}")
    if any(b <= a for a, b in zip(pts, pts[1:])):
        raise ValueError(f"design points must be strictly increasing, got {pts}")
    return pts


def interpolation_weights(points: Sequence[float], p: float) -> tuple[float, ...]:
    """Convex weights of section 4.3 for scheduling value ``p``.

    Non-negative, summing to 1, at most two non-zero (the neighbours of ``p``), linear in
    ``p`` between two points and one-hot outside ``[points[0], points[-1]]`` (the end
    controller); continuous in ``p``. ``points`` must be strictly increasing.
    """
    pts = _check_points(points)
    p = float(p)
    if not math.isfinite(p):
        raise ValueError(f"scheduling value must be finite, got {p!r}")
    i, j, w_j = bracket(pts, p)
    w = [0.0] * len(pts)
    w[i] = 1.0 - w_j
    w[j] += w_j
    return tuple(w)


def nearest_weights(points: Sequence[float], p: float) -> tuple[float, ...]:
    """Hard switching: one-hot on the design point nearest to ``p`` (ties to the upper)."""
    w = interpolation_weights(points, p)
    i = max(range(len(w)), key=lambda j: (w[j], j))
    return tuple(1.0 if j == i else 0.0 for j in range(len(w)))


@dataclass(frozen=True)
class SchedulingParameters(ParameterSet):
    """How the gain-scheduled controller picks and blends its controllers."""

    scheduling_variable: str = param(
        "reference", "scheduling variable: the reference pressure (paper) or the "
        "estimated chamber pressure", choices=("reference", "estimate"))
    blending: str = param("convex", "convex interpolation (section 4.3) or hard "
                          "switching to the nearest design point (for comparison)",
                          choices=("convex", "hard"))
    bumpless: bool = param(
        True, "every estimator runs and every controller is told the applied command; "
        "false freezes the inactive controllers (the naive variant, for comparison)")


@dataclass(frozen=True)
class ControllerDesign:
    """One design point: its pressure, model and parameter sets.

    ``model`` is in deviation variables around the operating point
    (``u_op``, ``point_bar``): u - u_op in, the chamber pressure minus ``point_bar`` (bar)
    out, as the Eq. 5 realisation of the point's Eq. 3 model.
    """

    point_bar: float
    model: StateSpaceModel
    mpc: MpcParameters
    kalman: KalmanParameters
    u_op: float = 0.0


@dataclass(frozen=True, slots=True)
class GainScheduledResult:
    """One gain-scheduled step.

    ``weights`` and ``statuses`` are per controller (in design-point order); ``results``
    holds each active controller's :class:`MpcResult` (None when inactive). ``status`` is
    ok / saturated / fallback / error for the blended command.
    """

    u: float
    weights: tuple
    scheduling_value: float
    statuses: tuple
    results: tuple
    estimates: tuple
    status: str
    message: str
    compute_time_s: float


def _sorted_designs(designs: Sequence[ControllerDesign]) -> list[ControllerDesign]:
    for d in designs:
        if not isinstance(d, ControllerDesign):
            raise TypeError(f"a controller design is a ControllerDesign, got "
                            f"{type(d).__name__}")
    return sorted(designs, key=lambda d: float(d.point_bar))


class EstimatorBank:
    """The Kalman filter of every design point and the blending weights (section 4.3).

    This is the estimator half of the gain-scheduled controller (the ``kalman_estimator``
    node): at each sample :meth:`correct` takes the measurement, picks the weights from the
    scheduling variable and returns every filter's estimate; :meth:`predict` then takes the
    command actually applied. With ``bumpless`` every filter runs at every sample.
    """

    def __init__(self, designs: Sequence[ControllerDesign],
                 params: SchedulingParameters | None = None, *,
                 weights: Callable[[float], Sequence[float]] | None = None):
        params = params if params is not None else SchedulingParameters()
        self.params = params
        ds = _sorted_designs(designs)
        self.points = tuple(_check_points([d.point_bar for d in ds]))
        self.designs = tuple(ds)
        self.filters = tuple(KalmanFilter(d.model, d.kalman, u_op=d.u_op,
                                          y_op_bar=d.point_bar) for d in ds)
        if weights is not None:
            self._weights = weights
        elif params.blending == "hard":
            self._weights = lambda p: nearest_weights(self.points, p)
        else:
            self._weights = lambda p: interpolation_weights(self.points, p)
        self._n = len(ds)
        self.reset()

    def reset(self, *, y_measured: float | None = None,
              u_applied: float | None = None) -> None:
        u = 0.0 if u_applied is None else float(u_applied)
        for kf in self.filters:
            kf.reset(y_measured=y_measured, u_applied=u)
        self.weights_prev: tuple | None = None
        self._estimate_prev = math.nan if y_measured is None else float(y_measured)

    def weights(self, p: float) -> tuple[float, ...]:
        """The blending weights at scheduling value ``p``."""
        w = tuple(float(v) for v in self._weights(p))
        if len(w) != self._n:
            raise ValueError(f"weights callable gave {len(w)} weights for {self._n} "
                             "controllers")
        if not all(v >= 0.0 for v in w) or abs(sum(w) - 1.0) > 1e-9:
            raise ValueError(f"weights must be non-negative and sum to 1, got {w}")
        return w

    def _scheduling_value(self, reference: Any,
                          estimates: Sequence[KalmanEstimate | None],
                          given: float | None) -> float:
        if given is not None:
            return float(given)
        if self.params.scheduling_variable == "reference":
            if isinstance(reference, (int, float)):
                return float(reference)
            return float(np.asarray(reference, dtype=float).reshape(-1)[0])
        # estimated pressure: the filters' x(k|k) outputs blended with the last weights
        w = self.weights_prev
        if w is None:
            values = [e.output_filtered_bar for e in estimates if e is not None]
            return float(np.median(values)) if values else self._estimate_prev
        if any(wi > 0.0 and e is None for wi, e in zip(w, estimates)):
            return self._estimate_prev
        return sum(wi * e.output_filtered_bar for wi, e in zip(w, estimates) if wi > 0.0)

    def correct(self, y_measured: float, reference: Any,
                scheduling_value: float | None = None):
        """Measurement update: (estimates, weights, scheduling value, messages).

        ``estimates`` holds each filter's :class:`KalmanEstimate` (None for a frozen
        inactive filter when not bumpless).
        """
        messages = []
        if self.params.bumpless:
            estimates: list = [kf.correct(y_measured) for kf in self.filters]
        else:
            estimates = [None] * self._n  # frozen controllers: not corrected
        try:
            rho = self._scheduling_value(reference, estimates, scheduling_value)
            w = self.weights(rho)
        except (TypeError, ValueError) as exc:
            rho = math.nan
            w = self.weights_prev if self.weights_prev is not None else \
                tuple(1.0 / self._n for _ in range(self._n))
            messages.append(f"no scheduling value ({exc})")
        if not self.params.bumpless:
            estimates = [kf.correct(y_measured) if wi > 0.0 else None
                         for wi, kf in zip(w, self.filters)]
        self.weights_prev = w
        known = [(wi, e) for wi, e in zip(w, estimates) if wi > 0.0 and e is not None]
        if known:
            self._estimate_prev = sum(wi * e.output_filtered_bar for wi, e in known)
        return estimates, w, rho, messages

    def predict(self, u_applied: float, weights: Sequence[float]) -> None:
        """Time update of every running filter with the command actually applied."""
        for wi, kf in zip(weights, self.filters):
            if self.params.bumpless or wi > 0.0:
                kf.predict(u_applied)

    @staticmethod
    def blend(estimates: Sequence[Any], weights: Sequence[float]
              ) -> tuple[list[float], float, float]:
        """(every filter's MPC state concatenated, blended predicted output, blended
        innovation) of one sample: what the estimator publishes for the controllers."""
        state: list[float] = []
        predicted = innovation = 0.0
        for w, est in zip(weights, estimates):
            state.extend(float(v) for v in est.mpc_state)
            predicted += w * est.output_prior_bar
            innovation += w * est.innovation_bar
        return state, predicted, innovation

    @property
    def blended_estimate_bar(self) -> float:
        """The chamber pressure estimate, blended with the current weights."""
        return self._estimate_prev


class ControllerBank:
    """The MPC of every design point and the convex blend of their commands.

    The controller half of the gain-scheduled controller (the ``gs_mpc`` node): given each
    design point's estimate (its ``mpc_state``) and the weights, the active MPCs solve and
    their commands are blended; every MPC is then told the applied command.
    """

    def __init__(self, designs: Sequence[ControllerDesign],
                 params: SchedulingParameters | None = None):
        params = params if params is not None else SchedulingParameters()
        self.params = params
        ds = _sorted_designs(designs)
        self.points = tuple(_check_points([d.point_bar for d in ds]))
        self.mpcs = tuple(MpcController(d.model, d.mpc, u_op=d.u_op,
                                        y_op_bar=d.point_bar) for d in ds)
        self.reset()

    def reset(self, u_applied: float | None = None) -> None:
        u = 0.0 if u_applied is None else float(u_applied)
        for mpc in self.mpcs:
            mpc.reset(u)
        self.u_prev = u

    def step(self, states: Sequence[Any], reference: Any, weights: Sequence[float],
             measured_ok: bool = True):
        """(u, statuses, results, status, messages) for one sample."""
        results: list[MpcResult | None] = []
        statuses = []
        messages = []
        for wi, mpc, est in zip(weights, self.mpcs, states):
            if wi <= 0.0:
                results.append(None)
                statuses.append(STATUS_INACTIVE)
                continue
            if measured_ok and est is not None:
                res = mpc.step(est, reference)
            else:
                res = mpc.safe_step(STATUS_ERROR, "non-finite measurement or no estimate; "
                                    "safe command")
            results.append(res)
            statuses.append(res.status)
        healthy = [(wi, r) for wi, r in zip(weights, results) if r is not None and r.ok]
        active = [(wi, r) for wi, r in zip(weights, results) if r is not None]
        if len(healthy) == len(active):
            u = sum(wi * r.u for wi, r in healthy)
            status = STATUS_SATURATED if any(
                r.status == STATUS_SATURATED for _, r in healthy) else STATUS_OK
        elif healthy:
            total = sum(wi for wi, _ in healthy)
            u = sum(wi * r.u for wi, r in healthy) / total
            status = STATUS_FALLBACK
            failed = [f"{self.points[i]:g} bar: {r.message}" for i, r in enumerate(results)
                      if r is not None and not r.ok]
            messages.append("controller(s) failed, blend of the others: " +
                            "; ".join(failed))
        else:
            # every active controller returned its safe command: blend those
            u = sum(wi * r.u for wi, r in active)
            bad = [r for _, r in active]
            status = STATUS_ERROR if all(r.status == STATUS_ERROR for r in bad) \
                else STATUS_FALLBACK
            messages.append("safe command: " + "; ".join(r.message for r in bad))
        return u, tuple(statuses), tuple(results), status, messages

    def set_applied_input(self, u: float, weights: Sequence[float], bumpless: bool = True
                          ) -> None:
        for wi, mpc in zip(weights, self.mpcs):
            if bumpless or wi > 0.0:
                mpc.set_applied_input(u)
        self.u_prev = float(u)


class GainScheduledMpc:
    """MPC + Kalman pairs at design points, blended by section 4.3's interpolation.

    The two halves, :class:`EstimatorBank` and :class:`ControllerBank`, in one object
    (the ROS nodes run them in separate processes).

    Parameters
    ----------
    designs : sequence of ControllerDesign
        One per design point, in any order; each model is in deviation variables around
        (u_op, point_bar).
    params : SchedulingParameters
    weights : callable, optional
        ``weights(p) -> sequence`` replacing the built-in rule (same semantics as
        :func:`interpolation_weights`, e.g. an LPV model's ``weights``).
    pwm_deadband : float or None
        Dead band of the valve's PWM rule (section 2.2). The estimators are told the
        command the solenoids realise (:func:`~airbrake_ros.core.pwm.realised_command`:
        0 inside the dead band), the MPCs the blended command they computed; None tells
        the estimators the computed command too.
    """

    def __init__(self, designs: Sequence[ControllerDesign],
                 params: SchedulingParameters | None = None, *,
                 weights: Callable[[float], Sequence[float]] | None = None,
                 pwm_deadband: float | None = DEFAULT_DEADBAND):
        self.pwm_deadband = pwm_deadband
        self.estimators = EstimatorBank(designs, params, weights=weights)
        self.controllers = ControllerBank(designs, self.estimators.params)
        self.params = self.estimators.params
        self.points = self.estimators.points
        self.designs = self.estimators.designs
        self.mpcs = self.controllers.mpcs
        self.filters = self.estimators.filters
        self.u_prev = 0.0

    def reset(self, *, y_measured: float | None = None,
              u_applied: float | None = None) -> None:
        """Restart every controller; ``u_applied`` is the command in force (default 0)."""
        self.estimators.reset(y_measured=y_measured, u_applied=u_applied)
        self.controllers.reset(u_applied)
        self.u_prev = self.controllers.u_prev

    def weights(self, p: float) -> tuple[float, ...]:
        """The blending weights at scheduling value ``p``."""
        return self.estimators.weights(p)

    def step(self, y_measured: float, reference: Any,
             scheduling_value: float | None = None) -> GainScheduledResult:
        """One sample: all estimators, the active MPCs, the blend, every controller told.

        ``reference`` (absolute, bar) is a number or a sequence over the horizon;
        ``scheduling_value`` overrides the configured scheduling variable.
        """
        t0 = time.perf_counter()
        estimates, w, rho, messages = self.estimators.correct(
            y_measured, reference, scheduling_value)
        u, statuses, results, status, more = self.controllers.step(
            estimates, reference, w, measured_ok=math.isfinite(float(y_measured)))
        # the filters model the air that moves: they get the realised command (0 inside
        # the PWM dead band); the incremental MPCs continue from the command they computed,
        # so that their integral action accumulates through the dead band
        realised = u if self.pwm_deadband is None else realised_command(u, self.pwm_deadband)
        self.estimators.predict(realised, w)
        self.controllers.set_applied_input(u, w, self.params.bumpless)
        self.u_prev = u
        return GainScheduledResult(
            u=u, weights=w, scheduling_value=rho, statuses=statuses, results=results,
            estimates=tuple(estimates), status=status, message="; ".join(messages + more),
            compute_time_s=time.perf_counter() - t0)

    def make_step(self, y_measured: float, reference: Any,
                  scheduling_value: float | None = None) -> float:
        """do-mpc style: the blended command for this sample."""
        return self.step(y_measured, reference, scheduling_value).u
