"""Fuzzing every reader of files from outside: landmark maps (text and binary), hybrid
manifests, world files and dataset directories. Only the documented errors come out
(MapFormatError; ValueError or FileNotFoundError for worlds and datasets), no input
makes a reader hang, and none makes it allocate more than a few MiB (a header that claims
a huge count must be refused before anything of that size is allocated)."""

from __future__ import annotations

import contextlib
import copy
import json
import logging
import signal
import struct
import tracemalloc
import zlib
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from exanav.maps.io import MapFormatError, dumps_text, loads_binary, loads_map
from exanav.maps.landmarks import Route, Segment
from exanav.maps.topological import Node, Step, TopologicalMap
from exanav.maps.topological_io import loads_topological, save_topological
from exanav.pipeline.evaluation.datasets import load_dataset
from exanav.robot.sim.world import WORLD_DIR, load_world, parse_world

FIXTURES = Path(__file__).parent / "fixtures" / "maps"
_SLOW_S = 5  # [s] far beyond any honest parse of these small inputs
# Far beyond what an honest parse of these inputs (< 1 KiB, or a few small images for the
# dataset loaders) needs: a reader that trusts a count from the file allocates GiBs.
_MAX_PEAK_BYTES = 32 * 2**20


@contextlib.contextmanager
def _no_hang(seconds: int = _SLOW_S) -> Iterator[None]:
    """Fail (rather than wait forever) if the block runs longer than ``seconds``."""

    def alarm(signum, frame):
        raise AssertionError(f"the reader ran for more than {seconds} s: it hangs")

    previous = signal.signal(signal.SIGALRM, alarm)
    signal.alarm(seconds)
    try:
        with _bounded_memory():
            yield
    finally:
        signal.alarm(0)
        signal.signal(signal.SIGALRM, previous)


@contextlib.contextmanager
def _bounded_memory(limit: int = _MAX_PEAK_BYTES) -> Iterator[None]:
    """Fail if the block's Python and NumPy allocations peak above ``limit`` bytes.

    NumPy reports its array buffers to tracemalloc, so an array sized from a field of
    the input counts too. Only what the block allocates counts (the peak is reset).
    """
    started = not tracemalloc.is_tracing()
    if started:
        tracemalloc.start()
    tracemalloc.reset_peak()
    base = tracemalloc.get_traced_memory()[0]
    try:
        yield
    finally:
        peak = tracemalloc.get_traced_memory()[1] - base
        if started:
            tracemalloc.stop()
    assert peak <= limit, f"the reader allocated {peak / 2**20:.1f} MiB (> {limit / 2**20:.0f})"


@pytest.fixture(autouse=True)
def _quiet_old_versions():
    """Version 1 inputs log a warning per read; thousands of them are noise here."""
    logger = logging.getLogger("exanav.maps.io")
    level = logger.level
    logger.setLevel(logging.ERROR)
    yield
    logger.setLevel(level)


_json = st.recursive(
    st.none() | st.booleans() | st.integers(-(2**40), 2**40)
    | st.floats(allow_nan=False, allow_infinity=False) | st.text(max_size=8),
    lambda inner: st.lists(inner, max_size=4) | st.dictionaries(st.text(max_size=8), inner,
                                                                max_size=4),
    max_leaves=12,
)


def _paths(doc, prefix=()) -> list[tuple]:
    """Every place in a JSON document (dict keys and list indices from the root)."""
    out = [prefix]
    items = doc.items() if isinstance(doc, dict) else enumerate(doc) if isinstance(doc, list) \
        else ()
    for key, value in items:
        out += _paths(value, (*prefix, key))
    return out


def _replace(doc, path: tuple, value):
    """A copy of ``doc`` with the value at ``path`` replaced (or the root, for ())."""
    if not path:
        return value
    doc = copy.deepcopy(doc)
    node = doc
    for key in path[:-1]:
        node = node[key]
    node[path[-1]] = value
    return doc


# ------------------------------------------------------------------------- landmark maps


