"""Incremental MPC (paper Eq. 6-15): prediction matrices, Eq. 15, OSQP, constraints,
closed loop with the Kalman filter, fallbacks and parameter validation."""

import math

import numpy as np
import pytest
from scipy.optimize import minimize

from airbrake_ros.core.control.kalman import KalmanFilter, KalmanParameters
from airbrake_ros.core.control.mpc import (
    STATUS_ERROR,
    STATUS_FALLBACK,
    STATUS_OK,
    STATUS_SATURATED,
    MpcController,
    MpcParameters,
    incremental_model,
    prediction_matrices,
)
from airbrake_ros.core.models.statespace import StateSpaceModel
from airbrake_ros.core.parameters import ParameterError, build


def tf2ss(b1, b2, a1, a2):
    """(b1 z + b2) / (z^2 + a1 z + a2) in the controllable form of the paper's Eq. 5."""
    return StateSpaceModel(np.array([[-a1, -a2], [1.0, 0.0]]), np.array([[1.0], [0.0]]),
                           np.array([[b1, b2]]))


PAPER_4BAR = tf2ss(0.01474, 0.01851, -1.9, 0.902)    # Table 1, 4 bar: poles .972, .928
STABLE = tf2ss(0.2, 0.1, -1.5, 0.6)                  # DC gain 3, damped: poles .75 +/- .19j
PAPER_2BAR = tf2ss(0.01497, 0.01529, -1.923, 0.9226)  # Table 1, 2 bar: a pole at 1.0049


def mpc(model=PAPER_4BAR, **kw):
    return MpcController(model, build(MpcParameters, kw))


# ----------------------------------------------------------------- F and H (Eq. 12-14)

def test_augmented_model_is_the_difference_of_the_plain_model():
    A, B, C = PAPER_4BAR.A, PAPER_4BAR.B, PAPER_4BAR.C
    aug = incremental_model(PAPER_4BAR)
    aa, ba, ca = aug.A, aug.B, aug.C
    assert aa.shape == (3, 3) and ba.shape == (3, 1) and ca.shape == (1, 3)
    np.testing.assert_allclose(aa[:2, :2], A)
    np.testing.assert_allclose(aa[2], [*(C @ A).ravel(), 1.0])
    np.testing.assert_allclose(ba.ravel(), [*B.ravel(), (C @ B).item()])
    np.testing.assert_allclose(ca, [[0.0, 0.0, 1.0]])


@pytest.mark.parametrize("model", [PAPER_4BAR, STABLE, PAPER_2BAR])
def test_prediction_matrices_match_a_brute_force_simulation(model):
    A, B, C = model.A, model.B, model.C
    P, M = 30, 7
    ctrl = MpcController(model, MpcParameters(prediction_horizon=P, control_horizon=M))
    rng = np.random.default_rng(1)
    for _ in range(5):
        x_prev = rng.normal(size=(2, 1))
        u_prev = rng.uniform(-1, 1)
        x = A @ x_prev + B * u_prev          # x(k), consistent with x(k-1) and u(k-1)
        du = rng.normal(scale=0.2, size=M)
        x_aug = np.array([*(x - x_prev).ravel(), (C @ x).item()])
        # simulate the plant itself with u(k+j) = u(k-1) + sum_{i<=j} du(i), held after M
        u = u_prev + np.cumsum(np.concatenate([du, np.zeros(P - M)]))
        y = []
        for j in range(P):
            x = A @ x + B * u[j]
            y.append((C @ x).item())
        np.testing.assert_allclose(ctrl.F @ x_aug + ctrl.H @ du, y, rtol=1e-10,
                                   atol=1e-10)


def test_h_is_lower_triangular_toeplitz_and_f_the_powers_of_a():
    aug = incremental_model(STABLE)
    aa, ba, ca = aug.A, aug.B, aug.C
    F, H = prediction_matrices(aug, 12, 5)
    assert F.shape == (12, 3) and H.shape == (12, 5)
    assert np.all(np.triu(H, 1) == 0.0)
    for i in range(12):
        np.testing.assert_allclose(F[i], (ca @ np.linalg.matrix_power(aa, i + 1)).ravel())
        for j in range(min(i + 1, 5)):
            expected = (ca @ np.linalg.matrix_power(aa, i - j) @ ba).item()
            assert H[i, j] == pytest.approx(expected, rel=1e-12, abs=1e-15)
    # last entry of Eq. 14: C A^(P-M) B
    assert H[-1, -1] == pytest.approx(
        (ca @ np.linalg.matrix_power(aa, 12 - 5) @ ba).item(), rel=1e-12)


