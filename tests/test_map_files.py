"""Map files survive crashes: a format switch cut short, writers killed with SIGKILL at
random points, temporaries they leave, new directories and failed directory fsyncs."""

from __future__ import annotations

import errno
import multiprocessing
import os
import signal
import stat
import time
from pathlib import Path

import numpy as np
import pytest

import exanav.maps.atomic as atomic
from exanav.maps.atomic import atomic_write_bytes, remove_stale_temporaries
from exanav.maps.io import MapFormatError
from exanav.maps.landmarks import Route, Segment
from exanav.maps.store import MapStore
from exanav.maps.topological import Node, Step, TopologicalMap


def _route(tag: int, n_landmarks: int = 3) -> Route:
    rng = np.random.default_rng(tag)
    f = rng.random(n_landmarks)
    seg = Segment(0.1 * tag, 1.0 + tag, rng.integers(0, 256, (n_landmarks, 32), np.uint8),
                  rng.integers(1, 9, n_landmarks), rng.random((n_landmarks, 2)) * 300,
                  rng.random((n_landmarks, 2)) * 200, f, f + 1.0)
    return Route([seg], name=f"route {tag}")


def _hybrid(tag: int, n_landmarks: int = 3) -> TopologicalMap:
    return TopologicalMap("m", "star-brief", nodes={"a": Node("a", _route(tag, n_landmarks))},
                          route=[Step("node", "a")])


class _Crash(BaseException):
    """Stands for the process dying between two steps of a save."""


def _crash_on_unlink(monkeypatch) -> None:
    def unlink(self, missing_ok=False):
        raise _Crash(f"killed before removing {self}")

    monkeypatch.setattr(Path, "unlink", unlink)


@pytest.mark.parametrize(("first", "then"), [("binary", "text"), ("text", "binary")])
def test_a_format_switch_cut_short_loads_the_new_map(tmp_path, monkeypatch, first, then):
    store = MapStore(tmp_path)
    store.save("m", _route(1), format=first)
    with monkeypatch.context() as patch:
        _crash_on_unlink(patch)
        with pytest.raises(_Crash):
            store.save("m", _route(2), format=then)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["m.lmap", "m.txt"]  # both left
    assert store.load("m").equals(_route(2))
    assert store.info("m").format == then
    store.save("m", _route(3), format=first)  # the next save tidies up
    suffix = ".lmap" if first == "binary" else ".txt"
    assert sorted(p.name for p in tmp_path.iterdir()) == [f"m{suffix}"]


def test_a_landmark_save_over_a_hybrid_map_cut_short_loads_the_landmark_map(tmp_path,
                                                                            monkeypatch):
    store = MapStore(tmp_path)
    store.save_topological("m", _hybrid(4))
    with monkeypatch.context() as patch:
        _crash_on_unlink(patch)
        with pytest.raises(_Crash):
            store.save("m", _route(5))
    assert (tmp_path / "m.hmap").exists() and store.kind("m") == "landmark"
    assert store.load("m").equals(_route(5))


def test_equally_new_files_are_refused_as_ambiguous(tmp_path):
    store = MapStore(tmp_path)
    store.save("m", _route(1))
    (tmp_path / "m.txt").write_bytes(b"copied in by hand")
    stamp = (tmp_path / "m.lmap").stat().st_mtime_ns
    os.utime(tmp_path / "m.txt", ns=(stamp, stamp))
    with pytest.raises(MapFormatError, match=r"m\.lmap and m\.txt are equally new.*remove"):
        store.load("m")
    (bad,) = store.scan().bad
    assert bad.name == "m" and "ambiguous" in bad.error


def _dead_pid() -> int:
    ctx = multiprocessing.get_context("fork")
    child = ctx.Process(target=os._exit, args=(0,))
    child.start()
    child.join()
    return child.pid