@settings(max_examples=1000, deadline=None)
@given(st.binary(max_size=400) | st.builds(lambda b: b"EXNVLMAP" + b, st.binary(max_size=400)))
def test_map_reader_on_arbitrary_bytes(data):
    with _no_hang(), contextlib.suppress(MapFormatError):
        loads_map(data, "fuzz")


_V1_TEXT = (FIXTURES / "golden_v1.txt").read_text().splitlines()
_V2_TEXT = (FIXTURES / "golden_v2.txt").read_text().splitlines()
_values = st.one_of(
    st.integers(-(10**12), 10**12).map(str), st.floats().map(repr),
    st.text(max_size=12), st.sampled_from(["", "nan", "inf", "-1", "0", "1e400", "1_0", "٣"]),
)


@settings(max_examples=1000, deadline=None)
@given(version=st.sampled_from([1, 2]), edits=st.lists(
    st.tuples(st.integers(0, 200), st.booleans(), _values), min_size=1, max_size=4))
def test_text_map_reader_on_edited_lines(version, edits):
    """Structure-aware: values and whole lines replaced, checksums put right (version 2),
    so the parser behind the CRC sees the damage too."""
    lines = list(_V1_TEXT if version == 1 else _V2_TEXT)
    for at, whole_line, value in edits:
        i = at % len(lines)
        key = lines[i].split("\t")[0]
        lines[i] = value if whole_line else f"{key}\t{value}"
    if version == 2:
        body = ("\n".join(lines[3:]) + "\n").encode("utf-8", "surrogatepass")
        lines[2] = f"Body CRC-32:\t{zlib.crc32(body):08x}"
    text = "\n".join(lines) + "\n"
    with _no_hang(), contextlib.suppress(MapFormatError):
        loads_map(text.encode("utf-8", "surrogatepass"), "fuzz.txt")


_HEADER = {"name": "x", "scheme": "star-brief", "image_size": [320, 240],
           "descriptor": "binary", "descriptor_size": 4, "segments": 1}


@settings(max_examples=600, deadline=None)
@given(version=st.sampled_from([1, 2]), where=st.integers(0, 100), value=_json,
       body=st.binary(max_size=120))
def test_binary_map_reader_on_sealed_headers(version, where, value, body):
    """Headers with any JSON anywhere, sealed with correct CRCs."""
    places = _paths(_HEADER)
    header = _replace(_HEADER, places[where % len(places)], value)
    raw = json.dumps(header).encode()
    head = b"EXNVLMAP" + struct.pack("<HI", version, len(raw)) + raw
    crc = zlib.crc32(head) if version == 2 else 0
    data = head + (struct.pack("<I", crc) if version == 2 else b"")
    data += body + struct.pack("<I", zlib.crc32(body, crc))
    with _no_hang(), contextlib.suppress(MapFormatError):
        loads_binary(data, "fuzz.lmap")


# --------------------------------------------------------------------- hybrid manifests


def _node_route() -> Route:
    seg = Segment(0.0, 2.0, np.arange(64, dtype=np.uint8).reshape(2, 32), [1, 2],
                  [[1.0, 2.0], [3.0, 4.0]], [[5.0, 6.0], [7.0, 8.0]], [0.0, 0.5], [1.0, 1.5])
    return Route([seg], name="a")


@pytest.fixture(scope="module")
def manifest(tmp_path_factory) -> tuple[Path, dict]:
    root = tmp_path_factory.mktemp("hybrid")
    tmap = TopologicalMap("m", "star-brief", nodes={"a": Node("a", _node_route()),
                                                    "b": Node("b", None)},
                          route=[Step("node", "a")])
    path = save_topological(tmap, root)
    body = json.loads(path.read_bytes().split(b"\n", 2)[2])
    return path, body


def _seal_manifest(body) -> bytes:
    data = json.dumps(body, indent=1).encode()
    return f"exanav hybrid map, format version 1\nbody CRC-32: {zlib.crc32(data):08x}\n".encode() \
        + data


