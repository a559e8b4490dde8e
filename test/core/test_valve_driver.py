import math

import pytest

from airbrake_ros.core.parameters import build
from airbrake_ros.core.valve_driver import (MODE_HOLD, MODE_NORMAL, MODE_VENT,
                                            ValveCommand, ValveDriver,
                                            ValveDriverParameters)


P = 3.0e5  # chamber pressure (gauge) the driver measures: steady, so a hold is at rest


def driver(**kw):
    return ValveDriver(build(ValveDriverParameters, kw))


def test_applies_valid_commands_and_modes():
    d = driver()
    assert d.submit(ValveCommand(0.5, 0.5, 0.0, sequence=1), 0.0) is None
    assert d.output(0.01, P) == (0.5, 0.0, MODE_NORMAL)
    d.submit(ValveCommand(0.0, 0.0, 0.0, mode=MODE_VENT, sequence=2), 0.02)
    assert d.output(0.03, P) == (0.0, 1.0, MODE_VENT)
    assert d.last_sequence == 2


@pytest.mark.parametrize("cmd,reason", [
    (ValveCommand(math.nan, 0.0, 0.0), "not_finite"),
    (ValveCommand(0.0, math.inf, 0.0), "not_finite"),
    (ValveCommand(1.5, 1.0, 0.0), "u_out_of_range"),
    (ValveCommand(0.5, 1.2, 0.0), "duty_out_of_range"),
    (ValveCommand(0.5, 0.5, 0.5), "both_solenoids_open"),
    (ValveCommand(0.5, 0.5, 0.0, mode=7), "unknown_mode"),
])
def test_bad_commands_are_rejected_counted_and_keep_the_last_state(cmd, reason):
    d = driver()
    d.submit(ValveCommand(0.4, 0.4, 0.0), 0.0)
    assert d.submit(cmd, 0.01) == reason
    assert d.rejected[reason] == 1 and d.rejected_count == 1
    assert d.output(0.02, P) == (0.4, 0.0, MODE_NORMAL)


@pytest.mark.parametrize("safe,expected", [("hold", (0.0, 0.0, MODE_HOLD)),
                                           ("vent", (0.0, 1.0, MODE_VENT))])
def test_timeout_applies_the_safe_state_until_a_new_command(safe, expected):
    d = driver(safe_state=safe, command_timeout_s=0.1)
    assert d.output(0.0, P) == expected  # nothing received yet
    d.submit(ValveCommand(0.8, 0.8, 0.0), 1.0)
    assert d.output(1.1, P) == (0.8, 0.0, MODE_NORMAL)
    assert d.output(1.1001, P) == expected and d.timed_out
    d.submit(ValveCommand(-0.5, 0.0, 0.5), 1.2)
    assert d.output(1.21, P) == (0.0, 0.5, MODE_NORMAL) and not d.timed_out


def test_a_command_expires_after_command_expiry_s_then_the_timeout_applies():
    """A duty is sized for one period: after command_expiry_s both solenoids close (the
    pilot holds; the mode stays normal) until the next command, or the timeout."""
    assert driver().params.command_expiry_s == 0.0  # off: a command applies until the next
    d = driver(command_timeout_s=0.03, command_expiry_s=0.012)
    d.submit(ValveCommand(1.0, 1.0, 0.0, sequence=1), 1.0)
    assert d.output(1.012, P) == (1.0, 0.0, MODE_NORMAL) and not d.expired
    assert d.output(1.013, P) == (0.0, 0.0, MODE_NORMAL) and d.expired
    assert d.reason == "command expired: solenoids closed" and not d.timed_out
    d.submit(ValveCommand(-0.5, 0.0, 0.5, sequence=2), 1.02)
    assert d.output(1.021, P) == (0.0, 0.5, MODE_NORMAL) and not d.expired
    assert d.output(1.051, P)[2] == MODE_HOLD and d.timed_out
    vent = ValveCommand(0.0, 0.0, 0.0, mode=MODE_VENT, sequence=3)
    d.submit(vent, 2.0)                         # a mode is a state, it does not expire
    assert d.output(2.02, P) == (0.0, 1.0, MODE_VENT)
