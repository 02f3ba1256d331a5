"""Hybrid (topological) map files: a small versioned manifest plus the nodes' landmark maps.

A map ``NAME`` in a maps directory is the manifest ``NAME.hmap`` and the landmark maps of
its taught nodes, ``NAME.nodes/<node>.lmap`` in the binary format of :mod:`exanav.maps.io`.

Manifest (``.hmap``), format version 1: UTF-8 text, three parts::

    exanav hybrid map, format version 1
    body CRC-32: 0cd9dcdc
    {
     "name": "campus",
     "scheme": "star-brief",
     "image_size": [320, 240],
     "nodes": [
      {"name": "a", "description": "door", "file": "campus.nodes/a.lmap", "bytes": 355, ...},
      {"name": "b", "description": "", "file": null, "bytes": null, "crc32": null}
     ],
     "edges": [
      {"name": "ab", "source": "a", "target": "b", "length_m": 12.5, "recorded": "driven"}
     ],
     "route": [
      {"kind": "node", "name": "a"},
      {"kind": "edge", "name": "ab"}
     ]
    }

(Values illustrative; ``...`` stands for ``"crc32": 2238521362``.) One line per field, node,
edge and step.

The first line is fixed but for the version number; the second holds the CRC-32 of every
byte after it (the JSON body), as 8 lowercase hex digits. Both lines are compared exactly,
so that one flipped bit anywhere is caught. A node not taught yet has ``file``, ``bytes``
and ``crc32`` null; a taught node's ``file`` is relative to the maps directory and its
``bytes`` and ``crc32`` are those of the whole node file, so a node file that was damaged,
truncated, replaced or swapped with another node's is caught too. Lengths are metres;
numbers are written in their shortest exact form, so round trips are exact.

Writing (:func:`save_topological`) is atomic per file (:mod:`exanav.maps.atomic`) and ordered:
node maps first, the manifest last. The manifest is the commit point: a crash before it
leaves the previous manifest and the node files it names untouched, because a node map
whose bytes change is written under a second name (``<node>~1.lmap``, ``~`` cannot occur
in a name) while the previous manifest still names the first. Node files that no
manifest names any more are removed after the commit. One writer at a time per map.

Loading (:func:`load_topological`) checks the title, version, CRC, every field's type and
range, the graph (:meth:`exanav.maps.topological.TopologicalMap.validate`) and every node file's
size and CRC-32; any damage raises :class:`exanav.maps.io.MapFormatError` naming the file, the
record and the problem.
"""

from __future__ import annotations

import itertools
import json
import logging
import os
import re
import zlib
from dataclasses import dataclass, field
from pathlib import Path, PurePosixPath
from typing import Any

from exanav.maps.atomic import atomic_write_bytes
from exanav.maps.io import (
    BINARY_SUFFIX,
    MapFormatError,
    dumps_binary,
    loads_binary,
    loads_strict_json,
)
from exanav.maps.topological import Edge, Node, Step, TopologicalMap

__all__ = [
    "HYBRID_FORMAT_VERSION",
    "HYBRID_SUFFIX",
    "NODES_SUFFIX",
    "TopologicalFiles",
    "delete_topological",
    "load_topological",
    "load_topological_files",
    "loads_topological",
    "save_topological",
]

HYBRID_FORMAT_VERSION = 1
HYBRID_SUFFIX = ".hmap"
NODES_SUFFIX = ".nodes"
_TITLE = "exanav hybrid map, format version "
_TITLE_LINE = re.compile(r"exanav hybrid map, format version ([1-9][0-9]{0,8})")
_CRC_LINE = re.compile(r"body CRC-32: ([0-9a-f]{8})")
_SECOND_SLOT = "~"
_log = logging.getLogger(__name__)


