"""Hybrid navigation (thesis ch. 7): hand-overs, failures, teaching and exploring, with fakes."""

from __future__ import annotations

import math

import numpy as np
import pytest

from exanav.maps.landmarks import Route, Segment
from exanav.maps.topological import Edge, Node, Step, TopologicalMap
from exanav.pipeline.hybrid import (
    Explorer,
    HybridNavigator,
    HybridTeacher,
    ScriptedHybridOperator,
    open_distance,
    path_width,
)
from exanav.pipeline.navigator import NavigatorOutput
from exanav.pipeline.path_following.acquisition import GroundCamera
from exanav.pipeline.runner import run
from exanav.robot.sim.world import RoutePrimitive
from exanav.robot.types import Command, Pose2D

FRAME = np.zeros((240, 320, 3), np.uint8)


def _route(n=1, name="area") -> Route:
    rng = np.random.default_rng(0)
    segs = [Segment(0.5, 2.0, rng.integers(0, 256, (2, 32), dtype=np.uint8),
                    np.array([3, 4]), rng.random((2, 2)) * 320, rng.random((2, 2)) * 240,
                    np.array([0.0, 0.5]), np.array([1.0, 1.5])) for _ in range(n)]
    return Route(segs, scheme="star-brief", image_size=(320, 240), name=name)


def _loop_map(length=3.0, taught=True) -> TopologicalMap:
    nodes = {"plaza": Node("plaza", _route() if taught else None)}
    edges = {"path": Edge("path", "plaza", "plaza", length)}
    return TopologicalMap("loop", "star-brief", nodes, edges,
                          [Step("edge", "path"), Step("node", "plaza")])


class UnicyclePlant:
    """Odometry is the truth: x, y, theta integrated from the commands."""

    def __init__(self) -> None:
        self.pose = Pose2D(0.0, 0.0, 0.0)
        self.t = 0.0
        self.commands: list[Command] = []
        self.halted = 0

    def camera(self):
        return FRAME

    @property
    def odometry_pose(self):
        return self.pose

    @property
    def true_pose(self):
        return self.pose

    def halt(self):
        self.halted += 1

    def step(self, command, dt):
        self.commands.append(command)
        p = self.pose
        th = p.theta + command.w * dt
        d = command.v * dt
        self.pose = Pose2D(p.x + d * math.cos(th), p.y + d * math.sin(th), th)
        self.t += dt


class FakePath:
    """Drives forward at 0.3 m/s; fails after ``fail_after`` steps when given."""

    def __init__(self, fail_after=None) -> None:
        self.fail_after = fail_after
        self.steps = 0
        self.resets = 0

    def reset(self):
        self.resets += 1

    def step(self, frame, odometry):
        self.steps += 1
        if self.fail_after is not None and self.steps > self.fail_after:
            return NavigatorOutput(Command.stop(), "failed",
                                   info={"failure": "no path in the scan"})
        return NavigatorOutput(Command(0.3, 0.0), "ok")


class FakeReplayer:
    """Turns on the spot for ``n`` steps, then is done; or stops (lost) when told."""

    def __init__(self, route, n=3, lost=False) -> None:
        self.route, self.n, self.lost, self.k = route, n, lost, 0

    def step(self, frame, odometry):
        self.k += 1
        if self.lost and self.k > 1:
            return NavigatorOutput(Command.stop(), "stopped", info={"segment": 0})
        if self.k > self.n:
            return NavigatorOutput(Command.stop(), "done", info={"segment": 1})
        return NavigatorOutput(Command(0.0, 0.5), "turning", info={"segment": 0})


def _hybrid(tmap, path=None, loops=1, lost=False, plant=None):
    plant = plant or UnicyclePlant()
    made = []

    def make(route):
        made.append(FakeReplayer(route, lost=lost))
        return made[-1]

    nav = HybridNavigator(tmap, make, path or FakePath(), loops=loops, clock=lambda: plant.t,
                          edge_end="odometry")
    return nav, plant, made


