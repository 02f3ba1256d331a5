"""The ExaBot wire protocol: messages, framing and a streaming decoder (no I/O).

``robot/PROTOCOL.md`` is the specification a firmware author implements; this module is
its reference implementation. In short, every frame on the wire is::

    0x00 | COBS( version:u8  seq:u16  type:u8  payload...  crc:u16 ) | 0x00

with little-endian integers, CRC-16/CCITT-FALSE over every byte before it and
Consistent Overhead Byte Stuffing (COBS) so that ``0x00`` only ever appears as the frame
delimiter. A receiver that joins mid-stream or sees garbage resynchronises at the next
``0x00``. A *signed* frame (bit 7 of the version byte set) carries a signature block
(link id, timestamp, truncated HMAC-SHA256; :mod:`exanav.robot.signing`) between the payload and
the CRC.

API
---
- :func:`encode` turns a message dataclass into frame bytes (signed with ``signing=``).
- :class:`Decoder` ``.feed(data) -> list[Message]`` consumes any split of the byte stream;
  corrupt frames (bad CRC, bad length, unknown type, bad version, bad COBS, overflow) are
  skipped and reported as :class:`ProtocolError` objects in ``decoder.errors`` (a bounded
  deque, newest last) and through the optional ``on_error`` callback; ``feed`` itself never
  raises for any byte content, never blocks and keeps at most one maximum-size frame.
  With ``signing=`` it accepts only frames signed by the peer, newer than the last one
  (errors ``"unsigned"``, ``"signature"``, ``"replay"``); without, it refuses signed
  frames (``"nokey"``: it cannot check them).
"""

from __future__ import annotations

import enum
import logging
import math
import struct
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass, field, fields
from typing import ClassVar

from exanav.robot.signing import SIGNATURE_BYTES, AuthError, Signing

__all__ = [
    "MAX_FRAME_BYTES",
    "MAX_PAYLOAD",
    "SIGNED",
    "VERSION",
    "Ack",
    "ClearEmergencyStop",
    "Decoder",
    "EmergencyStop",
    "Flags",
    "Heartbeat",
    "LinkStats",
    "LinkStatsRequest",
    "Message",
    "MessageType",
    "Nack",
    "NackReason",
    "ProtocolError",
    "SetPidGains",
    "SetWheelSpeeds",
    "Stop",
    "Telemetry",
    "TelemetryRequest",
    "cobs_decode",
    "cobs_encode",
    "crc16",
    "decode_frame",
    "encode",
]

_log = logging.getLogger(__name__)

VERSION = 1
"""Protocol version carried in every frame (see PROTOCOL.md, "Versioning")."""

SIGNED = 0x80
"""Bit of the version byte set in a signed frame (the low 7 bits are the version)."""

MAX_PAYLOAD = 64
"""Largest payload any message may have [bytes]."""

_HEADER = struct.Struct("<BHB")  # version | flags, seq, type
_CRC = struct.Struct("<H")
_MAX_RAW = _HEADER.size + MAX_PAYLOAD + SIGNATURE_BYTES + _CRC.size
MAX_FRAME_BYTES = _MAX_RAW + _MAX_RAW // 254 + 1
"""Largest COBS-encoded frame between two delimiters [bytes]."""

SPEED_SCALE = 100  # wheel speeds travel as hundredths of a pulse per PID period
VOLT_SCALE = 1000  # battery voltages as millivolts
AMP_SCALE = 1000  # motor currents as milliamps


# ------------------------------------------------------------------------------ CRC
def _crc_table() -> tuple[int, ...]:
    table = []
    for byte in range(256):
        crc = byte << 8
        for _ in range(8):
            crc = ((crc << 1) ^ 0x1021) if crc & 0x8000 else (crc << 1)
        table.append(crc & 0xFFFF)
    return tuple(table)


_TABLE = _crc_table()


def crc16(data: bytes, crc: int = 0xFFFF) -> int:
    """CRC-16/CCITT-FALSE (poly 0x1021, init 0xFFFF, no reflection, no final xor).

    ``crc16(b"123456789") == 0x29B1`` (the catalogue check value).
    """
    for byte in data:
        crc = ((crc << 8) & 0xFFFF) ^ _TABLE[((crc >> 8) ^ byte) & 0xFF]
    return crc


