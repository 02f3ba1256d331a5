import dataclasses
import json
import math
import os
import re
import zlib

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import exanav.maps.topological_io as tio
from exanav.maps.io import MapFormatError, dumps_binary
from exanav.maps.landmarks import Route, Segment
from exanav.maps.store import MapStore
from exanav.maps.topological import EDGE_SOURCES, Edge, Node, Step, TopologicalMap
from exanav.maps.topological_io import (
    HYBRID_FORMAT_VERSION,
    load_topological,
    load_topological_files,
    loads_topological,
    save_topological,
)


def _route(seed=0, n_segments=2, scheme="star-brief", image_size=(320, 240)) -> Route:
    rng = np.random.default_rng(seed)
    segs = []
    for _ in range(n_segments):
        n = int(rng.integers(1, 4))
        f = rng.random(n) * 2
        segs.append(
            Segment(
                float(rng.normal()),
                float(1 + rng.random() * 4),
                rng.integers(0, 256, (n, 32), dtype=np.uint8),
                rng.integers(1, 30, n),
                rng.random((n, 2)) * 320,
                rng.random((n, 2)) * 240,
                f,
                f + rng.random(n),
            )
        )
    return Route(segs, scheme=scheme, image_size=image_size, name=f"node {seed}")


def _map(name="campus") -> TopologicalMap:
    """Two taught open areas, one untaught, three paths; a closed walk."""
    nodes = {
        "entrance": Node("entrance", _route(1), "open area at the door"),
        "hall": Node("hall", _route(2, n_segments=3), "hall, ñandú statue"),
        "yard": Node("yard"),
    }
    edges = {
        "corridor": Edge("corridor", "entrance", "hall", 21.5),
        "ramp": Edge("ramp", "hall", "yard", 7.25, "typed"),
        "lane": Edge("lane", "yard", "entrance", 12.0, "explored"),
    }
    route = [
        Step("node", "entrance"),
        Step("edge", "corridor"),
        Step("node", "hall"),
        Step("edge", "ramp"),
        Step("node", "yard"),
        Step("edge", "lane"),
    ]
    return TopologicalMap(name, "star-brief", nodes, edges, route)


def _rewrite_body(manifest, edit):
    """Apply ``edit`` to the parsed JSON body and store it with a correct CRC."""
    data = manifest.read_bytes()
    head, _crc_line, body = data.split(b"\n", 2)
    obj = json.loads(body)
    edit(obj)
    _store_body(manifest, json.dumps(obj), head)


def _store_body(manifest, text, head=None):
    head = head or manifest.read_bytes().split(b"\n", 1)[0]
    body = text.encode()
    manifest.write_bytes(head + f"\nbody CRC-32: {zlib.crc32(body):08x}\n".encode() + body)


# --------------------------------------------------------------------------- the map


def test_walk_lengths_and_primitives():
    tmap = _map()
    tmap.validate()
    assert tmap.closed and tmap.start == "entrance" and tmap.end == "entrance"
    assert tmap.path_length_m == 21.5 + 7.25 + 12.0
    entrance, hall = tmap.nodes["entrance"].landmarks, tmap.nodes["hall"].landmarks
    assert tmap.landmark_length_m == pytest.approx(entrance.length_m + hall.length_m)
    assert tmap.length_m == pytest.approx(tmap.path_length_m + tmap.landmark_length_m)
    assert tmap.untaught_nodes() == ["yard"]
    prims = tmap.primitives()
    assert [s for s, _ in prims] == tmap.route
    assert prims[1][1] is tmap.edges["corridor"] and prims[2][1] is tmap.nodes["hall"]

    # an open walk that starts on a path and passes a junction without crossing it
    tmap.route = [Step("edge", "ramp"), Step("edge", "lane"), Step("node", "entrance")]
    tmap.validate()
    assert not tmap.closed and tmap.start == "hall" and tmap.end == "entrance"
    assert tmap.untaught_nodes() == []
    assert tmap.landmark_length_m == pytest.approx(entrance.length_m)