def test_edge_ends_at_the_recorded_odometric_length_then_the_node_runs():
    nav, plant, made = _hybrid(_loop_map(3.0))
    outs = []

    class Keep:
        def on_step(self, record):
            outs.append(record.output)

        def close(self):
            pass

    log = run(nav, plant, rate_hz=5.0, max_time_s=60, sinks=[Keep()])
    assert log.finished and log.stop_reason == "done"
    # 3 m at 0.3 m/s and 5 Hz: the edge's distance never runs past its length
    travelled = sum(c.v for c in plant.commands) / 5.0
    assert travelled == pytest.approx(3.0, abs=1e-9)
    handovers = [o.info["handover"] for o in outs if "handover" in o.info]
    assert handovers == ["edge path -> node plaza", "node plaza -> end"]
    assert len(made) == 1 and made[0].k == 4  # three turning steps, then done
    assert outs[-1].status == "done"


def test_loops_repeat_the_route_and_reset_the_path_navigator():
    path = FakePath()
    nav, plant, made = _hybrid(_loop_map(1.2), path=path, loops=3)
    log = run(nav, plant, rate_hz=5.0, max_time_s=120)
    assert log.finished
    assert len(made) == 3 and path.resets == 3
    assert [h["to"] for h in nav.handovers] == ["node plaza", "edge path", "node plaza",
                                                "edge path", "node plaza"]
    assert sum(c.v for c in plant.commands) / 5.0 == pytest.approx(3.6, abs=1e-9)


def test_a_failed_edge_stops_the_robot_and_names_the_primitive():
    nav, plant, _ = _hybrid(_loop_map(10.0), path=FakePath(fail_after=4))
    log = run(nav, plant, rate_hz=5.0, max_time_s=60)
    assert not log.finished and log.stop_reason == "failed"
    assert plant.halted == 1
    assert "edge 'path'" in nav.failure and "no path in the scan" in nav.failure
    assert "after 0.24 of 10.00 m" in nav.failure
    again = nav.step(FRAME, plant.pose)  # final: never drives on
    assert again.status == "failed" and again.command == Command.stop()


def test_a_lost_landmark_lock_fails_the_node():
    nav, plant, _ = _hybrid(_loop_map(0.6), lost=True)
    log = run(nav, plant, rate_hz=5.0, max_time_s=60)
    assert log.stop_reason == "failed"
    assert nav.failure.startswith("node 'plaza'") and "segment 0" in nav.failure


class VotingReplayer:
    """Drives on with a heading vote per frame: ``supports[k]`` of 100 landmarks agree."""

    def __init__(self, supports) -> None:
        self.supports, self.k = list(supports), 0

    def step(self, frame, odometry):
        if self.k >= len(self.supports):
            return NavigatorOutput(Command.stop(), "done", info={"segment": 1})
        support = self.supports[self.k]
        self.k += 1
        info = {"segment": 0, "landmarks": 100, "inliers": support}
        return NavigatorOutput(Command(0.1, 0.0), "ok", info=info)


def _entering(supports, **options):
    plant = UnicyclePlant()
    nav = HybridNavigator(_loop_map(0.6), lambda route: VotingReplayer(supports), FakePath(),
                          clock=lambda: plant.t, edge_end="odometry", **options)
    return nav, plant, run(nav, plant, rate_hz=5.0, max_time_s=60)


def test_a_node_entered_where_its_map_does_not_match_fails_the_route():
    # carried away on the edge: 2 to 7 of 100 landmarks agree, five frames in a row
    nav, plant, log = _entering([5, 3, 7, 2, 4, 60, 60])
    assert log.stop_reason == "failed" and plant.halted == 1
    assert nav.failure.startswith("node 'plaza'")
    assert "4 of the 100 landmarks in view agree on a heading (4 %, below 17 %)" in nav.failure
    assert "for 5 frames in a row" in nav.failure


@pytest.mark.parametrize("supports", [
    [5, 3, 7, 2, 18, 3, 3, 3, 3, 3, 3],  # one frame at the map's support confirms the entry
    [16, 16, 16, 16, 17, 60],  # the threshold is inclusive
])
def test_a_node_entry_confirmed_once_is_not_checked_again(supports):
    _, _, log = _entering(supports)
    assert log.finished and log.stop_reason == "done"


