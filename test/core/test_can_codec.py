"""The valve's CAN protocol without a bus: CRC-8, alive counter, J1939 identifiers, the DBC,
checked decoding with rejection counters, and a fuzz test of the decoder."""

import random

import pytest

from airbrake_ros.can.protocol import default_dbc_path
from airbrake_ros.core.can import codec as cc
from airbrake_ros.core.can.codec import (
    BRIDGE_RX,
    EMULATOR_RX,
    AliveCounter,
    CounterCheck,
    FaultRequest,
    FrameDecoder,
    ValveProtocol,
    ValveStatus,
    compose_id,
    crc8_sae_j1850,
    parse_id,
)


@pytest.fixture(scope="module")
def proto():
    return ValveProtocol(default_dbc_path())


# ------------------------------------------------------------------------------ CRC-8

def _crc8_bitwise(data, poly=0x1D, init=0xFF, xor_out=0xFF):
    crc = init
    for b in data:
        crc ^= b
        for _ in range(8):
            crc = ((crc << 1) ^ poly) & 0xFF if crc & 0x80 else (crc << 1) & 0xFF
    return crc ^ xor_out


def test_crc8_sae_j1850_check_value():
    """SAE J1850 CRC-8 as in AUTOSAR E2E profile 1: poly 0x1D, init 0xFF, xor-out 0xFF,
    check value 0x4B over the ASCII digits 1-9 (shared notes, can-and-mcap.md)."""
    assert crc8_sae_j1850(b"123456789") == 0x4B == cc.CRC8_CHECK
    assert (cc.CRC8_POLY, cc.CRC8_INIT, cc.CRC8_XOR_OUT) == (0x1D, 0xFF, 0xFF)
    # and not the other profile's CRC8H2F (check 0xDF)
    assert _crc8_bitwise(b"123456789", poly=0x2F) == 0xDF


def test_crc8_table_equals_the_bitwise_definition():
    rng = random.Random(3)
    for n in range(0, 40):
        data = bytes(rng.randrange(256) for _ in range(n))
        assert crc8_sae_j1850(data) == _crc8_bitwise(data)


def test_frame_crc_covers_data_id_and_bytes_1_to_7(proto):
    _id, data = proto.encode_command(0.5, 0.0, 0, 7, 3)
    pgn = cc.PGN_VALVE_COMMAND
    assert data[0] == crc8_sae_j1850(bytes([pgn & 0xFF, pgn >> 8]) + data[1:])
    assert data[0] == cc.frame_crc(pgn, data)


# ----------------------------------------------------------------------- alive counter

def test_alive_counter_wraps_at_16():
    c = AliveCounter(14)
    assert [c.next() for _ in range(5)] == [14, 15, 0, 1, 2]


def test_counter_check_repeat_jump_and_lost_frames():
    chk = CounterCheck(max_delta=3)
    assert chk.check(15) is None            # first frame after reset: taken as is
    assert chk.check(0) is None             # +1 across the wrap
    assert chk.check(0) == "counter_repeated"
    assert chk.check(3) is None             # two frames lost: still accepted
    assert chk.check(7) == "counter_jump"   # +4
    assert chk.check(8) is None             # re-synchronised on the jump
    chk.reset()
    assert chk.check(2) is None
    with pytest.raises(ValueError):
        CounterCheck(max_delta=15)


# -------------------------------------------------------------------- J1939 identifiers

def test_compose_and_parse_j1939_identifiers():
    assert compose_id(6, 0xFF01, 0x10) == 0x18FF0110           # the notes' example
    assert parse_id(0x18FF0110) == cc.J1939Id(6, 0xFF01, 0x10, None)
    # PDU1 (PDU format < 240): the PDU-specific byte is the destination address
    can_id = compose_id(6, 0xEF00, 0xF9, destination_address=0x81)
    assert can_id == 0x18EF81F9
    assert parse_id(can_id) == cc.J1939Id(6, 0xEF00, 0xF9, 0x81)
    assert parse_id(compose_id(6, cc.PGN_BRAKES, 0x0B)).pgn == 65274
    with pytest.raises(ValueError):
        compose_id(6, 0xEF00, 0xF9)                 # PDU1 needs a destination
    with pytest.raises(ValueError):
        compose_id(6, 0xFF40, 0x80, destination_address=1)
    with pytest.raises(ValueError):
        compose_id(8, 0xFF40, 0x80)


