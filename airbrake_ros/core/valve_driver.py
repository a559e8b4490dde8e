"""The valve driver: which solenoid duties to apply, given the commands and the pressures.

Shared by the simulator (``plant_sim``), the CAN valve emulator (the I/O module) and the
offline twin (``core.closed_loop``), so that the simulated and the real valve react the
same way:

* a command with a NaN or infinite value, u outside [-1, 1], a duty outside [0, 1], both
  solenoids open at once, or an unknown mode is rejected and counted by reason; the valve
  keeps the last accepted state;
* with ``command_expiry_s`` (off by default; 12 ms, one control period and the jitter,
  on the bench's ``plant_sim``) a command's duties are applied for at most that long: a
  duty is sized for one period, and a late successor (or none: a controller that died)
  must not let it go on filling or venting the pilot; then both solenoids close, which
  holds the pilot (doc/safety.md section 1), until the next command or the timeout;
* with no accepted command for longer than ``command_timeout_s`` the driver applies the
  configured safe state until a valid command arrives: ``hold`` keeps the chamber
  pressure measured when the hold began with the valve's own holding loop
  (:class:`~airbrake_ros.core.safety.HoldLoop`), ``vent`` opens the exhaust (the brake
  releases). A hold command (``MODE_HOLD``) means the same;
* the caller can force a safe state (emergency stop, disarmed, a link fault) with
  :meth:`ValveDriver.force`; the next accepted command ends it;
* above the pressure envelope (:class:`~airbrake_ros.core.safety.PressureEnvelope`) the
  supply closes and the valve vents whatever was commanded, and commands are rejected
  (``over_pressure``) until the envelope's :meth:`ValveDriver.reset_over_pressure`.

:meth:`ValveDriver.output` is called once per integration step with the chamber
pressure the valve measures at that instant (the holding loop and the envelope act on it)
and the valve's own pilot pressure (the holding loop's inner loop).
"""

from __future__ import annotations

import math
from collections import Counter
from dataclasses import dataclass

from airbrake_ros.core.parameters import param
from airbrake_ros.core.safety import (
    ENVELOPE_LATCHED,
    ENVELOPE_VENTING,
    EnvelopeParameters,
    HoldLoop,
    HoldLoopParameters,
    PressureEnvelope,
)

MODE_NORMAL = 0
MODE_HOLD = 1
MODE_VENT = 2
MODE_NAMES = {MODE_NORMAL: "normal", MODE_HOLD: "hold", MODE_VENT: "vent"}
MODE_BY_NAME = {name: mode for mode, name in MODE_NAMES.items()}


@dataclass(frozen=True)
class ValveDriverParameters(HoldLoopParameters):
    """The driver's safe state and watchdog; the holding loop's gains come first."""

    safe_state: str = param(
        "hold", "state applied on command timeout, when disarmed and on link faults: hold "
        "(the holding loop keeps the chamber pressure measured when it began) or vent "
        "(exhaust open: the brake releases)", choices=("hold", "vent"))
    command_timeout_s: float = param(
        0.1, "time without an accepted command before the safe state is applied",
        low=0.0, low_open=True, high=60.0)
    command_expiry_s: float = param(
        0.0, "a command's solenoid duties are applied for at most this long (a duty is "
        "sized for one 10 ms control period; the bench's plant_sim: 0.012); then both "
        "solenoids close, which holds the pilot, until the next command or the timeout "
        "(a late or missing successor does not let it go on charging or venting the "
        "pilot); 0 = off: a command applies until the next one", low=0.0, high=60.0)

    @property
    def safe_mode(self) -> int:
        return MODE_BY_NAME[self.safe_state]


@dataclass(frozen=True)
class ValveCommand:
    """The fields of an ``airbrake_msgs/ValveCommand`` that the valve side acts on
    (``stamp_ns``: the stamp of the sample the command answers)."""

    u: float
    supply_duty: float
    exhaust_duty: float
    mode: int = MODE_NORMAL
    sequence: int = 0
    controller: str = ""
    stamp_ns: int = 0