def test_stale_temporaries_are_removed_and_live_ones_kept(tmp_path):
    dead = _dead_pid()
    stale = tmp_path / f".m.lmap.{dead}.abcd_123.tmp"
    live = tmp_path / f".m.lmap.{os.getppid()}.abcd_123.tmp"  # the pytest runner's parent
    foreign = tmp_path / ".m.lmap.backup.tmp"
    other = tmp_path / f".other.lmap.{dead}.zzzzzzzz.tmp"
    for path in (stale, live, foreign, other):
        path.write_bytes(b"half a map")
    store = MapStore(tmp_path)
    store.save("m", _route(1))
    assert not stale.exists() and live.exists() and foreign.exists() and other.exists()
    assert store.scan().maps[0].name == "m"  # scanning removes every killed writer's file
    assert not other.exists() and live.exists() and foreign.exists()
    assert remove_stale_temporaries(tmp_path / "missing") == []


def test_new_directories_and_renames_are_fsynced(tmp_path, monkeypatch):
    synced: list[Path] = []
    real = atomic._fsync_directory
    monkeypatch.setattr(atomic, "_fsync_directory", lambda d: (synced.append(d), real(d)))
    atomic_write_bytes(tmp_path / "a" / "b" / "m.lmap", b"x")
    assert synced == [tmp_path, tmp_path / "a", tmp_path / "a" / "b"]
    assert stat.S_IMODE((tmp_path / "a").stat().st_mode) & 0o700 == 0o700


def _fsync_failing_on_directories(code: int):
    real = os.fsync

    def fsync(fd: int) -> None:
        if stat.S_ISDIR(os.fstat(fd).st_mode):
            raise OSError(code, os.strerror(code))
        real(fd)

    return fsync


def test_a_failed_directory_fsync_is_an_error(tmp_path, monkeypatch):
    monkeypatch.setattr(os, "fsync", _fsync_failing_on_directories(errno.EIO))
    with pytest.raises(OSError, match=f"fsync of directory {tmp_path}"):
        atomic_write_bytes(tmp_path / "m.lmap", b"x")
    # a filesystem that cannot sync directories at all is not an error
    monkeypatch.setattr(os, "fsync", _fsync_failing_on_directories(errno.EINVAL))
    assert atomic_write_bytes(tmp_path / "m.lmap", b"y").read_bytes() == b"y"


# ------------------------------------------------------------------------------ kill -9


def _writer(root: str, started, done) -> None:
    """Save map 'm' over and over, switching formats and kinds, until killed."""
    store = MapStore(root)
    tag = done.value
    while True:
        tag += 1
        started.value = tag
        if tag % 5 == 0:
            store.save_topological("m", _hybrid(tag, 40))
        else:
            store.save("m", _route(tag, 40 + tag % 7), format="text" if tag % 3 else "binary")
        done.value = tag


def _loaded(store: MapStore) -> int:
    """The tag of the map now stored (its route's name, or its node's route's)."""
    value = store.load_any("m")
    route = value if isinstance(value, Route) else value.nodes["a"].landmarks
    tag = int(route.name.split()[1])
    expected = _route(tag, len(route.segments[0]))
    assert route.equals(expected), f"map {tag} is not what was written"
    return tag


def test_writers_killed_at_random_points_leave_the_old_or_the_new_map(tmp_path):
    ctx = multiprocessing.get_context("fork")
    store = MapStore(tmp_path)
    store.save("m", _route(0, 40))
    rng = np.random.default_rng(7)
    started, done = ctx.Value("q", 0), ctx.Value("q", 0)
    seen = set()
    for _ in range(25):
        child = ctx.Process(target=_writer, args=(str(tmp_path), started, done), daemon=True)
        child.start()
        time.sleep(float(rng.uniform(0.0, 0.05)))  # a random point of some write
        os.kill(child.pid, signal.SIGKILL)
        child.join()
        tag = _loaded(store)
        assert tag in (done.value, started.value), (tag, done.value, started.value)
        seen.add(tag == started.value)
        done.value = max(tag, done.value)
    store.save("m", _route(999, 40))  # the next write and scan clean what the kills left
    store.scan()
    leftovers = [p.name for p in tmp_path.rglob("*.tmp")]
    assert leftovers == []
    assert _loaded(store) == 999
