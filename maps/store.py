"""The maps directory: named landmark and hybrid maps for ``exanav teach / replay / maps``.

The directory is, in order: the ``root`` argument (the CLI's ``--maps-dir``),
``$EXANAV_MAPS_DIR``, ``$XDG_DATA_HOME/exanav/maps``, ``~/.local/share/exanav/maps``
(Windows: ``%LOCALAPPDATA%/exanav/maps``). A map ``NAME`` is one of

- a landmark map (thesis chapter 5): the file ``NAME.lmap`` (binary) or ``NAME.txt``
  (text), :mod:`exanav.maps.io`;
- a hybrid map (chapter 7): the manifest ``NAME.hmap`` and its node maps in
  ``NAME.nodes/``, :mod:`exanav.maps.topological_io`.

A name is unique across kinds: saving a map replaces any other file of that name. The new
file is written first (atomically, :mod:`exanav.maps.atomic`) with a modification time strictly
later than every other file of that name, and the others are removed after it; should a
crash between the two leave both, the newest file is the map. Two files of one name that
are equally new (copied in by hand) are refused as ambiguous, naming both. Listing the
directory (:meth:`MapStore.scan`) removes temporary files that killed writers left.
"""

from __future__ import annotations

import dataclasses
import os
import sys
import time
from dataclasses import dataclass
from pathlib import Path

from exanav.maps.atomic import remove_stale_temporaries
from exanav.maps.io import BINARY_SUFFIX, TEXT_SUFFIX, MapFormatError, load_map, save_map
from exanav.maps.landmarks import Route
from exanav.maps.names import NAME_PATTERN, check_name
from exanav.maps.topological import Edge, Step, TopologicalMap
from exanav.maps.topological_io import (
    HYBRID_SUFFIX,
    delete_topological,
    load_topological_files,
    save_topological,
)

__all__ = [
    "BadMapFile",
    "HybridMapInfo",
    "HybridNodeInfo",
    "MapInfo",
    "MapListing",
    "MapStore",
    "default_maps_dir",
]

_SUFFIXES = (BINARY_SUFFIX, TEXT_SUFFIX, HYBRID_SUFFIX)


def default_maps_dir() -> Path:
    """Return the default maps directory (see module notes)."""
    env = os.environ.get("EXANAV_MAPS_DIR")
    if env:
        return Path(env)
    if sys.platform == "win32" and os.environ.get("LOCALAPPDATA"):
        return Path(os.environ["LOCALAPPDATA"]) / "exanav" / "maps"
    base = os.environ.get("XDG_DATA_HOME") or str(Path.home() / ".local" / "share")
    return Path(base) / "exanav" / "maps"


@dataclass(frozen=True)
class MapInfo:
    """Summary of one stored map (``exanav maps show``).

    Attributes
    ----------
    name : str
    path : Path
    format : str
        ``"binary"`` or ``"text"``.
    bytes : int
        File size.
    segments : int
    length_m : float
        Sum of segment lengths [m].
    landmarks : int
        Total landmarks.
    segment_lengths_m : tuple of float
    segment_landmarks : tuple of int
    scheme : str
    """

    name: str
    path: Path
    format: str
    bytes: int
    segments: int
    length_m: float
    landmarks: int
    segment_lengths_m: tuple[float, ...]
    segment_landmarks: tuple[int, ...]
    scheme: str

    kind = "landmark"

    def as_dict(self) -> dict:
        """JSON-ready fields."""
        return {
            "name": self.name,
            "kind": self.kind,
            "path": str(self.path),
            "format": self.format,
            "bytes": self.bytes,
            "segments": self.segments,
            "length_m": self.length_m,
            "landmarks": self.landmarks,
            "segment_lengths_m": list(self.segment_lengths_m),
            "segment_landmarks": list(self.segment_landmarks),
            "scheme": self.scheme,
        }


