"""The ROS-free part of the ``can_bridge`` node: the bridge's I/O over a python-can bus.

:class:`CanBridgeEngine` runs a receive thread (checked decoding with
:class:`~airbrake_ros.core.can.codec.FrameDecoder`, supervision with
:class:`~airbrake_ros.core.can.link.LinkSupervisor`, reconnection, the safe-state
frames) and sends bounded by a time-out, so that a blocked or failing bus never blocks
the ROS executor for long and never raises into it. The node hands it
:class:`EngineCallbacks` for what it publishes.
"""

from __future__ import annotations

import logging
import socket
import statistics
import threading
import time
from collections import Counter, deque
from dataclasses import dataclass
from typing import Callable

from airbrake_ros.can.bus import CanBusSettings, describe, make_message, open_bus, transport_alive
from airbrake_ros.core.can import codec as cc
from airbrake_ros.core.can.link import LinkParameters, LinkSupervisor, Transition
from airbrake_ros.core.valve_driver import (
    MODE_HOLD,
    MODE_VENT,
    ValveCommand,
    command_rejection_reason,
)
from airbrake_ros.system.realtime import set_timer_slack_ns

log = logging.getLogger("airbrake_ros.can.bridge_engine")


@dataclass
class EngineCallbacks:
    """Called from the receive thread with the decoded value, the engine's (monotonic)
    time of reception and the frame's own time stamp (python-can's ``timestamp``: the
    kernel's receive time on socketcan, the hub's on socketcand; wall-clock seconds)."""

    on_pressures: Callable[[cc.PressureStatus, float, float], None] = lambda v, t, f: None
    on_state: Callable[[cc.ValveStatus, float, float], None] = lambda v, t, f: None
    on_brakes: Callable[[cc.VehicleBrakes, float, float], None] = lambda v, t, f: None
    on_transition: Callable[[Transition], None] = lambda tr: None


