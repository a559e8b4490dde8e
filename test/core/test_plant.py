"""The nonlinear valve + brake chamber simulator (airbrake_ros.core.plant), no ROS."""

import dataclasses
import math
import random
import re
from pathlib import Path

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from airbrake_ros.core.parameters import ParameterError, build, read_params_files, specs
from airbrake_ros.core.plant import (
    PlantParameters, PlantState, ValvePlant, _ChamberGeometry, _make_flow_law,
    chamber_pressure_rate, critical_pressure_ratio, orifice_mass_flow,
    paper_eq2_pressure_rate)

ROOT = Path(__file__).resolve().parents[2]
YAML = ROOT / "config" / "plant.yaml"
P = PlantParameters()
PATM = P.atmospheric_pressure_pa
PS = P.supply_pressure_pa
BAR = 1.0e5
FULL_SCALE = P.supply_pressure_gauge_pa


def run(plant, ds, de, duration):
    """Step ``duration`` and return the chamber pressures after each step."""
    out = []
    for _ in range(round(duration / plant.dt_s)):
        plant.step(ds, de)
        out.append(plant.chamber_pressure_pa)
    return out


# ------------------------------------------------------------------------ parameters

def test_defaults_build_and_validate():
    p = build(PlantParameters, {})
    assert p == P
    assert p.supply_pressure_gauge_pa == 5.8e5
    assert p.atmospheric_pressure_pa == 101325.0
    assert PS == pytest.approx(681325.0)
    for s in specs(PlantParameters):   # every name carries a unit or is dimensionless
        assert re.search(r"_(pa|k|s|m|m2|m3|kg|n|n_per_m|n_s_per_m|j_per_kg_k|w_per_m2_k)$",
                         s.name) or re.search(r"(coefficient|ratio|substeps)$", s.name), s.name


def test_yaml_has_every_field_with_a_comment_and_loads_like_the_node():
    values = read_params_files([YAML], "plant_sim")
    names = {s.name for s in specs(PlantParameters)}
    # every plant parameter is in the file (the node's other sets -- protection, timing --
    # are there too: plant_sim itself refuses a name that none of its sets declares)
    assert names <= set(values), names - set(values)
    p = build(PlantParameters, dict(values, clock_mode="sim", some_topic="/x"),
              ignore_unknown=True)
    assert p.supply_pressure_gauge_pa == 5.8e5
    assert all(type(getattr(p, n)) is type(getattr(P, n)) for n in names)
    # each parameter line carries a comment giving its source or justification
    for line in YAML.read_text().splitlines():
        m = re.match(r"\s+([a-z0-9_]+):\s*(\S+)", line)
        if m and m.group(1) in names:
            assert "#" in line and len(line.split("#", 1)[1].strip()) > 10, line


@pytest.mark.parametrize("name, value", [
    ("chamber_dead_volume_m3", 0.0),
    ("chamber_full_stroke_volume_m3", -1e-4),
    ("pilot_volume_m3", 0.0),
    ("supply_pressure_gauge_pa", -2.0e4),          # supply below atmosphere
    ("supply_pressure_gauge_pa", 0.0),
    ("relay_inlet_discharge_coefficient", 1.2),    # Cd > 1
    ("supply_solenoid_discharge_coefficient", 0.0),
    ("exhaust_solenoid_discharge_coefficient", 1.0001),
    ("spool_mass_kg", 0.0),
    ("heat_capacity_ratio", 1.0),
    ("supply_temperature_k", -5.0),
    ("chamber_spring_rate_n_per_m", 0.0),
    ("laminar_pressure_ratio", 1.0),
    ("integration_substeps", 0),
    ("supply_solenoid_time_constant_s", math.nan),
])
def test_bad_parameters_raise_naming_the_parameter(name, value):
    with pytest.raises(ParameterError) as err:
        build(PlantParameters, {name: value})
    assert err.value.name == name
    assert name in str(err.value)


@pytest.mark.parametrize("values, name", [
    ({"chamber_full_stroke_volume_m3": 1.0e-4}, "chamber_full_stroke_volume_m3"),  # V02 = V01
    ({"chamber_full_stroke_volume_m3": 5.0e-5}, "chamber_full_stroke_volume_m3"),
    ({"relay_overlap_m": 6.0e-4}, "relay_exhaust_full_opening_m"),
    ({"spool_stroke_limit_m": 1.0e-3}, "relay_inlet_full_opening_m"),
])
def test_relations_between_parameters(values, name):
    with pytest.raises(ParameterError) as err:
        build(PlantParameters, values)
    assert err.value.name == name


