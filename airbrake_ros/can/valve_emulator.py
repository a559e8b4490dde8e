"""``valve_emulator``: the valve's CAN I/O module, emulated: hardware in the loop on one PC.

Runs the nonlinear plant of ``plant_sim`` (:class:`~airbrake_ros.core.plant.ValvePlant`)
behind a CAN interface and speaks the protocol of ``config/airbrake_valve.dbc`` as the
real I/O module would: it keeps its own (wall, monotonic) clock, integrates the plant in
``integration_step_s`` steps, drives the solenoids only from valid ``VALVE_COMMAND``
frames through the same :class:`~airbrake_ros.core.valve_driver.ValveDriver` as the
simulator (rejection of bad commands, safe state after ``command_timeout_s`` without a
valid command: the module's own watchdog; ``hold`` is the module's holding loop on the
chamber pressure; the pressure envelope vents above its limit, unlatched by default
because a module has no reset input: the bridge latches), and sends ``VALVE_PRESSURES``
and ``VALVE_STATE`` every ``status_period_s``, and ``VALVE_STATE`` at once when the applied
mode changes between two of them (``state_on_change``: the watchdog's hold is on the bus
when it is applied, not up to a period later; it wakes for the watchdog's deadline).

It is not a ROS node (a CAN device is not on DDS), but it takes the command line the
bench gives every node: ``valve_emulator --ros-args --params-file F ... -p name:=value``.
Its own settings come from the ``valve_emulator`` section, the physical parameters of the
valve from the ``plant_sim`` section of the same files, so that simulator and emulator
model the same valve (``config/plant.yaml`` plus any override). A bad parameter ends it
with exit code 2 and one line naming the parameter, as a node.

Faults (for tests): ``fault`` at start, or an ``EMULATOR_FAULT_REQUEST`` frame from the
test tool's address at any time: ``drop`` (``fault_percent`` of the status frames),
``corrupt_crc``, ``freeze_counter``, ``counter_jump``, ``wrong_dlc`` (7 bytes),
``unknown_id`` (another PGN), ``out_of_range`` (J1939 error values), ``silent``,
``sensor_fault`` (chamber sensor fault bit), ``none``.
"""

from __future__ import annotations

import random
import signal
import sys
import threading
import time
from collections import Counter, deque
from dataclasses import dataclass
from typing import Callable

from airbrake_ros.can.bus import CanBusSettings, describe, make_message, open_bus, transport_alive
from airbrake_ros.can.protocol import valve_protocol
from airbrake_ros.core import parameters as core_params
from airbrake_ros.core.can import codec as cc
from airbrake_ros.core.parameters import ParameterError, ParameterSet, param
from airbrake_ros.core.plant import PlantParameters, ValvePlant
from airbrake_ros.core.safety import EnvelopeParameters
from airbrake_ros.core.units import PA_PER_BAR
from airbrake_ros.core.valve_driver import ValveCommand, ValveDriver, ValveDriverParameters
from airbrake_ros.system.realtime import set_realtime_priority
from airbrake_ros.system.ros_args import node_parameters

NODE_NAME = "valve_emulator"
PLANT_SECTION = "plant_sim"


@dataclass(frozen=True)
class EmulatorSettings(ParameterSet):
    dbc_file: str = param("", "DBC of the protocol; empty: config/airbrake_valve.dbc")
    integration_step_s: float = param(0.001, "integration step of the plant (as "
                                      "plant_sim)", low=1e-5, high=0.01)
    status_period_s: float = param(0.01, "period of the status frames (the sensors' "
                                   "sample period)", low=0.001, high=1.0)
    status_on_command: bool = param(False, "also send the status frames right after each "
                                    "accepted command (round-trip measurements)")
    state_on_change: bool = param(True, "also send VALVE_STATE at once when the applied "
                                  "mode changes between two periods (the watchdog's hold "
                                  "reported when it is applied)")
    initial_chamber_pressure_gauge_pa: float = param(0.0, "chamber (and pilot) pressure "
                                                     "at start", low=0.0, high=2.0e6)
    sensor_noise_std_pa: float = param(0.0, "white noise on the chamber pressure sensor",
                                       low=0.0, high=1.0e5)
    noise_seed: int = param(1, "seed of the sensor noise", low=0, high=2**31 - 1)
    max_counter_delta: int = param(3, "largest accepted step of the command frames' "
                                   "alive counter (lost frames)", low=1, high=14)
    fault: str = param("none", "fault injected from the start", choices=cc.FAULTS)
    fault_percent: float = param(100.0, "share of status frames a drop/corrupt_crc fault "
                                 "affects", low=0.0, high=100.0)
    fault_seed: int = param(1, "seed of the fault injection", low=0, high=2**31 - 1)
    accept_fault_requests: bool = param(True, "obey EMULATOR_FAULT_REQUEST frames")
    reconnect_initial_s: float = param(0.05, "first wait before reopening the bus",
                                       low=0.001, high=60.0)
    reconnect_max_s: float = param(1.0, "longest wait between attempts", low=0.001,
                                   high=600.0)
    realtime_priority: int = param(0, "SCHED_FIFO priority of the loop (needs root); 0: "
                                   "normal scheduling. The real module has a processor of "
                                   "its own: its timing does not depend on the bench "
                                   "computer's load", low=0, high=99)
    report_period_s: float = param(0.0, "print a one-line status every so often; 0: only "
                                   "on events", low=0.0, high=3600.0)
    latency_file: str = param("", "at exit, write for every accepted command the wall "
                              "time of its sample (s) and its sample-to-command latency "
                              "(ms), one command per line, to this file")


