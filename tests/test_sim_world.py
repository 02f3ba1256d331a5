"""World files, routes, appearance and baking of the simulator."""

from __future__ import annotations

import itertools
import json
import math
from pathlib import Path

import numpy as np
import pytest

from exanav.robot.sim.textures import Atlas, make_tileable, periodic_noise
from exanav.robot.sim.world import (
    Appearance,
    available_worlds,
    build_world,
    kelvin_to_gain,
    load_world,
    parse_world,
)


def test_bundled_worlds_and_route_lengths() -> None:
    assert {"campus", "corridor", "square"} <= set(available_worlds())
    campus = load_world("campus")
    assert campus.routes["short"].length_m == pytest.approx(54, abs=2)
    assert campus.routes["long"].length_m == pytest.approx(68, abs=2)
    assert load_world("corridor").routes["main"].length_m == pytest.approx(32, abs=0.01)
    square = load_world("square").routes["square"]
    assert square.length_m == pytest.approx(20.0)
    turns = [t for t, _ in square.segments(0.0)]
    np.testing.assert_allclose(turns, [0, math.pi / 2, math.pi / 2, math.pi / 2], atol=1e-12)


@pytest.mark.parametrize("name", ["campus", "corridor", "square"])
def test_routes_start_at_start_pose_and_run_on_traversable_ground(name: str) -> None:
    world = build_world(name)
    for route in world.routes.values():
        if route.primitives and route.primitives[0].kind == "edge":
            # a hybrid route that begins by following a path starts on that path, at its
            # first waypoint: path following cannot begin in the open area of the start
            assert world.on_path(*route.waypoints[0]), f"{name}/{route.name}: start off path"
        else:
            assert tuple(route.waypoints[0]) == (world.start.x, world.start.y)
        wp = route.waypoints
        for a, b in itertools.pairwise(wp):
            for s in np.linspace(0, 1, 25):
                x, y = a + s * (b - a)
                assert world.on_path(x, y), f"{name}/{route.name}: ({x:.2f}, {y:.2f}) off path"


def test_lateral_error_sign_and_end_pose() -> None:
    route = load_world("square").routes["square"]
    assert route.lateral_error(2.0, 0.3) == pytest.approx(0.3)  # left of the first leg
    assert route.lateral_error(2.0, -0.4) == pytest.approx(-0.4)
    end = route.end_pose(0.0)
    assert (end.x, end.y) == (0.0, 0.0)
    assert end.theta == pytest.approx(-math.pi / 2)


def test_path_edges_are_soft_and_irregular() -> None:
    world = build_world("campus")
    g = world.scene.ground
    trav = g.traversable
    # across the main path at x = 25 m the weight ramps (soft edge) instead of stepping
    c = int((25.0 - g.origin_xy[0]) / g.res_m)
    column = trav[:, c].astype(int)
    assert ((column > 20) & (column < 235)).sum() >= 4
    # the edge position wanders along the path (irregular): rows where weight crosses 128
    edges = []
    for x in np.arange(31.0, 43.0, 0.5):
        c = int((x - g.origin_xy[0]) / g.res_m)
        r0 = int((19.0 - g.origin_xy[1]) / g.res_m)
        col = trav[r0:r0 + int(2.0 / g.res_m), c]
        edges.append(np.argmax(col < 128) * g.res_m)
    assert np.std(edges) > 0.02


def test_ground_is_textured_not_flat() -> None:
    world = build_world("square")
    color = world.scene.ground.color.astype(float)
    assert color[..., 1].std() > 8
    atlas = world.atlas
    for name in ("d_grass", "d_gravel", "brick", "crown0", "facade0", "sky"):
        assert atlas.texture(name)[..., :3].std() > 5, name


def test_seasons_change_foliage_and_snow() -> None:
    summer = build_world("square", Appearance(season="summer"))
    winter = build_world("square", Appearance(season="winter"))
    a_s = summer.atlas.texture("crown0")[..., 3].mean()
    a_w = winter.atlas.texture("crown0")[..., 3].mean()
    assert a_w < 0.6 * a_s  # sparse winter crowns
    bright_s = summer.scene.ground.color.mean()
    bright_w = winter.scene.ground.color.mean()
    assert bright_w > bright_s + 30  # snow cover


