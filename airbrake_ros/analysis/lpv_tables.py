"""Markdown tables of LPV models for the reports: Table 1 style, Eq. 4 ratios, comparisons.

The numbers come from :mod:`airbrake_ros.core.models.lpv` (:meth:`LpvModel.ratio_table`,
:meth:`LpvModel.comparison_table`); this module only prints them.
"""

from __future__ import annotations

import math

from airbrake_ros.core.models.lpv import (
    EQ4_THETA1_PER_THETA3,
    EQ4_THETA4_PER_THETA3,
    LpvModel,
    RatioTable,
)
from airbrake_ros.core.units import PA_PER_BAR

__all__ = ["coefficients_markdown", "ratio_markdown", "comparison_markdown"]


def _bar(p_pa: float) -> str:
    return f"{p_pa / PA_PER_BAR:g} bar"


def _complex(p: complex) -> str:
    if p.imag == 0.0:
        return f"{p.real:.4f}"
    sign = "+" if p.imag > 0 else "-"
    return f"{p.real:.4f}{sign}{abs(p.imag):.4f}j"


def coefficients_markdown(model: LpvModel, float_format: str = ".6g") -> str:
    """A Table-1-like Markdown table (``float_format`` per coefficient; "r" for repr)."""
    def fmt(v: float) -> str:
        return repr(v) if float_format == "r" else format(v, float_format)
    lines = ["| Reference Pressure | theta1 | theta2/alpha2 | theta3/alpha1 | theta4 |",
             "|---|---|---|---|---|"]
    for m in model.models:
        lines.append(f"| {_bar(m.operating_point_gauge_pa)} | "
                     + " | ".join(fmt(v) for v in m.theta) + " |")
    return "\n".join(lines) + "\n"


def ratio_markdown(table: RatioTable) -> str:
    """The Eq. 4 ratios per point, their mean and spread, and the paper's constants."""
    lines = ["| operating point | theta1/theta3 | theta4/theta3 |", "|---|---|---|"]
    for p, r1, r4 in zip(table.operating_points_gauge_pa, table.theta1_per_theta3,
                         table.theta4_per_theta3):
        lines.append(f"| {_bar(p)} | {r1:.5f} | {r4:.4f} |")
    lines.append(f"| mean | {table.mean_theta1_per_theta3:.5f} | "
                 f"{table.mean_theta4_per_theta3:.4f} |")
    lines.append(f"| spread (max - min) | {table.spread_theta1_per_theta3:.2e} | "
                 f"{table.spread_theta4_per_theta3:.2e} |")
    lines.append(f"| paper (Eq. 4) | {EQ4_THETA1_PER_THETA3} | {EQ4_THETA4_PER_THETA3} |")
    return "\n".join(lines) + "\n"


def comparison_markdown(model: LpvModel, other: LpvModel | None = None,
                        labels: tuple[str, str] | None = None) -> str:
    """:meth:`LpvModel.comparison_table` as a Markdown table (6 significant digits)."""
    lines = ["| point | model | theta1 | theta2 | theta3 | theta4 | poles | DC gain "
             "| DC cond. | time constants (s) |",
             "|---|---|---|---|---|---|---|---|---|---|"]
    for r in model.comparison_table(other, labels):
        poles = ", ".join(_complex(z) for z in r["poles"])
        taus = ", ".join("-" if math.isnan(t) else f"{t:.4g}"
                         for t in r["time_constants_s"])
        star = " (interp.)" if r["interpolated"] else ""
        lines.append(
            f"| {r['operating_point_gauge_bar']:g} bar | {r['model']}{star} | "
            f"{r['theta1']:.6g} | {r['theta2']:.6g} | {r['theta3']:.6g} | "
            f"{r['theta4']:.6g} | {poles} | {r['dc_gain']:.4g} | "
            f"{r['dc_gain_condition']:.3g} | {taus} |")
    return "\n".join(lines) + "\n"
