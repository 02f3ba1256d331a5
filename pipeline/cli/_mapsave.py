"""Saving what ``teach``, ``teach --hybrid`` and ``explore`` made, so that it cannot be lost.

One behaviour for the three commands:

- Before the robot moves, :func:`check_target` makes sure the map can be saved: the name is
  valid, the maps directory can be created and written and has room
  (:data:`MIN_FREE_BYTES`), and no map of that name would be replaced without
  ``--overwrite``. (Completing a map that ``explore`` made is what ``teach --hybrid`` is
  for, so that needs no ``--overwrite``.)
- When a save replaces a map, the old one is first copied to ``NAME.bak``
  (:func:`backup_name`), a map like any other: ``exanav replay --map NAME.bak`` replays
  it, and a later replacement replaces the backup.
- A save that fails anyway (the disk filled up during the run, the directory went away)
  writes the map to a fallback maps directory, ``./exanav-unsaved-maps`` or else a new
  temporary directory, and :class:`MapNotSavedError` names it.
"""

from __future__ import annotations

import argparse
import logging
import shutil
import tempfile
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from exanav.pipeline.cli.common import UsageError

__all__ = [
    "FALLBACK_DIR_NAME",
    "MIN_FREE_BYTES",
    "MapNotSavedError",
    "SavedMap",
    "add_overwrite_argument",
    "backup_name",
    "check_target",
    "check_writable",
    "save_map",
]

_log = logging.getLogger(__name__)

#: Free space the maps directory needs before a teach starts [bytes]. A floor, not a
#: promise: a metre taught in the simulator is about 0.3 MB, so a long route may need
#: more, and a save that fails still goes to the fallback directory.
MIN_FREE_BYTES = 16 * 2**20
#: The fallback maps directory, in the current directory, for a map whose save failed.
FALLBACK_DIR_NAME = "exanav-unsaved-maps"


class MapNotSavedError(OSError):
    """The map could not be saved where it was asked for; the message says where it went."""


@dataclass(frozen=True)
class SavedMap:
    """Where a map was saved.

    Attributes
    ----------
    path : Path
        The file written (a landmark map, or a hybrid map's manifest).
    backup : str or None
        The name the replaced map is kept under, or None when nothing was replaced.
    note : str
        One clause for the user about the backup ("" when there is none).
    """

    path: Path
    backup: str | None
    note: str


def add_overwrite_argument(parser: argparse.ArgumentParser, *aliases: str) -> None:
    """Add ``--overwrite`` (and ``aliases``): replace a map of the same name, keeping a backup."""
    parser.add_argument(
        "--overwrite", *aliases, dest="overwrite", action="store_true",
        help="replace a map of the same name (refused without it); the old map is kept as "
             "NAME.bak",
    )


def backup_name(name: str) -> str:
    """Return the name a replaced map ``name`` is kept under."""
    return f"{name}.bak"


def check_writable(root: Path) -> None:
    """Create ``root`` if needed and make sure a map can be written there.

    Raises
    ------
    UsageError
        If it cannot be created, is not a directory, cannot be written, or has less than
        :data:`MIN_FREE_BYTES` free; the message names the directory and the fix.
    """
    fix = "pass --maps-dir DIR (or set EXANAV_MAPS_DIR) with a writable DIR"
    if root.exists() and not root.is_dir():
        raise UsageError(f"maps directory {root} is not a directory; {fix}")
    try:
        root.mkdir(parents=True, exist_ok=True)
        with tempfile.TemporaryFile(dir=root):
            pass
    except OSError as exc:
        raise UsageError(f"maps directory {root} cannot be written ({exc.strerror or exc}); "
                         f"{fix}") from None
    free = shutil.disk_usage(root).free
    if free < MIN_FREE_BYTES:
        raise UsageError(f"maps directory {root} has {free // 1024} KiB free and a map needs "
                         f"up to {MIN_FREE_BYTES // 2**20} MiB; free some space or {fix}")


