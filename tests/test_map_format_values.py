"""Exact errors and bytes of the landmark map formats (maps/io.py) at every boundary.

The round trips, golden files and bit flips are in test_maps_io.py and
test_map_integrity.py. Here each damaged or out-of-range file is built by hand, one byte
or one line from a valid one, and the whole one-line message is compared: the error type
(always :class:`MapFormatError`, never a ``struct.error`` or ``IndexError``), the record
it names and the problem. Ranges are probed on both sides of each bound.
"""

from __future__ import annotations

import json
import logging
import struct
import zlib
from pathlib import Path

import numpy as np
import pytest

from exanav.maps.io import (
    BINARY_SUFFIX,
    FORMAT_VERSION,
    MAX_DESCRIPTOR_SIZE,
    MAX_IMAGE_SIDE,
    TEXT_SUFFIX,
    MapFormatError,
    dumps_binary,
    dumps_text,
    load_map,
    loads_binary,
    loads_map,
    loads_text,
    save_map,
)
from exanav.maps.landmarks import Route, Segment

FIXTURES = Path(__file__).parent / "fixtures" / "maps"
TITLE = "exanav landmark map"
INT32_MAX = 2**31 - 1


def test_format_constants():
    assert (FORMAT_VERSION, TEXT_SUFFIX, BINARY_SUFFIX) == (2, ".txt", ".lmap")
    assert (MAX_IMAGE_SIDE, MAX_DESCRIPTOR_SIZE) == (65536, 4096)


def test_map_format_error_fields_and_message():
    exc = MapFormatError(Path("a/b.lmap"), "segment 3", "truncated")
    assert (exc.path, exc.record, exc.problem) == ("a/b.lmap", "segment 3", "truncated")
    assert str(exc) == "map file a/b.lmap: segment 3: truncated"
    assert isinstance(exc, ValueError)


def message(call, *args, **kwargs) -> str:
    with pytest.raises(MapFormatError) as info:
        call(*args, **kwargs)
    return str(info.value)


# --------------------------------------------------------------------- binary builders


def one_landmark_segment(binary: bool = True, size: int = 4, k: int = 3) -> Segment:
    desc = (np.arange(size, dtype=np.uint8)[None] if binary
            else np.linspace(-1, 1, size, dtype=np.float32)[None])
    return Segment(0.25, 1.5, desc, [k], [[10.0, 20.0]], [[11.0, 21.0]], [0.5], [1.0])


def segment_bytes(seg: Segment, n: int | None = None) -> bytes:
    return b"".join([
        struct.pack("<ddI", seg.alpha, seg.s, len(seg) if n is None else n),
        seg.k.astype("<i4").tobytes(), seg.u.astype("<f4").tobytes(),
        seg.v.astype("<f4").tobytes(), seg.f.astype("<f8").tobytes(),
        seg.g.astype("<f8").tobytes(),
        seg.descriptors.astype("u1" if seg.binary else "<f4").tobytes(),
    ])  # fmt: skip


HEADER = {"name": "m", "scheme": "star-brief", "image_size": [320, 240],
          "descriptor": "binary", "descriptor_size": 4, "segments": 0}


def binary_file(header=None, segments=(), *, version=2, header_len=None,
                crc_ok=True) -> bytes:
    """A binary map with correct CRCs (unless told) around any header and segment bytes."""
    raw = header if isinstance(header, bytes) else json.dumps(
        {**HEADER, **(header or {})}, separators=(",", ":")).encode()
    head = b"EXNVLMAP" + struct.pack("<HI", version, len(raw) if header_len is None
                                     else header_len) + raw
    parts = [head]
    crc = zlib.crc32(head)
    if version >= 2:
        parts.append(struct.pack("<I", crc if crc_ok else crc ^ 1))
    for body in segments:
        crc = zlib.crc32(body, crc if version >= 2 else 0)
        parts += [body, struct.pack("<I", crc)]
    return b"".join(parts)


# --------------------------------------------------------------------- binary: preamble


def test_bad_magic():
    assert message(loads_binary, b"EXNVLMAQ" + bytes(20), "p") == (
        "map file p: header: not an exanav binary landmark map (bad magic)"
    )
    assert message(loads_binary, b"", "p").endswith("(bad magic)")


def test_default_path_in_messages():
    assert message(loads_binary, b"x").startswith("map file <bytes>: header: ")
    assert message(loads_text, "x").startswith("map file <text>: line 1: ")
    assert message(loads_map, b"x").startswith("map file <bytes>: line 1: ")


def test_preamble_cut_short():
    data = binary_file()
    for cut in range(8, 14):
        assert message(loads_binary, data[:cut], "p") == (
            "map file p: header: truncated before the format version"
        )


@pytest.mark.parametrize(("version", "problem"), [
    (0, "format version: version 0 is not valid"),
    (3, "format version: written by format version 3, but this exanav reads versions up "
        "to 2; upgrade exanav to load it"),
    (65535, "format version: written by format version 65535, but this exanav reads "
            "versions up to 2; upgrade exanav to load it"),
])
def test_binary_versions_out_of_range(version, problem):
    assert message(loads_binary, binary_file(version=version), "p") == f"map file p: {problem}"


def test_versions_one_and_two_are_read():
    assert loads_binary(binary_file(version=2), "p").segments == []
    assert loads_binary(binary_file(version=1), "p", checked=True).segments == []


def test_header_cut_before_its_crc_is_a_map_format_error():
    data = binary_file()
    header_len = len(data) - 18
    # every cut between the preamble and the end of the CRC: never a struct.error
    for cut in range(14, len(data)):
        assert message(loads_binary, data[:cut], "p") == (
            f"map file p: header: header length {header_len} is damaged or the file is "
            f"truncated ({cut} bytes)"
        )
    assert loads_binary(data).name == "m"