class ValveEmulator:
    """The module's logic, bus-agnostic: frames in, frames out, time given by the caller."""

    def __init__(self, plant_params: PlantParameters, driver_params: ValveDriverParameters,
                 settings: EmulatorSettings, protocol: cc.ValveProtocol | None = None, *,
                 envelope: EnvelopeParameters | None = None, now_s: float = 0.0,
                 log: Callable[[str], None] = lambda m: None):
        self.settings = settings
        self.protocol = protocol or valve_protocol(settings.dbc_file)
        self.plant = ValvePlant(plant_params, dt_s=settings.integration_step_s)
        self.plant.reset(chamber_pressure_pa=plant_params.atmospheric_pressure_pa
                         + settings.initial_chamber_pressure_gauge_pa)
        self.driver = ValveDriver(driver_params, envelope)
        self.decoder = cc.FrameDecoder(self.protocol, cc.EMULATOR_RX,
                                       max_counter_delta=settings.max_counter_delta,
                                       decode_brakes=False)
        self._log = log
        self._t0 = now_s
        self._next_status = now_s + settings.status_period_s
        self._counters = {"VALVE_PRESSURES": cc.AliveCounter(), "VALVE_STATE": cc.AliveCounter()}
        self._sent_mode: int | None = None      # the mode of the last VALVE_STATE sent
        self._frozen: dict[str, int] = {}
        self._noise = random.Random(settings.noise_seed)
        self._fault_rng = random.Random(settings.fault_seed)
        self.fault = "none"
        self.fault_percent = 100.0
        self._fault_until: float | None = None
        self._last_command_rejected = False
        self.stats = Counter()
        self.skipped_s = 0.0
        self._last_sample_s: float | None = None
        self._samples: deque = deque(maxlen=400)    # (time, VP counter) of the last 4 s
        self._last_answered_s = float("-inf")
        self.command_delays_ms: deque = deque(maxlen=100000)  # status sample -> command
        self.command_samples_s: deque = deque(maxlen=100000)  # ... and that sample's time
        self.set_fault(settings.fault, settings.fault_percent, 0.0, now_s)

    # --- time -----------------------------------------------------------------------
    @property
    def time_s(self) -> float:
        return self.plant.time_s

    def advance_to(self, now_s: float) -> None:
        """Integrate the plant up to ``now_s`` (whole steps; beyond 1 s late, skip)."""
        dt = self.plant.dt_s
        steps = int((now_s - self._t0 - self.plant.time_s) / dt + 1e-9)
        if steps > 1000:
            self.skipped_s += (steps - 1000) * dt
            self._t0 += (steps - 1000) * dt
            steps = 1000
        plant, driver = self.plant, self.driver
        supply = plant.params.supply_pressure_gauge_pa
        for _ in range(max(steps, 0)):
            s, e, _m = driver.output(plant.time_s, plant.chamber_pressure_gauge_pa, supply,
                                     plant.pilot_pressure_gauge_pa)
            plant.step(s, e)

    def next_deadline(self) -> float:
        """The next status period, or before it the instant the watchdog's safe state is
        in the plant (``state_on_change``): the first integration step after its deadline
        integrated."""
        due = self.driver.command_timeout_due_s() if self.settings.state_on_change else None
        if due is None:
            return self._next_status
        return min(self._next_status, self._t0 + due + 2.0 * self.plant.dt_s + 1e-6)

    # --- faults ---------------------------------------------------------------------
    def set_fault(self, fault: str, percent: float, duration_s: float, now_s: float) -> None:
        if fault not in cc.FAULTS:
            raise ValueError(f"unknown fault {fault!r}")
        if fault != self.fault:
            self._log(f"fault injection: {fault}"
                      + (f" ({percent:.0f} %)" if fault in ("drop", "corrupt_crc") else "")
                      + (f" for {duration_s:.2f} s" if duration_s > 0 else ""))
        self.fault = fault
        self.fault_percent = percent
        self._fault_until = now_s + duration_s if duration_s > 0 else None
        self._frozen = {}
        self.stats[f"fault_{fault}"] += 1

    def _active_fault(self, now_s: float) -> str:
        if self._fault_until is not None and now_s >= self._fault_until:
            self.set_fault("none", 100.0, 0.0, now_s)
        return self.fault

    def _hit(self) -> bool:
        return self._fault_rng.random() * 100.0 < self.fault_percent

    # --- frames in ------------------------------------------------------------------
    def handle_frame(self, can_id: int, data: bytes, now_s: float, *, is_extended=True,
                     is_error_frame=False, is_remote=False) -> list[tuple[int, bytes]]:
        """Act on a received frame; returns frames to send at once (status_on_command)."""
        result = self.decoder.decode(can_id, data, is_extended=is_extended,
                                     is_error_frame=is_error_frame, is_remote=is_remote)
        if result.rejected:
            self.stats["command_frames_rejected"] += 1
            self._last_command_rejected = True
            return []
        if not result.accepted:
            return []
        if result.name == "EMULATOR_FAULT_REQUEST":
            if self.settings.accept_fault_requests:
                r: cc.FaultRequest = result.value
                self.set_fault(r.fault, r.percent, r.duration_s, now_s)
            return []
        frame: cc.CommandFrame = result.value
        self.advance_to(now_s)
        cmd = ValveCommand(u=frame.supply_duty - frame.exhaust_duty,
                           supply_duty=frame.supply_duty, exhaust_duty=frame.exhaust_duty,
                           mode=frame.mode, sequence=frame.sequence)
        reason = self.driver.submit(cmd, self.plant.time_s)
        self._last_command_rejected = reason is not None
        if reason is None:
            # the loop's added latency: from the sample the controller answered (named by
            # the command) to the command taking effect
            sampled = self._answered_sample(frame.sample_counter, now_s)
            if sampled is not None:
                self.command_delays_ms.append((now_s - sampled) * 1e3)
                self.command_samples_s.append(sampled)
        self.stats["commands_accepted" if reason is None else "commands_rejected"] += 1
        if reason is None and self.settings.status_on_command:
            return self._status_frames(now_s, extra=True)
        return []

    def _answered_sample(self, counter: int | None, now_s: float) -> float | None:
        """Time of the sample a command answers, named by its 4-bit counter.

        A controller answers the samples in order, one command each: the sample after the
        one the previous command answered is the expected one, and when its counter
        matches it is taken even if the command is late by more than the counter's 16
        periods (after a stall of the bench computer, the backlog arrives at once). Else
        (the first command, a skipped sample) the newest sample with that counter.
        No counter (the bridge's own safe-state frames answer no sample): None.
        """
        if counter is None:
            return None
        chosen = None
        if self._last_answered_s > float("-inf"):
            for t, c in self._samples:
                if t > self._last_answered_s:
                    if c == counter and now_s - t < 2.0:
                        chosen = t
                    break
        if chosen is None:
            for t, c in reversed(self._samples):
                if c == counter and t <= now_s:
                    chosen = t
                    break
        if chosen is not None:
            self._last_answered_s = chosen
        return chosen

    # --- frames out -----------------------------------------------------------------
    def due_frames(self, now_s: float) -> list[tuple[int, bytes]]:
        """The status frames due at ``now_s``; between periods, VALVE_STATE alone if the
        applied mode changed since the last one sent (``state_on_change``), else none."""
        if now_s < self._next_status:
            return self._state_if_changed(now_s)
        period = self.settings.status_period_s
        self._next_status += period
        if self._next_status <= now_s:  # late by more than a period: restart the grid
            self.stats["status_periods_missed"] += 1
            self._next_status = now_s + period
        self._last_sample_s = now_s
        return self._status_frames(now_s)

    @property
    def rejected_commands(self) -> int:
        return self.driver.rejected_count + self.stats["command_frames_rejected"]

    def _state_if_changed(self, now_s: float) -> list[tuple[int, bytes]]:
        if not self.settings.state_on_change or self._sent_mode is None:
            return []
        self.advance_to(now_s)
        if self.driver.mode == self._sent_mode:
            return []
        self.stats["state_on_change"] += 1
        return self._status_frames(now_s, names=("VALVE_STATE",))

    def _status_frames(self, now_s: float, extra: bool = False,
                       names: tuple[str, ...] = ("VALVE_PRESSURES", "VALVE_STATE")
                       ) -> list[tuple[int, bytes]]:
        self.advance_to(now_s)
        plant, driver, proto = self.plant, self.driver, self.protocol
        supply, exhaust, mode = driver.output(plant.time_s, plant.chamber_pressure_gauge_pa,
                                              plant.params.supply_pressure_gauge_pa,
                                              plant.pilot_pressure_gauge_pa)
        fault = self._active_fault(now_s)
        noise = self.settings.sensor_noise_std_pa
        chamber = plant.chamber_pressure_pa + (self._noise.gauss(0.0, noise) if noise else 0.0)
        status = cc.ValveStatus(
            mode=mode, command_timeout=driver.accepted_count == 0 or driver.timed_out,
            supply_duty=supply, exhaust_duty=exhaust,
            fault_chamber_sensor=fault == "sensor_fault",
            fault_command_rejected=self._last_command_rejected,
            rejected_commands=self.rejected_commands)
        self._sent_mode = mode
        out = []
        for name in names:
            counter = self._next_counter(name, fault)
            if name == "VALVE_PRESSURES":
                self._samples.append((now_s, counter))
            if name == "VALVE_PRESSURES":
                can_id, data = proto.encode_pressures(chamber, plant.supply_pressure_pa,
                                                      driver.last_sequence, counter)
            else:
                can_id, data = proto.encode_state(status, counter)
            frame = self._inject(name, can_id, data, fault)
            if frame is not None:
                out.append(frame)
                self.stats["status_frames_sent"] += 1
        if extra:
            self.stats["status_on_command"] += 1
        return out

    def _next_counter(self, name: str, fault: str) -> int:
        counter = self._counters[name]
        if fault == "counter_jump":
            counter.value = (counter.value + 5) % cc.COUNTER_MODULO
        value = counter.next()
        if fault == "freeze_counter":
            return self._frozen.setdefault(name, value)
        return value

    def _inject(self, name: str, can_id: int, data: bytes, fault: str):
        if fault == "none" or fault == "sensor_fault" or fault in ("freeze_counter",
                                                                   "counter_jump"):
            return can_id, data
        if fault == "silent":
            self.stats["status_frames_suppressed"] += 1
            return None
        if fault == "drop":
            if self._hit():
                self.stats["status_frames_dropped"] += 1
                return None
            return can_id, data
        if fault == "corrupt_crc":
            if self._hit():
                self.stats["status_frames_corrupted"] += 1
                return can_id, bytes([data[0] ^ 0x5A]) + data[1:]
            return can_id, data
        if fault == "wrong_dlc":
            return can_id, data[:7]
        if fault == "unknown_id":
            return can_id ^ (0x0C << 8), data  # PGN 0xFF41 -> 0xFF4D, 0xFF42 -> 0xFF4E
        if fault == "out_of_range":
            raw = bytearray(data)
            if name == "VALVE_PRESSURES":
                raw[2], raw[3] = 0x00, 0xFE   # J1939 "error" indicator (0xFE00)
            else:
                raw[1] |= 0x30                # mode 3: not defined
            return can_id, self.protocol.seal(name, raw)
        return can_id, data


