"""Plain CDR (XCDR1), the serialisation ROS 2 puts on the wire and in its bags.

A ROS 2 message is a 4-byte encapsulation header (``00 01 00 00``: CDR, little-endian;
``00 00 00 00``: big-endian) followed by the fields in order. A primitive is aligned to
its own size (at most 8 bytes), counted from the first byte after the header; a string
is a uint32 length (the terminating NUL included), the bytes and the NUL; a sequence
(``uint8[]``) is a uint32 count and the elements; a fixed array (``float64[36]``) is the
elements alone.

Only what the recorder's message types need is here: :class:`CdrWriter` always writes
little-endian, :class:`CdrReader` reads either byte order.

References
----------
OMG DDS-XTypes 1.3, 7.4.3 (XCDR1); DDSI-RTPS 2.5, 10 (serialized payload representation).
"""

from __future__ import annotations

import struct

__all__ = ["CdrError", "CdrReader", "CdrWriter"]

_LITTLE = b"\x00\x01\x00\x00"
_BIG = b"\x00\x00\x00\x00"
_HEADER_SIZE = 4


class CdrError(ValueError):
    """A CDR payload that is too short or has an unknown encapsulation."""


class CdrWriter:
    """Append CDR fields to a little-endian payload; :meth:`data` returns it with its header."""

    def __init__(self) -> None:
        self._buf = bytearray()

    def _align(self, size: int) -> None:
        self._buf.extend(b"\x00" * (-len(self._buf) % size))

    def _put(self, fmt: str, size: int, value: float | int) -> None:
        self._align(size)
        self._buf.extend(struct.pack("<" + fmt, value))

    def int32(self, value: int) -> None:
        """Write an int32."""
        self._put("i", 4, value)

    def uint32(self, value: int) -> None:
        """Write a uint32."""
        self._put("I", 4, value)

    def float64(self, value: float) -> None:
        """Write a float64."""
        self._put("d", 8, value)

    def float64_array(self, values: list[float] | tuple[float, ...]) -> None:
        """Write a fixed-size float64 array (no count)."""
        self._align(8)
        self._buf.extend(struct.pack(f"<{len(values)}d", *values))

    def string(self, value: str) -> None:
        """Write a string: uint32 length with the NUL, the UTF-8 bytes, the NUL."""
        raw = value.encode("utf-8")
        self.uint32(len(raw) + 1)
        self._buf.extend(raw + b"\x00")

    def uint8_sequence(self, data: bytes) -> None:
        """Write a ``uint8[]``: uint32 count and the bytes."""
        self.uint32(len(data))
        self._buf.extend(data)

    def data(self) -> bytes:
        """Return the payload with its encapsulation header."""
        return _LITTLE + bytes(self._buf)


class CdrReader:
    """Read CDR fields in order from a payload with its encapsulation header.

    Parameters
    ----------
    data : bytes
        The serialised message (header included).

    Raises
    ------
    CdrError
        The header is not CDR (little or big endian).
    """

    def __init__(self, data: bytes | memoryview) -> None:
        data = bytes(data)
        if len(data) < _HEADER_SIZE or data[:2] not in (_LITTLE[:2], _BIG[:2]):
            raise CdrError(f"not a CDR payload (header {data[:4].hex() or 'missing'}; "
                           "00010000 or 00000000 expected)")
        self._order = "<" if data[:2] == _LITTLE[:2] else ">"
        self._data = memoryview(data)[_HEADER_SIZE:]
        self._pos = 0

    def _take(self, size: int, align: int) -> memoryview:
        self._pos += -self._pos % align
        end = self._pos + size
        if end > len(self._data):
            raise CdrError(f"CDR payload ends at byte {len(self._data)}; a field needs "
                           f"bytes {self._pos}..{end}")
        view = self._data[self._pos:end]
        self._pos = end
        return view

    def int32(self) -> int:
        """Read an int32."""
        return struct.unpack(self._order + "i", self._take(4, 4))[0]

    def uint32(self) -> int:
        """Read a uint32."""
        return struct.unpack(self._order + "I", self._take(4, 4))[0]

    def uint8(self) -> int:
        """Read a uint8."""
        return self._take(1, 1)[0]

    def float64(self) -> float:
        """Read a float64."""
        return struct.unpack(self._order + "d", self._take(8, 8))[0]

    def float64_array(self, n: int) -> tuple[float, ...]:
        """Read a fixed-size array of ``n`` float64."""
        return struct.unpack(f"{self._order}{n}d", self._take(8 * n, 8))

    def string(self) -> str:
        """Read a string (its NUL dropped)."""
        n = self.uint32()
        raw = bytes(self._take(n, 1))
        return raw[:-1].decode("utf-8", errors="replace") if n else ""

    def uint8_sequence(self) -> bytes:
        """Read a ``uint8[]``."""
        n = self.uint32()
        return bytes(self._take(n, 1))