# ----------------------------------------------------------------------- Eq. 15 vs Eq. 8

def eq8_cost(ctrl, x, r_dev, du):
    e = ctrl.F @ x + ctrl.H @ du - r_dev
    return float(e @ e + du @ ctrl.R1 @ du)


@pytest.mark.parametrize("weights", [dict(move_weight=0.3), dict(
    control_horizon=4, prediction_horizon=20,
    move_weight_matrix=[2.0, 0.5, 0.0, 0.0, 0.5, 1.0, 0.2, 0.0,
                        0.0, 0.2, 0.7, 0.1, 0.0, 0.0, 0.1, 0.4])])
def test_eq15_is_the_minimum_of_eq8(weights):
    kw = dict(prediction_horizon=25, control_horizon=6) | weights
    ctrl = mpc(STABLE, **kw)
    rng = np.random.default_rng(2)
    x = rng.normal(scale=0.3, size=3)
    r_dev = np.linspace(0.5, 1.0, ctrl.P)
    du15 = ctrl.gain @ (r_dev - ctrl.F @ x)
    opt = minimize(lambda d: eq8_cost(ctrl, x, r_dev, d), np.zeros(ctrl.M),
                   method="BFGS", options=dict(gtol=1e-10))
    np.testing.assert_allclose(du15, opt.x, atol=1e-5)
    j15 = eq8_cost(ctrl, x, r_dev, du15)
    assert j15 <= opt.fun + 1e-12
    for _ in range(20):  # and no perturbation does better
        assert eq8_cost(ctrl, x, r_dev, du15 + rng.normal(scale=1e-3, size=ctrl.M)) > j15


def test_step_applies_the_first_move_and_reports_the_prediction():
    ctrl = MpcController(STABLE, MpcParameters(prediction_horizon=20, control_horizon=5,
                                                move_weight=5.0),
                         u_op=0.1, y_op_bar=3.0, u_initial=0.15)
    x = np.array([0.01, -0.02, 0.05])
    res = ctrl.step(x, 3.1)  # absolute reference 3.1 bar = 0.1 bar above y_op
    du = ctrl.gain @ (np.full(20, 0.1) - ctrl.F @ x)
    assert res.status == STATUS_OK and res.iterations == -1
    np.testing.assert_allclose(res.delta_u_sequence, du, rtol=1e-12)
    assert res.delta_u == pytest.approx(du[0])
    assert res.u == pytest.approx(0.15 + du[0])
    np.testing.assert_allclose(res.predicted_output_bar, 3.0 + ctrl.F @ x + ctrl.H @ du)
    assert res.compute_time_s > 0.0
    assert ctrl.u_prev == res.u


def test_operating_point_at_rest_gives_no_move():
    ctrl = MpcController(PAPER_4BAR, MpcParameters(), u_op=0.2, y_op_bar=4.0)
    res = ctrl.step(np.zeros(3), 4.0)
    assert res.u == pytest.approx(0.2, abs=1e-12)
    np.testing.assert_allclose(res.predicted_output_bar, 4.0, atol=1e-12)


def test_preview_reference_is_extended_with_its_last_value():
    ctrl = mpc(STABLE, prediction_horizon=10, control_horizon=3)
    x = np.zeros(3)
    a = ctrl.step(x, [0.2, 0.5]).delta_u_sequence
    ctrl.reset()
    b = ctrl.step(x, [0.2] + [0.5] * 9).delta_u_sequence
    np.testing.assert_allclose(a, b)


def test_clamping_is_reported_as_saturated():
    ctrl = mpc(PAPER_4BAR, move_weight=0.01, u_max=0.5)
    res = ctrl.step(np.zeros(3), 3.0)
    assert res.status == STATUS_SATURATED and res.u == 0.5 and res.u_unclamped > 0.5
    ctrl = mpc(PAPER_4BAR, move_weight=0.01, du_max=0.1)
    res = ctrl.step(np.zeros(3), 3.0)
    assert res.status == STATUS_SATURATED and res.u == pytest.approx(0.1)


# ------------------------------------------------------------------------------ OSQP

