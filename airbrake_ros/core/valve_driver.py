"""The valve driver: which solenoid duties to apply, given the commands received so far.

Shared by the simulator (``plant_sim``) and, later, the CAN valve emulator, so that the
simulated and the real valve react to bad input the same way:

* a command with a NaN or infinite value, u outside [-1, 1], a duty outside [0, 1], both
  solenoids open at once, or an unknown mode is rejected and counted by reason; the valve
  keeps the last accepted (safe) state;
* with no accepted command for longer than ``command_timeout_s`` the driver applies the
  configured safe state, ``hold`` (both solenoids closed: the chamber keeps its pressure)
  or ``vent`` (exhaust open: the brake releases), until a valid command arrives.
"""

from __future__ import annotations

import math
from collections import Counter
from dataclasses import dataclass

from airbrake_ros.core.parameters import ParameterSet, param

MODE_NORMAL = 0
MODE_HOLD = 1
MODE_VENT = 2
MODE_NAMES = {MODE_NORMAL: "normal", MODE_HOLD: "hold", MODE_VENT: "vent"}


@dataclass(frozen=True)
class ValveDriverParameters(ParameterSet):
    safe_state: str = param("hold", "state applied on command timeout",
                            choices=("hold", "vent"))
    command_timeout_s: float = param(
        0.1, "time without an accepted command before the safe state is applied",
        low=0.0, low_open=True, high=60.0)


@dataclass(frozen=True)
class ValveCommand:
    """The fields of an ``airbrake_msgs/ValveCommand`` that the driver acts on."""

    u: float
    supply_duty: float
    exhaust_duty: float
    mode: int = MODE_NORMAL
    sequence: int = 0


def command_rejection_reason(cmd: ValveCommand) -> str | None:
    """Why ``cmd`` must not reach the solenoids, or None when it is acceptable."""
    values = (cmd.u, cmd.supply_duty, cmd.exhaust_duty)
    if not all(math.isfinite(v) for v in values):
        return "not_finite"
    if cmd.mode not in MODE_NAMES:
        return "unknown_mode"
    if not -1.0 <= cmd.u <= 1.0:
        return "u_out_of_range"
    if not (0.0 <= cmd.supply_duty <= 1.0 and 0.0 <= cmd.exhaust_duty <= 1.0):
        return "duty_out_of_range"
    if cmd.mode == MODE_NORMAL and cmd.supply_duty > 0.0 and cmd.exhaust_duty > 0.0:
        return "both_solenoids_open"
    return None


class ValveDriver:
    """Holds the applied solenoid state; time is given by the caller (wall or sim)."""

    def __init__(self, params: ValveDriverParameters):
        self.params = params
        self.rejected = Counter()
        self.accepted_count = 0
        self.last_sequence = 0
        self._last_accept_s: float | None = None
        self._duties = (0.0, 0.0)
        self._mode = MODE_HOLD
        self.timed_out = False

    @property
    def rejected_count(self) -> int:
        return sum(self.rejected.values())

    def submit(self, cmd: ValveCommand, now_s: float) -> str | None:
        """Accept ``cmd`` at time ``now_s``; returns the rejection reason or None."""
        reason = command_rejection_reason(cmd)
        if reason is not None:
            self.rejected[reason] += 1
            return reason
        self.accepted_count += 1
        self.last_sequence = cmd.sequence
        self._last_accept_s = now_s
        self.timed_out = False
        self._mode = cmd.mode
        if cmd.mode == MODE_HOLD:
            self._duties = (0.0, 0.0)
        elif cmd.mode == MODE_VENT:
            self._duties = (0.0, 1.0)
        else:
            self._duties = (cmd.supply_duty, cmd.exhaust_duty)
        return None

    def _safe(self) -> tuple[tuple[float, float], int]:
        if self.params.safe_state == "vent":
            return (0.0, 1.0), MODE_VENT
        return (0.0, 0.0), MODE_HOLD

    def output(self, now_s: float) -> tuple[float, float, int]:
        """(supply duty, exhaust duty, applied mode) at time ``now_s``."""
        if self._last_accept_s is None:
            (s, e), mode = self._safe()
            return s, e, mode
        if now_s - self._last_accept_s > self.params.command_timeout_s + 1e-12:
            if not self.timed_out:
                self.timed_out = True
            (s, e), mode = self._safe()
            return s, e, mode
        return self._duties[0], self._duties[1], self._mode