def test_constructor_checks():
    with pytest.raises(ValueError):
        ValvePlant(P, dt_s=0.0)
    with pytest.raises(ValueError):
        ValvePlant(P, dt_s=math.nan)
    with pytest.raises(TypeError):
        ValvePlant({"supply_pressure_gauge_pa": 5e5})
    # validate() also runs on an instance made without build()
    with pytest.raises(ParameterError):
        ValvePlant(dataclasses.replace(P, chamber_full_stroke_volume_m3=1e-4))


# ---------------------------------------------------------------------- orifice flow

def test_critical_ratio():
    assert critical_pressure_ratio(1.4) == pytest.approx(0.528282, abs=1e-6)


def test_choked_flow_matches_anchor_and_ignores_downstream():
    cda, pu, tu = 0.7 * 1e-5, 6.0e5, 293.15
    q0 = orifice_mass_flow(cda, pu, tu, 1.0e3, tu)
    # anchors: 0.0404 * Cd * A * p_up / sqrt(T_up)
    assert q0 == pytest.approx(0.0404 * cda * pu / math.sqrt(tu), rel=2e-3)
    rc = critical_pressure_ratio()
    for ratio in (0.0, 0.1, 0.3, 0.5, rc):
        assert orifice_mass_flow(cda, pu, tu, ratio * pu, 250.0) == pytest.approx(q0, rel=1e-12)
    assert orifice_mass_flow(cda, pu, tu, 0.6 * pu, tu) < q0


def test_flow_continuous_at_critical_ratio_and_laminar_blend():
    cda, pu, tu = 1e-5, 5.0e5, 300.0
    for r0 in (critical_pressure_ratio(), P.laminar_pressure_ratio):
        lo = orifice_mass_flow(cda, pu, tu, r0 * (1 - 1e-14) * pu, tu)
        hi = orifice_mass_flow(cda, pu, tu, r0 * (1 + 1e-14) * pu, tu)
        assert abs(hi - lo) <= 1e-9 * abs(lo)
    # the two formulas evaluated exactly at the critical ratio agree (not just nearby)
    g, R = 1.4, 287.05
    rc = critical_pressure_ratio(g)
    choked = cda * pu * math.sqrt(g / (R * tu) * (2 / (g + 1)) ** ((g + 1) / (g - 1)))
    sub = cda * pu * math.sqrt(2 * g / ((g - 1) * R * tu)
                               * (rc ** (2 / g) - rc ** ((g + 1) / g)))
    assert sub == pytest.approx(choked, rel=1e-12)


def test_flow_zero_at_equal_pressures_sign_and_monotonic():
    cda, t = 1e-5, 293.15
    assert orifice_mass_flow(cda, 3e5, t, 3e5, t) == 0.0
    pressures = np.linspace(1.0e5, 7.0e5, 601)
    q = [orifice_mass_flow(cda, 4e5, t, p2, t) for p2 in pressures]
    assert all(b <= a for a, b in zip(q, q[1:]))          # decreasing in downstream p
    for p2 in (1e5, 2e5, 3.9e5, 3.9999e5, 4.0001e5, 5e5, 7e5):
        fwd = orifice_mass_flow(cda, 4e5, t, p2, t)
        rev = orifice_mass_flow(cda, p2, t, 4e5, t)
        assert fwd == pytest.approx(-rev, rel=1e-12)
        assert math.copysign(1.0, fwd) == (1.0 if p2 < 4e5 else -1.0)
    assert orifice_mass_flow(0.0, 6e5, t, 1e5, t) == 0.0