TIGHT = dict(solver="osqp", osqp_eps_abs=1e-10, osqp_eps_rel=1e-10, osqp_max_iter=20000)


@pytest.mark.parametrize("model,horizons", [(PAPER_4BAR, (68, 14)), (STABLE, (20, 5))])
def test_osqp_without_active_constraints_equals_eq15(model, horizons):
    P, M = horizons
    cf = mpc(model, prediction_horizon=P, control_horizon=M, move_weight=2.0)
    qp = mpc(model, prediction_horizon=P, control_horizon=M, move_weight=2.0, **TIGHT)
    rng = np.random.default_rng(3)
    for i in range(10):
        x = rng.normal(scale=0.01, size=3)
        ref = 0.05 * rng.normal() if i % 2 else list(0.05 * rng.normal(size=P))
        a = cf.step(x, ref)
        b = qp.step(x, ref)
        assert b.status == STATUS_OK, b.message
        assert b.iterations > 0 and b.slack_bar < 1e-9
        assert np.max(np.abs(np.cumsum(a.delta_u_sequence))) < 0.5  # truly unconstrained
        np.testing.assert_allclose(b.delta_u_sequence, a.delta_u_sequence, atol=1e-6)
        assert b.u == pytest.approx(a.u, abs=1e-6)
        cf.reset()
        qp.reset()


@pytest.mark.parametrize("model,horizons", [(PAPER_4BAR, (68, 14)), (STABLE, (20, 5))])
def test_active_set_without_active_constraints_equals_eq15(model, horizons):
    P, M = horizons
    cf = mpc(model, prediction_horizon=P, control_horizon=M, move_weight=2.0)
    qp = mpc(model, prediction_horizon=P, control_horizon=M, move_weight=2.0,
             solver="active_set")
    rng = np.random.default_rng(4)
    for i in range(10):
        x = rng.normal(scale=0.01, size=3)
        ref = 0.05 * rng.normal() if i % 2 else list(0.05 * rng.normal(size=P))
        a, b = cf.step(x, ref), qp.step(x, ref)
        assert b.status == STATUS_OK, b.message
        np.testing.assert_allclose(b.delta_u_sequence, a.delta_u_sequence, atol=1e-9)
        cf.reset()
        qp.reset()


def test_active_set_is_the_exact_solution_that_tight_osqp_approaches():
    """With bounds active, the dual active-set QP and OSQP at 1e-10 agree to 1e-5."""
    kw = dict(u_min=-0.3, u_max=0.15, du_max=0.1, move_weight=0.001,
              pressure_max_bar=1.05, prediction_horizon=40, control_horizon=6)
    exact = mpc(PAPER_4BAR, solver="active_set", **kw)
    tight = mpc(PAPER_4BAR, **{**TIGHT, **kw})
    rng = np.random.default_rng(5)
    active = 0
    for _ in range(20):
        x = rng.normal(scale=0.05, size=3)
        ref = float(rng.uniform(-1.0, 2.0))
        a, b = exact.step(x, ref), tight.step(x, ref)
        assert a.ok and b.ok
        np.testing.assert_allclose(a.delta_u_sequence, b.delta_u_sequence, atol=1e-5)
        active += a.status == STATUS_SATURATED
        exact.reset()
        tight.reset()
    assert active >= 5   # the bounds mattered in a good part of the cases


def test_active_set_respects_command_and_move_bounds_in_closed_loop():
    kw = dict(solver="active_set", u_min=-0.3, u_max=0.5, du_max=0.05, move_weight=0.01)
    ys, us, results = closed_loop(PAPER_4BAR, PAPER_4BAR, steps=400,
                                  reference=lambda k: 2.0 if k < 200 else 0.2, **kw)
    assert all(r.ok for r in results)
    du = np.diff(np.concatenate([[0.0], us]))
    assert us.max() == pytest.approx(0.5, abs=1e-9) and us.min() >= -0.3 - 1e-9
    assert np.abs(du).max() <= 0.05 + 1e-9
    u_prev = 0.0
    for r, u in zip(results, us):   # exact: the whole plan is inside the bounds
        plan = u_prev + np.cumsum(r.delta_u_sequence)
        assert plan.max() <= 0.5 + 1e-9 and plan.min() >= -0.3 - 1e-9
        u_prev = u
    assert abs(ys[-1] - 0.2) < 1e-3
    assert max(r.iterations for r in results) < 60