def test_dbc_identifiers_are_j1939_with_distinct_sources(proto):
    ids = proto.j1939
    assert ids["VALVE_COMMAND"] == cc.J1939Id(3, 0xFF40, 0x80)
    assert ids["VALVE_PRESSURES"] == cc.J1939Id(3, 0xFF41, 0x81)
    assert ids["VALVE_STATE"] == cc.J1939Id(3, 0xFF42, 0x81)
    assert ids["EMULATOR_FAULT_REQUEST"] == cc.J1939Id(6, 0xEF00, 0xF9, 0x81)
    assert ids["BRAKES"].pgn == 65274
    assert ids["VALVE_COMMAND"].source_address != ids["VALVE_PRESSURES"].source_address
    for name, m in proto.messages.items():
        assert m.is_extended_frame and m.length == 8, name
        assert m.protocol == "j1939", name
        # proprietary PGNs: B (0xFF00-0xFFFF) for the cyclic frames, A for the request
        if name.startswith("VALVE"):
            assert 0xFF00 <= ids[name].pgn <= 0xFFFF


def test_dbc_is_read_and_written_by_cantools(proto, tmp_path):
    import cantools
    out = tmp_path / "written.dbc"
    cantools.database.dump_file(proto.db, str(out))
    again = cantools.database.load_file(str(out))
    for m in proto.db.messages:
        m2 = again.get_message_by_name(m.name)
        assert (m2.frame_id, m2.length, m2.is_extended_frame, m2.cycle_time, m2.protocol) \
            == (m.frame_id, m.length, m.is_extended_frame, m.cycle_time, m.protocol)
        for s in m.signals:
            s2 = m2.get_signal_by_name(s.name)
            assert (s2.start, s2.length, s2.byte_order, s2.scale, s2.offset, s2.minimum,
                    s2.maximum, s2.unit) == (s.start, s.length, s.byte_order, s.scale,
                                             s.offset, s.minimum, s.maximum, s.unit)
    # the written file drives the codec just as well
    p2 = ValveProtocol(out)
    assert p2.encode_pressures(5e5, 6.8e5, 9, 4) == proto.encode_pressures(5e5, 6.8e5, 9, 4)


def test_a_dbc_without_the_crc_in_byte_0_is_refused(proto, tmp_path):
    text = proto.dbc_path.read_text().replace("SG_ VP_CRC : 0|8@1+", "SG_ VP_CRC : 56|8@1+")
    text = text.replace("SG_ VP_CommandSequence : 48|8@1+",
                        "SG_ VP_CommandSequence : 0|8@1+")
    bad = tmp_path / "bad.dbc"
    bad.write_text(text)
    with pytest.raises(ValueError, match="CRC"):
        ValveProtocol(bad)


# ------------------------------------------------------------------- encode and decode

def test_command_round_trip_and_quantization(proto):
    dec = FrameDecoder(proto, EMULATOR_RX)
    can_id, data = proto.encode_command(0.123456, 0.0, cc.MODE_NORMAL, 0x1234, 5)
    assert can_id == 0x0CFF4080 and len(data) == 8
    assert data[1] & 0xC0 == 0xC0 and data[7] & 0xE0 == 0xE0  # unused bits sent as 1s
    r = dec.decode(can_id, data)
    assert r.accepted and r.name == "VALVE_COMMAND"
    assert r.value.supply_duty == pytest.approx(0.123456, abs=0.0025e-2 / 2 + 1e-12)
    assert (r.value.exhaust_duty, r.value.mode, r.value.sequence, r.value.counter,
            r.value.sample_counter) == (0.0, 0, 0x34, 5, None)
    r = dec.decode(*proto.encode_command(0.0, 0.5, cc.MODE_NORMAL, 7, 6, sample_counter=9))
    assert r.value.sample_counter == 9 and r.value.exhaust_duty == 0.5


