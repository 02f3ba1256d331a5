import zlib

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
    loads_text,
    save_map,
)
from exanav.maps.landmarks import Landmark, Route, Segment
from exanav.maps.store import MapStore, default_maps_dir


def _route(seed=0, n_segments=3, binary=True, d=32) -> Route:
    rng = np.random.default_rng(seed)
    segs = []
    for si in range(n_segments):
        n = int(rng.integers(0, 6)) if si else 4
        f = rng.random(n) * 3
        desc = (
            rng.integers(0, 256, (n, d), dtype=np.uint8)
            if binary
            else rng.normal(size=(n, d)).astype(np.float32)
        )
        segs.append(
            Segment(
                float(rng.normal()),
                float(3 + rng.random() * 5),
                desc,
                rng.integers(1, 50, n),
                rng.random((n, 2)) * 640,
                rng.random((n, 2)) * 480,
                f,
                f + rng.random(n),
            )
        )
    return Route(
        segs, scheme="star-brief" if binary else "sift", image_size=(640, 480), name="test route"
    )


def test_text_looks_like_table_5_1():
    text = dumps_text(_route())
    lines = text.splitlines()
    assert lines[0] == "exanav landmark map"
    assert f"Format version:\t{FORMAT_VERSION}" in lines
    assert any(
        line.startswith("Initial turn and length:\t") and line.endswith("α, s") for line in lines
    )
    for key in (
        "Landmark 0:",
        "First position:\t",
        "Last position:\t",
        "First and last visible distance:\t",
        "Descriptor:\t",
    ):
        assert any(line.startswith(key) for line in lines), key
    desc = next(
        line
        for line in lines
        if line.startswith("Descriptor:\t1") or line.startswith("Descriptor:\t0")
    )
    assert len(desc.split("\t")[1]) == 256 and set(desc.split("\t")[1]) <= {"0", "1"}


@pytest.mark.parametrize("binary", [True, False])
def test_round_trips_are_exact(binary, tmp_path):
    route = _route(1, binary=binary, d=32 if binary else 128)
    assert loads_text(dumps_text(route)).equals(route)
    assert loads_binary(dumps_binary(route)).equals(route)
    for name in ("m.txt", "m.lmap"):
        save_map(route, tmp_path / name)
        assert load_map(tmp_path / name).equals(route)
    assert (tmp_path / "m.lmap").stat().st_size < (tmp_path / "m.txt").stat().st_size


@settings(max_examples=25, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), n=st.integers(0, 4))
def test_round_trip_property(seed, n):
    route = _route(seed, n_segments=n)
    assert loads_text(dumps_text(route)).equals(route)
    assert loads_binary(dumps_binary(route)).equals(route)


def test_segment_landmark_tuples():
    seg = _route().segments[0]
    lm = seg.landmark(2)
    assert isinstance(lm, Landmark) and lm.k == seg.k[2] and lm.g == seg.g[2]
    again = Segment.from_landmarks(seg.alpha, seg.s, list(seg), 32)
    assert again.equals(seg)
    with pytest.raises(ValueError, match="k has 1 rows but descriptors has 2"):
        Segment(
            0,
            1,
            np.zeros((2, 32), np.uint8),
            [1],
            np.zeros((2, 2)),
            np.zeros((2, 2)),
            [0, 0],
            [1, 1],
        )


def test_newer_version_is_refused_with_a_clear_message(tmp_path):
    text = dumps_text(_route()).replace(
        f"Format version:\t{FORMAT_VERSION}", f"Format version:\t{FORMAT_VERSION + 1}"
    )
    (tmp_path / "new.txt").write_text(text)
    with pytest.raises(
        MapFormatError,
        match=rf"new\.txt: format version: written by format "
        rf"version {FORMAT_VERSION + 1}.*upgrade exanav",
    ):
        load_map(tmp_path / "new.txt")
    data = bytearray(dumps_binary(_route()))
    data[8] = FORMAT_VERSION + 1
    (tmp_path / "new.lmap").write_bytes(bytes(data))
    with pytest.raises(MapFormatError, match=f"format version {FORMAT_VERSION + 1}"):
        load_map(tmp_path / "new.lmap")


def test_damaged_text_names_line_record_and_problem(tmp_path):
    text = dumps_text(_route())
    lines = text.splitlines()
    i = [n for n, line in enumerate(lines) if line.startswith("Last position")][1]
    lines[i] = "Last position:\t12.5, oops\tv"
    (tmp_path / "bad.txt").write_text("\n".join(lines))
    with pytest.raises(MapFormatError, match=r"bad\.txt: body: checksum mismatch"):
        load_map(tmp_path / "bad.txt")
    # with the CRC put right (a deliberate edit), the parser names the line and record
    body = "\n".join(lines[3:]) + "\n"
    lines[2] = f"Body CRC-32:\t{zlib.crc32(body.encode()):08x}"
    (tmp_path / "bad.txt").write_text("\n".join(lines) + "\n")
    with pytest.raises(
        MapFormatError,
        match=rf"bad\.txt: line {i + 1} \(segment 0, landmark 1\)"
        r": 'Last position' expects 2 float",
    ):
        load_map(tmp_path / "bad.txt")
    cut = "\n".join(text.splitlines()[:20])
    with pytest.raises(MapFormatError, match=r"checksum mismatch.*truncated"):
        loads_text(cut, "cut.txt")
    with pytest.raises(MapFormatError, match="not an exanav landmark map"):
        loads_text("hello\n", "x.txt")


def test_damaged_binary_is_detected(tmp_path):
    data = bytearray(dumps_binary(_route()))
    data[-10] ^= 0xFF
    with pytest.raises(MapFormatError, match=r"d\.lmap: segment 2: checksum mismatch"):
        loads_binary(bytes(data), "d.lmap")
    with pytest.raises(MapFormatError, match="segment 0: truncated: 4 landmarks need 296 bytes"):
        loads_binary(dumps_binary(_route())[:400], "t.lmap")
    with pytest.raises(MapFormatError, match="unexpected bytes"):
        loads_binary(dumps_binary(_route()) + b"x", "e.lmap")


def test_store_lists_saves_and_summarises(tmp_path, monkeypatch):
    store = MapStore(tmp_path / "maps")
    assert store.names() == []
    route = _route(2)
    store.save("corridor", route)
    store.save("square", route, format="text")
    assert store.names() == ["corridor", "square"]
    assert store.load("square").equals(route)
    info = store.info("corridor")
    assert info.segments == 3 and info.landmarks == route.n_landmarks
    assert info.bytes == (tmp_path / "maps" / "corridor.lmap").stat().st_size
    assert info.length_m == pytest.approx(route.length_m)
    store.save("square", route)  # binary replaces the text file
    assert not (tmp_path / "maps" / "square.txt").exists()
    with pytest.raises(FileNotFoundError, match=r"no map named 'nope'.*corridor, square"):
        store.path("nope")
    with pytest.raises(ValueError, match=r"map name '\.\./x'"):
        store.save("../x", route)
    monkeypatch.setenv("EXANAV_MAPS_DIR", str(tmp_path / "env"))
    assert default_maps_dir() == tmp_path / "env"
    monkeypatch.delenv("EXANAV_MAPS_DIR")
    monkeypatch.setenv("XDG_DATA_HOME", str(tmp_path / "xdg"))
    assert default_maps_dir() == tmp_path / "xdg" / "exanav" / "maps"
