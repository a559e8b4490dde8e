"""How well a model's output reproduces measured data: the NRMSE fit of the validation.

The identification (paper section 3.2) validates each identified Eq. 3 model against the
plant on inputs it was not identified from; the score is the normalised root-mean-square
error fit of the System Identification Toolbox, :func:`nrmse_fit_percent`.
"""

from __future__ import annotations

import numpy as np

__all__ = ["nrmse_fit_percent"]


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