@dataclass(frozen=True)
class TopologicalFiles:
    """The files a loaded hybrid map was read from.

    Attributes
    ----------
    manifest : Path
    manifest_bytes : int
        Size of the manifest file.
    node_files : dict of str to Path
        The map file of every taught node, by node name.
    node_bytes : dict of str to int
        Their sizes (checked against the manifest).
    """

    manifest: Path
    manifest_bytes: int
    node_files: dict[str, Path] = field(default_factory=dict)
    node_bytes: dict[str, int] = field(default_factory=dict)

    @property
    def total_bytes(self) -> int:
        """Manifest plus node maps."""
        return self.manifest_bytes + sum(self.node_bytes.values())


# ------------------------------------------------------------------------------ write


def _manifest(tmap: TopologicalMap, files: dict[str, tuple[str, int, int]]) -> bytes:
    nodes = []
    for node in tmap.nodes.values():
        rel, size, crc = files.get(node.name, (None, None, None))
        nodes.append(
            {
                "name": node.name,
                "description": node.description,
                "file": rel,
                "bytes": size,
                "crc32": crc,
            }
        )
    body = {
        "name": tmap.name,
        "scheme": tmap.scheme,
        "image_size": [int(tmap.image_size[0]), int(tmap.image_size[1])],
        "nodes": nodes,
        "edges": [
            {
                "name": e.name,
                "source": e.source,
                "target": e.target,
                "length_m": e.length_m,
                "recorded": e.recorded,
            }
            for e in tmap.edges.values()
        ],
        "route": [{"kind": s.kind, "name": s.name} for s in tmap.route],
    }
    data = _layout(body).encode()
    head = f"{_TITLE}{HYBRID_FORMAT_VERSION}\nbody CRC-32: {zlib.crc32(data):08x}\n"
    return head.encode() + data


def _layout(body: dict) -> str:
    """JSON with one line per field, and one line per node, edge and step."""

    def one(value: Any) -> str:
        return json.dumps(value, ensure_ascii=False, allow_nan=False)

    lines = []
    for key, value in body.items():
        if isinstance(value, list) and value and isinstance(value[0], dict):
            items = ",\n".join(f"  {one(item)}" for item in value)
            lines.append(f" {one(key)}: [\n{items}\n ]")
        else:
            lines.append(f" {one(key)}: {one(value)}")
    return "{\n" + ",\n".join(lines) + "\n}\n"


def _committed_files(manifest: Path) -> dict[str, tuple[int, int]]:
    """Node files (relative name -> (bytes, crc32)) the current manifest names, if readable."""
    try:
        body = _read_body(manifest.read_bytes(), str(manifest))
    except (OSError, MapFormatError):
        # nothing readable to preserve: the new map may take any file name
        return {}
    files = {}
    for entry in body.get("nodes", []) if isinstance(body, dict) else []:
        if isinstance(entry, dict) and isinstance(entry.get("file"), str):
            files[entry["file"]] = (entry.get("bytes"), entry.get("crc32"))
    return files


