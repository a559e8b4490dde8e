"""Kalman filter of Eq. 16-18: recursion vs DARE, Eq. 16 literally, statistics, checks."""

import math

import numpy as np
import pytest

from airbrake_ros.core.control.kalman import (
    PAPER_TABLE2_GAINS,
    KalmanFilter,
    KalmanParameters,
    kalman_gain,
    observer_spectral_radius,
    riccati_step,
)
from airbrake_ros.core.control.mpc import incremental_model
from airbrake_ros.core.models.statespace import StateSpaceModel
from airbrake_ros.core.parameters import ParameterError, build


def tf2ss(b1, b2, a1, a2):
    return StateSpaceModel(np.array([[-a1, -a2], [1.0, 0.0]]), np.array([[1.0], [0.0]]),
                           np.array([[b1, b2]]))


PAPER_4BAR = tf2ss(0.01474, 0.01851, -1.9, 0.902)
STABLE = tf2ss(0.2, 0.1, -1.5, 0.6)


def eq5(a1, a2):
    """The paper's Eq. 5 realisation of the simplified model Eq. 4."""
    return StateSpaceModel(np.array([[-a1, 0.48 * a1], [1.0, 0.0]]),
                           np.array([[1.0], [0.0]]), np.array([[-0.0078 * a1, a2]]))


def kf(model=PAPER_4BAR, **kw):
    return KalmanFilter(model, build(KalmanParameters, kw))


# ------------------------------------------------------------------- gains (Eq. 17-18)

@pytest.mark.parametrize("form", ["augmented", "plain"])
@pytest.mark.parametrize("model", [PAPER_4BAR, STABLE])
def test_steady_state_gain_is_the_limit_of_the_riccati_recursion(form, model):
    tv = kf(model, form=form, gain_mode="riccati", initial_covariance=5.0)
    ss = kf(model, form=form, gain_mode="steady_state")
    np.testing.assert_allclose(tv.gain_steady, ss.gain_steady, rtol=1e-8)
    # independently: iterate Eq. 18 with numpy from P(0) and compare the limit
    A, C, W, V = tv.filter_model.A, tv.filter_model.C, tv.W, tv.V
    P = 5.0 * np.eye(tv.n_f)
    for _ in range(20000):
        P = riccati_step(A, C, P, W, V)
    np.testing.assert_allclose(kalman_gain(A, C, P, V).ravel(), ss.gain_steady,
                               rtol=1e-7, atol=1e-12)
    np.testing.assert_allclose(P, ss.covariance_steady, rtol=1e-6, atol=1e-12)
    # the time-varying filter starts away from the limit and ends on it
    assert not np.allclose(tv.gain(), ss.gain_steady, rtol=1e-3)
    for _ in range(len(tv._l_seq) + 5):
        tv.step(0.0, 0.0)
    np.testing.assert_allclose(tv.gain(), ss.gain_steady, rtol=1e-8)
    assert tv.spectral_radius < 1.0


def test_filter_follows_eq16_to_18_literally():
    """The correct/predict split reproduces the predictor form sample for sample."""
    model = STABLE
    f = kf(model, process_noise_variance=1e-3, measurement_noise_variance=1e-2,
           initial_covariance=2.0)
    fm = f.filter_model
    A, B, C, W, V = fm.A, fm.B, fm.C, f.W, f.V
    rng = np.random.default_rng(4)
    x_hat = np.zeros((3, 1))
    P = 2.0 * np.eye(3)
    u_prev = 0.0
    for _ in range(200):
        y_m = rng.normal()
        u = rng.uniform(-1, 1)
        np.testing.assert_allclose(f.covariance, P, rtol=1e-8, atol=1e-14)
        est = f.step(y_m, u)
        L = A @ P @ C.T @ np.linalg.inv(V + C @ P @ C.T)               # Eq. 17
        x_hat = A @ x_hat + B * (u - u_prev) + L * (y_m - (C @ x_hat).item())  # Eq. 16
        P = A @ P @ A.T + W - L @ C @ P @ A.T                           # Eq. 18
        u_prev = u
        np.testing.assert_allclose(est.state_next, x_hat.ravel(), rtol=1e-9, atol=1e-12)


