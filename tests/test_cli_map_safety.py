"""A taught map is never lost and never replaced silently: teach, teach --hybrid, explore."""

from __future__ import annotations

import errno
import json
import time
from pathlib import Path

import pytest

from exanav.maps.landmarks import Route, Segment
from exanav.maps.store import MapStore
from exanav.pipeline.cli import _mapsave, main
from exanav.pipeline.cli._mapsave import MapNotSavedError, save_map

WORLD = {
    "name": "lane", "description": "a 1 m route on a short lane", "seed": 1,
    "extent": [-4, -8, 12, 8], "resolution_m": 0.05, "ground": "grass",
    "surfaces": [{"kind": "path", "name": "lane", "material": "asphalt", "width_m": 2.0,
                  "points": [[0, 0], [8, 0]]}],
    "objects": [{"type": "building", "footprint": [[9, -6], [10, -6], [10, 6], [9, 6]],
                 "height_m": 6}],
    "start": [0.5, 0, 0],
    "routes": {"lane": {"waypoints": [[0.5, 0], [1.5, 0]]}},
}


@pytest.fixture
def teach(tmp_path):
    world = tmp_path / "lane.json"
    world.write_text(json.dumps(WORLD))
    return ["teach", "--map", "m", "--sim", str(world), "--auto", "--device", "cpu"]


def _old_map(root: Path) -> Route:
    route = Route([Segment.empty(0.0, 2.5, 32)], scheme="star-brief")
    MapStore(root).save("m", route)
    return route


def _one_error_line(err: str) -> str:
    """The one error line on stderr; a run's progress lines before it are not errors."""
    assert "Traceback" not in err, err
    errors = [line for line in err.strip().splitlines() if ": error: " in line]
    assert len(errors) == 1, err
    assert err.strip().splitlines()[-1] == errors[0], err  # nothing after it
    return errors[0]


def test_teach_refuses_to_replace_a_map_before_the_robot_moves(tmp_path, teach, capsys,
                                                                 monkeypatch):
    _old_map(tmp_path / "maps")
    monkeypatch.setattr("exanav.pipeline.cli.teach.build_plant", _must_not_open)
    assert main([*teach, "--maps-dir", str(tmp_path / "maps")]) == 2
    line = _one_error_line(capsys.readouterr().err)
    assert "map 'm' exists" in line and "--overwrite" in line and "m.bak" in line
    assert MapStore(tmp_path / "maps").load("m").segments[0].s == 2.5