def test_the_entry_check_can_be_switched_off_and_is_validated():
    _, _, log = _entering([1] * 8, entry_min_support=None)
    assert log.finished
    _, _, log = _entering([1] * 8, entry_frames=9)
    assert log.finished
    with pytest.raises(ValueError, match=r"entry_min_support=1\.5 must be in \(0, 1\) or None"):
        _entering([], entry_min_support=1.5)
    with pytest.raises(ValueError, match="entry_frames=0 must be a positive integer"):
        _entering([], entry_frames=0)


def test_an_operator_abort_halts_between_primitives():
    nav, plant, _ = _hybrid(_loop_map(2.0))
    log = run(nav, plant, rate_hz=5.0, max_time_s=60,
              stop_when=lambda log: len(log) >= 4)
    assert not log.finished and log.stop_reason == "stop_when"
    assert nav.current.step.kind == "edge"


def test_maps_that_cannot_be_replayed_are_refused():
    with pytest.raises(ValueError, match="have no landmark map"):
        _hybrid(_loop_map(taught=False))
    open_map = TopologicalMap("line", "star-brief",
                              {"a": Node("a", _route()), "b": Node("b", _route())},
                              {"p": Edge("p", "a", "b", 2.0)},
                              [Step("node", "a"), Step("edge", "p"), Step("node", "b")])
    with pytest.raises(ValueError, match="not a closed route"):
        _hybrid(open_map, loops=2)
    with pytest.raises(ValueError, match="loops=0"):
        _hybrid(_loop_map(), loops=0)


# ------------------------------------------------------------------------------ teaching
class FakeTeacher:
    def __init__(self, name):
        self.name, self.steps = name, 0

    def step(self, frame, odometry):
        self.steps += 1
        return NavigatorOutput(Command(0.2, 0.0), "teaching")

    def finish(self):
        return _route(name=self.name)


def _teacher(path=None):
    return HybridTeacher("taught", FakeTeacher, path or FakePath(), scheme="star-brief")


def test_hybrid_teach_records_driven_and_typed_edges_and_node_maps():
    teacher = _teacher()
    plant = UnicyclePlant()
    teacher.start_edge("east", "plaza", "yard")
    run(teacher, plant, rate_hz=5.0, max_time_s=2.0)
    assert teacher.distance_m == pytest.approx(0.54, abs=1e-9)  # 10 frames, 9 periods driven
    teacher.start_node("yard")
    run(teacher, plant, rate_hz=5.0, max_time_s=1.0)
    teacher.typed_edge("west", "yard", "plaza", 12.5)
    teacher.start_node("plaza")
    tmap = teacher.finish()
    assert [(s.kind, s.name) for s in tmap.route] == [
        ("edge", "east"), ("node", "yard"), ("edge", "west"), ("node", "plaza")]
    assert tmap.edges["east"].recorded == "driven"
    assert tmap.edges["east"].length_m == pytest.approx(0.54, abs=1e-9)
    assert tmap.edges["west"] == Edge("west", "yard", "plaza", 12.5, "typed")
    assert tmap.closed and tmap.nodes["yard"].landmarks is not None


def test_hybrid_teach_refuses_a_broken_walk_and_bad_lengths():
    teacher = _teacher()
    teacher.typed_edge("east", "plaza", "yard", 3.0)
    with pytest.raises(ValueError, match="the route is at 'yard'"):
        teacher.typed_edge("north", "plaza", "hall", 3.0)
    with pytest.raises(ValueError, match="finite and > 0"):
        teacher.typed_edge("north", "yard", "hall", float("nan"))
    teacher.start_edge("back", "yard", "plaza")
    teacher.end_primitive()  # not moved: nothing recorded, the operator is told
    assert "back" not in teacher.edges and "before the robot moved" in teacher.message
    assert teacher.mode == "idle"


def test_hybrid_teach_stops_when_path_following_fails():
    teacher = _teacher(FakePath(fail_after=2))
    teacher.start_edge("east", "plaza", "yard")
    log = run(teacher, UnicyclePlant(), rate_hz=5.0, max_time_s=10.0)
    assert log.stop_reason == "failed" and "edge 'east'" in teacher.failure


