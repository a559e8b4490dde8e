"""The valve's CAN protocol, without ROS and without a bus: CRC, alive counter, J1939
identifiers, encoding and checked decoding of the frames of ``config/airbrake_valve.dbc``.

Frames (29-bit J1939-style identifiers, 8 bytes, Intel byte order; ``doc/can.md``):

============================  ==========  ==============================================
frame                         identifier  content
============================  ==========  ==============================================
VALVE_COMMAND (bench -> IO)   0x0CFF4080  solenoid duties, mode, sequence, answered sample
VALVE_PRESSURES (IO -> bench) 0x0CFF4181  chamber and supply pressure (absolute)
VALVE_STATE (IO -> bench)     0x0CFF4281  applied mode and duties, fault bits, watchdog
EMULATOR_FAULT_REQUEST        0x18EF81F9  bench only: fault injection into the emulator
BRAKES (vehicle ECU)          0x18FEFAxx  J1939 PGN 65274, optional, any source address
============================  ==========  ==============================================

Every frame but BRAKES is protected like an AUTOSAR E2E profile 1 frame: byte 0 is a
CRC-8 SAE J1850 (polynomial 0x1D, initial value 0xFF, final XOR 0xFF; check value 0x4B
over ``b"123456789"``) over the two bytes of the data id (the frame's PGN, low byte first)
followed by bytes 1..7, and bits 0-3 of byte 1 are a 4-bit alive counter. The data id in
the CRC makes a frame that arrives under another identifier fail its CRC. (The CRC
function and the layout follow profile 1; bit-exactness with a particular AUTOSAR stack's
chained CRC calls is not claimed.)

:class:`FrameDecoder` accepts only the frames a role expects, and rejects, counting each
reason, frames with an unexpected identifier from a known sender (``unknown_id``), a
wrong length (``dlc``), a bad CRC (``crc``), a repeated (``counter_repeated``) or jumping
(``counter_jump``) alive counter, or a signal outside its DBC range (``out_of_range``);
frames of other senders are ignored (counted as ``foreign``), never an error.
Nothing a bus can deliver makes :meth:`FrameDecoder.decode` raise.
"""

from __future__ import annotations

import math
from collections import Counter
from dataclasses import dataclass, field
from functools import lru_cache
from pathlib import Path
from typing import Any

# ------------------------------------------------------------------------------ CRC-8

CRC8_POLY = 0x1D
CRC8_INIT = 0xFF
CRC8_XOR_OUT = 0xFF
CRC8_CHECK = 0x4B  # crc8_sae_j1850(b"123456789")


def _make_crc8_table(poly: int) -> tuple[int, ...]:
    table = []
    for byte in range(256):
        crc = byte
        for _ in range(8):
            crc = ((crc << 1) ^ poly) & 0xFF if crc & 0x80 else (crc << 1) & 0xFF
        table.append(crc)
    return tuple(table)


_CRC8_TABLE = _make_crc8_table(CRC8_POLY)


def crc8_sae_j1850(data: bytes | bytearray, init: int = CRC8_INIT,
                   xor_out: int = CRC8_XOR_OUT) -> int:
    """CRC-8 SAE J1850 (MSB first, no reflection), table-driven."""
    crc = init
    table = _CRC8_TABLE
    for b in data:
        crc = table[crc ^ b]
    return crc ^ xor_out


def frame_crc(data_id: int, data: bytes | bytearray) -> int:
    """The CRC of a frame: over the data id (low, high byte) and ``data[1:8]``."""
    return crc8_sae_j1850(bytes((data_id & 0xFF, (data_id >> 8) & 0xFF)) + bytes(data[1:8]))


# ------------------------------------------------------------------------ alive counter

COUNTER_MODULO = 16


class AliveCounter:
    """The sender's 4-bit counter: 0, 1, ..., 15, 0, ..."""

    def __init__(self, start: int = 0):
        self.value = start % COUNTER_MODULO

    def next(self) -> int:
        value = self.value
        self.value = (self.value + 1) % COUNTER_MODULO
        return value