def save_topological(
    tmap: TopologicalMap, root: str | os.PathLike[str], *, mtime_ns: int | None = None
) -> Path:
    """Write ``tmap`` into the maps directory ``root``; return the manifest's path.

    Parameters
    ----------
    tmap : TopologicalMap
        Validated first (:meth:`TopologicalMap.validate`).
    root : path
        The maps directory; created if missing.
    mtime_ns : int, optional
        Modification time to give the manifest [ns since the epoch]
        (:func:`exanav.maps.atomic.atomic_write_bytes`).

    Returns
    -------
    Path
        ``root / (tmap.name + ".hmap")``.

    Raises
    ------
    ValueError
        If ``tmap`` is not valid (nothing is written then).

    Notes
    -----
    See the module notes for the order of writes and what a crash leaves behind.
    """
    tmap.validate()
    root = Path(root)
    manifest = root / f"{tmap.name}{HYBRID_SUFFIX}"
    nodes_dir = f"{tmap.name}{NODES_SUFFIX}"
    committed = _committed_files(manifest)
    files: dict[str, tuple[str, int, int]] = {}
    for node in tmap.nodes.values():
        if node.landmarks is None:
            continue
        data = dumps_binary(node.landmarks)
        crc = zlib.crc32(data)
        for generation in itertools.count():
            slot = "" if generation == 0 else f"{_SECOND_SLOT}{generation}"
            rel = f"{nodes_dir}/{node.name}{slot}{BINARY_SUFFIX}"
            # a slot the committed manifest names with other bytes must stay as it is
            if committed.get(rel, (len(data), crc)) == (len(data), crc):
                break
        target = root / rel
        if not (target.is_file() and target.read_bytes() == data):
            atomic_write_bytes(target, data)
        files[node.name] = (rel, len(data), crc)
    atomic_write_bytes(manifest, _manifest(tmap, files), mtime_ns=mtime_ns)
    try:
        _collect_garbage(root / nodes_dir, {root / rel for rel, _, _ in files.values()})
    except OSError as exc:  # the map is saved; stale node files only waste space
        _log.warning("saved %s but could not remove stale node maps: %s", manifest, exc)
    return manifest


def _collect_garbage(nodes_dir: Path, keep: set[Path]) -> None:
    if not nodes_dir.is_dir():
        return
    for path in nodes_dir.iterdir():
        if path.suffix == BINARY_SUFFIX and path.is_file() and path not in keep:
            path.unlink()
    if not any(nodes_dir.iterdir()):
        nodes_dir.rmdir()


def delete_topological(manifest: str | os.PathLike[str]) -> None:
    """Remove a hybrid map: its manifest first (the commit point), then its node maps.

    Only ``*.lmap`` files of ``NAME.nodes`` are removed, and the folder if it is then empty.
    """
    manifest = Path(manifest)
    manifest.unlink(missing_ok=True)
    _collect_garbage(manifest.with_suffix(NODES_SUFFIX), set())


# ------------------------------------------------------------------------------- read


class _Body:
    """Typed access to the JSON body, raising MapFormatError with the record's name."""

    def __init__(self, path: str) -> None:
        self.path = path

    def error(self, record: str, problem: str) -> MapFormatError:
        return MapFormatError(self.path, record, problem)

    def obj(self, value: Any, record: str, keys: tuple[str, ...]) -> dict:
        if not isinstance(value, dict):
            raise self.error(record, f"must be a JSON object, got {type(value).__name__}")
        missing = [k for k in keys if k not in value]
        extra = [k for k in value if k not in keys]
        if missing or extra:
            raise self.error(
                record,
                f"fields must be {', '.join(keys)}"
                + (f"; missing {', '.join(missing)}" if missing else "")
                + (f"; unknown {', '.join(repr(k) for k in extra)}" if extra else ""),
            )
        return value

    def items(self, value: Any, record: str) -> list:
        if not isinstance(value, list):
            raise self.error(record, f"must be a JSON list, got {type(value).__name__}")
        return value

    def text(self, value: Any, record: str) -> str:
        if not isinstance(value, str):
            raise self.error(record, f"must be a string, got {value!r}")
        return value

    def integer(self, value: Any, record: str, low: int, high: int) -> int:
        if isinstance(value, bool) or not isinstance(value, int) or not low <= value <= high:
            raise self.error(record, f"must be an integer in [{low}, {high}], got {value!r}")
        return value

    def number(self, value: Any, record: str) -> float:
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise self.error(record, f"must be a number, got {value!r}")
        return float(value)