# ----------------------------------------------------------------------------- COBS
def cobs_encode(data: bytes) -> bytes:
    """Consistent Overhead Byte Stuffing: the result contains no ``0x00`` byte."""
    out = bytearray()
    block = bytearray()
    for byte in data:
        if byte == 0:
            out.append(len(block) + 1)
            out += block
            block.clear()
        else:
            block.append(byte)
            if len(block) == 254:
                out.append(255)
                out += block
                block.clear()
    out.append(len(block) + 1)
    out += block
    return bytes(out)


def cobs_decode(data: bytes) -> bytes:
    """Invert :func:`cobs_encode`.

    Raises
    ------
    ProtocolError
        (kind ``"cobs"``) if ``data`` contains a zero or a code overruns the data.
    """
    out = bytearray()
    i = 0
    n = len(data)
    while i < n:
        code = data[i]
        if code == 0:
            raise ProtocolError("cobs", "zero byte inside a COBS block", bytes(data))
        end = i + code
        if end > n:
            raise ProtocolError("cobs", f"code {code} at {i} overruns {n} bytes", bytes(data))
        block = data[i + 1 : end]
        if 0 in block:
            raise ProtocolError("cobs", "zero byte inside a COBS block", bytes(data))
        out += block
        i = end
        if code != 255 and i < n:
            out.append(0)
    return bytes(out)


# ------------------------------------------------------------------------- messages
class MessageType(enum.IntEnum):
    """Message type codes (byte 3 of the frame). Replies from the robot have bit 7 set."""

    SET_WHEEL_SPEEDS = 0x01
    STOP = 0x02
    EMERGENCY_STOP = 0x03
    CLEAR_EMERGENCY_STOP = 0x04
    SET_PID_GAINS = 0x05
    HEARTBEAT = 0x06
    TELEMETRY_REQUEST = 0x07
    LINK_STATS_REQUEST = 0x08
    ACK = 0x80
    NACK = 0x81
    TELEMETRY = 0x82
    LINK_STATS = 0x83


class NackReason(enum.IntEnum):
    """Why the firmware refused a command (payload of :class:`Nack`)."""

    UNKNOWN_TYPE = 1
    BAD_PAYLOAD = 2
    OUT_OF_RANGE = 3
    ESTOP_LATCHED = 4
    BUMPER_PRESSED = 5
    UNSUPPORTED_VERSION = 6
    MOTOR_FAULT = 7
    SIGNING_MISMATCH = 8


class Flags(enum.IntFlag):
    """Status bits of :class:`Telemetry`."""

    NONE = 0
    WATCHDOG_TRIPPED = 0x01
    ESTOP_LATCHED = 0x02
    BATTERY_LOW = 0x04
    MOTOR_FAULT = 0x08
    BUMPER_BLOCKED = 0x10
    AUTH_REFUSED = 0x20


class ProtocolError(Exception):
    """A corrupt or unacceptable frame, reported (not raised) by :class:`Decoder`.

    Parameters
    ----------
    kind : str
        ``"crc"``, ``"length"``, ``"type"``, ``"version"``, ``"cobs"``, ``"overflow"``,
        ``"payload"`` (a field out of range); on signed links also ``"unsigned"`` (no
        signature where one is required), ``"nokey"`` (a signed frame where no key is
        set), ``"signature"`` (the MAC or link id is wrong) and ``"replay"`` (the
        timestamp is not newer than the last accepted one, or too old).
    detail : str
        Human-readable description.
    frame : bytes
        The offending bytes (as received, possibly truncated to the buffer bound).
    seq : int or None
        The frame's sequence number when the header could be read (for ``"signature"``
        and ``"replay"`` it is what the frame claims, not to be trusted).
    """

    def __init__(self, kind: str, detail: str, frame: bytes = b"", seq: int | None = None):
        super().__init__(f"{kind}: {detail}")
        self.kind = kind
        self.detail = detail
        self.frame = frame
        self.seq = seq


@dataclass(frozen=True)
class Message:
    """Base of every message. ``seq`` is the frame's sequence number (0..65535).

    A reply (:class:`Ack`, :class:`Nack`, :class:`Telemetry`) carries the ``seq`` of the
    request it answers.
    """

    TYPE: ClassVar[MessageType]
    FORMAT: ClassVar[struct.Struct] = struct.Struct("<")
    seq: int = field(default=0, kw_only=True)

    def _pack(self) -> tuple:
        return ()

    @classmethod
    def _unpack(cls, values: tuple, seq: int) -> Message:
        return cls(seq=seq)


