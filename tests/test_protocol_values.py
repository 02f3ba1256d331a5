"""Exact bytes, field boundaries and error messages of the wire protocol and its signing.

test_protocol.py and test_link_signing.py check round trips, any split of the stream and
bit flips; here the frames, payloads, signature blocks and messages are pinned to
values computed independently (a bitwise CRC, hand-written COBS vectors, hashlib), and
every field is probed on both sides of its wire range.
"""

from __future__ import annotations

import hashlib
import hmac
import logging
import os
import stat
import struct

import pytest

from exanav.robot import protocol as P
from exanav.robot.protocol import (
    MAX_FRAME_BYTES,
    MAX_PAYLOAD,
    SIGNED,
    VERSION,
    Ack,
    ClearEmergencyStop,
    Decoder,
    EmergencyStop,
    Flags,
    Heartbeat,
    LinkStats,
    LinkStatsRequest,
    MessageType,
    Nack,
    NackReason,
    ProtocolError,
    SetPidGains,
    SetWheelSpeeds,
    Stop,
    Telemetry,
    TelemetryRequest,
    cobs_decode,
    cobs_encode,
    crc16,
    decode_frame,
    encode,
)
from exanav.robot.signing import (
    EPOCH_UNIX_S,
    KEY_BYTES,
    MAC_BYTES,
    REPLAY_WINDOW_S,
    SIGNATURE_BYTES,
    TICK_S,
    AuthError,
    KeyFileError,
    Role,
    Signing,
    load_key,
    new_key,
    write_key,
)

KEY = bytes(range(32))
T0 = EPOCH_UNIX_S + 1000.0  # [s] a fixed clock: 100,000,000 ticks


def crc_bitwise(data: bytes) -> int:
    """CRC-16/CCITT-FALSE, one bit at a time (independent of the table)."""
    crc = 0xFFFF
    for byte in data:
        crc ^= byte << 8
        for _ in range(8):
            crc = ((crc << 1) ^ 0x1021) & 0xFFFF if crc & 0x8000 else (crc << 1) & 0xFFFF
    return crc


def unframe(frame: bytes) -> bytes:
    assert frame[0] == 0 and frame[-1] == 0
    return cobs_decode(frame[1:-1])


def raw(version: int, seq: int, mtype: int, payload: bytes = b"", crc_xor: int = 0) -> bytes:
    body = struct.pack("<BHB", version, seq, mtype) + payload
    return body + struct.pack("<H", crc16(body) ^ crc_xor)


def error_of(call, *args) -> ProtocolError:
    with pytest.raises(ProtocolError) as info:
        call(*args)
    return info.value


# ------------------------------------------------------------------------ constants


def test_wire_constants():
    assert (VERSION, SIGNED, MAX_PAYLOAD) == (1, 0x80, 64)
    assert SIGNATURE_BYTES == 1 + 6 + MAC_BYTES == 15
    raw_max = 4 + 64 + 15 + 2
    assert MAX_FRAME_BYTES == raw_max + raw_max // 254 + 1 == 86
    assert (P.SPEED_SCALE, P.VOLT_SCALE, P.AMP_SCALE) == (100, 1000, 1000)


def test_type_codes_reasons_and_flags():
    assert {m.name: m.value for m in MessageType} == {
        "SET_WHEEL_SPEEDS": 1, "STOP": 2, "EMERGENCY_STOP": 3, "CLEAR_EMERGENCY_STOP": 4,
        "SET_PID_GAINS": 5, "HEARTBEAT": 6, "TELEMETRY_REQUEST": 7, "LINK_STATS_REQUEST": 8,
        "ACK": 0x80, "NACK": 0x81, "TELEMETRY": 0x82, "LINK_STATS": 0x83,
    }  # fmt: skip
    assert [r.value for r in NackReason] == list(range(1, 9))
    assert {f.name: f.value for f in Flags.__members__.values()} == {
        "NONE": 0, "WATCHDOG_TRIPPED": 1, "ESTOP_LATCHED": 2, "BATTERY_LOW": 4,
        "MOTOR_FAULT": 8, "BUMPER_BLOCKED": 16, "AUTH_REFUSED": 32,
    }
    classes = {cls.TYPE: cls for cls in P.MESSAGE_CLASSES.values()}
    assert classes == P.MESSAGE_CLASSES and len(classes) == 12


def test_payload_formats():
    sizes = {cls.__name__: cls.FORMAT.size for cls in P.MESSAGE_CLASSES.values()}
    assert sizes == {
        "SetWheelSpeeds": 4, "Stop": 0, "EmergencyStop": 0, "ClearEmergencyStop": 0,
        "SetPidGains": 12, "Heartbeat": 0, "TelemetryRequest": 0, "LinkStatsRequest": 0,
        "Ack": 1, "Nack": 2, "Telemetry": 44, "LinkStats": 21,
    }  # fmt: skip


# ------------------------------------------------------------------------ CRC, COBS


@pytest.mark.parametrize("data", [b"", b"\x00", b"A", b"123456789", bytes(range(256))])
def test_crc16_matches_a_bitwise_reference(data):
    assert crc16(data) == crc_bitwise(data)


def test_crc16_catalogue_values_and_chaining():
    assert crc16(b"123456789") == 0x29B1
    assert crc16(b"") == 0xFFFF
    assert crc16(b"6789", crc16(b"12345")) == 0x29B1


