"""Multirate q-Markov Cover identification (airbrake_ros.core.ident.qmarkov).

The data come from the experiment of the paper's section 3.2 in simulation: a known
second-order plant (Table 1, Eq. 3) under a P controller u = Kp (r - y) + e, e the held
PRBS, simulated sample by sample until the periodic steady state, the settling period
dropped. Measurement noise is added to y before the controller sees it (as on the bench).
"""

import json
import math

import numpy as np
import pytest

from airbrake_ros.core.ident import prbs
from airbrake_ros.core.ident import qmarkov as qm
from airbrake_ros.core.ident.arx import arx_least_squares
from airbrake_ros.core.ident.qmarkov import IdentificationError
from airbrake_ros.core.models.second_order import SecondOrderModel
from airbrake_ros.core.models.statespace import StateSpaceModel

TABLE1 = {
    2: (0.01497, 0.01529, -1.923, 0.9226),
    3: (0.01482, 0.01585, -1.912, 0.913),
    4: (0.01474, 0.01851, -1.9, 0.902),
}
KP = 1.0  # command per bar: closed-loop poles |z| = 0.968, 0.964, 0.959 (checked below)
K = 12


def simulate_loop(theta, kp, e, noise=None, y_op=0.0):
    """Eq. 3 plant (controllable form of Eq. 5) in deviations, u = kp (0 - y_meas) + e."""
    t1, t2, t3, t4 = theta
    x1 = x2 = 0.0
    n = e.size
    v = np.zeros(n) if noise is None else noise
    y = np.empty(n)
    u = np.empty(n)
    for k, (ek, vk) in enumerate(zip(e.tolist(), v.tolist())):
        ym = t1 * x1 + t2 * x2 + vk  # D = 0: y(k) does not see u(k)
        uk = -kp * ym + ek
        y[k] = ym
        u[k] = uk
        x1, x2 = -t3 * x1 - t4 * x2 + uk, x1
    return u, y + y_op


def experiment(theta, *, kp=KP, order=7, magnitude=0.8, variant="negated_repeat",
               periods=1, noise_std=0.0, seed=0, y_op=3.0):
    """Excitation, output, total command and the PRBS period (slow samples) of a run:
    one settling period, then ``periods`` whole periods kept."""
    s = prbs.sequence(order, magnitude, 1, variant)
    e = prbs.hold(np.tile(s, 1 + periods), K)
    noise = None
    if noise_std:
        noise = noise_std * np.random.default_rng(seed).standard_normal(e.size)
    u, y = simulate_loop(theta, kp, e, noise, y_op)
    cut = s.size * K
    return e[cut:], y[cut:], u[cut:], s.size


def eq5(theta):
    """The Eq. 3 model of ``theta`` in the controllable form of Eq. 5."""
    return SecondOrderModel(*theta).to_state_space()


def rel_err(theta, ref):
    return np.abs(np.asarray(theta) - np.asarray(ref)) / np.abs(np.asarray(ref))


# --------------------------------------------------------------------------------------
# (a) noise-free data of the Table 1 models


@pytest.mark.parametrize("op", [2, 3, 4])
def test_closed_loop_of_table1_is_stable_with_kp(op):
    t1, t2, t3, t4 = TABLE1[op]
    poles = np.roots([1.0, t3 + KP * t1, t4 + KP * t2])
    assert np.max(np.abs(poles)) < 0.97
    if op == 2:  # the open loop itself is unstable at 2 bar
        assert np.max(np.abs(np.roots([1.0, t3, t4]))) > 1.004


@pytest.mark.parametrize("op", [2, 3, 4])
def test_noise_free_theta_of_table1_to_1e4(op):
    e, y, _, P = experiment(TABLE1[op], periods=2)
    res = qm.identify(e, y, hold_samples=K, sequence_period=P, feedback_gain=KP)
    assert res.theta is not None
    assert rel_err(res.theta, TABLE1[op]).max() < 1e-4
    assert res.warnings == []
    assert res.dq_psd
    assert res.supported_order == 2
    assert res.singular_values[2] / res.singular_values[0] < 1e-9
    # the open-loop plant itself, unstable at 2 bar, comes out of the stable loop
    true_poles = np.sort(np.abs(np.roots([1.0, *TABLE1[op][2:]])))
    assert np.sort(np.abs(res.model.poles)) == pytest.approx(true_poles, abs=1e-6)
    assert res.output_mean == pytest.approx(3.0, abs=1e-9)  # the operating point
    json.dumps(res.report())


