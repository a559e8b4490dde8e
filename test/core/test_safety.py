"""Valve-side protection without ROS: envelope, holding loop, command gate (doc/safety.md)."""

import math

import pytest

from airbrake_ros.core.parameters import ParameterError, build
from airbrake_ros.core.plant import PlantParameters, ValvePlant
from airbrake_ros.core.safety import (
    BEST_EFFORT,
    ENVELOPE_LATCHED,
    ENVELOPE_OK,
    ENVELOPE_VENTING,
    CommandGate,
    CommandGateParameters,
    EnvelopeParameters,
    GatedCommand,
    PressureEnvelope,
)
from airbrake_ros.core.units import PA_PER_BAR
from airbrake_ros.core.valve_driver import (
    MODE_HOLD,
    MODE_NORMAL,
    MODE_VENT,
    ValveCommand,
    ValveDriver,
    ValveDriverParameters,
)

BAR = PA_PER_BAR
DT = 0.001


# ------------------------------------------------------------------------ envelope

def test_envelope_is_the_lower_of_the_maximum_and_the_supply_fraction():
    env = PressureEnvelope(EnvelopeParameters(max_chamber_pressure_gauge_pa=5.0e5,
                                              max_supply_fraction=0.9))
    env.update(1.0e5, 5.0e5)
    assert env.limit_gauge_pa == pytest.approx(4.5e5)
    env.update(1.0e5, 7.0e5)
    assert env.limit_gauge_pa == 5.0e5
    env.update(1.0e5, None)          # no supply measurement yet: the maximum alone
    assert env.limit_gauge_pa == 5.0e5


def test_envelope_trips_vents_to_the_hysteresis_and_latches_until_reset():
    env = PressureEnvelope(EnvelopeParameters(max_chamber_pressure_gauge_pa=5.0e5,
                                              envelope_hysteresis_pa=0.3e5))
    assert env.update(4.99e5, 5.8e5) == ENVELOPE_OK
    assert env.update(5.01e5, 5.8e5) == ENVELOPE_VENTING and env.trips == 1
    assert env.update(5.05e5, 5.8e5) == ENVELOPE_VENTING and env.trips == 1
    assert env.update(4.8e5, 5.8e5) == ENVELOPE_VENTING     # inside the hysteresis
    assert "venting" in env.reset()                          # refused while venting
    assert env.update(4.69e5, 5.8e5) == ENVELOPE_LATCHED
    assert env.peak_gauge_pa == 5.05e5 and env.blocking
    assert env.update(1.0e5, 5.8e5) == ENVELOPE_LATCHED      # latched, whatever the pressure
    assert env.reset() is None and env.state == ENVELOPE_OK and not env.blocking


def test_envelope_without_the_latch_resumes_below_the_hysteresis():
    env = PressureEnvelope(EnvelopeParameters(max_chamber_pressure_gauge_pa=5.0e5,
                                              over_pressure_latch=False))
    env.update(5.1e5, None)
    assert env.update(4.7e5, None) == ENVELOPE_OK and env.trips == 1


def test_envelope_hysteresis_must_stay_below_the_limit():
    with pytest.raises(ParameterError, match="envelope_hysteresis_pa"):
        EnvelopeParameters(max_chamber_pressure_gauge_pa=1.0e5, envelope_hysteresis_pa=1.0e5)


def _plant(gauge_bar: float) -> ValvePlant:
    params = PlantParameters()
    plant = ValvePlant(params, dt_s=DT)
    plant.reset(chamber_pressure_pa=params.atmospheric_pressure_pa + gauge_bar * BAR)
    return plant


def _run(plant, driver, seconds, commands=None):
    """Step plant and driver for ``seconds``; ``commands(step)`` may return a command.
    Returns the chamber pressures (gauge) after each step."""
    out = []
    supply = plant.params.supply_pressure_gauge_pa
    for k in range(round(seconds / DT)):
        cmd = commands(k) if commands else None
        if cmd is not None:
            driver.submit(cmd, plant.time_s)
        s, e, _mode = driver.output(plant.time_s, plant.chamber_pressure_gauge_pa, supply)
        plant.step(s, e)
        out.append(plant.chamber_pressure_gauge_pa)
    return out