def test_flow_slopes_match_finite_differences():
    flow = _make_flow_law(1.4, 287.05, 0.999)
    cda = 8e-6
    for p1, t1, p2, t2 in [(6e5, 293.0, 1e5, 293.0), (6e5, 293.0, 4.5e5, 330.0),
                           (5e5, 293.0, 4.998e5, 293.0), (2e5, 250.0, 6e5, 293.0),
                           (3e5, 293.0, 2.9e5, 293.0), (1.5e5, 200.0, 1.0132e5, 293.0)]:
        q, d1, d2 = flow(cda, p1, t1, p2, t2)
        for i, d in ((0, d1), (1, d2)):
            h = 1e-3 if abs(p1 - p2) > 1e3 else 1e-5
            args_p = [p1, p2]
            args_m = [p1, p2]
            args_p[i] += h
            args_m[i] -= h
            fd = (flow(cda, args_p[0], t1, args_p[1], t2)[0]
                  - flow(cda, args_m[0], t1, args_m[1], t2)[0]) / (2 * h)
            assert d == pytest.approx(fd, rel=1e-5, abs=1e-14)


# ------------------------------------------------------------------ chamber, regimes

def test_volume_continuous_at_breakpoints():
    geom = _ChamberGeometry(P)
    for pb in (P.stroke_start_pressure_pa, P.full_stroke_pressure_pa):
        lo, hi = geom.volume(pb * (1 - 1e-12)), geom.volume(pb * (1 + 1e-12))
        assert abs(hi - lo) <= 1e-9 * lo
    assert geom.volume(PATM) == P.chamber_dead_volume_m3
    assert geom.volume(PS) == P.chamber_full_stroke_volume_m3
    assert geom.regime(PATM) == 1 and geom.regime(PS) == 3
    assert geom.regime(0.5 * (P.stroke_start_pressure_pa + P.full_stroke_pressure_pa)) == 2
    # regime 2: V = V01 + A_b x_b with x_b from the spring balance
    p = PATM + 0.3 * BAR
    xb = ((p - PATM) * P.chamber_diaphragm_area_m2 - P.chamber_spring_preload_n) \
        / P.chamber_spring_rate_n_per_m
    assert geom.volume(p) == pytest.approx(P.chamber_dead_volume_m3
                                           + P.chamber_diaphragm_area_m2 * xb, rel=1e-12)


def isentropic_t(p):
    g = P.heat_capacity_ratio
    return P.supply_temperature_k * (p / PS) ** ((g - 1) / g)


@pytest.mark.parametrize("regime, p_gauge", [(1, 0.05), (1, 0.1), (2, 0.2), (2, 0.4),
                                              (3, 0.8), (3, 4.0)])
@pytest.mark.parametrize("dq", [3e-3, -2e-3])
def test_energy_balance_reduces_to_paper_eq2(regime, p_gauge, dq):
    """No heat transfer, streams and chamber at the isentropic T = T0 (p/P0)^((g-1)/g)."""
    geom = _ChamberGeometry(P)
    p = PATM + p_gauge * BAR
    assert geom.regime(p) == regime
    t = isentropic_t(p)
    q_in, q_out = (dq, 0.0) if dq > 0 else (0.0, -dq)
    ours = chamber_pressure_rate(p, geom.volume(p), geom.compliance(p), q_in, t, q_out, t,
                                 0.0, gamma=1.4, gas_constant=P.gas_constant_j_per_kg_k)
    paper = paper_eq2_pressure_rate(p, dq, regime, P)
    assert ours == pytest.approx(paper, rel=1e-12)
    # a literal evaluation of Eq. 2 is not trivially the same formula: check that the
    # wrong regime's case would differ
    other = paper_eq2_pressure_rate(p, dq, 3 if regime != 3 else 1, P)
    assert abs(other - paper) > 1e-3 * abs(paper)


@pytest.mark.parametrize("p_gauge", [0.1, 0.3, 3.0])
def test_plant_rhs_equals_eq2_when_venting_isentropically(p_gauge):
    """The plant's own continuous model (not just the helper) in each regime: exhaust open,
    inlet shut, adiabatic, gas at the isentropic temperature, outflow at chamber T."""
    params = dataclasses.replace(P, chamber_heat_transfer_coefficient_w_per_m2_k=0.0)
    plant = ValvePlant(params)
    geom = _ChamberGeometry(params)
    p = PATM + p_gauge * BAR
    m = p * geom.volume(p) / (params.gas_constant_j_per_kg_k * isentropic_t(p))
    x = -params.relay_exhaust_full_opening_m
    d = plant.rhs((0.0, 0.0, x, 0.0, PATM, m, p), 0.0, 0.0)
    q_out = orifice_mass_flow(plant.relay_areas(x)[1], p, isentropic_t(p), PATM,
                              params.ambient_temperature_k)
    assert d[5] == pytest.approx(-q_out, rel=1e-12)
    assert d[6] == pytest.approx(paper_eq2_pressure_rate(p, -q_out, geom.regime(p), params),
                                 rel=1e-12)