def test_noise_free_order10_k12_one_period():
    e, y, _, P = experiment(TABLE1[2], order=10, periods=1)
    assert e.size == 2 * 1023 * 12
    res = qm.identify(e, y, hold_samples=K, sequence_period=P, feedback_gain=KP)
    assert rel_err(res.theta, TABLE1[2]).max() < 1e-4
    assert res.n_periods == 1 and res.antiperiodic
    assert res.markov_error < 1e-8 and res.response_error < 1e-8


@pytest.mark.parametrize("variant", ["mls", "inverse_repeat"])
def test_noise_free_other_prbs_variants(variant):
    e, y, _, P = experiment(TABLE1[3], variant=variant, periods=2)
    res = qm.identify(e, y, hold_samples=K, sequence_period=P, feedback_gain=KP)
    assert rel_err(res.theta, TABLE1[3]).max() < 1e-4
    assert res.antiperiodic == (variant != "mls")


def test_open_loop_data_of_a_stable_plant_kp_zero():
    e, y, _, P = experiment(TABLE1[4], kp=0.0, order=8)
    res = qm.identify(e, y, hold_samples=K, sequence_period=P, feedback_gain=0.0)
    assert rel_err(res.theta, TABLE1[4]).max() < 1e-4
    assert np.allclose(res.model.A, res.closed_loop.A)


def test_lifted_markov_parameters_follow_the_hold_timing():
    # H_j[i] is the response at fast sample jK + i to a unit PRBS value applied (and held)
    # from fast sample 0: H_0[0] = 0 (D = 0), H_0[1] = CB, ...
    theta = TABLE1[3]
    T = qm.closed_loop_from_open_loop(eq5(theta), KP)
    pulse = np.zeros(40 * K)
    pulse[:K] = 1.0
    x = np.zeros((2, 1))
    g = np.empty(pulse.size)
    for k, ek in enumerate(pulse):
        g[k] = (T.C @ x)[0, 0]
        x = T.A @ x + T.B * ek
    e, y, _, P = experiment(theta, periods=1, y_op=0.0)
    rec = qm.lift_record(e, y, hold_samples=K, sequence_period=P)
    est = qm.markov_parameters(rec.excitation, rec.output)
    assert est.h.shape[1] == K
    assert est.h[0, 0] == pytest.approx(0.0, abs=1e-12)
    assert est.h[0, 1] == pytest.approx((T.C @ T.B).item(), rel=1e-9)
    assert est.h[:40].ravel() == pytest.approx(g, abs=1e-11)
    lifted = qm.lift_model(T, K)
    assert lifted.markov(40) == pytest.approx(est.h[:40], abs=1e-11)
    assert lifted.D[0, 0] == 0.0 and lifted.D[1, 0] == pytest.approx((T.C @ T.B).item())


def test_mls_closed_form_equals_the_toeplitz_solution():
    theta = TABLE1[4]
    e, y, _, P = experiment(theta, variant="mls", periods=1, y_op=0.0)
    rec = qm.lift_record(e, y, hold_samples=K, sequence_period=P, remove_mean=False)
    closed = qm.mls_markov_closed_form(rec.excitation, rec.output)
    toeplitz = qm.markov_parameters(rec.excitation, rec.output, length=P).h
    assert closed == pytest.approx(toeplitz, abs=1e-12)
    T = qm.closed_loop_from_open_loop(eq5(theta), KP)
    assert closed[:30] == pytest.approx(qm.lift_model(T, K).markov(30), abs=1e-12)
    # the MLS autocorrelation is two-valued, the correction it needs is not negligible
    Ree = qm.autocorrelation(rec.excitation)
    assert Ree[0] == pytest.approx(0.64) and Ree[1:] == pytest.approx(-0.64 / P)


