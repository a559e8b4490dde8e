"""The one discrete-time state-space model type of the package.

Every linear model, from identification (paper section 3.2) through the LPV model
(section 3.3) to the Kalman filter (section 4.2) and the MPC (section 4.1), is a
:class:`StateSpaceModel`: a single-input realisation sampled at :math:`T_s`,

.. math::

    x(k+1) = A x(k) + B u(k), \\qquad y(k) = C x(k) + D u(k),

with A (n x n), B (n x 1), C (m x n) and D (m x 1). The plant models have one output
(m = 1) and no feed-through (D = 0), as the paper's Eq. 5; the lifted model of the
multirate q-Markov identification has the K fast outputs of one PRBS hold as its m
outputs. The second-order transfer function of Eq. 3 and its Eq. 5 realisation are
:class:`~airbrake_ros.core.models.second_order.SecondOrderModel`, which converts to and
from this type.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

__all__ = ["StateSpaceModel"]


def _read_only(name: str, value: np.ndarray) -> np.ndarray:
    if not np.all(np.isfinite(value)):
        raise ValueError(f"model matrix {name} has non-finite entries: {value}")
    value.flags.writeable = False
    return value


def _matrices(a: Any, b: Any, c: Any, d: Any) -> tuple[np.ndarray, ...]:
    """(A, B, C, D) as float copies of shapes (n, n), (n, 1), (m, n), (m, 1)."""
    a = np.array(a, dtype=float, ndmin=2)
    n = a.shape[0]
    if a.ndim != 2 or a.shape != (n, n) or n < 1:
        raise ValueError(f"model matrix A must be square, got shape {a.shape}")
    b = np.array(b, dtype=float)
    if b.size != n or b.ndim > 2 or (b.ndim == 2 and b.shape[1] != 1):
        raise ValueError(f"model matrix B must be ({n}, 1) for a single input, "
                         f"got shape {b.shape}")
    c = np.array(c, dtype=float)
    if c.ndim > 2 or c.size == 0 or c.shape[-1] != n or (c.ndim == 1 and c.size != n):
        raise ValueError(f"model matrix C must be (m, {n}) for m outputs (a flat "
                         f"sequence of {n} values is one output), got shape {c.shape}")
    c = c.reshape(-1, n)
    m = c.shape[0]
    if d is None:
        d = np.zeros((m, 1))
    d = np.array(d, dtype=float)
    if d.size != m or d.ndim > 2 or (d.ndim == 2 and d.shape[1] != 1):
        raise ValueError(f"model matrix D must be ({m}, 1) for {m} output(s) and a single "
                         f"input, got shape {d.shape}")
    return a, b.reshape(n, 1), c, d.reshape(m, 1)


@dataclass(frozen=True, eq=False)
class StateSpaceModel:
    """Discrete-time state-space model with one input.

    .. math::

        x(k+1) = A x(k) + B u(k), \\qquad y(k) = C x(k) + D u(k)

    Parameters
    ----------
    A : array_like, shape (n, n)
        State matrix.
    B : array_like, shape (n, 1) or (n,)
        Input matrix; a flat sequence is the column.
    C : array_like, shape (m, n) or (n,)
        Output matrix; a flat sequence is one output row.
    D : array_like, shape (m, 1), optional
        Direct feed-through; zero when not given (strictly proper, as Eq. 3 and Eq. 5).
    sample_time_s : float
        Sample time :math:`T_s` in seconds, > 0 (0.01 s in the paper); NaN for a
        realisation whose rate is not known yet (the q-Markov Cover of the lifted loop).

    Raises
    ------
    ValueError
        A matrix has the wrong shape (the message names it) or a non-finite entry, or the
        sample time is neither > 0 nor NaN.

    Notes
    -----
    The matrices are stored as read-only float copies: a model does not change once
    built, whoever else holds the arrays it was made from.
    """

    A: np.ndarray
    B: np.ndarray
    C: np.ndarray
    D: np.ndarray | None = None
    sample_time_s: float = 0.01

    def __post_init__(self) -> None:
        matrices = _matrices(self.A, self.B, self.C, self.D)
        for name, value in zip("ABCD", matrices):
            object.__setattr__(self, name, _read_only(name, value))
        ts = float(self.sample_time_s)
        if not (math.isnan(ts) or (math.isfinite(ts) and ts > 0.0)):
            raise ValueError(f"sample_time_s must be > 0 (or NaN: not known), got "
                             f"{self.sample_time_s!r}")
        object.__setattr__(self, "sample_time_s", ts)

    @property
    def order(self) -> int:
        """The state dimension n."""
        return self.A.shape[0]

    @property
    def outputs(self) -> int:
        """The number of outputs m (1 for a SISO model)."""
        return self.C.shape[0]

    @property
    def is_strictly_proper(self) -> bool:
        """D = 0: y(k) does not depend on u(k)."""
        return not np.any(self.D)

    @property
    def poles(self) -> np.ndarray:
        """Eigenvalues of A (complex array)."""
        return np.linalg.eigvals(self.A)

    def markov(self, count: int) -> np.ndarray:
        """Markov parameters :math:`h_0 = D`, :math:`h_i = C A^{i-1} B` (i >= 1).

        Returns
        -------
        ndarray, shape (count, m)
            Row i is the response at sample i to a unit pulse at sample 0.
        """
        out = np.empty((count, self.outputs))
        if count == 0:
            return out
        out[0] = self.D[:, 0]
        x = self.B[:, 0].copy()
        for i in range(1, count):
            out[i] = self.C @ x
            x = self.A @ x
        return out

    def transfer_function(self) -> tuple[np.ndarray, np.ndarray]:
        """(num, den) of the first output, in descending powers of z.

        :math:`G(z) = C (zI - A)^{-1} B + D`, both polynomials of length n + 1.
        """
        from scipy.signal import ss2tf
        num, den = ss2tf(self.A, self.B, self.C, self.D)
        return np.asarray(num[0], dtype=float), np.asarray(den, dtype=float)

    def frequency_response(self, z: np.ndarray) -> np.ndarray:
        """:math:`G(z) = C (zI - A)^{-1} B + D` at the points ``z``.

        Returns
        -------
        ndarray, shape (len(z), m)
            Complex; raises ``numpy.linalg.LinAlgError`` when a point is a pole.
        """
        n = self.order
        z = np.asarray(z, dtype=complex)
        resolvent = z[:, None, None] * np.eye(n)[None] - self.A[None]
        x = np.linalg.solve(resolvent,
                            np.broadcast_to(self.B.astype(complex), (z.size, n, 1)))
        return (self.C[None] @ x)[:, :, 0] + self.D[None, :, 0]