def test_regime_crossings_have_no_jump():
    plant = ValvePlant(P)
    p_prev, reg_prev = plant.chamber_pressure_pa, plant.regime
    pressures, regimes, masses = [p_prev], [reg_prev], [plant.chamber_mass_kg]
    for _ in range(400):
        plant.step(1.0, 0.0)
        pressures.append(plant.chamber_pressure_pa)
        regimes.append(plant.regime)
        masses.append(plant.chamber_mass_kg)
    assert regimes[-1] == 3
    assert all(b >= a for a, b in zip(regimes, regimes[1:]))     # 1 -> 2 -> 3, no chatter
    dp, dm = np.diff(pressures), np.diff(masses)
    crossings = (regimes.index(2), regimes.index(3))
    for k in crossings:
        # the step that crossed a breakpoint (k - 1) moves no further than the trend of
        # the steps around it: a jump in V or in the state would show up here
        for d in (dp, dm):
            assert 0.0 <= d[k - 1] <= max(1.5 * d[max(k - 4, 0):k - 1].max(),
                                          1.0001 * d[k:k + 3].max())
    # and the trajectory near the crossings agrees with one computed with 20x finer steps
    fine = ValvePlant(P, dt_s=5e-5)
    fine_p = [fine.chamber_pressure_pa]
    for _ in range(400):
        fine.advance(1.0, 0.0, 1e-3)
        fine_p.append(fine.chamber_pressure_pa)
    dev = np.abs(np.array(pressures) - np.array(fine_p))
    for k in crossings:
        assert dev[max(k - 10, 0):k + 10].max() < 0.003 * FULL_SCALE
    assert dev.max() < 0.005 * FULL_SCALE
    # the release crosses back 3 -> 2 -> 1
    regimes = [plant.regime]
    for _ in range(800):
        plant.step(0.0, 1.0)
        regimes.append(plant.regime)
    assert regimes[-1] == 1 and all(b <= a for a, b in zip(regimes, regimes[1:]))


# ------------------------------------------------------------- physical behaviour

def test_fills_towards_supply_and_never_exceeds_it():
    plant = ValvePlant(P)
    ps = run(plant, 1.0, 0.0, 2.0)
    assert max(ps) <= PS
    # near the supply the inlet is only slightly open (proportional band) and the gas,
    # heated by the adiabatic filling, cools: the last 0.1 bar creeps up over seconds
    assert ps[-1] > PS - 0.15 * BAR
    assert all(b >= a - 1e-6 for a, b in zip(ps, ps[1:]))
    ps += run(plant, 1.0, 0.0, 6.0)
    assert PS - 0.08 * BAR < ps[-1] <= PS
    assert plant.regime == 3
    assert plant.pushrod_stroke_m == pytest.approx(P.chamber_full_stroke_m)
    assert plant.chamber_volume_m3 == P.chamber_full_stroke_volume_m3
    assert plant.pilot_pressure_pa <= PS
    assert plant.chamber_temperature_k > P.supply_temperature_k   # adiabatic filling heats


def test_vents_towards_atmosphere_and_never_below():
    plant = ValvePlant(P)
    plant.reset(PS)
    ps = run(plant, 0.0, 1.0, 2.0)
    assert min(ps) >= PATM
    assert ps[-1] < PATM + 0.05 * BAR
    assert plant.regime == 1 and plant.pushrod_stroke_m == 0.0
    assert plant.chamber_temperature_k < P.ambient_temperature_k  # expansion cools


def test_calibration_targets():
    """FMVSS 121 S5.3.3 / S5.3.4 upper bounds and the brief's targets (doc/plant_model.md)."""
    plant = ValvePlant(P)
    gauge = np.array(run(plant, 1.0, 0.0, 1.0)) - PATM
    t = (np.arange(gauge.size) + 1) * plant.dt_s
    t10, t90, t41 = (t[np.argmax(gauge >= v * BAR)] for v in (0.4, 3.6, 4.1))
    assert t41 < 0.35                       # well under 0.45 s
    assert 0.1 <= t90 - t10 <= 0.3
    plant.reset(PS)
    gauge = np.array(run(plant, 0.0, 1.0, 1.0)) - PATM
    t_rel = (np.argmax(gauge < 0.35 * BAR) + 1) * plant.dt_s
    assert t_rel < 0.45                     # well within 0.55 s