def test_status_round_trip(proto):
    dec = FrameDecoder(proto, BRIDGE_RX)
    r = dec.decode(*proto.encode_pressures(101325.0 + 4.0e5, 101325.0 + 5.8e5, 77, 0))
    assert r.accepted
    assert r.value.chamber_pressure_pa == pytest.approx(501325.0, abs=25.0)  # 50 Pa/bit
    assert r.value.supply_pressure_pa == pytest.approx(681325.0, abs=25.0)
    assert r.value.command_sequence == 77
    st = ValveStatus(mode=cc.MODE_HOLD, command_timeout=True, supply_duty=0.0,
                     exhaust_duty=0.25, fault_supply_sensor=True, rejected_commands=300)
    r = dec.decode(*proto.encode_state(st, 1))
    assert r.accepted
    v = r.value
    assert (v.mode, v.command_timeout, v.exhaust_duty, v.rejected_commands) == \
        (cc.MODE_HOLD, True, 0.25, 300 % 256)
    assert v.faults == ("supply_sensor",) and v.sensor_fault
    assert dec.stats.accepted == {"VALVE_PRESSURES": 1, "VALVE_STATE": 1}


def test_fault_request_round_trip(proto):
    dec = FrameDecoder(proto, EMULATOR_RX)
    r = dec.decode(*proto.encode_fault_request(FaultRequest("corrupt_crc", 50.0, 1.5)))
    assert r.accepted and r.value == FaultRequest("corrupt_crc", 50.0, 1.5)
    # addressed to another module: not ours
    can_id = compose_id(6, 0xEF00, 0xF9, destination_address=0x55)
    _i, data = proto.encode_fault_request(FaultRequest("silent"))
    assert dec.decode(can_id, data).outcome == "ignored"


def test_every_rejection_is_counted_by_reason(proto):
    dec = FrameDecoder(proto, BRIDGE_RX)
    pid, pdata = proto.encode_pressures(2e5, 6e5, 0, 0)
    assert dec.decode(pid, pdata).accepted
    cases = [
        ("dlc", (pid, pdata[:7])),                                  # too short
        ("dlc", (pid, pdata + b"\x00")),                            # too long (cantools
        ("crc", (pid, bytes([pdata[0] ^ 1]) + pdata[1:])),          #  would accept it)
        ("counter_repeated", proto.encode_pressures(2e5, 6e5, 0, 0)),
        ("counter_jump", proto.encode_pressures(2e5, 6e5, 0, 9)),
        # J1939 error value 0xFE00; counter 10 follows 9
        ("out_of_range", (pid, proto.seal("VALVE_PRESSURES",
                                          pdata[:1] + bytes([10, 0x00, 0xFE]) + pdata[4:]))),
        ("unknown_id", (compose_id(3, 0xFF41, 0x82), pdata)),       # our PGN, wrong sender
        ("unknown_id", (compose_id(3, 0xFF4D, 0x81), pdata)),       # our sender, wrong PGN
    ]
    for reason, (can_id, data) in cases:
        r = dec.decode(can_id, data)
        assert r.rejected and r.reason == reason, (reason, r)
    assert dec.decode(pid, pdata, is_error_frame=True).reason == "error_frame"
    assert dec.decode(pid, b"", is_remote=True).reason == "remote_frame"
    assert dec.stats.rejected == {"dlc": 2, "crc": 1, "counter_repeated": 1,
                                  "counter_jump": 1, "out_of_range": 1, "unknown_id": 2,
                                  "error_frame": 1, "remote_frame": 1}
    assert dec.stats.rejected_count == 10


def test_out_of_range_mode_and_foreign_frames(proto):
    dec = FrameDecoder(proto, BRIDGE_RX)
    sid, sdata = proto.encode_state(ValveStatus(0, False, 0.0, 0.0), 0)
    raw = bytearray(sdata)
    raw[1] |= 0x30                                   # mode 3 is not defined
    assert dec.decode(sid, proto.seal("VALVE_STATE", raw)).reason == "out_of_range"
    # other senders' frames are not errors: ignored and counted
    assert dec.decode(0x123, b"\x01", is_extended=False).outcome == "ignored"
    assert dec.decode(compose_id(6, 0xFEF1, 0x00), bytes(8)).outcome == "ignored"
    assert dec.decode(*proto.encode_command(0, 0, 1, 0, 0)).outcome == "ignored"  # our own
    assert dec.stats.ignored["foreign"] == 3
    assert dec.stats.rejected_count == 1


