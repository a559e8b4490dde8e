"""Least-squares ARX estimation, the independent check of the q-Markov Cover result.

The ARX model

.. math::

    y(k) + \\sum_{i=1}^{n_a} a_i\\, y(k-i) = \\sum_{i=0}^{n_b-1} b_i\\, u(k-d-i) + v(k)

is linear in its coefficients, which :func:`arx_least_squares` solves for by least squares
over every sample with a full regressor. For :math:`n_a = n_b = 2`, d = 1 it is the
difference equation of the paper's Eq. 3,
:math:`y(k) = -\\theta_3 y(k-1) - \\theta_4 y(k-2) + \\theta_1 u(k-1) + \\theta_2 u(k-2)`.
The estimate is consistent when v is white (the ARX noise model), also on closed-loop data
where u depends on past y; with coloured output noise it is biased, which is what the
comparison with the covariance method of :mod:`airbrake_ros.core.ident.qmarkov` shows.
"""

from __future__ import annotations

import numpy as np

__all__ = ["arx_least_squares"]


def arx_least_squares(u, y, *, na: int = 2, nb: int = 2,
                      delay: int = 1) -> tuple[np.ndarray, np.ndarray]:
    """Least-squares ARX estimate of :math:`z^{-d} B(z^{-1}) / A(z^{-1})`.

    Parameters
    ----------
    u, y : array_like
        Input and output, 1-D of one length, finite.
    na, nb : int
        Number of output and input coefficients.
    delay : int
        Input delay d in samples (1 for Eq. 3: y(k) does not see u(k)).

    Returns
    -------
    num, den : ndarray
        In descending powers of z, padded to one length. For na = nb = 2, d = 1:
        num = [0, theta1, theta2], den = [1, theta3, theta4] (Eq. 3).

    Raises
    ------
    ValueError
        u and y differ in shape or are not 1-D, contain NaN or inf, or are too short to
        give more equations than coefficients.
    """
    u = np.asarray(u, dtype=float)
    y = np.asarray(y, dtype=float)
    if u.shape != y.shape or u.ndim != 1:
        raise ValueError(f"u and y must be 1-D of one length, got {u.shape} and {y.shape}")
    if not (np.all(np.isfinite(u)) and np.all(np.isfinite(y))):
        raise ValueError("ARX data contain NaN or infinite values")
    order = max(na, delay + nb - 1)
    rows = y.size - order
    if rows < na + nb:
        raise ValueError(f"ARX with na={na}, nb={nb}, delay={delay} needs at least "
                         f"{order + na + nb} samples, got {y.size}")
    regressors = np.empty((rows, na + nb))
    for i in range(1, na + 1):
        regressors[:, i - 1] = -y[order - i:y.size - i]
    for i in range(nb):
        regressors[:, na + i] = u[order - delay - i:u.size - delay - i]
    coefficients = np.linalg.lstsq(regressors, y[order:], rcond=None)[0]
    den = np.zeros(order + 1)
    den[0] = 1.0
    den[1:na + 1] = coefficients[:na]
    num = np.zeros(order + 1)
    num[delay:delay + nb] = coefficients[na:]
    return num, den