def test_chamber_follows_pilot_with_small_deadband():
    plant = ValvePlant(P)
    for duty_s, duty_e, dur in ((0.6, 0.0, 0.05), (0.0, 0.0, 1.0), (0.0, 0.3, 0.03),
                                (0.0, 0.0, 1.0)):
        plant.advance(duty_s, duty_e, dur)
    assert plant.pilot_pressure_pa > PATM + 1.0 * BAR
    assert abs(plant.chamber_pressure_pa - plant.pilot_pressure_pa) < 0.03 * BAR
    # a held state stays held
    plant.reset(PATM + 3 * BAR)
    plant.advance(0.0, 0.0, 1.0)
    assert plant.chamber_pressure_gauge_pa == pytest.approx(3 * BAR, abs=1.0)
    assert plant.spool_position_m == pytest.approx(0.0, abs=1e-9)


def test_mass_conservation():
    plant = ValvePlant(P)
    m0 = plant.chamber_mass_kg
    rng = random.Random(7)
    for _ in range(60):
        plant.advance(rng.random(), rng.random() * (rng.random() < 0.5),
                      rng.randint(1, 100) * plant.dt_s)
    # then cycle between 0.05 and 0.7 bar gauge: many crossings of both breakpoints
    changes, regime, up = 0, plant.regime, False
    while plant.time_s < 9.0:
        gauge = plant.chamber_pressure_gauge_pa
        up = True if gauge < 0.05 * BAR else (False if gauge > 0.7 * BAR else up)
        for _ in range(rng.randint(2, 30)):
            plant.step(rng.random() if up else 0.0, 0.0 if up else rng.random())
            changes += plant.regime != regime
            regime = plant.regime
    assert changes > 20
    change = plant.chamber_mass_kg - m0
    assert abs(plant.mass_in_kg) > 1e-3 and abs(plant.mass_out_kg) > 1e-3
    assert abs(change - (plant.mass_in_kg - plant.mass_out_kg)) <= 1e-9 * max(
        abs(plant.mass_in_kg), abs(plant.mass_out_kg))
    # and the ideal gas law holds by construction: m = p V / (R T)
    assert plant.chamber_mass_kg == pytest.approx(
        plant.chamber_pressure_pa * plant.chamber_volume_m3
        / (P.gas_constant_j_per_kg_k * plant.chamber_temperature_k), rel=1e-12)


def test_solenoid_lag_exact_and_stops_inelastic():
    plant = ValvePlant(P)
    tau, dt = P.supply_solenoid_time_constant_s, plant.dt_s
    plant.step(1.0, 0.0)
    # the pilot is choked (flow proportional to the opening, independent of the pilot
    # pressure), so its first-step rise is exactly the flow integral of the exponential
    q_full = orifice_mass_flow(P.supply_solenoid_discharge_coefficient
                               * P.supply_solenoid_area_m2, PS, P.supply_temperature_k,
                               PATM, P.ambient_temperature_k)
    opening_integral = dt - tau * (1.0 - math.exp(-dt / tau))
    rise = (P.gas_constant_j_per_kg_k * P.ambient_temperature_k / P.pilot_volume_m3
            * q_full * opening_integral)
    assert plant.pilot_pressure_pa - PATM == pytest.approx(rise, rel=1e-9)
    for n in range(2, 20):
        plant.step(1.0, 0.0)
        assert plant.supply_opening == pytest.approx(1 - math.exp(-n * dt / tau), rel=1e-12)
    plant.advance(1.0, 0.0, 0.03)    # pilot far above the chamber: spool on its stop
    assert plant.spool_position_m == P.spool_stroke_limit_m
    assert plant.spool_velocity_m_per_s == 0.0
    assert plant.relay_inlet_opening == 1.0 and plant.relay_exhaust_opening == 0.0
    plant.reset(PS, PATM)            # pilot vented, chamber full: the other stop
    plant.step(0.0, 0.0)
    plant.step(0.0, 0.0)
    assert plant.spool_position_m == -P.spool_stroke_limit_m
    assert plant.spool_velocity_m_per_s == 0.0
    assert plant.relay_exhaust_opening == 1.0 and plant.relay_inlet_opening == 0.0