def test_over_pressure_on_the_plant_vents_latches_holds_and_rejects_commands():
    """Supply 7 bar, envelope 5 bar: full supply trips it; the valve vents to 4.8 bar,
    holds there and applies nothing until the reset."""
    params = PlantParameters(supply_pressure_gauge_pa=7.0e5)
    plant = ValvePlant(params, dt_s=DT)
    plant.reset(chamber_pressure_pa=params.atmospheric_pressure_pa + 3.0e5)
    driver = ValveDriver(ValveDriverParameters(command_timeout_s=10.0),
                         EnvelopeParameters(max_chamber_pressure_gauge_pa=5.0e5))
    full = ValveCommand(1.0, 1.0, 0.0, sequence=1)
    pressures = _run(plant, driver, 3.0, lambda k: full if k % 10 == 0 else None)
    assert driver.envelope.trips == 1 and driver.envelope.state == ENVELOPE_LATCHED
    assert driver.rejected["over_pressure"] > 0 and driver.mode == MODE_HOLD
    # the chamber overshoots the limit while the pilot empties, then stays at the
    # vented pressure (the hold loop: 5.0 - 0.2 bar)
    assert max(pressures) < 5.6e5
    assert all(abs(p - 4.8e5) < 0.1e5 for p in pressures[-1000:])
    assert driver.reset_over_pressure() is None
    assert driver.submit(ValveCommand(-1.0, 0.0, 1.0, sequence=2), plant.time_s) is None


# ------------------------------------------------------------------------ hold loop

def _full_supply_then_silence(timeout_s):
    """Holding 3 bar, one command of full supply, then nothing until the driver times out:
    (plant, driver, the pressure the hold began with)."""
    plant = _plant(3.0)
    driver = ValveDriver(ValveDriverParameters(command_timeout_s=timeout_s))
    full = ValveCommand(1.0, 1.0, 0.0, sequence=1)
    before = _run(plant, driver, timeout_s + 2 * DT, lambda k: full if k == 0 else None)
    assert driver.timed_out and driver.mode == MODE_HOLD
    held = driver.hold.target_gauge_pa
    assert held == before[-2]          # the chamber pressure measured when the hold began
    return plant, driver, held


def test_hold_keeps_the_chamber_after_a_full_supply_command_and_silence():
    """The default 0.1 s watchdog: the hold keeps the chamber within 0.2 bar of the held
    pressure for 10 s. Closing both solenoids instead (the old "hold") freezes the pilot
    near the supply, and the chamber follows it up to 5.7 bar."""
    plant, driver, held = _full_supply_then_silence(0.1)
    after = _run(plant, driver, 10.0)
    assert max(abs(p - held) for p in after) < 0.2e5
    assert abs(after[-1] - held) < 0.01e5
    frozen = _plant(3.0)
    frozen.advance(1.0, 0.0, 0.1)
    frozen.advance(0.0, 0.0, 5.0)
    assert frozen.chamber_pressure_gauge_pa > 5.5e5


def test_hold_after_a_short_watchdog_overshoots_only_what_the_pilot_already_holds():
    """30 ms of full supply leave the pilot 1.5 bar ahead of a chamber still rising: no
    loop on the chamber can take back what the relay passes while the pilot empties.
    Venting the pilot at full exhaust until it equals the held pressure (knowing the
    pilot, which the valve does not measure) still overshoots 0.36 bar; the holding loop
    stays within 0.03 bar of that bound and then settles on the held pressure."""
    plant, driver, held = _full_supply_then_silence(0.03)
    ideal = plant.copy()
    bound = 0.0
    for _ in range(1000):
        ideal.step(0.0, 1.0 if ideal.pilot_pressure_pa > ideal.atmospheric_pressure_pa
                   + held else 0.0)
        bound = max(bound, ideal.chamber_pressure_gauge_pa - held)
    after = _run(plant, driver, 10.0)
    assert 0.3e5 < bound <= max(p - held for p in after) < bound + 0.03e5
    assert all(abs(p - held) < 0.01e5 for p in after[-5000:])