def test_scripted_operator_plays_typed_edges_by_carrying_the_robot():
    plant = UnicyclePlant()
    carried = []

    def carry(pose):
        carried.append(pose)
        plant.pose = pose

    class NodeOp:
        def __init__(self, teacher, waypoints):
            self.teacher, self.k = teacher, 0

        def step(self, frame, odometry):
            self.k += 1
            if self.k > 3:
                return NavigatorOutput(Command.stop(), "done")
            return self.teacher.step(frame, odometry)

    prims = [RoutePrimitive("edge", "east", "loop path", "plaza", "plaza",
                            end=np.array([5.0, 0.0])),
             RoutePrimitive("node", "plaza", waypoints=np.array([[5.0, 0.0], [6.0, 0.0]]))]
    teacher = _teacher()
    op = ScriptedHybridOperator(teacher, prims, lambda: plant.pose, NodeOp,
                                typed_lengths={"east": 5.0}, carry=carry,
                                end_pose=lambda p: Pose2D(5.0, 0.0, 0.0))
    log = run(op, plant, rate_hz=5.0, max_time_s=10.0)
    assert log.finished and carried == [Pose2D(5.0, 0.0, 0.0)]
    assert op.result.edges["east"].recorded == "typed"
    assert [s.kind for s in op.result.route] == ["edge", "node"]
    with pytest.raises(ValueError, match="not edges of the route"):
        ScriptedHybridOperator(_teacher(), prims, lambda: plant.pose, NodeOp,
                               typed_lengths={"north": 2.0}, carry=carry,
                               end_pose=lambda p: plant.pose)


def test_scripted_operator_ends_a_driven_edge_past_its_end_point():
    plant = UnicyclePlant()
    prims = [RoutePrimitive("edge", "east", "loop path", "a", "b", end=np.array([2.0, 0.0]))]
    op = ScriptedHybridOperator(_teacher(), prims, lambda: plant.pose, lambda t, w: None)
    log = run(op, plant, rate_hz=5.0, max_time_s=20.0)
    assert log.finished
    # ended on the first frame past x = 2 m: 34 periods of 6 cm
    assert op.result.edges["east"].length_m == pytest.approx(2.04, abs=1e-9)


# ----------------------------------------------------------------------------- exploring
def _band_mask(width_m: float, open_from_m: float = math.inf, size=(320, 240)) -> np.ndarray:
    """A path mask of ``width_m`` on the ground, the whole view beyond ``open_from_m``."""
    w, h = size
    edges, lateral = GroundCamera().rows(w, h)
    mask = np.zeros((h, w), np.uint8)
    for r in range(h):
        if not np.isfinite(edges[r]) or not np.isfinite(lateral[r]).all():
            continue
        if edges[r + 1] >= open_from_m:
            mask[r] = 1
        else:
            mask[r] = np.abs(lateral[r]) <= width_m / 2
    return mask


def test_open_distance_reads_where_the_region_widens():
    camera = GroundCamera()
    assert open_distance(_band_mask(2.0), 3.2, camera) == math.inf
    d = open_distance(_band_mask(2.0, open_from_m=4.0), 3.2, camera)
    assert 4.0 <= d < 4.2
    # nearer than the view is wide enough to tell, it reads the first row that can
    assert 2.4 < open_distance(_band_mask(2.0, open_from_m=0.5), 3.2, camera) < 2.6
    assert path_width(_band_mask(2.0), camera) == pytest.approx(2.0, abs=0.05)
    with pytest.raises(ValueError, match="threshold_m"):
        open_distance(_band_mask(2.0), 0.0)


class MaskPath(FakePath):
    """A path navigator whose result's mask opens ``at_m`` metres along the run."""

    def __init__(self, plant, at_m):
        super().__init__()
        self.plant, self.at_m, self.ground = plant, at_m, GroundCamera()
        self.last_result = None

    def step(self, frame, odometry):
        out = super().step(frame, odometry)

        class Result:
            pass

        self.last_result = Result()
        self.last_result.mask = _band_mask(2.0, open_from_m=self.at_m - odometry.x)
        return out


