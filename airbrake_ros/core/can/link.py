"""The CAN bridge's supervision of its link to the valve's I/O module, without ROS or a bus.

:class:`LinkSupervisor` is a state machine fed with events (connected, a valid or a
rejected status frame, a send failure, a controller command) and the time, and asked for
decisions (forward the controller's command or send the safe state, when to reconnect,
when to wake up next). States:

``disconnected``
    no bus (not opened yet, the connection broke, the server went away): reconnect
    attempts with exponential back-off from ``reconnect_initial_s`` to ``reconnect_max_s``;
``waiting``
    connected, not yet ``recovery_frames`` consecutive valid status frames: safe state;
``ok``
    valid status frames arrive: the controller's commands are forwarded, unless no
    controller command came for ``command_timeout_s`` (then the safe state is sent);
``fault``
    a status frame overdue by ``status_timeout_s`` (``status_timeout``), a run of
    ``bad_frame_limit`` rejected status frames (``bad_frames``) or a sensor fault reported
    by the module (``module_fault``): the safe state is sent at once and every
    ``safe_command_period_s``, until ``recovery_frames`` consecutive valid frames arrive
    with every expected status message fresh again.

The safe state itself (hold or vent) is the caller's; this class only says when.
Times are seconds of a monotonic clock given by the caller.
"""

from __future__ import annotations

from collections import Counter
from dataclasses import dataclass

from airbrake_ros.core.parameters import ParameterError, ParameterSet, param

DISCONNECTED = "disconnected"
WAITING = "waiting"
OK = "ok"
FAULT = "fault"
STATES = (DISCONNECTED, WAITING, OK, FAULT)


@dataclass(frozen=True)
class LinkParameters(ParameterSet):
    status_timeout_s: float = param(
        0.025, "a status message older than this is a fault (status every 10 ms: one lost "
        "frame and 5 ms of jitter tolerated; the safe state follows within 3 control "
        "periods)", low=0.001, high=10.0)
    bad_frame_limit: int = param(
        2, "consecutive rejected status frames (CRC, counter, length, range, identifier) "
        "that make a fault", low=1, high=1000)
    recovery_frames: int = param(
        3, "consecutive valid status frames needed to leave waiting or fault", low=1,
        high=1000)
    safe_command_period_s: float = param(
        0.01, "period of the safe-state command frames while they are due", low=0.001,
        high=1.0)
    reconnect_initial_s: float = param(
        0.1, "first wait before reconnecting after a failure", low=0.001, high=60.0)
    reconnect_max_s: float = param(
        2.0, "longest wait between reconnection attempts (doubling back-off)", low=0.001,
        high=600.0)
    tx_failure_limit: int = param(
        5, "consecutive send failures after which the connection is closed and reopened",
        low=1, high=10000)

    def validate(self) -> None:
        if self.reconnect_max_s < self.reconnect_initial_s:
            raise ParameterError("reconnect_max_s",
                                 f"must be >= reconnect_initial_s={self.reconnect_initial_s}")


@dataclass(frozen=True)
class Transition:
    time_s: float
    old_state: str
    new_state: str
    fault: str | None
    detail: str