@pytest.mark.parametrize(("data", "encoded"), [
    (b"", b"\x01"),
    (b"\x00", b"\x01\x01"),
    (b"\x00\x00", b"\x01\x01\x01"),
    (b"\x00\x11\x00", b"\x01\x02\x11\x01"),
    (b"\x11\x22\x00\x33", b"\x03\x11\x22\x02\x33"),
    (b"\x11\x22\x33\x44", b"\x05\x11\x22\x33\x44"),
    (b"\x11\x00\x00\x00", b"\x02\x11\x01\x01\x01"),
    (bytes(range(1, 254)), b"\xfe" + bytes(range(1, 254))),
    (bytes(range(1, 255)), b"\xff" + bytes(range(1, 255)) + b"\x01"),
    (bytes(range(0, 255)), b"\x01\xff" + bytes(range(1, 255)) + b"\x01"),
    (bytes(range(1, 256)), b"\xff" + bytes(range(1, 255)) + b"\x02\xff"),
])
def test_cobs_vectors(data, encoded):
    assert cobs_encode(data) == encoded
    assert cobs_decode(encoded) == data


def test_cobs_errors():
    e = error_of(cobs_decode, b"\x05\x01\x02")
    assert (e.kind, e.detail, e.frame) == ("cobs", "code 5 at 0 overruns 3 bytes", b"\x05\x01\x02")
    # a zero as the next code, and a zero inside a block
    e = error_of(cobs_decode, b"\x02\x01\x00")
    assert (e.kind, e.detail, e.frame) == ("cobs", "zero byte inside a COBS block",
                                           b"\x02\x01\x00")
    e = error_of(cobs_decode, bytearray(b"\x03\x00\x01"))
    assert (e.kind, e.detail, e.frame) == ("cobs", "zero byte inside a COBS block",
                                           b"\x03\x00\x01")
    assert type(e.frame) is bytes
    assert str(e) == "cobs: zero byte inside a COBS block"
    # a code that ends exactly at the end is fine
    assert cobs_decode(b"\x03\x01\x02") == b"\x01\x02"


# ------------------------------------------------------------------------ exact frames


def test_heartbeat_frame_bytes():
    body = bytes([0x01, 0x02, 0x01, 0x06])  # version 1, seq 0x0102 LE, type 6
    expected = body + struct.pack("<H", crc_bitwise(body))
    assert encode(Heartbeat(seq=0x0102)) == b"\x00" + cobs_encode(expected) + b"\x00"


def test_set_wheel_speeds_payload_is_hundredths():
    frame = unframe(encode(SetWheelSpeeds(10.0, -5.5, seq=1)))
    assert frame[:4] == bytes([1, 1, 0, 1])
    assert struct.unpack("<hh", frame[4:8]) == (1000, -550)
    assert len(frame) == 10


def test_every_request_without_payload():
    for cls, code in ((Stop, 2), (EmergencyStop, 3), (ClearEmergencyStop, 4), (Heartbeat, 6),
                      (TelemetryRequest, 7), (LinkStatsRequest, 8)):
        frame = unframe(encode(cls(seq=9)))
        assert frame[:4] == bytes([1, 9, 0, code]) and len(frame) == 6
        assert decode_frame(frame) == cls(seq=9)


def test_pid_gains_payload():
    frame = unframe(encode(SetPidGains(0.5, 0.25, 0.0, seq=2)))
    assert struct.unpack("<fff", frame[4:16]) == (0.5, 0.25, 0.0)
    assert decode_frame(frame) == SetPidGains(0.5, 0.25, 0.0, seq=2)


def test_ack_and_nack_payloads():
    assert unframe(encode(Ack(0x05, seq=3)))[4:5] == b"\x05"
    frame = unframe(encode(Nack(0x01, NackReason.OUT_OF_RANGE, seq=3)))
    assert frame[4:6] == b"\x01\x03"
    assert decode_frame(frame) == Nack(1, NackReason.OUT_OF_RANGE, seq=3)
    assert Nack().reason is NackReason.BAD_PAYLOAD and Ack().ref_type == 0


TELEMETRY = Telemetry(
    time_ms=4_000_000_000, left_count=-2_000_000_000, right_count=2_000_000_000,
    left_speed=-327.68, right_speed=327.67, ir_mm=(40, 41, 42, 43, 44, 45, 46, 65535),
    sonar_mm=4000, bumper_left=True, bumper_right=False, line_left=False, line_right=True,
    battery_motor_v=65.535, battery_logic_v=0.0, current_left_a=-32.768,
    current_right_a=32.767, flags=Flags.WATCHDOG_TRIPPED | Flags.AUTH_REFUSED, seq=7,
)  # fmt: skip


def test_telemetry_payload_layout():
    frame = unframe(encode(TELEMETRY))
    values = struct.unpack("<Iiihh8HHBHHhhB", frame[4:-2])
    assert values == (4_000_000_000, -2_000_000_000, 2_000_000_000, -32768, 32767,
                      40, 41, 42, 43, 44, 45, 46, 65535, 4000, 0b1001, 65535, 0, -32768,
                      32767, 0x21)  # fmt: skip
    assert decode_frame(frame) == TELEMETRY