class CounterCheck:
    """The receiver's check of one frame's alive counter.

    The first counter after :meth:`reset` is taken as is. After that a frame must advance
    the counter by 1 .. ``max_delta`` (mod 16; more than 1 means frames were lost):
    an equal counter is ``counter_repeated`` (a frozen sender), a larger step
    ``counter_jump``. The check re-synchronises on every frame, so one jump costs one
    frame; a sender that keeps jumping or repeating is rejected frame after frame.
    """

    def __init__(self, max_delta: int = 3):
        if not 1 <= max_delta <= COUNTER_MODULO - 2:
            raise ValueError(f"max_delta must be in 1..{COUNTER_MODULO - 2}, got {max_delta}")
        self.max_delta = max_delta
        self.last: int | None = None

    def reset(self) -> None:
        self.last = None

    def check(self, counter: int) -> str | None:
        last, self.last = self.last, counter
        if last is None:
            return None
        delta = (counter - last) % COUNTER_MODULO
        if delta == 0:
            return "counter_repeated"
        if delta > self.max_delta:
            return "counter_jump"
        return None


# ----------------------------------------------------------------------- J1939 identifiers

PDU2_THRESHOLD = 240  # PDU format >= 240: broadcast (PDU2), else destination-specific


@dataclass(frozen=True)
class J1939Id:
    priority: int
    pgn: int                       # for PDU1 without the destination byte
    source_address: int
    destination_address: int | None = None  # PDU1 only; None for broadcast (PDU2)

    @property
    def pdu_format(self) -> int:
        return (self.pgn >> 8) & 0xFF


def compose_id(priority: int, pgn: int, source_address: int,
               destination_address: int | None = None) -> int:
    """The 29-bit identifier: priority (3 bits), PGN (18 bits), source address (8 bits).

    For a PDU1 PGN (PDU format < 240) the PDU-specific byte carries the destination.
    """
    if not 0 <= priority <= 7:
        raise ValueError(f"priority {priority} not in 0..7")
    if not 0 <= pgn <= 0x3FFFF:
        raise ValueError(f"PGN {pgn:#x} not in 0..0x3FFFF")
    if not 0 <= source_address <= 0xFF:
        raise ValueError(f"source address {source_address:#x} not in 0..0xFF")
    pf = (pgn >> 8) & 0xFF
    if pf < PDU2_THRESHOLD:
        if destination_address is None or not 0 <= destination_address <= 0xFF:
            raise ValueError(f"PGN {pgn:#x} is PDU1: a destination address 0..0xFF is "
                             "needed")
        pgn = (pgn & 0x3FF00) | destination_address
    elif destination_address is not None:
        raise ValueError(f"PGN {pgn:#x} is PDU2 (broadcast): no destination address")
    return (priority << 26) | (pgn << 8) | source_address


def parse_id(can_id: int) -> J1939Id:
    """Priority, PGN, source and (PDU1) destination address of a 29-bit identifier."""
    can_id &= 0x1FFFFFFF
    priority = (can_id >> 26) & 0x7
    pgn = (can_id >> 8) & 0x3FFFF
    sa = can_id & 0xFF
    if ((pgn >> 8) & 0xFF) < PDU2_THRESHOLD:
        return J1939Id(priority, pgn & 0x3FF00, sa, pgn & 0xFF)
    return J1939Id(priority, pgn, sa, None)


# ------------------------------------------------------------------------- the protocol

PGN_VALVE_COMMAND = 0xFF40
PGN_VALVE_PRESSURES = 0xFF41
PGN_VALVE_STATE = 0xFF42
PGN_EMULATOR_FAULT_REQUEST = 0xEF00   # proprietary A, destination-specific
PGN_BRAKES = 65274                    # 0xFEFA, J1939 "Brakes"

BENCH_ADDRESS = 0x80      # the bench computer (can_bridge)
VALVE_IO_ADDRESS = 0x81   # the valve's CAN I/O module (or the emulator)
TEST_TOOL_ADDRESS = 0xF9  # off-board diagnostic-service tool: fault injection

MODE_NORMAL, MODE_HOLD, MODE_VENT = 0, 1, 2  # as airbrake_msgs/ValveCommand

#: Faults the emulator can inject into its status frames (FR_Fault of the DBC).
FAULTS = ("none", "drop", "corrupt_crc", "freeze_counter", "counter_jump", "wrong_dlc",
          "unknown_id", "out_of_range", "silent", "sensor_fault")

#: Why a frame can be rejected (every one is counted by FrameDecoder).
REJECT_REASONS = ("unknown_id", "dlc", "crc", "counter_repeated", "counter_jump",
                  "out_of_range", "error_frame", "remote_frame", "malformed")

