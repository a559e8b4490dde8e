import math

import pytest

from airbrake_ros.core.parameters import ParameterError, build
from airbrake_ros.core.control.pid import PidController, PidParameters


def make(**kw):
    return PidController(build(PidParameters, kw))


def test_matches_eq1_on_a_hand_computed_sequence():
    # Kp=0.5, Ki=2, Kd=0.001, Ts=0.01, r=1 bar; e = 1, 0.8, 0.5, 0.1
    # u(k) = Kp e(k) + Ki sum(e) Ts + Kd (e(k)-e(k-1))/Ts, with e(-1) = e(0)
    pid = make(kp_per_bar=0.5, ki_per_bar_s=2.0, kd_s_per_bar=0.001, sample_time_s=0.01)
    expected = [0.52, 0.416, 0.266, 0.058]
    for y, u in zip([0.0, 0.2, 0.5, 0.9], expected):
        assert pid.make_step(y, 1.0) == pytest.approx(u, abs=1e-12)


def test_output_is_clamped_and_flagged():
    pid = make(kp_per_bar=10.0)
    out = pid.step(0.0, 5.0)
    assert out.u == 1.0 and out.saturated and out.u_unclamped == pytest.approx(50.0)
    out = pid.step(5.0, 0.0)
    assert out.u == -1.0 and out.saturated


def test_anti_windup_stops_integration_in_saturation():
    pid = make(kp_per_bar=1.0, ki_per_bar_s=5.0)
    for _ in range(500):  # 5 s of a 3 bar error: saturated throughout
        pid.step(0.0, 3.0)
    # the first sample that leaves saturation must not carry 5 s of integral
    out = pid.step(2.9, 3.0)
    assert out.integral < 0.2
    assert out.u < 1.0


def test_integrator_removes_a_constant_offset():
    pid = make(kp_per_bar=0.2, ki_per_bar_s=1.0)
    u = [pid.make_step(0.9, 1.0) for _ in range(100)]
    assert u[-1] > u[0]  # integral keeps growing while the error persists


def test_rejects_non_finite_inputs():
    pid = make()
    with pytest.raises(ValueError, match="finite"):
        pid.step(0.0, math.nan)


@pytest.mark.parametrize("name,value", [("kp_per_bar", -1.0), ("sample_time_s", 0.0),
                                        ("u_max", 2.0)])
def test_bad_gains_name_the_parameter(name, value):
    with pytest.raises(ParameterError, match=name):
        build(PidParameters, {name: value})


def test_clamp_order_is_checked():
    with pytest.raises(ParameterError, match="u_min"):
        build(PidParameters, {"u_min": 0.0, "u_max": 0.0})


def test_integral_separation_freezes_the_sum_outside_the_band():
    pid = make(kp_per_bar=0.1, ki_per_bar_s=1.0, integral_band_bar=0.5)
    for _ in range(100):  # 1 s at 2 bar of error: outside the band, no integration
        out = pid.step(0.0, 2.0)
    assert out.integral == 0.0
    out = pid.step(1.8, 2.0)  # 0.2 bar: inside, integrates again
    assert out.integral == pytest.approx(1.0 * 0.2 * 0.01)