@pytest.mark.parametrize(("field", "bit"), [
    ("bumper_left", 1), ("bumper_right", 2), ("line_left", 4), ("line_right", 8),
])
def test_telemetry_bits(field, bit):
    frame = unframe(encode(Telemetry(**{field: True})))
    assert frame[4 + 34] == bit  # after I i i h h 8H H: 34 bytes
    m = decode_frame(frame)
    assert {f: getattr(m, f) for f in ("bumper_left", "bumper_right", "line_left",
                                        "line_right")} == {
        f: f == field for f in ("bumper_left", "bumper_right", "line_left", "line_right")
    }
    assert m.bumper is (field.startswith("bumper"))


def test_telemetry_decodes_scaled_values():
    payload = struct.pack("<Iiihh8HHBHHhhB", 5, -6, 7, 150, -250, *range(8), 9, 0, 12345,
                          5000, -1500, 2500, 0x08)
    m = decode_frame(raw(1, 4, 0x82, payload))
    assert (m.time_ms, m.left_count, m.right_count) == (5, -6, 7)
    assert (m.left_speed, m.right_speed) == (1.5, -2.5)
    assert m.ir_mm == tuple(range(8)) and m.sonar_mm == 9
    assert (m.battery_motor_v, m.battery_logic_v) == (12.345, 5.0)
    assert (m.current_left_a, m.current_right_a) == (-1.5, 2.5)
    assert m.flags == Flags.MOTOR_FAULT and m.seq == 4
    assert not (m.bumper_left or m.bumper_right or m.line_left or m.line_right)


def test_link_stats_payload():
    stats = LinkStats(signing=True, accepted=1, unsigned=2, bad_signature=3, replayed=4,
                      corrupt=2**32 - 1, seq=5)
    frame = unframe(encode(stats))
    assert struct.unpack("<BIIIII", frame[4:-2]) == (1, 1, 2, 3, 4, 2**32 - 1)
    assert decode_frame(frame) == stats
    assert stats.refused == 2 + 3 + 4
    assert unframe(encode(LinkStats()))[4] == 0


# ------------------------------------------------------------------- field boundaries


@pytest.mark.parametrize(("speed", "ok"), [
    (327.67, True), (-327.68, True), (327.674, True), (327.675, False), (327.68, False),
    (-327.686, False), (-327.69, False), (0, True),
])
def test_wheel_speed_range(speed, ok):
    if ok:
        (m,) = Decoder().feed(encode(SetWheelSpeeds(speed, 0)))
        assert m.left == round(speed * 100) / 100
    else:
        with pytest.raises(ValueError) as info:
            encode(SetWheelSpeeds(speed, 0))
        assert str(info.value) == f"left={speed!r} must be in [-327.68, 327.67]"


@pytest.mark.parametrize("value", [float("nan"), float("inf"), "1", None])
def test_wheel_speed_must_be_a_finite_number(value):
    with pytest.raises(ValueError) as info:
        encode(SetWheelSpeeds(0, value))
    assert str(info.value) == f"right={value!r} must be a finite number"


@pytest.mark.parametrize(("speed", "ok"), [(327.67, True), (-327.68, True), (327.68, False),
                                           (-327.69, False)])
def test_right_wheel_speed_range(speed, ok):
    if ok:
        (m,) = Decoder().feed(encode(SetWheelSpeeds(0, speed)))
        assert (m.left, m.right) == (0.0, speed)
    else:
        with pytest.raises(ValueError) as info:
            encode(SetWheelSpeeds(0, speed))
        assert str(info.value) == f"right={speed!r} must be in [-327.68, 327.67]"


@pytest.mark.parametrize(("kwargs", "text"), [
    ({"time_ms": -1}, "time_ms=-1 must be an integer in [0, 4294967295]"),
    ({"time_ms": 2**32}, "time_ms=4294967296 must be an integer in [0, 4294967295]"),
    ({"time_ms": 1.0}, "time_ms=1.0 must be an integer in [0, 4294967295]"),
    ({"left_count": 2**31}, "left_count=2147483648 must be an integer in "
                            "[-2147483648, 2147483647]"),
    ({"right_count": -(2**31) - 1}, "right_count=-2147483649 must be an integer in "
                                    "[-2147483648, 2147483647]"),
    ({"left_count": 1.5}, "left_count=1.5 must be an integer in [-2147483648, 2147483647]"),
    ({"ir_mm": (0,) * 7 + (65536,)}, "ir_mm[7]=65536 must be an integer in [0, 65535]"),
    ({"sonar_mm": -1}, "sonar_mm=-1 must be an integer in [0, 65535]"),
    ({"battery_motor_v": 65.536}, "battery_motor_v=65.536 must be in [0, 65.535]"),
    ({"battery_logic_v": -0.001}, "battery_logic_v=-0.001 must be in [0, 65.535]"),
    ({"battery_logic_v": float("nan")}, "battery_logic_v=nan must be a finite number"),
    ({"battery_logic_v": "5"}, "battery_logic_v='5' must be a finite number"),
    ({"current_left_a": 32.768}, "current_left_a=32.768 must be in [-32.768, 32.767]"),
    ({"current_right_a": -32.769}, "current_right_a=-32.769 must be in [-32.768, 32.767]"),
    ({"left_speed": 400}, "left_speed=400 must be in [-327.68, 327.67]"),
    ({"right_speed": -400}, "right_speed=-400 must be in [-327.68, 327.67]"),
    ({"ir_mm": (1, 2, 3)}, "Telemetry.ir_mm has 3 values; the ring has 8"),
    ({"flags": 256}, "flags=256 must be an integer in [0, 255]"),
])
def test_telemetry_field_ranges(kwargs, text):
    with pytest.raises(ValueError) as info:
        encode(Telemetry(**kwargs))
    assert str(info.value) == text


