import math

import numpy as np
import pytest

from airbrake_ros.core.metrics import (
    duties_of_commands,
    format_table,
    hold_metrics,
    rise_time,
    root_mean_square_error_bar,
    solenoid_switchings,
    step_metrics,
    summarise_holds,
    switchings_per_s,
)

BAR = 1e5


def first_order_record(tau=0.1, target=4.0, dt=0.001, t_step=0.5, t_end=3.0,
                       overshoot=0.0):
    t = np.arange(0.0, t_end, dt)
    r = np.where(t >= t_step, target * BAR, 0.0)
    tt = np.clip(t - t_step, 0.0, None)
    y = target * BAR * (1 - np.exp(-tt / tau)) * (t >= t_step)
    if overshoot:
        y = y + overshoot * target * BAR * np.exp(-((tt - 4 * tau) / tau) ** 2) * (t >= t_step)
    return t, r, y


def test_first_order_step_matches_analytic_values():
    tau = 0.1
    t, r, y = first_order_record(tau=tau)
    (m,) = step_metrics(t, r, y)
    assert m.direction == "charge"
    assert m.rise_time_s == pytest.approx(tau * math.log(9.0), abs=2e-3)   # 10-90 %
    assert m.settling_time_s == pytest.approx(tau * math.log(50.0), abs=2e-3)  # 2 %
    assert m.overshoot_percent == pytest.approx(0.0, abs=1e-9)
    assert abs(m.steady_state_error_bar) < 1e-6
    assert m.iae_bar_s == pytest.approx(4.0 * tau, rel=0.02)  # integral of 4 e^{-t/tau}


def test_overshoot_in_percent_of_the_step():
    t, r, y = first_order_record(overshoot=0.05)
    (m,) = step_metrics(t, r, y)
    assert 3.0 < m.overshoot_percent < 6.0


def test_release_is_a_discharge_with_fall_time():
    t, r, y = first_order_record()
    r2 = np.concatenate([r, np.zeros(2000)])
    t2 = np.concatenate([t, t[-1] + 0.001 * np.arange(1, 2001)])
    tail = y[-1] * np.exp(-0.001 * np.arange(1, 2001) / 0.05)
    rows = step_metrics(t2, r2, np.concatenate([y, tail]))
    assert [m.direction for m in rows] == ["charge", "discharge"]
    assert rows[1].rise_time_s == pytest.approx(0.05 * math.log(9.0), abs=2e-3)


def test_never_settling_gives_nan_not_a_good_number():
    t = np.arange(0, 1, 0.01)
    r = np.where(t > 0.1, 4 * BAR, 0.0)
    y = np.where(t > 0.1, 2 * BAR, 0.0)  # stuck half-way
    (m,) = step_metrics(t, r, y)
    assert math.isnan(m.rise_time_s) and math.isnan(m.settling_time_s)
    assert m.steady_state_error_bar == pytest.approx(2.0)
    assert "n/a" in format_table([m])


def test_rise_time_interpolates_between_samples():
    t = np.array([0.0, 1.0, 2.0])
    y = np.array([0.0, 5.0, 10.0])
    assert rise_time(t, y, 0.0, 10.0) == pytest.approx(1.6)


def test_bad_input_shapes():
    with pytest.raises(ValueError, match="one length"):
        step_metrics([0, 1], [0, 1, 2], [0, 1])
    with pytest.raises(ValueError, match="increasing"):
        step_metrics([0, 0], [0, 1], [0, 1])


def test_overshoot_in_bar_is_the_excursion_beyond_the_target():
    t, r, y = first_order_record(overshoot=0.05)
    (m,) = step_metrics(t, r, y)
    assert m.overshoot_bar == pytest.approx(m.overshoot_percent / 100.0 * 4.0)
    assert m.overshoot_bar == pytest.approx(float(np.max(y)) / BAR - 4.0)


def test_duties_follow_the_pwm_dead_band():
    supply, exhaust = duties_of_commands([0.5, 0.1, -0.1, -0.3, 1.0, 0.05])
    assert supply.tolist() == [0.5, 0.0, 0.0, 0.0, 1.0, 0.0]
    assert exhaust.tolist() == [0.0, 0.0, 0.0, 0.3, 0.0, 0.0]