def test_active_set_soft_bound_stays_feasible_when_it_cannot_be_met():
    ctrl = mpc(STABLE, solver="active_set", pressure_max_bar=0.5)
    res = ctrl.step(np.array([0.0, 0.0, 1.0]), 1.0)
    assert res.ok and res.slack_bar > 0.25 and "pressure bound" in res.message


def closed_loop(model_ctrl, plant, kf_params=None, steps=800, reference=1.0,
                input_disturbance=0.0, noise=0.0, seed=0, **mpc_kw):
    A, B, C = plant.A, plant.B, plant.C
    ctrl = MpcController(model_ctrl, build(MpcParameters, mpc_kw))
    kf = KalmanFilter(model_ctrl, kf_params or KalmanParameters())
    rng = np.random.default_rng(seed)
    x = np.zeros((2, 1))
    ys, us, results = [], [], []
    for k in range(steps):
        y = (C @ x).item() + noise * rng.standard_normal()
        r = reference(k) if callable(reference) else reference
        res = ctrl.step(kf.correct(y), r)
        kf.predict(res.u)
        x = A @ x + B * (res.u + input_disturbance)
        ys.append(y)
        us.append(res.u)
        results.append(res)
    return np.array(ys), np.array(us), results


def test_osqp_respects_command_and_move_bounds():
    kw = dict(solver="osqp", u_min=-0.3, u_max=0.5, du_max=0.05, move_weight=0.01)
    ys, us, results = closed_loop(PAPER_4BAR, PAPER_4BAR, steps=400,
                                  reference=lambda k: 2.0 if k < 200 else 0.2, **kw)
    assert all(r.ok for r in results)
    assert us.max() <= 0.5 + 1e-9 and us.min() >= -0.3 - 1e-9
    du = np.diff(np.concatenate([[0.0], us]))
    assert np.abs(du).max() <= 0.05 + 1e-9
    assert us.max() == pytest.approx(0.5, abs=1e-6)   # the bounds were active
    assert us.min() == pytest.approx(-0.3, abs=1e-6)
    assert np.abs(du).max() == pytest.approx(0.05, abs=1e-6)
    assert any(r.status == STATUS_SATURATED for r in results)
    # the QP plans within the bounds over the whole control horizon, not just the move
    # (to the solver tolerance, 1e-4; the applied move is clamped exactly)
    u_prev = 0.0
    for r, u in zip(results, us):
        plan = u_prev + np.cumsum(r.delta_u_sequence)
        assert plan.max() <= 0.5 + 1e-4 and plan.min() >= -0.3 - 1e-4
        assert np.abs(r.delta_u_sequence).max() <= 0.05 + 1e-4
        u_prev = u
    assert abs(ys[-1] - 0.2) < 1e-3


def test_soft_pressure_bound_reduces_the_overshoot():
    common = dict(solver="osqp", move_weight=0.05)
    free_y, _, free_res = closed_loop(PAPER_4BAR, PAPER_4BAR, steps=300, **common)
    bound_y, _, bound_res = closed_loop(PAPER_4BAR, PAPER_4BAR, steps=300,
                                        pressure_max_bar=1.01, **common)
    free_over = free_y.max() - 1.0
    bound_over = bound_y.max() - 1.0
    assert free_over > 0.03                       # the unbounded loop overshoots
    assert bound_over < 0.5 * free_over
    assert bound_y.max() < 1.01 + 0.005
    # the first prediction already respects the bound (up to the accepted slack)
    assert free_res[0].predicted_output_bar.max() > 1.02
    assert bound_res[0].predicted_output_bar.max() <= 1.01 + bound_res[0].slack_bar + 1e-6
    assert all(r.ok for r in bound_res)
    assert abs(bound_y[-1] - 1.0) < 1e-3


def test_soft_bound_keeps_the_qp_feasible_when_it_cannot_be_met():
    # bound below the current pressure: infeasible as a hard constraint
    ctrl = mpc(STABLE, solver="osqp", pressure_max_bar=0.5)
    res = ctrl.step(np.array([0.0, 0.0, 1.0]), 1.0)
    # first predicted sample: 1 + C B u >= 0.8 whatever the move: 0.3 bar over the bound
    assert res.ok and res.slack_bar > 0.25 and "pressure bound" in res.message


# ------------------------------------------------------------------ closed loop + Kalman