@dataclass(frozen=True)
class SetWheelSpeeds(Message):
    """Set both wheel speeds [encoder pulses per PID period], signed (> 0 forward).

    Sent as hundredths of a pulse (int16), so values are rounded to 0.01 and must lie in
    [-327.67, 327.67]; the firmware refuses |speed| > its maximum (30) with
    ``NackReason.OUT_OF_RANGE``.
    """

    TYPE: ClassVar[MessageType] = MessageType.SET_WHEEL_SPEEDS
    FORMAT: ClassVar[struct.Struct] = struct.Struct("<hh")
    left: float = 0.0
    right: float = 0.0

    def _pack(self) -> tuple:
        return (
            _fixed("left", self.left, SPEED_SCALE, 16),
            _fixed("right", self.right, SPEED_SCALE, 16),
        )

    @classmethod
    def _unpack(cls, values: tuple, seq: int) -> Message:
        return cls(values[0] / SPEED_SCALE, values[1] / SPEED_SCALE, seq=seq)


@dataclass(frozen=True)
class Stop(Message):
    """Controlled stop: both wheel setpoints to zero (the PID brakes)."""

    TYPE: ClassVar[MessageType] = MessageType.STOP


@dataclass(frozen=True)
class EmergencyStop(Message):
    """Cut the motors now and latch: speed commands are refused until cleared."""

    TYPE: ClassVar[MessageType] = MessageType.EMERGENCY_STOP


@dataclass(frozen=True)
class ClearEmergencyStop(Message):
    """Release the e-stop latch and clear a latched motor fault (motors stay stopped)."""

    TYPE: ClassVar[MessageType] = MessageType.CLEAR_EMERGENCY_STOP


@dataclass(frozen=True)
class SetPidGains(Message):
    """Set both motors' PID gains (IEEE-754 float32, PWM duty fraction per pulse)."""

    TYPE: ClassVar[MessageType] = MessageType.SET_PID_GAINS
    FORMAT: ClassVar[struct.Struct] = struct.Struct("<fff")
    kp: float = 0.0
    ki: float = 0.0
    kd: float = 0.0

    def _pack(self) -> tuple:
        for name in ("kp", "ki", "kd"):
            value = getattr(self, name)
            if not (isinstance(value, int | float) and math.isfinite(value) and value >= 0):
                raise ValueError(f"SetPidGains.{name}={value!r} must be a finite gain >= 0")
        return (self.kp, self.ki, self.kd)

    @classmethod
    def _unpack(cls, values: tuple, seq: int) -> Message:
        if not all(math.isfinite(v) and v >= 0 for v in values):
            raise ProtocolError("payload", f"PID gains {values} must be finite and >= 0", seq=seq)
        return cls(*values, seq=seq)


@dataclass(frozen=True)
class Heartbeat(Message):
    """Keep-alive from the host: feeds the firmware watchdog; answered with an Ack."""

    TYPE: ClassVar[MessageType] = MessageType.HEARTBEAT


@dataclass(frozen=True)
class TelemetryRequest(Message):
    """Ask for one :class:`Telemetry` reply."""

    TYPE: ClassVar[MessageType] = MessageType.TELEMETRY_REQUEST


@dataclass(frozen=True)
class Ack(Message):
    """The command of type ``ref_type`` with this ``seq`` was accepted."""

    TYPE: ClassVar[MessageType] = MessageType.ACK
    FORMAT: ClassVar[struct.Struct] = struct.Struct("<B")
    ref_type: int = 0

    def _pack(self) -> tuple:
        return (_uint("ref_type", self.ref_type, 8),)

    @classmethod
    def _unpack(cls, values: tuple, seq: int) -> Message:
        return cls(values[0], seq=seq)