def test_filtered_estimate_is_the_measurement_update_of_the_prior():
    f = kf(STABLE, gain_mode="steady_state")
    f.step(0.3, 0.1)
    prior = np.array(f.state_prior)
    est = f.correct(0.5)
    P = f.covariance_steady
    C = f.filter_model.C
    M = P @ C.T / (f.V + (C @ P @ C.T).item())
    e = 0.5 - (C @ prior).item()
    assert est.innovation_bar == pytest.approx(e)
    np.testing.assert_allclose(est.state_filtered, prior + M.ravel() * e)
    np.testing.assert_allclose(est.mpc_state, est.state_filtered)  # filtered by default
    g = kf(STABLE, gain_mode="steady_state", state_for_mpc="predicted")
    g.step(0.3, 0.1)
    np.testing.assert_allclose(g.correct(0.5).mpc_state, g.state_prior)


# ------------------------------------------------------------------------- statistics

@pytest.mark.parametrize("form", ["plain", "augmented"])
def test_estimation_error_covariance_matches_the_riccati_solution(form):
    """Simulate the filter's own model with process and measurement noise (seeded)."""
    w_var, v_var = 2e-3, 1e-2
    f = kf(STABLE, form=form, gain_mode="riccati", process_noise_variance=w_var,
           measurement_noise_variance=v_var)
    A, B, C = f.filter_model.A, f.filter_model.B, f.filter_model.C
    n = f.n_f
    rng = np.random.default_rng(5)
    steps = 20000
    x = np.zeros(n)
    errors_prior, errors_filtered, innovations = [], [], []
    u_prev = 0.0
    for k in range(steps):
        u = 0.3 * math.sin(0.01 * k)
        y = C[0] @ x + rng.normal(scale=math.sqrt(v_var))
        est = f.correct(y)
        if k > 500:
            errors_prior.append(x - np.array(est.state_prior))
            errors_filtered.append(x - np.array(est.state_filtered))
            innovations.append(est.innovation_bar)
        f.predict(u)
        v = (u - u_prev) if form == "augmented" else u
        u_prev = u
        x = A @ x + B[:, 0] * v + rng.normal(scale=math.sqrt(w_var), size=n)
    errors_prior = np.array(errors_prior)
    sample = np.cov(errors_prior.T)
    P = f.covariance_steady
    # diagonal within 10 % (about 20000 correlated samples), off-diagonal loosely
    np.testing.assert_allclose(np.diag(sample), np.diag(P), rtol=0.10)
    np.testing.assert_allclose(sample, P, atol=0.15 * np.abs(P).max())
    assert np.abs(errors_prior.mean(axis=0)).max() < 0.1 * math.sqrt(np.diag(P).max())
    # innovations: variance C P C' + V, and the filtered estimate is better than the prior
    assert np.var(innovations) == pytest.approx((C @ P @ C.T).item() + v_var, rel=0.1)
    assert np.trace(np.cov(np.array(errors_filtered).T)) < np.trace(sample)


def test_a_wrong_noise_model_gives_a_worse_estimate():
    """The test above can fail: a filter tuned for far too little noise is worse."""
    rng = np.random.default_rng(6)
    good = kf(STABLE, form="plain", process_noise_variance=2e-3,
              measurement_noise_variance=4e-4)
    bad = kf(STABLE, form="plain", process_noise_variance=2e-3,
             measurement_noise_variance=100.0)
    A, C = good.filter_model.A, good.filter_model.C
    x = np.zeros(2)
    e_good, e_bad = [], []
    for k in range(5000):
        y = C[0] @ x + rng.normal(scale=0.02)
        e_good.append(x - np.array(good.correct(y).state_prior))
        e_bad.append(x - np.array(bad.correct(y).state_prior))
        good.predict(0.0)
        bad.predict(0.0)
        x = A @ x + rng.normal(scale=math.sqrt(2e-3), size=2)
    mse_good = np.mean(np.array(e_good)[500:] ** 2)
    mse_bad = np.mean(np.array(e_bad)[500:] ** 2)
    assert mse_bad > 3.0 * mse_good