def _read_body(data: bytes, path: str) -> Any:
    """Check the two header lines and the CRC; return the parsed JSON body."""
    first = data.find(b"\n")
    if not data.startswith(_TITLE.encode()) or first < 0:
        raise MapFormatError(
            path, "line 1", f"not an exanav hybrid map (no {_TITLE.strip()!r} line)"
        )
    match = _TITLE_LINE.fullmatch(data[:first].decode("ascii", "replace"))
    if match is None:
        raise MapFormatError(
            path, "line 1", f"damaged title line {data[:first][:60].decode('ascii', 'replace')!r}"
        )
    version = int(match.group(1))
    if version > HYBRID_FORMAT_VERSION:
        raise MapFormatError(
            path,
            "format version",
            f"written by format version {version}, but this exanav reads versions up to "
            f"{HYBRID_FORMAT_VERSION}; upgrade exanav to load it",
        )
    second = data.find(b"\n", first + 1)
    if second < 0:
        raise MapFormatError(path, "line 2", "file ends before the body CRC-32 (truncated?)")
    line = data[first + 1 : second].decode("ascii", "replace")
    match = _CRC_LINE.fullmatch(line)
    if match is None:
        raise MapFormatError(
            path, "line 2", f"expected 'body CRC-32: <8 lowercase hex digits>', got {line[:60]!r}"
        )
    body = data[second + 1 :]
    if zlib.crc32(body) != int(match.group(1), 16):
        raise MapFormatError(
            path,
            "body",
            f"checksum mismatch: the {len(body)}-byte JSON body is damaged or truncated",
        )
    try:
        return loads_strict_json(body)
    except (UnicodeDecodeError, ValueError) as exc:
        raise MapFormatError(path, "body", f"not valid JSON ({exc})") from None


def _node_file(root: Path, rel: str, path: str, record: str) -> Path:
    parts = PurePosixPath(rel).parts
    if (
        "\\" in rel
        or PurePosixPath(rel).is_absolute()
        or len(parts) != 2
        or any(p in ("", ".", "..") for p in parts)
        or not rel.endswith(BINARY_SUFFIX)
    ):
        raise MapFormatError(
            path,
            f"{record} file",
            f"{rel!r} must be 'NAME{NODES_SUFFIX}/<file>{BINARY_SUFFIX}' inside the maps directory",
        )
    return root.joinpath(*parts)


def load_topological_files(
    path: str | os.PathLike[str],
) -> tuple[TopologicalMap, TopologicalFiles]:
    """Read a hybrid map and say which files (and how many bytes) it came from.

    Parameters
    ----------
    path : path
        The manifest, ``NAME.hmap``.

    Returns
    -------
    tmap : TopologicalMap
        Validated.
    files : TopologicalFiles

    Raises
    ------
    FileNotFoundError
        If the manifest does not exist.
    MapFormatError
        If the manifest or a node file is damaged, missing, or from a newer version.
    """
    manifest = Path(path)
    return _parse(manifest.read_bytes(), manifest)


def loads_topological(data: bytes, path: str | os.PathLike[str]) -> TopologicalMap:
    """Parse manifest bytes as if they were the file ``path`` (node files are read).

    Parameters
    ----------
    data : bytes
        The manifest's contents.
    path : path
        Where the manifest is (or would be): node files are found relative to its folder,
        and errors name it.

    Raises
    ------
    MapFormatError
        As :func:`load_topological_files`.
    """
    return _parse(bytes(data), Path(path))[0]


