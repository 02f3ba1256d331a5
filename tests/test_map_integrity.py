"""Landmark map files cannot silently lie: golden files read to fixed content, every
single-bit flip is caught, random damage is caught or harmless, and out-of-range counts
and sizes are one-line MapFormatErrors before anything is allocated."""

from __future__ import annotations

import json
import logging
import struct
import zlib
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from exanav.maps.io import (
    FORMAT_VERSION,
    MapFormatError,
    dumps_binary,
    dumps_text,
    load_map,
    loads_binary,
    loads_map,
    loads_text,
)
from exanav.maps.landmarks import Route, Segment

FIXTURES = Path(__file__).parent / "fixtures" / "maps"


def _expected(binary: bool = True) -> Route:
    """The content of the golden files, written out by hand."""
    if binary:
        d0 = np.array([[0x00, 0xFF, 0x0F, 0xA5], [0x81, 0x42, 0x24, 0x18]], np.uint8)
        d1 = np.array([[0x01, 0x02, 0x04, 0x08]], np.uint8)
    else:
        d0 = np.array([[0.5, -1.25, 3.0, 0.0], [1e-3, 2.0, -0.75, 8.5]], np.float32)
        d1 = np.array([[0.25, 0.125, -4.0, 1.5]], np.float32)
    s0 = Segment(0.0, 2.5, d0, [3, 7], [[10.5, 20.25], [300.0, 1.5]],
                 [[12.0, 30.5], [310.75, 2.0]], [0.0, 0.5], [1.25, 2.5])
    s1 = Segment(1.5707963267948966, 1.25, d1, [1], [[160.0, 120.0]], [[161.5, 119.0]],
                 [0.25], [0.25])
    s2 = Segment.empty(-0.5, 0.75, 4, binary)
    return Route([s0, s1, s2], scheme="star-brief" if binary else "sift",
                 image_size=(320, 240), name="golden")


# ------------------------------------------------------------------------- golden files


@pytest.mark.parametrize(
    ("name", "binary"),
    [("golden_v2.txt", True), ("golden_v2.lmap", True), ("golden_float_v2.txt", False),
     ("golden_float_v2.lmap", False)],
)
def test_golden_files_read_to_their_content_and_are_written_byte_for_byte(name, binary):
    route = load_map(FIXTURES / name)
    assert route.equals(_expected(binary))
    assert route.segments[0].descriptors.dtype == (np.uint8 if binary else np.float32)
    dump = dumps_text if name.endswith(".txt") else dumps_binary
    written = dump(_expected(binary))
    assert (written.encode() if isinstance(written, str) else written) == (
        FIXTURES / name
    ).read_bytes(), "the writer changed the format: bump FORMAT_VERSION and keep old files"


@pytest.mark.parametrize("name", ["golden_v1.txt", "golden_v1.lmap"])
def test_version_1_files_are_read_with_a_warning(name, caplog):
    with caplog.at_level(logging.WARNING, logger="exanav.maps.io"):
        route = load_map(FIXTURES / name)
    assert route.equals(_expected())
    (record,) = caplog.records
    assert name in record.getMessage() and "format version 1" in record.getMessage()
    assert f"version {FORMAT_VERSION}" in record.getMessage()
    caplog.clear()
    with caplog.at_level(logging.WARNING, logger="exanav.maps.io"):
        loads_binary((FIXTURES / "golden_v1.lmap").read_bytes(), "node", checked=True)
    assert not caplog.records  # a hybrid manifest's CRC already covers node files


def test_golden_text_looks_like_table_5_1():
    lines = (FIXTURES / "golden_v2.txt").read_text().splitlines()
    assert lines[:4] == ["exanav landmark map", "Format version:\t2",
                         f"Body CRC-32:\t{zlib.crc32(_body(lines)):08x}", "Name:\tgolden"]
    assert "First position:\t10.5, 20.25\tu" in lines
    assert "Descriptor:\t00000000111111110000111110100101\te" in lines


def _body(lines: list[str]) -> bytes:
    return ("\n".join(lines[3:]) + "\n").encode()


# ------------------------------------------------------------------------------ flips


def _flips(data: bytes):
    for i in range(len(data)):
        for bit in range(8):
            damaged = bytearray(data)
            damaged[i] ^= 1 << bit
            yield i, bit, bytes(damaged)


