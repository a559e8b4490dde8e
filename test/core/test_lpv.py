"""The second-order model of Eq. 3 / Eq. 5 (airbrake_ros.core.models.second_order) and the
LPV model of sections 3.2-3.3 (airbrake_ros.core.models.lpv)."""

import math
from pathlib import Path

import numpy as np
import pytest

from airbrake_ros.core.models.lpv import LpvModel, eq4_ratios, simplified
from airbrake_ros.core.models.second_order import SecondOrderModel
from airbrake_ros.core.models.statespace import StateSpaceModel
from airbrake_ros.system.lpv_file import load_lpv, load_paper_lpv

PAPER_FILE = Path(__file__).resolve().parents[2] / "config" / "lpv_paper.yaml"

# Table 1 of the paper, typed in independently of config/lpv_paper.yaml.
TABLE1 = {
    2: (0.01497, 0.01529, -1.923, 0.9226),
    3: (0.01482, 0.01585, -1.912, 0.913),
    4: (0.01474, 0.01851, -1.9, 0.902),
}


@pytest.fixture(scope="module")
def paper():
    return load_lpv(PAPER_FILE)


def model(theta=(0.01482, 0.01585, -1.912, 0.913), p_bar=3.0, ts=0.01):
    return SecondOrderModel(*theta, sample_time_s=ts, operating_point_gauge_pa=p_bar * 1e5)


def three_point_lpv():
    return LpvModel(tuple(model(TABLE1[b], b) for b in (2, 3, 4)), source="test")


def assert_poles(actual, expected, tol):
    actual = sorted(actual, key=lambda z: (-z.real, -z.imag))
    expected = sorted(expected, key=lambda z: (-z.real, -z.imag))
    assert len(actual) == len(expected)
    for a, e in zip(actual, expected):
        assert abs(a - e) <= tol, (actual, expected)


# ----------------------------------------------------------------------------------------
# The paper's preset and the numbers of the paper README


def test_preset_is_table1_exactly(paper):
    assert paper.source == "paper Table 1"
    assert paper.sample_time_s == 0.01
    assert list(paper.operating_points_gauge_pa) == [2e5, 3e5, 4e5]
    for m, b in zip(paper, (2, 3, 4)):
        assert m.theta == TABLE1[b]  # bit-exact: the printed digits, nothing else


@pytest.mark.parametrize("bar, poles", [
    (2, [1.0049, 0.9181]),
    (3, [0.9866, 0.9254]),
    (4, [0.9724, 0.9276]),
])
def test_table1_poles_as_in_readme(paper, bar, poles):
    m = paper.at(bar * 1e5)
    assert_poles(m.poles, poles, 1e-4)
    # the poles are the roots of the denominator
    assert_poles(m.poles, np.roots(m.denominator), 1e-12)


# The README prints 3 significant digits: within half a unit of the last digit (the exact
# values from the 4-digit coefficients are -75.65, 30.67 and 16.625).
@pytest.mark.parametrize("bar, gain, exact", [
    (2, -75.6, -0.03026 / 0.0004), (3, 30.7, 0.03067 / 0.001), (4, 16.6, 0.03325 / 0.002)])
def test_table1_dc_gains_as_in_readme(paper, bar, gain, exact):
    m = paper.at(bar * 1e5)
    assert m.dc_gain == pytest.approx(gain, abs=0.05 + 1e-9)
    assert m.dc_gain == pytest.approx(exact, rel=1e-9)
    t1, t2, t3, t4 = TABLE1[bar]
    assert m.dc_gain == pytest.approx((t1 + t2) / (1 + t3 + t4), rel=1e-12)