def _bad(edit):
    tmap = _map()
    edit(tmap)
    return tmap


@pytest.mark.parametrize(
    ("edit", "message"),
    [
        (lambda m: setattr(m, "name", "../up"), r"map name '\.\./up' must be"),
        (lambda m: setattr(m, "scheme", ""), "scheme='' must be"),
        (lambda m: setattr(m, "image_size", (320, 0)), r"image_size=\(320, 0\) must be"),
        (
            lambda m: m.nodes.__setitem__("lobby", Node("hall2")),
            r"nodes\['lobby'\] holds node 'hall2'; key every node by its name",
        ),
        (
            lambda m: m.nodes.__setitem__("Hall", Node("Hall")),
            "node names 'hall' and 'Hall' differ only in case",
        ),
        (
            lambda m: setattr(m.nodes["yard"], "name", "bad/name"),
            "node name 'bad/name' must be",
        ),
        (
            lambda m: m.edges.__setitem__("gate", Edge("gate", "hall", "street", 3.0)),
            r"edge 'gate': target node 'street' is not in the map \(nodes: entrance, hall, "
            r"yard\); add the node first",
        ),
        (
            lambda m: m.edges.__setitem__("ramp2", m.edges["ramp"]),
            r"edges\['ramp2'\] holds edge 'ramp'",
        ),
        (
            lambda m: object.__setattr__(m.edges["ramp"], "length_m", math.nan),
            "edge 'ramp': length_m=nan must be finite and > 0",
        ),
        (
            lambda m: setattr(m.nodes["hall"], "landmarks", _route(2, scheme="orb")),
            "node 'hall': its landmarks use scheme 'orb' but the map's scheme is 'star-brief'",
        ),
        (
            lambda m: setattr(m.nodes["hall"], "landmarks", _route(2, image_size=(640, 480))),
            r"node 'hall': its landmarks were taught at image size \(640, 480\)",
        ),
        (lambda m: setattr(m, "route", []), "route is empty"),
        (
            lambda m: m.route.append(Step("node", "roof")),
            r"route\[6\] crosses node 'roof', which is not in the map",
        ),
        (
            lambda m: m.route.append(Step("edge", "tunnel")),
            r"route\[6\] follows edge 'tunnel', which is not in the map",
        ),
        (
            lambda m: m.route.insert(1, Step("edge", "ramp")),
            r"route\[1\] follows edge 'ramp' \(hall -> yard\) but the walk is at node "
            "'entrance'; the route must be a walk",
        ),
        (
            lambda m: m.route.__setitem__(2, Step("node", "yard")),
            r"route\[2\] crosses node 'yard' but the walk is at node 'hall'",
        ),
        (
            lambda m: m.route.insert(1, Step("node", "hall")),
            r"route\[1\] crosses node 'hall' but the walk is at node 'entrance'",
        ),
    ],
)
def test_validate_names_what_is_wrong(edit, message):
    tmap = _bad(edit)
    with pytest.raises(ValueError, match=message):
        tmap.validate()


@pytest.mark.parametrize(
    ("build", "message"),
    [
        (lambda: Edge("e", "a", "b", -1.0), "edge 'e': length_m=-1.0 must be finite and > 0"),
        (lambda: Edge("e", "a", "b", math.nan), "length_m=nan must be finite"),
        (lambda: Edge("e", "a", "b", math.inf), "length_m=inf must be finite"),
        (lambda: Edge("e", "a", "b", 0), "length_m=0 must be finite and > 0"),
        (lambda: Edge("e", "a", "b", True), "length_m=True must be a number"),
        (lambda: Edge("e", "a", "b", "3"), "length_m='3' must be a number"),
        (lambda: Edge("e", "a", "b", 1.0, "guessed"), "recorded='guessed' must be one of"),
        (lambda: Edge("e", "a", "", 1.0), "edge 'e': target node name '' must be"),
        (lambda: Step("walk", "a"), "step kind='walk' must be 'node'"),
        (lambda: Step("node", "a.lmap"), "node step name 'a.lmap' must be"),
        (lambda: Node("x", landmarks="map.lmap"),
         "landmarks=str must be a exanav.maps.landmarks.Route"),
        (lambda: Node("x\n"), r"node name 'x\\n' must be"),
    ],
)
def test_parts_check_their_fields(build, message):
    with pytest.raises(ValueError, match=message):
        build()


