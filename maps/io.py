"""Landmark map files: a text format that reads like thesis Table 5.1, and a compact binary.

Both carry a format version and CRC-32 checksums over every byte that affects behaviour,
so a damaged file is refused rather than read differently. Writes are atomic
(:mod:`exanav.maps.atomic`). Loading a damaged file, or one written by a newer format version,
raises :class:`MapFormatError`, which names the file, the record and what is wrong.

Text format (``.txt``), version 2; fields are separated by a tab, a third column names the
symbols of Table 5.1 and is ignored when reading::

    exanav landmark map
    Format version:	2
    Body CRC-32:	5d3b8a0e
    Name:	corridor
    Scheme:	star-brief
    Image size:	320, 240
    Descriptor:	binary, 32
    Segments:	1
    Segment 0:
    Initial turn and length:	1.5707963, 7.03	α, s
    Landmarks:	1
    Landmark 0:
    Detections:	12	k
    First position:	760.74, 163.29	u
    Last position:	894.58, 54.44	v
    First and last visible distance:	0.0, 4.25	f, g
    Descriptor:	1110101101101010...	e

(Values illustrative.) The first three lines are compared exactly; the third holds the
CRC-32 of every byte after it (the UTF-8 body, each line ending in a newline), as 8 lowercase hex
digits. A deliberate hand edit of the body must put the new CRC on line 3 (the error
message for a mismatch says what it is). Angles are radians, distances metres, positions
(col, row) pixels. Numbers are written in their shortest exact form (float32 for
positions, float64 for distances), so text and binary round trips are exact.

Binary format (``.lmap``), version 2, little-endian: magic ``EXNVLMAP``, ``uint16``
version, ``uint32`` header length, a UTF-8 JSON header (name, scheme, image size,
descriptor kind and size, segment count), and the ``uint32`` CRC-32 of every byte so far;
then per segment ``float64 alpha, float64 s, uint32 n``, the columns ``k`` (int32), ``u``,
``v`` (float32 x2), ``f``, ``g`` (float64), the descriptors (n x D bytes, or n x D
float32) and a ``uint32`` CRC-32 that continues the previous one over the segment's bytes
(``zlib.crc32(segment, previous_crc)``), so the last CRC covers every byte of the file
before it, in order.

Every count and size is checked against its range and against the bytes or lines left
before anything is allocated: image width and height in ``1..65536``, descriptor size in
``1..MAX_DESCRIPTOR_SIZE``, ``k >= 1``, finite numbers, ``0 <= f <= g``.

Version 1 files (no checksum over the text, nor over the binary header) are still read,
with a logged warning naming the file: saving the map again writes version 2. Node files
of a hybrid map are read without the warning, since its manifest records the CRC-32 of
each whole node file (:mod:`exanav.maps.topological_io`).
"""

from __future__ import annotations

import json
import logging
import os
import re
import struct
import zlib
from pathlib import Path
from typing import Any

import numpy as np

from exanav.maps.atomic import atomic_write_bytes
from exanav.maps.landmarks import Route, Segment

__all__ = [
    "BINARY_SUFFIX",
    "FORMAT_VERSION",
    "MAX_DESCRIPTOR_SIZE",
    "MAX_IMAGE_SIDE",
    "TEXT_SUFFIX",
    "MapFormatError",
    "dumps_binary",
    "dumps_text",
    "load_map",
    "loads_binary",
    "loads_map",
    "loads_text",
    "save_map",
]

FORMAT_VERSION = 2
TEXT_SUFFIX = ".txt"
BINARY_SUFFIX = ".lmap"
MAX_IMAGE_SIDE = 1 << 16
"""Largest image width or height [px] a map may record (as in hybrid manifests)."""
MAX_DESCRIPTOR_SIZE = 4096
"""Largest descriptor: bytes of a binary one, or float32 values of a float one."""

