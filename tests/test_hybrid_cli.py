"""``exanav teach --hybrid``, ``exanav replay`` on a hybrid map, and ``exanav explore``."""

from __future__ import annotations

import json
import os

import pytest

from exanav.maps.store import MapStore
from exanav.pipeline.cli import main
from exanav.pipeline.cli.teach_hybrid import _HYBRID_KEYS, HybridKeyboardTeleop, parse_edge_lengths
from exanav.pipeline.hybrid.teach import HybridTeacher

pytestmark = pytest.mark.slow

TEACH = ["teach", "--hybrid", "--sim", "plaza", "--auto", "--route", "spur"]


def test_hybrid_teach_then_replay_from_an_offset_start(tmp_path, capsys):
    d = str(tmp_path)
    assert main([*TEACH, "--map", "spur", "--maps-dir", d, "--json"]) == 0
    info = json.loads(capsys.readouterr().out)
    assert info["kind"] == "hybrid"
    assert [s["kind"] for s in info["route"]] == ["edge", "node"]
    assert info["edges"][0]["length_m"] == pytest.approx(6.0, rel=0.05)
    assert main(["maps", "show", "spur", "--maps-dir", d]) == 0
    shown = capsys.readouterr().out
    assert "east-straight" in shown and "lawn" in shown
    jsonl = tmp_path / "replay.jsonl"
    overlays = tmp_path / "overlays"
    assert main(["replay", "--map", "spur", "--sim", "plaza", "--maps-dir", d, "--start-right",
                 "0.3", "--json", "--jsonl", str(jsonl), "--overlay", str(overlays),
                 "--overlay-every", "40"]) == 0
    summary = json.loads(capsys.readouterr().out)
    assert summary["kind"] == "hybrid" and summary["status"] == "done"
    assert [(h["from"], h["to"]) for h in summary["handovers"]] == [
        ("edge east-straight", "node lawn")]
    x, y, _ = summary["final_true_pose"]
    assert abs(x - 9.0) < 0.15 and abs(y) < 0.1  # the node's taught end, 0.3 m start offset
    lines = [json.loads(line) for line in jsonl.read_text().splitlines()]
    assert any(line.get("info", {}).get("handover") == "edge east-straight -> node lawn"
               for line in lines)
    assert len(list(overlays.glob("hybrid_*.png"))) >= 2
    _hybrid_replay_takes_the_estimator_options(d, capsys)


def _hybrid_replay_takes_the_estimator_options(maps_dir, capsys):
    """The heading estimator options reach the open areas' replayers."""
    from exanav.pipeline.cli.common import UsageError
    from exanav.pipeline.hybrid import navigator
    from exanav.pipeline.landmarks.matching import THESIS_VOTES

    seen = []

    def record(tmap, extractor, replay_config, *args, **kwargs):
        seen.append(replay_config)
        raise UsageError("stopped by the test")

    real = navigator.make_hybrid_navigator
    navigator.make_hybrid_navigator = record
    try:
        code = main(["replay", "--map", "spur", "--sim", "plaza", "--maps-dir", maps_dir,
                     "--protocol", "thesis", "--voting", "matches"])
    finally:
        navigator.make_hybrid_navigator = real
    assert code == 2 and "stopped by the test" in capsys.readouterr().err
    assert seen and seen[0].votes == THESIS_VOTES and seen[0].min_confidence == 0.0


def test_typed_edge_length_is_not_driven(tmp_path, capsys):
    d = str(tmp_path)
    assert main([*TEACH, "--map", "typed", "--maps-dir", d, "--edge-length",
                 "east-straight=6.25", "--json"]) == 0
    info = json.loads(capsys.readouterr().out)
    assert info["edges"][0]["length_m"] == 6.25 and info["edges"][0]["recorded"] == "typed"


def test_hybrid_teach_refuses_bad_options(tmp_path, capsys):
    d = str(tmp_path)
    assert main([*TEACH, "--map", "x", "--maps-dir", d, "--edge-length", "east=abc"]) == 2
    assert "NAME=METRES" in capsys.readouterr().err
    assert main([*TEACH, "--map", "x", "--maps-dir", d, "--edge-length", "north=3"]) == 2
    assert "not edges of the route" in capsys.readouterr().err
    assert main(["teach", "--map", "x", "--sim", "plaza", "--auto", "--maps-dir", d,
                 "--edge-length", "a=1"]) == 2
    assert "add --hybrid" in capsys.readouterr().err
    assert main([*TEACH, "--map", "x", "--maps-dir", d, "--format", "text"]) == 2
    assert "binary" in capsys.readouterr().err
    with pytest.raises(ValueError, match="twice"):
        parse_edge_lengths(["a=1", "a=2"])


def test_hybrid_keys_switch_primitives():
    class Node:
        def finish(self):
            from exanav.maps.landmarks import Route

            return Route([], scheme="star-brief")

    class Path:
        def reset(self):
            pass

    r, w = os.pipe()
    try:
        teacher = HybridTeacher("m", lambda name: Node(), Path(), scheme="star-brief")
        teleop = HybridKeyboardTeleop(teacher, r, nodes="plaza,yard", typed={"west": 4.0})
        os.write(w, b"lpetq")
        teleop(None)
        # the path was ended before it moved: refused, said, and not recorded
        assert "before the robot moved" in teleop.message
        assert [(s.kind, s.name) for s in teacher.route] == [("node", "plaza"), ("edge", "west")]
        assert (teacher.edges["west"].source, teacher.edges["west"].target) == ("plaza", "yard")
        assert teacher.edges["west"].recorded == "typed" and teleop.stop_when(None)
    finally:
        os.close(r)
        os.close(w)
    assert _HYBRID_KEYS["l"] == "landmarks"