# ------------------------------------------------------------------ command line and run

def load_configuration(argv: list[str]):
    """(EmulatorSettings, CanBusSettings, ValveDriverParameters, PlantParameters,
    EnvelopeParameters) of the node command line ``argv``
    (:mod:`airbrake_ros.system.ros_args`)."""
    files, values = node_parameters(argv, NODE_NAME)
    sets = (EmulatorSettings, CanBusSettings, ValveDriverParameters, EnvelopeParameters)
    known = sorted(s.name for cls in sets for s in core_params.specs(cls))
    for name in sorted(values):
        if name not in known:
            raise ParameterError(name, core_params.unknown_message(name, known,
                                                                   f"'{NODE_NAME}'"))
    built = [core_params.build(cls, values, ignore_unknown=True) for cls in sets]
    plant = core_params.load(PlantParameters, files, PLANT_SECTION)
    settings = built[0]
    if settings.reconnect_max_s < settings.reconnect_initial_s:
        raise ParameterError("reconnect_max_s", "must be >= reconnect_initial_s")
    if settings.initial_chamber_pressure_gauge_pa > plant.supply_pressure_gauge_pa:
        raise ParameterError("initial_chamber_pressure_gauge_pa",
                             f"must not exceed supply_pressure_gauge_pa="
                             f"{plant.supply_pressure_gauge_pa}")
    steps = settings.status_period_s / settings.integration_step_s
    if steps < 1.0:
        raise ParameterError("status_period_s", "must be at least integration_step_s")
    return settings, built[1], built[2], plant, built[3]