def test_shadows_darken_the_ground_behind_objects() -> None:
    lit = build_world("square", Appearance(shadows=False))
    shaded = build_world("square", Appearance(sun_azimuth_deg=150, sun_elevation_deg=42))
    diff = lit.scene.ground.color.astype(int).sum(axis=2) - shaded.scene.ground.color.astype(
        int).sum(axis=2)
    assert (diff > 60).mean() > 0.01  # some ground lies in hard shadow
    assert (diff < -5).mean() < 0.001  # shadows never brighten


def test_kelvin_gain() -> None:
    assert kelvin_to_gain(6500) == pytest.approx((1.0, 1.0, 1.0))
    warm = kelvin_to_gain(3000)
    assert warm[0] >= 1.0 > warm[2]
    assert warm[0] / warm[2] > 1.5
    cold = kelvin_to_gain(12000)
    assert cold[2] >= 1.0 > cold[0]
    with pytest.raises(ValueError, match="color_temperature_k=500"):
        kelvin_to_gain(500)


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [({"season": "monsoon"}, "season='monsoon'"), ({"gamma": 0}, "gamma=0"),
     ({"snow": 2.0}, "snow=2.0"), ({"pedestrians": -1}, "pedestrians=-1")],
)
def test_appearance_validation(kwargs: dict, match: str) -> None:
    with pytest.raises(ValueError, match=match):
        Appearance(**kwargs)


def test_world_file_errors_name_the_field(tmp_path) -> None:
    with pytest.raises(ValueError, match="not bundled"):
        load_world("atlantis")
    base = json.loads(Path(load_world("square").source).read_text())
    bad = dict(base, surfaces=[{"kind": "path", "points": [[0, 0], [1, 0]], "width_m": 0}])
    with pytest.raises(ValueError, match=r"surfaces\[0\]: width_m=0.0 must be > 0"):
        parse_world(bad)
    bad = dict(base, objects=[{"type": "castle"}])
    with pytest.raises(ValueError, match=r"objects\[0\]: type='castle'"):
        parse_world(bad)
    bad = {k: v for k, v in base.items() if k != "start"}
    with pytest.raises(ValueError, match="missing required field 'start'"):
        parse_world(bad)
    bad = dict(base, surfaces=[{"kind": "area", "points": [[0, 0], [1, 0], [1, 1]],
                                "layer": 1.5}])
    with pytest.raises(ValueError, match=r"surfaces\[0\]: layer=1.5 must be an integer"):
        parse_world(bad)
    path = tmp_path / "mini.json"
    path.write_text(json.dumps(dict(base, name="mini")))
    assert load_world(path).name == "mini"


def test_periodic_noise_tiles_and_photos_tile() -> None:
    rng = np.random.default_rng(0)
    n = periodic_noise((64, 64), 2.0, rng)
    assert n.min() == 0.0 and n.max() == pytest.approx(1.0)
    # wrap-around step is as small as an interior step
    inner = np.abs(np.diff(n, axis=1)).mean()
    assert np.abs(n[:, 0] - n[:, -1]).mean() < 2 * inner
    img = rng.uniform(0, 255, (32, 48)).astype(np.float32)
    t = make_tileable(img)
    assert t.shape == img.shape


def test_atlas_rejects_bad_textures() -> None:
    with pytest.raises(ValueError, match="RGBA"):
        Atlas.pack({"x": np.zeros((4, 4, 3), np.uint8)})
    with pytest.raises(ValueError, match="empty"):
        Atlas.pack({})


@pytest.mark.parametrize("name", ["campus", "corridor", "square"])
def test_no_obstacle_stands_on_a_taught_route(name: str) -> None:
    world = build_world(name)
    low = world.rects[world.rects[:, 2] < 1.0]  # trunks, bushes, poles, hedges, walls
    for route in world.routes.values():
        for a, b in itertools.pairwise(route.waypoints):
            for s in np.linspace(0, 1, 40):
                p = a + s * (b - a)
                # distance from p to each rectangle's ground segment
                p0 = low[:, 0:2].astype(float)
                u = low[:, 3:5].astype(float)
                t = np.clip(((p - p0) * u).sum(axis=1), 0.0, low[:, 5])
                d = np.linalg.norm(p - (p0 + u * t[:, None]), axis=1)
                assert d.min() > 0.45, f"{name}/{route.name}: obstacle at {p.round(2)}"