def test_lift_and_recover_fast_model_roundtrip():
    G = eq5(TABLE1[2])
    T = qm.closed_loop_from_open_loop(G, KP)
    lifted = qm.lift_model(T, K)
    assert lifted.A == pytest.approx(np.linalg.matrix_power(T.A, K))
    back = qm.fast_from_lifted(lifted, K, feedthrough=False)
    assert back.markov(60) == pytest.approx(T.markov(60), abs=1e-12)
    with pytest.raises(IdentificationError, match="order <= 1"):
        qm.fast_from_lifted(qm.lift_model(T, 2), 2)


def test_closed_loop_to_open_loop_sign_convention():
    G = eq5(TABLE1[3])
    T = qm.closed_loop_from_open_loop(G, 2.0)
    # T from e to y of the simulated loop u = -Kp y + e
    e = np.zeros(60)
    e[0] = 1.0
    _, y = simulate_loop(TABLE1[3], 2.0, e)
    assert T.markov(60)[:, 0] == pytest.approx(y, abs=1e-14)
    back = qm.open_loop_from_closed_loop(T, 2.0)
    assert SecondOrderModel.from_state_space(back).theta == pytest.approx(TABLE1[3],
                                                                     rel=1e-12)
    same = qm.open_loop_from_closed_loop(G, 0.0)
    assert np.array_equal(same.A, G.A) and np.array_equal(same.B, G.B)
    # transfer functions: G = N / (Dc - Kp N)
    num, den = T.transfer_function()
    gnum, gden = qm.open_loop_tf_from_closed_loop(num, den, 2.0)
    t1, t2, t3, t4 = TABLE1[3]
    assert gnum == pytest.approx([0.0, t1, t2], abs=1e-12)
    assert gden == pytest.approx([1.0, t3, t4], abs=1e-12)


# --------------------------------------------------------------------------------------
# (b) measurement noise, (e) Fig. 4 errors


NOISE_LEVELS = (0.0025, 0.005, 0.01, 0.02, 0.04)  # bar, on a +/- 0.5 bar response
SEEDS = range(4)


@pytest.fixture(scope="module")
def noise_sweep():
    """theta errors, Markov and response errors per noise level (median over seeds);
    PRBS magnitude 0.16 gives a +/- 0.5 bar response at 2 bar."""
    theta = TABLE1[2]
    e, y0, _, P = experiment(theta, magnitude=0.16, periods=2)
    assert 0.45 < np.ptp(y0) / 2 < 0.55
    out = {}
    for sigma in (0.0,) + NOISE_LEVELS:
        errs, merr, rerr = [], [], []
        for seed in SEEDS:
            _, y, _, _ = experiment(theta, magnitude=0.16, periods=2, noise_std=sigma,
                                    seed=seed)
            res = qm.identify(e, y, hold_samples=K, sequence_period=P, feedback_gain=KP)
            errs.append(rel_err(res.theta, theta))
            merr.append(res.markov_error)
            rerr.append(res.response_error)
        out[sigma] = (np.median(errs, axis=0), float(np.median(merr)),
                      float(np.median(rerr)))
    return out


def test_noise_degrades_theta_gracefully(noise_sweep):
    worst = np.array([noise_sweep[s][0].max() for s in NOISE_LEVELS])
    # grows with the noise (loosely monotone) and about linearly
    assert np.all(worst[1:] > 0.7 * worst[:-1])
    assert worst[-1] > 4.0 * worst[0]
    ratio = worst / np.array(NOISE_LEVELS)
    assert ratio.max() / ratio.min() < 4.0
    # realistic noise, 0.01 bar on +/- 0.5 bar: poles to 0.5 %, numerator to 10 %
    at = noise_sweep[0.01][0]
    assert at[2:].max() < 5e-3
    assert at[:2].max() < 0.10


def test_markov_and_response_errors_zero_without_noise_and_grow(noise_sweep):
    _, m0, r0 = noise_sweep[0.0]
    assert m0 < 1e-8 and r0 < 1e-8
    m = [noise_sweep[s][1] for s in NOISE_LEVELS]
    r = [noise_sweep[s][2] for s in NOISE_LEVELS]
    assert all(b > a for a, b in zip(m, m[1:]))
    assert all(b > a for a, b in zip(r, r[1:]))
    # the response error is the noise-to-signal ratio: 0.01 bar on 0.5 bar is ~3 %
    assert 0.01 < noise_sweep[0.01][2] < 0.06


# --------------------------------------------------------------------------------------
# (c) independent methods on the same data