def check_target(store: Any, name: str, *, overwrite: bool, completing: bool = False) -> None:
    """Refuse, before teaching, a map that could not be saved or would silently replace one.

    Parameters
    ----------
    store : exanav.maps.store.MapStore
    name : str
        The ``--map`` name.
    overwrite : bool
        ``--overwrite`` was given.
    completing : bool
        The existing map ``name`` is being completed (an explored map, ``teach --hybrid``).

    Raises
    ------
    UsageError
        With the fix: another name, ``--overwrite``, or another ``--maps-dir``.
    ValueError
        If ``name`` is not a valid map name.
    """
    store.check_name(name)
    exists = name in store.names()
    if exists:
        try:
            store.check_name(backup_name(name))
        except ValueError:
            raise UsageError(f"map name {name!r} is too long to keep a backup of the map it "
                             f"replaces ({backup_name(name)!r}); pick a shorter --map") from None
    if exists and not (overwrite or completing):
        raise UsageError(f"map {name!r} exists in {store.root}; pick another --map name, or "
                         f"pass --overwrite to replace it (the old map is kept as "
                         f"{backup_name(name)})")
    check_writable(Path(store.root))


def _keep_backup(store: Any, name: str) -> tuple[str | None, str]:
    """Copy the map ``name`` (if any) to its backup name; return (backup, note)."""
    if name not in store.names():
        return None, ""
    backup = backup_name(name)
    try:
        old = store.load_any(name)
    except (ValueError, OSError) as exc:
        _log.warning("the old map %r cannot be read (%s); it is replaced without a backup",
                     name, exc)
        return None, f"the old map {name!r} could not be read and was not kept"
    if store.kind(name) == "hybrid":
        store.save_topological(backup, old)
    else:
        fmt = "text" if store.path(name).suffix == ".txt" else "binary"
        store.save(backup, old, format=fmt)
    return backup, f"the previous map {name!r} is kept as {backup!r}"


def save_map(store: Any, name: str, save: Callable[[Any, str], Path], *, what: str) -> SavedMap:
    """Save map ``name`` with ``save(store, name)``; keep a backup; never lose the map.

    Parameters
    ----------
    store : exanav.maps.store.MapStore
    name : str
    save : callable
        ``save(store, name) -> Path`` writes the map (``MapStore.save`` or
        ``MapStore.save_topological`` bound to the map).
    what : str
        ``"map"`` or ``"hybrid map"``, for the message.

    Returns
    -------
    SavedMap

    Raises
    ------
    MapNotSavedError
        If the map could not be saved in ``store``; the message names the fallback maps
        directory it was saved in instead (or says that none could be written).
    """
    root = Path(store.root)
    try:
        backup, note = _keep_backup(store, name)
        return SavedMap(save(store, name), backup, note)
    except OSError as exc:
        error = exc
    store_type = type(store)
    here = Path.cwd() / FALLBACK_DIR_NAME
    tried = [str(here)]
    if here.resolve() != root.resolve():
        try:
            path = save(store_type(here), name)
        except OSError:
            pass
        else:
            raise MapNotSavedError(_rescued(what, name, root, error, path)) from error
    try:
        folder = Path(tempfile.mkdtemp(prefix="exanav-unsaved-maps-"))
        path = save(store_type(folder), name)
    except OSError:
        tried.append(tempfile.gettempdir())
        raise MapNotSavedError(f"could not save {what} {name!r} in {root} "
                               f"({error.strerror or error}) nor in {', '.join(tried)}: the "
                               "taught route is lost") from error
    raise MapNotSavedError(_rescued(what, name, root, error, path)) from error


def _rescued(what: str, name: str, root: Path, error: OSError, path: Path) -> str:
    return (f"could not save {what} {name!r} in {root} ({error.strerror or error}); it is "
            f"kept in {path.parent}: replay it with --maps-dir {path.parent}, or move "
            f"{name}.* from there into {root} once there is room")