class CanBridgeEngine:
    """Valve commands to the bus, status frames from it; supervision; no ROS.

    :meth:`submit_command` (any thread, e.g. the ROS executor) sends a controller command
    at once while the link is ``ok``; otherwise, and while the controller is silent, the
    receive thread sends the safe state (``safe_state``: hold or vent) every
    ``safe_command_period_s``. :meth:`set_override` makes it send a given state instead of
    any controller command (the valve side's protection: emergency stop, over-pressure,
    disarmed), at once and every ``safe_command_period_s``, until it is lifted. Sends are
    serialised (the alive counter leaves in order) and bounded by ``send_timeout_s``; a
    failed send is counted, never raised, and ``tx_failure_limit`` failures in a row (or a
    broken connection) reopen the bus.
    Callbacks run in the receive thread.
    """

    def __init__(self, bus_settings: CanBusSettings, link: LinkParameters,
                 protocol: cc.ValveProtocol, *, safe_state: str = "hold",
                 command_timeout_s: float = 0.1, max_counter_delta: int = 3,
                 callbacks: EngineCallbacks | None = None,
                 bus_factory: Callable = open_bus, clock: Callable[[], float] = time.monotonic):
        self.bus_settings = bus_settings
        self.protocol = protocol
        self.safe_mode = MODE_VENT if safe_state == "vent" else MODE_HOLD
        self.callbacks = callbacks or EngineCallbacks()
        self._factory = bus_factory
        self._clock = clock
        self.clock = clock
        self.decoder = cc.FrameDecoder(protocol, cc.BRIDGE_RX,
                                       max_counter_delta=max_counter_delta)
        self.link = LinkSupervisor(link, cc.BRIDGE_RX, command_timeout_s=command_timeout_s,
                                   now_s=clock())
        self._lock = threading.RLock()       # supervisor, decoder, statistics
        self._bus = None
        self._bus_lock = threading.Lock()    # the bus object's life cycle and every send
        self._drop_request: str | None = None
        self._stop = threading.Event()
        self._threads: list[threading.Thread] = []
        self._counter = cc.AliveCounter()    # only under _bus_lock
        self._last_sequence = 0
        self._override: tuple[int, str] | None = None   # (mode, why) instead of commands
        self._next_override_s = 0.0
        self._sent_at: dict[int, float] = {}  # sequence byte -> send time (echo latency)
        self._echo_ms: deque = deque(maxlen=500)
        self._full_sequence: dict[int, int] = {}
        self.last_echo_sequence = 0
        self.tx_stats = Counter()
        self.command_rejected = Counter()
        self.module_rejected_total = 0
        self._module_rejected_raw: int | None = None
        self.last_brakes: cc.VehicleBrakes | None = None
        self.last_state: cc.ValveStatus | None = None
        # the receive loop comes round at least every 50 ms (its longest wait): a longer
        # gap is this process standing still (CPU, the GIL held by a blocked call)
        self.rx_gap_max_s = 0.0
        self.rx_stalls = 0           # gaps over RX_STALL_S
        self.rx_last_stall: tuple[float, float] | None = None   # (gap s, wall time)

    # --- life cycle --------------------------------------------------------------
    def start(self) -> "CanBridgeEngine":
        self._threads = [threading.Thread(target=self._rx_loop, name="can-rx", daemon=True)]
        for t in self._threads:
            t.start()
        return self

    def stop(self) -> None:
        self._stop.set()
        for t in self._threads:
            t.join(timeout=2.0)
        with self._bus_lock:
            self._close_bus_locked()

    # --- commands ----------------------------------------------------------------
    def submit_command(self, cmd: ValveCommand, sample_counter: int | None = None
                       ) -> str | None:
        """Send a controller command; returns why it was not sent, or None.

        ``sample_counter``: the alive counter of the VALVE_PRESSURES frame whose sample the
        command answers (the module measures the loop latency with it), if known.
        """
        now = self._clock()
        reason = command_rejection_reason(cmd)
        with self._lock:
            if reason is not None:
                self.command_rejected[reason] += 1
                return f"rejected: {reason}"
            self.link.on_controller_command(now)
            if self._override is not None:
                self.tx_stats["commands_held_override"] += 1
                return f"held: {self._override[1]}"
            if not self.link.forward_commands(now):
                self.tx_stats["commands_held"] += 1
                return f"held: link {self.link.state}"
            self._last_sequence = int(cmd.sequence)
            self._full_sequence[int(cmd.sequence) & 0xFF] = int(cmd.sequence)
        return self._transmit(cmd.supply_duty, cmd.exhaust_duty, cmd.mode, cmd.sequence,
                              "command", sample_counter)

    def set_override(self, mode: int | None, reason: str = "") -> None:
        """Send ``mode`` (hold or vent) instead of every controller command, at once and
        every ``safe_command_period_s``; ``None`` lifts it (the link decides again)."""
        with self._lock:
            old = None if self._override is None else self._override[0]
            self._override = None if mode is None else (mode, reason)
            if mode is None or mode == old:
                return
            self._next_override_s = self._clock()
        self._send_safe_if_due(self._clock())

    @property
    def override(self) -> tuple[int, str] | None:
        return self._override

    def _send_safe_if_due(self, now: float) -> None:
        with self._lock:
            if self._override is not None:
                if now < self._next_override_s:
                    return
                period = self.link.params.safe_command_period_s
                self._next_override_s = max(self._next_override_s + period,
                                            now + 0.5 * period)
                mode, kind = self._override[0], "override"
            elif self.link.safe_command_due(now):
                self.link.on_safe_sent(now)
                mode, kind = self.safe_mode, "safe"
            else:
                return
            sequence = self._last_sequence
        s, e = (0.0, 1.0) if mode == MODE_VENT else (0.0, 0.0)
        self._transmit(s, e, mode, sequence, kind)

    def _transmit(self, supply: float, exhaust: float, mode: int, sequence: int,
                  kind: str, sample_counter: int | None = None) -> str | None:
        with self._bus_lock:
            bus = self._bus
            if bus is None:
                self.tx_stats["no_bus"] += 1
                return "no bus"
            can_id, data = self.protocol.encode_command(supply, exhaust, mode, sequence,
                                                        self._counter.next(), sample_counter)
            try:
                bus.send(make_message(can_id, data), timeout=self.bus_settings.send_timeout_s)
            except Exception as exc:  # noqa: BLE001 - CanError, OSError, timeout, ...
                text = describe(exc)
                with self._lock:
                    self.tx_stats["send_failed"] += 1
                    self.tx_stats[f"send_failed:{type(exc).__name__}"] += 1
                    drop = self.link.on_send_failed(self._clock(), text)
                if (drop or isinstance(exc, (ConnectionError, socket.timeout))) \
                        and self._drop_request is None:
                    self._drop_request = f"send failed: {text}"
                return f"send failed: {text}"
            sent = self._clock()
        with self._lock:
            self.link.on_send_ok()
            self.tx_stats[f"sent_{kind}"] += 1
            if kind == "command":
                self._sent_at[int(sequence) & 0xFF] = sent
        return None

    # --- threads -----------------------------------------------------------------
    RX_STALL_S = 0.1
    #: frames handled in one pass at most (a flooded bus still gets its time-outs polled)
    RX_DRAIN_MAX = 256

    def _rx_loop(self) -> None:
        set_timer_slack_ns(1)
        last: float | None = None    # start of the previous pass with a bus
        while not self._stop.is_set():
            now = self._clock()
            bus = self._bus
            if bus is None:
                last = None
                self._connect_or_wait(now)
                continue
            if last is not None:
                self._note_gap(now - last)
            last = now
            if self._drop_request is not None:
                self._drop(self._drop_request)
                continue
            received = self._receive(bus, now)
            if received is None:
                continue
            with self._lock:
                self.link.poll(received)
            self._send_safe_if_due(received)
            self._emit()

    def _note_gap(self, gap_s: float) -> None:
        """Book the time between two passes of the receive loop."""
        if gap_s > self.rx_gap_max_s:
            self.rx_gap_max_s = gap_s
        if gap_s > self.RX_STALL_S:
            self.rx_stalls += 1
            self.rx_last_stall = (gap_s, time.time())

    def _connect_or_wait(self, now: float) -> None:
        """No bus: connect when the back-off allows, else wait for that (at most 0.1 s)."""
        self._maybe_connect(now)
        self._emit()
        if self._bus is None:
            with self._lock:
                wait = self.link.next_connect_s - self._clock()
            self._stop.wait(min(max(wait, 0.001), 0.1))

    def _receive(self, bus, now: float) -> float | None:
        """Wait for frames until the link's next deadline (at most 50 ms) and handle every
        frame already waiting; the time after the last one, None when the bus was lost."""
        with self._lock:
            deadline = self.link.next_deadline(now)
            if self._override is not None:
                deadline = min(deadline, self._next_override_s)
        try:
            msg = bus.recv(min(max(deadline - now, 0.0), 0.05))
        except Exception as exc:  # noqa: BLE001 - the bus went away
            self._drop(f"receive failed: {describe(exc)}")
            return None
        now = self._clock()
        if msg is None:
            if not transport_alive(bus):
                self._drop("connection closed by the server")
                return None
            return now
        # take every frame already waiting before judging time-outs: after a scheduling
        # delay the pressures and the state frame of one period wait together, and
        # polling between them would find the second one late
        drained = 0
        while msg is not None:
            self._handle(msg, now)
            drained += 1
            if drained >= self.RX_DRAIN_MAX:
                break
            try:
                msg = bus.recv(0.0)
            except Exception as exc:  # noqa: BLE001
                self._drop(f"receive failed: {describe(exc)}")
                break
            now = self._clock()
        return now if self._bus is not None else None

    def _maybe_connect(self, now: float) -> None:
        with self._lock:
            if not self.link.connect_due(now):
                return
        try:
            bus = self._factory(self.bus_settings)
        except Exception as exc:  # noqa: BLE001 - anything the interface raises
            with self._lock:
                self.link.on_connect_failed(self._clock(), describe(exc))
            return
        with self._bus_lock:
            self._bus = bus
            self._drop_request = None
        with self._lock:
            self.decoder.reset_counters()
            self.link.on_connected(self._clock())

    def _close_bus_locked(self) -> None:
        bus, self._bus = self._bus, None
        if bus is not None:
            try:
                bus.shutdown()
            except Exception:  # noqa: BLE001
                pass

    def _drop(self, reason: str) -> None:
        with self._bus_lock:
            self._close_bus_locked()
            self._drop_request = None
        with self._lock:
            self.decoder.reset_counters()
            self.link.on_disconnected(self._clock(), reason)

    def _handle(self, msg, now: float) -> None:
        can_id, data, ext, err, rtr, stamp = _frame_fields(msg)
        with self._lock:
            result = self.decoder.decode(can_id, data, is_extended=ext, is_error_frame=err,
                                         is_remote=rtr)
            if result.rejected:
                self.link.on_rejected(result.reason, now)
                return
            if not result.accepted:
                return
            self._book(result.name, result.value, now)
        callback = {"VALVE_PRESSURES": self.callbacks.on_pressures,
                    "VALVE_STATE": self.callbacks.on_state,
                    "BRAKES": self.callbacks.on_brakes}[result.name]
        try:
            callback(result.value, now, stamp)
        except Exception:  # noqa: BLE001 - a callback error must not stop the bus
            log.exception("bridge callback failed")

    def _book(self, name: str, value, now: float) -> None:
        """An accepted frame's effect on the link and the statistics (under the lock)."""
        if name == "BRAKES":
            self.last_brakes = value
        elif name == "VALVE_STATE":
            st: cc.ValveStatus = value
            self.last_state = st
            if self._module_rejected_raw is not None:
                self.module_rejected_total += (st.rejected_commands
                                               - self._module_rejected_raw) % 256
            self._module_rejected_raw = st.rejected_commands
            fault = None
            if st.sensor_fault:
                fault = ", ".join(f for f in st.faults if f.endswith("sensor")) + " fault"
            self.link.on_status("VALVE_STATE", now, fault)
        else:
            ps: cc.PressureStatus = value
            sent = self._sent_at.pop(ps.command_sequence, None)
            if sent is not None:
                self._echo_ms.append((now - sent) * 1e3)
            self.last_echo_sequence = self._full_sequence.get(ps.command_sequence,
                                                              ps.command_sequence)
            self.link.on_status("VALVE_PRESSURES", now)

    def _emit(self) -> None:
        with self._lock:
            transitions = self.link.pop_transitions()
        for tr in transitions:
            try:
                self.callbacks.on_transition(tr)
            except Exception:  # noqa: BLE001
                log.exception("transition callback failed")

    # --- reporting ----------------------------------------------------------------
    def snapshot(self) -> dict:
        with self._lock:
            out = dict(self.link.summary())
            st = self.decoder.stats
            out.update({f"frames_accepted_{k.lower()}": v for k, v in st.accepted.items()})
            out["frames_rejected"] = st.rejected_count
            out.update({f"rejected_{k}": v for k, v in sorted(st.rejected.items())})
            out["last_reject_reason"] = st.last_reject_reason or ""
            out["frames_ignored_foreign"] = st.ignored.get("foreign", 0)
            out.update({f"tx_{k}": v for k, v in sorted(self.tx_stats.items())})
            out.update({f"command_rejected_{k}": v
                        for k, v in sorted(self.command_rejected.items())})
            out["module_rejected_commands"] = self.module_rejected_total
            out["rx_loop_gap_max_ms"] = round(self.rx_gap_max_s * 1e3, 1)
            out["rx_loop_stalls_over_100ms"] = self.rx_stalls
            if self._echo_ms:
                out["command_echo_ms_median"] = round(statistics.median(self._echo_ms), 3)
            if self.last_state is not None:
                out["module_mode"] = self.last_state.mode
                out["module_command_timeout"] = self.last_state.command_timeout
                out["module_faults"] = ",".join(self.last_state.faults)
            if self.last_brakes is not None:
                b = self.last_brakes
                out["vehicle_brake_application_kpa"] = (
                    "n/a" if b.application_pressure_pa is None
                    else b.application_pressure_pa / 1e3)
            return out


def _frame_fields(msg) -> tuple[int, bytes, bool, bool, bool, float]:
    """(identifier, data, extended, error frame, remote frame, time stamp) of a python-can
    message; a strange object from a strange interface gives an identifier no decoder
    accepts."""
    try:
        data = bytes(msg.data[:msg.dlc]) if msg.data is not None else b""
        return (int(msg.arbitration_id), data, bool(msg.is_extended_id),
                bool(msg.is_error_frame), bool(msg.is_remote_frame), float(msg.timestamp))
    except Exception:  # noqa: BLE001
        return -1, b"", True, False, False, 0.0