def _parse(data: bytes, manifest: Path) -> tuple[TopologicalMap, TopologicalFiles]:
    where = str(manifest)
    body = _read_body(data, where)
    r = _Body(where)
    body = r.obj(body, "body", ("name", "scheme", "image_size", "nodes", "edges", "route"))
    name = r.text(body["name"], "name")
    scheme = r.text(body["scheme"], "scheme")
    size = r.items(body["image_size"], "image_size")
    if len(size) != 2:
        raise r.error("image_size", f"must be [width, height], got {size!r}")
    width = r.integer(size[0], "image_size width", 1, 1 << 16)
    height = r.integer(size[1], "image_size height", 1, 1 << 16)

    nodes: dict[str, Node] = {}
    node_files: dict[str, Path] = {}
    node_bytes: dict[str, int] = {}
    for i, entry in enumerate(r.items(body["nodes"], "nodes")):
        rec = f"nodes[{i}]"
        entry = r.obj(entry, rec, ("name", "description", "file", "bytes", "crc32"))
        node_name = r.text(entry["name"], f"{rec} name")
        rec = f"node {node_name!r}"
        if node_name in nodes:
            raise r.error(rec, "appears twice in the node list")
        description = r.text(entry["description"], f"{rec} description")
        route = None
        if entry["file"] is None:
            if entry["bytes"] is not None or entry["crc32"] is not None:
                raise r.error(rec, "an untaught node (file null) must have null bytes and crc32")
        else:
            rel = r.text(entry["file"], f"{rec} file")
            size_b = r.integer(entry["bytes"], f"{rec} bytes", 0, 1 << 40)
            crc = r.integer(entry["crc32"], f"{rec} crc32", 0, (1 << 32) - 1)
            node_path = _node_file(manifest.parent, rel, where, rec)
            route = _load_node(node_path, rec, where, size_b, crc)
            node_files[node_name] = node_path
            node_bytes[node_name] = size_b
        try:
            nodes[node_name] = Node(node_name, route, description)
        except ValueError as exc:
            raise r.error(rec, str(exc)) from None

    edges: dict[str, Edge] = {}
    for i, entry in enumerate(r.items(body["edges"], "edges")):
        rec = f"edges[{i}]"
        entry = r.obj(entry, rec, ("name", "source", "target", "length_m", "recorded"))
        edge_name = r.text(entry["name"], f"{rec} name")
        rec = f"edge {edge_name!r}"
        if edge_name in edges:
            raise r.error(rec, "appears twice in the edge list")
        try:
            edges[edge_name] = Edge(
                edge_name,
                r.text(entry["source"], f"{rec} source"),
                r.text(entry["target"], f"{rec} target"),
                r.number(entry["length_m"], f"{rec} length_m"),
                r.text(entry["recorded"], f"{rec} recorded"),
            )
        except ValueError as exc:
            if isinstance(exc, MapFormatError):
                raise
            raise r.error(rec, str(exc)) from None

    route_steps: list[Step] = []
    for i, entry in enumerate(r.items(body["route"], "route")):
        rec = f"route[{i}]"
        entry = r.obj(entry, rec, ("kind", "name"))
        try:
            route_steps.append(
                Step(r.text(entry["kind"], f"{rec} kind"), r.text(entry["name"], f"{rec} name"))
            )
        except ValueError as exc:
            if isinstance(exc, MapFormatError):
                raise
            raise r.error(rec, str(exc)) from None

    tmap = TopologicalMap(name, scheme, nodes, edges, route_steps, (width, height))
    try:
        tmap.validate()
    except ValueError as exc:
        raise r.error("map", str(exc)) from None
    return tmap, TopologicalFiles(manifest, len(data), node_files, node_bytes)


def _load_node(node_path: Path, record: str, manifest: str, size: int, crc: int):
    rec = f"{record} of {manifest}"
    try:
        data = node_path.read_bytes()
    except FileNotFoundError:
        raise MapFormatError(
            node_path,
            rec,
            "the node's landmark map is missing; restore it, or teach the node again",
        ) from None
    if len(data) != size:
        raise MapFormatError(
            node_path,
            rec,
            f"{len(data)} bytes but the manifest recorded {size}: the file was truncated, "
            "changed or swapped with another node's",
        )
    if zlib.crc32(data) != crc:
        raise MapFormatError(
            node_path,
            rec,
            f"CRC-32 {zlib.crc32(data):08x} but the manifest recorded {crc:08x}: the file is "
            "damaged, or was changed or swapped with another node's",
        )
    return loads_binary(data, str(node_path), checked=True)


def load_topological(path: str | os.PathLike[str]) -> TopologicalMap:
    """Read the hybrid map whose manifest is ``path`` (see :func:`load_topological_files`)."""
    return load_topological_files(path)[0]