def test_telemetry_fields_at_their_bounds():
    t = Telemetry(time_ms=2**32 - 1, left_count=-(2**31), right_count=2**31 - 1,
                  battery_motor_v=0.0, battery_logic_v=65.535, flags=Flags(0x3F))
    assert decode_frame(unframe(encode(t))) == t


@pytest.mark.parametrize(("message", "text"), [
    (Stop(seq=65536), "seq=65536 must be an integer in [0, 65535]"),
    (Stop(seq=-1), "seq=-1 must be an integer in [0, 65535]"),
    (Ack(256), "ref_type=256 must be an integer in [0, 255]"),
    (Ack(-1), "ref_type=-1 must be an integer in [0, 255]"),
    (Nack(300, NackReason.BAD_PAYLOAD), "ref_type=300 must be an integer in [0, 255]"),
    (LinkStats(accepted=2**32), "accepted=4294967296 must be an integer in [0, 4294967295]"),
    (LinkStats(corrupt=-1), "corrupt=-1 must be an integer in [0, 4294967295]"),
    (SetPidGains(-1.0, 0, 0), "SetPidGains.kp=-1.0 must be a finite gain >= 0"),
    (SetPidGains(0, float("nan"), 0), "SetPidGains.ki=nan must be a finite gain >= 0"),
    (SetPidGains(0, 0, "1"), "SetPidGains.kd='1' must be a finite gain >= 0"),
])
def test_encode_refuses_out_of_range_fields(message, text):
    with pytest.raises(ValueError) as info:
        encode(message)
    assert str(info.value) == text


def test_fields_at_their_bounds_are_sent():
    for message in (Stop(seq=65535), Stop(seq=0), Ack(255), SetPidGains(0, 0, 0),
                    LinkStats(accepted=2**32 - 1)):
        assert decode_frame(unframe(encode(message))) == message
    with pytest.raises(ValueError, match=r"^Nack reason|is not a valid NackReason"):
        encode(Nack(1, 99))


def test_encode_takes_only_protocol_messages():
    with pytest.raises(TypeError) as info:
        encode("stop")
    assert str(info.value) == "encode() takes a protocol message, not str"
    with pytest.raises(TypeError, match=r"^encode\(\) takes a protocol message, not Message$"):
        encode(P.Message())


# ------------------------------------------------------------------------ decode_frame


def test_shortest_frames():
    assert decode_frame(raw(1, 3, 0x02)) == Stop(seq=3)  # 6 bytes: header + CRC
    e = error_of(decode_frame, raw(1, 3, 0x02)[1:])
    assert (e.kind, e.detail, e.seq) == ("length", "5 bytes is shorter than a header + CRC",
                                         None)
    assert e.frame == raw(1, 3, 0x02)[1:]


def test_crc_error_text():
    frame = raw(1, 3, 0x02, crc_xor=0x0001)
    good = crc16(frame[:-2])
    e = error_of(decode_frame, frame)
    assert (e.kind, e.detail) == ("crc", f"CRC {good ^ 1:#06x} != computed {good:#06x}")
    assert e.seq is None and e.frame == frame


@pytest.mark.parametrize(("version", "shown"), [(0, 0), (2, 2), (0x7F, 0x7F), (0x82, 2)])
def test_version_errors(version, shown):
    frame = raw(version, 7, 0x02)
    e = error_of(decode_frame, frame)
    assert (e.kind, e.detail, e.seq) == ("version", f"version {shown} != supported 1", 7)
    assert e.frame == frame


def test_type_and_length_errors():
    e = error_of(decode_frame, raw(1, 8, 0x42))
    assert (e.kind, e.detail, e.seq) == ("type", "unknown message type 0x42", 8)
    assert e.frame == raw(1, 8, 0x42)
    e = error_of(decode_frame, raw(1, 8, 0x80))
    assert (e.kind, e.detail, e.seq) == ("length", "Ack payload is 0 bytes, expected 1", 8)
    assert e.frame == raw(1, 8, 0x80)
    e = error_of(decode_frame, raw(1, 8, 0x02, b"\x00"))
    assert e.detail == "Stop payload is 1 bytes, expected 0"