def test_hybrid_keys_on_a_real_teacher_keep_the_walk():
    r, w = os.pipe()
    try:
        teacher = HybridTeacher("m", lambda n: None, object(), scheme="star-brief")
        teleop = HybridKeyboardTeleop(teacher, r, nodes="plaza", typed={"east": 5.0,
                                                                           "back": 5.0})
        os.write(w, b"tt")
        teleop(None)
        assert [(s.kind, s.name) for s in teacher.route] == [("edge", "east"), ("edge", "back")]
        assert teacher.edges["east"].source == "plaza"
        assert teacher.edges["back"].source == teacher.edges["east"].target
    finally:
        os.close(r)
        os.close(w)


STRAIGHT_WORLD = {
    "name": "yard",
    "description": "an 8 m asphalt path into a tiled yard",
    "seed": 1,
    "extent": [-4, -8, 18, 8],
    "resolution_m": 0.025,
    "ground": "grass",
    "surfaces": [
        {"kind": "area", "name": "yard", "material": "tiles", "points": [[8, -6], [16, -6],
                                                                         [16, 6], [8, 6]]},
        {"kind": "path", "name": "lane", "material": "asphalt", "width_m": 2.0,
         "points": [[0, 0], [8, 0]]},
    ],
    "objects": [{"type": "building", "footprint": [[17, -6], [18, -6], [18, 6], [17, 6]],
                 "height_m": 6}],
    "start": [0.5, 0, 0],
    "routes": {"lane": {"waypoints": [[0.5, 0], [8, 0]]}},
}


def test_explore_measures_the_path_to_the_open_area(tmp_path, capsys):
    world = tmp_path / "yard.json"
    world.write_text(json.dumps(STRAIGHT_WORLD))
    d = str(tmp_path / "maps")
    args = ["explore", "--sim", str(world), "--map", "yard", "--maps-dir", d,
            "--from", "gate", "--to", "yard", "--edge", "lane"]
    assert main([*args, "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["map"] == "yard" and out["untaught"] == ["gate", "yard"]
    (edge,) = out["edges"]
    assert (edge["from"], edge["to"]) == ("gate", "yard")
    assert edge["length_m"] == pytest.approx(7.5, rel=0.05)  # 0.5 m to 8 m along the lane
    tmap = MapStore(d).load_topological("yard")
    assert tmap.edges["lane"].recorded == "explored"
    assert main(args) == 2
    assert "--overwrite" in capsys.readouterr().err


def test_explore_add_extends_the_map_with_a_path_leaving_where_its_walk_ends(tmp_path, capsys):
    world = tmp_path / "yard.json"
    world.write_text(json.dumps(STRAIGHT_WORLD))
    d = str(tmp_path / "maps")
    base = ["explore", "--sim", str(world), "--map", "yard", "--maps-dir", d]
    assert main([*base, "--add"]) == 2  # nothing to extend yet
    assert "without --add" in capsys.readouterr().err
    assert main([*base, "--from", "gate", "--to", "yard", "--edge", "lane"]) == 0
    assert main([*base, "--add", "--from", "gate"]) == 2  # the walk ends at yard
    assert "--from yard" in capsys.readouterr().err
    assert main([*base, "--add", "--to", "field", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert [(e["from"], e["to"]) for e in out["edges"]] == [("gate", "yard"), ("yard", "field")]
    assert out["untaught"] == ["field", "gate", "yard"]
    tmap = MapStore(d).load_topological("yard")
    assert [(s.kind, s.name) for s in tmap.route] == [("edge", "lane"), ("node", "yard"),
                                                      ("edge", "path-2")]
    assert tmap.edges["path-2"].length_m == pytest.approx(7.5, rel=0.05)
    assert main([*base, "--add", "--edge", "path-2"]) == 2  # the name is taken
    assert "already has that edge" in capsys.readouterr().err


def test_teaching_an_explored_map_keeps_its_edges_and_teaches_only_the_areas(tmp_path, capsys):
    from exanav.maps.topological import Edge, Node, Step, TopologicalMap

    d = str(tmp_path)
    explored = TopologicalMap("yard", "star-brief", {"plaza": Node("plaza"), "lawn": Node("lawn")},
                              {"east-straight": Edge("east-straight", "plaza", "lawn", 6.1,
                                                     "explored")},
                              [Step("edge", "east-straight")])
    MapStore(d).save_topological("yard", explored)
    assert main([*TEACH, "--map", "yard", "--maps-dir", d, "--json"]) == 0
    info = json.loads(capsys.readouterr().out)
    assert info["edges"] == [{"name": "east-straight", "from": "plaza", "to": "lawn",
                              "length_m": 6.1, "recorded": "explored"}]
    assert [(s["kind"], s["name"]) for s in info["route"]] == [("edge", "east-straight"),
                                                               ("node", "lawn")]
    lawn = next(n for n in info["nodes"] if n["name"] == "lawn")
    assert lawn["taught"] and lawn["landmarks"] > 0