KPA = 1000.0
PERCENT = 100.0


@lru_cache(maxsize=8)
def _load_dbc(path: str):
    import cantools  # local: importing cantools costs ~0.2 s
    return cantools.database.load_file(path, database_format="dbc", strict=True)


@dataclass(frozen=True)
class CommandFrame:
    supply_duty: float      # 0..1
    exhaust_duty: float     # 0..1
    mode: int
    sequence: int           # 0..255 (low byte of the ROS sequence)
    counter: int = 0
    sample_counter: int | None = None  # VP_Counter of the sample it answers, if any


@dataclass(frozen=True)
class PressureStatus:
    chamber_pressure_pa: float   # absolute
    supply_pressure_pa: float    # absolute
    command_sequence: int
    counter: int = 0


@dataclass(frozen=True)
class ValveStatus:
    mode: int
    command_timeout: bool
    supply_duty: float
    exhaust_duty: float
    fault_chamber_sensor: bool = False
    fault_supply_sensor: bool = False
    fault_supply_solenoid: bool = False
    fault_exhaust_solenoid: bool = False
    fault_command_rejected: bool = False
    rejected_commands: int = 0
    counter: int = 0

    @property
    def sensor_fault(self) -> bool:
        return self.fault_chamber_sensor or self.fault_supply_sensor

    @property
    def faults(self) -> tuple[str, ...]:
        names = ("chamber_sensor", "supply_sensor", "supply_solenoid", "exhaust_solenoid",
                 "command_rejected")
        return tuple(n for n in names if getattr(self, "fault_" + n))


@dataclass(frozen=True)
class FaultRequest:
    fault: str
    percent: float = 100.0
    duration_s: float = 0.0      # 0: until cleared


@dataclass(frozen=True)
class VehicleBrakes:
    """J1939 PGN 65274; pressures in Pa (gauge), None when 'not available'/'error'."""

    application_pressure_pa: float | None
    primary_pressure_pa: float | None
    secondary_pressure_pa: float | None
    source_address: int


@dataclass(frozen=True)
class DecodeResult:
    outcome: str                 # "accepted", "rejected" or "ignored"
    name: str | None = None      # DBC message name, when the identifier was recognised
    reason: str | None = None    # rejected/ignored: why
    value: Any = None            # accepted: CommandFrame, PressureStatus, ...

    @property
    def accepted(self) -> bool:
        return self.outcome == "accepted"

    @property
    def rejected(self) -> bool:
        return self.outcome == "rejected"


_SIGNAL_PREFIX = {"VALVE_COMMAND": "VC_", "VALVE_PRESSURES": "VP_", "VALVE_STATE": "VS_",
                  "EMULATOR_FAULT_REQUEST": "FR_", "BRAKES": "BRK_"}
_PROTECTED = ("VALVE_COMMAND", "VALVE_PRESSURES", "VALVE_STATE", "EMULATOR_FAULT_REQUEST")
_COUNTED = ("VALVE_COMMAND", "VALVE_PRESSURES", "VALVE_STATE")