@settings(max_examples=500, deadline=None,
          suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(data=st.binary(max_size=300))
def test_manifest_reader_on_arbitrary_bytes(manifest, data):
    path, _ = manifest
    for candidate in (data, b"exanav hybrid map, format version 1\n" + data):
        with _no_hang(), contextlib.suppress(MapFormatError):
            loads_topological(candidate, path)


@settings(max_examples=300, deadline=None,
          suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(where=st.integers(0, 200), value=_json)
def test_manifest_reader_on_sealed_bodies(manifest, where, value):
    """Any JSON value at any place of a real manifest, with a correct body CRC."""
    path, body = manifest
    places = _paths(body)
    damaged = _replace(body, places[where % len(places)], value)
    with _no_hang(), contextlib.suppress(MapFormatError):
        loads_topological(_seal_manifest(damaged), path)


# ---------------------------------------------------------------------------- worlds

_WORLD = json.loads((WORLD_DIR / "square.json").read_text())
_WORLD_PLACES = _paths(_WORLD)
_world_values = _json | st.sampled_from([float("nan"), float("inf"), -1, 0, 10**9, 2**40])


@settings(max_examples=300, deadline=None)
@given(where=st.integers(0, 10**6), value=_world_values)
def test_world_parser_on_edited_documents(where, value):
    damaged = _replace(_WORLD, _WORLD_PLACES[where % len(_WORLD_PLACES)], value)
    with _no_hang(), contextlib.suppress(ValueError):
        parse_world(damaged, "fuzz.json")


@settings(max_examples=150, deadline=None)
@given(value=_json)
def test_world_parser_on_arbitrary_json(value):
    with _no_hang(), contextlib.suppress(ValueError):
        parse_world(value, "fuzz.json")


@settings(max_examples=200, deadline=None,
          suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(data=st.binary(max_size=200) | st.sampled_from(
    [b"NaN", b'{"extent": [0, 0, Infinity, 1]}', b"[" * 5000 + b"]" * 5000, b"\xff\xfe"]))
def test_world_loader_on_arbitrary_files(tmp_path, data):
    path = tmp_path / "fuzz.json"
    path.write_bytes(data)
    with _no_hang(), pytest.raises(ValueError, match=r"world .*fuzz\.json"):
        load_world(path)


# --------------------------------------------------------------------------- datasets


@settings(max_examples=150, deadline=None,
          suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(layout=st.sampled_from(["5x12", "grief"]), table=st.binary(max_size=120)
       | st.lists(st.lists(st.sampled_from(["1", "-2.5", "nan", "inf", "x", "1e999", "0"]),
                           max_size=4), max_size=4).map(
           lambda rows: "\n".join(" ".join(r) for r in rows).encode()),
       images=st.integers(0, 3))
def test_dataset_loaders_on_arbitrary_tables(tmp_path_factory, layout, table, images):
    root = tmp_path_factory.mktemp("dataset")
    if layout == "5x12":
        (root / "ground_truth").mkdir()
        (root / "ground_truth" / "angles.txt").write_bytes(table)
        (root / "images").mkdir()
        for k in range(images):
            (root / "images" / f"01{k + 1:02d}.png").write_bytes(b"not a png")
    else:
        for season in (0, 1):
            folder = root / f"season_{season:02d}"
            folder.mkdir()
            (folder / "displacements.txt").write_bytes(table)
            for k in range(images):
                (folder / f"{k:09d}.jpg").write_bytes(b"\xff\xd8 broken")
    with _no_hang(), contextlib.suppress(ValueError, FileNotFoundError):
        dataset = load_dataset(root)
        assert all(np.isfinite(ref.offset_px) for place in dataset.images for ref in place)


def test_fuzz_inputs_include_a_valid_map():
    """The edited-line fuzzer starts from files that do load (so its edits matter)."""
    text = "\n".join(_V2_TEXT) + "\n"
    assert loads_map(text.encode(), "golden").name == "golden"
    assert dumps_text(loads_map(text.encode())) == text


def test_memory_bound_catches_an_allocation_sized_from_the_input():
    """The bound is live: an array sized by a claimed count (here 40 MiB) fails it."""
    claimed = 40 * 2**20
    with pytest.raises(AssertionError, match=r"allocated 40\.0 MiB"), _bounded_memory():
        np.ones(claimed, np.uint8)
    with _bounded_memory():  # and a small honest parse passes
        np.ones(2**20, np.uint8)
