"""The NRMSE fit of the identification's validation (airbrake_ros.core.ident.fit)."""

import math

import numpy as np
import pytest

from airbrake_ros.core.ident.fit import nrmse_fit_percent


def test_nrmse_fit_percent():
    y = np.array([0.0, 1.0, 2.0, 3.0])
    assert nrmse_fit_percent(y, y) == 100.0
    assert nrmse_fit_percent(y, np.full(4, y.mean())) == pytest.approx(0.0, abs=1e-12)
    y_hat = y + np.array([0.1, -0.1, 0.1, -0.1])
    expected = 100 * (1 - 0.2 / math.sqrt(5.0))
    assert nrmse_fit_percent(y, y_hat) == pytest.approx(expected, rel=1e-12)
    assert nrmse_fit_percent(y, -y) < 0.0


def test_nrmse_fit_percent_checks_shapes():
    with pytest.raises(ValueError, match="differ in length"):
        nrmse_fit_percent([1.0, 2.0, 3.0], [1.0, 2.0])
    with pytest.raises(ValueError, match="1-D"):
        nrmse_fit_percent(np.ones((3, 1)), np.ones(3))
    with pytest.raises(ValueError, match="constant"):
        nrmse_fit_percent([1.0, 1.0, 1.0], [1.0, 2.0, 3.0])
    with pytest.raises(ValueError, match="finite"):
        nrmse_fit_percent([1.0, math.nan], [1.0, 2.0])
    with pytest.raises(ValueError, match="at least 2"):
        nrmse_fit_percent([1.0], [1.0])
