"""Least-squares ARX estimate of the paper's Eq. 3, an independent check of q-Markov.

With G(z) = (theta1 z + theta2) / (z^2 + theta3 z + theta4), the difference equation is

    y(k) = -theta3 y(k-1) - theta4 y(k-2) + theta1 u(k-1) + theta2 u(k-2) + v(k),

linear in theta, solved by least squares over all k >= 2. It is consistent when v is
white (the ARX noise model), also on closed-loop data where u depends on past y; with
coloured output noise it is biased, which is what the comparison with the covariance
method shows.
"""

from __future__ import annotations

import numpy as np


def arx2(u, y) -> tuple[float, float, float, float]:
    """(theta1, theta2, theta3, theta4) of Eq. 3 from input u and output y (same length)."""
    u = np.asarray(u, dtype=float)
    y = np.asarray(y, dtype=float)
    if u.shape != y.shape or u.ndim != 1:
        raise ValueError(f"u and y must be 1-D of one length, got {u.shape} and {y.shape}")
    if u.size < 10:
        raise ValueError(f"ARX needs at least 10 samples, got {u.size}")
    if not (np.all(np.isfinite(u)) and np.all(np.isfinite(y))):
        raise ValueError("ARX data contain NaN or infinite values")
    regressors = np.column_stack([u[1:-1], u[:-2], -y[1:-1], -y[:-2]])
    theta, *_ = np.linalg.lstsq(regressors, y[2:], rcond=None)
    return tuple(float(v) for v in theta)
