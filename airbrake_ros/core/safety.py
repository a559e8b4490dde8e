"""Valve-side protection, without ROS: the pressure envelope, the holding loop, the gate.

Shared by every valve side (``plant_sim``, ``can_bridge``, ``valve_emulator``) so that the
simulated and the real valve protect the brake the same way (``doc/safety.md``):

:class:`PressureEnvelope`
    a maximum chamber pressure, also relative to the supply; above it the valve closes
    the supply and vents until the chamber is below the limit minus a hysteresis, and
    the over-pressure fault stays latched until an explicit reset.
:class:`HoldLoop`
    what ``hold`` means: a local loop on the two pilot solenoids that keeps the *chamber*
    pressure measured when the hold began, as a proportional valve's own electronics
    would. Closing both solenoids only freezes the pilot, and the chamber follows the
    pilot, not its own past (doc/safety.md, section 1).
:class:`CommandGate`
    which commands may reach the valve at all: only while armed, only from the one
    command owner (the ``controller`` field of ``ValveCommand``), only fresh ones (not
    older than ``max_command_age_s`` against the valve side's latest sample, sequence not
    going backwards for its sender), never while an emergency stop is latched. Every
    rejection is counted by reason, and every foreign sender by name.

Times are seconds, stamps integer nanoseconds, pressures gauge pascals; all given by the
caller (wall clock, simulated time or a frame's time stamp).
"""

from __future__ import annotations

import math
from collections import Counter
from dataclasses import dataclass

from airbrake_ros.core.parameters import ParameterError, ParameterSet, param
from airbrake_ros.core.units import PA_PER_BAR

# ---------------------------------------------------------------------------- envelope

#: Envelope states: within the envelope, venting an over-pressure, latched after it.
ENVELOPE_OK = "ok"
ENVELOPE_VENTING = "venting"
ENVELOPE_LATCHED = "latched"


@dataclass(frozen=True)
class EnvelopeParameters(ParameterSet):
    """The pressure envelope of the brake chamber (also what controllers refuse above)."""

    max_chamber_pressure_gauge_pa: float = param(
        6.0e5, "highest chamber pressure allowed (the bench's rated pressure); above it the "
        "valve closes the supply and vents", low=0.0, low_open=True, high=2.0e6)
    max_supply_fraction: float = param(
        1.0, "the limit relative to the measured supply pressure (gauge): the envelope is "
        "min(max_chamber_pressure_gauge_pa, max_supply_fraction * supply)", low=0.0,
        low_open=True, high=1.0)
    envelope_hysteresis_pa: float = param(
        2.0e4, "after a trip the valve vents until the chamber is this far below the limit",
        low=0.0, high=5.0e5)
    over_pressure_latch: bool = param(
        True, "keep the over-pressure fault (and the hold at the vented pressure) until an "
        "explicit reset; false: resume the commands once below the limit minus the "
        "hysteresis (an I/O module without a reset input: its bridge latches)")

    def validate(self) -> None:
        if self.envelope_hysteresis_pa >= self.max_chamber_pressure_gauge_pa:
            raise ParameterError(
                "envelope_hysteresis_pa",
                f"{self.envelope_hysteresis_pa!r} must be below max_chamber_pressure_gauge_pa"
                f" = {self.max_chamber_pressure_gauge_pa!r}")


def envelope_limit_gauge_pa(params: EnvelopeParameters,
                            supply_gauge_pa: float | None) -> float:
    """The chamber pressure limit (gauge); without a (finite) supply measurement only the
    absolute maximum applies."""
    limit = params.max_chamber_pressure_gauge_pa
    if supply_gauge_pa is not None and math.isfinite(supply_gauge_pa):
        limit = min(limit, params.max_supply_fraction * supply_gauge_pa)
    return limit


