"""The LPV model of the paper's sections 3.2-3.3: second-order models scheduled on pressure.

Section 3.2 identifies, at each target (operating) pressure, a discrete second-order
transfer function from the valve command u (dimensionless) to the chamber pressure
deviation y (bar), sampled at :math:`T_s` = 0.01 s (Eq. 3):

.. math::

    G_P(z) = \\frac{\\theta_1 z + \\theta_2}{z^2 + \\theta_3 z + \\theta_4},
    \\qquad y(k) = -\\theta_3 y(k-1) - \\theta_4 y(k-2)
                   + \\theta_1 u(k-1) + \\theta_2 u(k-2),

with the coefficients of Table 1 at 2, 3 and 4 bar. Observing
:math:`\\theta_1 \\approx -0.0078\\,\\theta_3` and :math:`\\theta_4 \\approx -0.48\\,\\theta_3`,
it simplifies this to two scheduling parameters :math:`\\alpha_1 = \\theta_3`,
:math:`\\alpha_2 = \\theta_2` (Eq. 4):

.. math::

    G_P(z) = \\frac{-0.0078\\,\\alpha_1 z + \\alpha_2}{z^2 + \\alpha_1 z - 0.48\\,\\alpha_1}

and section 3.3 writes it in the controllable canonical state-space form (Eq. 5):

.. math::

    A = \\begin{bmatrix} -\\alpha_1 & 0.48\\,\\alpha_1 \\\\ 1 & 0 \\end{bmatrix},\\quad
    B = \\begin{bmatrix} 1 \\\\ 0 \\end{bmatrix},\\quad
    C = \\begin{bmatrix} -0.0078\\,\\alpha_1 & \\alpha_2 \\end{bmatrix},\\quad D = 0,

i.e. :math:`A = [[-\\theta_3, -\\theta_4], [1, 0]]`, :math:`C = [\\theta_1, \\theta_2]` for a
general Eq. 3 model (:meth:`SecondOrderModel.to_state_space`). Section 4.3 schedules the
controllers by convex interpolation between the design points according to the
(reference) pressure, holding the end points outside the range: :meth:`LpvModel.weights`.

Caution, from the paper's README: the models are nearly integrating, so
:math:`1 + \\theta_3 + \\theta_4` is of the order of the rounding of the printed digits; DC
gains computed from Table 1 are meaningless in sign and size (``dc_gain_condition``), and
the Eq. 4 simplification moves poles and gains a lot. Files therefore store every float
with ``repr()`` (shortest exact round trip), never rounded.

File format (YAML; :func:`load_lpv`, :func:`save_lpv`, :func:`dump_lpv`)::

    lpv_model:
      source: "paper Table 1"
      sample_time_s: 0.01
      input: {name: u, unit: "1"}
      output: {name: chamber_pressure_deviation, unit: bar}
      operating_points:
        - operating_point_gauge_bar: 2.0    # or operating_point_gauge_pa (exactly one)
          theta1: 0.01497
          theta2: 0.01529
          theta3: -1.923
          theta4: 0.9226
      metadata: {}                          # optional, free-form

The core is ROS-free; PyYAML is imported only when files are read or written.
"""

from __future__ import annotations

import bisect

import difflib
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Iterator, Mapping, NamedTuple, Sequence

import numpy as np

from airbrake_ros.system.atomic_file import write_text_atomically

PA_PER_BAR = 1.0e5

#: Eq. 4: theta1 ~ -0.0078 theta3 (paper section 3.2).
EQ4_THETA1_PER_THETA3 = -0.0078
#: Eq. 4: theta4 ~ -0.48 theta3 (paper section 3.2).
EQ4_THETA4_PER_THETA3 = -0.48

#: Signal names and units every LPV file must declare (the core's conventions).
INPUT_SIGNAL = {"name": "u", "unit": "1"}
OUTPUT_SIGNAL = {"name": "chamber_pressure_deviation", "unit": "bar"}

_THETA_NAMES = ("theta1", "theta2", "theta3", "theta4")
# |1 + theta3 + theta4| below this many ulps of the coefficient scale counts as an
# integrator in dc_gain (the value would be rounding noise).
_DC_ULPS = 64.0


def _finite_float(name: str, value: Any) -> float:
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