@dataclass(frozen=True)
class Nack(Message):
    """The command of type ``ref_type`` with this ``seq`` was refused for ``reason``."""

    TYPE: ClassVar[MessageType] = MessageType.NACK
    FORMAT: ClassVar[struct.Struct] = struct.Struct("<BB")
    ref_type: int = 0
    reason: NackReason = NackReason.BAD_PAYLOAD

    def _pack(self) -> tuple:
        return (_uint("ref_type", self.ref_type, 8), int(NackReason(self.reason)))

    @classmethod
    def _unpack(cls, values: tuple, seq: int) -> Message:
        try:
            reason = NackReason(values[1])
        except ValueError:
            raise ProtocolError("payload", f"unknown nack reason {values[1]}", seq=seq) from None
        return cls(values[0], reason, seq=seq)


_IR_COUNT = 8


@dataclass(frozen=True)
class Telemetry(Message):
    """Everything the board measures, answered to :class:`TelemetryRequest`.

    Attributes
    ----------
    time_ms : int
        Firmware clock [ms] (uint32, wraps).
    left_count, right_count : int
        Encoder counters [pulses] (int32, wrap).
    left_speed, right_speed : float
        Pulses counted in the last PID period (0.01 resolution).
    ir_mm : tuple of 8 int
        Infrared rangefinders [mm], GP2D120: 40..300 valid, 0 = nothing in range;
        order front, front-left, left, rear-left, rear, rear-right, right, front-right.
    sonar_mm : int
        Front sonar [mm], SRF05: 10..4000 valid, 0 = no echo.
    bumper_left, bumper_right, line_left, line_right : bool
        Front bumpers (pressed) and floor line sensors (line seen).
    battery_motor_v, battery_logic_v : float
        Battery voltages [V] (millivolt resolution).
    current_left_a, current_right_a : float
        Motor currents [A] (signed, milliamp resolution).
    flags : Flags
        Status bits: watchdog tripped, e-stop latched, battery low, motor fault, bumper
        blocked.
    """

    TYPE: ClassVar[MessageType] = MessageType.TELEMETRY
    FORMAT: ClassVar[struct.Struct] = struct.Struct("<Iiihh8HHBHHhhB")
    time_ms: int = 0
    left_count: int = 0
    right_count: int = 0
    left_speed: float = 0.0
    right_speed: float = 0.0
    ir_mm: tuple[int, ...] = (0,) * _IR_COUNT
    sonar_mm: int = 0
    bumper_left: bool = False
    bumper_right: bool = False
    line_left: bool = False
    line_right: bool = False
    battery_motor_v: float = 0.0
    battery_logic_v: float = 0.0
    current_left_a: float = 0.0
    current_right_a: float = 0.0
    flags: Flags = Flags.NONE

    def _pack(self) -> tuple:
        if len(self.ir_mm) != _IR_COUNT:
            raise ValueError(
                f"Telemetry.ir_mm has {len(self.ir_mm)} values; the ring has {_IR_COUNT}"
            )
        bits = (
            (1 if self.bumper_left else 0)
            | (2 if self.bumper_right else 0)
            | (4 if self.line_left else 0)
            | (8 if self.line_right else 0)
        )
        return (
            _uint("time_ms", self.time_ms, 32),
            _int("left_count", self.left_count, 32),
            _int("right_count", self.right_count, 32),
            _fixed("left_speed", self.left_speed, SPEED_SCALE, 16),
            _fixed("right_speed", self.right_speed, SPEED_SCALE, 16),
            *(_uint(f"ir_mm[{i}]", v, 16) for i, v in enumerate(self.ir_mm)),
            _uint("sonar_mm", self.sonar_mm, 16),
            bits,
            _ufixed("battery_motor_v", self.battery_motor_v, VOLT_SCALE, 16),
            _ufixed("battery_logic_v", self.battery_logic_v, VOLT_SCALE, 16),
            _fixed("current_left_a", self.current_left_a, AMP_SCALE, 16),
            _fixed("current_right_a", self.current_right_a, AMP_SCALE, 16),
            _uint("flags", int(self.flags), 8),
        )

    @classmethod
    def _unpack(cls, values: tuple, seq: int) -> Message:
        t, lc, rc, ls, rs, *rest = values
        ir = tuple(rest[:_IR_COUNT])
        sonar, bits, bm, bl, cl, cr, flags = rest[_IR_COUNT:]
        return cls(
            time_ms=t,
            left_count=lc,
            right_count=rc,
            left_speed=ls / SPEED_SCALE,
            right_speed=rs / SPEED_SCALE,
            ir_mm=ir,
            sonar_mm=sonar,
            bumper_left=bool(bits & 1),
            bumper_right=bool(bits & 2),
            line_left=bool(bits & 4),
            line_right=bool(bits & 8),
            battery_motor_v=bm / VOLT_SCALE,
            battery_logic_v=bl / VOLT_SCALE,
            current_left_a=cl / AMP_SCALE,
            current_right_a=cr / AMP_SCALE,
            flags=Flags(flags),
            seq=seq,
        )

    @property
    def bumper(self) -> bool:
        """True when either front bumper is pressed."""
        return self.bumper_left or self.bumper_right


