import json

import numpy as np

from exanav.maps.landmarks import Route, Segment
from exanav.maps.store import MapStore
from exanav.pipeline.cli import main
from tests.test_maps_topological import _map


def _route():
    rng = np.random.default_rng(0)
    segs = [
        Segment(
            0.5 * i,
            2.0 + i,
            rng.integers(0, 256, (i + 2, 32), dtype=np.uint8),
            [2] * (i + 2),
            np.zeros((i + 2, 2)),
            np.ones((i + 2, 2)),
            [0.0] * (i + 2),
            [1.0] * (i + 2),
        )
        for i in range(2)
    ]
    return Route(segs, name="hall")


def test_maps_lists_and_shows(tmp_path, capsys):
    assert main(["maps", "--maps-dir", str(tmp_path)]) == 0
    assert "no maps in" in capsys.readouterr().out
    MapStore(tmp_path).save("hall", _route())
    assert main(["maps", "--maps-dir", str(tmp_path)]) == 0
    out = capsys.readouterr().out
    assert "hall" in out and "5.00" in out
    assert main(["maps", "--maps-dir", str(tmp_path), "show", "hall", "--json"]) == 0
    info = json.loads(capsys.readouterr().out)
    assert info["segments"] == 2 and info["landmarks"] == 5
    assert info["segment_lengths_m"] == [2.0, 3.0]
    assert info["bytes"] == (tmp_path / "hall.lmap").stat().st_size
    assert main(["maps", "show", "hall", "--maps-dir", str(tmp_path)]) == 0
    out = capsys.readouterr().out
    assert "segments  2, 5.00 m, 5 landmarks" in out


def test_maps_show_missing_is_an_error(tmp_path, capsys):
    assert main(["maps", "show", "nope", "--maps-dir", str(tmp_path)]) == 2
    assert "no map named 'nope'" in capsys.readouterr().err


def test_maps_show_damaged_names_the_file(tmp_path, capsys):
    (tmp_path / "bad.txt").write_text("exanav landmark map\nFormat version:\t9\n")
    assert main(["maps", "show", "bad", "--maps-dir", str(tmp_path)]) == 2
    err = capsys.readouterr().err
    assert "bad.txt" in err and "format version 9" in err


def test_maps_lists_both_kinds_and_names_bad_files(tmp_path, capsys):
    store = MapStore(tmp_path)
    store.save("hall", _route())
    store.save_topological("campus", _map())
    (tmp_path / "README.txt").write_text("my maps\n")
    store.save("cut", _route())
    (tmp_path / "cut.lmap").write_bytes((tmp_path / "cut.lmap").read_bytes()[:-9])
    assert main(["maps", "--maps-dir", str(tmp_path)]) == 0
    captured = capsys.readouterr()
    rows = {line.split()[0]: line.split() for line in captured.out.splitlines()[2:]}
    assert sorted(rows) == ["campus", "hall"]
    info = store.hybrid_info("campus")
    assert rows["campus"][:5] == [
        "campus",
        "hybrid",
        f"{info.length_m:.2f}",
        str(info.landmarks),
        str(info.bytes),
    ]
    assert "3 nodes, 3 edges, 6 steps" in captured.out
    assert rows["hall"][:3] == ["hall", "landmark", "5.00"]
    err = captured.err.splitlines()
    assert len(err) == 2
    assert any("README.txt" in line and "not an exanav landmark map" in line for line in err)
    assert any("cut.lmap" in line and "truncated" in line for line in err)

    assert main(["maps", "--maps-dir", str(tmp_path), "--json"]) == 0
    listing = json.loads(capsys.readouterr().out)
    assert [(m["name"], m["kind"]) for m in listing["maps"]] == [
        ("campus", "hybrid"),
        ("hall", "landmark"),
    ]
    assert [b["name"] for b in listing["bad"]] == ["README", "cut"]
    assert listing["bad"][0]["path"] == str(tmp_path / "README.txt")


def test_maps_show_hybrid(tmp_path, capsys):
    store = MapStore(tmp_path)
    tmap = _map()
    store.save_topological("campus", tmap)
    info = store.hybrid_info("campus")
    assert main(["maps", "show", "campus", "--maps-dir", str(tmp_path)]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert lines[0] == (
        f"map campus  (hybrid, star-brief, 3 nodes, 3 edges, {info.bytes} bytes: manifest "
        f"{info.manifest_bytes}, node maps {info.bytes - info.manifest_bytes})"
    )
    assert lines[2] == "route     6 steps, closed (can loop)"
    steps = [line.split() for line in lines[4:10]]
    hall = next(n for n in info.nodes if n.name == "hall")
    assert steps[1] == ["1", "edge", "corridor", "entrance", "->", "hall", "21.50", "driven"]
    assert steps[2] == [
        "2",
        "node",
        "hall",
        f"{hall.length_m:.2f}",
        str(hall.landmarks),
        str(hall.bytes),
        "3",
        "segments",
    ]
    assert steps[3][-2:] == ["7.25", "typed"]
    assert steps[4] == ["4", "node", "yard", "-", "-", "-", "untaught"]
    assert lines[10] == (
        f"total     {tmap.length_m:.2f} m: path following {tmap.path_length_m:.2f} m, "
        f"landmark replay {tmap.landmark_length_m:.2f} m; {info.landmarks} landmarks"
    )
    assert lines[11].startswith("untaught  yard")

    assert main(["maps", "--maps-dir", str(tmp_path), "show", "campus", "--json"]) == 0
    shown = json.loads(capsys.readouterr().out)
    assert shown == json.loads(json.dumps(info.as_dict()))
    assert shown["kind"] == "hybrid" and len(shown["route"]) == 6


def test_maps_show_damaged_hybrid_is_one_line(tmp_path, capsys):
    MapStore(tmp_path).save_topological("campus", _map())
    (tmp_path / "campus.nodes" / "hall.lmap").write_bytes(b"EXNVLMAP")
    assert main(["maps", "show", "campus", "--maps-dir", str(tmp_path)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1
    assert "hall.lmap: node 'hall' of" in err and "swapped with another node's" in err