@pytest.mark.parametrize("name", ["golden_v2.lmap", "golden_float_v2.lmap"])
def test_every_single_bit_flip_of_a_binary_map_is_detected(name):
    data = (FIXTURES / name).read_bytes()
    missed = []
    for i, bit, damaged in _flips(data):
        try:
            loads_binary(damaged, "flip.lmap")
        except MapFormatError:
            continue
        missed.append((i, bit))
    assert missed == [], f"{len(missed)} flips of {8 * len(data)} loaded: {missed[:5]}"


@pytest.mark.parametrize("name", ["golden_v2.txt", "golden_float_v2.txt"])
def test_every_single_bit_flip_of_a_text_map_is_detected(name):
    data = (FIXTURES / name).read_bytes()
    expected = load_map(FIXTURES / name)
    missed = []
    for i, bit, damaged in _flips(data):
        try:
            route = loads_map(damaged, "flip.txt")
        except MapFormatError:
            continue
        if not route.equals(expected):
            missed.append((i, bit))
    assert missed == [], f"{len(missed)} flips changed the map silently: {missed[:5]}"


def _route(seed: int, binary: bool) -> Route:
    rng = np.random.default_rng(seed)
    segs = []
    for _ in range(int(rng.integers(0, 4))):
        n = int(rng.integers(0, 4))
        f = rng.random(n) * 3
        desc = (rng.integers(0, 256, (n, 32), dtype=np.uint8) if binary
                else rng.normal(size=(n, 8)).astype(np.float32))
        segs.append(Segment(float(rng.normal()), float(rng.random() * 5), desc,
                            rng.integers(1, 50, n), rng.random((n, 2)) * 320,
                            rng.random((n, 2)) * 240, f, f + rng.random(n)))
    return Route(segs, scheme="star-brief", image_size=(320, 240), name=f"r{seed}")


_damage = st.lists(st.tuples(st.integers(0, 10**6), st.integers(1, 255)), min_size=1,
                   max_size=6)


@settings(max_examples=1500, deadline=None)
@given(seed=st.integers(0, 2**16), binary=st.booleans(), text=st.booleans(), damage=_damage)
def test_random_damage_is_detected_or_harmless(seed, binary, text, damage):
    route = _route(seed, binary)
    data = bytearray(dumps_text(route).encode() if text else dumps_binary(route))
    for pos, mask in damage:
        data[pos % len(data)] ^= mask
    try:
        loaded = loads_map(bytes(data), "damaged")
    except MapFormatError:
        return
    assert loaded.equals(route)


@settings(max_examples=300, deadline=None)
@given(seed=st.integers(0, 2**16), text=st.booleans(), cut=st.integers(0, 10**6))
def test_truncation_is_detected(seed, text, cut):
    data = dumps_text(_route(seed, True)).encode() if text else dumps_binary(_route(seed, True))
    cut %= len(data)
    with pytest.raises(MapFormatError):
        loads_map(data[:cut], "cut")


# ------------------------------------------------------------------------------ ranges


def _seal_text(lines: list[str]) -> str:
    """Put a correct CRC on line 3, as a deliberate edit would."""
    lines = list(lines)
    lines[2] = f"Body CRC-32:\t{zlib.crc32(_body(lines)):08x}"
    return "\n".join(lines) + "\n"


def _edit_text(key: str, value: str, occurrence: int = 0) -> str:
    lines = (FIXTURES / "golden_v2.txt").read_text().splitlines()
    at = [i for i, line in enumerate(lines) if line.startswith(f"{key}:\t")][occurrence]
    rest = lines[at].split("\t")[2:]
    lines[at] = "\t".join([f"{key}:", value, *rest])
    return _seal_text(lines)