def test_explorer_stops_where_the_path_opens_and_writes_the_edge():
    plant = UnicyclePlant()
    explorer = Explorer(MaskPath(plant, 9.0), source="plaza", target="plaza", edge="loop")
    log = run(explorer, plant, rate_hz=5.0, max_time_s=120)
    assert log.finished
    assert explorer.length_m == pytest.approx(9.0, abs=0.25)
    assert plant.pose.x == pytest.approx(explorer.length_m, abs=0.07)
    assert explorer.width_m == pytest.approx(2.0, abs=0.05)
    tmap = explorer.result("explored")
    assert tmap.nodes["plaza"].landmarks is None
    assert tmap.edges["loop"].recorded == "explored" and tmap.closed


def test_explorer_without_an_open_area_saves_nothing():
    plant = UnicyclePlant()
    explorer = Explorer(MaskPath(plant, 1e9))
    run(explorer, plant, rate_hz=5.0, max_time_s=5)
    with pytest.raises(ValueError, match="no open area was reached"):
        explorer.result("none")


class OpeningPath(MaskPath):
    """Drives on; the region opens into an open area ``at_m`` metres along the path."""


def _open_nav(recorded_m, at_m):
    plant = UnicyclePlant()
    tmap = TopologicalMap("line", "star-brief", {"a": Node("a"), "b": Node("b", _route())},
                          {"p": Edge("p", "a", "b", recorded_m)},
                          [Step("edge", "p"), Step("node", "b")])
    nav = HybridNavigator(tmap, lambda route: FakeReplayer(route), OpeningPath(plant, at_m),
                          clock=lambda: plant.t)
    return nav, plant


@pytest.mark.parametrize(("recorded", "expected"), [(8.0, 9.0), (10.5, 9.0), (14.0, 14.0)])
def test_an_edge_ends_at_the_open_area_near_its_recorded_length(recorded, expected):
    nav, plant = _open_nav(recorded, 9.0)
    log = run(nav, plant, rate_hz=5.0, max_time_s=120)
    assert log.finished
    # the area is taken when within max(3 m, 5 %) of the recorded length, else odometry
    x_end = nav.handovers[0]["odometry"][0]  # the fake drives straight along x
    assert x_end == pytest.approx(expected, abs=0.2)


def test_the_thesis_rule_ends_edges_by_odometry_alone():
    nav, plant = _open_nav(8.0, 9.0)
    nav2 = HybridNavigator(nav.map, nav.make_replayer, nav.path_navigator,
                           clock=lambda: plant.t, edge_end="odometry")
    run(nav2, plant, rate_hz=5.0, max_time_s=120)
    assert nav2.handovers[0]["odometry"][0] == pytest.approx(8.0, abs=1e-6)
    with pytest.raises(ValueError, match="has none"):
        HybridNavigator(nav.map, nav.make_replayer, FakePath(), clock=lambda: 0.0)
    with pytest.raises(ValueError, match="edge_end"):
        HybridNavigator(nav.map, nav.make_replayer, FakePath(), edge_end="vision")


def test_open_area_cue_needs_depth_and_keeps_its_estimate_up_close():
    from exanav.pipeline.hybrid import OpenAreaCue

    camera = GroundCamera()
    bend = _band_mask(2.0)
    edges, _ = camera.rows(320, 240)
    rows = np.flatnonzero(np.isfinite(edges[:-1]) & (edges[1:] > 4.0) & (edges[1:] < 5.0))
    bend[rows] = 1  # a 1 m deep crossing band, as a bend shows: not an open area
    assert open_distance(bend, 3.2, camera) == math.inf
    cue = OpenAreaCue(camera)
    for k in range(3):
        assert (cue.update(_band_mask(2.0, open_from_m=6.0 - 0.2 * k), 0.2 * k) is None) == (k < 2)
    first = cue.estimate_m
    assert first == pytest.approx(6.0, abs=0.3)
    # within the nearest readable row the view only says "no farther": kept
    assert cue.update(_band_mask(2.0, open_from_m=0.5), 5.5) == first