def test_a_hold_command_holds_what_the_chamber_had_and_hold_is_quiet_at_rest():
    plant = _plant(2.0)
    driver = ValveDriver(ValveDriverParameters())
    hold = ValveCommand(0.0, 0.0, 0.0, mode=MODE_HOLD, sequence=1)
    pressures = _run(plant, driver, 2.0, lambda k: hold if k % 10 == 0 else None)
    assert driver.hold.target_gauge_pa == 2.0e5     # captured once, not at every command
    assert max(abs(p - 2.0e5) for p in pressures) < 0.001e5
    assert driver.output(plant.time_s, plant.chamber_pressure_gauge_pa) == (0.0, 0.0,
                                                                          MODE_HOLD)


def test_forced_vent_until_the_next_accepted_command():
    driver = ValveDriver(ValveDriverParameters())
    driver.submit(ValveCommand(0.5, 0.5, 0.0, sequence=1), 0.0)
    driver.force(MODE_VENT, "emergency stop")
    assert driver.output(0.001, 3e5) == (0.0, 1.0, MODE_VENT)
    assert driver.reason == "emergency stop"
    driver.submit(ValveCommand(0.5, 0.5, 0.0, sequence=2), 0.002)
    assert driver.output(0.003, 3e5) == (0.5, 0.0, MODE_NORMAL)


# ------------------------------------------------------------------------ command gate

def gate(**kw) -> CommandGate:
    kw.setdefault("arm_at_start", True)
    kw.setdefault("command_owner", "pid")
    return CommandGate(build(CommandGateParameters, kw))


def cmd(controller="pid", sequence=1, stamp_ns=1_000_000_000):
    return GatedCommand(controller, sequence, stamp_ns)


def test_the_gate_accepts_fresh_commands_of_the_armed_owner():
    g = gate()
    g.observe_sample(1_000_000_000)
    assert g.check(cmd()) is None
    g.applied(cmd())
    assert g.last_applied == cmd() and g.rejected_count == 0


def test_stale_backwards_and_foreign_commands_are_rejected_and_counted_by_reason():
    g = gate(max_command_age_s=0.05)
    g.observe_sample(10_000_000_000)
    g.applied(cmd(sequence=10, stamp_ns=10_000_000_000))
    assert g.check(cmd(sequence=11, stamp_ns=9_940_000_000)) == "stale"     # 60 ms old
    assert g.check(cmd(sequence=12, stamp_ns=9_960_000_000)) is None        # 40 ms: fresh
    assert g.check(cmd(sequence=9, stamp_ns=10_000_000_000)) == "sequence_backwards"
    assert g.check(cmd(sequence=10, stamp_ns=10_000_000_000)) is None       # a repeat
    for _ in range(3):
        assert g.check(cmd(controller="rogue", sequence=99)) == "not_owner"
    assert g.check(cmd(controller="", sequence=1)) == "not_owner"
    assert dict(g.rejected) == {"stale": 1, "sequence_backwards": 1, "not_owner": 4}
    assert dict(g.foreign_senders) == {"rogue": 3, "(unnamed)": 1}


def test_nothing_is_applied_before_arming_or_without_an_owner():
    g = gate(arm_at_start=False, command_owner="")
    assert g.check(cmd()) == "disarmed"
    assert g.arm()[0] and g.armed
    assert g.check(cmd()) == "no_owner"
    assert g.switch_owner("pid").ok
    assert g.check(cmd()) is None
    assert g.disarm()[0] and g.check(cmd(sequence=2)) == "disarmed"
    assert dict(g.rejected) == {"disarmed": 2, "no_owner": 1}


def test_emergency_stop_latches_disarms_and_resets_by_request_only():
    g = gate()
    assert g.trigger_emergency_stop("operator_panel", "test")
    assert not g.trigger_emergency_stop("operator_panel")      # already latched
    assert g.check(cmd()) == "emergency_stop" and not g.armed
    assert not g.arm()[0]                                        # reset first
    assert g.reset_emergency_stop() is None
    assert g.check(cmd()) == "disarmed"                          # arming is a second step
    assert g.arm()[0] and g.check(cmd()) is None