def test_version_1_header_has_no_crc():
    data = binary_file(version=1)
    assert loads_binary(data, checked=True).name == "m"
    assert message(loads_binary, data[:-1], "p").startswith(
        "map file p: header: header length "
    )


def test_header_length_bound():
    # 65536 bytes is the largest header: it is read (and fails its checksum here)
    data = b"EXNVLMAP" + struct.pack("<HI", 2, 1 << 16) + bytes((1 << 16) + 4)
    assert message(loads_binary, data, "p") == (
        "map file p: header: checksum mismatch: the header is damaged"
    )
    data = b"EXNVLMAP" + struct.pack("<HI", 2, (1 << 16) + 1) + bytes((1 << 16) + 5)
    assert message(loads_binary, data, "p") == (
        f"map file p: header: header length {(1 << 16) + 1} is damaged or the file is "
        f"truncated ({len(data)} bytes)"
    )


def test_header_checksum_covers_magic_version_length_and_json():
    assert message(loads_binary, binary_file(crc_ok=False), "p") == (
        "map file p: header: checksum mismatch: the header is damaged"
    )


# ------------------------------------------------------------------------ binary: JSON


@pytest.mark.parametrize(("raw", "problem"), [
    (b'{"name":"a","name":"b"}', "damaged JSON header (duplicate key 'name')"),
    (b"NaN", "damaged JSON header (NaN is not a number JSON allows)"),
    (b"[Infinity]", "damaged JSON header (Infinity is not a number JSON allows)"),
    (b"[1, 2]", "the JSON header must be an object with exactly name, scheme, image_size, "
                "descriptor, descriptor_size, segments"),
    (b"{}", "the JSON header must be an object with exactly name, scheme, image_size, "
            "descriptor, descriptor_size, segments"),
])
def test_damaged_json_headers(raw, problem):
    assert message(loads_binary, binary_file(raw), "p") == f"map file p: header: {problem}"


def test_json_that_is_not_utf8_or_not_json():
    assert message(loads_binary, binary_file(b"\xff{}"), "p").startswith(
        "map file p: header: damaged JSON header ('utf-8' codec can't decode byte 0xff"
    )
    assert message(loads_binary, binary_file(b"{"), "p").startswith(
        "map file p: header: damaged JSON header (Expecting property name"
    )
    deep = b"[" * 100_000 + b"]" * 100_000
    assert message(loads_binary, binary_file(deep[: 1 << 16]), "p").startswith(
        "map file p: header: damaged JSON header ("
    )


@pytest.mark.parametrize(("change", "problem"), [
    ({"image_size": 5}, "image_size must be [width, height], got 5"),
    ({"image_size": [320, 240, 3]}, "image_size must be [width, height], got [320, 240, 3]"),
    ({"image_size": [0, 240]}, "width must be an integer in 1..65536, got 0"),
    ({"image_size": [65537, 240]}, "width must be an integer in 1..65536, got 65537"),
    ({"image_size": [320, 0]}, "height must be an integer in 1..65536, got 0"),
    ({"image_size": [320, 65537]}, "height must be an integer in 1..65536, got 65537"),
    ({"image_size": [320.0, 240]}, "width must be an integer in 1..65536, got 320.0"),
    ({"image_size": [True, 240]}, "width must be an integer in 1..65536, got True"),
    ({"name": 5}, "name must be a string, got 5"),
    ({"scheme": None}, "scheme must be a string, got None"),
    ({"descriptor": "orb"}, "descriptor must be 'binary' or 'float32', got 'orb'"),
    ({"descriptor_size": 0}, "descriptor_size must be an integer in 1..4096, got 0"),
    ({"descriptor_size": 4097}, "descriptor_size must be an integer in 1..4096, got 4097"),
    ({"segments": -1}, "segments must be an integer in 0..2147483647, got -1"),
    ({"segments": 2**31}, "segments must be an integer in 0..2147483647, got 2147483648"),
    ({"segments": False}, "segments must be an integer in 0..2147483647, got False"),
    ({"segments": "1"}, "segments must be an integer in 0..2147483647, got '1'"),
])
def test_header_fields_out_of_range(change, problem):
    assert message(loads_binary, binary_file(change), "p") == f"map file p: header: {problem}"


@pytest.mark.parametrize("change", [
    {"image_size": [1, 1]}, {"image_size": [65536, 65536]}, {"descriptor_size": 1},
    {"descriptor_size": 4096}, {"descriptor": "float32"},
])
def test_header_fields_at_their_bounds_are_read(change):
    route = loads_binary(binary_file(change), "p")
    assert tuple(route.image_size) == tuple(change.get("image_size", (320, 240)))


def test_header_fields_reach_the_route():
    route = loads_binary(binary_file({"name": "corridor", "scheme": "sift",
                                      "image_size": [640, 480]}), "p")
    assert (route.name, route.scheme, tuple(route.image_size)) == ("corridor", "sift",
                                                                   (640, 480))


def test_segment_count_is_bounded_by_the_file():
    # a count of 2^31 - 1 is in range but the file ends at once: the first segment fails
    data = binary_file({"segments": INT32_MAX})
    assert message(loads_binary, data, "p") == (
        f"map file p: segment 0: truncated: file ends at byte {len(data)}"
    )


# -------------------------------------------------------------------- binary: segments