# -------------------------------------------------------------------- fixed gains

def test_paper_table2_gains_are_a_stable_preset_on_the_eq5_realisation():
    for point, (a1, a2) in {2.0: (-1.923, 0.01529), 3.0: (-1.912, 0.01585),
                            4.0: (-1.9, 0.01851)}.items():
        f = KalmanFilter(eq5(a1, a2), KalmanParameters(
            form="plain", gain_mode="fixed", fixed_gain_preset=f"paper_{point:.0f}bar"))
        np.testing.assert_allclose(f.gain(), PAPER_TABLE2_GAINS[point])
        assert f.spectral_radius < 0.95
        assert f.covariance is None


def test_an_observer_gain_that_makes_a_minus_lc_unstable_is_rejected():
    A, C = PAPER_4BAR.A, PAPER_4BAR.C
    bad = [0.0, -50.0]  # A - L C then has an eigenvalue outside the unit circle
    assert observer_spectral_radius(A, C, bad) > 1.0
    with pytest.raises(ParameterError) as info:
        KalmanFilter(PAPER_4BAR, KalmanParameters(form="plain", gain_mode="fixed",
                                               fixed_gain=bad))
    assert info.value.name == "fixed_gain" and "spectral radius" in str(info.value)
    # a stable one is accepted
    good = kf(PAPER_4BAR, form="plain", gain_mode="steady_state").gain_steady
    f = KalmanFilter(PAPER_4BAR, KalmanParameters(form="plain", gain_mode="fixed",
                                                  fixed_gain=list(good)))
    assert f.spectral_radius < 1.0


def test_fixed_gain_filter_reproduces_the_steady_state_filter():
    ss = kf(STABLE, gain_mode="steady_state")
    fx = kf(STABLE, gain_mode="fixed", fixed_gain=list(ss.gain_steady))
    rng = np.random.default_rng(7)
    for _ in range(50):
        y, u = rng.normal(), rng.uniform(-1, 1)
        a, b = ss.step(y, u), fx.step(y, u)
        np.testing.assert_allclose(a.state_next, b.state_next, rtol=1e-9, atol=1e-12)
        np.testing.assert_allclose(a.mpc_state, b.mpc_state, rtol=1e-8, atol=1e-12)


# ----------------------------------------------------------------------- validation

@pytest.mark.parametrize("values,name", [
    (dict(measurement_noise_variance=0.0), "measurement_noise_variance"),
    (dict(process_noise_variance=-1.0), "process_noise_variance"),
    (dict(gain_mode="fixed"), "fixed_gain"),
    (dict(gain_mode="fixed", fixed_gain=[1.0, 1.0], fixed_gain_preset="paper_4bar",
          form="plain"), "fixed_gain"),
    (dict(fixed_gain=[1.0, 2.0, 3.0]), "fixed_gain"),
    (dict(gain_mode="fixed", fixed_gain_preset="paper_4bar"), "fixed_gain_preset"),
    (dict(gain_mode="kalman"), "gain_mode"),
])
def test_bad_parameters_raise_naming_the_parameter(values, name):
    with pytest.raises(ParameterError) as info:
        build(KalmanParameters, values)
    assert info.value.name == name