def test_square_wave_command_switches_twice_a_period():
    # u = +0.5 for 5 samples, then 0 (inside the dead band) for 5: 10 periods of 0.1 s
    t = np.arange(100) * 0.01
    u = np.where((np.arange(100) // 5) % 2 == 0, 0.5, 0.0)
    supply, exhaust = duties_of_commands(u)
    assert solenoid_switchings(supply, exhaust) == 19     # 10 openings, 9 closings
    assert switchings_per_s(t, supply, exhaust) == pytest.approx(19 / 0.99)
    # straight from supply to exhaust: the supply closes and the exhaust opens
    s2, e2 = duties_of_commands(np.where(u > 0, 0.5, -0.5))
    assert solenoid_switchings(s2, e2) == 2 * 19
    assert solenoid_switchings(*duties_of_commands(np.full(50, 0.08))) == 0


def test_hold_ripple_error_and_switching_over_the_second_half():
    dt = 0.01
    t = np.arange(0.0, 3.0, dt)
    r = np.where(t < 1.0, 0.0, 2.0 * BAR)                 # one step to a 2 s hold
    ripple = 0.02 * BAR * np.sin(2 * np.pi * 5.0 * t)     # 5 Hz, 0.04 bar peak to peak
    y = np.where(t < 1.0, 0.0, 2.0 * BAR + 0.03 * BAR + ripple)
    y[(t >= 1.0) & (t < 1.2)] = 2.3 * BAR                 # overshoot early in the hold
    u = np.where(ripple > 0, -0.3, 0.3)                   # exhaust, supply, ... at 5 Hz
    supply, exhaust = duties_of_commands(u)
    holds = hold_metrics(t, r, y, command_t_s=t, supply_duty=supply, exhaust_duty=exhaust)
    assert [h.target_bar for h in holds] == [0.0, 2.0]
    h = holds[1]
    assert (h.start_time_s, h.end_time_s) == (pytest.approx(1.0), pytest.approx(2.99))
    assert h.settled_from_s == pytest.approx(1.995)
    assert h.ripple_bar == pytest.approx(0.04, rel=0.01)
    assert h.mean_abs_error_bar == pytest.approx(0.03, rel=0.01)  # ripple averages out
    assert h.overshoot_bar == pytest.approx(0.3)
    # 5 Hz: both solenoids change twice a period, 20 switchings a second
    assert h.switchings_per_s == pytest.approx(20.0, rel=0.1)
    summary = summarise_holds(holds)
    assert summary["holds"] == 1                          # the 0 bar hold is left out
    assert summary["hold_ripple_bar"] == h.ripple_bar
    assert summary["hold_switchings_per_s"] == pytest.approx(h.switchings_per_s)


def test_a_hold_reached_by_a_ramp_counts_and_short_plateaus_do_not():
    t = np.arange(0.0, 5.0, 0.01)
    r = np.interp(t, [0.0, 1.0, 2.0, 2.3, 5.0], [0.0, 3.0, 3.0, 2.0, 2.0]) * BAR
    r[(t >= 3.5) & (t < 3.8)] = 1.0 * BAR                 # 0.3 s plateau: not a hold
    y = r + 0.05 * BAR
    holds = hold_metrics(t, r, y)
    assert [h.target_bar for h in holds] == [pytest.approx(v) for v in (3.0, 2.0, 2.0)]
    assert holds[0].overshoot_bar == pytest.approx(0.05)    # above, coming from below
    assert holds[1].overshoot_bar == 0.0                    # above, coming from above
    assert holds[2].overshoot_bar == pytest.approx(0.05)    # from the 1 bar plateau
    assert math.isnan(holds[0].switchings_per_s)            # no command series given
    assert math.isnan(summarise_holds(holds, min_target_bar=5.0)["hold_ripple_bar"])


def test_rms_error_in_bar():
    r = np.array([1.0, 1.0, 1.0, 1.0]) * BAR
    y = np.array([1.0, 0.0, 2.0, 1.0]) * BAR
    assert root_mean_square_error_bar(r, y) == pytest.approx(math.sqrt(0.5))