def test_edge_sources_and_float_lengths():
    assert EDGE_SOURCES == ("driven", "typed", "explored")
    edge = Edge("e", "a", "a", np.float32(2.5), "typed")
    assert type(edge.length_m) is float and edge.length_m == 2.5


# ----------------------------------------------------------------------------- files


def _assert_same(a: TopologicalMap, b: TopologicalMap) -> None:
    assert a.equals(b)
    assert (a.name, a.scheme, tuple(a.image_size)) == (b.name, b.scheme, tuple(b.image_size))
    assert list(a.nodes) == list(b.nodes) and a.edges == b.edges and a.route == b.route
    for name, node in a.nodes.items():
        other = b.nodes[name]
        assert node.description == other.description
        if node.landmarks is None:
            assert other.landmarks is None
        else:
            assert node.landmarks.equals(other.landmarks)


def test_round_trip_is_exact(tmp_path):
    tmap = _map()
    manifest = save_topological(tmap, tmp_path)
    assert manifest == tmp_path / "campus.hmap"
    assert sorted(p.name for p in (tmp_path / "campus.nodes").iterdir()) == [
        "entrance.lmap",
        "hall.lmap",
    ]
    lines = manifest.read_text(encoding="utf-8").splitlines()
    assert lines[0] == f"exanav hybrid map, format version {HYBRID_FORMAT_VERSION}"
    assert re.fullmatch(r"body CRC-32: [0-9a-f]{8}", lines[1])
    body = json.loads("\n".join(lines[2:]))
    assert body["nodes"][0] == {
        "name": "entrance",
        "description": "open area at the door",
        "file": "campus.nodes/entrance.lmap",
        "bytes": (tmp_path / "campus.nodes" / "entrance.lmap").stat().st_size,
        "crc32": zlib.crc32(dumps_binary(tmap.nodes["entrance"].landmarks)),
    }
    assert body["nodes"][2]["file"] is None
    again, files = load_topological_files(manifest)
    _assert_same(tmap, again)
    assert files.manifest_bytes == manifest.stat().st_size
    assert files.total_bytes == manifest.stat().st_size + sum(
        p.stat().st_size for p in (tmp_path / "campus.nodes").iterdir()
    )
    tmap.nodes["yard"].landmarks = _route(3)
    assert not tmap.equals(again)


@settings(max_examples=8, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), length=st.floats(1e-6, 1e6), text=st.text(max_size=20))
def test_round_trip_property(tmp_path_factory, seed, length, text):
    root = tmp_path_factory.mktemp("maps")
    tmap = _map()
    tmap.nodes["hall"] = Node("hall", _route(seed, n_segments=seed % 3), text)
    tmap.edges["ramp"] = Edge("ramp", "hall", "yard", length, "typed")
    _assert_same(tmap, load_topological(save_topological(tmap, root)))


def test_invalid_map_is_not_written(tmp_path):
    tmap = _map()
    tmap.route = []
    with pytest.raises(ValueError, match="route is empty"):
        save_topological(tmap, tmp_path)
    assert list(tmp_path.iterdir()) == []


def _loads_fail(path, match=None):
    with pytest.raises(MapFormatError, match=match) as info:
        load_topological(path)
    return str(info.value)


def _parse_fails(data, manifest, match=None):
    with pytest.raises(MapFormatError, match=match) as info:
        loads_topological(data, manifest)
    return str(info.value)