class PressureEnvelope:
    """The envelope's state machine: ``ok`` -> ``venting`` (above the limit) -> ``latched``
    (below limit minus hysteresis, until :meth:`reset`) or back to ``ok`` without the latch."""

    def __init__(self, params: EnvelopeParameters):
        self.params = params
        self.state = ENVELOPE_OK
        self.trips = 0
        self.trip_pressure_gauge_pa = math.nan    # chamber pressure at the last trip
        self.peak_gauge_pa = math.nan             # highest pressure seen while venting
        self.limit_gauge_pa = params.max_chamber_pressure_gauge_pa

    @property
    def blocking(self) -> bool:
        """Whether commands are held off (venting, or latched until the reset)."""
        return self.state != ENVELOPE_OK

    def update(self, chamber_gauge_pa: float, supply_gauge_pa: float | None) -> str:
        """Judge one chamber pressure measurement; returns the state."""
        self.limit_gauge_pa = limit = envelope_limit_gauge_pa(self.params, supply_gauge_pa)
        if chamber_gauge_pa > limit:
            if self.state != ENVELOPE_VENTING:
                self.trips += 1
                self.trip_pressure_gauge_pa = chamber_gauge_pa
                self.peak_gauge_pa = chamber_gauge_pa
            self.state = ENVELOPE_VENTING
            self.peak_gauge_pa = max(self.peak_gauge_pa, chamber_gauge_pa)
        elif self.state == ENVELOPE_VENTING:
            self.peak_gauge_pa = max(self.peak_gauge_pa, chamber_gauge_pa)
            release = max(limit - self.params.envelope_hysteresis_pa, 0.0)
            if chamber_gauge_pa <= release:
                self.state = ENVELOPE_LATCHED if self.params.over_pressure_latch \
                    else ENVELOPE_OK
        return self.state

    def reset(self) -> str | None:
        """Clear a latched fault; why not, or None. Refused while still venting."""
        if self.state == ENVELOPE_VENTING:
            return ("the chamber is still above the envelope "
                    f"({self.limit_gauge_pa / PA_PER_BAR:.2f} bar): venting")
        self.state = ENVELOPE_OK
        return None

    def describe(self) -> str:
        limit = f"{self.limit_gauge_pa / PA_PER_BAR:.2f} bar"
        if self.state == ENVELOPE_VENTING:
            return (f"over-pressure: {self.trip_pressure_gauge_pa / PA_PER_BAR:.2f} bar above "
                    f"the {limit} envelope, venting")
        if self.state == ENVELOPE_LATCHED:
            return (f"over-pressure fault latched (peak {self.peak_gauge_pa / PA_PER_BAR:.2f} "
                    f"bar, envelope {limit}): holding, reset needed")
        return f"within the {limit} envelope"


# -------------------------------------------------------------------------- hold loop

@dataclass(frozen=True)
class HoldLoopParameters(ParameterSet):
    """The valve side's own holding loop (what ``hold`` does); tuned on the plant of
    ``doc/plant_model.md``, see doc/safety.md section 2."""

    hold_gain_per_bar: float = param(
        3.0, "holding loop: solenoid duty per bar of chamber pressure below (supply) or above "
        "(exhaust) the held pressure", low=0.0, low_open=True, high=100.0)
    hold_damping_s_per_bar: float = param(
        0.08, "holding loop: exhaust duty per bar/s of chamber pressure rise (and supply per "
        "bar/s of fall): stops a pilot that ran ahead of the chamber", low=0.0, high=10.0)
    hold_deadband: float = param(
        0.02, "holding loop: a duty below this closes both solenoids, so that the valve is "
        "quiet at the held pressure (0.02 / 3 per bar: 0.007 bar)", low=0.0, high=0.5)
    hold_pilot_gain_per_bar: float = param(
        5.0, "holding loop with the valve's pilot pressure sensor: solenoid duty per bar "
        "of pilot pressure below (supply) or above (exhaust) its target; full duty beyond "
        "0.2 bar (above ~8 the pilot loop chatters with the 3 ms solenoid lag)",
        low=0.0, low_open=True, high=100.0)
    hold_pilot_chamber_gain: float = param(
        2.0, "holding loop with the pilot sensor: the pilot target is the held pressure "
        "plus this times the chamber's error (which overcomes the relay's 0.019 bar dead "
        "band: the chamber settles within 0.019 / (1 + this) bar)",
        low=0.0, high=20.0)
    hold_pilot_rate_s: float = param(
        0.02, "holding loop with the pilot sensor: the pilot target less this times the "
        "chamber pressure rate (brakes a chamber still moving)", low=0.0, high=1.0)
    hold_pilot_deadband: float = param(
        0.05, "holding loop with the pilot sensor: a duty below this closes both "
        "solenoids (0.05 / 5 per bar: the pilot within 0.01 bar of its target)",
        low=0.0, high=0.5)