# ------------------------------------------------------------------------ integrator

def hybrid_reference(plant, segments, t_grid_step):
    """Radau (rtol 1e-8) on the plant's continuous model ``rhs``; the inelastic end stops
    handled exactly by events (free flight -> stuck at the stop until the net force
    turns back). Returns the states on the step grid."""
    prm = plant.params
    xs, k, ad = prm.spool_stroke_limit_m, prm.spool_spring_rate_n_per_m, \
        prm.relay_diaphragm_area_m2
    atol = [1e-9, 1e-9, 1e-11, 1e-8, 1e-3, 1e-13, 1e-3]
    y = np.array(plant.snapshot().ode_vector(), float)
    t, mode, out = 0.0, 0, []
    for ds, de, dur in segments:
        n = round(dur / t_grid_step)
        grid = t + t_grid_step * np.arange(1, n + 1)
        t_end = grid[-1]
        while t < t_end - 1e-12:
            if mode == 0:
                def f(tt, yy):
                    return plant.rhs(yy, ds, de)

                def hi(tt, yy):
                    return yy[2] - xs

                def lo(tt, yy):
                    return yy[2] + xs
                hi.terminal = lo.terminal = True
                hi.direction, lo.direction = 1, -1
                events = [hi, lo]
            else:
                def f(tt, yy):
                    d = list(plant.rhs(yy, ds, de))
                    d[2] = d[3] = 0.0
                    return d

                def release(tt, yy, sgn=mode):
                    return sgn * (ad * (yy[4] - yy[6]) - k * yy[2])
                release.terminal = True
                release.direction = -1
                events = [release]
            todo = grid[(grid > t + 1e-12)]
            sol = solve_ivp(f, (t, t_end), y, method="Radau", rtol=1e-8, atol=atol,
                            t_eval=todo, events=events)
            out.extend(sol.y.T)
            if sol.status != 1:
                t, y = sol.t[-1], sol.y[:, -1].copy()
                continue
            i = next(j for j, te in enumerate(sol.t_events) if te.size)
            t, y = sol.t_events[i][0], sol.y_events[i][0].copy()
            if mode == 0:                    # hit a stop: inelastic, velocity zeroed
                side = 1 if y[2] > 0 else -1
                y[2], y[3] = side * xs, 0.0
                pushing = side * (ad * (y[4] - y[6]) - k * y[2]) > 0.0
                mode = side if pushing else 0
            else:                            # net force turned back: free again
                mode = 0
    return np.array(out)


def test_integrator_against_scipy_reference():
    segments = [(1.0, 0.0, 0.4), (0.0, 0.0, 0.2), (0.0, 1.0, 0.4),      # charge/hold/discharge
                (0.3, 0.0, 0.2), (0.0, 0.0, 0.1), (0.0, 0.4, 0.3)]      # partial duties
    plant = ValvePlant(P)
    ref = hybrid_reference(plant, segments, plant.dt_s)
    ours = []
    for ds, de, dur in segments:
        for _ in range(round(dur / plant.dt_s)):
            plant.step(ds, de)
            s = plant.snapshot()
            ours.append(s.ode_vector())
    ours = np.array(ours)
    assert ours.shape == ref.shape
    err_chamber = np.max(np.abs(ours[:, 6] - ref[:, 6]))
    err_pilot = np.max(np.abs(ours[:, 4] - ref[:, 4]))
    assert err_chamber < 0.005 * FULL_SCALE      # 1 % required; 0.3 % measured
    assert err_pilot < 0.005 * FULL_SCALE
    assert np.max(np.abs(ours[:, 5] - ref[:, 5])) < 0.01 * np.max(ref[:, 5])
    # the reference saw the stops and both regimes changes (so the test covers them)
    assert np.max(np.abs(ref[:, 2])) == pytest.approx(P.spool_stroke_limit_m)
    assert np.min(ref[:, 6]) < P.stroke_start_pressure_pa < np.max(ref[:, 6])
    # first-order convergence: more sub-steps, smaller error
    fine = ValvePlant(dataclasses.replace(P, integration_substeps=8))
    fine_p = []
    for ds, de, dur in segments:
        for _ in range(round(dur / fine.dt_s)):
            fine.step(ds, de)
            fine_p.append(fine.chamber_pressure_pa)
    assert np.max(np.abs(np.array(fine_p) - ref[:, 6])) < 0.5 * err_chamber