def test_payload_errors_carry_seq_and_frame():
    frame = raw(1, 9, 0x81, b"\x01\x63")
    e = error_of(decode_frame, frame)
    assert (e.kind, e.detail, e.seq, e.frame) == ("payload", "unknown nack reason 99", 9,
                                                  frame)
    frame = raw(1, 9, 0x83, struct.pack("<BIIIII", 2, 0, 0, 0, 0, 0))
    e = error_of(decode_frame, frame)
    assert (e.kind, e.detail, e.seq) == ("payload", "LinkStats.signing byte 2 is not 0 or 1",
                                         9)
    frame = raw(1, 9, 0x05, struct.pack("<fff", 0.5, -1.0, 0.0))
    e = error_of(decode_frame, frame)
    assert (e.kind, e.detail, e.seq) == ("payload", "PID gains (0.5, -1.0, 0.0) must be "
                                         "finite and >= 0", 9)
    assert e.frame == frame
    inf = struct.pack("<fff", float("inf"), 0.0, 0.0)
    assert error_of(decode_frame, raw(1, 9, 0x05, inf)).kind == "payload"
    assert decode_frame(raw(1, 9, 0x83, struct.pack("<BIIIII", 1, 0, 0, 0, 0, 0))).signing


def test_protocol_error_fields():
    e = ProtocolError("crc", "bad", b"ab", 5)
    assert (e.kind, e.detail, e.frame, e.seq, str(e)) == ("crc", "bad", b"ab", 5, "crc: bad")
    assert (ProtocolError("x", "y").frame, ProtocolError("x", "y").seq) == (b"", None)


# ---------------------------------------------------------------- decode with signing


def pair(clock=lambda: T0):
    return (Signing(KEY, Role.CONTROLLER, clock=clock), Signing(KEY, Role.BOARD, clock=clock))


def test_signed_frame_layout_and_block():
    host, board = pair()
    frame = unframe(encode(Stop(seq=4), signing=host))
    assert frame[0] == VERSION | SIGNED
    assert len(frame) == 4 + SIGNATURE_BYTES + 2
    block = frame[4:4 + SIGNATURE_BYTES]
    assert block[0] == Role.CONTROLLER
    assert int.from_bytes(block[1:7], "little") == 100_000_000
    mac = hmac.new(KEY, frame[:4] + block[:7], hashlib.sha256).digest()[:8]
    assert block[7:] == mac
    assert decode_frame(frame, board) == Stop(seq=4)
    assert board.newest_accepted == 100_000_000


def test_signing_errors_from_decode_frame():
    host, board = pair()
    e = error_of(decode_frame, raw(1, 3, 0x02), board)
    assert (e.kind, e.detail, e.seq) == ("unsigned", "an unsigned frame where signatures "
                                         "are required", 3)
    signed = unframe(encode(Stop(seq=3), signing=host))
    e = error_of(decode_frame, signed)
    assert (e.kind, e.detail, e.seq) == ("nokey", "a signed frame, but this end has no key", 3)
    short = raw(1 | SIGNED, 3, 0x02, bytes(SIGNATURE_BYTES - 1))
    e = error_of(decode_frame, short, board)
    assert (e.kind, e.detail) == ("signature", f"signed frame of {len(short)} bytes has no "
                                  "room for its signature block")
    assert decode_frame(signed, board) == Stop(seq=3)
    e = error_of(decode_frame, signed, board)
    assert (e.kind, e.seq, e.frame) == ("replay", 3, signed)
    assert e.detail == "timestamp 100000000 is not after 100000000"


def test_signing_errors_carry_the_frame_and_its_seq():
    host, board = pair()
    unsigned = raw(1, 3, 0x02)
    e = error_of(decode_frame, unsigned, board)
    assert (e.kind, e.frame, e.seq) == ("unsigned", unsigned, 3)
    signed = unframe(encode(Stop(seq=4), signing=host))
    e = error_of(decode_frame, signed)
    assert (e.kind, e.frame, e.seq) == ("nokey", signed, 4)
    short = raw(1 | SIGNED, 5, 0x02, bytes(SIGNATURE_BYTES - 1))
    e = error_of(decode_frame, short, board)
    assert (e.kind, e.frame, e.seq) == ("signature", short, 5)


def test_signed_block_is_cut_before_the_payload_is_read():
    host, board = pair()
    frame = unframe(encode(Ack(7, seq=1), signing=board))
    assert decode_frame(frame, host) == Ack(7, seq=1)


# ------------------------------------------------------------------------ the Decoder


def test_decoder_counts_and_bounded_errors():
    seen = []
    d = Decoder(max_errors=2, on_error=seen.append)
    bad = b"\x00\x05\x01\x00"  # COBS overrun
    out = d.feed(bad + encode(Stop(seq=1)) + bad + encode(Heartbeat(seq=2)) + bad)
    assert out == [Stop(seq=1), Heartbeat(seq=2)]
    assert d.frames_ok == 2
    assert d.error_counts == {"cobs": 3}
    assert len(d.errors) == 2 and len(seen) == 3
    assert d.errors[-1] is seen[-1]
    assert d.pop_errors() == seen[1:]
    assert list(d.errors) == [] and d.pop_errors() == []
    assert Decoder(max_errors=1).errors.maxlen == 1
    assert Decoder().errors.maxlen == 64
    assert Decoder().on_error is None and Decoder().signing is None


@pytest.mark.parametrize("bad", [0, -1])
def test_decoder_needs_room_for_one_error(bad):
    with pytest.raises(ValueError) as info:
        Decoder(max_errors=bad)
    assert str(info.value) == f"max_errors={bad} must be >= 1"