def test_explorer_ends_the_edge_where_the_path_is_lost():
    class Ending(MaskPath):
        def step(self, frame, odometry):
            out = super().step(frame, odometry)
            if odometry.x > 4.0:
                return NavigatorOutput(Command(0.0, 0.5), "acquiring")
            return out

    plant = UnicyclePlant()
    explorer = Explorer(Ending(plant, 1e9))
    log = run(explorer, plant, rate_hz=5.0, max_time_s=60)
    assert log.finished and explorer.length_m == pytest.approx(4.02, abs=0.07)
    assert plant.commands[-1].w == 0.0  # it stopped instead of scanning


def test_open_area_estimate_resists_two_misread_frames_before_it_is_kept():
    from exanav.pipeline.hybrid import OpenAreaCue

    cue = OpenAreaCue(GroundCamera())
    travelled = 0.0
    for _ in range(10):  # the area 6 m ahead, read well
        cue.update(_band_mask(2.0, open_from_m=6.0 - travelled), travelled)
        travelled += 0.06
    good = cue.estimate_m
    for _ in range(2):  # two frames that see it a metre farther
        cue.update(_band_mask(2.0, open_from_m=7.0 - travelled), travelled)
        travelled += 0.06
    assert cue.estimate_m == pytest.approx(good, abs=0.1)
    cue.update(_band_mask(2.0, open_from_m=0.3), 5.8)  # too near to read: kept
    assert cue.estimate_m == pytest.approx(good, abs=0.1)


class Turning(MaskPath):
    """Drives straight to ``turn_at_m``, then along an arc of ``radius_m``; or, with radius
    0, turns back on the spot and drives back, turning forward again after ``back_m``."""

    def __init__(self, plant, turn_at_m, radius_m, back_m=math.inf):
        super().__init__(plant, 1e9)
        self.turn_at_m, self.radius_m, self.back_m = turn_at_m, radius_m, back_m
        self.travelled, self.last, self.phase, self.mark = 0.0, None, "out", 0.0

    def step(self, frame, odometry):
        super().step(frame, odometry)
        if self.last is not None:
            self.travelled += math.hypot(odometry.x - self.last.x, odometry.y - self.last.y)
        self.last = odometry
        if self.travelled < self.turn_at_m:
            return NavigatorOutput(Command(0.3, 0.0), "ok")
        if self.radius_m:
            return NavigatorOutput(Command(0.3, 0.3 / self.radius_m), "ok")
        facing_back = math.cos(odometry.theta) < -0.99
        facing_out = math.cos(odometry.theta) > 0.99
        if self.phase == "out":
            self.phase = "turn back"
        if self.phase == "turn back" and facing_back:
            self.phase, self.mark = "back", self.travelled
        if self.phase == "back" and self.travelled - self.mark >= self.back_m:
            self.phase = "turn out"
        if self.phase == "turn out" and facing_out:
            self.phase = "on"
        if self.phase in ("turn back", "turn out"):
            return NavigatorOutput(Command(0.02, 1.0), "ok")  # on the spot, creeping
        return NavigatorOutput(Command(0.3, 0.0), "ok")


def test_explorer_ends_the_edge_where_it_turns_back_on_itself():
    plant = UnicyclePlant()
    explorer = Explorer(Turning(plant, 5.0, 0.0))
    log = run(explorer, plant, rate_hz=5.0, max_time_s=60)
    assert log.finished and explorer.phase == "done"
    assert explorer.length_m == pytest.approx(5.0, abs=0.1)  # where the turn began
    assert plant.halted  # stopped there


class EndingPath(Turning):
    """A path band that ends at ``end_m``; the follower turns back 2 m before it."""

    def __init__(self, plant, end_m):
        super().__init__(plant, end_m - 2.0, 0.0)
        self.end_m = end_m

    def step(self, frame, odometry):
        out = super().step(frame, odometry)
        ahead = self.end_m - odometry.x if math.cos(odometry.theta) > 0.9 else 0.0
        mask = _band_mask(2.0)
        edges, _ = GroundCamera().rows(320, 240)
        mask[edges[1:] >= ahead] = 0  # no path beyond its end
        self.last_result.mask = mask
        return out