# --------------------------------------------------------------------------- stability

@pytest.mark.parametrize("dt, seed", [(0.001, 1), (0.001, 2), (0.005, 3)])
def test_random_duty_sequences_stay_bounded(dt, seed):
    plant = ValvePlant(P, dt_s=dt)
    rng = random.Random(seed)
    while plant.time_s < 10.0 - 1e-9:
        kind = rng.random()
        ds = rng.random() if kind < 0.6 else (1.0 if kind < 0.7 else 0.0)
        de = rng.random() if kind > 0.4 else 0.0
        plant.advance(ds, de, rng.randint(1, 150) * dt)
        for v in (plant.chamber_pressure_pa, plant.pilot_pressure_pa,
                  plant.chamber_temperature_k, plant.spool_position_m):
            assert math.isfinite(v)
        assert 0.98 * PATM <= plant.chamber_pressure_pa <= PS * (1 + 1e-9)
        assert PATM * (1 - 1e-9) <= plant.pilot_pressure_pa <= PS * (1 + 1e-9)
        assert abs(plant.spool_position_m) <= P.spool_stroke_limit_m
        assert 120.0 < plant.chamber_temperature_k < 450.0


def test_long_holds():
    plant = ValvePlant(P)
    plant.advance(0.8, 0.0, 0.3)               # charge, then hold for a minute
    plant.advance(0.0, 0.0, 60.0)
    assert math.isfinite(plant.chamber_pressure_pa)
    assert abs(plant.chamber_pressure_pa - plant.pilot_pressure_pa) < 0.03 * BAR
    assert plant.chamber_temperature_k == pytest.approx(P.ambient_temperature_k, abs=0.5)
    plant.advance(0.0, 1.0, 0.5)
    plant.advance(0.0, 0.0, 30.0)
    assert PATM <= plant.chamber_pressure_pa < PATM + 0.05 * BAR
    assert plant.time_s == pytest.approx(90.8)


# ------------------------------------------------------------------------------- API

def test_advance_needs_whole_steps_and_valid_duties():
    plant = ValvePlant(P)
    plant.advance(0.5, 0.0, 0.3)               # 0.3 / 0.001 is not exact in binary
    assert plant.time_s == pytest.approx(0.3, abs=1e-12)
    plant.advance(0.5, 0.0, 0.0)
    with pytest.raises(ValueError):
        plant.advance(0.5, 0.0, 0.0015)
    with pytest.raises(ValueError):
        plant.advance(0.5, 0.0, -0.001)
    for bad in (math.nan, -0.1, 1.1, math.inf):
        with pytest.raises(ValueError):
            plant.step(bad, 0.0)
        with pytest.raises(ValueError):
            plant.step(0.0, bad)
    assert plant.time_s == pytest.approx(0.3, abs=1e-12)


def test_make_step_applies_the_pwm_rule():
    plant = ValvePlant(P)
    plant.reset(PATM + 2 * BAR)
    p = plant.make_step(0.1, 0.05)             # inside the deadband: both closed
    assert plant.supply_opening == plant.exhaust_opening == 0.0
    assert p == plant.chamber_pressure_pa == pytest.approx(PATM + 2 * BAR)
    plant.make_step(0.11, 0.002)
    assert plant.supply_opening > 0.0 and plant.exhaust_opening == 0.0
    plant.make_step(-0.5, 0.01)
    assert plant.exhaust_opening > 0.0
    assert plant.supply_opening < 0.1
    with pytest.raises(ValueError):
        plant.make_step(math.nan, 0.01)