def _log(message: str) -> None:
    print(f"[valve_emulator] {message}", flush=True)


class _ReopeningBus:
    """The module's python-can bus: opened with doubling back-off, reopened when it breaks.

    Five failed sends in a row count as a broken bus (a full transmit buffer that does
    not drain: nobody reads).
    """

    SEND_FAILURE_LIMIT = 5

    def __init__(self, bus_settings, settings: EmulatorSettings, stats: Counter,
                 log: Callable[[str], None], clock: Callable[[], float]):
        self.bus_settings = bus_settings
        self.bus = None
        self._clock = clock
        self.next_open_s = clock()
        self._initial_s = settings.reconnect_initial_s
        self._max_s = settings.reconnect_max_s
        self._backoff_s = self._initial_s
        self._send_failures = 0
        self._stats = stats
        self._log = log

    def try_open(self, now_s: float) -> bool:
        """Open the bus if the back-off allows; True when it is open now."""
        if now_s < self.next_open_s:
            return False
        b = self.bus_settings
        try:
            self.bus = open_bus(b)
        except Exception as exc:  # noqa: BLE001 - whatever the interface raises
            self._stats["bus_open_failed"] += 1
            failures = self._stats["bus_open_failed"]
            if failures in (1, 10) or failures % 100 == 0:
                self._log(f"cannot open the bus ({describe(exc)}); retrying")
            self.next_open_s = now_s + self._backoff_s
            self._backoff_s = min(self._backoff_s * 2.0, self._max_s)
            return False
        self._log(f"bus open: {b.interface} {b.channel}"
                  + (f" at {b.host}:{b.port}" if b.interface in ("socketcand", "remote")
                     else ""))
        self._backoff_s, self._send_failures = self._initial_s, 0
        return True

    def receive(self, timeout_s: float):
        """(a frame or None, why the bus is lost or None)."""
        try:
            msg = self.bus.recv(timeout_s)
        except Exception as exc:  # noqa: BLE001
            return None, describe(exc)
        if msg is None and not transport_alive(self.bus):
            return None, "connection closed by the server"
        return msg, None

    def send(self, frames: list[tuple[int, bytes]]) -> str | None:
        """Send ``frames`` in order; why the bus is lost, or None."""
        for can_id, data in frames:
            try:
                self.bus.send(make_message(can_id, data),
                              timeout=self.bus_settings.send_timeout_s)
                self._send_failures = 0
            except Exception as exc:  # noqa: BLE001 - full buffer, broken pipe, ...
                self._stats["send_failed"] += 1
                self._send_failures += 1
                if self._send_failures >= self.SEND_FAILURE_LIMIT:
                    return f"send failed: {describe(exc)}"
        return None

    def drop(self) -> None:
        """The bus broke: shut it down, reopen it after the current back-off."""
        self.close()
        self.next_open_s = self._clock() + self._backoff_s

    def close(self) -> None:
        if self.bus is not None:
            try:
                self.bus.shutdown()
            except Exception:  # noqa: BLE001
                pass
        self.bus = None