def test_decoder_error_frames_and_callback_failures(caplog):
    def boom(error):
        raise RuntimeError("observer bug")

    d = Decoder(on_error=boom)
    with caplog.at_level(logging.ERROR, logger="exanav.robot.protocol"):
        assert d.feed(b"\x00\x05\x01\x00" + encode(Stop())) == [Stop()]
    assert [r.getMessage() for r in caplog.records] == ["Decoder on_error callback failed"]
    (e,) = d.errors
    assert e.frame == b"\x05\x01"
    # a frame whose error already names the un-stuffed bytes keeps them
    frame = encode(Stop(seq=1))
    damaged = frame[:-2] + bytes([frame[-2] ^ 0x01]) + b"\x00"
    d.feed(damaged)
    assert d.errors[-1].kind == "crc" and d.errors[-1].frame == cobs_decode(damaged[1:-1])


def test_decoder_takes_bytes_like_only():
    d = Decoder()
    frame = encode(Stop(seq=6))
    assert d.feed(bytearray(frame)) == [Stop(seq=6)]
    assert d.feed(memoryview(frame)) == [Stop(seq=6)]
    with pytest.raises(TypeError) as info:
        d.feed("text")
    assert str(info.value) == "feed() takes bytes, not str"


def test_partial_frames_and_reset():
    d = Decoder()
    frame = encode(Heartbeat(seq=3))
    assert d.feed(frame[:4]) == []
    assert d.feed(frame[4:]) == [Heartbeat(seq=3)]
    assert d.feed(frame[:-1]) == []
    d.reset()
    assert d.feed(b"\x00") == [] and d.errors == type(d.errors)(maxlen=64)
    assert d.feed(b"\x00\x00\x00") == []  # empty frames are not errors
    assert d.error_counts == {}


def test_reset_drops_the_partial_frame_and_starts_afresh():
    d = Decoder()
    frame = encode(Heartbeat(seq=3))
    assert d.feed(frame[:-3]) == []
    d.reset()
    # the bytes after a reset begin a new frame: neither joined to the dropped part
    # nor discarded up to the next delimiter
    assert d.feed(frame[1:]) == [Heartbeat(seq=3)]
    assert d.error_counts == {}
    d.feed(b"\x01" * (MAX_FRAME_BYTES + 1))
    assert d.error_counts == {"overflow": 1}
    d.reset()
    assert d.feed(frame[1:]) == [Heartbeat(seq=3)]


def test_an_empty_unstuffed_frame_reports_its_stuffed_bytes():
    d = Decoder()
    assert d.feed(b"\x00\x01\x00") == []
    (e,) = d.errors
    assert (e.kind, e.detail, e.frame) == ("length", "0 bytes is shorter than a header + CRC",
                                           b"\x01")


class _BrokenVerifier:
    """A signing object whose check fails with a bug rather than an AuthError."""

    def verify(self, data: bytes, block: bytes) -> None:
        raise RuntimeError("verifier bug")


def test_an_unexpected_exception_is_reported_as_internal():
    host, _ = pair()
    seen = []
    d = Decoder(on_error=seen.append, signing=_BrokenVerifier())
    frames = [encode(Stop(seq=2), signing=host), encode(Stop(seq=3), signing=host)]
    assert d.feed(b"".join(frames)) == []
    assert [(e.kind, e.detail, e.frame) for e in seen] == [
        ("internal", "RuntimeError('verifier bug')", frame[1:-1]) for frame in frames
    ]
    assert d.error_counts == {"internal": 2} and list(d.errors) == seen
    assert str(seen[0]) == "internal: RuntimeError('verifier bug')"


def test_dropped_frames_are_logged_at_debug_level(caplog):
    with caplog.at_level(logging.DEBUG, logger="exanav.robot.protocol"):
        Decoder().feed(b"\x00\x05\x01\x00")
    assert [(r.name, r.levelno, r.getMessage()) for r in caplog.records] == [
        ("exanav.robot.protocol", logging.DEBUG,
         "dropped frame: cobs: code 5 at 0 overruns 2 bytes")
    ]


def test_overflow_boundary():
    d = Decoder()
    # exactly MAX_FRAME_BYTES without a delimiter is still one (bad) frame
    assert d.feed(b"\x01" * MAX_FRAME_BYTES) == []
    assert d.error_counts == {}
    d.feed(b"\x00")
    assert "overflow" not in d.error_counts and sum(d.error_counts.values()) == 1
    d = Decoder()
    d.feed(b"\x02" * 10)
    d.feed(b"\x03" * (MAX_FRAME_BYTES - 9))
    (e,) = d.errors
    assert (e.kind, e.detail) == ("overflow", f"no delimiter within {MAX_FRAME_BYTES} bytes")
    assert e.frame == b"\x02" * 10 + b"\x03" * 32
    d.feed(b"\x04" * 500)  # still discarding: reported once
    assert d.error_counts == {"overflow": 1}
    assert d.feed(b"\x00" + encode(Stop(seq=2))) == [Stop(seq=2)]
    assert d.error_counts == {"overflow": 1}
    # the report keeps the first 32 bytes of the buffer and of the chunk that overflowed
    d = Decoder()
    d.feed(bytes(range(1, 41)))
    d.feed(b"\x07" * MAX_FRAME_BYTES)
    (e,) = d.errors
    assert e.frame == bytes(range(1, 33)) + b"\x07" * 32