@dataclass(frozen=True)
class LinkStatsRequest(Message):
    """Ask for one :class:`LinkStats` reply (the board's frame counters)."""

    TYPE: ClassVar[MessageType] = MessageType.LINK_STATS_REQUEST


@dataclass(frozen=True)
class LinkStats(Message):
    """What the board received since power-on, answered to :class:`LinkStatsRequest`.

    Counters are uint32 and wrap.

    Attributes
    ----------
    signing : bool
        The board requires signed frames (it has a key).
    accepted : int
        Host frames accepted (decoded and, when signing, authenticated).
    unsigned : int
        Frames refused for carrying no signature while one is required.
    bad_signature : int
        Signed frames refused: wrong MAC or link id (another key, a forgery), or signed
        while the board has no key.
    replayed : int
        Correctly signed frames refused as replays (timestamp not newer, or too old).
    corrupt : int
        Frames dropped for bad framing, CRC, version, type or payload.
    """

    TYPE: ClassVar[MessageType] = MessageType.LINK_STATS
    FORMAT: ClassVar[struct.Struct] = struct.Struct("<BIIIII")
    signing: bool = False
    accepted: int = 0
    unsigned: int = 0
    bad_signature: int = 0
    replayed: int = 0
    corrupt: int = 0

    _COUNTERS: ClassVar[tuple[str, ...]] = (
        "accepted", "unsigned", "bad_signature", "replayed", "corrupt",
    )  # fmt: skip

    def _pack(self) -> tuple:
        return (1 if self.signing else 0, *(_uint(n, getattr(self, n), 32) for n in self._COUNTERS))

    @classmethod
    def _unpack(cls, values: tuple, seq: int) -> Message:
        if values[0] not in (0, 1):
            raise ProtocolError("payload", f"LinkStats.signing byte {values[0]} is not 0 or 1",
                                seq=seq)
        return cls(bool(values[0]), *values[1:], seq=seq)

    @property
    def refused(self) -> int:
        """Frames refused as unauthenticated (unsigned, badly signed or replayed)."""
        return self.unsigned + self.bad_signature + self.replayed


MESSAGE_CLASSES: dict[int, type[Message]] = {
    cls.TYPE: cls
    for cls in (
        SetWheelSpeeds,
        Stop,
        EmergencyStop,
        ClearEmergencyStop,
        SetPidGains,
        Heartbeat,
        TelemetryRequest,
        LinkStatsRequest,
        Ack,
        Nack,
        Telemetry,
        LinkStats,
    )
}
for _cls in MESSAGE_CLASSES.values():
    assert _cls.FORMAT.size <= MAX_PAYLOAD, _cls


# ------------------------------------------------------------------ field packing
def _int(name: str, value: int, bits: int) -> int:
    lo, hi = -(1 << (bits - 1)), (1 << (bits - 1)) - 1
    if not isinstance(value, int) or not lo <= value <= hi:
        raise ValueError(f"{name}={value!r} must be an integer in [{lo}, {hi}]")
    return value


def _uint(name: str, value: int, bits: int) -> int:
    hi = (1 << bits) - 1
    if not isinstance(value, int) or not 0 <= value <= hi:
        raise ValueError(f"{name}={value!r} must be an integer in [0, {hi}]")
    return value


def _fixed(name: str, value: float, scale: int, bits: int) -> int:
    if not (isinstance(value, int | float) and math.isfinite(value)):
        raise ValueError(f"{name}={value!r} must be a finite number")
    raw = round(value * scale)
    lo, hi = -(1 << (bits - 1)), (1 << (bits - 1)) - 1
    if not lo <= raw <= hi:
        raise ValueError(f"{name}={value!r} must be in [{lo / scale}, {hi / scale}]")
    return raw


