import math
from pathlib import Path

import pytest

from airbrake_ros.core.control.pid import PidController, PidParameters, PilotFillModel
from airbrake_ros.core.parameters import ParameterError, build, load
from airbrake_ros.core.physical_bound import steady_plant_at
from airbrake_ros.core.plant import PlantParameters
from airbrake_ros.core.units import PA_PER_BAR, STANDARD_ATMOSPHERE_PA

CONFIG = Path(__file__).resolve().parents[2] / "config"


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
                                        ("u_max", 2.0), ("feedforward_gain", -0.1),
                                        ("hold_band_bar", 2.0),
                                        ("feedforward_lead_filter_s", 0.0)])
def test_bad_gains_name_the_parameter(name, value):
    with pytest.raises(ParameterError, match=name):
        build(PidParameters, {name: value})


def test_clamp_order_is_checked():
    with pytest.raises(ParameterError, match="u_min"):
        build(PidParameters, {"u_min": 0.0, "u_max": 0.0})


def test_release_band_is_at_least_the_hold_band():
    with pytest.raises(ParameterError, match="hold_release_band_bar"):
        build(PidParameters, {"hold_band_bar": 0.03, "hold_release_band_bar": 0.02})


def test_integral_separation_freezes_the_sum_outside_the_band():
    pid = make(kp_per_bar=0.1, ki_per_bar_s=1.0, integral_band_bar=0.5)
    for _ in range(100):  # 1 s at 2 bar of error: outside the band, no integration
        out = pid.step(0.0, 2.0)
    assert out.integral == 0.0
    out = pid.step(1.8, 2.0)  # 0.2 bar: inside, integrates again
    assert out.integral == pytest.approx(1.0 * 0.2 * 0.01)


def test_the_paper_file_is_eq1_with_anti_windup_and_no_aids():
    paper = load(PidParameters, [CONFIG / "pid_paper.yaml"], "pid_controller")
    plain = PidController(build(PidParameters, dict(
        kp_per_bar=paper.kp_per_bar, ki_per_bar_s=paper.ki_per_bar_s,
        kd_s_per_bar=paper.kd_s_per_bar, integral_band_bar=paper.integral_band_bar,
        derivative_filter_time_constant_s=paper.derivative_filter_time_constant_s)))
    pid = PidController(paper)
    for k in range(300):
        r = 2.0 if k < 150 else 0.5
        y = 0.01 * k if k < 150 else 1.5 - 0.005 * (k - 150)
        assert pid.make_step(y, r) == plain.make_step(y, r)


# ------------------------------------------------------------------ pilot fill model

@pytest.fixture(scope="module")
def plant():
    return load(PlantParameters, [CONFIG / "plant.yaml"], "plant_sim")


@pytest.mark.parametrize("pilot_bar,duty", [(0.0, 1.0), (2.0, 1.0), (4.0, 1.0), (5.0, 1.0),
                                            (1.0, -1.0), (3.0, -1.0), (4.0, -0.5)])
def test_pilot_fill_model_matches_the_plants_pilot(plant, pilot_bar, duty):
    """The model's pilot change over one sample is the simulated pilot's within 5 %
    (the plant's solenoid lag shifts, but does not change, what a pulse delivers)."""
    model = PilotFillModel(build(PidParameters, {}), plant.atmospheric_pressure_pa)
    sim = steady_plant_at(plant, pilot_bar * PA_PER_BAR)
    before = sim.pilot_pressure_pa
    sim.advance(*((duty, 0.0) if duty > 0 else (0.0, -duty)), 0.01)
    sim.advance(0.0, 0.0, 0.02)   # the solenoid's closing tail
    simulated = (sim.pilot_pressure_pa - before) / PA_PER_BAR
    start = (before - plant.atmospheric_pressure_pa) / PA_PER_BAR
    assert model.change(start, duty, 0.01) == pytest.approx(simulated, rel=0.05)