def test_decoder_with_signing_accepts_only_the_peer():
    host, board = pair()
    d = Decoder(signing=board)
    assert d.signing is board
    assert d.feed(encode(Stop(seq=1), signing=host)) == [Stop(seq=1)]
    assert d.feed(encode(Stop(seq=2))) == []
    assert d.feed(encode(Stop(seq=3), signing=board)) == []  # reflected back
    assert d.error_counts == {"unsigned": 1, "signature": 1}


def test_message_fields():
    assert P.message_fields(Nack(3, NackReason.ESTOP_LATCHED, seq=2)) == {
        "type": "Nack", "seq": 2, "ref_type": 3, "reason": "ESTOP_LATCHED"}
    fields = P.message_fields(Telemetry(flags=Flags.BATTERY_LOW, ir_mm=(1,) * 8))
    assert fields["type"] == "Telemetry" and fields["flags"] == 4
    assert fields["ir_mm"] == [1] * 8 and isinstance(fields["ir_mm"], list)
    assert fields["battery_motor_v"] == 0.0


# --------------------------------------------------------------------------- signing


def test_signing_constants():
    assert (KEY_BYTES, MAC_BYTES, TICK_S) == (32, 8, 1e-5)
    assert EPOCH_UNIX_S == 1_420_070_400  # 2015-01-01T00:00:00Z
    assert REPLAY_WINDOW_S == 60.0


def test_roles_and_auth_error():
    assert (Role.CONTROLLER, Role.BOARD) == (0, 1)
    assert Role.CONTROLLER.peer is Role.BOARD and Role.BOARD.peer is Role.CONTROLLER
    e = AuthError("replay", "old")
    assert (e.kind, e.detail, str(e)) == ("replay", "old", "replay: old")


@pytest.mark.parametrize(("key", "shown"), [(bytes(31), "31"), (bytes(33), "33"),
                                            ("k" * 32, "str"), (None, "NoneType")])
def test_keys_must_be_32_bytes(key, shown):
    with pytest.raises(ValueError) as info:
        Signing(key, Role.BOARD)
    assert str(info.value) == (
        f"key of {shown} bytes: a link key is exactly 32 bytes (load one with "
        "exanav.robot.signing.load_key; create it with `exanav keygen FILE`)"
    )


def test_signing_options():
    s = Signing(bytearray(KEY), 1, window_s=1.5)
    assert s.role is Role.BOARD and s.window_ticks == 150_000
    assert s.newest_accepted is None
    assert Signing(KEY, Role.BOARD).window_ticks == 6_000_000
    with pytest.raises(ValueError) as info:
        Signing(KEY, Role.BOARD, clock=5)
    assert str(info.value) == "clock=5 must be a callable returning Unix seconds"
    for bad in (0, -1.0, float("nan")):
        with pytest.raises(ValueError) as info:
            Signing(KEY, Role.BOARD, window_s=bad)
        assert str(info.value) == f"window_s={bad!r} must be > 0 seconds"
    assert Signing(KEY, Role.BOARD, window_s=1e-5).window_ticks == 1


@pytest.mark.parametrize(("clock", "ticks"), [
    (EPOCH_UNIX_S, 0), (EPOCH_UNIX_S + 1.5, 150_000), (EPOCH_UNIX_S + 0.0000199, 1),
    (EPOCH_UNIX_S - 5.0, 0), (EPOCH_UNIX_S + 2.0**48, 2**48 - 1),
    (1_700_000_000.00001, (1_700_000_000 - EPOCH_UNIX_S) * 100_000 + 1),
])
def test_now_ticks(clock, ticks):
    assert Signing(KEY, Role.BOARD, clock=lambda: clock).now_ticks() == ticks


def test_default_clock_is_unix_time():
    import time

    s = Signing(KEY, Role.BOARD)
    before = (time.time() - EPOCH_UNIX_S) * 100_000
    assert before - 1 <= s.now_ticks() <= before + 100_000


def test_mac_is_truncated_hmac_sha256():
    s = Signing(KEY, Role.BOARD)
    assert s.mac(b"abc") == hmac.new(KEY, b"abc", hashlib.sha256).digest()[:8]


def test_sign_takes_strictly_increasing_timestamps():
    host, _ = pair()
    stamps = []
    for _ in range(3):
        block = host.sign(b"body")
        assert len(block) == SIGNATURE_BYTES and block[0] == 0
        stamps.append(int.from_bytes(block[1:7], "little"))
        assert block[7:] == host.mac(b"body" + block[:7])
    assert stamps == [100_000_000, 100_000_001, 100_000_002]


def test_sign_follows_a_peer_ahead_of_the_own_clock():
    host = Signing(KEY, Role.CONTROLLER, clock=lambda: T0 + 10.0)
    board = Signing(KEY, Role.BOARD, clock=lambda: 0.0)  # no real-time clock
    body = b"\x81\x01\x00\x02"
    assert board.verify(body, host.sign(body)) == 101_000_000
    block = board.sign(b"reply")
    assert block[0] == 1 and int.from_bytes(block[1:7], "little") == 101_000_001


def test_timestamps_run_out_at_48_bits():
    s = Signing(KEY, Role.BOARD, clock=lambda: EPOCH_UNIX_S + 2.0**48)
    block = s.sign(b"x")
    assert int.from_bytes(block[1:7], "little") == 2**48 - 1
    with pytest.raises(OverflowError, match=r"^signing timestamps are exhausted \(48-bit "
                       r"counter\)$"):
        s.sign(b"x")