@pytest.mark.parametrize(("binary", "size", "per_landmark"), [
    (True, 4, 4 + 8 + 8 + 8 + 8 + 4), (False, 3, 4 + 8 + 8 + 8 + 8 + 12)
])
def test_segment_sizes_are_exact(binary, size, per_landmark):
    seg = one_landmark_segment(binary, size)
    body = segment_bytes(seg)
    assert len(body) == 20 + per_landmark
    header = {"segments": 1, "descriptor": "binary" if binary else "float32",
              "descriptor_size": size}
    data = binary_file(header, [body])
    route = loads_binary(data, "p")
    assert route.segments[0].equals(seg)
    assert route.segments[0].descriptors.dtype == (np.uint8 if binary else np.float32)
    # one byte short anywhere in the segment or its CRC
    start = len(data) - len(body) - 4
    for cut in range(start, start + 20):
        assert message(loads_binary, data[:cut], "p") == (
            f"map file p: segment 0: truncated: file ends at byte {cut}"
        )
    for cut in range(start + 20, len(data)):
        assert message(loads_binary, data[:cut], "p") == (
            f"map file p: segment 0: truncated: 1 landmarks need {len(body) + 4} bytes, "
            f"only {cut - start} left"
        )


def test_empty_segment_needs_its_head_and_crc():
    body = struct.pack("<ddI", 0.0, 1.0, 0)
    data = binary_file({"segments": 1}, [body])
    assert loads_binary(data, "p").segments[0].s == 1.0
    assert message(loads_binary, data[:-1], "p") == (
        "map file p: segment 0: truncated: 0 landmarks need 24 bytes, only 23 left"
    )


def test_landmark_count_beyond_the_file():
    body = struct.pack("<ddI", 0.0, 1.0, 2**32 - 1)
    data = binary_file({"segments": 1}, [body])
    assert message(loads_binary, data, "p") == (
        f"map file p: segment 0: truncated: 4294967295 landmarks need "
        f"{20 + (2**32 - 1) * 40 + 4} bytes, only 24 left"
    )


def test_segment_checksum_mismatch_names_the_segment():
    seg = one_landmark_segment()
    data = bytearray(binary_file({"segments": 2}, [segment_bytes(seg), segment_bytes(seg)]))
    data[-10] ^= 0x01
    assert message(loads_binary, bytes(data), "p") == (
        "map file p: segment 1: checksum mismatch: the segment's bytes are damaged"
    )


def test_segment_crcs_chain_in_version_2_and_stand_alone_in_version_1():
    seg = segment_bytes(one_landmark_segment())
    v2 = binary_file({"segments": 2}, [seg, seg])
    v1 = binary_file({"segments": 2}, [seg, seg], version=1)
    head = v2[: len(v2) - 2 * (len(seg) + 4) - 4]
    # the chain runs over the header and each segment's bytes, not over the CRCs
    assert v2[-4:] == struct.pack("<I", zlib.crc32(head + seg + seg))
    assert v1[-4:] == struct.pack("<I", zlib.crc32(seg))
    assert loads_binary(v2).segments[1].equals(one_landmark_segment())
    assert loads_binary(v1, checked=True).segments[1].equals(one_landmark_segment())
    # a version 1 file whose segment CRC chains like version 2 is refused
    chained = binary_file({"segments": 1}, [seg], version=2)
    fake_v1 = chained[:8] + struct.pack("<H", 1) + chained[10:]
    head_len = len(chained) - 4 - len(seg) - 4
    fake_v1 = fake_v1[:head_len] + fake_v1[head_len + 4:]  # drop the header CRC
    assert message(loads_binary, fake_v1, "p", checked=True) == (
        "map file p: segment 0: checksum mismatch: the segment's bytes are damaged"
    )


@pytest.mark.parametrize("field", ["u", "v", "descriptors"])
def test_non_finite_landmark_fields(field):
    seg = one_landmark_segment(binary=False, size=2)
    getattr(seg, field)[0, 0] = np.nan
    data = binary_file({"segments": 1, "descriptor": "float32", "descriptor_size": 2},
                       [segment_bytes(seg)])
    assert message(loads_binary, data, "p") == (
        "map file p: segment 0: a landmark position or descriptor is not finite"
    )


def test_invalid_segment_values_name_the_segment():
    seg = one_landmark_segment()
    body = bytearray(segment_bytes(seg))
    body[20:24] = struct.pack("<i", 0)  # k = 0
    data = binary_file({"segments": 1}, [bytes(body)])
    assert message(loads_binary, data, "p") == (
        "map file p: segment 0: landmarks need k >= 1 and 0 <= f <= g"
    )
    body = struct.pack("<ddI", 0.0, -1.0, 0)
    assert message(loads_binary, binary_file({"segments": 1}, [body]), "p") == (
        "map file p: segment 0: alpha=0.0, s=-1.0: both finite and s >= 0"
    )


def test_bytes_after_the_last_segment():
    seg = segment_bytes(one_landmark_segment())
    data = binary_file({"segments": 1}, [seg])
    assert message(loads_binary, data + b"\x00\x00\x00", "p") == (
        "map file p: end: 3 unexpected bytes after the last segment"
    )
    assert message(loads_binary, binary_file() + b"x", "p") == (
        "map file p: end: 1 unexpected bytes after the last segment"
    )


def test_binary_fields_keep_their_values():
    seg = Segment(-0.75, 3.25, np.array([[1, 2, 3, 250]], np.uint8), [INT32_MAX],
                  [[1.5, -2.5]], [[319.75, 0.125]], [0.0], [7.5])
    route = Route([seg], scheme="s", image_size=(320, 240), name="n")
    back = loads_binary(dumps_binary(route)).segments[0]
    assert (back.alpha, back.s) == (-0.75, 3.25)
    assert back.k.tolist() == [INT32_MAX] and back.k.dtype == np.int32
    assert back.u.tolist() == [[1.5, -2.5]] and back.v.tolist() == [[319.75, 0.125]]
    assert (back.f.tolist(), back.g.tolist()) == ([0.0], [7.5])
    assert back.descriptors.tolist() == [[1, 2, 3, 250]]
    assert all(a.dtype.byteorder in "=|" for a in (back.k, back.u, back.f, back.descriptors))


# ------------------------------------------------------------------- version 1 warnings