def test_every_flipped_bit_of_the_manifest_is_caught(tmp_path):
    manifest = save_topological(_map(), tmp_path)
    data = manifest.read_bytes()
    _assert_same(_map(), loads_topological(data, manifest))
    header = data.index(b"\n", data.index(b"\n") + 1) + 1
    # every bit of the two header lines, and one bit of every body byte (the bit rotates
    # with the position so every bit index is exercised); the property test adds more
    flips = [(i, b) for i in range(header) for b in range(8)]
    flips += [(i, i % 8) for i in range(header, len(data))]
    for i, bit in flips:
        damaged = bytearray(data)
        damaged[i] ^= 1 << bit
        message = _parse_fails(damaged, manifest)
        assert "campus.hmap" in message, (i, bit, message)


@pytest.fixture(scope="module")
def saved(tmp_path_factory):
    root = tmp_path_factory.mktemp("flips")
    manifest = save_topological(_map(), root)
    return manifest, manifest.read_bytes(), root / "campus.nodes" / "hall.lmap"


@settings(max_examples=100, deadline=None)
@given(where=st.floats(0, 1, exclude_max=True), bit=st.integers(0, 7), node=st.booleans())
def test_flipped_bits_anywhere_are_caught(saved, where, bit, node):
    manifest, data, node_file = saved
    target = bytearray(node_file.read_bytes() if node else data)
    target[int(where * len(target))] ^= 1 << bit
    if not node:
        assert "campus.hmap" in _parse_fails(target, manifest)
        return
    original = node_file.read_bytes()
    node_file.write_bytes(bytes(target))
    try:
        assert "hall.lmap" in _parse_fails(data, manifest)
    finally:
        node_file.write_bytes(original)


def test_every_byte_of_a_node_file_is_checked(tmp_path):
    manifest = save_topological(_map(), tmp_path)
    node_file = tmp_path / "campus.nodes" / "entrance.lmap"
    data = node_file.read_bytes()
    for i in range(len(data)):
        damaged = bytearray(data)
        damaged[i] ^= 1 << ((3 * i) % 8)
        node_file.write_bytes(bytes(damaged))
        message = _loads_fail(manifest, r"entrance\.lmap: node 'entrance' of .*campus\.hmap")
        assert "CRC-32" in message, (i, message)


def test_truncation_is_caught(tmp_path):
    manifest = save_topological(_map(), tmp_path)
    data = manifest.read_bytes()
    for n in range(len(data)):
        _parse_fails(data[:n], manifest, "campus.hmap")
    manifest.write_bytes(data[:-1])
    _loads_fail(manifest, r"campus\.hmap: body: checksum mismatch")
    manifest.write_bytes(data)
    node_file = tmp_path / "campus.nodes" / "hall.lmap"
    node_file.write_bytes(node_file.read_bytes()[:-1])
    _loads_fail(manifest, r"hall\.lmap: node 'hall' .*bytes but the manifest recorded")


def test_missing_and_swapped_node_files_are_caught(tmp_path):
    manifest = save_topological(_map(), tmp_path)
    nodes = tmp_path / "campus.nodes"
    hall = (nodes / "hall.lmap").read_bytes()
    (nodes / "hall.lmap").write_bytes((nodes / "entrance.lmap").read_bytes())
    _loads_fail(manifest, r"hall\.lmap: node 'hall' of .*swapped with another node's")
    (nodes / "hall.lmap").unlink()
    _loads_fail(manifest, r"hall\.lmap: node 'hall' .*landmark map is missing")
    (nodes / "hall.lmap").write_bytes(hall)
    _assert_same(_map(), load_topological(manifest))


def test_not_a_hybrid_map_and_newer_versions(tmp_path):
    path = tmp_path / "x.hmap"
    for data in (b"", b"hello\n", b"exanav landmark map\nFormat version:\t1\n"):
        path.write_bytes(data)
        _loads_fail(path, r"x\.hmap: line 1: not an exanav hybrid map")
    manifest = save_topological(_map(), tmp_path)
    text = manifest.read_bytes()
    newer = text.replace(
        b"format version 1\n", f"format version {HYBRID_FORMAT_VERSION + 1}\n".encode()
    )
    manifest.write_bytes(newer)
    _loads_fail(manifest, r"campus\.hmap: format version: written by format version 2.*upgrade")
    manifest.write_bytes(text.replace(b"body CRC-32: ", b"body crc-32: "))
    _loads_fail(manifest, r"line 2: expected 'body CRC-32")
    with pytest.raises(FileNotFoundError):
        load_topological(tmp_path / "none.hmap")