@pytest.mark.parametrize(
    ("key", "value", "match"),
    [
        ("Landmarks", "99999999999", r"'Landmarks' is 99999999999, which is not in 0\.\.\d+"),
        ("Segments", "99999999999", r"'Segments' is 99999999999"),
        ("Landmarks", "-1", "not in 0"),
        ("Image size", "0, 240", "image size 0x240 is not in 1..65536"),
        ("Image size", "-320, 240", "image size -320x240"),
        ("Image size", "320, 99999999", "not in 1..65536"),
        ("Descriptor", "binary, 99999999", "D in 1..4096"),
        ("Descriptor", "binary, 0", "D in 1..4096"),
        ("Detections", "99999999999", "'Detections' is 99999999999"),
        ("Detections", "0", "'Detections' is 0"),
        ("First position", "1e300, 2", "beyond float32"),
        ("First position", "nan, 2", "non-finite"),
        ("First and last visible distance", "2.0, 1.0", "0 <= f <= g"),
        ("Initial turn and length", "0.0, -1", "s >= 0"),
        ("Initial turn and length", "inf, 1", "non-finite"),
    ],
)
def test_out_of_range_text_fields_are_one_line_errors(key, value, match):
    with pytest.raises(MapFormatError, match=match) as info:
        loads_text(_edit_text(key, value), "edited.txt")
    assert "\n" not in str(info.value) and str(info.value).startswith("map file edited.txt: ")


def _seal_binary(header: dict, segments: list[bytes]) -> bytes:
    raw = json.dumps(header).encode()
    head = b"EXNVLMAP" + struct.pack("<HI", FORMAT_VERSION, len(raw)) + raw
    crc = zlib.crc32(head)
    out = [head, struct.pack("<I", crc)]
    for body in segments:
        crc = zlib.crc32(body, crc)
        out += [body, struct.pack("<I", crc)]
    return b"".join(out)


_HEADER = {"name": "x", "scheme": "star-brief", "image_size": [320, 240],
           "descriptor": "binary", "descriptor_size": 4, "segments": 0}


@pytest.mark.parametrize(
    ("change", "match"),
    [
        ({"image_size": [0, 240]}, r"width must be an integer in 1\.\.65536, got 0"),
        ({"image_size": [-320, 240]}, "got -320"),
        ({"image_size": [320, True]}, "height must be an integer"),
        ({"image_size": [320]}, "must be"),
        ({"descriptor_size": 10**9}, "descriptor_size must be"),
        ({"descriptor": "orb"}, "descriptor must be"),
        ({"segments": 10**12}, "segments must be an integer"),
        ({"segments": 3}, "segment 0: truncated"),
        ({"name": 5}, "name must be a string"),
        ({"extra": 1}, "exactly"),
    ],
)
def test_out_of_range_binary_headers_are_one_line_errors(change, match):
    with pytest.raises(MapFormatError, match=match):
        loads_binary(_seal_binary({**_HEADER, **change}, []), "h.lmap")


def test_binary_landmark_count_beyond_the_file_is_refused_before_allocating():
    body = struct.pack("<ddI", 0.0, 1.0, 2**32 - 1)
    with pytest.raises(MapFormatError, match="truncated: 4294967295 landmarks need"):
        loads_binary(_seal_binary({**_HEADER, "segments": 1}, [body]), "n.lmap")


def test_binary_non_finite_positions_are_refused():
    route = _expected()
    route.segments[1].u[0, 0] = np.inf
    with pytest.raises(ValueError, match="finite"):
        dumps_binary(route)
    seg = route.segments[1]
    body = b"".join([struct.pack("<ddI", seg.alpha, seg.s, 1), seg.k.astype("<i4").tobytes(),
                     seg.u.astype("<f4").tobytes(), seg.v.astype("<f4").tobytes(),
                     seg.f.tobytes(), seg.g.tobytes(), seg.descriptors.tobytes()])
    with pytest.raises(MapFormatError, match="segment 0: a landmark position"):
        loads_binary(_seal_binary({**_HEADER, "segments": 1}, [body]), "inf.lmap")


def test_writers_refuse_what_readers_would_refuse():
    route = _expected()
    for bad in ((0, 240), (320, -1), (70000, 240)):
        route.image_size = bad
        for dump in (dumps_text, dumps_binary):
            with pytest.raises(ValueError, match="image_size"):
                dump(route)
    route.image_size = (320, 240)
    route.name = "two\nlines"
    with pytest.raises(ValueError, match="name='two\\\\nlines' cannot be written"):
        dumps_text(route)
    assert loads_binary(dumps_binary(route)).name == "two\nlines"  # JSON carries any text