_MAGIC = b"EXNVLMAP"
_TITLE = "exanav landmark map"
_VERSION_LINE = re.compile(r"Format version:\t([1-9][0-9]{0,8})")
_CRC_LINE = re.compile(r"Body CRC-32:\t([0-9a-f]{8})")
_SEG_HEAD = struct.Struct("<ddI")
_PREAMBLE = struct.Struct("<HI")
_MAX_HEADER = 1 << 16  # [bytes] a header is ~200 bytes; more is damage
_INT32_MAX = 2**31 - 1
_FLOAT32_MAX = float(np.finfo(np.float32).max)
_HEADER_KEYS = ("name", "scheme", "image_size", "descriptor", "descriptor_size", "segments")
_LINES_PER_SEGMENT = 3
_LINES_PER_LANDMARK = 6
_log = logging.getLogger(__name__)


class MapFormatError(ValueError):
    """A map file that cannot be read: names the file, the record and the problem."""

    def __init__(self, path: str | os.PathLike[str], record: str, problem: str) -> None:
        self.path = str(path)
        self.record = record
        self.problem = problem
        super().__init__(f"map file {self.path}: {record}: {problem}")


def _warn_old_version(path: str, version: int) -> None:
    _log.warning(
        "map file %s is format version %d, whose header has no checksum: it was read, "
        "but damage to it could go unnoticed; save the map again (teach it again, or "
        "exanav.maps.io.save_map(exanav.maps.io.load_map(path), path)) to write version %d",
        path, version, FORMAT_VERSION,
    )


def _descriptor_kind(route: Route) -> tuple[str, int]:
    """Return the descriptor kind and size, checked to be the same in every segment."""
    if not route.segments:
        return "binary", 32
    first = route.segments[0]
    kind, size = ("binary" if first.binary else "float32"), first.descriptors.shape[1]
    for seg in route.segments:
        if seg.descriptors.shape[1] != size or ("binary" if seg.binary else "float32") != kind:
            raise ValueError("every segment of a route must use the same descriptor kind/size")
    return kind, size


def _check_route(route: Route) -> tuple[str, int]:
    """Refuse to write what the readers would refuse to read back."""
    kind, size = _descriptor_kind(route)
    width, height = (int(v) for v in route.image_size)
    if not (1 <= width <= MAX_IMAGE_SIDE and 1 <= height <= MAX_IMAGE_SIDE):
        raise ValueError(
            f"image_size={tuple(route.image_size)} must be (width, height) in "
            f"1..{MAX_IMAGE_SIDE} pixels"
        )
    if not 1 <= size <= MAX_DESCRIPTOR_SIZE:
        raise ValueError(f"descriptor size {size} must be in 1..{MAX_DESCRIPTOR_SIZE}")
    for seg in route.segments:
        if len(seg) and (np.any(seg.k > _INT32_MAX) or not all(
            np.all(np.isfinite(getattr(seg, n))) for n in ("u", "v", "f", "g", "descriptors")
        )):
            raise ValueError("landmark fields must be finite numbers")
    return kind, size


# ----------------------------------------------------------------------------- text


def _f32(x: float) -> str:
    return np.format_float_positional(np.float32(x), unique=True, trim="0")


def _f64(x: float) -> str:
    return repr(float(x))


def _descriptor_text(e: np.ndarray) -> str:
    if e.dtype == np.uint8:
        return "".join("1" if b else "0" for b in np.unpackbits(e))
    return ", ".join(_f32(x) for x in e)


def _one_field(value: str, what: str) -> str:
    if value != value.strip() or "\t" in value or "\n" in value or "\r" in value:
        raise ValueError(
            f"{what}={value!r} cannot be written to a text map: no tabs, line breaks or "
            "leading/trailing spaces"
        )
    return value