def test_a_frame_under_another_identifier_fails_its_crc(proto):
    """The data id (PGN) in the CRC: a pressures payload arriving as VALVE_STATE."""
    dec = FrameDecoder(proto, BRIDGE_RX)
    _pid, pdata = proto.encode_pressures(2e5, 6e5, 0, 0)
    assert dec.decode(proto.ids["VALVE_STATE"], pdata).reason == "crc"


def test_every_single_bit_error_is_detected(proto):
    dec = FrameDecoder(proto, BRIDGE_RX)
    pid, pdata = proto.encode_pressures(3.3e5, 6.8e5, 12, 0)
    for bit in range(64):
        flipped = bytearray(pdata)
        flipped[bit // 8] ^= 1 << (bit % 8)
        dec.reset_counters()
        assert dec.decode(pid, bytes(flipped)).reason == "crc", bit


def test_vehicle_brakes_pgn_65274(proto):
    dec = FrameDecoder(proto, BRIDGE_RX)
    r = dec.decode(*proto.encode_brakes(480.0, 800.0, None, source_address=0x0B))
    assert r.accepted and r.name == "BRAKES"
    assert r.value.application_pressure_pa == 480e3
    assert r.value.primary_pressure_pa == 800e3
    assert r.value.secondary_pressure_pa is None     # 0xFF: not available
    assert r.value.source_address == 0x0B
    r = dec.decode(compose_id(6, cc.PGN_BRAKES, 0x21), bytes([0xFE, 250, 0] + [0xFF] * 5))
    assert r.value.application_pressure_pa is None and r.value.primary_pressure_pa == 1e6
    assert dec.decode(compose_id(6, cc.PGN_BRAKES, 0x21), b"\x01\x02").reason == "dlc"
    off = FrameDecoder(proto, BRIDGE_RX, decode_brakes=False)
    assert off.decode(*proto.encode_brakes(480.0)).outcome == "ignored"


def test_encoders_refuse_non_finite_values(proto):
    with pytest.raises(ValueError):
        proto.encode_command(float("nan"), 0.0, 0, 1, 0)
    with pytest.raises(ValueError):
        proto.encode_pressures(float("inf"), 6e5, 0, 0)


# --------------------------------------------------------------------------------- fuzz

def test_fuzz_random_frames_never_raise(proto):
    """Random identifiers (the protocol's among them), lengths, payloads and flags."""
    rng = random.Random(20240613)
    decoders = [FrameDecoder(proto, BRIDGE_RX), FrameDecoder(proto, EMULATOR_RX)]
    known = list(proto.ids.values())
    outcomes = set()
    for i in range(20000):
        kind = rng.random()
        if kind < 0.4:
            can_id = rng.choice(known)
        elif kind < 0.5:
            can_id = compose_id(rng.randrange(8), cc.PGN_BRAKES, rng.randrange(256))
        elif kind < 0.9:
            can_id = rng.randrange(1 << 29)
        else:
            can_id = rng.choice([-1, 1 << 29, 1 << 32, rng.randrange(1 << 11)])
        n = rng.choice([0, 1, 7, 8, 8, 8, 9, 64, rng.randrange(70)])
        data = bytes(rng.randrange(256) for _ in range(n))
        if n == 8 and rng.random() < 0.3 and can_id in known:
            name = next(k for k, v in proto.ids.items() if v == can_id)
            if name != "BRAKES":
                data = proto.seal(name, data)     # valid CRC, random content
        flags = dict(is_extended=rng.random() < 0.9, is_error_frame=rng.random() < 0.02,
                     is_remote=rng.random() < 0.02)
        for dec in decoders:
            r = dec.decode(can_id, data, **flags)
            assert r.outcome in ("accepted", "rejected", "ignored")
            assert r.reason is None or r.reason in cc.REJECT_REASONS + ("foreign",)
            outcomes.add((r.outcome, r.reason))
    # garbage of every shape, including None and non-bytes payloads
    for dec in decoders:
        for data in (None, "text", [1, 2, 3], bytearray(8), memoryview(bytes(8))):
            assert dec.decode(proto.ids["VALVE_PRESSURES"], data).outcome in (
                "accepted", "rejected", "ignored")
        assert dec.decode("0x123", b"").rejected
    assert ("accepted", None) in outcomes and ("rejected", "crc") in outcomes
    assert ("rejected", "out_of_range") in outcomes or ("rejected", "counter_jump") in outcomes