@pytest.mark.parametrize("bar, poles", [
    (2, [0.9995, 0.9235]),
    (3, [0.956 + 0.062j, 0.956 - 0.062j]),
    (4, [0.950 + 0.097j, 0.950 - 0.097j]),
])
def test_simplified_poles_as_in_readme(paper, bar, poles):
    m = simplified(paper).at(bar * 1e5)
    tol = 1e-4 if bar == 2 else 1e-3  # the README prints 3 decimals for the complex pairs
    assert_poles(m.poles, poles, tol)


@pytest.mark.parametrize("bar, gain, exact", [
    (2, 757.0, 757.235), (3, 5.34, 5.340902777777), (4, 2.78, 2.7775)])
def test_simplified_dc_gains_as_in_readme(paper, bar, gain, exact):
    m = simplified(paper.at(bar * 1e5))
    assert m.dc_gain == pytest.approx(gain, rel=1e-3)
    assert m.dc_gain == pytest.approx(exact, rel=1e-9)


def test_table1_ratios_are_about_the_papers_constants(paper):
    table = paper.ratio_table()
    assert table.operating_points_gauge_pa == (2e5, 3e5, 4e5)
    for r1, r4, b in zip(table.theta1_per_theta3, table.theta4_per_theta3, (2, 3, 4)):
        t1, _, t3, t4 = TABLE1[b]
        assert (r1, r4) == (t1 / t3, t4 / t3)
        assert r1 == pytest.approx(-0.0078, abs=0.00006)
        assert r4 == pytest.approx(-0.48, abs=0.006)
    assert table.mean_theta1_per_theta3 == pytest.approx(-0.00776, abs=1e-5)
    assert table.mean_theta4_per_theta3 == pytest.approx(-0.4773, abs=1e-4)
    assert table.spread_theta1_per_theta3 == pytest.approx(3.37e-5, rel=0.01)
    assert table.spread_theta4_per_theta3 == pytest.approx(5.03e-3, rel=0.01)


def test_preset_is_nearly_integrating_and_ill_conditioned(paper):
    two = paper.at(2e5)
    assert two.denominator_at_one == pytest.approx(-0.0004, abs=1e-12)
    assert not two.is_stable  # the 1.0049 pole
    assert two.dc_gain_condition > 9000  # 4 printed digits cannot fix this gain
    assert paper.at(4e5).is_stable


def test_time_constants_only_for_real_poles_in_unit_interval(paper):
    taus = paper.at(2e5).time_constants_s
    assert math.isnan(taus[0])  # pole 1.0049 > 1
    assert taus[1] == pytest.approx(-0.01 / math.log(0.918115), rel=1e-4)
    taus4 = paper.at(4e5).time_constants_s
    for tau, p in zip(taus4, paper.at(4e5).poles):
        assert tau == pytest.approx(-0.01 / math.log(p.real), rel=1e-12)
    assert taus4[0] == pytest.approx(0.3568, abs=1e-4)
    complex_pair = simplified(paper.at(3e5)).time_constants_s
    assert all(math.isnan(t) for t in complex_pair)


def test_preset_loads_through_the_config_helper(paper):
    assert load_paper_lpv() == paper


# ----------------------------------------------------------------------------------------
# SecondOrderModel


def test_dc_gain_of_an_integrator_is_inf_or_nan():
    integ = SecondOrderModel(0.01, 0.02, -1.5, 0.5)  # poles 1 and 0.5
    assert integ.denominator_at_one == 0.0
    assert integ.dc_gain == math.inf
    assert integ.dc_gain_condition == math.inf
    assert math.isnan(SecondOrderModel(0.01, -0.01, -1.5, 0.5).dc_gain)
    # one ulp-level residue is still an integrator, not 1e15
    near = SecondOrderModel(0.01, 0.02, float(np.nextafter(-1.5, 0.0)), 0.5)
    assert 0.0 < near.denominator_at_one < 1e-15
    assert near.dc_gain == math.inf
    # but a small honest residue gives the finite gain
    assert SecondOrderModel(0.01, 0.02, -1.5, 0.499).dc_gain == pytest.approx(-30.0)