def dumps_text(route: Route) -> str:
    """Return ``route`` in the text format (see module notes).

    Raises
    ------
    ValueError
        If the route cannot be read back as it is (a name with a line break, an image
        size out of range, mixed descriptor kinds).
    """
    kind, size = _check_route(route)
    lines = [
        f"Name:\t{_one_field(route.name, 'name')}",
        f"Scheme:\t{_one_field(route.scheme, 'scheme')}",
        f"Image size:\t{int(route.image_size[0])}, {int(route.image_size[1])}",
        f"Descriptor:\t{kind}, {size}",
        f"Segments:\t{len(route.segments)}",
    ]
    for si, seg in enumerate(route.segments):
        lines += [
            f"Segment {si}:",
            f"Initial turn and length:\t{_f64(seg.alpha)}, {_f64(seg.s)}\tα, s",
            f"Landmarks:\t{len(seg)}",
        ]
        for li in range(len(seg)):
            lines += [
                f"Landmark {li}:",
                f"Detections:\t{int(seg.k[li])}\tk",
                f"First position:\t{_f32(seg.u[li, 0])}, {_f32(seg.u[li, 1])}\tu",
                f"Last position:\t{_f32(seg.v[li, 0])}, {_f32(seg.v[li, 1])}\tv",
                f"First and last visible distance:\t{_f64(seg.f[li])}, {_f64(seg.g[li])}\tf, g",
                f"Descriptor:\t{_descriptor_text(seg.descriptors[li])}\te",
            ]
    body = "\n".join(lines) + "\n"
    crc = zlib.crc32(body.encode("utf-8"))
    return f"{_TITLE}\nFormat version:\t{FORMAT_VERSION}\nBody CRC-32:\t{crc:08x}\n{body}"


class _Lines:
    """Reads ``key: value`` lines with their numbers, for precise errors."""

    def __init__(self, lines: list[str], path: str, first_line: int = 0) -> None:
        self.lines = lines
        self.i = 0
        self.path = path
        self.first_line = first_line  # lines before these in the file, for messages

    def error(self, record: str, problem: str) -> MapFormatError:
        return MapFormatError(self.path, f"line {self.first_line + self.i} ({record})", problem)

    def left(self) -> int:
        """Lines not read yet."""
        return len(self.lines) - self.i

    def take(self, key: str, record: str) -> str:
        while self.i < len(self.lines) and not self.lines[self.i].strip():
            self.i += 1
        if self.i >= len(self.lines):
            raise MapFormatError(self.path, record, f"file ends before {key!r} (truncated?)")
        line = self.lines[self.i]
        self.i += 1
        name, sep, rest = line.partition(":")
        if name.strip() != key or not sep:
            raise self.error(record, f"expected {key!r}, found {line[:60]!r}")
        return rest.strip().split("\t")[0].strip()

    def numbers(self, key: str, record: str, count: int, kind: type = float) -> list:
        text = self.take(key, record)
        parts = [p.strip() for p in text.split(",")]
        try:
            values = [kind(p) for p in parts]
        except ValueError:
            raise self.error(
                record, f"{key!r} expects {count} {kind.__name__} value(s), got {text[:60]!r}"
            ) from None
        if len(values) != count:
            raise self.error(record, f"{key!r} expects {count} value(s), got {len(values)}")
        if kind is float and not all(np.isfinite(values)):
            raise self.error(record, f"{key!r} has a non-finite value {text[:60]!r}")
        return values

    def integer(self, key: str, record: str, low: int, high: int) -> int:
        (value,) = self.numbers(key, record, 1, int)
        if not low <= value <= high:
            raise self.error(record, f"{key!r} is {value}, which is not in {low}..{high}")
        return value

    def float32s(self, key: str, record: str, count: int) -> list:
        values = self.numbers(key, record, count)
        if any(abs(v) > _FLOAT32_MAX for v in values):
            raise self.error(record, f"{key!r} has a value beyond float32's range")
        return values


def _check_version(path: str, version: int) -> None:
    if version > FORMAT_VERSION:
        raise MapFormatError(
            path,
            "format version",
            f"written by format version {version}, but this exanav reads versions up to "
            f"{FORMAT_VERSION}; upgrade exanav to load it",
        )
    if version < 1:
        raise MapFormatError(path, "format version", f"version {version} is not valid")