def _arx_theta(e, y, kp):
    """Least-squares ARX on the loop (e -> y), then the same closed-loop recovery."""
    num, den = arx_least_squares(e, y - y.mean())
    gnum, gden = qm.open_loop_tf_from_closed_loop(num, den, kp)
    return np.r_[gnum[1:], gden[1:]]


def test_arx_agrees_without_noise_and_is_biased_with_noise():
    theta = TABLE1[2]
    e, y, u, P = experiment(theta, periods=2)
    assert rel_err(_arx_theta(e, y, KP), theta).max() < 1e-8
    # direct ARX on (u, y) spans the same regressors as on (e, y): same answer
    num, den = arx_least_squares(u - u.mean(), y - y.mean())
    assert np.r_[num[1:], den[1:]] == pytest.approx(theta, rel=1e-8)
    qm_err, arx_err = [], []
    for seed in range(3):
        _, yn, _, _ = experiment(theta, periods=2, noise_std=0.01, seed=seed)
        res = qm.identify(e, yn, hold_samples=K, sequence_period=P, feedback_gain=KP)
        qm_err.append(rel_err(res.theta, theta))
        arx_err.append(rel_err(_arx_theta(e, yn, KP), theta))
    qm_err, arx_err = np.mean(qm_err, axis=0), np.mean(arx_err, axis=0)
    # output noise biases the equation-error fit; the q-Markov Cover is not biased
    assert np.all(qm_err < arx_err)


def test_n4sid_from_nfoursid_on_the_same_data():
    pd = pytest.importorskip("pandas")
    nfoursid = pytest.importorskip("nfoursid.nfoursid")
    theta = TABLE1[2]
    e, y, _, P = experiment(theta, periods=2)
    out = {}
    for sigma in (0.0, 0.01):
        yn = y if sigma == 0 else y + sigma * np.random.default_rng(7).standard_normal(
            y.size)
        frame = pd.DataFrame({"e": e, "y": yn - yn.mean()})
        n4 = nfoursid.NFourSID(frame, output_columns=["y"], input_columns=["e"],
                               num_block_rows=16)
        n4.subspace_identification()
        ss, _ = n4.system_identification(rank=2)
        T = StateSpaceModel(np.asarray(ss.a), np.asarray(ss.b), np.asarray(ss.c),
                            np.zeros((1, 1)))
        g = SecondOrderModel.from_state_space(qm.open_loop_from_closed_loop(T, KP)).theta
        res = qm.identify(e, yn, hold_samples=K, sequence_period=P, feedback_gain=KP)
        out[sigma] = (rel_err(g, theta), rel_err(res.theta, theta))
    assert out[0.0][0].max() < 1e-6 and out[0.0][1].max() < 1e-6
    n4_err, qm_err = out[0.01]
    assert n4_err.max() < 0.05 and qm_err.max() < 0.05
    assert n4_err[2:].max() < 1e-3 and qm_err[2:].max() < 1e-3


# --------------------------------------------------------------------------------------
# (d) bad input


@pytest.fixture(scope="module")
def clean():
    e, y, u, P = experiment(TABLE1[3], periods=2)
    return e, y, u, P


def test_record_shorter_than_one_period(clean):
    e, y, _, P = clean
    with pytest.raises(IdentificationError,
                       match=r"record of 800 samples is shorter than one PRBS period of "
                             r"3048 samples at K=12.*lower PRBS order"):
        qm.identify(e[:800], y[:800], hold_samples=K, sequence_period=P)


def test_lengths_and_rates_that_differ(clean):
    e, y, _, P = clean
    with pytest.raises(IdentificationError, match="differ in length"):
        qm.identify(e, y[:-5], hold_samples=K, sequence_period=P)
    with pytest.raises(IdentificationError, match=r"prbs\.hold"):
        qm.identify(e[::K], y, hold_samples=K, sequence_period=P)
    with pytest.raises(IdentificationError, match="PRBS rate"):
        qm.identify(e, y[::K], hold_samples=K, sequence_period=P)


def test_not_a_whole_number_of_periods(clean):
    e, y, _, P = clean
    n = e.size - 500
    with pytest.raises(IdentificationError,
                       match=r"not a whole number of PRBS periods .*keep the last 3048"):
        qm.identify(e[-n:], y[-n:], hold_samples=K, sequence_period=P)