class HoldLoop:
    """What ``hold`` does: keep the chamber at the pressure it had when the hold began.

    With the valve's pilot pressure (``pilot_gauge_pa``, the valve electronics' own sensor
    of the control pressure), a cascade, as a proportional valve's electronics close
    their loops: the chamber follows the pilot (relay, doc/plant_model.md 3.5), so the
    pilot is driven to a target, the held pressure corrected by the chamber's error,

        p_pilot* = p_held + Kc (p_held - p) - Kr dp/dt,
        duty = Kpilot (p_pilot* - p_pilot)      (supply > 0, exhaust < 0, saturated),

    both solenoids closed inside the dead band. A pilot that ran ahead of the chamber
    (a hold that begins mid-charge or mid-exhaust) is taken back to the held pressure at
    full exhaust or supply at once, before the chamber follows it further: the chamber
    then overshoots only what the relay passes while the pilot travels back (the
    physical bound of a valve driven by its pilot solenoids, doc/safety.md section 2).

    Without the pilot pressure (``None``: a valve without that sensor), a
    proportional-derivative loop on the chamber alone: duty = Kp (p_held - p) - Kd dp/dt,
    which sees a pilot that ran ahead only once the chamber moves.

    The chamber rate is taken between successive instants (the caller's integration
    steps); calls at the same instant give the same duties."""

    def __init__(self, params: HoldLoopParameters):
        self.params = params
        self.target_gauge_pa: float | None = None
        self._last: tuple[float, float] | None = None   # (time, pressure) of the last step
        self._rate = 0.0                                 # chamber pressure rate, Pa/s

    @property
    def active(self) -> bool:
        return self.target_gauge_pa is not None

    def stop(self) -> None:
        self.target_gauge_pa = None
        self._last = None

    def duties(self, now_s: float, chamber_gauge_pa: float,
               pilot_gauge_pa: float | None = None) -> tuple[float, float]:
        """(supply, exhaust) duty now; the first call after :meth:`stop` takes the chamber
        pressure it is given as the pressure to hold."""
        if self.target_gauge_pa is None:
            self.target_gauge_pa = chamber_gauge_pa
        if self._last is None:
            self._last, self._rate = (now_s, chamber_gauge_pa), 0.0
        elif now_s > self._last[0]:
            self._rate = (chamber_gauge_pa - self._last[1]) / (now_s - self._last[0])
            self._last = (now_s, chamber_gauge_pa)
        rate = self._rate   # a second call at the same instant (a report) changes nothing
        p = self.params
        error = self.target_gauge_pa - chamber_gauge_pa
        if pilot_gauge_pa is None:
            duty = (p.hold_gain_per_bar * error - p.hold_damping_s_per_bar * rate) / PA_PER_BAR
            deadband = p.hold_deadband
        else:
            pilot_target = (self.target_gauge_pa + p.hold_pilot_chamber_gain * error
                            - p.hold_pilot_rate_s * rate)
            duty = p.hold_pilot_gain_per_bar * (pilot_target - pilot_gauge_pa) / PA_PER_BAR
            deadband = p.hold_pilot_deadband
        if abs(duty) < deadband:
            return 0.0, 0.0
        if duty > 0.0:
            return min(duty, 1.0), 0.0
        return 0.0, min(-duty, 1.0)


# ------------------------------------------------------------------------ command gate

#: Why the gate rejects a command, in the order it checks (the first that applies counts).
GATE_REASONS = ("emergency_stop", "disarmed", "no_owner", "not_owner", "stale",
                "sequence_backwards")

STRICT = "strict"
BEST_EFFORT = "best_effort"


@dataclass(frozen=True)
class CommandGateParameters(ParameterSet):
    """Which commands a valve side accepts (arming, owner, freshness, emergency stop)."""

    arm_at_start: bool = param(
        False, "start armed (a valve side started by hand or by a test); false: apply "
        "nothing but the safe state until the arm service is called")
    command_owner: str = param(
        "", "the controller (ValveCommand.controller) whose commands are applied from the "
        "start; empty: none until the switch_owner service names one")
    max_command_age_s: float = param(
        0.1, "a command whose stamp (the sample it answers) is older than the valve "
        "side's latest sample by more than this is stale and rejected (10 control "
        "periods, the command watchdog's time: a controller that stood still answers its "
        "queue with old samples; a loaded machine may delay a good one by tens of ms)",
        low=0.0, low_open=True, high=60.0)
    emergency_stop_state: str = param(
        "vent", "state applied on an emergency stop: vent (the brake releases) or hold",
        choices=("vent", "hold"))


@dataclass(frozen=True)
class GatedCommand:
    """What the gate looks at in a command (``stamp_ns``: the sample it answers)."""

    controller: str
    sequence: int
    stamp_ns: int
    u: float = 0.0


@dataclass(frozen=True)
class OwnerSwitch:
    """The outcome of :meth:`CommandGate.switch_owner` (a bumpless switch: the incoming
    controller starts from ``last_applied`` and the pressure the caller measures)."""

    ok: bool
    message: str
    previous_owner: str
    owner: str
    last_applied: GatedCommand | None