def _received_frame(emu: ValveEmulator, msg, now_s: float, log) -> list[tuple[int, bytes]]:
    """``emu``'s answer to a python-can frame; a frame it cannot handle is counted."""
    try:
        data = bytes(msg.data[:msg.dlc]) if msg.data is not None else b""
        return emu.handle_frame(int(msg.arbitration_id), data, now_s,
                                is_extended=bool(msg.is_extended_id),
                                is_error_frame=bool(msg.is_error_frame),
                                is_remote=bool(msg.is_remote_frame))
    except Exception as exc:  # noqa: BLE001 - never crash on a received frame
        emu.stats["frame_handling_errors"] += 1
        log(f"frame handling error: {describe(exc)}")
        return []


def _without_bus(emu: ValveEmulator, link: _ReopeningBus, now_s: float,
                 stop: threading.Event, clock: Callable[[], float]) -> None:
    """No bus: the sensors keep sampling (nothing to send them on) until it opens."""
    emu.advance_to(now_s)
    emu.due_frames(now_s)
    if link.try_open(now_s):
        emu.decoder.reset_counters()
        return
    stop.wait(min(max(min(link.next_open_s, emu.next_deadline()) - clock(), 0.001), 0.05))


def _on_bus(emu: ValveEmulator, link: _ReopeningBus, now_s: float,
            clock: Callable[[], float], log) -> None:
    """Wait for a frame until the next status frames are due, answer it, send what is due."""
    msg, lost = link.receive(min(max(emu.next_deadline() - now_s, 0.0), 0.05))
    now_s = clock()
    out = _received_frame(emu, msg, now_s, log) if msg is not None else []
    out += emu.due_frames(now_s)
    if lost is None:
        lost = link.send(out)
    if lost:
        log(f"bus lost ({lost}); reopening")
        link.drop()