WARNING = ("map file {path} is format version 1, whose header has no checksum: it was "
           "read, but damage to it could go unnoticed; save the map again (teach it again, "
           "or exanav.maps.io.save_map(exanav.maps.io.load_map(path), path)) to write version 2")


@pytest.mark.parametrize("name", ["golden_v1.txt", "golden_v1.lmap"])
def test_version_1_warning_text(name, caplog):
    path = FIXTURES / name
    with caplog.at_level(logging.WARNING, logger="exanav.maps.io"):
        load_map(path)
    assert [r.getMessage() for r in caplog.records] == [WARNING.format(path=path)]
    assert caplog.records[0].levelno == logging.WARNING


def test_checked_version_1_binary_and_version_2_files_do_not_warn(caplog):
    with caplog.at_level(logging.WARNING, logger="exanav.maps.io"):
        loads_binary(binary_file(version=1), "p", checked=True)
        load_map(FIXTURES / "golden_v2.lmap")
        load_map(FIXTURES / "golden_v2.txt")
    assert caplog.records == []
    with caplog.at_level(logging.WARNING, logger="exanav.maps.io"):
        loads_binary(binary_file(version=1), "p")
    assert [r.getMessage() for r in caplog.records] == [WARNING.format(path="p")]


# --------------------------------------------------------------------------- text


def seal(body_lines: list[str], version: int = 2) -> str:
    body = "\n".join(body_lines) + "\n"
    crc = zlib.crc32(body.encode("utf-8"))
    return f"{TITLE}\nFormat version:\t{version}\nBody CRC-32:\t{crc:08x}\n{body}"


def golden_body() -> list[str]:
    return (FIXTURES / "golden_v2.txt").read_text(encoding="utf-8").splitlines()[3:]


def edited(line_index: int, new: str | None) -> str:
    """The golden body with body line ``line_index`` replaced (or removed), sealed."""
    lines = golden_body()
    if new is None:
        del lines[line_index]
    else:
        lines[line_index] = new
    return seal(lines)


def test_golden_body_layout():
    # file line = body index + 4; these are the lines the cases below edit
    body = golden_body()
    assert body[0] == "Name:\tgolden" and body[1] == "Scheme:\tstar-brief"
    assert body[2] == "Image size:\t320, 240" and body[3] == "Descriptor:\tbinary, 4"
    assert body[4] == "Segments:\t3" and body[5] == "Segment 0:"
    assert body[7] == "Landmarks:\t2" and body[9] == "Detections:\t3\tk"
    assert body[10].startswith("First position:\t10.5, 20.25")
    assert body[12].startswith("First and last visible distance:\t0.0, 1.25")
    assert body[13].startswith("Descriptor:\t0000")


def test_sealed_golden_body_is_the_golden_file():
    assert seal(golden_body()) == (FIXTURES / "golden_v2.txt").read_text(encoding="utf-8")


@pytest.mark.parametrize(("index", "new", "problem"), [
    (1, "Schema:\tstar-brief", "line 5 (header): expected 'Scheme', found 'Schema:\\tstar-brief'"),
    (1, "Scheme\tstar-brief", "line 5 (header): expected 'Scheme', found 'Scheme\\tstar-brief'"),
    (1, "Scheme " + "x" * 80, "line 5 (header): expected 'Scheme', found 'Scheme "
     + "x" * 53 + "'"),
    (2, "Image size:\t320", "line 6 (header): 'Image size' expects 2 value(s), got 1"),
    (2, "Image size:\t320, 240, 3", "line 6 (header): 'Image size' expects 2 value(s), got 3"),
    (2, "Image size:\t320, abc", "line 6 (header): 'Image size' expects 2 int value(s), got "
     "'320, abc'"),
    (2, "Image size:\t0, 240", "line 6 (header): image size 0x240 is not in 1..65536 px"),
    (2, "Image size:\t320, 65537", "line 6 (header): image size 320x65537 is not in "
     "1..65536 px"),
    (3, "Descriptor:\torb, 4", "line 7 (header): 'Descriptor' must be 'binary, D' or "
     "'float32, D' with D in 1..4096, got 'orb, 4'"),
    (3, "Descriptor:\tbinary, 0", "line 7 (header): 'Descriptor' must be 'binary, D' or "
     "'float32, D' with D in 1..4096, got 'binary, 0'"),
    (3, "Descriptor:\tbinary, 4097", "line 7 (header): 'Descriptor' must be 'binary, D' or "
     "'float32, D' with D in 1..4096, got 'binary, 4097'"),
    (3, "Descriptor:\tbinary, \u0664", "line 7 (header): 'Descriptor' must be 'binary, D' or "
     "'float32, D' with D in 1..4096, got 'binary, \u0664'"),
    (3, "Descriptor:\tbinary, -4", "line 7 (header): 'Descriptor' must be 'binary, D' or "
     "'float32, D' with D in 1..4096, got 'binary, -4'"),
    (4, "Segments:\t-1", "line 8 (header): 'Segments' is -1, which is not in 0..9"),
    (4, "Segments:\t10", "line 8 (header): 'Segments' is 10, which is not in 0..9"),
    (5, "Segment 0: x", "line 9 (segment 0): unexpected text after the segment title"),
    (5, "Segment 1:", "line 9 (segment 0): expected 'Segment 0', found 'Segment 1:'"),
    (6, "Initial turn and length:\t0.0, -1.0", "segment 0: alpha=0.0, s=-1.0: both finite "
     "and s >= 0"),
    (6, "Initial turn and length:\tinf, 1.0", "line 10 (segment 0): 'Initial turn and "
     "length' has a non-finite value 'inf, 1.0'"),
    (7, "Landmarks:\t99", "line 11 (segment 0): 'Landmarks' is 99, which is not in 0..4"),
    (8, "Landmark 1:", "line 12 (segment 0, landmark 0): expected 'Landmark 0', found "
     "'Landmark 1:'"),
    (9, "Detections:\t0\tk", "line 13 (segment 0, landmark 0): 'Detections' is 0, which is "
     "not in 1..2147483647"),
    (9, "Detections:\t2147483648\tk", "line 13 (segment 0, landmark 0): 'Detections' is "
     "2147483648, which is not in 1..2147483647"),
    (9, "Detections:\t1.5\tk", "line 13 (segment 0, landmark 0): 'Detections' expects 1 int "
     "value(s), got '1.5'"),
    (10, "First position:\t1e39, 2\tu", "line 14 (segment 0, landmark 0): 'First position' "
     "has a value beyond float32's range"),
    (10, "First position:\t2, -1e39\tu", "line 14 (segment 0, landmark 0): 'First position' "
     "has a value beyond float32's range"),
    (10, "First position:\tnan, 2\tu", "line 14 (segment 0, landmark 0): 'First position' "
     "has a non-finite value 'nan, 2'"),
    (12, "First and last visible distance:\t2.0, 1.0", "line 16 (segment 0, landmark 0): "
     "needs 0 <= f <= g, got f=2.0, g=1.0"),
    (12, "First and last visible distance:\t-0.5, 1.0", "line 16 (segment 0, landmark 0): "
     "needs 0 <= f <= g, got f=-0.5, g=1.0"),
    (12, "First and last visible distance:\t0.5, inf", "line 16 (segment 0, landmark 0): "
     "'First and last visible distance' has a non-finite value '0.5, inf'"),
    (13, "Descriptor:\t" + "0" * 31, "line 17 (segment 0, landmark 0): descriptor must be 32 "
     "characters 0/1, got 31 characters"),
    (13, "Descriptor:\t" + "0" * 33, "line 17 (segment 0, landmark 0): descriptor must be 32 "
     "characters 0/1, got 33 characters"),
    (13, "Descriptor:\t" + "0" * 31 + "2", "line 17 (segment 0, landmark 0): descriptor must "
     "be 32 characters 0/1, got 32 characters"),
    (0, "Name golden", "line 4 (header): expected 'Name', found 'Name golden'"),
    (3, "Descriptr:\tbinary, 4", "line 7 (header): expected 'Descriptor', found "
     "'Descriptr:\\tbinary, 4'"),
    (13, "Descripter:\t" + "0" * 32, "line 17 (segment 0, landmark 0): expected "
     "'Descriptor', found 'Descripter:\\t" + "0" * 32 + "'"),
])
def test_text_errors_name_line_record_and_problem(index, new, problem):
    assert message(loads_text, edited(index, new), "t.txt") == f"map file t.txt: {problem}"