def test_a_pressed_emergency_stop_input_refuses_the_reset_until_released():
    g = gate()
    assert g.emergency_stop_input("panel", True, "mushroom button")
    assert g.emergency_stop == ("panel", "mushroom button")
    assert "panel" in g.reset_emergency_stop()
    assert not g.emergency_stop_input("panel", False)          # releasing does not reset
    assert g.emergency_stop is not None
    assert g.reset_emergency_stop() is None and g.emergency_stop is None


def test_owner_switch_is_strict_or_best_effort_and_the_incoming_sequence_starts_anew():
    g = gate()
    g.observe_sample(1_000_000_000)
    g.applied(cmd(sequence=500))
    refused = g.switch_owner("gs_mpc", deactivate="prbs")
    assert not refused.ok and g.owner == "pid" and "not 'prbs'" in refused.message
    switched = g.switch_owner("gs_mpc", deactivate="prbs", strictness=BEST_EFFORT)
    assert switched.ok and switched.previous_owner == "pid" and g.owner == "gs_mpc"
    assert switched.last_applied == cmd(sequence=500)       # where the incoming one starts
    assert g.check(cmd(controller="pid", sequence=501)) == "not_owner"
    assert g.check(cmd(controller="gs_mpc", sequence=1)) is None
    # back to the PID: its old sequences are forgotten, a restarted PID counts from 1
    assert g.switch_owner("pid", deactivate="gs_mpc").ok
    assert g.check(cmd(controller="pid", sequence=1)) is None


# ------------------------------------------- hold mid-step, with the valve's pilot sensor

#: Plant variants the holding loop must hold on: supply, chamber volume (dead and stroke
#: volume together) +/- 25 %.
HOLD_VARIANTS = {
    "nominal": {}, "supply 5 bar": {"supply_pressure_gauge_pa": 5.0e5},
    "supply 7 bar": {"supply_pressure_gauge_pa": 7.0e5},
    "volume -25 %": {"chamber_dead_volume_m3": 0.75e-4,
                     "chamber_full_stroke_volume_m3": 0.75 * 6.9e-4},
    "volume +25 %": {"chamber_dead_volume_m3": 1.25e-4,
                     "chamber_full_stroke_volume_m3": 1.25 * 6.9e-4}}
#: (from, to bar, the instant of the fault into the step): mid-charge, mid-exhaust.
HOLD_CASES = [(0.0, 4.0, 0.06), (0.0, 4.0, 0.15), (0.0, 4.0, 0.25), (3.0, 4.0, 0.02),
              (3.0, 4.0, 0.05), (4.0, 1.0, 0.03), (4.0, 1.0, 0.08)]


def _step_in_progress(variant: dict, start_bar: float, to_bar: float, fault_s: float):
    """The plant ``fault_s`` into a step the PID of config/pid.yaml makes (its pilot fill
    feed-forward runs the pilot ahead of the chamber, at full duty at first)."""
    from airbrake_ros.core.control.pid import PidController, PidParameters
    from airbrake_ros.core.parameters import load
    from airbrake_ros.core.pwm import duties_from_u
    from airbrake_ros.system import config as config_files

    params = PlantParameters(**variant)
    plant = ValvePlant(params, dt_s=DT)
    plant.reset(chamber_pressure_pa=params.atmospheric_pressure_pa + start_bar * BAR)
    pid = PidController(load(PidParameters, [str(config_files.path("pid.yaml"))],
                             "pid_controller"))
    pid.make_step(start_bar, start_bar)
    for k in range(round(fault_s / DT)):
        if k % 10 == 0:
            supply, exhaust = duties_from_u(pid.make_step(
                plant.chamber_pressure_gauge_pa / BAR, to_bar), pid.pwm_deadband)
        plant.step(supply, exhaust)
    return plant


