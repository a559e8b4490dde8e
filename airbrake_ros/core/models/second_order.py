"""The paper's second-order model at one operating point: Eq. 3 and its Eq. 5 realisation.

Section 3.2 identifies, at each target (operating) pressure, a discrete second-order
transfer function from the valve command u (dimensionless, deviation from the operating
point's command) to the chamber pressure deviation y (bar), sampled at :math:`T_s` =
0.01 s (Eq. 3):

.. math::

    G_P(z) = \\frac{\\theta_1 z + \\theta_2}{z^2 + \\theta_3 z + \\theta_4},
    \\qquad y(k) = -\\theta_3 y(k-1) - \\theta_4 y(k-2)
                   + \\theta_1 u(k-1) + \\theta_2 u(k-2),

and section 3.3 realises it in the controllable canonical form (Eq. 5, written there for
the simplified model of Eq. 4):

.. math::

    A = \\begin{bmatrix} -\\theta_3 & -\\theta_4 \\\\ 1 & 0 \\end{bmatrix},\\quad
    B = \\begin{bmatrix} 1 \\\\ 0 \\end{bmatrix},\\quad
    C = \\begin{bmatrix} \\theta_1 & \\theta_2 \\end{bmatrix},\\quad D = 0.

:meth:`SecondOrderModel.to_state_space` and :meth:`SecondOrderModel.from_state_space`
are the one conversion between Eq. 3 and a
:class:`~airbrake_ros.core.models.statespace.StateSpaceModel`, for identification, LPV
scheduling, Kalman filter and MPC alike.

Caution, from the paper's README: the models are nearly integrating, so
:math:`1 + \\theta_3 + \\theta_4` is of the order of the rounding of the printed digits;
DC gains computed from Table 1 are meaningless in sign and size
(:attr:`SecondOrderModel.dc_gain_condition`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from airbrake_ros.core.models.statespace import StateSpaceModel
from airbrake_ros.core.units import PA_PER_BAR

__all__ = ["SecondOrderModel", "THETA_NAMES", "finite_float"]

#: The coefficients of Eq. 3, in the order of Table 1's columns.
THETA_NAMES = ("theta1", "theta2", "theta3", "theta4")
# |1 + theta3 + theta4| below this many ulps of the coefficient scale counts as an
# integrator in dc_gain (the value would be rounding noise).
_DC_ULPS = 64.0
_SIMULATION_METHODS = ("transfer_function", "state_space")


def finite_float(name: str, value: Any) -> float:
    """``value`` as a Python float; ValueError naming ``name`` unless a finite number."""
    if isinstance(value, bool):
        raise ValueError(f"{name} must be a finite number, got {value!r}")
    try:
        out = float(value)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be a finite number, got {value!r}") from None
    if not math.isfinite(out):
        raise ValueError(f"{name} must be finite, got {value!r}")
    return out


def _pole_sort_key(p: complex) -> tuple[float, float]:
    return (-p.real, -p.imag)


def _input_sequence(u) -> np.ndarray:
    u = np.asarray(u, dtype=float)
    if u.ndim != 1:
        raise ValueError(f"simulate: u must be 1-D, got shape {u.shape}")
    if not np.all(np.isfinite(u)):
        raise ValueError("simulate: u must be finite")
    return u


def _initial_state(x0) -> np.ndarray:
    x = np.asarray(x0, dtype=float)
    if x.size != 2 or x.ndim > 2:
        raise ValueError(f"simulate: x0 must have 2 entries (the state of Eq. 5), "
                         f"got shape {x.shape}")
    x = x.reshape(2)
    if not np.all(np.isfinite(x)):
        raise ValueError(f"simulate: x0 must be finite, got {x}")
    return x


@dataclass(frozen=True)
class SecondOrderModel:
    """Eq. 3 at one operating point.

    :math:`G(z) = (\\theta_1 z + \\theta_2)/(z^2 + \\theta_3 z + \\theta_4)`.

    Input u is the dimensionless valve command (deviation from the operating point's
    command), output the chamber pressure deviation in bar, as in the paper.

    Parameters
    ----------
    theta1, theta2, theta3, theta4
        Coefficients of Eq. 3 (Table 1 columns).
    sample_time_s
        Sample time :math:`T_s` (0.01 s in the paper); finite and > 0.
    operating_point_gauge_pa
        Target pressure the model was identified at (2e5, 3e5, 4e5 Pa in the paper);
        NaN means "not tied to an operating point" (an
        :class:`~airbrake_ros.core.models.lpv.LpvModel` needs it finite).

    All values are stored as Python floats (numpy scalars are converted), so equality is
    bit-exact and ``repr`` round-trips.
    """

    theta1: float
    theta2: float
    theta3: float
    theta4: float
    sample_time_s: float = 0.01
    operating_point_gauge_pa: float = math.nan

    def __post_init__(self) -> None:
        for name in THETA_NAMES:
            object.__setattr__(self, name, finite_float(name, getattr(self, name)))
        ts = finite_float("sample_time_s", self.sample_time_s)
        if ts <= 0.0:
            raise ValueError(f"sample_time_s must be > 0, got {self.sample_time_s!r}")
        object.__setattr__(self, "sample_time_s", ts)
        op = self.operating_point_gauge_pa
        if isinstance(op, bool):
            raise ValueError(f"operating_point_gauge_pa must be a number, got {op!r}")
        try:
            op = float(op)
        except (TypeError, ValueError):
            raise ValueError(
                f"operating_point_gauge_pa must be a number, got {op!r}") from None
        if math.isinf(op):
            raise ValueError(f"operating_point_gauge_pa must be finite or NaN, got {op!r}")
        object.__setattr__(self, "operating_point_gauge_pa", op)

    # -- coefficients ---------------------------------------------------------------------

    @property
    def theta(self) -> tuple[float, float, float, float]:
        """(theta1, theta2, theta3, theta4)."""
        return (self.theta1, self.theta2, self.theta3, self.theta4)

    @property
    def operating_point_gauge_bar(self) -> float:
        return self.operating_point_gauge_pa / PA_PER_BAR

    @property
    def numerator(self) -> np.ndarray:
        """[theta1, theta2]: numerator of Eq. 3 in descending powers of z."""
        return np.array([self.theta1, self.theta2])

    @property
    def denominator(self) -> np.ndarray:
        """[1, theta3, theta4]: denominator of Eq. 3 in descending powers of z."""
        return np.array([1.0, self.theta3, self.theta4])

    def lfilter_coefficients(self) -> tuple[np.ndarray, np.ndarray]:
        """(b, a) in powers of :math:`z^{-1}` for ``scipy.signal.lfilter``.

        b = [0, theta1, theta2], a = [1, theta3, theta4].
        """
        return np.array([0.0, self.theta1, self.theta2]), self.denominator

    # -- poles, zeros, gains ----------------------------------------------------------------

    @property
    def poles(self) -> np.ndarray:
        """Roots of :math:`z^2 + \\theta_3 z + \\theta_4` (complex array, largest real part first).

        Computed with the cancellation-free form of the quadratic formula.
        """
        half = -0.5 * self.theta3
        disc = half * half - self.theta4
        if disc >= 0.0:
            big = half + math.copysign(math.sqrt(disc), half)
            if big == 0.0:
                roots = [0.0, 0.0]
            else:
                roots = [big, self.theta4 / big]
            out = [complex(r) for r in roots]
        else:
            im = math.sqrt(-disc)
            out = [complex(half, im), complex(half, -im)]
        return np.array(sorted(out, key=_pole_sort_key), dtype=complex)

    @property
    def zeros(self) -> np.ndarray:
        """Root of :math:`\\theta_1 z + \\theta_2` (empty when theta1 = 0: no finite zero)."""
        if self.theta1 == 0.0:
            return np.array([], dtype=float)
        return np.array([-self.theta2 / self.theta1])

    @property
    def denominator_at_one(self) -> float:
        """:math:`1 + \\theta_3 + \\theta_4`: zero for an integrator (a pole at z = 1)."""
        return 1.0 + self.theta3 + self.theta4

    @property
    def dc_gain_condition(self) -> float:
        """Relative sensitivity of the DC gain to relative errors of theta3, theta4.

        :math:`(1 + |\\theta_3| + |\\theta_4|) / |1 + \\theta_3 + \\theta_4|`: a relative
        rounding of :math:`\\epsilon` in the coefficients may change the DC gain by about
        :math:`\\epsilon` times this (inf for an exact integrator). Table 1, printed to
        4 digits (:math:`\\epsilon \\approx 10^{-4}`), gives about 9600 at 2 bar: the printed
        DC gain carries no information there.
        """
        den = abs(self.denominator_at_one)
        scale = 1.0 + abs(self.theta3) + abs(self.theta4)
        return math.inf if den == 0.0 else scale / den

    @property
    def dc_gain(self) -> float:
        """Steady-state gain in bar per unit command.

        :math:`G(1) = (\\theta_1 + \\theta_2)/(1 + \\theta_3 + \\theta_4)`.

        Ill-conditioned near an integrator (see :attr:`dc_gain_condition`): when
        :math:`|1 + \\theta_3 + \\theta_4|` is at rounding level (64 ulps of
        :math:`1 + |\\theta_3| + |\\theta_4|`) the model is treated as an integrator and
        ``inf`` is returned (an unsigned magnitude: the sign of rounding noise means
        nothing), or ``nan`` if the numerator vanishes too (0/0). A negative or huge value
        from a nearly integrating model is also mostly rounding: check the condition.
        """
        num = self.theta1 + self.theta2
        den = self.denominator_at_one
        eps = np.finfo(float).eps
        scale_den = 1.0 + abs(self.theta3) + abs(self.theta4)
        if abs(den) <= _DC_ULPS * eps * scale_den:
            scale_num = abs(self.theta1) + abs(self.theta2)
            if abs(num) <= _DC_ULPS * eps * scale_num:
                return math.nan
            return math.inf
        return num / den

    @property
    def time_constants_s(self) -> tuple[float, ...]:
        """:math:`-T_s/\\ln p` for each pole p (same order as :attr:`poles`).

        Defined only for real poles in (0, 1), the ones that map to a continuous first-order
        lag :math:`e^{-T_s/\\tau}`; NaN for the others (complex, negative, on or outside the
        unit circle, such as the 1.0049 pole of Table 1 at 2 bar).
        """
        out = []
        for p in self.poles:
            real = abs(p.imag) <= 1e-12 * max(1.0, abs(p.real))
            if real and 0.0 < p.real < 1.0:
                out.append(-self.sample_time_s / math.log(p.real))
            else:
                out.append(math.nan)
        return tuple(out)

    @property
    def is_stable(self) -> bool:
        """Both poles strictly inside the unit circle."""
        return bool(np.all(np.abs(self.poles) < 1.0))

    # -- state space: Eq. 5 ---------------------------------------------------------------

    def to_state_space(self) -> StateSpaceModel:
        """The controllable canonical realisation of Eq. 5.

        .. math::

            A = \\begin{bmatrix} -\\theta_3 & -\\theta_4 \\\\ 1 & 0 \\end{bmatrix},\\quad
            B = \\begin{bmatrix} 1 \\\\ 0 \\end{bmatrix},\\quad
            C = \\begin{bmatrix} \\theta_1 & \\theta_2 \\end{bmatrix},\\quad D = 0,

        at this model's sample time. For the simplified model
        (:func:`~airbrake_ros.core.models.lpv.simplified`) this is the paper's Eq. 5
        exactly: :math:`-\\theta_4 = 0.48\\,\\alpha_1`,
        :math:`\\theta_1 = -0.0078\\,\\alpha_1`, :math:`\\theta_2 = \\alpha_2`. The state is
        :math:`x(k) = [v(k), v(k-1)]^T` with
        :math:`v(k) = -\\theta_3 v(k-1) - \\theta_4 v(k-2) + u(k-1)`.
        """
        return StateSpaceModel(np.array([[-self.theta3, -self.theta4], [1.0, 0.0]]),
                               np.array([[1.0], [0.0]]),
                               np.array([[self.theta1, self.theta2]]),
                               np.zeros((1, 1)), self.sample_time_s)

    @classmethod
    def from_state_space(cls, model: StateSpaceModel, *,
                         operating_point_gauge_pa: float = math.nan,
                         d_tolerance: float = 1e-12) -> "SecondOrderModel":
        """The Eq. 3 coefficients of any second-order SISO realisation.

        Through the transfer function, so that every similarity transform of the state
        gives the same theta: with :math:`\\mathrm{adj}(zI - A) = zI + A -
        \\mathrm{tr}(A) I`,

        .. math::

            \\theta_3 = -\\mathrm{tr} A, \\quad \\theta_4 = \\det A, \\quad
            \\theta_1 = C B, \\quad \\theta_2 = C A B + \\theta_3 C B.

        Parameters
        ----------
        model : StateSpaceModel
            Order 2, one output; its sample time becomes the model's.
        operating_point_gauge_pa : float
            Where the model holds (NaN: not tied to an operating point).
        d_tolerance : float
            Largest :math:`|D|` read as zero.

        Raises
        ------
        ValueError
            The model is not of order 2 or has more than one output, or D is not zero
            within ``d_tolerance`` (Eq. 3 is strictly proper: no direct feed-through).
        """
        if model.order != 2:
            raise ValueError(f"from_state_space: A must be 2x2 (a second-order model), "
                             f"got shape {model.A.shape}")
        if model.outputs != 1:
            raise ValueError(f"from_state_space: C must be 1x2 (single output, order 2), "
                             f"got shape {model.C.shape}")
        dv = float(model.D[0, 0])
        if not abs(dv) <= d_tolerance:
            raise ValueError(
                f"from_state_space: D = {dv!r} is not zero (|D| <= {d_tolerance!r}); "
                "Eq. 3 is strictly proper, a model with feed-through is not of this form")
        a = model.A
        b = model.B.reshape(2)
        c = model.C.reshape(2)
        theta3 = -float(a[0, 0] + a[1, 1])
        theta4 = float(a[0, 0] * a[1, 1] - a[0, 1] * a[1, 0])
        cb = float(c @ b)
        cab = float(c @ (a @ b))
        return cls(theta1=cb, theta2=cab + theta3 * cb, theta3=theta3, theta4=theta4,
                   sample_time_s=model.sample_time_s,
                   operating_point_gauge_pa=operating_point_gauge_pa)

    # -- simulation --------------------------------------------------------------------------

    def _past_outputs(self, y0) -> np.ndarray:
        past = np.asarray(y0, dtype=float)
        if past.ndim == 0:
            past = np.array([float(past), float(past)])
        if past.shape != (2,):
            raise ValueError("simulate: y0 must be a number (y(-1) = y(-2) = y0) or "
                             f"[y(-1), y(-2)], got shape {past.shape}")
        if not np.all(np.isfinite(past)):
            raise ValueError(f"simulate: y0 must be finite, got {past}")
        return past

    def state_from_past_outputs(self, y0) -> np.ndarray:
        """The Eq. 5 state x(0) equivalent to past outputs y0 with past inputs 0.

        Solves :math:`C x_0 = y(0)`, :math:`C A x_0 = y(1) - \\theta_1 u(0)` (the free
        response of the difference equation); needs an observable model.
        """
        past = self._past_outputs(y0)
        y_0 = -self.theta3 * past[0] - self.theta4 * past[1]
        y_1_free = -self.theta3 * y_0 - self.theta4 * past[0]
        ss = self.to_state_space()
        obs = np.vstack([ss.C, ss.C @ ss.A])
        scale = max(float(np.abs(obs).max()), np.finfo(float).tiny)
        if abs(np.linalg.det(obs)) <= 1e-12 * scale * scale:
            raise ValueError("simulate: y0 cannot be mapped to a state, the model is not "
                             "observable (pole-zero cancellation); use "
                             "method='transfer_function'")
        return np.linalg.solve(obs, np.array([y_0, y_1_free]))

    def simulate(self, u, y0=None, x0=None, *,
                 method: str = "transfer_function") -> np.ndarray:
        """Output sequence y(0..N-1) (bar) for the input sequence u(0..N-1).

        Parameters
        ----------
        u
            1-D finite input sequence (valve command deviation).
        y0
            Past outputs: a number (y(-1) = y(-2) = y0) or [y(-1), y(-2)], with the past
            inputs taken as 0: the initial conditions of the difference equation of Eq. 3.
        x0
            Initial state of the Eq. 5 realisation (:meth:`to_state_space`). Not with y0.
        method
            ``"transfer_function"`` (``scipy.signal.lfilter``) or ``"state_space"``
            (recursion of Eq. 5); both give the same sequence to rounding.

        Since Eq. 3 is strictly proper, y(k) depends on u up to k-1 only.
        """
        u = _input_sequence(u)
        if method not in _SIMULATION_METHODS:
            raise ValueError(f"simulate: method must be 'transfer_function' or "
                             f"'state_space', got {method!r}")
        if y0 is not None and x0 is not None:
            raise ValueError("simulate: give y0 (past outputs) or x0 (state), not both")
        x = None if x0 is None else _initial_state(x0)
        if method == "transfer_function":
            return self._simulate_difference_equation(u, y0, x)
        return self._simulate_state_space(u, y0, x)

    def _simulate_difference_equation(self, u: np.ndarray, y0,
                                      x: np.ndarray | None) -> np.ndarray:
        """Eq. 3 through ``scipy.signal.lfilter``, initial conditions from y0 or x."""
        from scipy.signal import lfilter, lfiltic

        n = u.shape[0]
        t1, t2, t3, t4 = self.theta
        b, a = self.lfilter_coefficients()
        if y0 is not None:
            zi = lfiltic(b, a, y=self._past_outputs(y0), x=[0.0, 0.0])
        elif x is not None:
            # the state of lfilter's transposed direct form II equivalent to x0
            zi = np.array([t1 * x[0] + t2 * x[1],
                           t2 * x[0] + (t2 * t3 - t1 * t4) * x[1]])
        else:
            return lfilter(b, a, u) if n else np.zeros(0)
        return lfilter(b, a, u, zi=zi)[0] if n else np.zeros(0)

    def _simulate_state_space(self, u: np.ndarray, y0,
                              x: np.ndarray | None) -> np.ndarray:
        """The recursion of Eq. 5 in plain floats, from x (or the state of y0) or rest."""
        if y0 is not None:
            x = self.state_from_past_outputs(y0)
        ss = self.to_state_space()
        (a00, a01), (a10, a11) = ss.A.tolist()
        b0, b1 = ss.B[:, 0].tolist()
        c0, c1 = ss.C[0].tolist()
        s0, s1 = (0.0, 0.0) if x is None else (float(x[0]), float(x[1]))
        y = np.empty(u.shape[0])
        for k, uk in enumerate(u.tolist()):  # x(k+1) = A x(k) + B u(k), y(k) = C x(k)
            y[k] = c0 * s0 + c1 * s1
            s0, s1 = a00 * s0 + a01 * s1 + b0 * uk, a10 * s0 + a11 * s1 + b1 * uk
        return y

    def step_response(self, n: int, amplitude: float = 1.0) -> np.ndarray:
        """y(0..n-1) for u(k) = amplitude, k >= 0, from rest (y(0) = 0: strictly proper)."""
        if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or n < 0:
            raise ValueError(f"step_response: n must be a non-negative integer, got {n!r}")
        amplitude = finite_float("amplitude", amplitude)
        return self.simulate(np.full(int(n), amplitude))