def _ufixed(name: str, value: float, scale: int, bits: int) -> int:
    if not (isinstance(value, int | float) and math.isfinite(value)):
        raise ValueError(f"{name}={value!r} must be a finite number")
    raw = round(value * scale)
    hi = (1 << bits) - 1
    if not 0 <= raw <= hi:
        raise ValueError(f"{name}={value!r} must be in [0, {hi / scale}]")
    return raw


# ----------------------------------------------------------------- encode / decode
def encode(message: Message, signing: Signing | None = None) -> bytes:
    """Serialise ``message`` into one delimited frame (``0x00 COBS(...) 0x00``).

    With ``signing`` the frame is signed (the version byte's :data:`SIGNED` bit set and a
    signature block before the CRC); every call takes a new timestamp, so call it once
    per frame sent, retries included.

    Raises
    ------
    ValueError
        If a field is out of its wire range (the message names the field and range).
    TypeError
        If ``message`` is not one of the protocol's message classes.
    """
    if type(message) not in MESSAGE_CLASSES.values():
        raise TypeError(f"encode() takes a protocol message, not {type(message).__name__}")
    seq = _uint("seq", message.seq, 16)
    version = VERSION if signing is None else VERSION | SIGNED
    raw = _HEADER.pack(version, seq, int(message.TYPE)) + message.FORMAT.pack(*message._pack())
    if signing is not None:
        raw += signing.sign(raw)
    raw += _CRC.pack(crc16(raw))
    return b"\x00" + cobs_encode(raw) + b"\x00"


def _authenticate(body: bytes, signing: Signing | None, raw: bytes, seq: int) -> bytes:
    """Check the signing of a frame whose CRC is good; return the body without its block."""
    signed = bool(body[0] & SIGNED)
    if signing is None:
        if signed:
            raise ProtocolError("nokey", "a signed frame, but this end has no key", raw, seq)
        return body
    if not signed:
        raise ProtocolError("unsigned", "an unsigned frame where signatures are required",
                            raw, seq)
    if len(body) < _HEADER.size + SIGNATURE_BYTES:
        raise ProtocolError("signature", f"signed frame of {len(raw)} bytes has no room "
                            "for its signature block", raw, seq)
    cut = len(body) - SIGNATURE_BYTES
    try:
        signing.verify(body[:cut], body[cut:])
    except AuthError as exc:
        raise ProtocolError(exc.kind, exc.detail, raw, seq) from None
    return body[:cut]


def decode_frame(raw: bytes, signing: Signing | None = None) -> Message:
    """Decode one un-stuffed frame (header, payload, [signature block], CRC).

    Checks run in this order: length, CRC, version, signing, type, payload. With
    ``signing`` only a frame signed by the peer and newer than the last one passes (its
    timestamp is then remembered); without, a signed frame is refused.

    Raises
    ------
    ProtocolError
        For a short frame, CRC mismatch, unsupported version, a signing fault
        (``"unsigned"``, ``"nokey"``, ``"signature"``, ``"replay"``), unknown type, payload
        of the wrong length or a field out of range.
    """
    if len(raw) < _HEADER.size + _CRC.size:
        raise ProtocolError("length", f"{len(raw)} bytes is shorter than a header + CRC", raw)
    body, (crc,) = raw[:-2], _CRC.unpack(raw[-2:])
    if crc16(body) != crc:
        raise ProtocolError("crc", f"CRC {crc:#06x} != computed {crc16(body):#06x}", raw)
    version, seq, mtype = _HEADER.unpack_from(body)
    if version & ~SIGNED != VERSION:
        raise ProtocolError(
            "version", f"version {version & ~SIGNED} != supported {VERSION}", raw, seq
        )
    body = _authenticate(body, signing, raw, seq)
    cls = MESSAGE_CLASSES.get(mtype)
    if cls is None:
        raise ProtocolError("type", f"unknown message type {mtype:#04x}", raw, seq)
    payload = body[_HEADER.size :]
    if len(payload) != cls.FORMAT.size:
        raise ProtocolError(
            "length",
            f"{cls.__name__} payload is {len(payload)} bytes, expected {cls.FORMAT.size}",
            raw,
            seq,
        )
    try:
        return cls._unpack(cls.FORMAT.unpack(payload), seq)
    except ProtocolError as exc:
        exc.frame = raw
        raise


