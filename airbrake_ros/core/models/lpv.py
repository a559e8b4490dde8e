"""The LPV model of the paper's sections 3.2-3.3: second-order models scheduled on pressure.

Section 3.2 identifies, at each target (operating) pressure, the second-order transfer
function of Eq. 3 (:class:`~airbrake_ros.core.models.second_order.SecondOrderModel`)
with the coefficients of Table 1 at 2, 3 and 4 bar. Observing
:math:`\\theta_1 \\approx -0.0078\\,\\theta_3` and
:math:`\\theta_4 \\approx -0.48\\,\\theta_3`, it simplifies this to two scheduling
parameters :math:`\\alpha_1 = \\theta_3`, :math:`\\alpha_2 = \\theta_2` (Eq. 4,
:func:`simplified`):

.. math::

    G_P(z) = \\frac{-0.0078\\,\\alpha_1 z + \\alpha_2}{z^2 + \\alpha_1 z - 0.48\\,\\alpha_1}

and section 3.3 writes it in the controllable canonical state-space form (Eq. 5):

.. math::

    A = \\begin{bmatrix} -\\alpha_1 & 0.48\\,\\alpha_1 \\\\ 1 & 0 \\end{bmatrix},\\quad
    B = \\begin{bmatrix} 1 \\\\ 0 \\end{bmatrix},\\quad
    C = \\begin{bmatrix} -0.0078\\,\\alpha_1 & \\alpha_2 \\end{bmatrix},\\quad D = 0,

the realisation :meth:`~airbrake_ros.core.models.second_order.SecondOrderModel.
to_state_space` gives for every Eq. 3 model. Section 4.3 schedules the controllers by
convex interpolation between the design points according to the (reference) pressure,
holding the end points outside the range: :func:`bracket`, :meth:`LpvModel.weights`.

Caution, from the paper's README: the models are nearly integrating, so
:math:`1 + \\theta_3 + \\theta_4` is of the order of the rounding of the printed digits; DC
gains computed from Table 1 are meaningless in sign and size (``dc_gain_condition``), and
the Eq. 4 simplification moves poles and gains a lot.

The LPV file format (YAML) is :mod:`airbrake_ros.system.lpv_file`, the Markdown tables
of the reports :mod:`airbrake_ros.analysis.lpv_tables`.
"""

from __future__ import annotations

import bisect
import math
from dataclasses import dataclass, field
from typing import Any, Callable, Iterator, Mapping, NamedTuple, Sequence

import numpy as np

from airbrake_ros.core.models.second_order import SecondOrderModel, finite_float
from airbrake_ros.core.units import PA_PER_BAR

#: Eq. 4: theta1 ~ -0.0078 theta3 (paper section 3.2).
EQ4_THETA1_PER_THETA3 = -0.0078
#: Eq. 4: theta4 ~ -0.48 theta3 (paper section 3.2).
EQ4_THETA4_PER_THETA3 = -0.48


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
    r1 = finite_float("theta1_per_theta3", theta1_per_theta3)
    r4 = finite_float("theta4_per_theta3", theta4_per_theta3)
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
        p = finite_float("p_gauge_pa", p_gauge_pa)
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