def test_a_turn_back_ends_the_edge_where_the_band_seen_from_its_start_ends():
    from exanav.pipeline.hybrid import band_end_m

    camera = GroundCamera()
    assert band_end_m(_band_mask(2.0), camera) == math.inf  # runs on out of range
    mask = _band_mask(2.0)
    edges, _ = camera.rows(320, 240)
    mask[edges[1:] >= 3.0] = 0
    assert 3.0 <= band_end_m(mask, camera) < 3.1
    mask[:] = 0
    assert band_end_m(mask, camera) == math.inf  # nothing under the robot: unknown
    plant = UnicyclePlant()
    explorer = Explorer(EndingPath(plant, 9.0))
    run(explorer, plant, rate_hz=5.0, max_time_s=60)
    assert explorer.phase == "done"
    assert explorer.length_m == pytest.approx(9.0, abs=0.15)  # not 7, where it turned


def test_turning_back_and_forward_again_is_a_detour_not_the_end():
    plant = UnicyclePlant()
    explorer = Explorer(Turning(plant, 5.0, 0.0, back_m=1.5))  # back 1.5 m, then on
    run(explorer, plant, rate_hz=5.0, max_time_s=60)
    assert explorer.phase == "follow" and explorer.length_m is None
    assert plant.pose.x > 6.0  # past the turn, going on


def test_a_hairpin_bend_is_followed_not_taken_for_the_path_turning_back():
    plant = UnicyclePlant()
    explorer = Explorer(Turning(plant, 5.0, 2.5))  # the plaza loop's 180 degree bend
    run(explorer, plant, rate_hz=5.0, max_time_s=40)
    assert explorer.phase == "follow" and explorer.length_m is None
    assert plant.pose.y > 4.5 and plant.pose.theta > math.radians(150)  # most of the way round
    with pytest.raises(ValueError, match="turn_back_deg"):
        Explorer(FakePath(), turn_back_deg=0)


# ------------------------------------------------------------- the turn into an open area
def test_path_heading_is_the_median_of_the_last_metres_across_the_seam():
    from exanav.pipeline.hybrid.heading import PathHeading

    h = PathHeading(window_m=1.0)
    assert h.heading() is None
    x = 0.0
    for theta in [0.5] * 20 + [math.pi - 0.02, -math.pi + 0.02] * 6:
        h.add(Pose2D(x, 0.0, theta))
        x -= 0.1
    assert abs(abs(h.heading()) - math.pi) < 0.03  # 0.5 rad is more than a metre back
    h.add(Pose2D(x + 0.1, 0.0, 0.0))  # no travel since the last pose: not counted
    assert abs(abs(h.heading()) - math.pi) < 0.03
    for _ in range(3):  # a swerve in the last 0.3 m does not move the median
        x -= 0.1
        h.add(Pose2D(x, 0.0, -2.3))
    assert abs(abs(h.heading()) - math.pi) < 0.03
    with pytest.raises(ValueError, match="window_m=0"):
        PathHeading(window_m=0)


class HeadingTeacher(FakeTeacher):
    entry_heading = None


def test_a_node_after_an_edge_is_taught_and_replayed_from_the_path_s_heading():
    teacher = HybridTeacher("taught", HeadingTeacher, FakePath(), scheme="star-brief")
    plant = UnicyclePlant()
    plant.pose = Pose2D(0.0, 0.0, 0.2)
    teacher.start_edge("path", "plaza", "plaza")
    run(teacher, plant, rate_hz=5.0, max_time_s=2.0)
    plant.pose = Pose2D(plant.pose.x, plant.pose.y, 1.0)  # turned into the area at the end
    teacher.observe(Pose2D(plant.pose.x + 0.05, plant.pose.y, 1.0))
    teacher.start_node("plaza")
    assert teacher.teacher.entry_heading == pytest.approx(0.2)

    made = []

    class Made(FakeReplayer):
        entry_heading = None

    def make(route):
        made.append(Made(route))
        return made[-1]

    plant = UnicyclePlant()
    plant.pose = Pose2D(0.0, 0.0, -0.3)
    nav = HybridNavigator(_loop_map(2.0), make, FakePath(), clock=lambda: plant.t,
                          edge_end="odometry")
    run(nav, plant, rate_hz=5.0, max_time_s=30.0)
    assert made and made[0].entry_heading == pytest.approx(-0.3)