@pytest.mark.parametrize(("index", "new"), [
    (2, "Image size:\t1, 1"),
    (2, "Image size:\t65536, 65536"),
    (9, "Detections:\t2147483647\tk"),
    (10, "First position:\t3.4028234663852886e38, -3.4028234663852886e38\tu"),
    (12, "First and last visible distance:\t1.25, 1.25"),
])
def test_text_fields_at_their_bounds_are_read(index, new):
    route = loads_text(edited(index, new), "t.txt")
    assert len(route.segments) == 3


def test_text_field_values_are_read():
    route = loads_text(edited(9, "Detections:\t2147483647\tk"), "t.txt")
    assert route.segments[0].k.tolist() == [INT32_MAX, 7]
    route = loads_text(edited(2, "Image size:\t640, 480"))
    assert tuple(route.image_size) == (640, 480)
    assert (route.name, route.scheme) == ("golden", "star-brief")


def test_descriptor_size_4096_is_read():
    route = Route([], scheme="s", image_size=(320, 240), name="big")
    text = dumps_text(route).replace("Descriptor:\tbinary, 32", "Descriptor:\tbinary, 4096")
    lines = text.splitlines()[3:]
    assert loads_text(seal(lines)).segments == []


def test_float_descriptors_in_text():
    seg = one_landmark_segment(binary=False, size=3)
    route = Route([seg], scheme="sift", image_size=(320, 240), name="f")
    text = dumps_text(route)
    assert "Descriptor:\tfloat32, 3\n" in text
    assert "Descriptor:\t-1.0, 0.0, 1.0\te\n" in text
    back = loads_text(text)
    assert back.segments[0].descriptors.dtype == np.float32
    assert back.segments[0].descriptors.tolist() == [[-1.0, 0.0, 1.0]]
    bad = text.replace("Descriptor:\t-1.0, 0.0, 1.0\te", "Descriptor:\t-1, 0\te")
    assert message(loads_text, seal(bad.splitlines()[3:]), "f.txt") == (
        "map file f.txt: line 17 (segment 0, landmark 0): 'Descriptor' expects 3 value(s), "
        "got 2"
    )


def test_the_file_ends_before_a_key():
    assert message(loads_text, seal([]), "t.txt") == (
        "map file t.txt: header: file ends before 'Name' (truncated?)"
    )
    head = [*golden_body()[:4], "Segments:\t1", "Segment 0:",
            "Initial turn and length:\t0.0, 1.0", "Landmarks:\t1", "Landmark 0:"]
    assert message(loads_text, seal([*head, "", "", "", ""]), "t.txt") == (
        "map file t.txt: segment 0, landmark 0: file ends before 'Detections' (truncated?)"
    )


