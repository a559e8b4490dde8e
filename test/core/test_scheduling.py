"""Gain scheduling (paper section 4.3): weights, blending, bumpless switching, statuses."""

import math

import numpy as np
import pytest

from airbrake_ros.core.control.kalman import KalmanFilter, KalmanParameters
from airbrake_ros.core.control.mpc import (
    STATUS_ERROR,
    STATUS_FALLBACK,
    STATUS_OK,
    MpcController,
    MpcParameters,
)
from airbrake_ros.core.control.scheduling import (
    STATUS_INACTIVE,
    ControllerDesign,
    GainScheduledMpc,
    SchedulingParameters,
    interpolation_weights,
    nearest_weights,
)
from airbrake_ros.core.models.statespace import StateSpaceModel
from airbrake_ros.core.parameters import ParameterError, build


def gain_scheduled(*args, **kwargs):
    """The controller for this file's linear test plant, which has no PWM dead band."""
    kwargs.setdefault("pwm_deadband", None)
    return GainScheduledMpc(*args, **kwargs)



def tf2ss(b1, b2, a1, a2):
    return (np.array([[-a1, -a2], [1.0, 0.0]]), np.array([[1.0], [0.0]]),
            np.array([[b1, b2]]))


A4, B4, C4 = tf2ss(0.01474, 0.01851, -1.9, 0.902)  # Table 1, 4 bar
DC4 = (C4 @ np.linalg.solve(np.eye(2) - A4, B4)).item()  # 16.6 bar per unit command
POINTS = (2.0, 3.0, 4.0)
GAINS = {2.0: 0.6, 3.0: 1.0, 4.0: 1 / 0.6}  # the design models differ in gain


def designs(mpc_kw=None, kalman_kw=None, per_point=None):
    """Three design points; each model is the 4 bar model with its own gain, u_op its
    steady command at the design point (so each is a different local linearisation)."""
    out = []
    for p in POINTS:
        g = GAINS[p]
        kw = dict(mpc_kw or {}) | dict((per_point or {}).get(p, {}))
        out.append(ControllerDesign(p, StateSpaceModel(A4, B4, C4 * g),
                                    build(MpcParameters, kw),
                                    build(KalmanParameters, kalman_kw or {}), p / (DC4 * g)))
    return out


def run(gs, reference, steps, y0=2.0, plant_gain=1.0, scheduling=None):
    """Closed loop on the 4 bar plant (gain scaled) from rest at y0."""
    b = B4 * plant_gain
    dc = DC4 * plant_gain
    x = np.linalg.solve(np.eye(2) - A4, b) * (y0 / dc)
    gs.reset(y_measured=y0, u_applied=y0 / dc)
    ys, us, rs, results = [], [], [], []
    for k in range(steps):
        r = reference(k)
        y = (C4 @ x).item()
        res = gs.step(y, r, None if scheduling is None else scheduling(k))
        x = A4 @ x + b * res.u
        ys.append(y)
        us.append(res.u)
        rs.append(r)
        results.append(res)
    return np.array(ys), np.array(us), np.array(rs), results


# ---------------------------------------------------------------------------- weights

def test_weights_follow_the_papers_example_and_rules():
    # the rule of section 4.3 ("the difference between the reference pressure and 3 bar
    # multiplied by the parameters for the 2 bar controller"): 2.6 bar -> 40 % / 60 %.
    # (The paper's worked example states the reverse, which would jump at 2 and 3 bar.)
    assert interpolation_weights(POINTS, 2.6) == pytest.approx((0.4, 0.6, 0.0))
    assert interpolation_weights(POINTS, 3.25) == pytest.approx((0.0, 0.75, 0.25))
    assert interpolation_weights(POINTS, 2.0) == (1.0, 0.0, 0.0)
    assert interpolation_weights(POINTS, 3.0) == (0.0, 1.0, 0.0)
    assert interpolation_weights(POINTS, 4.0) == (0.0, 0.0, 1.0)
    assert interpolation_weights(POINTS, 0.5) == (1.0, 0.0, 0.0)   # end controllers
    assert interpolation_weights(POINTS, 6.0) == (0.0, 0.0, 1.0)
    assert interpolation_weights([3.0], 1.0) == (1.0,)