def _edit_node(field, value, index=0):
    return lambda body: body["nodes"][index].__setitem__(field, value)


def _edit_edge(field, value, index=0):
    return lambda body: body["edges"][index].__setitem__(field, value)


@pytest.mark.parametrize(
    ("edit", "message"),
    [
        (lambda b: b.__setitem__("name", 5), "name: must be a string, got 5"),
        (lambda b: b.__setitem__("image_size", [320]), r"image_size: must be \[width, height\]"),
        (lambda b: b.__setitem__("image_size", [320, 2.5]), "image_size height: must be an int"),
        (lambda b: b.__setitem__("image_size", [True, 240]), "image_size width: must be an int"),
        (lambda b: b.__setitem__("nodes", {}), "nodes: must be a JSON list, got dict"),
        (lambda b: b.pop("route"), "body: fields must be .*; missing route"),
        (lambda b: b.__setitem__("extra", 1), "body: fields must be .*; unknown 'extra'"),
        (lambda b: b["nodes"].__setitem__(0, "entrance"), r"nodes\[0\]: must be a JSON object"),
        (_edit_node("bytes", -1), "node 'entrance' bytes: must be an integer in"),
        (_edit_node("crc32", "c0ffee"), "node 'entrance' crc32: must be an integer"),
        (_edit_node("crc32", 2**32), "node 'entrance' crc32: must be an integer in"),
        (_edit_node("description", None), "node 'entrance' description: must be a string"),
        (_edit_node("bytes", 10, index=2), "an untaught node .* must have null bytes and crc32"),
        (_edit_node("name", "hall"), "node 'hall': appears twice"),
        (_edit_node("name", "../hall"), "node '../hall': node name '../hall' must be"),
        (_edit_node("file", "../../etc/x.lmap"), "node 'entrance' file: '../../etc/x.lmap' must"),
        (_edit_node("file", "/abs/x.lmap"), "node 'entrance' file: '/abs/x.lmap' must"),
        (_edit_node("file", "campus.nodes/hall.lmap"), r"hall\.lmap: node 'entrance' of"),
        (_edit_edge("length_m", -2.0), "edge 'corridor': edge 'corridor': length_m=-2.0 must be"),
        (_edit_edge("length_m", 0), "length_m=0.0 must be finite and > 0"),
        (_edit_edge("length_m", "21.5"), "edge 'corridor' length_m: must be a number"),
        (_edit_edge("recorded", "measured"), "recorded='measured' must be one of"),
        (_edit_edge("source", 3), "edge 'corridor' source: must be a string, got 3"),
        (_edit_edge("name", "ramp"), "edge 'ramp': appears twice"),
        (lambda b: b["route"][1].__setitem__("kind", "path"), r"route\[1\]: step kind='path'"),
        (
            lambda b: b["route"].reverse(),
            r"campus\.hmap: map: route\[1\] crosses node 'yard' but the walk is at node",
        ),
        (lambda b: b["edges"].pop(), r"map: route\[5\] follows edge 'lane', which is not in"),
        (lambda b: b.__setitem__("scheme", "orb"), "map: node 'entrance': its landmarks use"),
    ],
)
def test_bad_fields_name_the_record(tmp_path, edit, message):
    manifest = save_topological(_map(), tmp_path)
    _rewrite_body(manifest, edit)
    text = _loads_fail(manifest, message)
    assert text.startswith(f"map file {manifest}") or "campus.nodes" in text