def loads_text(text: str, path: str = "<text>") -> Route:
    """Parse the text format; ``path`` is used in error messages only.

    Raises
    ------
    MapFormatError
        If the text is damaged, is not a landmark map or is from a newer version.
    """
    head = f"{_TITLE}\nFormat version:\t"
    if not text.startswith(head):
        return _loads_text_v1(text, path)
    parts = text.split("\n", 3)
    match = _VERSION_LINE.fullmatch(parts[1])
    if match is None:
        raise MapFormatError(path, "line 2", f"damaged version line {parts[1][:60]!r}")
    version = int(match.group(1))
    _check_version(path, version)
    if version == 1:
        return _loads_text_v1(text, path)
    if len(parts) < 4:
        raise MapFormatError(path, "line 3", "file ends before the body (truncated?)")
    match = _CRC_LINE.fullmatch(parts[2])
    if match is None:
        raise MapFormatError(
            path, "line 3", f"expected 'Body CRC-32:<tab><8 lowercase hex digits>', got "
            f"{parts[2][:60]!r}"
        )
    try:
        body_bytes = parts[3].encode("utf-8")
    except UnicodeEncodeError as exc:
        raise MapFormatError(path, "body", f"not UTF-8 text ({exc.reason})") from None
    crc = zlib.crc32(body_bytes)
    if crc != int(match.group(1), 16):
        raise MapFormatError(
            path,
            "body",
            f"checksum mismatch: the {len(body_bytes)} bytes after line 3 have CRC-32 "
            f"{crc:08x}, line 3 records {match.group(1)}; the file is damaged or truncated "
            "(after a deliberate edit, put the new CRC on line 3)",
        )
    return _parse_text_body(_Lines(parts[3].split("\n"), path, first_line=3), path)


def _loads_text_v1(text: str, path: str) -> Route:
    """Version 1: no checksum; blank lines and any line ending are tolerated."""
    r = _Lines(text.splitlines(), path)
    while r.i < len(r.lines) and not r.lines[r.i].strip():
        r.i += 1
    if r.i >= len(r.lines) or r.lines[r.i].strip() != _TITLE:
        raise MapFormatError(path, "line 1", f"not an exanav landmark map (no {_TITLE!r} line)")
    r.i += 1
    (version,) = r.numbers("Format version", "header", 1, int)
    _check_version(path, version)
    if version != 1:
        raise MapFormatError(
            path, "header", f"damaged header: a version {version} map starts with exactly "
            f"{_TITLE!r}, 'Format version:<tab>{version}' and 'Body CRC-32:<tab><crc>'"
        )
    route = _parse_text_body(r, path)
    _warn_old_version(path, 1)
    return route