def _return_bound(plant: ValvePlant, held: float) -> float:
    """What the relay passes while the pilot travels back: the smallest excursion from
    ``held`` of the plain returns (the pilot at full duty towards the held pressure until
    it is within delta of it, then both solenoids closed), over delta."""
    best = math.inf
    ahead = plant.pilot_pressure_gauge_pa > plant.chamber_pressure_gauge_pa
    for delta in (-0.4e5, -0.2e5, -0.1e5, 0.0, 0.1e5):
        ideal, worst, back = plant.copy(), 0.0, False
        for _ in range(500):
            pilot = ideal.pilot_pressure_gauge_pa
            back = back or (pilot <= held + delta if ahead else pilot >= held - delta)
            ideal.step(*((0.0, 0.0) if back else (0.0, 1.0) if ahead else (1.0, 0.0)))
            worst = max(worst, abs(ideal.chamber_pressure_gauge_pa - held))
        best = min(best, worst)
    return best


def _hold_from(plant: ValvePlant, pilot_sensor: bool, seconds: float = 2.0):
    """Force the hold now; (held, chamber pressures, solenoid switchings in the last s)."""
    driver = ValveDriver(ValveDriverParameters())
    driver.force(MODE_HOLD, "controller fault")
    supply = plant.params.supply_pressure_gauge_pa
    out, switches, last = [], 0, None
    for k in range(round(seconds / DT)):
        s, e, _mode = driver.output(plant.time_s, plant.chamber_pressure_gauge_pa, supply,
                                    plant.pilot_pressure_gauge_pa if pilot_sensor else None)
        plant.step(s, e)
        out.append(plant.chamber_pressure_gauge_pa)
        state = (s > 0.0) - (e > 0.0)
        if k >= round((seconds - 1.0) / DT) and last is not None and state != last:
            switches += 1
        last = state
    return driver.hold.target_gauge_pa, out, switches


@pytest.mark.parametrize("variant", list(HOLD_VARIANTS))
def test_the_hold_with_the_pilot_sensor_holds_mid_step_at_the_physical_bound(variant):
    """A controller fault in the middle of a step: the pilot is up to several bar ahead
    of the chamber, which goes on following it. With its pilot sensor the holding loop
    takes the pilot back at full duty at once: the chamber's excursion from the held
    pressure is what the relay passes meanwhile (the best plain return of the pilot,
    within 0.02 bar), within 0.2 bar wherever that bound allows it, and then it settles
    on the held pressure (within 0.015 bar in the last 0.5 s of 2 s, while the gas
    cools) with no limit cycle (at most a few solenoid switchings in the last second). The campaign's step (3 -> 4 bar, 50 ms in) is held
    within 0.16 bar on every variant (0.05-0.15)."""
    for start, to, fault_s in HOLD_CASES:
        plant = _step_in_progress(HOLD_VARIANTS[variant], start, to, fault_s)
        bound = _return_bound(plant, plant.chamber_pressure_gauge_pa)
        held, out, switches = _hold_from(plant, pilot_sensor=True)
        excursion = max(abs(p - held) for p in out)
        case = f"{start}->{to} bar at {fault_s * 1e3:.0f} ms: {excursion / BAR:.3f} bar, " \
               f"bound {bound / BAR:.3f}"
        assert excursion <= bound + 0.02e5, case
        if bound < 0.18e5:
            assert excursion < 0.2e5, case
        if (start, to, fault_s) == (3.0, 4.0, 0.05):
            assert excursion < 0.16e5, case
        assert max(abs(p - held) for p in out[-500:]) < 0.015e5, case
        assert switches <= 6, case


def test_the_pilot_sensor_never_lets_the_chamber_go_further_than_the_chamber_alone():
    """The chamber-only loop sees a pilot that ran ahead only once the chamber moves; the
    cascade on the pilot takes it back at once: never a larger excursion, and a much
    smaller one when the pilot is far ahead (0 -> 4 bar, 60 ms in: the pilot at supply,
    the chamber still filling its stroke volume)."""
    excursions = {}
    for case in ((0.0, 4.0, 0.06), (3.0, 4.0, 0.05), (4.0, 1.0, 0.08)):
        for sensor in (True, False):
            held, out, _sw = _hold_from(_step_in_progress({}, *case), sensor, 1.0)
            excursions[case, sensor] = max(abs(p - held) for p in out)
        assert excursions[case, True] <= excursions[case, False], case
    assert excursions[(0.0, 4.0, 0.06), False] - excursions[(0.0, 4.0, 0.06), True] > 0.15e5