def test_poles_zeros_numerator_denominator():
    m = SecondOrderModel(0.5, -0.25, -1.1, 0.3)  # roots 0.6, 0.5; zero 0.5
    assert_poles(m.poles, [0.6, 0.5], 1e-15)
    assert np.allclose(m.zeros, [0.5])
    assert list(m.numerator) == [0.5, -0.25]
    assert list(m.denominator) == [1.0, -1.1, 0.3]
    assert SecondOrderModel(0.0, 1.0, 0.0, 0.0).zeros.size == 0
    assert_poles(SecondOrderModel(0.0, 1.0, 0.0, 0.0).poles, [0, 0], 0)


def test_values_are_plain_floats_and_validated():
    m = SecondOrderModel(np.float64(0.1), 1, 2, 3, sample_time_s=np.float32(0.5))
    assert type(m.theta1) is float and type(m.theta2) is float
    assert repr(m.theta1) == "0.1"
    with pytest.raises(ValueError, match="theta3 must be finite"):
        SecondOrderModel(0.1, 0.1, math.nan, 0.1)
    with pytest.raises(ValueError, match="theta2 must be a finite number"):
        SecondOrderModel(0.1, "x", 0.1, 0.1)
    with pytest.raises(ValueError, match="sample_time_s must be > 0"):
        SecondOrderModel(0.1, 0.1, 0.1, 0.1, sample_time_s=0.0)
    with pytest.raises(ValueError, match="sample_time_s must be finite"):
        SecondOrderModel(0.1, 0.1, 0.1, 0.1, sample_time_s=math.inf)
    with pytest.raises(ValueError, match="operating_point_gauge_pa"):
        SecondOrderModel(0.1, 0.1, 0.1, 0.1, operating_point_gauge_pa=math.inf)


def test_state_space_of_simplified_model_is_eq5_exactly(paper):
    for m in paper:
        alpha1, alpha2 = m.theta3, m.theta2
        ss = simplified(m).to_state_space()
        a, b, c, d = ss.A, ss.B, ss.C, ss.D
        assert np.array_equal(a, np.array([[-alpha1, 0.48 * alpha1], [1.0, 0.0]]))
        assert np.array_equal(b, np.array([[1.0], [0.0]]))
        assert np.array_equal(c, np.array([[-0.0078 * alpha1, alpha2]]))
        assert np.array_equal(d, np.zeros((1, 1)))


def test_state_space_is_the_transfer_function():
    m = model()
    ss = m.to_state_space()
    a, b, c = ss.A, ss.B, ss.C
    assert ss.sample_time_s == m.sample_time_s
    for z in (0.3 + 0.4j, -2.0, 1.7j):
        tf = np.polyval(m.numerator, z) / np.polyval(m.denominator, z)
        ss = (c @ np.linalg.solve(z * np.eye(2) - a, b))[0, 0]
        assert ss == pytest.approx(tf, rel=1e-12)


def test_simulation_methods_agree_with_the_difference_equation():
    m = model()
    u = np.random.default_rng(1).uniform(-0.8, 0.8, 400)
    t1, t2, t3, t4 = m.theta
    y_ref = np.zeros(len(u))
    for k in range(len(u)):  # y(k) = -t3 y(k-1) - t4 y(k-2) + t1 u(k-1) + t2 u(k-2)
        def past(seq, j):
            return seq[j] if j >= 0 else 0.0
        y_ref[k] = (-t3 * past(y_ref, k - 1) - t4 * past(y_ref, k - 2)
                    + t1 * past(u, k - 1) + t2 * past(u, k - 2))
    y_tf = m.simulate(u)
    y_ss = m.simulate(u, method="state_space")
    assert np.allclose(y_tf, y_ref, rtol=1e-10, atol=1e-12)
    assert np.allclose(y_ss, y_ref, rtol=1e-10, atol=1e-12)
    assert y_tf[0] == 0.0  # strictly proper
    # and with the generic matrices of to_state_space
    ss = m.to_state_space()
    a, b, c = ss.A, ss.B, ss.C
    x = np.zeros((2, 1))
    y_mat = []
    for uk in u:
        y_mat.append((c @ x)[0, 0])
        x = a @ x + b * uk
    assert np.allclose(y_mat, y_ref, rtol=1e-10, atol=1e-12)