def _parse_text_body(r: _Lines, path: str) -> Route:
    """Parse from the ``Name`` line to the end."""
    name = r.take("Name", "header")
    scheme = r.take("Scheme", "header")
    width, height = r.numbers("Image size", "header", 2, int)
    if not (1 <= width <= MAX_IMAGE_SIDE and 1 <= height <= MAX_IMAGE_SIDE):
        raise r.error("header", f"image size {width}x{height} is not in 1..{MAX_IMAGE_SIDE} px")
    kind_text = r.take("Descriptor", "header")
    kind, _, size_text = (p.strip() for p in kind_text.partition(","))
    if (
        kind not in ("binary", "float32")
        or not (size_text.isascii() and size_text.isdigit())
        or not 1 <= int(size_text) <= MAX_DESCRIPTOR_SIZE
    ):
        raise r.error(
            "header", f"'Descriptor' must be 'binary, D' or 'float32, D' with D in "
            f"1..{MAX_DESCRIPTOR_SIZE}, got {kind_text[:60]!r}"
        )
    size = int(size_text)
    n_segments = r.integer("Segments", "header", 0, r.left() // _LINES_PER_SEGMENT)
    segments = [_parse_text_segment(r, path, si, kind, size) for si in range(n_segments)]
    rest = [line for line in r.lines[r.i :] if line.strip()]
    if rest:
        r.i += 1
        raise r.error("end", f"unexpected text after the last segment: {rest[0][:60]!r}")
    return Route(segments, scheme=scheme, image_size=(width, height), name=name)


def _parse_text_segment(r: _Lines, path: str, si: int, kind: str, size: int) -> Segment:
    seg_rec = f"segment {si}"
    if r.take(f"Segment {si}", seg_rec) != "":
        raise r.error(seg_rec, "unexpected text after the segment title")
    alpha, s = r.numbers("Initial turn and length", seg_rec, 2)
    # each landmark takes 6 lines: a count beyond what is left is damage, not a reason
    # to allocate
    n = r.integer("Landmarks", seg_rec, 0, r.left() // _LINES_PER_LANDMARK)
    desc = np.zeros((n, size), np.uint8 if kind == "binary" else np.float32)
    k = np.zeros(n, np.int32)
    u = np.zeros((n, 2), np.float32)
    v = np.zeros((n, 2), np.float32)
    f = np.zeros(n)
    g = np.zeros(n)
    for li in range(n):
        rec = f"segment {si}, landmark {li}"
        r.take(f"Landmark {li}", rec)
        k[li] = r.integer("Detections", rec, 1, _INT32_MAX)
        u[li] = r.float32s("First position", rec, 2)
        v[li] = r.float32s("Last position", rec, 2)
        f[li], g[li] = r.numbers("First and last visible distance", rec, 2)
        if not 0 <= f[li] <= g[li]:
            raise r.error(rec, f"needs 0 <= f <= g, got f={f[li]}, g={g[li]}")
        desc[li] = _text_descriptor(r, rec, kind, size)
    try:
        return Segment(alpha, s, desc, k, u, v, f, g)
    except ValueError as exc:
        raise MapFormatError(path, seg_rec, str(exc)) from None


def _text_descriptor(r: _Lines, rec: str, kind: str, size: int) -> np.ndarray:
    if kind == "binary":
        e = r.take("Descriptor", rec)
        if len(e) != 8 * size or set(e) - {"0", "1"}:
            raise r.error(
                rec, f"descriptor must be {8 * size} characters 0/1, got {len(e)} characters"
            )
        return np.packbits(np.frombuffer(e.encode(), np.uint8) - ord("0"))
    return np.asarray(r.float32s("Descriptor", rec, size), np.float32)


# --------------------------------------------------------------------------- binary


def dumps_binary(route: Route) -> bytes:
    """Return ``route`` in the binary format (see module notes).

    Raises
    ------
    ValueError
        If the route cannot be read back as it is (see :func:`dumps_text`).
    """
    kind, size = _check_route(route)
    header = json.dumps(
        {
            "name": route.name,
            "scheme": route.scheme,
            "image_size": [int(route.image_size[0]), int(route.image_size[1])],
            "descriptor": kind,
            "descriptor_size": int(size),
            "segments": len(route.segments),
        },
        separators=(",", ":"),
    ).encode()
    head = _MAGIC + _PREAMBLE.pack(FORMAT_VERSION, len(header)) + header
    crc = zlib.crc32(head)
    parts = [head, struct.pack("<I", crc)]
    for seg in route.segments:
        body = b"".join(
            [
                _SEG_HEAD.pack(seg.alpha, seg.s, len(seg)),
                seg.k.astype("<i4").tobytes(),
                seg.u.astype("<f4").tobytes(),
                seg.v.astype("<f4").tobytes(),
                seg.f.astype("<f8").tobytes(),
                seg.g.astype("<f8").tobytes(),
                seg.descriptors.astype("u1" if seg.binary else "<f4").tobytes(),
            ]
        )
        crc = zlib.crc32(body, crc)
        parts += [body, struct.pack("<I", crc)]
    return b"".join(parts)


def loads_binary(data: bytes, path: str = "<bytes>", *, checked: bool = False) -> Route:
    """Parse the binary format; ``path`` is used in error messages only.

    Parameters
    ----------
    data : bytes
    path : str
    checked : bool
        True when the caller has verified ``data`` against a checksum of its own (a hybrid
        map's manifest records each node file's CRC-32): a version 1 file is then read
        without the warning about its unchecked header.

    Raises
    ------
    MapFormatError
        If the bytes are damaged, truncated, not a map or from a newer version.
    """
    data = bytes(data)
    if data[: len(_MAGIC)] != _MAGIC:
        raise MapFormatError(path, "header", "not an exanav binary landmark map (bad magic)")
    pos = len(_MAGIC)
    if len(data) < pos + _PREAMBLE.size:
        raise MapFormatError(path, "header", "truncated before the format version")
    version, header_len = _PREAMBLE.unpack_from(data, pos)
    _check_version(path, version)
    pos += _PREAMBLE.size
    crc_bytes = 4 if version >= 2 else 0
    if header_len > _MAX_HEADER or pos + header_len + crc_bytes > len(data):
        raise MapFormatError(
            path, "header", f"header length {header_len} is damaged or the file is truncated "
            f"({len(data)} bytes)"
        )
    crc = 0
    if version >= 2:
        (crc,) = struct.unpack_from("<I", data, pos + header_len)
        if zlib.crc32(data[: pos + header_len]) != crc:
            raise MapFormatError(path, "header", "checksum mismatch: the header is damaged")
    header = _binary_header(data[pos : pos + header_len], path)
    pos += header_len + crc_bytes
    segments = []
    for si in range(header["segments"]):
        seg, pos, crc = _binary_segment(data, pos, path, si, header, crc if version >= 2 else None)
        segments.append(seg)
    if pos != len(data):
        raise MapFormatError(
            path, "end", f"{len(data) - pos} unexpected bytes after the last segment"
        )
    if version == 1 and not checked:
        _warn_old_version(path, 1)
    width, height = header["image_size"]
    return Route(segments, scheme=header["scheme"], image_size=(width, height),
                 name=header["name"])


def loads_strict_json(raw: bytes) -> Any:
    """Parse UTF-8 JSON refusing what a map file never holds: repeated keys, NaN, Infinity.

    Raises
    ------
    UnicodeDecodeError, ValueError, RecursionError
        As :func:`json.loads`, and ValueError naming a repeated key or a non-JSON constant.
    """
    return json.loads(raw.decode("utf-8"), object_pairs_hook=_no_duplicates,
                      parse_constant=_no_constants)


def _no_duplicates(pairs: list[tuple[str, Any]]) -> dict:
    out = {}
    for key, value in pairs:
        if key in out:
            raise ValueError(f"duplicate key {key!r}")
        out[key] = value
    return out


def _no_constants(token: str) -> None:
    raise ValueError(f"{token} is not a number JSON allows")


def _binary_header(raw: bytes, path: str) -> dict:
    """Parse and range-check the JSON header."""

    def bad(problem: str) -> MapFormatError:
        return MapFormatError(path, "header", problem)

    try:
        header = loads_strict_json(raw)
    except (UnicodeDecodeError, ValueError, RecursionError) as exc:
        raise bad(f"damaged JSON header ({exc})") from None
    if not isinstance(header, dict) or sorted(header) != sorted(_HEADER_KEYS):
        raise bad(f"the JSON header must be an object with exactly {', '.join(_HEADER_KEYS)}")

    def integer(value: Any, what: str, low: int, high: int) -> int:
        if isinstance(value, bool) or not isinstance(value, int) or not low <= value <= high:
            raise bad(f"{what} must be an integer in {low}..{high}, got {value!r}")
        return value

    size = header["image_size"]
    if not isinstance(size, list) or len(size) != 2:
        raise bad(f"image_size must be [width, height], got {size!r}")
    for what, key in (("name", "name"), ("scheme", "scheme")):
        if not isinstance(header[key], str):
            raise bad(f"{what} must be a string, got {header[key]!r}")
    if header["descriptor"] not in ("binary", "float32"):
        raise bad(f"descriptor must be 'binary' or 'float32', got {header['descriptor']!r}")
    return {
        "name": header["name"],
        "scheme": header["scheme"],
        "image_size": tuple(integer(v, w, 1, MAX_IMAGE_SIDE)
                            for v, w in zip(size, ("width", "height"), strict=True)),
        "descriptor": header["descriptor"],
        "descriptor_size": integer(header["descriptor_size"], "descriptor_size", 1,
                                   MAX_DESCRIPTOR_SIZE),
        "segments": integer(header["segments"], "segments", 0, _INT32_MAX),
    }


def _binary_segment(
    data: bytes, pos: int, path: str, si: int, header: dict, crc: int | None
) -> tuple[Segment, int, int | None]:
    """Read segment ``si`` at ``pos``; return it, the next position and the running CRC.

    ``crc`` is the CRC the segment's continues (version 2), or None (version 1: each
    segment's CRC stands alone).
    """
    rec = f"segment {si}"
    binary, size = header["descriptor"] == "binary", header["descriptor_size"]
    per_landmark = 4 + 8 + 8 + 8 + 8 + (size if binary else 4 * size)
    if len(data) < pos + _SEG_HEAD.size:
        raise MapFormatError(path, rec, f"truncated: file ends at byte {len(data)}")
    alpha, s, n = _SEG_HEAD.unpack_from(data, pos)
    end = pos + _SEG_HEAD.size + n * per_landmark
    if len(data) < end + 4:
        raise MapFormatError(
            path,
            rec,
            f"truncated: {n} landmarks need {end + 4 - pos} bytes, only "
            f"{max(len(data) - pos, 0)} left",
        )
    (stored,) = struct.unpack_from("<I", data, end)
    computed = zlib.crc32(data[pos:end], 0 if crc is None else crc)
    if computed != stored:
        raise MapFormatError(path, rec, "checksum mismatch: the segment's bytes are damaged")
    off = pos + _SEG_HEAD.size

    def column(dtype: str, count: int) -> np.ndarray:
        nonlocal off
        arr = np.frombuffer(data, dtype=dtype, count=count, offset=off)
        off += arr.nbytes
        return arr.astype(arr.dtype.newbyteorder("="))

    k, u, v = column("<i4", n), column("<f4", 2 * n), column("<f4", 2 * n)
    f, g = column("<f8", n), column("<f8", n)
    desc = column("u1" if binary else "<f4", n * size)
    if not all(np.all(np.isfinite(a)) for a in (u, v, desc)):
        raise MapFormatError(path, rec, "a landmark position or descriptor is not finite")
    try:
        seg = Segment(alpha, s, desc.reshape(n, size), k, u.reshape(n, 2), v.reshape(n, 2),
                      f, g)
    except ValueError as exc:
        raise MapFormatError(path, rec, str(exc)) from None
    return seg, end + 4, None if crc is None else stored


# ------------------------------------------------------------------------------ files


def _format_of(path: Path, fmt: str | None) -> str:
    if fmt is not None:
        if fmt not in ("text", "binary"):
            raise ValueError(f"format={fmt!r} must be 'text' or 'binary'")
        return fmt
    if path.suffix == TEXT_SUFFIX:
        return "text"
    if path.suffix == BINARY_SUFFIX:
        return "binary"
    raise ValueError(
        f"path={str(path)!r}: cannot tell the map format from the suffix {path.suffix!r}; "
        f"use {TEXT_SUFFIX} (text) or {BINARY_SUFFIX} (binary), or pass format="
    )


def save_map(
    route: Route,
    path: str | os.PathLike[str],
    *,
    format: str | None = None,
    mtime_ns: int | None = None,
) -> Path:
    """Write ``route`` atomically; the format follows the suffix unless ``format`` is given.

    ``mtime_ns`` sets the file's modification time (see
    :func:`exanav.maps.atomic.atomic_write_bytes`).

    Returns
    -------
    Path
        The written file.
    """
    target = Path(path)
    if _format_of(target, format) == "text":
        data = dumps_text(route).encode("utf-8")
    else:
        data = dumps_binary(route)
    return atomic_write_bytes(target, data, mtime_ns=mtime_ns)


def load_map(path: str | os.PathLike[str], *, format: str | None = None) -> Route:
    """Read a map file, detecting text or binary from its first bytes.

    Raises
    ------
    FileNotFoundError
        If the file does not exist.
    MapFormatError
        If the file is damaged or from a newer format version.
    """
    source = Path(path)
    return loads_map(source.read_bytes(), str(source), format=format)


def loads_map(data: bytes, path: str = "<bytes>", *, format: str | None = None) -> Route:
    """Parse a map file's bytes, text or binary (detected from the first bytes).

    Raises
    ------
    MapFormatError
        As :func:`load_map`; ``path`` names the file in messages.
    """
    fmt = format or ("binary" if bytes(data[: len(_MAGIC)]) == _MAGIC else "text")
    if fmt == "binary":
        return loads_binary(data, path)
    try:
        text = bytes(data).decode("utf-8")
    except UnicodeDecodeError as exc:
        raise MapFormatError(path, f"byte {exc.start}", "not UTF-8 text") from None
    return loads_text(text, path)