def test_overwrite_keeps_the_replaced_map_as_a_backup(tmp_path, teach, capsys):
    d = tmp_path / "maps"
    _old_map(d)
    assert main([*teach, "--maps-dir", str(d), "--overwrite", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["backup"] == "m.bak" and out["segments"] == 1
    store = MapStore(d)
    assert store.load("m.bak").segments[0].s == 2.5  # the old map, intact
    assert store.load("m").segments[0].s == pytest.approx(1.0, abs=0.1)  # the new one


def _must_not_open(*args, **kwargs):
    raise AssertionError("the plant was opened before the maps directory was checked")


@pytest.mark.parametrize("make_bad", ["under_a_file", "a_file"])
def test_an_unusable_maps_dir_is_refused_before_teaching(tmp_path, teach, capsys, monkeypatch,
                                                           make_bad):
    (tmp_path / "file").write_text("not a directory")
    bad = tmp_path / "file" / "maps" if make_bad == "under_a_file" else tmp_path / "file"
    monkeypatch.setattr("exanav.pipeline.cli.teach.build_plant", _must_not_open)
    assert main([*teach, "--maps-dir", str(bad)]) == 2
    line = _one_error_line(capsys.readouterr().err)
    assert str(bad) in line and "--maps-dir" in line


def test_a_full_maps_dir_is_refused_before_teaching(tmp_path, teach, capsys, monkeypatch):
    class Usage:
        free = 1024

    monkeypatch.setattr(_mapsave.shutil, "disk_usage", lambda path: Usage)
    monkeypatch.setattr("exanav.pipeline.cli.teach.build_plant", _must_not_open)
    assert main([*teach, "--maps-dir", str(tmp_path / "maps")]) == 2
    line = _one_error_line(capsys.readouterr().err)
    assert "1 KiB free" in line and "16 MiB" in line


def test_a_failed_save_keeps_the_route_in_the_fallback_dir(tmp_path, teach, capsys, monkeypatch):
    d = tmp_path / "maps"
    real_save = MapStore.save

    def disk_full(self, name, route, **kwargs):
        if Path(self.root) == d:
            raise OSError(errno.ENOSPC, "No space left on device")
        return real_save(self, name, route, **kwargs)

    monkeypatch.setattr(MapStore, "save", disk_full)
    monkeypatch.chdir(tmp_path)
    assert main([*teach, "--maps-dir", str(d)]) == 2
    line = _one_error_line(capsys.readouterr().err)
    rescue = tmp_path / "exanav-unsaved-maps"
    assert "No space left on device" in line and f"--maps-dir {rescue}" in line
    assert MapStore(rescue).load("m").segments[0].s == pytest.approx(1.0, abs=0.1)


def _store_failing_under(broken: Path) -> type:
    """Return a maps-directory class whose saves fail anywhere under ``broken``."""

    class Store:
        def __init__(self, root):
            self.root = Path(root)

        def names(self):
            return []

        def save(self, name, data):
            if self.root.is_relative_to(broken):
                raise OSError(errno.EROFS, "Read-only file system")
            self.root.mkdir(parents=True, exist_ok=True)
            path = self.root / f"{name}.lmap"
            path.write_text(data)
            return path

    return Store


def test_save_falls_back_to_a_temporary_dir_when_the_current_one_fails(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    store = _store_failing_under(tmp_path)(tmp_path / "maps")
    with pytest.raises(MapNotSavedError, match="Read-only file system") as exc:
        save_map(store, "m", lambda s, n: s.save(n, "route"), what="map")
    rescued = Path(str(exc.value).split("--maps-dir ")[1].split(",")[0])
    assert rescued.name.startswith("exanav-unsaved-maps-") and not str(rescued).startswith(
        str(tmp_path))
    assert (rescued / "m.lmap").read_text() == "route"
    (rescued / "m.lmap").unlink()
    rescued.rmdir()


def test_save_says_the_route_is_lost_only_when_nothing_can_be_written(tmp_path, monkeypatch):
    import tempfile

    monkeypatch.chdir(tmp_path)
    monkeypatch.setattr(tempfile, "tempdir", str(tmp_path / "tmp"))
    (tmp_path / "tmp").mkdir()
    store = _store_failing_under(tmp_path)(tmp_path / "maps")
    with pytest.raises(MapNotSavedError, match="the taught route is lost"):
        save_map(store, "m", lambda s, n: s.save(n, "route"), what="map")


def test_completing_an_explored_map_keeps_the_explored_one(tmp_path):
    from exanav.maps.topological import Edge, Node, Step, TopologicalMap
    from exanav.pipeline.cli._mapsave import check_target

    store = MapStore(tmp_path)
    explored = TopologicalMap("yard", "star-brief", {"a": Node("a"), "b": Node("b")},
                              {"ab": Edge("ab", "a", "b", 6.1, "explored")}, [Step("edge", "ab")])
    store.save_topological("yard", explored)
    check_target(store, "yard", overwrite=False, completing=True)  # no --overwrite needed
    done = TopologicalMap("yard", "star-brief", {"a": Node("a"), "b": Node("b")},
                          {"ab": Edge("ab", "a", "b", 6.5, "driven")}, [Step("edge", "ab")])
    saved = save_map(store, "yard", lambda s, n: s.save_topological(n, done), what="hybrid map")
    assert saved.backup == "yard.bak" and "kept as 'yard.bak'" in saved.note
    assert store.load_topological("yard.bak").edges["ab"].length_m == 6.1
    assert store.load_topological("yard").edges["ab"].length_m == 6.5


def test_explore_refuses_to_replace_a_map_and_says_how(tmp_path, capsys):
    _old_map(tmp_path)
    start = time.monotonic()
    assert main(["explore", "--map", "m", "--sim", "plaza", "--maps-dir", str(tmp_path)]) == 2
    assert time.monotonic() - start < 10  # refused before the world is built
    line = _one_error_line(capsys.readouterr().err)
    assert "--overwrite" in line
