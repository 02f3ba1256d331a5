from __future__ import annotations

import random
import struct

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from exanav.robot import protocol as P
from exanav.robot.protocol import (
    MAX_FRAME_BYTES,
    Ack,
    ClearEmergencyStop,
    Decoder,
    EmergencyStop,
    Flags,
    Heartbeat,
    LinkStats,
    LinkStatsRequest,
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

seqs = st.integers(0, 0xFFFF)
centi = st.integers(-32768, 32767).map(lambda n: n / 100)
milli_u16 = st.integers(0, 65535).map(lambda n: n / 1000)
milli_i16 = st.integers(-32768, 32767).map(lambda n: n / 1000)
f32 = st.floats(0, 1e6, width=32, allow_nan=False, allow_infinity=False)
u8 = st.integers(0, 255)
u16 = st.integers(0, 65535)

MESSAGES = st.one_of(
    st.builds(SetWheelSpeeds, centi, centi, seq=seqs),
    st.builds(Stop, seq=seqs),
    st.builds(EmergencyStop, seq=seqs),
    st.builds(ClearEmergencyStop, seq=seqs),
    st.builds(SetPidGains, f32, f32, f32, seq=seqs),
    st.builds(Heartbeat, seq=seqs),
    st.builds(TelemetryRequest, seq=seqs),
    st.builds(LinkStatsRequest, seq=seqs),
    st.builds(LinkStats, st.booleans(), *[st.integers(0, 2**32 - 1)] * 5, seq=seqs),
    st.builds(Ack, u8, seq=seqs),
    st.builds(Nack, u8, st.sampled_from(NackReason), seq=seqs),
    st.builds(
        Telemetry,
        time_ms=st.integers(0, 2**32 - 1),
        left_count=st.integers(-(2**31), 2**31 - 1),
        right_count=st.integers(-(2**31), 2**31 - 1),
        left_speed=centi,
        right_speed=centi,
        ir_mm=st.tuples(*[u16] * 8),
        sonar_mm=u16,
        bumper_left=st.booleans(),
        bumper_right=st.booleans(),
        line_left=st.booleans(),
        line_right=st.booleans(),
        battery_motor_v=milli_u16,
        battery_logic_v=milli_u16,
        current_left_a=milli_i16,
        current_right_a=milli_i16,
        flags=st.integers(0, 31).map(Flags),
        seq=seqs,
    ),
)


def test_every_message_type_is_covered_by_the_strategy():
    names = {cls.__name__ for cls in P.MESSAGE_CLASSES.values()}
    assert names == {
        "SetWheelSpeeds", "Stop", "EmergencyStop", "ClearEmergencyStop", "SetPidGains",
        "Heartbeat", "TelemetryRequest", "Ack", "Nack", "Telemetry", "LinkStatsRequest",
        "LinkStats",
    }  # fmt: skip


@settings(max_examples=300, deadline=None, derandomize=True)
@given(MESSAGES)
def test_round_trip(message):
    frame = encode(message)
    assert frame[0] == 0 and frame[-1] == 0 and 0 not in frame[1:-1]
    assert len(frame) <= MAX_FRAME_BYTES + 2
    decoder = Decoder()
    assert decoder.feed(frame) == [message]
    assert not decoder.errors


@settings(max_examples=100, deadline=None, derandomize=True)
@given(st.lists(MESSAGES, min_size=1, max_size=8), st.data())
def test_any_split_gives_the_same_messages(messages, data):
    stream = b"".join(encode(m) for m in messages)
    cuts = sorted(data.draw(st.lists(st.integers(0, len(stream)), max_size=12)))
    decoder = Decoder()
    out = []
    last = 0
    for cut in [*cuts, len(stream)]:
        out += decoder.feed(stream[last:cut])
        last = cut
    assert out == messages
    assert not decoder.errors


@settings(max_examples=200, deadline=None, derandomize=True)
@given(st.binary(max_size=3000), st.lists(MESSAGES, min_size=1, max_size=3))
def test_garbage_then_valid_frames(garbage, messages):
    decoder = Decoder()
    got = decoder.feed(garbage)  # anything may come out of garbage, but only messages
    assert all(isinstance(m, P.Message) for m in got)
    assert all(isinstance(e, ProtocolError) for e in decoder.errors)
    assert decoder.feed(b"".join(encode(m) for m in messages)) == messages
    assert len(decoder._buffer) <= MAX_FRAME_BYTES


@settings(max_examples=300, deadline=None, derandomize=True)
@given(MESSAGES, st.data())
def test_corrupted_frames_are_reported_not_raised(message, data):
    frame = bytearray(encode(message))
    n_flips = data.draw(st.integers(1, 4))
    for _ in range(n_flips):
        i = data.draw(st.integers(1, len(frame) - 2))
        frame[i] ^= data.draw(st.integers(1, 255))
    decoder = Decoder()
    got = decoder.feed(bytes(frame))
    if got:
        # CRC-16 misses about 1 in 65536 random multi-byte corruptions (single-bit flips
        # are always caught: test_single_bit_flips_always_detected); what comes out is
        # still a well-formed message, never an exception
        assert all(isinstance(m, P.Message) for m in got)
    else:
        assert decoder.errors and all(isinstance(e, ProtocolError) for e in decoder.errors)
    after = Heartbeat(seq=9)
    assert decoder.feed(encode(after))[-1] == after  # resynchronised


def test_single_bit_flips_always_detected():
    frame = encode(SetWheelSpeeds(12.5, -3.25, seq=77))
    for i in range(1, len(frame) - 1):
        for bit in range(8):
            bad = bytearray(frame)
            bad[i] ^= 1 << bit
            decoder = Decoder()
            assert decoder.feed(bytes(bad)) == [], (i, bit)
            assert decoder.errors


def test_random_byte_streams_never_raise_and_stay_bounded():
    rng = random.Random(1)
    decoder = Decoder(max_errors=16)
    for _ in range(300):
        chunk = bytes(rng.randrange(256) for _ in range(rng.randrange(0, 600)))
        for m in decoder.feed(chunk):
            assert isinstance(m, P.Message)
        assert len(decoder._buffer) <= MAX_FRAME_BYTES
        assert len(decoder.errors) <= 16
    assert sum(decoder.error_counts.values()) > 0


def test_overflow_is_reported_once_and_recovers():
    decoder = Decoder()
    assert decoder.feed(b"\x01" * (10 * MAX_FRAME_BYTES)) == []
    assert decoder.feed(b"\x02" * 500) == []
    assert decoder.error_counts == {"overflow": 1}
    assert decoder.feed(encode(Stop(seq=3))) == [Stop(seq=3)]


def _raw_frame(version: int, seq: int, mtype: int, payload: bytes, crc_fix: int = 0) -> bytes:
    body = struct.pack("<BHB", version, seq, mtype) + payload
    return b"\x00" + cobs_encode(body + struct.pack("<H", crc16(body) ^ crc_fix)) + b"\x00"


@pytest.mark.parametrize(
    ("frame", "kind"),
    [
        (_raw_frame(1, 5, 0x02, b"", crc_fix=1), "crc"),
        (_raw_frame(2, 5, 0x02, b""), "version"),
        (_raw_frame(1, 5, 0x42, b""), "type"),
        (_raw_frame(1, 5, 0x01, b"\x01\x02\x03"), "length"),
        (_raw_frame(1, 5, 0x81, b"\x01\xee"), "payload"),
        (b"\x00\x05\x01\x00", "cobs"),
        (b"\x00\x02\x01\x00", "length"),
    ],
)
def test_error_kinds(frame, kind):
    seen = []
    decoder = Decoder(on_error=seen.append)
    assert decoder.feed(frame) == []
    assert [e.kind for e in decoder.errors] == [kind] == [e.kind for e in seen]
    if kind in ("version", "type", "length", "payload") and frame[1] != 2:
        assert decoder.errors[0].seq == 5


def test_on_error_callback_failures_are_contained():
    def boom(error):
        raise RuntimeError("observer bug")

    decoder = Decoder(on_error=boom)
    assert decoder.feed(b"\x00\x05\x01\x00" + encode(Stop())) == [Stop()]


def test_crc_check_value_and_cobs():
    assert crc16(b"123456789") == 0x29B1
    for data in (b"", b"\x00", b"\x00\x00", bytes(range(1, 255)), bytes(range(256)) * 3):
        enc = cobs_encode(data)
        assert 0 not in enc and cobs_decode(enc) == data
    with pytest.raises(ProtocolError, match="cobs"):
        cobs_decode(b"\x05\x01")


def test_encode_validates_fields():
    with pytest.raises(ValueError, match=r"left=400"):
        encode(SetWheelSpeeds(400, 0))
    with pytest.raises(ValueError, match="seq=70000"):
        encode(Stop(seq=70000))
    with pytest.raises(ValueError, match="kp=-1"):
        encode(SetPidGains(-1, 0, 0))
    with pytest.raises(ValueError, match="ir_mm has 3"):
        encode(Telemetry(ir_mm=(1, 2, 3)))
    with pytest.raises(TypeError, match="protocol message"):
        encode("stop")  # type: ignore[arg-type]
    with pytest.raises(TypeError, match="bytes"):
        Decoder().feed("text")  # type: ignore[arg-type]


def test_wheel_speeds_quantised_to_hundredths():
    (m,) = Decoder().feed(encode(SetWheelSpeeds(3.14159, -2.71828)))
    assert (m.left, m.right) == (3.14, -2.72)


def test_decode_frame_direct():
    raw = cobs_decode(encode(Ack(3, seq=4))[1:-1])
    assert decode_frame(raw) == Ack(3, seq=4)
    with pytest.raises(ProtocolError, match="shorter"):
        decode_frame(b"\x01\x00")


def test_protocol_md_example_matches_the_encoder():
    import re
    from pathlib import Path

    # beside the module, wherever the package is laid out (a checkout, an install, mutmut's copy)
    text = Path(P.__file__).with_name("PROTOCOL.md").read_text()
    example = re.search(r"with seq 1 is\n`([0-9a-f ]+)`", text).group(1)
    assert bytes.fromhex(example) == encode(SetWheelSpeeds(10, -5.5, seq=1))
    assert P.Telemetry.FORMAT.format in text and f"{P.Telemetry.FORMAT.size} bytes" in text