def test_a_higher_layer_covers_the_path_that_runs_into_it() -> None:
    base = json.loads(Path(load_world("square").source).read_text())
    path = {"kind": "path", "points": [[-4, 0], [4, 0]], "width_m": 1.0, "material": "gravel"}
    plaza = {"kind": "area", "points": [[2, -3], [8, -3], [8, 3], [2, 3]],
             "material": "asphalt"}
    grounds = {}
    for name, (p_layer, a_layer) in {"flat": (0, 0), "over": (0, 1), "under": (1, 0)}.items():
        spec = parse_world(dict(base, extent=[-10, -10, 15, 15], name=f"layers-{name}",
                                surfaces=[dict(plaza, layer=a_layer), dict(path, layer=p_layer)]))
        grounds[name] = build_world(spec).scene.ground
    g = grounds["flat"]
    mats = build_world(parse_world(dict(base, name="layers-names"))).material_names

    def material(ground, x, y):
        return mats[ground.material[int((y - g.origin_xy[1]) / g.res_m),
                                    int((x - g.origin_xy[0]) / g.res_m)]]

    # in file order the later path runs on across the plaza; the plaza of the higher
    # layer covers it, and a path of the higher layer stays on top of it
    assert material(grounds["flat"], 3.0, 0.0) == "gravel"
    assert material(grounds["over"], 3.0, 0.0) == "asphalt"
    assert material(grounds["under"], 3.0, 0.0) == "gravel"
    # the layer moves no noise: away from the overlap the ground is the same texel for texel
    c = int((0.0 - g.origin_xy[0]) / g.res_m)
    for other in ("over", "under"):
        assert np.array_equal(grounds[other].color[:, :c], g.color[:, :c])


def test_in_memory_specs_are_not_confused_by_the_cache() -> None:
    base = json.loads(Path(load_world("square").source).read_text())
    a = parse_world(dict(base, extent=[-16, -16, 21, 21]))
    b = parse_world(dict(base, extent=[-10, -10, 15, 15]))
    wa, wb = build_world(a), build_world(b)
    assert wa.scene.ground.color.shape != wb.scene.ground.color.shape
    assert build_world(a) is wa  # same object: cached


def test_a_route_starts_at_its_first_waypoint_facing_the_second():
    route = build_world("plaza").routes["loop"]
    start = route.start_pose
    assert (start.x, start.y, start.theta) == (1.0, 0.0, 0.0)
    demo = build_world("campus").routes["demo"]
    (x0, y0), (x1, y1) = demo.waypoints[:2]
    assert demo.start_pose.theta == pytest.approx(math.atan2(y1 - y0, x1 - x0))


def test_the_pavilion_loop_is_the_thesis_route_of_two_path_sides_and_two_landmark_sides():
    world = build_world("pavilion")
    route = world.routes["loop"]
    assert route.length_m == pytest.approx(68.0, abs=0.5)  # thesis 7.4: 68 m
    edge, node = route.primitives
    assert (edge.kind, node.kind) == ("edge", "node")
    assert len(node.waypoints) == 3  # two conjoined sides, taught with landmarks
    path = next(s for s in world.spec.surfaces if s.name == edge.path)
    # the edge's two sides: the straight out and, past the bend, the straight back
    assert {tuple(path.points[1]), tuple(path.points[-2])} == {(26.0, 0.0), (26.0, 5.0)}
    for x, y in node.waypoints:
        assert world.traversable_at(x, y) > 0  # on the plaza, not the lawn


def test_the_hybrid_experiment_measures_the_route_s_first_straight():
    from exanav.pipeline.experiments.hybrid import first_straight
    from exanav.pipeline.experiments.landmarks import make_sim

    assert first_straight(make_sim("pavilion", 0, "cpu"), "loop") == (1.0, 25.0, 26.0)
    assert first_straight(make_sim("plaza", 0, "cpu"), "loop") == (1.0, 29.0, 30.0)
    with pytest.raises(ValueError, match="route='square' has no edge"):
        first_straight(make_sim("square", 0, "cpu"), "square")