def run(settings: EmulatorSettings, bus_settings, driver_params: ValveDriverParameters,
        plant_params: PlantParameters, stop: threading.Event, *,
        envelope: EnvelopeParameters | None = None,
        clock: Callable[[], float] = time.monotonic, log=_log) -> ValveEmulator:
    """The module's loop over a python-can bus (reopened whenever it breaks)."""
    emu = ValveEmulator(plant_params, driver_params, settings, envelope=envelope,
                        now_s=clock(), log=log)
    link = _ReopeningBus(bus_settings, settings, emu.stats, log, clock)
    period = settings.report_period_s
    next_report = clock() + period if period else None
    try:
        while not stop.is_set():
            now = clock()
            if next_report is not None and now >= next_report:
                next_report = now + period
                log(f"t={emu.time_s:.2f} s, chamber "
                    f"{emu.plant.chamber_pressure_gauge_pa / PA_PER_BAR:.3f} bar, fault "
                    f"{emu.fault}, {dict(emu.stats)}")
            if link.bus is None:
                _without_bus(emu, link, now, stop, clock)
            else:
                _on_bus(emu, link, now, clock, log)
    finally:
        link.close()
    return emu


def _realtime(priority: int) -> None:
    why = set_realtime_priority(priority)
    if why:
        _log(why)


def main(args: list[str] | None = None) -> int:
    argv = sys.argv[1:] if args is None else list(args)
    try:
        settings, bus_settings, driver_params, plant, envelope = load_configuration(argv)
        valve_protocol(settings.dbc_file)  # a bad DBC fails here, not later
    except ParameterError as exc:
        print(f"error: {exc}", file=sys.stderr, flush=True)
        return 2
    except (OSError, ValueError) as exc:
        print(f"error: parameter 'dbc_file': {exc}", file=sys.stderr, flush=True)
        return 2
    stop = threading.Event()

    def on_signal(_signum, _frame):
        stop.set()

    signal.signal(signal.SIGINT, on_signal)
    signal.signal(signal.SIGTERM, on_signal)
    _realtime(settings.realtime_priority)
    _log(f"ready: supply {plant.supply_pressure_gauge_pa / PA_PER_BAR:.2f} bar gauge, status every "
         f"{settings.status_period_s * 1e3:.0f} ms, command timeout "
         f"{driver_params.command_timeout_s} s -> {driver_params.safe_state}, fault "
         f"{settings.fault}")
    emu = run(settings, bus_settings, driver_params, plant, stop, envelope=envelope)
    _log(f"stopped at t={emu.time_s:.2f} s: {dict(emu.stats)}, driver accepted "
         f"{emu.driver.accepted_count}, rejected {dict(emu.driver.rejected)}")
    if settings.latency_file:
        wall = time.time() - time.monotonic()  # the loop's clock is monotonic
        with open(settings.latency_file, "w", encoding="ascii") as f:
            f.writelines(f"{t + wall:.6f} {d:.4f}\n"
                         for t, d in zip(emu.command_samples_s, emu.command_delays_ms))
    delays = sorted(emu.command_delays_ms)
    if delays:
        n = len(delays)
        _log(f"sample-to-command latency over {n} commands: median "
             f"{delays[n // 2]:.2f} ms, p99 {delays[min(n - 1, int(0.99 * n))]:.2f} ms, "
             f"max {delays[-1]:.2f} ms")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