@pytest.mark.parametrize("values,name", [
    (dict(process_noise_covariance=[1.0, 0.0, 0.0, 1.0]), "process_noise_covariance"),
    (dict(process_noise_covariance=[1.0, 0.0, 0.0, 0.0, -1.0, 0.0, 0.0, 0.0, 1.0]),
     "process_noise_covariance"),
    (dict(process_noise_covariance=[1.0, 0.5, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0]),
     "process_noise_covariance"),
    (dict(gain_mode="fixed", fixed_gain=[1.0, 2.0]), "fixed_gain"),
    (dict(gain_mode="fixed", form="plain", fixed_gain_preset="paper_4bar",
          process_noise_variance=0.0), None),
])
def test_model_dependent_checks(values, name):
    params = build(KalmanParameters, values)
    if name is None:
        KalmanFilter(PAPER_4BAR, params)
        return
    with pytest.raises(ParameterError) as info:
        KalmanFilter(PAPER_4BAR, params)
    assert info.value.name == name


def test_a_full_psd_process_covariance_is_accepted():
    w = np.diag([1e-4, 1e-4, 1e-3]) + 1e-5
    f = kf(PAPER_4BAR, process_noise_covariance=list(w.ravel()))
    np.testing.assert_allclose(f.W, w)


def test_bad_model_shapes_are_rejected():
    A, B, C = STABLE.A, STABLE.B, STABLE.C
    with pytest.raises(ValueError, match="A must be square"):
        KalmanFilter(StateSpaceModel(np.ones((2, 3)), B, C))
    with pytest.raises(ValueError, match="C must be"):
        KalmanFilter(StateSpaceModel(A, B, np.ones((2, 2))))


def test_undetectable_model_is_reported():
    # an unstable mode that the output does not see: no stabilising filter exists
    A = np.array([[1.2, 0.0], [0.0, 0.5]])
    with pytest.raises(ValueError, match="steady-state Kalman filter|not stable"):
        KalmanFilter(StateSpaceModel(A, [1.0, 1.0], [0.0, 1.0]),
                     KalmanParameters(form="plain"))


# ---------------------------------------------------------------------- interface

def test_operating_point_and_measured_start():
    f = KalmanFilter(PAPER_4BAR, u_op=0.1, y_op_bar=4.0)
    f.reset(y_measured=3.5, u_applied=0.1)
    est = f.correct(3.5)
    assert est.output_prior_bar == pytest.approx(3.5)
    assert est.innovation_bar == pytest.approx(0.0)
    np.testing.assert_allclose(est.mpc_state, [0.0, 0.0, -0.5])
    nxt = f.predict(0.1)  # no move: nothing changes
    np.testing.assert_allclose(nxt, [0.0, 0.0, -0.5], atol=1e-15)


def test_non_finite_measurement_is_skipped_and_flagged():
    f = kf(STABLE)
    f.step(0.2, 0.1)
    prior = f.state_prior
    est = f.correct(math.nan)
    assert not est.measurement_used and math.isnan(est.innovation_bar)
    assert est.state_filtered == prior
    with pytest.raises(ValueError, match="finite"):
        f.predict(math.inf)


def test_make_step_returns_the_next_state():
    f = kf(STABLE)
    g = kf(STABLE)
    x = f.make_step(0.4, 0.2)
    est = g.step(0.4, 0.2)
    np.testing.assert_allclose(x, est.state_next)
    assert est.state == est.state_next
    assert est.output_next_bar == pytest.approx(float(g.filter_model.C[0] @ x))


def test_plain_form_gives_the_mpc_the_increment_and_the_measured_output():
    f = KalmanFilter(STABLE, KalmanParameters(form="plain"), y_op_bar=1.0)
    e0 = f.correct(1.2)
    np.testing.assert_allclose(e0.mpc_state[:2], 0.0)   # no previous estimate yet
    assert e0.mpc_state[2] == pytest.approx(0.2)
    f.predict(0.3)
    e1 = f.correct(1.25)
    np.testing.assert_allclose(e1.mpc_state[:2],
                               np.array(e1.state_filtered) - np.array(e0.state_filtered))
    assert e1.mpc_state[2] == pytest.approx(0.25)
    assert incremental_model(STABLE).A.shape == (3, 3)