def test_pilot_fill_rate_is_choked_at_low_pressure_and_vanishes_at_the_ends():
    model = PilotFillModel(build(PidParameters, {}), STANDARD_ATMOSPHERE_PA)
    choked = model.choked_fill_rate
    assert choked == pytest.approx(13.8 * (5.8 + STANDARD_ATMOSPHERE_PA / PA_PER_BAR))
    assert model.rate(0.0, 1.0) == pytest.approx(choked)
    assert model.rate(2.0, 1.0) == pytest.approx(choked)
    assert model.rate(5.5, 1.0) < 0.5 * choked       # towards supply the fill chokes off
    assert model.rate(4.0, -1.0) > model.rate(1.0, -1.0) > model.rate(0.2, -1.0) > 0.0


# ------------------------------------------------------------------ feed-forward

def ff(**kw):
    return make(kp_per_bar=0.0, feedforward_gain=1.0, **kw)


def test_feedforward_fills_on_a_rising_and_vents_on_a_falling_reference():
    pid = ff()
    assert pid.step(1.0, 1.0).feedforward == 0.0          # start at the reference
    rise = pid.step(1.0, 1.5).feedforward
    assert rise > 0.1                                       # fills, beyond the dead band
    for _ in range(5):
        pid.step(1.0, 1.5)
    assert pid.step(1.5, 1.5).feedforward == 0.0            # paid: the solenoids rest
    assert pid.step(1.5, 1.0).feedforward < -0.1            # vents


def test_feedforward_delivers_the_steps_pilot_charge():
    """A step's pilot charge is delivered at full duty and then the remainder, within half
    of the smallest pulse; the rate is the pilot's fill rate at that pressure."""
    pid = ff()
    model = PilotFillModel(pid.params, STANDARD_ATMOSPHERE_PA)
    pid.step(0.0, 0.0)
    pilot = 0.0
    commands = []
    for _ in range(20):
        u = pid.make_step(0.0, 3.0)   # the chamber has not moved yet: no feedback here
        commands.append(u)
        if u:
            pilot += model.change(pilot, u, 0.01)
    assert commands[:3] == [1.0, 1.0, 1.0] and commands[-1] == 0.0
    half_pulse = 0.5 * 0.1 * model.rate(3.0, 1.0) * 0.01
    assert abs(pilot - 3.0) <= half_pulse


def test_a_slow_ramp_gets_pulses_just_above_the_dead_band_at_the_right_mean_rate():
    pid = ff()
    pid.step(1.0, 1.0)
    u = [pid.make_step(1.0, 1.0 + 2.0 * 0.01 * k) for k in range(1, 101)]  # 2 bar/s, 1 s
    pulses = [v for v in u if v != 0.0]
    assert pulses and all(0.1 < v < 0.12 for v in pulses)
    fill_rate = PilotFillModel(pid.params, STANDARD_ATMOSPHERE_PA).rate(1.5, 1.0)
    assert sum(u) * fill_rate * 0.01 == pytest.approx(2.0, abs=0.05)


def pilot_after(pid, model, measured_bar, references, pilot_bar):
    """The commands for ``references`` and the pilot pressure they leave (model)."""
    commands = []
    for r in references:
        u = pid.make_step(measured_bar, r)
        commands.append(u)
        if u:
            pilot_bar += model.change(pilot_bar, u, 0.01)
    return commands, pilot_bar


def test_a_late_sample_credits_the_longer_command():
    """In real time a command lasts until the next sample: 25 ms instead of 10 ms of full
    fill deliver 2.5 times the charge, and the feed-forward owes that much less."""
    on_time, late = ff(), ff()
    for pid in (on_time, late):
        pid.step(0.0, 0.0, 0.0)
        assert pid.make_step(0.0, 3.0, 0.01) == 1.0
    on_time.step(0.0, 3.0, 0.02)
    late.step(0.0, 3.0, 0.035)
    model = PilotFillModel(on_time.params, STANDARD_ATMOSPHERE_PA)
    assert on_time.owed_bar == pytest.approx(3.0 - model.change(0.0, 1.0, 0.01))
    assert late.owed_bar == pytest.approx(3.0 - model.change(0.0, 1.0, 0.025))
    jittered = ff()                     # a sample a millisecond late counts as on time
    jittered.step(0.0, 0.0, 0.0)
    jittered.step(0.0, 3.0, 0.01)
    jittered.step(0.0, 3.0, 0.021)
    assert jittered.owed_bar == on_time.owed_bar