def test_landmark_count_is_bounded_by_the_lines_left():
    # segment 2 is the last and empty: give it 1 landmark, then its 6 lines are needed
    # (counted from the count's own line, with the empty one after the last newline)
    body = golden_body()
    assert body[-1] == "Landmarks:\t0"
    landmark = ["Landmark 0:", "Detections:\t1\tk", "First position:\t1, 2\tu",
                "Last position:\t1, 2\tv", "First and last visible distance:\t0, 1\tf, g",
                "Descriptor:\t" + "1" * 32 + "\te"]
    route = loads_text(seal([*body[:-1], "Landmarks:\t1", *landmark]))
    assert len(route.segments[2]) == 1
    line = len(body) + 3
    assert message(loads_text, seal([*body[:-1], "Landmarks:\t1", *landmark[:-3]]), "t") == (
        f"map file t: line {line} (segment 2): 'Landmarks' is 1, which is not in 0..0"
    )


def test_segment_count_is_bounded_by_the_lines_left():
    body = golden_body()
    # the bound is the lines left (from the count's own line, with the empty one after
    # the last newline) // 3: three empty segments fit, and one line short of two fails
    short = [*body[:4], "Segments:\t3"] + [
        line for i in range(3) for line in (f"Segment {i}:",
                                            "Initial turn and length:\t0.0, 1.0", "Landmarks:\t0")
    ]
    assert len(loads_text(seal(short)).segments) == 3
    assert message(loads_text, seal(short[:-3]), "t") == (
        "map file t: line 8 (header): 'Segments' is 3, which is not in 0..2"
    )


def test_blank_lines_in_the_body_are_skipped():
    body = golden_body()
    spaced = [*body[:5], "", "   ", *body[5:], ""]
    assert loads_text(seal(spaced)).equals(loads_text(seal(body)))


LONG = "x" * 59 + "yz"  # 61 characters: an excerpt keeps the first 60


@pytest.mark.parametrize(("index", "new", "problem"), [
    (2, "Image size:\t" + LONG, f"line 6 (header): 'Image size' expects 2 int value(s), got "
     f"{LONG[:60]!r}"),
    (6, "Initial turn and length:\tinf, 1." + "0" * 60, "line 10 (segment 0): 'Initial turn "
     f"and length' has a non-finite value {('inf, 1.' + '0' * 60)[:60]!r}"),
    (3, "Descriptor:\t" + LONG, "line 7 (header): 'Descriptor' must be 'binary, D' or "
     f"'float32, D' with D in 1..4096, got {LONG[:60]!r}"),
])
def test_text_errors_quote_at_most_60_characters(index, new, problem):
    assert message(loads_text, edited(index, new), "t.txt") == f"map file t.txt: {problem}"


def test_head_and_trailing_text_errors_quote_at_most_60_characters():
    body = "\n".join(golden_body()) + "\n"
    version = f"Format version:\t{LONG}"
    assert message(loads_text, f"{TITLE}\n{version}\nBody CRC-32:\t0\n{body}", "t") == (
        f"map file t: line 2: damaged version line {version[:60]!r}"
    )
    crc_line = f"Body CRC-32:\t{LONG}"
    assert message(loads_text, f"{TITLE}\nFormat version:\t2\n{crc_line}\n{body}", "t") == (
        "map file t: line 3: expected 'Body CRC-32:<tab><8 lowercase hex digits>', got "
        f"{crc_line[:60]!r}"
    )
    assert message(loads_text, seal([*golden_body(), LONG]), "t").endswith(
        f": unexpected text after the last segment: {LONG[:60]!r}"
    )


def test_one_blank_line_before_a_key_is_skipped():
    body = golden_body()
    assert loads_text(seal([*body[:1], "", *body[1:]])).equals(loads_text(seal(body)))


def test_values_may_hold_colons():
    route = Route([one_landmark_segment()], scheme="star:brief", image_size=(320, 240),
                  name="a:b")
    back = loads_text(dumps_text(route))
    assert (back.name, back.scheme) == ("a:b", "star:brief")


def test_text_after_the_last_segment():
    body = golden_body()
    assert message(loads_text, seal([*body, "", "junk"]), "t") == (
        f"map file t: line {len(body) + 4} (end): unexpected text after the last segment: "
        "'junk'"
    )


def test_third_column_is_ignored():
    body = golden_body()
    body[9] = "Detections:\t3\tanything at all"
    assert loads_text(seal(body)).segments[0].k.tolist() == [3, 7]


# ---------------------------------------------------------------------- text: preamble


def test_text_version_and_crc_lines():
    good = seal(golden_body())
    lines = good.split("\n")
    assert message(loads_text, good.replace("Format version:\t2", "Format version:\t0"),
                   "t") == "map file t: line 2: damaged version line 'Format version:\\t0'"
    assert message(loads_text, good.replace("Format version:\t2", "Format version:\t02"),
                   "t") == "map file t: line 2: damaged version line 'Format version:\\t02'"
    assert message(loads_text, good.replace("Format version:\t2", "Format version:\t3"),
                   "t") == (
        "map file t: format version: written by format version 3, but this exanav reads "
        "versions up to 2; upgrade exanav to load it"
    )
    assert message(loads_text, "\n".join(lines[:3]), "t") == (
        "map file t: line 3: file ends before the body (truncated?)"
    )
    upper = good.replace(lines[2], lines[2].upper().replace("BODY CRC-32", "Body CRC-32"))
    assert message(loads_text, upper, "t") == (
        "map file t: line 3: expected 'Body CRC-32:<tab><8 lowercase hex digits>', got "
        f"{upper.split(chr(10))[2]!r}"
    )


def test_text_checksum_mismatch_says_what_to_do():
    good = seal(golden_body())
    bad = good.replace("Name:\tgolden", "Name:\tgolder")
    body = bad.split("\n", 3)[3].encode()
    crc = good.split("\n")[2].split("\t")[1]
    assert message(loads_text, bad, "t") == (
        f"map file t: body: checksum mismatch: the {len(body)} bytes after line 3 have "
        f"CRC-32 {zlib.crc32(body):08x}, line 3 records {crc}; the file is damaged or "
        "truncated (after a deliberate edit, put the new CRC on line 3)"
    )