def test_snapshot_restore_copy_and_reset():
    plant = ValvePlant(P)
    plant.advance(1.0, 0.0, 0.05)
    snap = plant.snapshot()
    assert isinstance(snap, PlantState)
    with pytest.raises(dataclasses.FrozenInstanceError):
        snap.chamber_pressure_pa = 1.0
    twin = plant.copy()
    a = run(plant, 0.3, 0.2, 0.2)
    b = run(twin, 0.3, 0.2, 0.2)
    assert a == b and plant.snapshot() == twin.snapshot()
    plant.restore(snap)
    assert plant.snapshot() == snap and plant.time_s == pytest.approx(0.05)
    assert run(plant, 0.3, 0.2, 0.2) == a
    with pytest.raises(TypeError):
        plant.restore({"time_s": 0.0})
    with pytest.raises(ValueError):
        plant.restore(dataclasses.replace(snap, chamber_mass_kg=-1.0))
    plant.reset()
    assert plant.time_s == 0.0 and plant.chamber_pressure_pa == PATM
    assert plant.pilot_pressure_pa == PATM and plant.spool_position_m == 0.0
    assert plant.supply_opening == plant.exhaust_opening == 0.0
    assert plant.mass_in_kg == plant.mass_out_kg == 0.0
    assert plant.chamber_temperature_k == pytest.approx(P.ambient_temperature_k)
    assert plant.regime == 1 and plant.chamber_pressure_gauge_pa == 0.0
    assert plant.supply_pressure_pa == PS
    plant.reset(PATM + 4 * BAR)
    assert plant.pilot_pressure_pa == PATM + 4 * BAR and plant.regime == 3
    with pytest.raises(ValueError):
        plant.reset(-1.0)


# ------------------------------------------------------------------------ pilot bleed

BLEED = dataclasses.replace(P, pilot_bleed_effective_area_m2=3.0e-8)


def test_pilot_bleed_decays_at_the_choked_orifice_rate():
    """With both solenoids closed, a pilot bleed of Cd*A to atmosphere empties the pilot
    (isothermal, V constant): while choked, dp/dt = -(R T / V) * Cd*A * C* p / sqrt(T), an
    exponential of rate R sqrt(T) C* Cd*A / V; then it tends to atmosphere, never below,
    and the relay lets the chamber follow it down. Without a bleed the pilot holds."""
    g, R, T = P.heat_capacity_ratio, P.gas_constant_j_per_kg_k, P.ambient_temperature_k
    c_star = math.sqrt(g / R * (2.0 / (g + 1.0)) ** ((g + 1.0) / (g - 1.0)))
    rate = R * math.sqrt(T) * c_star * BLEED.pilot_bleed_effective_area_m2 / P.pilot_volume_m3
    plant = ValvePlant(BLEED)
    plant.reset(PATM + 4 * BAR)
    p0 = plant.pilot_pressure_pa
    plant.advance(0.0, 0.0, 0.3)
    assert plant.pilot_pressure_pa > PATM / critical_pressure_ratio()   # still choked
    assert plant.pilot_pressure_pa == pytest.approx(p0 * math.exp(-rate * 0.3), rel=2e-3)
    plant.advance(0.0, 0.0, 3.0)
    assert PATM * (1 - 1e-9) <= plant.pilot_pressure_pa < PATM + 0.05 * BAR
    assert plant.chamber_pressure_gauge_pa < 0.3 * BAR
    held = ValvePlant(P)
    held.reset(PATM + 4 * BAR)
    held.advance(0.0, 0.0, 0.3)
    assert held.pilot_pressure_pa == p0


def test_pilot_bleed_integrator_against_scipy_reference():
    segments = [(1.0, 0.0, 0.15), (0.0, 0.0, 0.3), (0.4, 0.0, 0.2), (0.0, 0.2, 0.1)]
    plant = ValvePlant(BLEED)
    ref = hybrid_reference(plant, segments, plant.dt_s)
    ours = []
    for ds, de, dur in segments:
        for _ in range(round(dur / plant.dt_s)):
            plant.step(ds, de)
            ours.append(plant.snapshot().ode_vector())
    ours = np.array(ours)
    assert np.max(np.abs(ours[:, 4] - ref[:, 4])) < 0.005 * FULL_SCALE
    assert np.max(np.abs(ours[:, 6] - ref[:, 6])) < 0.005 * FULL_SCALE
    # the bleed mattered: the pilot fell during the closed hold
    hold = slice(150, 450)
    assert ref[hold, 4][-1] < ref[hold, 4][0] - 0.2 * BAR
