"""Atomic file writes: a crash never leaves a half-written map, recording or report.

The data goes to a temporary file in the same directory, is flushed and fsync'ed, and is
then renamed over the target (``os.replace`` is atomic on POSIX and Windows); the
directory is fsync'ed so the rename survives a power cut, and so is the parent of every
directory the write had to create. A failed fsync raises ``OSError``: the data may not be
on disk, and saying so beats a map that vanishes at the next power cut. (A filesystem
that cannot sync directories at all answers EINVAL; there is nothing more to do there.)
The file gets the permissions a plain write would give it: the existing target's, or 0666
less the umask for a new file.

Temporary files are named ``.<target name>.<writer pid>.<random>.tmp``. A writer killed
mid-write (``kill -9``, power cut) leaves its temporary behind; the next write of the
same target, and :func:`remove_stale_temporaries`, remove those whose writer process no
longer runs, and never touch one that a live process is still writing.
"""

from __future__ import annotations

import errno
import os
import re
import tempfile
from pathlib import Path

__all__ = ["atomic_write_bytes", "atomic_write_text", "remove_stale_temporaries"]

_TEMP = re.compile(r"\.(?P<target>.+)\.(?P<pid>[1-9][0-9]{0,9})\.[a-z0-9_]{8}\.tmp")


def atomic_write_bytes(
    path: str | os.PathLike[str], data: bytes, *, mtime_ns: int | None = None
) -> Path:
    """Write ``data`` to ``path`` atomically and return the path.

    Parameters
    ----------
    path : path
        The target; missing parent directories are created (and made durable).
    data : bytes
    mtime_ns : int, optional
        Modification time to give the file [ns since the epoch], set before the rename
        (:class:`exanav.maps.store.MapStore` uses it to make a new map file strictly newer than
        the one it replaces).

    Raises
    ------
    OSError
        If writing, renaming or syncing fails, or the target exists and is not a regular
        file (a device such as /dev/null, a directory, a pipe: renaming over it would
        replace it). On an error before the rename the target is left untouched and the
        temporary file removed.
    """
    target = Path(path)
    if (target.exists() or target.is_symlink()) and not target.is_file():
        raise OSError(errno.EEXIST, "exists and is not a regular file; refusing to replace "
                      "it (choose a file path)", str(target))
    _make_parents(target.parent)
    _remove_stale(target.parent, target.name)
    fd, tmp = tempfile.mkstemp(
        prefix=f".{target.name}.{os.getpid()}.", suffix=".tmp", dir=target.parent
    )
    try:
        # mkstemp creates the file 0600; the file written is an ordinary one, so it gets
        # the mode a plain open() would give it: an existing target's, else 0666 less umask
        os.chmod(tmp, _mode_for(target))
        with os.fdopen(fd, "wb") as handle:
            handle.write(data)
            handle.flush()
            if mtime_ns is not None:
                os.utime(handle.fileno(), ns=(mtime_ns, mtime_ns))
            os.fsync(handle.fileno())
        os.replace(tmp, target)
    except BaseException:
        try:
            os.unlink(tmp)
        except FileNotFoundError:
            pass
        raise
    _fsync_directory(target.parent)
    return target


def atomic_write_text(path: str | os.PathLike[str], text: str, encoding: str = "utf-8") -> Path:
    """Write ``text`` to ``path`` atomically (see :func:`atomic_write_bytes`)."""
    return atomic_write_bytes(path, text.encode(encoding))


def remove_stale_temporaries(directory: str | os.PathLike[str]) -> list[Path]:
    """Remove the temporary files that killed writers left in ``directory``; return them.

    Only files named as this module names them (module notes) whose writer process is
    gone are removed.
    """
    return _remove_stale(Path(directory), None)


def _remove_stale(directory: Path, target_name: str | None) -> list[Path]:
    removed = []
    try:
        entries = list(os.scandir(directory))
    except FileNotFoundError:
        return removed
    for entry in entries:
        match = _TEMP.fullmatch(entry.name)
        if match is None or (target_name is not None and match["target"] != target_name):
            continue
        if _process_alive(int(match["pid"])) or not entry.is_file(follow_symlinks=False):
            continue
        try:
            os.unlink(entry.path)
        except FileNotFoundError:  # another writer removed it first
            continue
        removed.append(Path(entry.path))
    return removed


def _process_alive(pid: int) -> bool:
    if pid == os.getpid():
        return True  # this process's own writes are never stale
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except (PermissionError, OverflowError, OSError):
        return True  # another user's live process, or a pid we cannot ask about: keep it
    return True


def _make_parents(directory: Path) -> None:
    """Create ``directory`` and its missing ancestors, fsync'ing each new entry's parent."""
    missing = []
    probe = directory
    while not probe.is_dir():
        missing.append(probe)
        if probe.parent == probe:
            break
        probe = probe.parent
    for new in reversed(missing):
        try:
            os.mkdir(new)
        except FileExistsError:
            if not new.is_dir():
                raise
            continue
        _fsync_directory(new.parent)


def _fsync_directory(directory: Path) -> None:
    if os.name == "nt":  # Windows cannot open a directory; NTFS journals the rename
        return
    fd = os.open(directory, os.O_RDONLY)
    try:
        os.fsync(fd)
    except OSError as exc:
        if exc.errno != errno.EINVAL:  # EINVAL: this filesystem cannot sync directories
            raise OSError(
                exc.errno, f"could not make the write durable: fsync of directory "
                f"{directory} failed ({exc.strerror})"
            ) from None
    finally:
        os.close(fd)


def _mode_for(target: Path) -> int:
    try:
        return target.stat().st_mode & 0o7777
    except FileNotFoundError:
        umask = os.umask(0)
        os.umask(umask)
        return 0o666 & ~umask