def test_text_that_cannot_be_utf8():
    text = seal(golden_body()).replace("golden", "gol\ud800den", 1)
    assert message(loads_text, text, "t") == (
        "map file t: body: not UTF-8 text (surrogates not allowed)"
    )
    assert message(loads_map, b"exanav \xff map", "b") == "map file b: byte 7: not UTF-8 text"


def test_version_1_text_variants(caplog):
    v1 = (FIXTURES / "golden_v1.txt").read_text(encoding="utf-8")
    expected = load_map(FIXTURES / "golden_v1.txt")
    # blank lines before the title and Windows line ends are tolerated in version 1
    assert loads_text("\n\n" + v1.replace("\n", "\r\n"), "p").equals(expected)
    assert message(loads_text, "\n\n", "p") == (
        "map file p: line 1: not an exanav landmark map (no 'exanav landmark map' line)"
    )
    assert message(loads_text, "hello\n" + v1, "p") == (
        "map file p: line 1: not an exanav landmark map (no 'exanav landmark map' line)"
    )
    for version in (0, 3):
        text = v1.replace("Format version:\t1", f"Format version:\t{version}")
        assert message(loads_text, "\n" + text, "p").startswith("map file p: format version: ")
    v2_crlf = seal(golden_body()).replace("\n", "\r\n")
    assert message(loads_text, v2_crlf, "p") == (
        "map file p: header: damaged header: a version 2 map starts with exactly "
        "'exanav landmark map', 'Format version:<tab>2' and 'Body CRC-32:<tab><crc>'"
    )


def test_version_1_text_errors_name_the_file_line_and_record():
    v1 = (FIXTURES / "golden_v1.txt").read_text(encoding="utf-8")
    assert v1.startswith(f"{TITLE}\nFormat version:\t1\nName:\tgolden\n")
    # a blank first line: the version 1 reader, which tolerates it, reads this head
    text = "\n" + v1.replace("Format version:\t1", "Format version:\tone")
    assert message(loads_text, text, "v1.txt") == (
        "map file v1.txt: line 3 (header): 'Format version' expects 1 int value(s), got 'one'"
    )
    # the segment's own check, after the parser's, still names the file
    text = v1.replace("Initial turn and length:\t0.0, 2.5", "Initial turn and length:\t0.0, -1.0")
    assert message(loads_text, text, "v1.txt") == (
        "map file v1.txt: segment 0: alpha=0.0, s=-1.0: both finite and s >= 0"
    )


def test_strict_head_with_version_1_reads_as_version_1(caplog):
    v1 = (FIXTURES / "golden_v1.txt").read_text(encoding="utf-8")
    assert v1.startswith(f"{TITLE}\nFormat version:\t1\n")
    with caplog.at_level(logging.WARNING, logger="exanav.maps.io"):
        route = loads_text(v1, "v1.txt")
    assert route.equals(load_map(FIXTURES / "golden_v2.txt"))
    assert [r.getMessage() for r in caplog.records] == [WARNING.format(path="v1.txt")]


# ------------------------------------------------------------------------- writers


def test_empty_route_writes_binary_32_descriptors():
    route = Route([], scheme="s", image_size=(2, 3), name="e")
    text = dumps_text(route)
    body = "Name:\te\nScheme:\ts\nImage size:\t2, 3\nDescriptor:\tbinary, 32\nSegments:\t0\n"
    crc = zlib.crc32(body.encode())
    assert text == f"{TITLE}\nFormat version:\t2\nBody CRC-32:\t{crc:08x}\n{body}"
    raw = (b'{"name":"e","scheme":"s","image_size":[2,3],"descriptor":"binary",'
           b'"descriptor_size":32,"segments":0}')
    head = b"EXNVLMAP" + struct.pack("<HI", 2, len(raw)) + raw
    assert dumps_binary(route) == head + struct.pack("<I", zlib.crc32(head))


def test_writers_refuse_mixed_descriptors():
    a = one_landmark_segment(True, 4)
    for other in (one_landmark_segment(True, 5), one_landmark_segment(False, 4)):
        route = Route([a, other], scheme="s", image_size=(320, 240), name="m")
        for dump in (dumps_text, dumps_binary):
            with pytest.raises(ValueError, match=r"^every segment of a route must use the "
                               r"same descriptor kind/size$"):
                dump(route)


@pytest.mark.parametrize("size", [(0, 240), (320, 0), (65537, 240), (320, 65537)])
def test_writers_refuse_image_sizes(size):
    route = Route([], scheme="s", image_size=size, name="m")
    for dump in (dumps_text, dumps_binary):
        with pytest.raises(ValueError, match=rf"^image_size=\({size[0]}, {size[1]}\) must be "
                           r"\(width, height\) in 1\.\.65536 pixels$"):
            dump(route)


@pytest.mark.parametrize("size", [(1, 1), (65536, 65536), (1, 65536)])
def test_writers_accept_image_sizes_at_their_bounds(size):
    route = Route([one_landmark_segment()], scheme="s", image_size=size, name="m")
    assert loads_binary(dumps_binary(route)).image_size == size
    assert loads_text(dumps_text(route)).image_size == size


def test_writers_accept_the_largest_image_and_descriptor():
    seg = one_landmark_segment(True, 4096)
    route = Route([seg], scheme="s", image_size=(65536, 1), name="m")
    assert loads_binary(dumps_binary(route)).equals(route)
    assert loads_text(dumps_text(route)).equals(route)


def test_writers_refuse_descriptor_sizes():
    route = Route([one_landmark_segment(True, 4097)], scheme="s", image_size=(320, 240),
                  name="m")
    for dump in (dumps_text, dumps_binary):
        with pytest.raises(ValueError, match=r"^descriptor size 4097 must be in 1\.\.4096$"):
            dump(route)