def test_record_not_starting_at_a_hold(clean):
    e, y, _, P = clean
    e2, y2 = np.roll(e, 5), np.roll(y, 5)
    with pytest.raises(IdentificationError, match="drop the first 5 samples"):
        qm.identify(e2, y2, hold_samples=K, sequence_period=P)


def test_wrong_sequence_period(clean):
    e, y, _, P = clean
    with pytest.raises(IdentificationError, match=rf"sequence_period={P}"):
        qm.identify(e, y, hold_samples=K, sequence_period=P // 2)
    with pytest.raises(IdentificationError, match=rf"sequence_period={P}"):
        qm.identify(np.tile(e, 2), np.tile(y, 2), hold_samples=K, sequence_period=2 * P)


def test_nan_in_the_data(clean):
    e, y, _, P = clean
    bad = y.copy()
    bad[[17, 400]] = np.nan
    with pytest.raises(IdentificationError,
                       match=r"output has 2 NaN/inf samples \(first at index 17\)"):
        qm.identify(e, bad, hold_samples=K, sequence_period=P)
    bad = e.copy()
    bad[-1] = np.inf
    with pytest.raises(IdentificationError, match=r"excitation has 1 NaN/inf"):
        qm.identify(bad, y, hold_samples=K, sequence_period=P)
    with pytest.raises(IdentificationError, match="identically zero"):
        qm.identify(0 * e, y, hold_samples=K, sequence_period=P)
    with pytest.raises(IdentificationError, match="did not respond to the excitation"):
        qm.identify(e, 0 * y + 4.0, hold_samples=K, sequence_period=P)


def test_order_higher_than_the_data_support(clean):
    e, y, _, P = clean
    # noise-free second-order data: a third state does not exist
    with pytest.raises(IdentificationError, match="use order <= 2"):
        qm.identify(e, y, hold_samples=K, sequence_period=P, feedback_gain=KP, order=3)
    # noisy data: the third singular value sits at the noise level
    _, yn, _, _ = experiment(TABLE1[3], periods=2, noise_std=0.01)
    res = qm.identify(e, yn, hold_samples=K, sequence_period=P, feedback_gain=KP,
                      order=3)
    assert res.theta is None and res.supported_order == 2
    msg = " ".join(res.warnings)
    assert "order 3 requested but only 2 singular values" in msg and "s3=" in msg
    assert "use order=2" in msg
    with pytest.raises(IdentificationError, match="q <= "):
        qm.identify(e, y, hold_samples=K, sequence_period=P, q=200)
    with pytest.raises(IdentificationError, match="q >= 2"):
        qm.identify(e, y, hold_samples=K, sequence_period=P, q=1)


def test_non_psd_data_matrix_is_clipped_with_a_warning(clean):
    e, _, _, P = clean
    _, yn, _, _ = experiment(TABLE1[3], periods=2, noise_std=0.01)
    res = qm.identify(e, yn, hold_samples=K, sequence_period=P, feedback_gain=KP,
                      covariances="record")
    assert not res.dq_psd and res.dq_min_eigenvalue < 0
    msg = " ".join(res.warnings)
    assert "not positive semidefinite" in msg and "clipped to zero" in msg
    assert "covariances='truncated'" in msg
    assert rel_err(res.theta, TABLE1[3])[2:].max() < 0.01  # still usable
    # the default estimator is positive semidefinite by construction
    res = qm.identify(e, yn, hold_samples=K, sequence_period=P, feedback_gain=KP)
    assert res.dq_psd
    # a D_q with fewer positive eigenvalues than the order cannot be realised
    rng = np.random.default_rng(0)
    U = np.linalg.qr(rng.standard_normal((24, 24)))[0]
    Dq = U @ np.diag([1.0, -0.5] + [0.0] * 22) @ U.T
    chk = qm.check_psd(Dq)
    assert not chk.is_psd and chk.n_negative == 1
    with pytest.raises(IdentificationError, match="use order <= 1"):
        qm.qmarkov_cover(Dq, np.ones((2, 12)), q=2, order=2)


def test_saturation_and_supply_pressure_warnings(clean):
    e, y, u, P = clean
    u_sat = np.clip(u, -1.0, 1.0)
    frac = np.mean(np.abs(u) >= 1.0 - 0.01)
    w = qm.check_saturation(u_sat, None, (-1.0, 1.0))
    assert len(w) == 2 and all("valve command at its" in s for s in w)
    total = sum(float(s.split(" in ")[1].split(" %")[0]) for s in w)
    assert total == pytest.approx(100 * frac, rel=0.02)
    assert "lower the PRBS magnitude" in w[0]
    assert qm.check_saturation(0.5 * u / np.abs(u).max(), None) == []
    # a chamber at supply pressure (5.8 bar) during part of the test
    p = np.clip(y + 2.5, 0.0, 5.8)
    w = qm.check_saturation(None, p, None, (1.0, 5.8))
    assert len(w) == 1 and "chamber pressure at its upper limit 5.8" in w[0]
    assert len(qm.check_saturation(None, p, None, (None, 5.8))) == 1  # one-sided
    assert qm.check_saturation(None, p, None, (0.0, None)) == []
    res = qm.identify(e, y, hold_samples=K, sequence_period=P, feedback_gain=KP,
                      valve_command=u_sat, chamber_pressure=p, pressure_limits=(1.0, 5.8))
    assert sum("limit" in s for s in res.warnings) == 3


def test_prbs_period_too_short_for_the_loop():
    e, y, _, P = experiment(TABLE1[3], order=4, periods=2)
    res = qm.identify(e, y, hold_samples=K, sequence_period=P, feedback_gain=KP)
    msg = " ".join(res.warnings)
    assert "has not settled within" in msg and "higher PRBS order" in msg


def test_unknown_options():
    with pytest.raises(IdentificationError, match="truncated, record"):
        qm.output_covariances(None, 1.0, 2, method="bogus")
    e, y, _, P = experiment(TABLE1[3], periods=1)
    with pytest.raises(IdentificationError, match="Kp >= 0"):
        qm.identify(e, y, hold_samples=K, sequence_period=P, feedback_gain=-1.0)
    with pytest.raises(IdentificationError, match="hold_samples"):
        qm.identify(e, y, hold_samples=0, sequence_period=P)


# --------------------------------------------------------------------------------------
# pieces


def test_data_matrix_is_observability_gramian_form_for_exact_data():
    T = qm.closed_loop_from_open_loop(eq5(TABLE1[4]), KP)
    lifted = qm.lift_model(T, K)
    h = lifted.markov(200)
    est = qm.MarkovEstimate(h, np.zeros((1, K)), False, 0.0, 0.0)
    W = 0.64
    q = 4
    R = qm.output_covariances(est, W, q)
    Dq = qm.data_matrix(R, h, W, q)
    # D_q = O_q X O_q^T with X the state covariance at the start of a hold
    import scipy.linalg as sla
    X = sla.solve_discrete_lyapunov(lifted.A, W * lifted.B @ lifted.B.T)
    obs = np.vstack([lifted.C @ np.linalg.matrix_power(lifted.A, i) for i in range(q)])
    assert Dq == pytest.approx(obs @ X @ obs.T, abs=1e-12)
    cover, factor = qm.qmarkov_cover(Dq, h, q=q, order=2)
    assert cover.markov(q) == pytest.approx(h[:q], abs=1e-10)
    assert qm.covariance_error(cover, R, W, q) < 1e-9
    fast = qm.fast_from_factor(factor, h, hold_samples=K, q=q)
    assert fast.markov(50) == pytest.approx(T.markov(50), abs=1e-10)


def test_theta_helpers_roundtrip():
    G = eq5(TABLE1[2])
    assert SecondOrderModel.from_state_space(G).theta == pytest.approx(TABLE1[2],
                                                                      rel=1e-14)
    num, den = G.transfer_function()
    assert num[1:] == pytest.approx(TABLE1[2][:2]) and den[1:] == pytest.approx(
        TABLE1[2][2:])
    with pytest.raises(ValueError, match="second-order"):
        SecondOrderModel.from_state_space(StateSpaceModel(np.eye(3), np.ones((3, 1)),
                                                          np.ones((1, 3)), np.zeros((1, 1))))
    assert math.isnan(qm.covariance_error(qm.lift_model(G, K), np.ones((2, K, K)), 1.0,
                                          2))  # unstable at 2 bar