def test_weights_are_convex_local_and_continuous():
    ps = np.linspace(0.0, 6.0, 6001)
    w = np.array([interpolation_weights(POINTS, p) for p in ps])
    assert np.all(w >= 0.0)
    np.testing.assert_allclose(w.sum(axis=1), 1.0, atol=1e-15)
    assert np.all((w > 0).sum(axis=1) <= 2)
    for row, p in zip(w, ps):  # the non-zero weights are the neighbours of p
        nz = np.nonzero(row)[0]
        if len(nz) == 2:
            assert nz[1] == nz[0] + 1 and POINTS[nz[0]] <= p <= POINTS[nz[1]]
    # Lipschitz with constant 1 / (point spacing): no jump anywhere
    assert np.abs(np.diff(w, axis=0)).max() <= (ps[1] - ps[0]) / 1.0 + 1e-12
    # and the interpolated point reproduces p inside the range
    inside = (ps >= 2.0) & (ps <= 4.0)
    np.testing.assert_allclose(w[inside] @ np.array(POINTS), ps[inside], atol=1e-12)


def test_nearest_weights_switch_at_the_midpoints():
    assert nearest_weights(POINTS, 2.49) == (1.0, 0.0, 0.0)
    assert nearest_weights(POINTS, 2.51) == (0.0, 1.0, 0.0)
    assert nearest_weights(POINTS, 3.6) == (0.0, 0.0, 1.0)


def test_bad_points_and_values_are_rejected():
    with pytest.raises(ValueError, match="increasing"):
        interpolation_weights([2.0, 2.0, 4.0], 3.0)
    with pytest.raises(ValueError, match="finite"):
        interpolation_weights(POINTS, math.nan)
    with pytest.raises(ParameterError) as info:
        build(SchedulingParameters, dict(blending="smooth"))
    assert info.value.name == "blending"


# --------------------------------------------------------------------------- blending

def test_at_a_design_point_the_blend_is_that_controller_alone():
    gs = gain_scheduled(designs())
    ys, us, _, results = run(gs, lambda k: 3.0, 300, y0=2.5)
    # the same loop with the 3 bar pair alone
    d = designs()[1]
    mpc = MpcController(d.model, d.mpc, u_op=d.u_op, y_op_bar=d.point_bar)
    kf = KalmanFilter(d.model, d.kalman, u_op=d.u_op, y_op_bar=d.point_bar)
    x = np.linalg.solve(np.eye(2) - A4, B4) * (2.5 / DC4)
    mpc.reset(2.5 / DC4)
    kf.reset(y_measured=2.5, u_applied=2.5 / DC4)
    for k in range(300):
        y = (C4 @ x).item()
        u = mpc.make_step(kf.correct(y), 3.0)
        kf.predict(u)
        x = A4 @ x + B4 * u
        assert us[k] == pytest.approx(u, abs=1e-12)
    assert results[0].weights == (0.0, 1.0, 0.0)
    assert results[0].statuses[0] == STATUS_INACTIVE == results[0].statuses[2]
    assert results[0].results[0] is None and results[0].results[1] is not None
    assert abs(ys[-1] - 3.0) < 1e-6


def test_between_points_the_command_is_the_convex_combination():
    gs = gain_scheduled(designs())
    gs.reset(y_measured=2.5, u_applied=0.1)
    res = gs.step(2.5, 2.6)
    assert res.weights == pytest.approx((0.4, 0.6, 0.0))
    u2, u3 = res.results[0].u, res.results[1].u
    assert res.u == pytest.approx(0.4 * u2 + 0.6 * u3)
    assert res.status in (STATUS_OK, "saturated") and res.compute_time_s > 0.0
    # every controller was told the blended command and every estimator ran
    for mpc in gs.mpcs:
        assert mpc.u_prev == res.u
    assert all(e is not None for e in res.estimates)
    assert all(kf._k == 1 for kf in gs.filters)


def test_inactive_estimators_keep_tracking():
    gs = gain_scheduled(designs())
    ys, us, _, results = run(gs, lambda k: 1.8 if k < 300 else 1.95, 600, y0=2.0)
    assert all(r.weights == (1.0, 0.0, 0.0) for r in results)  # 4 bar never active
    late = [r.estimates[2] for r in results[-100:]]
    # the 4 bar filter's output estimate follows the pressure although never used
    assert max(abs(e.output_filtered_bar - y) for e, y in zip(late, ys[-100:])) < 1e-3


def test_tracking_across_the_range_without_offset():
    gs = gain_scheduled(designs())
    for target in (1.5, 2.6, 3.4, 4.5):
        ys, us, _, _ = run(gs, lambda k: target, 800, y0=2.0, plant_gain=1.2)
        assert abs(ys[-1] - target) < 1e-5, target
        assert np.abs(us).max() <= 1.0


# ------------------------------------------------------------------ bumpless switching

def sweep(k, n=2000):
    """2.2 -> 3.8 bar in 20 s (crossing 2.5, 3 and 3.5 bar), then held."""
    return 2.2 + 1.6 * min(k, n) / n


def command_jumps(params):
    gs = gain_scheduled(designs(), build(SchedulingParameters, params))
    ys, us, rs, _ = run(gs, sweep, 2000, y0=2.2)
    du = np.abs(np.diff(us))[100:]  # after the start-up transient, during the ramp
    r = rs[1:][100:]
    return du, r, np.abs(ys - rs)[100:].max()


