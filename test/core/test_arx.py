import numpy as np
import pytest
from scipy.signal import lfilter

from airbrake_ros.core.ident.arx import arx_least_squares

THETA_4BAR = (0.01474, 0.01851, -1.9, 0.902)


def test_recovers_eq3_coefficients_from_noise_free_data():
    rng = np.random.default_rng(3)
    u = rng.choice([-1.0, 1.0], size=4000)
    t1, t2, t3, t4 = THETA_4BAR
    y = lfilter([0.0, t1, t2], [1.0, t3, t4], u)
    num, den = arx_least_squares(u, y)
    assert num[0] == 0.0 and den[0] == 1.0  # one sample of delay, monic
    np.testing.assert_allclose((num[1], num[2], den[1], den[2]), THETA_4BAR, rtol=1e-8)


def test_bad_input():
    with pytest.raises(ValueError, match="one length"):
        arx_least_squares(np.zeros(20), np.zeros(21))
    with pytest.raises(ValueError, match="NaN"):
        arx_least_squares(np.full(20, np.nan), np.zeros(20))