@dataclass(frozen=True)
class HybridNodeInfo:
    """Summary of one node of a hybrid map.

    Attributes
    ----------
    name : str
    taught : bool
        False for an open area without landmarks yet.
    segments, landmarks : int
        Of the node's landmark route (0 if not taught).
    length_m : float
        Length of the node's landmark route [m] (0 if not taught).
    bytes : int
        Size of the node's map file (0 if not taught).
    """

    name: str
    taught: bool
    segments: int
    landmarks: int
    length_m: float
    bytes: int

    def as_dict(self) -> dict:
        """JSON-ready fields."""
        return dataclasses.asdict(self)


@dataclass(frozen=True)
class HybridMapInfo:
    """Summary of one stored hybrid map (``exanav maps show``).

    Attributes
    ----------
    name : str
    path : Path
        The manifest.
    bytes : int
        Manifest plus node maps.
    manifest_bytes : int
    nodes : tuple of HybridNodeInfo
        In the map's node order.
    edges : tuple of Edge
    route : tuple of Step
    path_length_m, landmark_length_m, length_m : float
        Over the route: edges followed, nodes crossed, and both [m].
    scheme : str
    closed : bool
        The route ends where it starts.
    untaught_nodes : tuple of str
        Route nodes without landmarks yet.
    """

    name: str
    path: Path
    bytes: int
    manifest_bytes: int
    nodes: tuple[HybridNodeInfo, ...]
    edges: tuple[Edge, ...]
    route: tuple[Step, ...]
    path_length_m: float
    landmark_length_m: float
    length_m: float
    scheme: str
    closed: bool
    untaught_nodes: tuple[str, ...]

    kind = "hybrid"

    @property
    def landmarks(self) -> int:
        """Landmarks over all nodes."""
        return sum(n.landmarks for n in self.nodes)

    def as_dict(self) -> dict:
        """JSON-ready fields."""
        return {
            "name": self.name,
            "kind": self.kind,
            "path": str(self.path),
            "bytes": self.bytes,
            "manifest_bytes": self.manifest_bytes,
            "nodes": [n.as_dict() for n in self.nodes],
            "edges": [
                {
                    "name": e.name,
                    "from": e.source,
                    "to": e.target,
                    "length_m": e.length_m,
                    "recorded": e.recorded,
                }
                for e in self.edges
            ],
            "route": [{"kind": s.kind, "name": s.name} for s in self.route],
            "path_length_m": self.path_length_m,
            "landmark_length_m": self.landmark_length_m,
            "length_m": self.length_m,
            "landmarks": self.landmarks,
            "scheme": self.scheme,
            "closed": self.closed,
            "untaught_nodes": list(self.untaught_nodes),
        }


@dataclass(frozen=True)
class BadMapFile:
    """A file in the maps directory that could not be read as a map.

    Attributes
    ----------
    name : str
        The map name it would have.
    path : Path
    error : str
        One line: what is wrong with it.
    """

    name: str
    path: Path
    error: str

    def as_dict(self) -> dict:
        """JSON-ready fields."""
        return {"name": self.name, "path": str(self.path), "error": self.error}


@dataclass(frozen=True)
class MapListing:
    """What :meth:`MapStore.scan` found: the readable maps and the files that are not."""

    maps: tuple[MapInfo | HybridMapInfo, ...]
    bad: tuple[BadMapFile, ...]