@pytest.mark.parametrize(
    ("old", "new", "message"),
    [
        ('"length_m": 21.5', '"length_m": NaN', "body: not valid JSON .*NaN is not a number"),
        ('"length_m": 21.5', '"length_m": -Infinity', "body: not valid JSON"),
        ('"length_m": 21.5', '"length_m": 1e400', "edge 'corridor': .*length_m=inf must be"),
        ('"name": "campus",', '"name": "campus", "name": "x",', "body: .*duplicate key 'name'"),
        ('"route": [', '"route": [[', "body: not valid JSON"),
    ],
)
def test_bad_json_text_is_refused(tmp_path, old, new, message):
    manifest = save_topological(_map(), tmp_path)
    body = manifest.read_text(encoding="utf-8").split("\n", 2)[2]
    assert old in body
    _store_body(manifest, body.replace(old, new, 1))
    _loads_fail(manifest, rf"campus\.hmap: {message}")


# ------------------------------------------------------------------------- atomicity


def _fail_on(monkeypatch, suffix):
    real = tio.atomic_write_bytes

    def writer(path, data, **options):
        if str(path).endswith(suffix):
            raise OSError(f"disk full writing {path}")
        return real(path, data, **options)

    monkeypatch.setattr(tio, "atomic_write_bytes", writer)


@pytest.mark.parametrize("fail", [".hmap", "yard.lmap"])
def test_a_failed_save_leaves_the_previous_map_loadable(tmp_path, monkeypatch, fail):
    old = _map()
    manifest = save_topological(old, tmp_path)
    new = _map()
    new.nodes["entrance"].landmarks = _route(7)  # changed bytes
    new.nodes["yard"].landmarks = _route(8)  # newly taught
    new.edges["ramp"] = dataclasses.replace(new.edges["ramp"], length_m=8.0)
    _fail_on(monkeypatch, fail)
    with pytest.raises(OSError, match="disk full"):
        save_topological(new, tmp_path)
    _assert_same(old, load_topological(manifest))
    monkeypatch.undo()
    save_topological(new, tmp_path)
    _assert_same(new, load_topological(manifest))


def test_changed_nodes_alternate_files_and_stale_ones_go(tmp_path):
    tmap = _map()
    manifest = save_topological(tmap, tmp_path)
    nodes = tmp_path / "campus.nodes"
    tmap.nodes["entrance"].landmarks = _route(9)
    save_topological(tmap, tmp_path)
    assert sorted(p.name for p in nodes.iterdir()) == ["entrance~1.lmap", "hall.lmap"]
    tmap.nodes["entrance"].landmarks = _route(10)
    del tmap.nodes["hall"].landmarks.segments[0]
    save_topological(tmap, tmp_path)
    assert sorted(p.name for p in nodes.iterdir()) == ["entrance.lmap", "hall~1.lmap"]
    _assert_same(tmap, load_topological(manifest))
    for node in tmap.nodes.values():
        node.landmarks = None
    save_topological(tmap, tmp_path)
    assert not nodes.exists()
    _assert_same(tmap, load_topological(manifest))


# ----------------------------------------------------------------------------- store


def test_store_kinds_and_names_unique_across_kinds(tmp_path):
    store = MapStore(tmp_path)
    store.save("hall", _route(4))
    assert store.kind("hall") == "landmark"
    path = store.save_topological("hall", _map())
    assert path == tmp_path / "hall.hmap" and not (tmp_path / "hall.lmap").exists()
    assert store.names() == ["hall"] and store.kind("hall") == "hybrid"
    loaded = store.load_topological("hall")
    assert loaded.name == "hall" and loaded.equals(dataclasses.replace(_map(), name="hall"))
    assert isinstance(store.load_any("hall"), TopologicalMap)
    with pytest.raises(ValueError, match="map 'hall' is a hybrid map, but a landmark map"):
        store.load("hall")
    store.save("campus", _route(5), format="text")
    with pytest.raises(ValueError, match="map 'campus' is a landmark map, but a hybrid map"):
        store.load_topological("campus")
    with pytest.raises(ValueError, match="is a landmark map"):
        store.hybrid_info("campus")
    assert isinstance(store.load_any("campus"), Route)
    store.save("hall", _route(4))  # a landmark map replaces the hybrid one and its nodes
    assert store.kind("hall") == "landmark"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["campus.txt", "hall.lmap"]
    with pytest.raises(ValueError, match="tmap=Route must be"):
        store.save_topological("x", _route(1))
    with pytest.raises(ValueError, match=r"map name 'x\.hmap'"):
        store.save_topological("x.hmap", _map())
    with pytest.raises(FileNotFoundError, match="no map named 'nope'"):
        store.kind("nope")