def test_the_entry_window_is_the_teacher_s_and_the_navigator_s_option():
    teacher = HybridTeacher("taught", HeadingTeacher, FakePath(), scheme="star-brief",
                            entry_window_m=0.5)
    default = HybridTeacher("taught", HeadingTeacher, FakePath(), scheme="star-brief")
    for t, expected in ((teacher, 1.0), (default, 0.2)):
        plant = UnicyclePlant()
        plant.pose = Pose2D(0.0, 0.0, 0.2)
        t.start_edge("path", "plaza", "plaza")
        run(t, plant, rate_hz=5.0, max_time_s=10.0)
        for k in range(8):  # the last 0.8 m of the edge turned into the area
            t.observe(Pose2D(plant.pose.x + 0.1 * (k + 1), plant.pose.y, 1.0))
        t.start_node("plaza")
        # 0.5 m sees only the turn; 5 m mostly the path before it
        assert t.teacher.entry_heading == pytest.approx(expected)
    nav = HybridNavigator(_loop_map(2.0), FakeReplayer, FakePath(), edge_end="odometry",
                          entry_window_m=0.5)
    assert nav.entry_window_m == 0.5
    with pytest.raises(ValueError, match="window_m=0"):
        HybridNavigator(_loop_map(2.0), FakeReplayer, FakePath(), entry_window_m=0)
    with pytest.raises(ValueError, match="window_m=-1"):
        HybridTeacher("t", HeadingTeacher, FakePath(), scheme="star-brief", entry_window_m=-1)


def test_open_area_estimate_is_kept_once_nearer_than_the_first_readable_row():
    # a robot swerving at the area's edge sees the edge farther along its own view: those
    # frames, once the estimate is within the rows that cannot tell, must not move it
    from exanav.pipeline.hybrid import OpenAreaCue

    cue = OpenAreaCue(GroundCamera())
    travelled = 0.0
    for _ in range(10):
        cue.update(_band_mask(2.0, open_from_m=6.0 - travelled), travelled)
        travelled += 0.06
    good = cue.estimate_m
    assert good == pytest.approx(6.0, abs=0.3)
    near = good - 2.3  # the first readable row is about 2.4 m ahead
    for k in range(12):
        cue.update(_band_mask(2.0, open_from_m=4.5), near + 0.05 * k)
    assert cue.estimate_m == good
    # farther off, the same frames do move it (a robot that misread the area's start)
    cue = OpenAreaCue(GroundCamera())
    for _ in range(3):
        cue.update(_band_mask(2.0, open_from_m=6.0), 0.0)
    for k in range(12):
        cue.update(_band_mask(2.0, open_from_m=6.0), 1.0 + 0.05 * k)
    assert cue.estimate_m > 6.5


def test_an_open_area_first_seen_underfoot_starts_where_the_robot_is():
    # the band did not widen ahead; the region filled the view once the follower took the
    # area's surface for path: the area starts here, not a row's distance ahead
    from exanav.pipeline.hybrid import OpenAreaCue

    cue = OpenAreaCue(GroundCamera())
    for k in range(20):
        assert cue.update(_band_mask(2.0), 0.1 * k) is None
    for k in range(3):
        cue.update(_band_mask(2.0, open_from_m=0.0), 10.0 + 0.05 * k)
    assert cue.estimate_m == pytest.approx(10.05)
    # seen coming from farther off, it is placed ahead as before
    cue = OpenAreaCue(GroundCamera())
    for k in range(3):
        cue.update(_band_mask(2.0, open_from_m=5.0), 10.0 + 0.05 * k)
    assert cue.estimate_m == pytest.approx(15.05, abs=0.2)


def test_explore_experiment_runs_each_case_with_its_own_seed(monkeypatch):
    # a run of some cases must give the same edges as the full run: each case's seed
    # comes from its place in CASES, not from its place in the run
    from exanav.pipeline.experiments import explore

    seen = []

    def fake_case(case, k, **_):
        seen.append((case.path, k))
        return {"error_percent": 0.0}

    monkeypatch.setattr(explore, "explore_case", fake_case)
    explore.run_explore(seed=0, cases="campus:north path,plaza:loop path")
    assert seen == [("north path", 3), ("loop path", 0)]