# --------------------------------------------------------------------------------------
# One operating point: Eq. 3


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
        NaN means "not tied to an operating point" (an :class:`LpvModel` needs it finite).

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
        for name in _THETA_NAMES:
            object.__setattr__(self, name, _finite_float(name, getattr(self, name)))
        ts = _finite_float("sample_time_s", self.sample_time_s)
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

    def to_state_space(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """(A, B, C, D) of the canonical form of Eq. 5: x(k+1) = A x(k) + B u(k), y = C x.

        A = [[-theta3, -theta4], [1, 0]] (2x2), B = [[1], [0]] (2x1),
        C = [[theta1, theta2]] (1x2), D = [[0]] (1x1). For the simplified model
        (:func:`simplified`) this is Eq. 5 exactly: -theta4 = 0.48 alpha1,
        theta1 = -0.0078 alpha1, theta2 = alpha2. The state is x = [v(k), v(k-1)] with
        v(k) = -theta3 v(k-1) - theta4 v(k-2) + u(k-1).
        """
        a = np.array([[-self.theta3, -self.theta4], [1.0, 0.0]])
        b = np.array([[1.0], [0.0]])
        c = np.array([[self.theta1, self.theta2]])
        d = np.zeros((1, 1))
        return a, b, c, d

    @classmethod
    def from_state_space(cls, a, b, c, d=None, *, sample_time_s: float = 0.01,
                         operating_point_gauge_pa: float = math.nan,
                         d_tolerance: float = 1e-12) -> "SecondOrderModel":
        """Eq. 3 coefficients of any second-order SISO realisation (A, B, C, D).

        Through the transfer function, so any similarity transform gives the same theta:
        :math:`\\theta_3 = -\\mathrm{tr} A`, :math:`\\theta_4 = \\det A`, and from the
        Markov parameters :math:`\\theta_1 = CB`, :math:`\\theta_2 = CAB + \\theta_3 CB`.

        Raises
        ------
        ValueError
            A is not 2x2, B/C are not 2-vectors (2x1 / 1x2), an entry is not finite, or D is
            not zero within ``d_tolerance`` (Eq. 3 is strictly proper: no direct feed-through).
        """
        a = np.asarray(a, dtype=float)
        b = np.asarray(b, dtype=float)
        c = np.asarray(c, dtype=float)
        if a.shape != (2, 2):
            raise ValueError(f"from_state_space: A must be 2x2 (a second-order model), "
                             f"got shape {a.shape}")
        if b.size != 2 or b.shape not in ((2,), (2, 1)):
            raise ValueError(f"from_state_space: B must be a 2-vector or 2x1 (single "
                             f"input, order 2), got shape {b.shape}")
        if c.size != 2 or c.shape not in ((2,), (1, 2)):
            raise ValueError(f"from_state_space: C must be a 2-vector or 1x2 (single "
                             f"output, order 2), got shape {c.shape}")
        for name, m in (("A", a), ("B", b), ("C", c)):
            if not np.all(np.isfinite(m)):
                raise ValueError(f"from_state_space: {name} has non-finite entries: {m}")
        if d is not None:
            d = np.asarray(d, dtype=float)
            if d.size != 1:
                raise ValueError(f"from_state_space: D must be a scalar or 1x1 (SISO), "
                                 f"got shape {d.shape}")
            dv = float(d.reshape(()))
            if not (math.isfinite(dv) and abs(dv) <= d_tolerance):
                raise ValueError(
                    f"from_state_space: D = {dv!r} is not zero (|D| <= {d_tolerance!r}); "
                    "Eq. 3 is strictly proper, a model with feed-through is not of this form")
        b = b.reshape(2)
        c = c.reshape(2)
        theta3 = -float(a[0, 0] + a[1, 1])
        theta4 = float(a[0, 0] * a[1, 1] - a[0, 1] * a[1, 0])
        cb = float(c @ b)
        cab = float(c @ (a @ b))
        return cls(theta1=cb, theta2=cab + theta3 * cb, theta3=theta3, theta4=theta4,
                   sample_time_s=sample_time_s,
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
        a, _, c, _ = self.to_state_space()
        obs = np.vstack([c, c @ a])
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
        from scipy.signal import lfilter, lfiltic

        u = np.asarray(u, dtype=float)
        if u.ndim != 1:
            raise ValueError(f"simulate: u must be 1-D, got shape {u.shape}")
        if not np.all(np.isfinite(u)):
            raise ValueError("simulate: u must be finite")
        if method not in ("transfer_function", "state_space"):
            raise ValueError(f"simulate: method must be 'transfer_function' or "
                             f"'state_space', got {method!r}")
        if y0 is not None and x0 is not None:
            raise ValueError("simulate: give y0 (past outputs) or x0 (state), not both")
        if x0 is not None:
            x = np.asarray(x0, dtype=float)
            if x.size != 2 or x.ndim > 2:
                raise ValueError(f"simulate: x0 must have 2 entries (the state of Eq. 5), "
                                 f"got shape {x.shape}")
            x = x.reshape(2)
            if not np.all(np.isfinite(x)):
                raise ValueError(f"simulate: x0 must be finite, got {x}")
        else:
            x = None
        n = u.shape[0]
        t1, t2, t3, t4 = self.theta
        if method == "transfer_function":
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
        if y0 is not None:
            x = self.state_from_past_outputs(y0)
        a_m, b_m, c_m, _ = self.to_state_space()
        (a00, a01), (a10, a11) = a_m.tolist()
        b0, b1 = b_m[:, 0].tolist()
        c0, c1 = c_m[0].tolist()
        s0, s1 = (0.0, 0.0) if x is None else (float(x[0]), float(x[1]))
        y = np.empty(n)
        for k, uk in enumerate(u.tolist()):  # x(k+1) = A x(k) + B u(k), y(k) = C x(k)
            y[k] = c0 * s0 + c1 * s1
            s0, s1 = a00 * s0 + a01 * s1 + b0 * uk, a10 * s0 + a11 * s1 + b1 * uk
        return y

    def step_response(self, n: int, amplitude: float = 1.0) -> np.ndarray:
        """y(0..n-1) for u(k) = amplitude, k >= 0, from rest (y(0) = 0: strictly proper)."""
        if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or n < 0:
            raise ValueError(f"step_response: n must be a non-negative integer, got {n!r}")
        amplitude = _finite_float("amplitude", amplitude)
        return self.simulate(np.full(int(n), amplitude))


# --------------------------------------------------------------------------------------
# Eq. 4


def eq4_ratios(model: SecondOrderModel) -> tuple[float, float]:
    """(theta1/theta3, theta4/theta3): the paper reads about (-0.0078, -0.48) in Table 1."""
    if model.theta3 == 0.0:
        raise ValueError("eq4_ratios: theta3 is 0, the ratios of Eq. 4 are undefined")
    return model.theta1 / model.theta3, model.theta4 / model.theta3


def simplified(model, theta1_per_theta3: float = EQ4_THETA1_PER_THETA3,
               theta4_per_theta3: float = EQ4_THETA4_PER_THETA3):
    """The Eq. 4 model of ``model``.

    alpha1 = theta3, alpha2 = theta2, theta1 = -0.0078 alpha1, theta4 = -0.48 alpha1.

    Accepts a :class:`SecondOrderModel` (returns one) or an :class:`LpvModel` (returns the
    LPV model of Eq. 5, point by point, its source marked "simplified (Eq. 4)").
    The ratios default to the paper's constants.
    """
    r1 = _finite_float("theta1_per_theta3", theta1_per_theta3)
    r4 = _finite_float("theta4_per_theta3", theta4_per_theta3)
    if isinstance(model, LpvModel):
        return LpvModel(tuple(simplified(m, r1, r4) for m in model.models),
                        source=f"{model.source}, simplified (Eq. 4)",
                        metadata=dict(model.metadata))
    if not isinstance(model, SecondOrderModel):
        raise TypeError(f"simplified: expected a SecondOrderModel or LpvModel, "
                        f"got {type(model).__name__}")
    alpha1, alpha2 = model.theta3, model.theta2
    return SecondOrderModel(theta1=r1 * alpha1, theta2=alpha2, theta3=alpha1,
                            theta4=r4 * alpha1, sample_time_s=model.sample_time_s,
                            operating_point_gauge_pa=model.operating_point_gauge_pa)


# --------------------------------------------------------------------------------------
# The LPV model: section 3.3 and the scheduling of section 4.3


class SchedulingFunctions(NamedTuple):
    """Callables p_gauge_pa -> value (scalar or array), piecewise linear, held outside."""

    alpha1: Callable[[Any], Any]
    alpha2: Callable[[Any], Any]
    theta1: Callable[[Any], Any]
    theta2: Callable[[Any], Any]
    theta3: Callable[[Any], Any]
    theta4: Callable[[Any], Any]


@dataclass(frozen=True)
class RatioTable:
    """The Eq. 4 ratios per operating point, with mean and spread (max - min)."""

    operating_points_gauge_pa: tuple[float, ...]
    theta1_per_theta3: tuple[float, ...]
    theta4_per_theta3: tuple[float, ...]

    @property
    def mean_theta1_per_theta3(self) -> float:
        return float(np.mean(self.theta1_per_theta3))

    @property
    def mean_theta4_per_theta3(self) -> float:
        return float(np.mean(self.theta4_per_theta3))

    @property
    def spread_theta1_per_theta3(self) -> float:
        return float(np.ptp(self.theta1_per_theta3))

    @property
    def spread_theta4_per_theta3(self) -> float:
        return float(np.ptp(self.theta4_per_theta3))

    def to_markdown(self) -> str:
        lines = ["| operating point | theta1/theta3 | theta4/theta3 |", "|---|---|---|"]
        for p, r1, r4 in zip(self.operating_points_gauge_pa, self.theta1_per_theta3,
                             self.theta4_per_theta3):
            lines.append(f"| {_fmt_bar(p)} | {r1:.5f} | {r4:.4f} |")
        lines.append(f"| mean | {self.mean_theta1_per_theta3:.5f} | "
                     f"{self.mean_theta4_per_theta3:.4f} |")
        lines.append(f"| spread (max - min) | {self.spread_theta1_per_theta3:.2e} | "
                     f"{self.spread_theta4_per_theta3:.2e} |")
        lines.append(f"| paper (Eq. 4) | {EQ4_THETA1_PER_THETA3} | {EQ4_THETA4_PER_THETA3} |")
        return "\n".join(lines) + "\n"


def _fmt_bar(p_pa: float) -> str:
    return f"{p_pa / PA_PER_BAR:g} bar"


def _fmt_complex(p: complex) -> str:
    if p.imag == 0.0:
        return f"{p.real:.4f}"
    sign = "+" if p.imag > 0 else "-"
    return f"{p.real:.4f}{sign}{abs(p.imag):.4f}j"




def bracket(points: Sequence[float], p: float) -> tuple[int, int, float]:
    """(i, j, w_j): where ``p`` lies among increasing ``points`` for convex interpolation.

    ``p`` between points i and j = i + 1 with weight w_j of point j (w_i = 1 - w_j); below
    the first or above the last point i = j (the end point alone). The single place of the
    interpolation rule of section 4.3, used for the LPV model and the controller blend.
    """
    n = len(points)
    if p <= points[0]:
        return 0, 0, 0.0
    if p >= points[-1]:
        return n - 1, n - 1, 0.0
    j = bisect.bisect_right(points, p)  # points[j-1] <= p < points[j]
    i = j - 1
    w_j = (p - points[i]) / (points[j] - points[i])
    return i, j, min(max(w_j, 0.0), 1.0)


@dataclass(frozen=True)
class LpvModel:
    """Eq. 3 models at strictly increasing operating points, scheduled on pressure.

    Parameters
    ----------
    models
        At least one :class:`SecondOrderModel`, with finite, strictly increasing
        ``operating_point_gauge_pa`` and one common ``sample_time_s``.
    source
        Where the coefficients come from, e.g. ``"paper Table 1"``.
    metadata
        Free-form (identification report numbers, ...); written to and read from files.

    The scheduling variable p is the gauge pressure in Pa (the reference pressure in the
    paper's section 4.3). Between two design points, every theta_i and every controller
    quantity is the convex combination given by :meth:`weights`; outside the range, the
    end point's.
    """

    models: tuple[SecondOrderModel, ...]
    source: str = ""
    metadata: Mapping[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        models = tuple(self.models)
        if not models:
            raise ValueError("LpvModel needs at least one operating point")
        for i, m in enumerate(models):
            if not isinstance(m, SecondOrderModel):
                raise TypeError(f"LpvModel: models[{i}] is a {type(m).__name__}, "
                                "not a SecondOrderModel")
            if not math.isfinite(m.operating_point_gauge_pa):
                raise ValueError(f"LpvModel: models[{i}] has no operating point "
                                 "(operating_point_gauge_pa is NaN)")
        ts = models[0].sample_time_s
        for i, m in enumerate(models[1:], start=1):
            if m.sample_time_s != ts:
                raise ValueError(f"LpvModel: models[{i}] has sample_time_s="
                                 f"{m.sample_time_s!r}, models[0] has {ts!r}; all "
                                 "operating points must share one sample time")
            prev = models[i - 1].operating_point_gauge_pa
            if not m.operating_point_gauge_pa > prev:
                raise ValueError(
                    f"LpvModel: operating points must be strictly increasing, "
                    f"models[{i}] is at {m.operating_point_gauge_pa!r} Pa after {prev!r} Pa")
        if not isinstance(self.source, str):
            raise TypeError(f"LpvModel: source must be a string, got {self.source!r}")
        if not isinstance(self.metadata, Mapping):
            raise TypeError(f"LpvModel: metadata must be a mapping, got "
                            f"{type(self.metadata).__name__}")
        object.__setattr__(self, "models", models)
        object.__setattr__(self, "metadata", dict(self.metadata))

    __hash__ = None  # metadata is a dict

    # -- container ---------------------------------------------------------------------------

    def __len__(self) -> int:
        return len(self.models)

    def __iter__(self) -> Iterator[SecondOrderModel]:
        return iter(self.models)

    def __getitem__(self, i: int) -> SecondOrderModel:
        return self.models[i]

    @property
    def sample_time_s(self) -> float:
        return self.models[0].sample_time_s

    @property
    def operating_points_gauge_pa(self) -> np.ndarray:
        return np.array([m.operating_point_gauge_pa for m in self.models])

    # -- scheduling ----------------------------------------------------------------------------

    def _bracket(self, p_gauge_pa: float) -> tuple[int, int, float]:
        p = _finite_float("p_gauge_pa", p_gauge_pa)
        return bracket([m.operating_point_gauge_pa for m in self.models], p)

    def weights(self, p_gauge_pa: float) -> np.ndarray:
        """Convex interpolation weights over the design points for pressure p (section 4.3).

        Inside the range, the two neighbours p_i <= p < p_{i+1} get
        :math:`w_{i+1} = (p - p_i)/(p_{i+1} - p_i)` and :math:`w_i = 1 - w_{i+1}`: the
        paper's rule, "the difference between the reference pressure and 3 bar multiplied
        by the parameters for the 2 bar controller", so 2.6 bar gives 40 % of the 2 bar and
        60 % of the 3 bar controller. (The paper's worked example says the opposite, 60 %
        of the 2 bar controller at 2.6 bar; that would jump at every design point, so it
        is taken as a slip.) At a design point and outside the range the weights are
        one-hot (the end controllers below the first and above the last point).
        Non-negative, sum 1, continuous in p.

        Raises ValueError for a non-finite p (a NaN measurement must not pick a controller).
        """
        i, j, w_j = self._bracket(p_gauge_pa)
        w = np.zeros(len(self.models))
        w[i] = 1.0 - w_j
        w[j] += w_j
        return w

    def _interp(self, values: Sequence[float], p_gauge_pa: float) -> float:
        i, j, w_j = self._bracket(p_gauge_pa)
        if i == j or w_j == 0.0:
            return float(values[i])
        return float((1.0 - w_j) * values[i] + w_j * values[j])

    def at(self, p_gauge_pa: float) -> SecondOrderModel:
        """The Eq. 3 model at pressure p: theta interpolated with :meth:`weights`.

        Exactly the design model at a design point; the end model outside the range (its
        ``operating_point_gauge_pa`` is then the clamped pressure, the point it was
        identified at). Note that interpolating theta does not interpolate poles or gains.
        """
        i, j, w_j = self._bracket(p_gauge_pa)
        if i == j or w_j == 0.0:
            return self.models[i]
        theta = [(1.0 - w_j) * self.models[i].theta[k] + w_j * self.models[j].theta[k]
                 for k in range(4)]
        return SecondOrderModel(*theta, sample_time_s=self.sample_time_s,
                                operating_point_gauge_pa=float(p_gauge_pa))

    def scheduling_functions(self) -> SchedulingFunctions:
        """alpha1(p) = theta3(p), alpha2(p) = theta2(p) (section 3.3) and every theta_i(p).

        Each callable takes a pressure in Pa gauge (number or array) and returns the
        piecewise-linear interpolation of the design values, held constant outside the
        range; the same arithmetic as :meth:`at`.
        """
        columns = [tuple(m.theta[k] for m in self.models) for k in range(4)]

        def make(values: tuple[float, ...]) -> Callable[[Any], Any]:
            def f(p_gauge_pa):
                if np.ndim(p_gauge_pa) == 0:
                    return self._interp(values, p_gauge_pa)
                arr = np.asarray(p_gauge_pa, dtype=float)
                return np.array([self._interp(values, x) for x in arr.ravel()]).reshape(
                    arr.shape)
            return f

        t1, t2, t3, t4 = (make(c) for c in columns)
        return SchedulingFunctions(alpha1=t3, alpha2=t2, theta1=t1, theta2=t2, theta3=t3,
                                   theta4=t4)

    # -- reports -------------------------------------------------------------------------------

    def ratio_table(self) -> RatioTable:
        """theta1/theta3 and theta4/theta3 per point (the paper reads -0.0078 and -0.48)."""
        ratios = [eq4_ratios(m) for m in self.models]
        return RatioTable(
            operating_points_gauge_pa=tuple(m.operating_point_gauge_pa for m in self.models),
            theta1_per_theta3=tuple(r[0] for r in ratios),
            theta4_per_theta3=tuple(r[1] for r in ratios))

    def comparison_table(self, other: "LpvModel | None" = None,
                         labels: tuple[str, str] | None = None) -> list[dict[str, Any]]:
        """Rows for reports: per operating point, this model then ``other`` at that point.

        Points are the union of both models' design points; a model evaluated away from
        its design points is interpolated with :meth:`at` (``"interpolated": True``). Each
        row: ``model`` (label), ``operating_point_gauge_bar``, ``theta1..theta4``,
        ``poles`` (tuple of complex), ``dc_gain``, ``dc_gain_condition``,
        ``time_constants_s``, ``interpolated``.
        """
        if labels is None:
            first = self.source or "model"
            second = (other.source or "other") if other is not None else ""
            if second == first:
                second += " (2)"
            labels = (first, second)
        models = [(labels[0], self)] + ([(labels[1], other)] if other is not None else [])
        points = sorted({m.operating_point_gauge_pa for _, lpv in models for m in lpv})
        rows = []
        for p in points:
            for label, lpv in models:
                design = p in {m.operating_point_gauge_pa for m in lpv}
                m = lpv.at(p)
                rows.append({
                    "model": label,
                    "operating_point_gauge_bar": p / PA_PER_BAR,
                    "theta1": m.theta1, "theta2": m.theta2,
                    "theta3": m.theta3, "theta4": m.theta4,
                    "poles": tuple(complex(z) for z in m.poles),
                    "dc_gain": m.dc_gain,
                    "dc_gain_condition": m.dc_gain_condition,
                    "time_constants_s": m.time_constants_s,
                    "interpolated": not design,
                })
        return rows

    def comparison_markdown(self, other: "LpvModel | None" = None,
                            labels: tuple[str, str] | None = None) -> str:
        """:meth:`comparison_table` as a Markdown table (6 significant digits)."""
        lines = ["| point | model | theta1 | theta2 | theta3 | theta4 | poles | DC gain "
                 "| DC cond. | time constants (s) |",
                 "|---|---|---|---|---|---|---|---|---|---|"]
        for r in self.comparison_table(other, labels):
            poles = ", ".join(_fmt_complex(z) for z in r["poles"])
            taus = ", ".join("-" if math.isnan(t) else f"{t:.4g}"
                             for t in r["time_constants_s"])
            star = " (interp.)" if r["interpolated"] else ""
            lines.append(
                f"| {r['operating_point_gauge_bar']:g} bar | {r['model']}{star} | "
                f"{r['theta1']:.6g} | {r['theta2']:.6g} | {r['theta3']:.6g} | "
                f"{r['theta4']:.6g} | {poles} | {r['dc_gain']:.4g} | "
                f"{r['dc_gain_condition']:.3g} | {taus} |")
        return "\n".join(lines) + "\n"

    def to_markdown(self, float_format: str = ".6g") -> str:
        """A Table-1-like Markdown table (``float_format`` per coefficient; "r" for repr)."""
        def fmt(v: float) -> str:
            return repr(v) if float_format == "r" else format(v, float_format)
        lines = ["| Reference Pressure | theta1 | theta2/alpha2 | theta3/alpha1 | theta4 |",
                 "|---|---|---|---|---|"]
        for m in self.models:
            lines.append(f"| {_fmt_bar(m.operating_point_gauge_pa)} | "
                         + " | ".join(fmt(v) for v in m.theta) + " |")
        return "\n".join(lines) + "\n"


# --------------------------------------------------------------------------------------
# Validation against data


def nrmse_fit_percent(y, y_hat) -> float:
    """Normalised fit in percent: :math:`100 (1 - \\|y - \\hat y\\| / \\|y - \\bar y\\|)`.

    The System Identification Toolbox "fit" (100 = perfect, 0 = no better than the mean of
    y, negative = worse). ``y`` and ``y_hat`` must be 1-D, of the same length (>= 2) and
    finite; a constant ``y`` makes the fit undefined (ValueError).
    """
    y = np.asarray(y, dtype=float)
    y_hat = np.asarray(y_hat, dtype=float)
    if y.ndim != 1 or y_hat.ndim != 1:
        raise ValueError(f"nrmse_fit_percent: y and y_hat must be 1-D, got shapes "
                         f"{y.shape} and {y_hat.shape}")
    if y.shape != y_hat.shape:
        raise ValueError(f"nrmse_fit_percent: y and y_hat differ in length: {y.shape[0]} "
                         f"and {y_hat.shape[0]}")
    if y.shape[0] < 2:
        raise ValueError("nrmse_fit_percent: need at least 2 samples")
    if not (np.all(np.isfinite(y)) and np.all(np.isfinite(y_hat))):
        raise ValueError("nrmse_fit_percent: y and y_hat must be finite")
    spread = float(np.linalg.norm(y - np.mean(y)))
    if spread == 0.0:
        raise ValueError("nrmse_fit_percent: y is constant, the fit is undefined")
    return 100.0 * (1.0 - float(np.linalg.norm(y - y_hat)) / spread)


# --------------------------------------------------------------------------------------
# Files


class LpvFormatError(ValueError):
    """An LPV file is malformed; the message names the file and the key."""

    def __init__(self, origin: str, key: str, message: str):
        super().__init__(f"{origin}: key '{key}': {message}")
        self.origin = origin
        self.key = key


def _yaml_float(x: float) -> str:
    """repr(x) written so that any YAML 1.1 loader reads a float (exact round trip)."""
    if math.isnan(x):
        return ".nan"
    if math.isinf(x):
        return ".inf" if x > 0 else "-.inf"
    text = repr(float(x))
    if "e" in text and "." not in text:
        text = text.replace("e", ".0e", 1)
    return text


def _yaml_str(s: str) -> str:
    import json
    return json.dumps(s, ensure_ascii=False)  # a JSON string is a YAML double-quoted scalar


def _plain(value: Any, key: str) -> Any:
    """Metadata converted to YAML-safe builtins (numpy scalars/arrays, tuples)."""
    if isinstance(value, Mapping):
        return {str(k): _plain(v, f"{key}.{k}") for k, v in value.items()}
    if isinstance(value, np.ndarray):
        return _plain(value.tolist(), key)
    if isinstance(value, (list, tuple)):
        return [_plain(v, f"{key}[{i}]") for i, v in enumerate(value)]
    if isinstance(value, np.generic):
        return _plain(value.item(), key)
    if value is None or isinstance(value, (bool, int, float, str)):
        return value
    raise TypeError(f"metadata key '{key}': cannot write a {type(value).__name__} "
                    "(use numbers, strings, booleans, lists and mappings)")


def _header_lines(header: str | None) -> list[str]:
    if not header:
        return []
    return [("# " + line).rstrip() for line in header.splitlines()]


def dump_lpv(model: LpvModel, header: str | None = None) -> str:
    """The YAML text of ``model`` (every float as ``repr``: loads back bit-exact).

    The operating point is written in bar (``operating_point_gauge_bar``) when
    ``bar * 1e5`` gives back the stored Pa value exactly, otherwise in Pa
    (``operating_point_gauge_pa``). ``header`` becomes leading comment lines.
    """
    import yaml

    if not isinstance(model, LpvModel):
        raise TypeError(f"dump_lpv: expected an LpvModel, got {type(model).__name__}")
    lines = _header_lines(header)
    lines += [
        "lpv_model:",
        f"  source: {_yaml_str(model.source)}",
        f"  sample_time_s: {_yaml_float(model.sample_time_s)}",
        f"  input: {{name: {INPUT_SIGNAL['name']}, unit: {_yaml_str(INPUT_SIGNAL['unit'])}}}",
        f"  output: {{name: {OUTPUT_SIGNAL['name']}, unit: {OUTPUT_SIGNAL['unit']}}}",
        "  operating_points:",
    ]
    for m in model.models:
        p_pa = m.operating_point_gauge_pa
        p_bar = p_pa / PA_PER_BAR
        if p_bar * PA_PER_BAR == p_pa:
            lines.append(f"    - operating_point_gauge_bar: {_yaml_float(p_bar)}")
        else:
            lines.append(f"    - operating_point_gauge_pa: {_yaml_float(p_pa)}")
        for name in _THETA_NAMES:
            lines.append(f"      {name}: {_yaml_float(getattr(m, name))}")
    meta = _plain(model.metadata, "metadata")
    if meta:
        text = yaml.safe_dump(meta, default_flow_style=False, sort_keys=False,
                              allow_unicode=True, width=1 << 30)
        lines.append("  metadata:")
        lines += ["    " + line for line in text.rstrip("\n").splitlines()]
    else:
        lines.append("  metadata: {}")
    return "\n".join(lines) + "\n"


def save_lpv(model: LpvModel, path, header: str | None = None) -> Path:
    """Write ``model`` to ``path`` atomically; returns the path.

    The text is produced first, then written to a temporary file in the same directory,
    flushed and fsync'ed, and moved over ``path`` with ``os.replace``: readers see the old
    file or the new one, never a part, and a failure at any stage leaves the previous
    file untouched and no temporary file behind. The new file keeps the mode of the file
    it replaces (0644 for a new one): :func:`~airbrake_ros.system.atomic_file.
    write_text_atomically`.
    """
    return write_text_atomically(path, dump_lpv(model, header=header))


def _check_keys(origin: str, key: str, mapping: Mapping, required: Sequence[str],
                optional: Sequence[str] = ()) -> None:
    known = list(required) + list(optional)
    for name in mapping:
        if name not in known:
            close = difflib.get_close_matches(str(name), known, n=1, cutoff=0.6)
            hint = f" (did you mean '{close[0]}'?)" if close else ""
            raise LpvFormatError(origin, f"{key}.{name}" if key else str(name),
                                 f"unknown key{hint}; known keys: " + ", ".join(known))
    for name in required:
        if name not in mapping:
            raise LpvFormatError(origin, f"{key}.{name}" if key else name, "missing")


def _number(origin: str, key: str, value: Any) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise LpvFormatError(origin, key, f"expected a number, got {value!r}")
    value = float(value)
    if not math.isfinite(value):
        raise LpvFormatError(origin, key, f"must be finite, got {value!r}")
    return value


def parse_lpv(text: str, origin: str = "<string>") -> LpvModel:
    """An :class:`LpvModel` from the YAML text of an LPV file (``origin`` names it in errors)."""
    import yaml

    from airbrake_ros.core.parameters import _yaml_load  # reads 7.0e5 as ROS does

    try:
        doc = _yaml_load(text)
    except yaml.YAMLError as exc:
        raise LpvFormatError(origin, "lpv_model", f"not valid YAML: {exc}") from None
    if not isinstance(doc, Mapping):
        raise LpvFormatError(origin, "lpv_model", "missing (the file is not a mapping "
                             "with a top-level 'lpv_model' key)")
    _check_keys(origin, "", doc, ["lpv_model"])
    top = doc["lpv_model"]
    if not isinstance(top, Mapping):
        raise LpvFormatError(origin, "lpv_model", f"expected a mapping, got {top!r}")
    _check_keys(origin, "lpv_model", top,
                ["source", "sample_time_s", "input", "output", "operating_points"],
                ["metadata"])
    source = top["source"]
    if not isinstance(source, str):
        raise LpvFormatError(origin, "lpv_model.source", f"expected a string, got {source!r}")
    ts = _number(origin, "lpv_model.sample_time_s", top["sample_time_s"])
    if ts <= 0.0:
        raise LpvFormatError(origin, "lpv_model.sample_time_s", f"must be > 0, got {ts!r}")
    for name, expected in (("input", INPUT_SIGNAL), ("output", OUTPUT_SIGNAL)):
        key = f"lpv_model.{name}"
        signal = top[name]
        if not isinstance(signal, Mapping):
            raise LpvFormatError(origin, key, f"expected a mapping, got {signal!r}")
        _check_keys(origin, key, signal, ["name", "unit"])
        for sub in ("name", "unit"):
            if str(signal[sub]) != expected[sub]:
                raise LpvFormatError(
                    origin, f"{key}.{sub}", f"must be {expected[sub]!r}, got "
                    f"{signal[sub]!r} (the core's models map u (1) to the chamber "
                    "pressure deviation in bar)")
    points = top["operating_points"]
    if not isinstance(points, list) or not points:
        raise LpvFormatError(origin, "lpv_model.operating_points",
                             f"expected a non-empty list, got {points!r}")
    models = []
    for i, entry in enumerate(points):
        key = f"lpv_model.operating_points[{i}]"
        if not isinstance(entry, Mapping):
            raise LpvFormatError(origin, key, f"expected a mapping, got {entry!r}")
        has_bar = "operating_point_gauge_bar" in entry
        has_pa = "operating_point_gauge_pa" in entry
        if has_bar == has_pa:
            raise LpvFormatError(origin, f"{key}.operating_point_gauge_bar",
                                 "give exactly one of operating_point_gauge_bar and "
                                 "operating_point_gauge_pa" + (", not both" if has_bar
                                                               else " (missing)"))
        op_key = "operating_point_gauge_bar" if has_bar else "operating_point_gauge_pa"
        _check_keys(origin, key, entry, [op_key, *_THETA_NAMES])
        op = _number(origin, f"{key}.{op_key}", entry[op_key])
        p_pa = op * PA_PER_BAR if has_bar else op
        if models and not p_pa > models[-1].operating_point_gauge_pa:
            raise LpvFormatError(
                origin, f"{key}.{op_key}", "operating points must be strictly increasing: "
                f"{p_pa / PA_PER_BAR!r} bar after "
                f"{models[-1].operating_point_gauge_pa / PA_PER_BAR!r} bar")
        theta = [_number(origin, f"{key}.{name}", entry[name]) for name in _THETA_NAMES]
        models.append(SecondOrderModel(*theta, sample_time_s=ts,
                                       operating_point_gauge_pa=p_pa))
    metadata = top.get("metadata")
    if metadata is None:
        metadata = {}
    if not isinstance(metadata, Mapping):
        raise LpvFormatError(origin, "lpv_model.metadata",
                             f"expected a mapping, got {metadata!r}")
    return LpvModel(tuple(models), source=source, metadata=metadata)


def load_lpv(path) -> LpvModel:
    """An :class:`LpvModel` from an LPV file (the paper's preset or an identified model).

    Raises :class:`LpvFormatError` (a ValueError) naming the file and the key for a
    missing or unknown key, a wrong type, a non-finite number or non-increasing points.
    """
    path = Path(path)
    with open(path, encoding="utf-8") as stream:
        text = stream.read()
    return parse_lpv(text, origin=str(path))


def load_paper_lpv() -> LpvModel:
    """The paper's Table 1 preset, ``config/lpv_paper.yaml``."""
    from airbrake_ros.system import config as config_files
    return load_lpv(config_files.path("lpv_paper.yaml"))