class CommandGate:
    """Arming, the command owner, freshness and the emergency stop latch."""

    def __init__(self, params: CommandGateParameters):
        self.params = params
        self.armed = params.arm_at_start
        self.owner = params.command_owner
        self.rejected = Counter()          # reason -> commands
        self.foreign_senders = Counter()   # controller name -> commands of a non-owner
        self.last_applied: GatedCommand | None = None
        self.latest_sample_ns: int | None = None
        self.emergency_stop: tuple[str, str] | None = None   # (source, reason) latched
        self._inputs: dict[str, bool] = {}                   # e-stop inputs: pressed?
        self._sequences: dict[str, int] = {}                 # sender -> last accepted

    # --- inputs ------------------------------------------------------------------------
    def observe_sample(self, stamp_ns: int) -> None:
        """The valve side published (or received) a sample with this stamp."""
        if self.latest_sample_ns is None or stamp_ns > self.latest_sample_ns:
            self.latest_sample_ns = stamp_ns

    def check(self, cmd: GatedCommand) -> str | None:
        """Why ``cmd`` must not be applied (counted), or None."""
        if self.owner and cmd.controller != self.owner:
            self.foreign_senders[cmd.controller or "(unnamed)"] += 1
        reason = self._reason(cmd)
        if reason is not None:
            self.rejected[reason] += 1
        return reason

    def _reason(self, cmd: GatedCommand) -> str | None:
        if self.emergency_stop is not None:
            return "emergency_stop"
        if not self.armed:
            return "disarmed"
        if not self.owner:
            return "no_owner"
        if cmd.controller != self.owner:
            return "not_owner"
        if self.latest_sample_ns is not None and (
                self.latest_sample_ns - cmd.stamp_ns > self.params.max_command_age_s * 1e9):
            return "stale"
        if cmd.sequence < self._sequences.get(cmd.controller, 0):
            return "sequence_backwards"
        return None

    def applied(self, cmd: GatedCommand) -> None:
        """``cmd`` passed the gate and the driver: its sequence is the sender's latest."""
        self._sequences[cmd.controller] = cmd.sequence
        self.last_applied = cmd

    def forget_sequences(self) -> None:
        """Forget every sender's last sequence (a sender's writer went away: a restarted
        controller counts from 1 again)."""
        self._sequences.clear()

    @property
    def rejected_count(self) -> int:
        return sum(self.rejected.values())

    # --- operator actions ----------------------------------------------------------------
    def arm(self) -> tuple[bool, str]:
        if self.emergency_stop is not None:
            return False, (f"emergency stop latched ({self.emergency_stop[0]}): reset "
                           "it first")
        self.armed = True
        self.forget_sequences()
        owner = self.owner or "none yet: call switch_owner"
        return True, f"armed; command owner {owner}"

    def disarm(self) -> tuple[bool, str]:
        self.armed = False
        return True, "disarmed: safe state applied"

    def switch_owner(self, activate: str, deactivate: str = "",
                     strictness: str = STRICT) -> OwnerSwitch:
        """Make ``activate`` the command owner. ``deactivate`` names the owner expected to
        leave: with ``strict`` a mismatch refuses the switch, with ``best_effort`` it is
        only reported. The valve side keeps applying the last command (or its hold) until
        the incoming owner's first command: nothing jumps on the valve side."""
        previous = self.owner
        if not activate:
            return OwnerSwitch(False, "no controller to activate", previous, previous,
                               self.last_applied)
        note = ""
        if deactivate and deactivate != previous:
            text = f"the owner is '{previous or 'none'}', not '{deactivate}'"
            if strictness == STRICT:
                return OwnerSwitch(False, text, previous, previous, self.last_applied)
            note = f" ({text})"
        self.owner = activate
        self._sequences.pop(activate, None)
        return OwnerSwitch(True, f"command owner {previous or 'none'} -> {activate}{note}",
                           previous, activate, self.last_applied)

    def emergency_stop_input(self, source: str, pressed: bool, reason: str = "") -> bool:
        """The latched e-stop topic says ``source`` is pressed or released; True when this
        latched a new emergency stop."""
        self._inputs[source] = pressed
        if pressed:
            return self.trigger_emergency_stop(source, reason)
        return False

    def trigger_emergency_stop(self, source: str, reason: str = "") -> bool:
        """Latch an emergency stop (and disarm); True when it was not latched already."""
        self.armed = False
        if self.emergency_stop is not None:
            return False
        self.emergency_stop = (source or "(unnamed)", reason)
        return True

    def reset_emergency_stop(self) -> str | None:
        """Clear the latched emergency stop; why not, or None. Refused while an e-stop
        input is still pressed. The valve side stays disarmed: arming is a second step."""
        pressed = sorted(s for s, p in self._inputs.items() if p)
        if pressed:
            return "emergency stop still pressed by " + ", ".join(pressed)
        self.emergency_stop = None
        return None

    def describe(self) -> str:
        if self.emergency_stop is not None:
            source, reason = self.emergency_stop
            return f"emergency stop by {source}" + (f" ({reason})" if reason else "")
        if not self.armed:
            return "disarmed"
        return f"armed, owner {self.owner or 'none'}"