def test_verify_block_length():
    _, board = pair()
    for n in (SIGNATURE_BYTES - 1, SIGNATURE_BYTES + 1):
        with pytest.raises(ValueError) as info:
            board.verify(b"x", bytes(n))
        assert str(info.value) == f"a signature block is 15 bytes, not {n}"


def test_verify_refusals_remember_nothing():
    host, board = pair()
    block = host.sign(b"body")
    with pytest.raises(AuthError) as info:
        board.verify(b"bodx", block)
    assert (info.value.kind, info.value.detail) == (
        "signature", "the MAC does not verify under this link's key")
    with pytest.raises(AuthError) as info:
        Signing(KEY, Role.CONTROLLER, clock=lambda: T0).verify(b"body", block)
    assert (info.value.kind, info.value.detail) == (
        "signature", "link id 0 is not the peer's (1)")
    other = Signing(bytes(32), Role.CONTROLLER, clock=lambda: T0)
    with pytest.raises(AuthError, match="MAC"):
        board.verify(b"body", other.sign(b"body"))
    assert board.newest_accepted is None
    assert board.verify(b"body", block) == 100_000_000


def test_replay_window_bounds():
    now = [T0]
    host = Signing(KEY, Role.CONTROLLER, clock=lambda: now[0])
    board = Signing(KEY, Role.BOARD, clock=lambda: now[0], window_s=2.0)
    at_edge = host.sign(b"a")  # 100,000,000
    too_old = host.sign(b"b")  # 100,000,001
    now[0] = T0 + 2.0  # oldest accepted: 100,000,000
    assert board.verify(b"a", at_edge) == 100_000_000
    now[0] = T0 + 2.5  # oldest: 100,050,000
    with pytest.raises(AuthError) as info:
        board.verify(b"b", too_old)
    assert (info.value.kind, info.value.detail) == (
        "replay", "timestamp 100000001 is 2.5 s old")
    assert board.newest_accepted == 100_000_000
    fresh = host.sign(b"c")
    assert board.verify(b"c", fresh) == 100_250_000


# ------------------------------------------------------------------------- key files


def test_new_keys_are_random_32_bytes():
    a, b = new_key(), new_key()
    assert len(a) == len(b) == 32 and a != b


def test_write_and_load_a_key(tmp_path):
    path = write_key(tmp_path / "k", KEY)
    assert path == tmp_path / "k"
    assert path.read_text(encoding="ascii") == KEY.hex() + "\n"
    assert stat.S_IMODE(os.stat(path).st_mode) == 0o600
    assert load_key(path) == KEY
    with pytest.raises(FileExistsError) as info:
        write_key(path, bytes(32))
    assert str(info.value) == (
        f"{path} already exists: it may be the key a robot uses; choose another name or "
        "delete it first"
    )
    assert load_key(path) == KEY
    write_key(path, bytes(32), overwrite=True)
    assert path.read_text(encoding="ascii") == "00" * 32 + "\n"
    with pytest.raises(ValueError, match="key of 3 bytes"):
        write_key(tmp_path / "short", b"abc")
    assert not (tmp_path / "short").exists()


FIX = "create a key with `exanav keygen FILE` and pass the same file to both ends"


def test_key_file_errors(tmp_path):
    missing = tmp_path / "none"
    with pytest.raises(KeyFileError) as info:
        load_key(missing)
    assert str(info.value) == (
        f"key file {str(missing)!r} cannot be read (No such file or directory): {FIX}"
    )
    cases = [
        ("a" * 1025, f"is longer than 1024 bytes: {FIX}"),
        ("zz" * 32, f"is not 64 hex digits: {FIX}"),
        ("\xe9" * 64, f"is not 64 hex digits: {FIX}"),
        ("ab" * 31, f"holds 31 bytes, a link key is 32 (64 hex digits): {FIX}"),
        ("ab" * 33, f"holds 33 bytes, a link key is 32 (64 hex digits): {FIX}"),
    ]
    for content, tail in cases:
        path = tmp_path / "bad"
        path.write_bytes(content.encode("latin-1"))
        with pytest.raises(KeyFileError) as info:
            load_key(path)
        assert str(info.value) == f"key file {str(path)!r} {tail}"
    assert issubclass(KeyFileError, ValueError)


def test_key_files_ignore_whitespace_up_to_1024_bytes(tmp_path):
    path = tmp_path / "k"
    spaced = " ".join(KEY.hex()[i:i + 2] for i in range(0, 64, 2)) + "\n"
    path.write_text(spaced)
    assert load_key(path) == KEY
    path.write_text(KEY.hex() + " " * (1024 - 64))
    assert load_key(path) == KEY


def test_a_clock_at_the_epoch_signs_from_timestamp_zero():
    s = Signing(KEY, Role.BOARD, clock=lambda: float(EPOCH_UNIX_S))
    stamps = [int.from_bytes(s.sign(b"x")[1:7], "little") for _ in range(3)]
    assert stamps == [0, 1, 2]


def test_a_key_path_that_never_ends_is_read_bounded():
    with pytest.raises(KeyFileError, match=r"^key file '/dev/zero' is longer than 1024 bytes"):
        load_key("/dev/zero")