def test_initial_conditions_agree_between_methods():
    m = model()
    u = np.random.default_rng(2).normal(size=200)
    x0 = np.array([0.3, -0.2])
    assert np.allclose(m.simulate(u, x0=x0), m.simulate(u, x0=x0, method="state_space"),
                       rtol=1e-10, atol=1e-12)
    y_past = [0.25, 0.2]  # y(-1), y(-2)
    y_tf = m.simulate(u, y0=y_past)
    t1, t2, t3, t4 = m.theta
    assert y_tf[0] == pytest.approx(-t3 * 0.25 - t4 * 0.2, rel=1e-14)
    assert y_tf[1] == pytest.approx(-t3 * y_tf[0] - t4 * 0.25 + t1 * u[0], rel=1e-12)
    assert np.allclose(y_tf, m.simulate(u, y0=y_past, method="state_space"),
                       rtol=1e-10, atol=1e-12)
    # a scalar y0 means "resting at y0": y(-1) = y(-2)
    assert np.array_equal(m.simulate(u, y0=0.1), m.simulate(u, y0=[0.1, 0.1]))
    with pytest.raises(ValueError, match="not both"):
        m.simulate(u, y0=0.1, x0=x0)


def test_simulate_validates_inputs():
    m = model()
    with pytest.raises(ValueError, match="1-D"):
        m.simulate(np.zeros((3, 2)))
    with pytest.raises(ValueError, match="finite"):
        m.simulate([0.0, math.nan])
    with pytest.raises(ValueError, match="method"):
        m.simulate([0.0], method="euler")
    with pytest.raises(ValueError, match="x0"):
        m.simulate([0.0], x0=[1.0, 2.0, 3.0])
    assert m.simulate([]).shape == (0,)


def test_step_response_reaches_the_dc_gain_of_a_stable_model():
    m = SecondOrderModel(0.02, 0.01, -1.5, 0.56)  # poles 0.8, 0.7
    y = m.step_response(300)
    assert y.shape == (300,) and y[0] == 0.0
    assert y[-1] == pytest.approx(m.dc_gain, rel=1e-9)
    assert np.array_equal(m.step_response(10, 2.0), 2.0 * m.step_response(10))
    with pytest.raises(ValueError, match="non-negative integer"):
        m.step_response(-1)


def test_from_state_space_round_trip():
    m = model(p_bar=3.0)
    back = SecondOrderModel.from_state_space(m.to_state_space(),
                                             operating_point_gauge_pa=3e5)
    assert back == m  # the canonical form gives theta back exactly


def test_similarity_transform_gives_the_same_theta():
    rng = np.random.default_rng(3)
    m = model()
    ss = m.to_state_space()
    a, b, c, d = ss.A, ss.B, ss.C, ss.D
    for _ in range(5):
        t = rng.normal(size=(2, 2)) + 2 * np.eye(2)
        ti = np.linalg.inv(t)
        back = SecondOrderModel.from_state_space(StateSpaceModel(t @ a @ ti, t @ b, c @ ti, d))
        assert np.allclose(back.theta, m.theta, rtol=1e-9, atol=1e-12)