def test_store_hybrid_info(tmp_path):
    store = MapStore(tmp_path)
    tmap = _map()
    store.save_topological("campus", tmap)
    info = store.info("campus")
    assert info == store.hybrid_info("campus")
    d = info.as_dict()
    manifest = tmp_path / "campus.hmap"
    node_sizes = {p.stem: p.stat().st_size for p in (tmp_path / "campus.nodes").iterdir()}
    assert d["kind"] == "hybrid" and d["path"] == str(manifest) and d["scheme"] == "star-brief"
    assert d["manifest_bytes"] == manifest.stat().st_size
    assert d["bytes"] == manifest.stat().st_size + sum(node_sizes.values())
    hall = tmap.nodes["hall"].landmarks
    assert d["nodes"][1] == {
        "name": "hall",
        "taught": True,
        "segments": 3,
        "landmarks": hall.n_landmarks,
        "length_m": hall.length_m,
        "bytes": node_sizes["hall"],
    }
    assert d["nodes"][2] == {
        "name": "yard",
        "taught": False,
        "segments": 0,
        "landmarks": 0,
        "length_m": 0.0,
        "bytes": 0,
    }
    assert d["edges"][1] == {
        "name": "ramp",
        "from": "hall",
        "to": "yard",
        "length_m": 7.25,
        "recorded": "typed",
    }
    assert d["route"][:2] == [
        {"kind": "node", "name": "entrance"},
        {"kind": "edge", "name": "corridor"},
    ]
    assert d["path_length_m"] == tmap.path_length_m
    assert d["landmark_length_m"] == tmap.landmark_length_m
    assert d["length_m"] == tmap.length_m
    assert d["closed"] is True and d["untaught_nodes"] == ["yard"]
    json.dumps(d, allow_nan=False)


def test_store_scan_sets_bad_files_aside(tmp_path):
    store = MapStore(tmp_path)
    store.save("corridor", _route(1))
    store.save_topological("campus", _map())
    store.save("cut", _route(2))
    (tmp_path / "cut.lmap").write_bytes((tmp_path / "cut.lmap").read_bytes()[:-20])
    (tmp_path / "README.txt").write_text("these are my maps\n")
    store.save_topological("broken", _map())
    (tmp_path / "broken.nodes" / "hall.lmap").unlink()
    (tmp_path / "notes about maps.txt").write_text("not a map name: ignored\n")
    listing = store.scan()
    assert [(i.name, i.kind) for i in listing.maps] == [
        ("campus", "hybrid"),
        ("corridor", "landmark"),
    ]
    bad = {b.name: b for b in listing.bad}
    assert sorted(bad) == ["README", "broken", "cut"]
    assert bad["README"].path == tmp_path / "README.txt"
    assert "not an exanav landmark map" in bad["README"].error
    assert "truncated" in bad["cut"].error
    assert "hall.lmap" in bad["broken"].error and "missing" in bad["broken"].error
    assert all("\n" not in b.error for b in listing.bad)


def test_store_prefers_the_newer_file_when_a_crash_left_both(tmp_path):
    store = MapStore(tmp_path)
    store.save_topological("hall", _map())
    landmark = tmp_path / "hall.lmap"
    landmark.write_bytes(dumps_binary(_route(3)))  # as if save() stopped before the clean-up
    hybrid = tmp_path / "hall.hmap"
    os.utime(hybrid, ns=(1_000_000_000, 1_000_000_000))
    os.utime(landmark, ns=(2_000_000_000, 2_000_000_000))
    assert store.kind("hall") == "landmark" and store.load("hall").equals(_route(3))
    os.utime(hybrid, ns=(3_000_000_000, 3_000_000_000))
    assert store.kind("hall") == "hybrid" and store.path("hall") == hybrid
    assert store.names() == ["hall"]