@pytest.mark.parametrize(("field", "index"), [
    ("u", (0, 1)), ("v", (0, 0)), ("f", (0,)), ("g", (0,)), ("descriptors", (0, 2)),
])
def test_writers_refuse_non_finite_fields(field, index):
    seg = one_landmark_segment(binary=False, size=3)
    getattr(seg, field)[index] = np.inf
    if field == "f":
        seg.g[0] = np.inf
    route = Route([seg], scheme="s", image_size=(320, 240), name="m")
    for dump in (dumps_text, dumps_binary):
        with pytest.raises(ValueError, match=r"^landmark fields must be finite numbers$"):
            dump(route)


def test_writers_check_every_segment():
    bad = one_landmark_segment(binary=False, size=3)
    bad.u[0, 0] = np.nan
    route = Route([one_landmark_segment(False, 3), bad], scheme="s", image_size=(320, 240),
                  name="m")
    with pytest.raises(ValueError, match="finite"):
        dumps_binary(route)


@pytest.mark.parametrize(("what", "value"), [
    ("name", "a\tb"), ("name", "a\nb"), ("name", "a\rb"), ("name", " a"), ("name", "a "),
    ("scheme", "star\tbrief"),
])
def test_text_writer_refuses_fields_it_cannot_write(what, value):
    route = Route([], scheme="s", image_size=(320, 240), name="n")
    setattr(route, what, value)
    with pytest.raises(ValueError) as info:
        dumps_text(route)
    assert str(info.value) == (
        f"{what}={value!r} cannot be written to a text map: no tabs, line breaks or "
        "leading/trailing spaces"
    )


def test_text_numbers_are_shortest_exact():
    seg = Segment(0.1, 1e-7, np.zeros((1, 1), np.uint8), [1], [[0.1, 1e10]],
                  [[-0.5, 3.0]], [1 / 3], [2.0])
    text = dumps_text(Route([seg], scheme="s", image_size=(320, 240), name="n"))
    assert "Initial turn and length:\t0.1, 1e-07\tα, s\n" in text
    assert "First position:\t0.1, 10000000000.0\tu\n" in text
    assert "Last position:\t-0.5, 3.0\tv\n" in text
    assert "First and last visible distance:\t0.3333333333333333, 2.0\tf, g\n" in text
    assert "Descriptor:\t00000000\te\n" in text
    assert loads_text(text).segments[0].equals(seg)


# --------------------------------------------------------------------------- files


def test_save_and_load_follow_the_suffix_or_the_format(tmp_path):
    route = load_map(FIXTURES / "golden_v2.txt")
    text_path = save_map(route, tmp_path / "a.txt")
    assert text_path == tmp_path / "a.txt"
    assert text_path.read_bytes() == (FIXTURES / "golden_v2.txt").read_bytes()
    bin_path = save_map(route, tmp_path / "a.lmap")
    assert bin_path.read_bytes() == (FIXTURES / "golden_v2.lmap").read_bytes()
    forced = save_map(route, tmp_path / "b.map", format="binary")
    assert forced.read_bytes() == (FIXTURES / "golden_v2.lmap").read_bytes()
    forced = save_map(route, tmp_path / "c.map", format="text")
    assert forced.read_bytes() == (FIXTURES / "golden_v2.txt").read_bytes()
    assert load_map(tmp_path / "b.map").equals(route)
    assert load_map(tmp_path / "c.map", format="text").equals(route)
    assert load_map(tmp_path / "b.map", format="binary").equals(route)


def test_save_sets_the_modification_time(tmp_path):
    route = load_map(FIXTURES / "golden_v2.txt")
    path = save_map(route, tmp_path / "m.lmap", mtime_ns=1_600_000_000_123_456_789)
    assert path.stat().st_mtime_ns == 1_600_000_000_123_456_789


def test_unknown_formats_are_refused(tmp_path):
    route = load_map(FIXTURES / "golden_v2.txt")
    with pytest.raises(ValueError) as info:
        save_map(route, tmp_path / "m.map")
    assert str(info.value) == (
        f"path={str(tmp_path / 'm.map')!r}: cannot tell the map format from the suffix "
        "'.map'; use .txt (text) or .lmap (binary), or pass format="
    )
    with pytest.raises(ValueError, match=r"^format='json' must be 'text' or 'binary'$"):
        save_map(route, tmp_path / "m.txt", format="json")
    assert not list(tmp_path.iterdir())


def test_loads_map_detects_the_format_from_the_magic():
    data = (FIXTURES / "golden_v2.lmap").read_bytes()
    assert loads_map(data).equals(loads_map(bytearray(data)))
    assert loads_map(memoryview(data), "p").name == "golden"
    text = (FIXTURES / "golden_v2.txt").read_bytes()
    assert loads_map(text, "p").equals(loads_map(data, "p"))
    assert message(loads_map, text, "p", format="binary").endswith("(bad magic)")
    assert message(loads_map, data, "p", format="text").startswith(
        "map file p: byte "
    )


def test_load_map_takes_the_format_it_is_given(tmp_path):
    binary, text = FIXTURES / "golden_v2.lmap", FIXTURES / "golden_v2.txt"
    assert message(load_map, text, format="binary") == (
        f"map file {text}: header: not an exanav binary landmark map (bad magic)"
    )
    assert message(load_map, binary, format="text").startswith(f"map file {binary}: ")
    assert load_map(binary, format="binary").equals(load_map(text, format="text"))


def test_missing_file_is_file_not_found(tmp_path):
    with pytest.raises(FileNotFoundError):
        load_map(tmp_path / "none.lmap")


def test_load_names_the_file(tmp_path):
    path = tmp_path / "cut.lmap"
    path.write_bytes((FIXTURES / "golden_v2.lmap").read_bytes()[:40])
    assert message(load_map, path).startswith(f"map file {path}: header: header length ")