class LinkSupervisor:
    def __init__(self, params: LinkParameters,
                 expected: tuple[str, ...] = ("VALVE_PRESSURES", "VALVE_STATE"), *,
                 command_timeout_s: float = 0.1, now_s: float = 0.0):
        self.params = params
        self.expected = tuple(expected)
        self.command_timeout_s = command_timeout_s
        self.state = DISCONNECTED
        self.fault: str | None = "disconnected"
        self.detail = "not connected yet"
        self.since_s = now_s
        self._transitions: list[Transition] = []
        self._backoff_s = params.reconnect_initial_s
        self._next_connect_s = now_s
        self._last_valid: dict[str, float | None] = {n: None for n in self.expected}
        self._last_rx_s: float | None = None
        self._good_run = 0
        self._bad_run = 0
        self._last_bad_reason: str | None = None
        self._tx_failures = 0
        self._last_command_s: float | None = None
        self._next_safe_s = now_s
        self.faults = Counter()          # how often each fault occurred
        self.connect_attempts = 0
        self.connect_failures = 0
        self.connections = 0
        self.safe_commands = 0

    # --- bookkeeping --------------------------------------------------------------
    def _go(self, now: float, state: str, fault: str | None, detail: str) -> None:
        if state == self.state and fault == self.fault and detail == self.detail:
            return
        old = self.state
        if state in (FAULT, DISCONNECTED) and (old, self.fault) != (state, fault):
            self.faults[fault] += 1
        if state != OK and old == OK:
            self._next_safe_s = now  # the safe state at once
        if state != OK:
            self._good_run = 0       # recovery counts from here
        self._transitions.append(Transition(now, old, state, fault, detail))
        if state != old:
            self.since_s = now
        self.state, self.fault, self.detail = state, fault, detail

    def pop_transitions(self) -> list[Transition]:
        out, self._transitions = self._transitions, []
        return out

    # --- connection ---------------------------------------------------------------
    def connect_due(self, now: float) -> bool:
        return self.state == DISCONNECTED and now >= self._next_connect_s

    def on_connected(self, now: float) -> None:
        self.connect_attempts += 1
        self.connections += 1
        self._backoff_s = self.params.reconnect_initial_s
        self._last_valid = {n: None for n in self.expected}
        self._last_rx_s = None
        self._good_run = self._bad_run = self._tx_failures = 0
        self._next_safe_s = now
        self._go(now, WAITING, None, "connected: waiting for valid status frames")

    def on_connect_failed(self, now: float, error: str) -> None:
        self.connect_attempts += 1
        self.connect_failures += 1
        wait = self._backoff_s
        self._next_connect_s = now + wait
        self._backoff_s = min(self._backoff_s * 2.0, self.params.reconnect_max_s)
        self._go(now, DISCONNECTED, "disconnected",
                 f"cannot connect ({error}); next attempt in {wait:.2f} s")

    def on_disconnected(self, now: float, error: str) -> None:
        self._next_connect_s = now + self._backoff_s
        self._go(now, DISCONNECTED, "disconnected", f"connection lost ({error})")

    @property
    def next_connect_s(self) -> float:
        return self._next_connect_s

    # --- status frames -------------------------------------------------------------
    def on_status(self, name: str, now: float, module_fault: str | None = None) -> None:
        """A valid status frame ``name``; ``module_fault``: a fault the module reports."""
        if self.state == DISCONNECTED:
            return
        self._last_rx_s = now
        if name in self._last_valid:
            self._last_valid[name] = now
        self._bad_run = 0
        if module_fault:
            self._good_run = 0
            self._go(now, FAULT, "module_fault", f"the I/O module reports {module_fault}")
            return
        self._good_run += 1
        if self.state in (WAITING, FAULT) and self._good_run >= self.params.recovery_frames \
                and self._all_fresh(now):
            was = "recovered" if self.state == FAULT else "link up"
            self._go(now, OK, None, f"{was}: {self._good_run} consecutive valid status frames")

    def on_rejected(self, reason: str, now: float) -> None:
        """A status frame that the decoder rejected (any reason but 'foreign')."""
        if self.state == DISCONNECTED:
            return
        self._last_rx_s = now
        self._good_run = 0
        self._bad_run += 1
        self._last_bad_reason = reason
        if self._bad_run >= self.params.bad_frame_limit and self.fault != "bad_frames":
            self._go(now, FAULT, "bad_frames",
                     f"{self._bad_run} consecutive bad status frames (last: {reason})")

    def _all_fresh(self, now: float) -> bool:
        limit = self.params.status_timeout_s
        return all(t is not None and now - t <= limit for t in self._last_valid.values())

    # --- transmission --------------------------------------------------------------
    def on_send_ok(self) -> None:
        self._tx_failures = 0

    def on_send_failed(self, now: float, error: str) -> bool:
        """Count a failed send; True when the connection should be closed and reopened."""
        self._tx_failures += 1
        return self._tx_failures >= self.params.tx_failure_limit

    # --- controller ----------------------------------------------------------------
    def on_controller_command(self, now: float) -> None:
        self._last_command_s = now

    def controller_timed_out(self, now: float) -> bool:
        return (self._last_command_s is None
                or now - self._last_command_s > self.command_timeout_s)

    # --- decisions -----------------------------------------------------------------
    def poll(self, now: float) -> None:
        """Apply the time-outs due at ``now``."""
        limit = self.params.status_timeout_s
        if self.state == OK:
            stale = [n for n, t in self._last_valid.items() if t is None or now - t > limit]
            if stale:
                if self._bad_run:
                    self._go(now, FAULT, "bad_frames",
                             f"no valid {', '.join(stale)} for {limit * 1e3:.0f} ms; "
                             f"{self._bad_run} bad frames (last: {self._last_bad_reason})")
                else:
                    self._go(now, FAULT, "status_timeout",
                             f"no valid {', '.join(stale)} for {limit * 1e3:.0f} ms")
        elif self.state == FAULT and self.fault != "status_timeout":
            if self._last_rx_s is None or now - self._last_rx_s > limit:
                self._go(now, FAULT, "status_timeout",
                         f"no status frame at all for {limit * 1e3:.0f} ms")

    def forward_commands(self, now: float) -> bool:
        """Whether a controller command received now goes to the bus."""
        return self.state == OK

    def safe_state_required(self, now: float) -> bool:
        return self.state != OK or self.controller_timed_out(now)

    def safe_command_due(self, now: float) -> bool:
        return (self.state != DISCONNECTED and self.safe_state_required(now)
                and now >= self._next_safe_s)

    def on_safe_sent(self, now: float) -> None:
        self.safe_commands += 1
        period = self.params.safe_command_period_s
        # keep a regular cadence; after a stall restart from now
        self._next_safe_s = max(self._next_safe_s + period, now + 0.5 * period)

    def next_deadline(self, now: float) -> float:
        """The next time at which :meth:`poll` or a safe command may have work to do."""
        limit = self.params.status_timeout_s
        times = []
        if self.state == DISCONNECTED:
            return self._next_connect_s
        if self.state == OK:
            times += [t + limit for t in self._last_valid.values() if t is not None]
            if self._last_command_s is not None and not self.controller_timed_out(now):
                times.append(self._last_command_s + self.command_timeout_s + 1e-4)
        elif self.state == FAULT and self.fault != "status_timeout" and self._last_rx_s:
            times.append(self._last_rx_s + limit)
        if self.safe_state_required(now):
            times.append(self._next_safe_s)
        return min(times) if times else now + 0.1

    def summary(self) -> dict:
        return {"state": self.state, "fault": self.fault or "", "detail": self.detail,
                "faults": dict(self.faults), "connections": self.connections,
                "connect_failures": self.connect_failures,
                "safe_commands_sent": self.safe_commands}