def test_from_state_space_accepts_vectors_and_rejects_bad_shapes():
    m = model()
    ss = m.to_state_space()
    a, b, c = ss.A, ss.B, ss.C
    vec = SecondOrderModel.from_state_space(StateSpaceModel(a, b.ravel(), c.ravel()))
    assert np.allclose(vec.theta, m.theta, rtol=1e-14)
    with pytest.raises(ValueError, match="D = 0.5 is not zero"):
        SecondOrderModel.from_state_space(StateSpaceModel(a, b, c, [[0.5]]))
    with pytest.raises(ValueError, match="A must be 2x2"):
        SecondOrderModel.from_state_space(StateSpaceModel(np.eye(3), np.ones(3), np.ones(3)))
    with pytest.raises(ValueError, match="B must be"):
        SecondOrderModel.from_state_space(StateSpaceModel(a, np.ones((2, 2)), c))
    with pytest.raises(ValueError, match="C must be"):
        SecondOrderModel.from_state_space(StateSpaceModel(a, b, np.ones((2, 1))))
    with pytest.raises(ValueError, match="non-finite"):
        SecondOrderModel.from_state_space(StateSpaceModel(a * math.nan, b, c))
    with pytest.raises(ValueError, match="C must be 1x2"):
        SecondOrderModel.from_state_space(StateSpaceModel(a, b, np.ones((3, 2))))


def test_simplified_and_ratios():
    m = model()
    s = simplified(m)
    assert s.theta == (-0.0078 * m.theta3, m.theta2, m.theta3, -0.48 * m.theta3)
    assert eq4_ratios(s) == pytest.approx((-0.0078, -0.48), rel=1e-15)
    custom = simplified(m, theta1_per_theta3=-0.01, theta4_per_theta3=-0.5)
    assert eq4_ratios(custom) == pytest.approx((-0.01, -0.5), rel=1e-15)
    assert s.operating_point_gauge_pa == m.operating_point_gauge_pa
    with pytest.raises(ValueError, match="theta3 is 0"):
        eq4_ratios(SecondOrderModel(0.1, 0.1, 0.0, 0.1))


# ----------------------------------------------------------------------------------------
# LpvModel: weights and scheduling


def test_weights_inside_the_range():
    m = three_point_lpv()
    assert np.allclose(m.weights(2.6e5), [0.4, 0.6, 0.0], rtol=0, atol=1e-15)
    assert np.allclose(m.weights(3.25e5), [0.0, 0.75, 0.25], rtol=0, atol=1e-15)
    for p in np.linspace(2e5, 4e5, 401):
        w = m.weights(p)
        assert np.all(w >= 0.0)
        assert w.sum() == pytest.approx(1.0, abs=1e-15)
        assert np.count_nonzero(w) <= 2
        nz = np.flatnonzero(w)
        assert nz.size == 0 or nz.max() - nz.min() <= 1  # neighbours only
        # the weights reproduce the pressure: convex combination of the design points
        assert w @ m.operating_points_gauge_pa == pytest.approx(p, rel=1e-14)


def test_weights_one_hot_at_points_and_clamped_outside():
    m = three_point_lpv()
    assert list(m.weights(2e5)) == [1.0, 0.0, 0.0]
    assert list(m.weights(3e5)) == [0.0, 1.0, 0.0]
    assert list(m.weights(4e5)) == [0.0, 0.0, 1.0]
    for p in (-1e5, 0.0, 1.999e5):
        assert list(m.weights(p)) == [1.0, 0.0, 0.0]
    for p in (4.0001e5, 8e5, 1e9):
        assert list(m.weights(p)) == [0.0, 0.0, 1.0]


def test_weights_are_continuous_at_the_points():
    m = three_point_lpv()
    for p in (2e5, 3e5, 4e5):
        for eps in (1e-6, 1e-3, 1.0):
            assert np.abs(m.weights(p - eps) - m.weights(p)).max() <= eps / 1e5 + 1e-15
            assert np.abs(m.weights(p + eps) - m.weights(p)).max() <= eps / 1e5 + 1e-15
        below = m.weights(np.nextafter(p, -np.inf))
        above = m.weights(np.nextafter(p, np.inf))
        assert np.abs(below - above).max() < 1e-9