class ValveProtocol:
    """The DBC of the valve (cantools) plus CRC and counter rules; encodes frames.

    ``dbc_path``: the DBC file (the bench's is ``config/airbrake_valve.dbc``, which
    :func:`airbrake_ros.can.protocol.valve_protocol` finds); a file that lacks a message
    or breaks a rule of the protocol (CRC in byte 0, counter in bits 8-11, 8-byte
    extended frames) raises ValueError.

    Encoders take SI values (Pa absolute, duties 0..1) and return ``(can_id, data)``;
    the CRC is filled in, the counter is the caller's (an :class:`AliveCounter`).
    """

    def __init__(self, dbc_path: str | Path):
        path = Path(dbc_path)
        self.dbc_path = path
        self.db = _load_dbc(str(path.resolve()))
        self.messages = {}
        for name in _SIGNAL_PREFIX:
            try:
                self.messages[name] = self.db.get_message_by_name(name)
            except KeyError:
                raise ValueError(f"{path}: no message {name}") from None
        for name in _PROTECTED:
            msg = self.messages[name]
            crc = msg.get_signal_by_name(_SIGNAL_PREFIX[name] + "CRC")
            if (crc.start, crc.length, crc.byte_order) != (0, 8, "little_endian"):
                raise ValueError(f"{path}: {name}: the CRC must be byte 0")
            if not msg.is_extended_frame or msg.length != 8:
                raise ValueError(f"{path}: {name}: must be an 8-byte extended frame")
        for name in _COUNTED:
            cnt = self.messages[name].get_signal_by_name(_SIGNAL_PREFIX[name] + "Counter")
            if (cnt.start, cnt.length) != (8, 4):
                raise ValueError(f"{path}: {name}: the counter must be bits 8-11")
        self.ids = {name: m.frame_id for name, m in self.messages.items()}
        self.j1939 = {name: parse_id(i) for name, i in self.ids.items()}
        # signal ranges for the decode-side range check (cantools does none on decode)
        self.ranges = {
            name: [(s.name, s.minimum, s.maximum) for s in m.signals
                   if s.minimum is not None and s.maximum is not None]
            for name, m in self.messages.items()}

    # --- helpers
    def data_id(self, name: str) -> int:
        return self.j1939[name].pgn & 0xFFFF

    def seal(self, name: str, data: bytes | bytearray) -> bytes:
        """``data`` with byte 0 replaced by its CRC (for a frame built by hand)."""
        out = bytearray(data)
        out[0] = frame_crc(self.data_id(name), out)
        return bytes(out)

    def _encode(self, name: str, values: dict[str, float]) -> tuple[int, bytes]:
        msg = self.messages[name]
        prefix = _SIGNAL_PREFIX[name]
        full = {prefix + k: v for k, v in values.items()}
        if name in _PROTECTED:
            full[prefix + "CRC"] = 0
        data = msg.encode(full, padding=True, strict=True)
        if name in _PROTECTED:
            data = self.seal(name, data)
        return msg.frame_id, data

    # --- encoders
    def encode_command(self, supply_duty: float, exhaust_duty: float, mode: int,
                       sequence: int, counter: int,
                       sample_counter: int | None = None) -> tuple[int, bytes]:
        return self._encode("VALVE_COMMAND", {
            "Counter": counter % COUNTER_MODULO, "Mode": int(mode),
            "SupplyDuty": _clamp(supply_duty, 0.0, 1.0) * PERCENT,
            "ExhaustDuty": _clamp(exhaust_duty, 0.0, 1.0) * PERCENT,
            "Sequence": int(sequence) & 0xFF,
            "SampleCounter": 0 if sample_counter is None else sample_counter % COUNTER_MODULO,
            "SampleValid": 0 if sample_counter is None else 1})

    def encode_pressures(self, chamber_pressure_pa: float, supply_pressure_pa: float,
                         command_sequence: int, counter: int) -> tuple[int, bytes]:
        top = self.messages["VALVE_PRESSURES"].get_signal_by_name(
            "VP_ChamberPressure").maximum
        return self._encode("VALVE_PRESSURES", {
            "Counter": counter % COUNTER_MODULO,
            "ChamberPressure": _clamp(chamber_pressure_pa / KPA, 0.0, top),
            "SupplyPressure": _clamp(supply_pressure_pa / KPA, 0.0, top),
            "CommandSequence": int(command_sequence) & 0xFF})

    def encode_state(self, status: ValveStatus, counter: int) -> tuple[int, bytes]:
        return self._encode("VALVE_STATE", {
            "Counter": counter % COUNTER_MODULO, "Mode": int(status.mode),
            "CommandTimeout": int(bool(status.command_timeout)),
            "SupplyDuty": _clamp(status.supply_duty, 0.0, 1.0) * PERCENT,
            "ExhaustDuty": _clamp(status.exhaust_duty, 0.0, 1.0) * PERCENT,
            "FaultChamberSensor": int(status.fault_chamber_sensor),
            "FaultSupplySensor": int(status.fault_supply_sensor),
            "FaultSupplySolenoid": int(status.fault_supply_solenoid),
            "FaultExhaustSolenoid": int(status.fault_exhaust_solenoid),
            "FaultCommandRejected": int(status.fault_command_rejected),
            "RejectedCommands": int(status.rejected_commands) & 0xFF})

    def encode_fault_request(self, request: FaultRequest) -> tuple[int, bytes]:
        return self._encode("EMULATOR_FAULT_REQUEST", {
            "Fault": FAULTS.index(request.fault),
            "Percent": _clamp(request.percent, 0.0, 100.0),
            "Duration": _clamp(request.duration_s, 0.0, 655.35)})

    def encode_brakes(self, application_kpa: float | None, primary_kpa: float | None = None,
                      secondary_kpa: float | None = None,
                      source_address: int = 0x0B) -> tuple[int, bytes]:
        """A PGN 65274 frame (for tests and the bench: the vehicle side), None = 0xFF."""
        def raw(v):
            return 0xFF if v is None else int(round(_clamp(v, 0.0, 1000.0) / 4.0))
        data = bytes([raw(application_kpa), raw(primary_kpa), raw(secondary_kpa)]
                     + [0xFF] * 5)
        return compose_id(6, PGN_BRAKES, source_address), data