@pytest.mark.parametrize("plant_gain", [1.0, 1.4, 0.7])
@pytest.mark.parametrize("solver", ["closed_form", "osqp"])
def test_closed_loop_tracks_a_step_without_offset_on_the_4bar_model(solver, plant_gain):
    A, B, C = PAPER_4BAR.A, PAPER_4BAR.B, PAPER_4BAR.C
    ys, us, results = closed_loop(PAPER_4BAR, StateSpaceModel(A, B * plant_gain, C),
                                  steps=1000,
                                  solver=solver)
    assert np.abs(us).max() <= 1.0
    assert all(r.ok for r in results)
    assert abs(ys[-1] - 1.0) < 1e-6 and abs(ys[-100:] - 1.0).max() < 1e-5
    t90 = np.argmax(ys > 0.9)
    assert 0 < t90 < 60  # within 0.6 s


@pytest.mark.parametrize("model", [STABLE, PAPER_2BAR])
@pytest.mark.parametrize("state_for_mpc", ["filtered", "predicted"])
def test_closed_loop_rejects_an_input_disturbance(model, state_for_mpc):
    # the incremental form has integral action: a constant input offset is removed
    ys, us, _ = closed_loop(model, model, steps=1500, input_disturbance=0.05,
                            kf_params=KalmanParameters(state_for_mpc=state_for_mpc),
                            move_weight=1.0)
    assert abs(ys[-1] - 1.0) < 1e-5
    assert np.abs(us).max() <= 1.0
    if model is STABLE:  # DC gain 3: u = 1/3 - 0.05 at rest
        assert us[-1] == pytest.approx(1.0 / 3.0 - 0.05, abs=1e-6)


def test_closed_loop_with_the_plain_filter_and_the_papers_table2_gain():
    # Eq. 5 realisation of the simplified 4 bar model, Table 2 gain [9.6, 8.4]
    a1, a2 = -1.9, 0.01851
    eq5 = StateSpaceModel(np.array([[-a1, 0.48 * a1], [1.0, 0.0]]),
                          np.array([[1.0], [0.0]]), np.array([[-0.0078 * a1, a2]]))
    kf = KalmanParameters(form="plain", gain_mode="fixed", fixed_gain_preset="paper_4bar")
    ys, us, results = closed_loop(eq5, eq5, kf_params=kf, steps=1500,
                                  input_disturbance=0.02, noise=0.0)
    assert all(r.ok for r in results)
    assert abs(ys[-1] - 1.0) < 1e-5


def test_closed_loop_with_measurement_noise_stays_bounded_and_on_target():
    ys, us, _ = closed_loop(PAPER_4BAR, PAPER_4BAR, steps=1500, noise=0.01,
                            kf_params=KalmanParameters(measurement_noise_variance=1e-4,
                                                       process_noise_variance=1e-6))
    assert np.abs(us).max() <= 1.0
    assert abs(ys[-500:].mean() - 1.0) < 0.01
    assert ys[-500:].std() < 0.02


# ----------------------------------------------------------------------------- fallback

def test_solver_failure_falls_back_to_closing_the_valves():
    ctrl = mpc(PAPER_4BAR, solver="osqp", osqp_max_iter=1, osqp_eps_abs=1e-12,
               osqp_eps_rel=1e-12)
    ctrl.reset(0.4)
    res = ctrl.step(np.array([0.0, 0.0, -1.0]), 1.0)
    assert res.status == STATUS_FALLBACK and not res.ok
    assert "OSQP" in res.message and "u = 0" in res.message
    assert res.u == 0.0 and res.delta_u == pytest.approx(-0.4)
    assert res.iterations == 1
    assert ctrl.u_prev == 0.0


def test_non_finite_input_gives_the_safe_command_with_an_error_status():
    for solver in ("closed_form", "osqp"):
        ctrl = mpc(PAPER_4BAR, solver=solver)
        res = ctrl.step(np.array([0.0, math.nan, 0.0]), 1.0)
        assert res.status == STATUS_ERROR and "non-finite" in res.message
        assert res.u == 0.0
        res = ctrl.step(np.zeros(3), math.inf)
        assert res.status == STATUS_ERROR and res.u == 0.0
        res = ctrl.step(np.zeros(5), 1.0)  # wrong state size
        assert res.status == STATUS_ERROR and "3 entries" in res.message