def test_weights_reject_non_finite_pressure():
    m = three_point_lpv()
    with pytest.raises(ValueError, match="p_gauge_pa must be finite"):
        m.weights(math.nan)
    with pytest.raises(ValueError, match="p_gauge_pa"):
        m.at(math.inf)


def test_single_point_lpv_weights_and_at():
    m = LpvModel((model(p_bar=3.0),), source="one")
    for p in (0.0, 3e5, 9e5):
        assert list(m.weights(p)) == [1.0]
        assert m.at(p) == m[0]


def test_at_interpolates_theta_and_holds_outside(paper):
    for design in paper:
        assert paper.at(design.operating_point_gauge_pa) == design
    mid = paper.at(2.5e5)
    expected = [(a + b) / 2 for a, b in zip(TABLE1[2], TABLE1[3])]
    assert np.allclose(mid.theta, expected, rtol=1e-14)
    assert mid.operating_point_gauge_pa == 2.5e5
    assert mid.sample_time_s == 0.01
    q = paper.at(3.7e5)
    assert np.allclose(q.theta, 0.3 * np.array(TABLE1[3]) + 0.7 * np.array(TABLE1[4]),
                       rtol=1e-14)
    assert paper.at(1e5) == paper[0]
    assert paper.at(6e5) == paper[-1]


def test_scheduling_functions_match_at(paper):
    f = paper.scheduling_functions()
    for p in (1e5, 2e5, 2.3e5, 3e5, 3.9e5, 5e5):
        m = paper.at(p)
        assert f.alpha1(p) == m.theta3
        assert f.alpha2(p) == m.theta2
        assert (f.theta1(p), f.theta2(p), f.theta3(p), f.theta4(p)) == m.theta
    grid = np.array([[1e5, 2.5e5], [3.5e5, 6e5]])
    values = f.alpha1(grid)
    assert values.shape == (2, 2)
    assert values[0, 0] == -1.923 and values[1, 1] == -1.9
    assert values[0, 1] == pytest.approx((-1.923 - 1.912) / 2, rel=1e-14)


def test_lpv_validation():
    a, b = model(p_bar=2.0), model(p_bar=3.0)
    with pytest.raises(ValueError, match="at least one"):
        LpvModel(())
    with pytest.raises(ValueError, match="strictly increasing"):
        LpvModel((b, a))
    with pytest.raises(ValueError, match="strictly increasing"):
        LpvModel((a, a))
    with pytest.raises(ValueError, match="one sample time"):
        LpvModel((a, model(p_bar=3.0, ts=0.001)))
    with pytest.raises(ValueError, match="no operating point"):
        LpvModel((SecondOrderModel(0.1, 0.1, -1.0, 0.2),))
    with pytest.raises(TypeError, match="metadata"):
        LpvModel((a,), metadata=[1, 2])


def test_reports(paper):
    other = simplified(paper)
    rows = paper.comparison_table(other)
    assert len(rows) == 6
    assert [r["operating_point_gauge_bar"] for r in rows] == [2.0, 2.0, 3.0, 3.0, 4.0, 4.0]
    assert rows[0]["model"] == "paper Table 1"
    assert rows[1]["model"] == "paper Table 1, simplified (Eq. 4)"
    assert rows[0]["dc_gain"] == pytest.approx(-75.65, rel=1e-6)
    assert rows[1]["dc_gain"] == pytest.approx(757.235, rel=1e-6)
    assert not any(r["interpolated"] for r in rows)
    # other design points: the union, interpolated where a model has no point
    half = LpvModel((model(TABLE1[2], 2.0), model(TABLE1[4], 4.0)), source="ends")
    rows = paper.comparison_table(half, labels=("paper", "ends"))
    by = {(r["model"], r["operating_point_gauge_bar"]): r for r in rows}
    assert by[("ends", 3.0)]["interpolated"] and not by[("paper", 3.0)]["interpolated"]