class Decoder:
    """Streaming frame decoder: feed it bytes in any pieces, get whole messages back.

    Parameters
    ----------
    max_errors : int
        How many recent :class:`ProtocolError` reports ``errors`` keeps (oldest dropped).
    on_error : callable, optional
        Called with each :class:`ProtocolError` as it is found (exceptions it raises are
        logged and swallowed).
    signing : Signing, optional
        Accept only frames signed by the peer of this endpoint (see :func:`decode_frame`);
        None: accept only unsigned frames.

    Attributes
    ----------
    errors : collections.deque of ProtocolError
        Recent errors, newest last; the caller may clear it.
    error_counts : dict of str to int
        Errors seen per kind since construction.
    frames_ok : int
        Messages decoded since construction.

    Notes
    -----
    The buffer holds at most :data:`MAX_FRAME_BYTES`; a longer run without a delimiter is
    reported once as ``"overflow"`` and dropped up to the next ``0x00``.
    """

    def __init__(
        self,
        max_errors: int = 64,
        on_error: Callable[[ProtocolError], None] | None = None,
        *,
        signing: Signing | None = None,
    ) -> None:
        if max_errors < 1:
            raise ValueError(f"max_errors={max_errors!r} must be >= 1")
        self.signing = signing
        self._buffer = bytearray()
        self._discarding = False
        self.errors: deque[ProtocolError] = deque(maxlen=max_errors)
        self.error_counts: dict[str, int] = {}
        self.frames_ok = 0
        self.on_error = on_error

    def _report(self, error: ProtocolError) -> None:
        self.errors.append(error)
        self.error_counts[error.kind] = self.error_counts.get(error.kind, 0) + 1
        _log.debug("dropped frame: %s", error)
        if self.on_error is not None:
            try:
                self.on_error(error)
            except Exception:
                _log.exception("Decoder on_error callback failed")

    def pop_errors(self) -> list[ProtocolError]:
        """Return and clear the stored errors."""
        out = list(self.errors)
        self.errors.clear()
        return out

    def reset(self) -> None:
        """Drop any partial frame."""
        self._buffer.clear()
        self._discarding = False

    def feed(self, data: bytes | bytearray | memoryview) -> list[Message]:
        """Consume ``data`` and return the messages completed by it, in order.

        Raises
        ------
        TypeError
            Only if ``data`` is not bytes-like (a programming error, not bad data).
        """
        if not isinstance(data, bytes | bytearray | memoryview):
            raise TypeError(f"feed() takes bytes, not {type(data).__name__}")
        messages: list[Message] = []
        view = bytes(data)
        start = 0
        while start <= len(view):
            zero = view.find(0, start)
            chunk = view[start:] if zero < 0 else view[start:zero]
            if not self._discarding:
                room = MAX_FRAME_BYTES - len(self._buffer)
                if len(chunk) > room:
                    self._report(
                        ProtocolError(
                            "overflow",
                            f"no delimiter within {MAX_FRAME_BYTES} bytes",
                            bytes(self._buffer[:32]) + chunk[:32],
                        )
                    )
                    self._buffer.clear()
                    self._discarding = True
                else:
                    self._buffer += chunk
            if zero < 0:
                break
            # a delimiter: close the current frame
            if not self._discarding and self._buffer:
                frame = bytes(self._buffer)
                try:
                    message = decode_frame(cobs_decode(frame), self.signing)
                except ProtocolError as exc:
                    if not exc.frame:
                        exc.frame = frame
                    self._report(exc)
                except Exception as exc:  # defensive: never let bad bytes escape as others
                    self._report(ProtocolError("internal", repr(exc), frame))
                else:
                    self.frames_ok += 1
                    messages.append(message)
            self._buffer.clear()
            self._discarding = False
            start = zero + 1
        return messages


def message_fields(message: Message) -> dict[str, object]:
    """Return the message fields as a JSON-friendly dict (enums as names), with its type."""
    out: dict[str, object] = {"type": type(message).__name__}
    for f in fields(message):
        value = getattr(message, f.name)
        if isinstance(value, enum.Enum):
            value = value.name if not isinstance(value, enum.IntFlag) else int(value)
        elif isinstance(value, tuple):
            value = list(value)
        out[f.name] = value
    return out