def test_fallback_modes_are_configurable():
    x = np.array([0.0, 0.0, -1.0])
    ctrl = mpc(PAPER_4BAR, solver="osqp", osqp_max_iter=1, osqp_eps_abs=1e-12,
               osqp_eps_rel=1e-12, fallback_mode="hold_previous")
    ctrl.reset(0.3)
    res = ctrl.step(x, 1.0)
    assert res.status == STATUS_FALLBACK and res.u == 0.3 and res.delta_u == 0.0
    ctrl = mpc(PAPER_4BAR, solver="osqp", osqp_max_iter=1, osqp_eps_abs=1e-12,
               osqp_eps_rel=1e-12, fallback_mode="fixed_command", fallback_command=-0.2)
    assert ctrl.step(x, 1.0).u == -0.2
    ctrl = mpc(PAPER_4BAR, solver="osqp", osqp_max_iter=1, osqp_eps_abs=1e-12,
               osqp_eps_rel=1e-12, fallback_mode="closed_form", move_weight=1.0)
    ref = mpc(PAPER_4BAR, move_weight=1.0)
    res = ctrl.step(x, 1.0)
    assert res.status == STATUS_FALLBACK and "Eq. 15" in res.message
    assert res.u == pytest.approx(ref.step(x, 1.0).u)
    # with a non-finite input even the closed_form mode uses the fixed command
    assert ctrl.step(np.full(3, math.nan), 1.0).u == 0.0


def test_set_applied_input_moves_from_the_applied_command():
    ctrl = mpc(STABLE)
    x = np.array([0.0, 0.0, 0.1])
    a = ctrl.step(x, 0.2)
    ctrl.set_applied_input(0.25)
    b = ctrl.step(x, 0.2)
    assert b.u == pytest.approx(0.25 + a.delta_u)


# ---------------------------------------------------------------------------- parameters

@pytest.mark.parametrize("values,name", [
    (dict(prediction_horizon=10, control_horizon=11), "control_horizon"),
    (dict(control_horizon=0), "control_horizon"),
    (dict(move_weight=0.0), "move_weight"),
    (dict(move_weight=-1.0), "move_weight"),
    (dict(control_horizon=2, prediction_horizon=5, move_weight_matrix=[1.0, 2.0, 2.0, 1.0]),
     "move_weight_matrix"),
    (dict(control_horizon=2, prediction_horizon=5, move_weight_matrix=[1.0, 0.0, 1.0, 1.0]),
     "move_weight_matrix"),
    (dict(control_horizon=2, prediction_horizon=5, move_weight_matrix=[1.0, 0.0, 1.0]),
     "move_weight_matrix"),
    (dict(u_min=0.5, u_max=0.2), "u_min"),
    (dict(du_max=0.0), "du_max"),
    (dict(solver="qpoases"), "solver"),
    (dict(soft_constraint_linear_weight=0.0, soft_constraint_quadratic_weight=0.0),
     "soft_constraint_quadratic_weight"),
    (dict(u_max=0.5, fallback_command=0.8), "fallback_command"),
])
def test_bad_parameters_raise_naming_the_parameter(values, name):
    with pytest.raises(ParameterError) as info:
        build(MpcParameters, values)
    assert info.value.name == name
    assert name in str(info.value)


def test_directly_constructed_bad_parameters_are_rejected_by_the_controller():
    with pytest.raises(ParameterError) as info:
        MpcController(STABLE, MpcParameters(move_weight=-0.5))
    assert info.value.name == "move_weight"
    with pytest.raises(ParameterError) as info:
        MpcController(STABLE, MpcParameters(prediction_horizon=5, control_horizon=6))
    assert info.value.name == "control_horizon"


def test_bad_model_shapes_are_rejected():
    A, B, C = STABLE.A, STABLE.B, STABLE.C
    with pytest.raises(ValueError, match="A must be square"):
        MpcController(StateSpaceModel(np.ones((2, 3)), B, C))
    with pytest.raises(ValueError, match="B must be"):
        MpcController(StateSpaceModel(A, np.ones((2, 2)), C))
    with pytest.raises(ValueError, match="C must be"):
        MpcController(StateSpaceModel(A, B, np.ones(3)))
    ctrl = MpcController(StateSpaceModel(A, B.ravel(), C.ravel()))  # flat B, C are fine
    assert ctrl.n_aug == 3