def command_rejection_reason(cmd: ValveCommand) -> str | None:
    """Why ``cmd``'s values must not reach the solenoids, or None when they are acceptable."""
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

    def __init__(self, params: ValveDriverParameters,
                 envelope: EnvelopeParameters | None = None):
        self.params = params
        self.envelope = PressureEnvelope(envelope or EnvelopeParameters())
        self.hold = HoldLoop(params)
        self.rejected = Counter()
        self.accepted_count = 0
        self.last_sequence = 0
        self._last_accept_s: float | None = None
        self._duties = (0.0, 0.0)
        self._mode = MODE_HOLD
        self._forced: tuple[int, str] | None = None
        self.timed_out = False
        self.expired = False                # the last command's duties ran out
        self.mode = params.safe_mode        # applied at the last output()
        self.reason = "no command yet"      # why that mode

    @property
    def rejected_count(self) -> int:
        return sum(self.rejected.values())

    def submit(self, cmd: ValveCommand, now_s: float) -> str | None:
        """Accept ``cmd`` at time ``now_s``; returns the rejection reason or None."""
        reason = command_rejection_reason(cmd)
        if reason is None and self.envelope.blocking:
            reason = "over_pressure"
        if reason is not None:
            self.rejected[reason] += 1
            return reason
        self.accepted_count += 1
        self.last_sequence = cmd.sequence
        self._last_accept_s = now_s
        self.timed_out = False
        self._forced = None
        self._mode = cmd.mode
        if cmd.mode == MODE_NORMAL:
            self._duties = (cmd.supply_duty, cmd.exhaust_duty)
        return None

    def force(self, mode: int, reason: str) -> None:
        """Apply ``mode`` (hold or vent) from now until the next accepted command."""
        self._forced = (mode, reason)

    def time_out(self, reason: str) -> None:
        """The caller's own command watch ran out (realtime, on its own schedule): the safe
        state from now until the next accepted command, reported as a timeout."""
        self._forced = (self.params.safe_mode, reason)
        self.timed_out = True

    def command_timeout_due_s(self) -> float | None:
        """When the command watchdog applies the safe state if no command comes before
        (the caller's time), or None: no command yet, or a safe state already forced or
        timed out."""
        if self._last_accept_s is None or self._forced is not None or self.timed_out:
            return None
        return self._last_accept_s + self.params.command_timeout_s

    @property
    def forced(self) -> str | None:
        """Why a safe state is forced until the next accepted command, or None."""
        return None if self._forced is None else self._forced[1]

    def reset_over_pressure(self) -> str | None:
        """Clear a latched over-pressure fault; why not, or None."""
        return self.envelope.reset()

    def _wanted(self, now_s: float) -> tuple[int, str]:
        """The mode the commands (or their absence) ask for, and why."""
        self.expired = False
        if self._forced is not None:
            return self._forced
        if self._last_accept_s is None:
            return self.params.safe_mode, "no command yet"
        if now_s - self._last_accept_s > self.params.command_timeout_s + 1e-12:
            self.timed_out = True
            return self.params.safe_mode, f"command timeout ({self.params.command_timeout_s} s)"
        expiry = self.params.command_expiry_s
        self.expired = (expiry > 0.0 and self._mode == MODE_NORMAL
                        and now_s - self._last_accept_s > expiry + 1e-12)
        return self._mode, "command expired: solenoids closed" if self.expired else "command"

    def output(self, now_s: float, chamber_gauge_pa: float,
               supply_gauge_pa: float | None = None,
               pilot_gauge_pa: float | None = None) -> tuple[float, float, int]:
        """(supply duty, exhaust duty, applied mode) at time ``now_s``, the chamber at
        ``chamber_gauge_pa`` (the supply, for the envelope, at ``supply_gauge_pa``; the
        valve's pilot pressure, for the holding loop, at ``pilot_gauge_pa``: None for a
        valve without a pilot sensor)."""
        state = self.envelope.update(chamber_gauge_pa, supply_gauge_pa)
        if state == ENVELOPE_VENTING:
            mode, self.reason = MODE_VENT, self.envelope.describe()
        elif state == ENVELOPE_LATCHED:
            mode, self.reason = MODE_HOLD, self.envelope.describe()
        else:
            mode, self.reason = self._wanted(now_s)
        self.mode = mode
        if mode != MODE_HOLD:
            self.hold.stop()
        if mode == MODE_HOLD:
            supply, exhaust = self.hold.duties(now_s, chamber_gauge_pa, pilot_gauge_pa)
        elif mode == MODE_VENT:
            supply, exhaust = 0.0, 1.0
        elif self.expired:
            supply, exhaust = 0.0, 0.0
        else:
            supply, exhaust = self._duties
        return supply, exhaust, mode