class MapStore:
    """Named landmark and hybrid maps in one directory (see module notes).

    Parameters
    ----------
    root : path, optional
        The directory; None uses :func:`default_maps_dir`. It is created on first save.
    """

    def __init__(self, root: str | os.PathLike[str] | None = None) -> None:
        self.root = Path(root) if root is not None else default_maps_dir()

    @staticmethod
    def check_name(name: str) -> str:
        """Return ``name`` if it is a valid map name, else raise ValueError."""
        return check_name(name, "map name")

    def names(self) -> list[str]:
        """Sorted names of the maps (both kinds) in the directory."""
        if not self.root.is_dir():
            return []
        found = {
            p.stem
            for p in self.root.iterdir()
            if p.suffix in _SUFFIXES and NAME_PATTERN.fullmatch(p.stem) and p.is_file()
        }
        return sorted(found)

    def _files(self, name: str) -> list[Path]:
        """Return the files of map ``name`` that exist, newest first."""
        found = []
        for suffix in _SUFFIXES:
            candidate = self.root / f"{name}{suffix}"
            try:
                stat = candidate.stat()
            except (FileNotFoundError, NotADirectoryError):
                continue
            if candidate.is_file():
                found.append((stat.st_mtime_ns, candidate))
        found.sort(key=lambda item: item[0], reverse=True)
        if len(found) > 1 and found[0][0] == found[1][0]:
            raise MapFormatError(
                self.root / name,
                "files",
                f"{found[0][1].name} and {found[1][1].name} are equally new, so which one is "
                "the map is ambiguous; remove the one that is not wanted",
            )
        return [path for _, path in found]

    def _newer_than_all(self, name: str) -> int:
        """Return a modification time [ns] after every file of map ``name``, and not before now."""
        latest = 0
        for suffix in _SUFFIXES:
            try:
                latest = max(latest, (self.root / f"{name}{suffix}").stat().st_mtime_ns)
            except (FileNotFoundError, NotADirectoryError):
                continue
        return max(time.time_ns(), latest + 1)

    def path(self, name: str) -> Path:
        """Return the file of map ``name``: the newest of its files (module notes).

        Raises
        ------
        FileNotFoundError
            If there is no such map; the message lists the maps that exist.
        MapFormatError
            If two files of that name are equally new.
        """
        self.check_name(name)
        files = self._files(name)
        if files:
            return files[0]
        have = ", ".join(self.names()) or "none"
        raise FileNotFoundError(
            f"no map named {name!r} in {self.root} (maps there: {have}); teach one with "
            f"'exanav teach --map {name}' or pass --maps-dir"
        )

    def kind(self, name: str) -> str:
        """Return ``"landmark"`` or ``"hybrid"``: the kind of map ``name``.

        Raises
        ------
        FileNotFoundError
            If there is no such map.
        """
        return "hybrid" if self.path(name).suffix == HYBRID_SUFFIX else "landmark"

    def save(self, name: str, route: Route, *, format: str = "binary") -> Path:
        """Save ``route`` as landmark map ``name`` atomically; return the file written.

        Any other map of that name (the other landmark format, or a hybrid map) is removed
        once the new file is in place.
        """
        self.check_name(name)
        if format not in ("binary", "text"):
            raise ValueError(f"format={format!r} must be 'binary' or 'text'")
        suffix = BINARY_SUFFIX if format == "binary" else TEXT_SUFFIX
        other = self.root / f"{name}{TEXT_SUFFIX if format == 'binary' else BINARY_SUFFIX}"
        written = save_map(route, self.root / f"{name}{suffix}", format=format,
                           mtime_ns=self._newer_than_all(name))
        other.unlink(missing_ok=True)  # one file per name: the new map replaces the old one
        delete_topological(self.root / f"{name}{HYBRID_SUFFIX}")
        return written

    def save_topological(self, name: str, tmap: TopologicalMap) -> Path:
        """Save ``tmap`` as hybrid map ``name``; return the manifest written.

        The map is stored under ``name`` (its ``name`` field is set to it in the file, so
        saving under another name makes a copy). A landmark map of that name is removed
        once the manifest is in place.

        Raises
        ------
        ValueError
            If ``name`` or the map is not valid (:meth:`TopologicalMap.validate`).
        """
        self.check_name(name)
        if not isinstance(tmap, TopologicalMap):
            raise ValueError(
                f"tmap={type(tmap).__name__} must be a exanav.maps.topological.TopologicalMap; "
                "save landmark routes with save()"
            )
        if tmap.name != name:
            tmap = dataclasses.replace(tmap, name=name)
        written = save_topological(tmap, self.root, mtime_ns=self._newer_than_all(name))
        for suffix in (BINARY_SUFFIX, TEXT_SUFFIX):
            (self.root / f"{name}{suffix}").unlink(missing_ok=True)
        return written

    def _wrong_kind(self, name: str, kind: str, want: str) -> ValueError:
        return ValueError(
            f"map {name!r} is a {kind} map, but a {want} map is needed here; "
            "'exanav maps' lists the maps and their kinds"
        )

    def load(self, name: str) -> Route:
        """Load landmark map ``name``.

        Raises
        ------
        ValueError
            If ``name`` is a hybrid map (use :meth:`load_topological` or :meth:`load_any`).
        """
        path = self.path(name)
        if path.suffix == HYBRID_SUFFIX:
            raise self._wrong_kind(name, "hybrid", "landmark")
        return load_map(path)

    def load_topological(self, name: str) -> TopologicalMap:
        """Load hybrid map ``name``.

        Raises
        ------
        ValueError
            If ``name`` is a landmark map (use :meth:`load` or :meth:`load_any`).
        """
        path = self.path(name)
        if path.suffix != HYBRID_SUFFIX:
            raise self._wrong_kind(name, "landmark", "hybrid")
        return load_topological_files(path)[0]

    def load_any(self, name: str) -> Route | TopologicalMap:
        """Load map ``name`` of either kind."""
        path = self.path(name)
        if path.suffix == HYBRID_SUFFIX:
            return load_topological_files(path)[0]
        return load_map(path)

    def info(self, name: str) -> MapInfo | HybridMapInfo:
        """Summarise map ``name``: a :class:`MapInfo`, or a :class:`HybridMapInfo`."""
        path = self.path(name)
        if path.suffix == HYBRID_SUFFIX:
            return self._hybrid_info(name, path)
        route = load_map(path)
        return MapInfo(
            name=name,
            path=path,
            format="binary" if path.suffix == BINARY_SUFFIX else "text",
            bytes=path.stat().st_size,
            segments=len(route.segments),
            length_m=route.length_m,
            landmarks=route.n_landmarks,
            segment_lengths_m=tuple(seg.s for seg in route.segments),
            segment_landmarks=tuple(len(seg) for seg in route.segments),
            scheme=route.scheme,
        )

    def hybrid_info(self, name: str) -> HybridMapInfo:
        """Summarise hybrid map ``name``.

        Raises
        ------
        ValueError
            If ``name`` is a landmark map (use :meth:`info`).
        """
        path = self.path(name)
        if path.suffix != HYBRID_SUFFIX:
            raise self._wrong_kind(name, "landmark", "hybrid")
        return self._hybrid_info(name, path)

    def _hybrid_info(self, name: str, path: Path) -> HybridMapInfo:
        tmap, files = load_topological_files(path)
        nodes = tuple(
            HybridNodeInfo(
                name=node.name,
                taught=node.landmarks is not None,
                segments=len(node.landmarks.segments) if node.landmarks is not None else 0,
                landmarks=node.landmarks.n_landmarks if node.landmarks is not None else 0,
                length_m=node.length_m,
                bytes=files.node_bytes.get(node.name, 0),
            )
            for node in tmap.nodes.values()
        )
        return HybridMapInfo(
            name=name,
            path=path,
            bytes=files.total_bytes,
            manifest_bytes=files.manifest_bytes,
            nodes=nodes,
            edges=tuple(tmap.edges.values()),
            route=tuple(tmap.route),
            path_length_m=tmap.path_length_m,
            landmark_length_m=tmap.landmark_length_m,
            length_m=tmap.length_m,
            scheme=tmap.scheme,
            closed=tmap.closed,
            untaught_nodes=tuple(tmap.untaught_nodes()),
        )

    def scan(self) -> MapListing:
        """Summarise every map in the directory, setting aside the files that cannot be read.

        Returns
        -------
        MapListing
            ``maps``: the readable maps by name; ``bad``: one :class:`BadMapFile` per map
            whose file is damaged, from a newer version, or not a map at all (a stray
            ``README.txt``), with its one-line error.

        Raises
        ------
        OSError
            If the directory itself cannot be read.
        """
        maps: list[MapInfo | HybridMapInfo] = []
        bad: list[BadMapFile] = []
        if self.root.is_dir():
            remove_stale_temporaries(self.root)
        for name in self.names():
            try:
                maps.append(self.info(name))
            except (ValueError, OSError) as exc:
                try:
                    path = self.path(name)
                except FileNotFoundError:  # removed while listing
                    continue
                except MapFormatError:  # ambiguous: name the directory entry
                    path = self.root / name
                bad.append(BadMapFile(name, path, " ".join(str(exc).split())))
        return MapListing(tuple(maps), tuple(bad))