def _clamp(v: float, lo: float, hi: float) -> float:
    if not math.isfinite(v):
        raise ValueError(f"not a finite value: {v!r}")
    return lo if v < lo else hi if v > hi else v


# ------------------------------------------------------------------------------ decoding

#: Which frames each side of the link expects (and whose sender it is).
BRIDGE_RX = ("VALVE_PRESSURES", "VALVE_STATE")
EMULATOR_RX = ("VALVE_COMMAND", "EMULATOR_FAULT_REQUEST")


@dataclass
class DecoderStats:
    accepted: Counter = field(default_factory=Counter)   # by message name
    rejected: Counter = field(default_factory=Counter)   # by reason
    ignored: Counter = field(default_factory=Counter)    # by reason: foreign
    last_reject_reason: str | None = None

    @property
    def rejected_count(self) -> int:
        return sum(self.rejected.values())


class FrameDecoder:
    """Checked decoding of the frames one side of the link receives.

    ``expected``: the DBC messages this side acts on (``BRIDGE_RX`` or ``EMULATOR_RX``).
    A frame is recognised by PGN and source address. With the PGN of an expected message
    but another source, or from an expected sender with an unknown PGN, it is rejected as
    ``unknown_id``; everything else (other senders' frames, this side's own frames echoed
    back) is ignored as ``foreign``. ``decode_brakes`` also accepts PGN 65274 from any sender.
    """

    def __init__(self, protocol: ValveProtocol, expected=BRIDGE_RX, *,
                 max_counter_delta: int = 3, decode_brakes: bool = True):
        self.protocol = protocol
        self.expected = tuple(expected)
        self.decode_brakes = decode_brakes
        self.stats = DecoderStats()
        self._by_key = {}
        senders = set()
        for name in self.expected:
            j = protocol.j1939[name]
            self._by_key[(j.pgn, j.source_address)] = name
            senders.add(j.source_address)
        self._expected_pgns = {protocol.j1939[n].pgn for n in self.expected}
        self._senders = senders
        self._counters = {n: CounterCheck(max_counter_delta) for n in self.expected
                          if n in _COUNTED}

    def reset_counters(self) -> None:
        """Forget the last counters (after a time-out or reconnect): next frame re-syncs."""
        for c in self._counters.values():
            c.reset()

    def _reject(self, reason: str, name: str | None = None) -> DecodeResult:
        self.stats.rejected[reason] += 1
        self.stats.last_reject_reason = reason
        return DecodeResult("rejected", name, reason)

    def _ignore(self, reason: str, name: str | None = None) -> DecodeResult:
        self.stats.ignored[reason] += 1
        return DecodeResult("ignored", name, reason)

    def decode(self, can_id: int, data: bytes | bytearray, *, is_extended: bool = True,
               is_error_frame: bool = False, is_remote: bool = False) -> DecodeResult:
        """Classify and decode one received frame; never raises."""
        try:
            return self._decode(can_id, data, is_extended, is_error_frame, is_remote)
        except Exception:  # noqa: BLE001 - a received frame must never crash the receiver
            return self._reject("malformed")

    def _decode(self, can_id, data, is_extended, is_error_frame, is_remote) -> DecodeResult:
        if is_error_frame:
            return self._reject("error_frame")
        if not isinstance(can_id, int) or can_id < 0:
            return self._reject("malformed")
        if not is_extended:
            return self._ignore("foreign")
        if can_id > 0x1FFFFFFF:
            return self._reject("malformed")
        data = bytes(data) if data is not None else b""
        jid = parse_id(can_id)
        name = self._by_key.get((jid.pgn, jid.source_address))
        if name is None:
            return self._decode_unexpected(jid, data, is_remote)
        if name == "EMULATOR_FAULT_REQUEST" and jid.destination_address != \
                self.protocol.j1939[name].destination_address:
            return self._ignore("foreign", name)  # a request to another module
        if is_remote:
            return self._reject("remote_frame", name)
        return self._decode_expected(name, data)

    def _decode_unexpected(self, jid: J1939Id, data: bytes, is_remote: bool) -> DecodeResult:
        """A frame that is none of the expected messages: a vehicle's BRAKES, an unknown
        identifier of a known sender (or a known PGN from another sender), or foreign."""
        if self.decode_brakes and jid.pgn == PGN_BRAKES:
            if is_remote:
                return self._ignore("foreign", "BRAKES")
            return self._decode_brakes(jid, data)
        if jid.pgn in self._expected_pgns or jid.source_address in self._senders:
            return self._reject("unknown_id")
        return self._ignore("foreign")

    def _decode_expected(self, name: str, data: bytes) -> DecodeResult:
        """An expected message's checks in order: length, CRC, alive counter, ranges."""
        msg = self.protocol.messages[name]
        if len(data) != msg.length:
            return self._reject("dlc", name)
        if data[0] != frame_crc(self.protocol.data_id(name), data):
            return self._reject("crc", name)
        values = msg.decode(data, decode_choices=False, scaling=True)
        check = self._counters.get(name)
        if check is not None:
            reason = check.check(int(values[_SIGNAL_PREFIX[name] + "Counter"]))
            if reason is not None:
                return self._reject(reason, name)
        for sig, lo, hi in self.protocol.ranges[name]:
            v = values[sig]
            tol = 1e-9 * max(1.0, abs(lo), abs(hi))
            if not (lo - tol <= v <= hi + tol):
                return self._reject("out_of_range", name)
        self.stats.accepted[name] += 1
        return DecodeResult("accepted", name, None, self._value(name, values))

    @staticmethod
    def _value(name: str, v: dict) -> Any:
        if name == "VALVE_PRESSURES":
            return PressureStatus(
                chamber_pressure_pa=v["VP_ChamberPressure"] * KPA,
                supply_pressure_pa=v["VP_SupplyPressure"] * KPA,
                command_sequence=int(v["VP_CommandSequence"]), counter=int(v["VP_Counter"]))
        if name == "VALVE_STATE":
            return ValveStatus(
                mode=int(v["VS_Mode"]), command_timeout=bool(v["VS_CommandTimeout"]),
                supply_duty=v["VS_SupplyDuty"] / PERCENT,
                exhaust_duty=v["VS_ExhaustDuty"] / PERCENT,
                fault_chamber_sensor=bool(v["VS_FaultChamberSensor"]),
                fault_supply_sensor=bool(v["VS_FaultSupplySensor"]),
                fault_supply_solenoid=bool(v["VS_FaultSupplySolenoid"]),
                fault_exhaust_solenoid=bool(v["VS_FaultExhaustSolenoid"]),
                fault_command_rejected=bool(v["VS_FaultCommandRejected"]),
                rejected_commands=int(v["VS_RejectedCommands"]), counter=int(v["VS_Counter"]))
        if name == "VALVE_COMMAND":
            return CommandFrame(
                supply_duty=v["VC_SupplyDuty"] / PERCENT,
                exhaust_duty=v["VC_ExhaustDuty"] / PERCENT, mode=int(v["VC_Mode"]),
                sequence=int(v["VC_Sequence"]), counter=int(v["VC_Counter"]),
                sample_counter=int(v["VC_SampleCounter"]) if v["VC_SampleValid"] else None)
        if name == "EMULATOR_FAULT_REQUEST":
            return FaultRequest(fault=FAULTS[int(v["FR_Fault"])], percent=float(v["FR_Percent"]),
                                duration_s=float(v["FR_Duration"]))
        raise KeyError(name)

    def _decode_brakes(self, jid: J1939Id, data: bytes) -> DecodeResult:
        if len(data) != 8:
            return self._reject("dlc", "BRAKES")

        def kpa(raw: int) -> float | None:
            # J1939 one-byte parameters: 0..250 valid, 0xFE error, 0xFF not available
            return None if raw > 250 else raw * 4.0 * KPA
        value = VehicleBrakes(kpa(data[0]), kpa(data[1]), kpa(data[2]), jid.source_address)
        self.stats.accepted["BRAKES"] += 1
        return DecodeResult("accepted", "BRAKES", None, value)