def test_a_slow_sweep_across_3_bar_does_not_make_the_command_jump():
    du, r, err = command_jumps({})
    # a 0.08 bar/s ramp on a near-integrating plant: about 5e-5 per sample
    assert np.median(du) < 1e-4
    assert du.max() < 2e-3
    near3 = np.abs(r - 3.0) < 0.02
    assert near3.any() and du[near3].max() < 2e-4
    assert err < 0.01


def test_hard_switching_of_frozen_controllers_jumps():
    smooth, _, _ = command_jumps({})
    naive, r, err = command_jumps(dict(blending="hard", bumpless=False))
    assert naive.max() > 20 * smooth.max()   # a real jump at a switching point
    assert naive.max() > 0.02
    switch = r[np.argmax(naive)]
    assert min(abs(switch - 2.5), abs(switch - 3.5)) < 0.01  # at a midpoint switch
    assert err > 0.02


def test_hard_switching_of_bumpless_controllers_is_nearly_smooth():
    # the incremental MPCs start from the applied u(k-1): even hard switching between
    # controllers whose estimators all ran gives no more than a small step
    smooth, _, _ = command_jumps({})
    hard, _, _ = command_jumps(dict(blending="hard"))
    naive, _, _ = command_jumps(dict(blending="hard", bumpless=False))
    assert hard.max() < 0.1 * naive.max()
    assert hard.max() < 2e-3


# ---------------------------------------------------------------- scheduling variable

def test_scheduling_on_the_estimated_pressure_and_override():
    gs = gain_scheduled(designs(), SchedulingParameters(scheduling_variable="estimate"))
    gs.reset(y_measured=2.5, u_applied=2.5 / DC4)
    res = gs.step(2.5, 4.0)
    assert res.scheduling_value == pytest.approx(2.5, abs=1e-6)
    assert res.weights == pytest.approx((0.5, 0.5, 0.0))
    res = gs.step(2.5, 4.0, scheduling_value=3.9)
    assert res.weights == pytest.approx((0.0, 0.1, 0.9))
    ys, _, _, results = run(gs, lambda k: 3.5, 600, y0=2.5)
    assert results[-1].scheduling_value == pytest.approx(ys[-1], abs=1e-4)
    assert abs(ys[-1] - 3.5) < 1e-5


def test_custom_weights_callable():
    gs = gain_scheduled(designs(), weights=lambda p: (0.2, 0.3, 0.5))
    gs.reset(y_measured=3.0)
    assert gs.step(3.0, 3.0).weights == (0.2, 0.3, 0.5)
    bad = gain_scheduled(designs(), weights=lambda p: (0.5, 0.6, 0.0))
    res = bad.step(3.0, 3.0)
    assert "weights" in res.message


def test_designs_as_dataclasses_and_unsorted():
    ds = list(reversed(designs()))
    assert all(isinstance(d, ControllerDesign) for d in ds)
    gs = gain_scheduled(ds)
    assert gs.points == POINTS
    d = ds[0]  # a raw tuple is not a design
    with pytest.raises(TypeError, match="ControllerDesign"):
        gain_scheduled([(d.point_bar, d.model.A, d.model.B, d.model.C, d.mpc, d.kalman)])


# ----------------------------------------------------------------------------- faults

def test_a_failing_controller_is_left_out_of_the_blend():
    bad_qp = dict(solver="osqp", osqp_max_iter=1, osqp_eps_abs=1e-12, osqp_eps_rel=1e-12)
    gs = gain_scheduled(designs(per_point={3.0: bad_qp}))
    gs.reset(y_measured=2.2, u_applied=0.05)
    res = gs.step(2.2, 2.6)  # weights 0.4 (healthy 2 bar) and 0.6 (failing 3 bar)
    assert res.statuses[1] == STATUS_FALLBACK
    assert res.status == STATUS_FALLBACK and "3 bar" in res.message
    assert res.u == pytest.approx(res.results[0].u)
    # and when the only active controller fails, its safe command is applied
    res = gs.step(2.2, 3.0)
    assert res.status == STATUS_FALLBACK and res.u == 0.0


def test_non_finite_measurement_gives_the_safe_command():
    gs = gain_scheduled(designs())
    gs.reset(y_measured=3.0, u_applied=0.2)
    res = gs.step(math.nan, 3.2)
    assert res.status == STATUS_ERROR and res.u == 0.0
    assert "non-finite measurement" in res.message
    assert all(mpc.u_prev == 0.0 for mpc in gs.mpcs)
    # it recovers with the next good sample
    assert gs.step(3.0, 3.2).status in (STATUS_OK, "saturated")