def test_the_lead_fills_ahead_of_a_ramp_and_pays_it_back_at_its_end():
    plain, lead = ff(), ff(feedforward_lead_s=0.05, feedforward_lead_filter_s=0.02)
    model = PilotFillModel(plain.params, STANDARD_ATMOSPHERE_PA)
    ramp = [1.0 + 0.1 * k for k in range(21)]                # 10 bar/s to 3 bar
    _u, pilot_plain = pilot_after(plain, model, 1.0, ramp, 1.0)
    _u, pilot_lead = pilot_after(lead, model, 1.0, ramp, 1.0)
    assert pilot_lead - pilot_plain == pytest.approx(0.5, abs=0.05)  # 0.05 s x 10 bar/s
    u, pilot_plain = pilot_after(plain, model, 1.0, [3.0] * 30, pilot_plain)
    assert u == [0.0] * 30
    u, pilot_lead = pilot_after(lead, model, 1.0, [3.0] * 30, pilot_lead)
    assert min(u) < -0.1                                    # paid back at the hold
    assert pilot_lead == pytest.approx(pilot_plain, abs=0.05)


def test_the_vent_lead_vents_ahead_of_a_falling_reference():
    plain, lead = ff(), ff(feedforward_vent_lead_s=0.03, feedforward_lead_filter_s=0.02)
    model = PilotFillModel(plain.params, STANDARD_ATMOSPHERE_PA)
    ramp = [3.0 - 0.1 * k for k in range(16)]                # -10 bar/s to 1.5 bar
    _u, pilot_plain = pilot_after(plain, model, 3.0, ramp, 3.0)
    _u, pilot_lead = pilot_after(lead, model, 3.0, ramp, 3.0)
    assert pilot_plain - pilot_lead == pytest.approx(0.3, abs=0.05)  # 0.03 s x 10 bar/s
    rising = ff(feedforward_vent_lead_s=0.03)                 # no lead while rising
    _u, pilot_rising = pilot_after(rising, model, 1.0, [1.0 + 0.1 * k for k in range(16)], 1.0)
    _u, pilot_plain = pilot_after(ff(), model, 1.0, [1.0 + 0.1 * k for k in range(16)], 1.0)
    assert pilot_rising == pilot_plain


# ------------------------------------------------------------------ hold logic

def test_hold_logic_rests_the_solenoids_and_freezes_the_integral():
    pid = make(kp_per_bar=0.5, ki_per_bar_s=5.0, hold_band_bar=0.03,
               hold_release_band_bar=0.05)
    pid.step(1.98, 2.0)                        # the reference's first sample: no rest yet
    outs = [pid.step(1.98, 2.0) for _ in range(50)]
    assert all(o.resting and o.u == 0.0 for o in outs)
    assert outs[-1].integral == outs[0].integral    # frozen while resting
    assert pid.step(1.96, 2.0).resting          # within the release band: still resting
    out = pid.step(1.90, 2.0)                   # beyond it: the feedback takes over
    assert not out.resting and out.u > 0.0
    assert not pid.step(1.99, 2.5).resting      # a new reference ends every rest


def test_hold_trim_moves_the_pilot_by_the_error_once_settled():
    pid = ff(hold_band_bar=0.02, hold_release_band_bar=0.03, hold_settle_s=0.2)
    pid.step(2.0, 2.0)
    u = [pid.make_step(2.0, 2.0) for _ in range(10)]
    assert u == [0.0] * 10 and pid.step(2.0, 2.0).resting
    u = [pid.make_step(1.9, 2.0) for _ in range(30)]   # 0.1 bar low for 0.3 s
    trims = [v for v in u if v != 0.0]
    assert len(trims) == 1 and trims[0] > 0.1          # one pulse, after the settle time
    fill_rate = PilotFillModel(pid.params, STANDARD_ATMOSPHERE_PA).rate(1.9, 1.0)
    assert trims[0] * fill_rate * 0.01 == pytest.approx(0.1, rel=0.02)
    assert u.index(trims[0]) >= 9
