import math

import numpy as np
import pytest

from exanav.maps.landmarks import Segment
from exanav.pipeline.landmarks import features
from exanav.pipeline.landmarks.histogram import vote
from exanav.pipeline.landmarks.replay import ReplayConfig, Replayer, correct_heading, predict
from exanav.pipeline.landmarks.teach import SegmentTracker, Teacher
from exanav.pipeline.navigator import Navigator
from exanav.robot.types import Pose2D
from tests._landmarks_synth import panorama, view

FOCAL_PX = 160.0 / math.tan(math.radians(30.0))  # 320 px wide, 60 deg field of view


# ------------------------------------------------------------------ histogram (5.3.5)
def test_histogram_bins_and_mode_follow_section_5_3_5():
    h = vote(np.array([-4.0, 2.0, 6.0, 12.0, 25.0, 33.0, 200.0, 400.0]))
    assert h.counts.shape == (31,) and h.centres[0] == -300 and h.centres[15] == 0
    assert h.n == 7  # 400 px is outside [-310, 310)
    assert h.peak_bin == 15 and h.peak == 3
    # mean of differences closer than 30 px to the centre 0 of the highest bin
    assert h.mode == pytest.approx(np.mean([-4.0, 2.0, 6.0, 12.0, 25.0]))
    assert h.support == 5 and h.second == 1
    assert h.locked(min_support=5, margin=1) and not h.locked(min_support=6)


def test_histogram_ties_flat_and_empty():
    flat = vote(np.arange(-300.0, 300.0, 20.0))  # one vote per bin
    assert flat.peak == 1 and flat.second == 1 and flat.confidence == 0.0
    assert not flat.locked(min_support=1)
    tie = vote(np.array([45.0, 45.0, -65.0, -65.0]))
    assert tie.peak_bin == 17  # equal bins: the one closer to 0 px wins
    empty = vote(np.zeros(0))
    assert empty.mode is None and empty.peak_bin == -1 and not empty.locked(1, 0)
    with pytest.raises(ValueError, match="NaN"):
        vote(np.array([np.nan]))
    with pytest.raises(ValueError, match="n_bins=30"):
        vote(np.zeros(3), n_bins=30)


def test_histogram_mode_is_robust_to_outliers(rng):
    true = rng.normal(-37.0, 2.0, 40)
    junk = rng.uniform(-300, 300, 40)
    h = vote(np.concatenate([true, junk]))
    assert abs(h.mode - (-37.0)) < 3.0 and h.locked()


# ------------------------------------------------------------------- prediction
def test_predict_interpolates_between_u_and_v():
    seg = Segment(
        0.0,
        4.0,
        np.zeros((3, 32), np.uint8),
        [5, 9, 2],
        [[100, 50], [10, 10], [0, 0]],
        [[200, 70], [10, 10], [5, 5]],
        [0.0, 1.0, 3.0],
        [2.0, 1.0, 3.5],
    )
    idx, p = predict(seg, 1.0)
    assert idx.tolist() == [1, 0]  # visible ones, highest k first
    np.testing.assert_allclose(p, [[10, 10], [150, 60]])
    assert predict(seg, 3.2)[0].tolist() == [2]
    assert predict(seg, 2.5)[0].tolist() == []


# ----------------------------------------------------------- teach (Algorithm 4)
@pytest.fixture(scope="module")
def scene():
    return panorama(seed=11, width=1400)


def test_tracker_follows_a_panning_view_and_closes_the_segment(scene):
    ext = features.create("orb", 300)
    tr = SegmentTracker(ext.descriptor_size, ext.binary)
    for i in range(6):  # the view pans 4 px per 0.1 m
        tr.update(ext.extract(view(scene, 200 + 4 * i)), 0.1 * i)
    seg = tr.close(alpha=0.25)
    assert seg.alpha == 0.25 and seg.s == pytest.approx(0.5)
    long = seg.k >= 6
    assert long.sum() > 50
    # tracked from the first to the last image: f=0, g=0.5 and moved 20 px left
    np.testing.assert_allclose(seg.f[long], 0.0)
    np.testing.assert_allclose(seg.g[long], 0.5)
    shift = seg.u[long, 0] - seg.v[long, 0]
    assert np.median(shift) == pytest.approx(20.0, abs=0.5) and np.all(np.abs(shift - 20) < 3)
    assert np.all(seg.k >= 2)  # single sightings dropped


def test_tracker_rejects_distance_going_back(scene):
    ext = features.create("orb", 50)
    tr = SegmentTracker(ext.descriptor_size)
    tr.update(ext.extract(view(scene, 0)), 1.0)
    with pytest.raises(ValueError, match=r"d=0\.5 is behind"):
        tr.update(ext.extract(view(scene, 0)), 0.5)


# -------------------------------------------- a panorama world: heading -> image shift
class PanoramaWorld:
    """A robot on a line looking at a far panorama: the image shifts with heading only."""

    def __init__(self, scene, theta=0.0):
        self.scene, self.pose = scene, Pose2D(0.0, 0.0, theta)

    def frame(self):
        col0 = 500 - round(self.pose.theta * FOCAL_PX)  # heading left -> scene right
        return view(self.scene, col0)

    def move(self, v, w, dt):
        th = self.pose.theta + w * dt
        self.pose = Pose2D(
            self.pose.x + v * dt * math.cos(th), self.pose.y + v * dt * math.sin(th), th
        )


def _teach_straight(scene, metres=1.0, scheme="orb"):
    world = PanoramaWorld(scene)
    teacher = Teacher(features.create(scheme, 300))
    assert isinstance(teacher, Navigator)
    teacher.forward()
    while teacher.segment_distance_m < metres:
        out = teacher.step(world.frame(), world.pose)
        world.move(out.command.v, out.command.w, 0.25)
    route = teacher.finish()
    return route, world


def test_teacher_records_one_segment_per_forward_run(scene):
    route, _ = _teach_straight(scene, 0.6)
    assert len(route.segments) == 1 and route.image_size == (320, 240)
    seg = route.segments[0]
    assert seg.s == pytest.approx(0.6, abs=0.05) and len(seg) > 50
    assert seg.alpha == 0.0


def test_teacher_closes_the_segment_where_the_robot_stopped(scene):
    # s is the distance at the frame where the stop takes effect, not at the frame before
    world = PanoramaWorld(scene)
    teacher = Teacher(features.create("orb", 300))
    teacher.forward()
    for _ in range(8):
        out = teacher.step(world.frame(), world.pose)
        world.move(out.command.v, out.command.w, 0.25)
    teacher.stop()
    assert teacher.moving  # closes at the next frame
    stopped_at = world.pose
    out = teacher.step(world.frame(), world.pose)
    assert out.command.v == 0.0 and not teacher.moving
    route = teacher.finish()
    (seg,) = route.segments
    assert seg.s == pytest.approx(stopped_at.x) and seg.s == pytest.approx(8 * 0.15 * 0.25)
    assert seg.g.max() == pytest.approx(seg.s)  # the last frame tracked landmarks too
    # a turn closes the same way; finish() closes an open segment at once
    teacher = Teacher(features.create("orb", 300))
    teacher.forward()
    world = PanoramaWorld(scene)
    for _ in range(3):
        out = teacher.step(world.frame(), world.pose)
        world.move(out.command.v, out.command.w, 0.25)
    teacher.turn(1.0)
    out = teacher.step(world.frame(), world.pose)
    assert out.command.v == 0.0 and out.command.w > 0 and not teacher.moving
    teacher.forward()
    out = teacher.step(world.frame(), world.pose)
    assert teacher.moving
    route = teacher.finish()
    assert [round(sg.s, 6) for sg in route.segments] == [round(3 * 0.15 * 0.25, 6), 0.0]


@pytest.mark.parametrize("arrive", [True, False])
def test_replay_arrives_at_the_segment_end(scene, arrive):
    # at 0.13 m/s and 4 Hz a frame's travel is 32.5 mm; s is not a multiple of it
    route, _ = _teach_straight(scene, 0.6)
    s, step = route.segments[0].s, 0.13 * 0.25
    n = math.floor(s / step)  # full-speed frames before the end
    assert 0.2 < s / step - n < 0.8
    now = [0.0]
    cfg = ReplayConfig(speed_m_s=0.13, arrive=arrive)
    rep = Replayer(route, features.create("orb", 300), cfg, clock=lambda: now[0])
    world, travelled, speeds = PanoramaWorld(scene), 0.0, []
    for _ in range(100):
        out = rep.step(world.frame(), world.pose)
        if out.done:
            break
        speeds.append(out.command.v)
        x0, y0 = world.pose.x, world.pose.y
        world.move(out.command.v, out.command.w, 0.25)
        travelled += math.hypot(world.pose.x - x0, world.pose.y - y0)
        now[0] += 0.25
    assert out.done
    if arrive:
        assert travelled == pytest.approx(s, abs=1e-9)
        assert speeds[-1] == pytest.approx((s - n * step) / 0.25, abs=1e-9)
    else:  # the counter crosses s up to a frame's travel late
        assert travelled - s == pytest.approx((n + 1) * step - s, abs=1e-9)
        assert travelled - s > 0.2 * step


def test_correct_heading_measures_a_known_shift(scene):
    route, _ = _teach_straight(scene, 0.4)
    ext = features.create("orb", 300)
    for shift in (-60, -25, 0, 35):
        corr = correct_heading(route.segments[0], ext.extract(view(scene, 500 + shift)), 0.2)
        assert corr.histogram.locked()
        # features appear `shift` px further left -> p_x - u_x = +shift
        assert corr.histogram.mode == pytest.approx(shift, abs=1.0)


def test_replay_steers_a_rotated_robot_back_and_finishes(scene):
    route, _ = _teach_straight(scene, 1.0)
    now = [0.0]
    rep = Replayer(route, features.create("orb", 300), clock=lambda: now[0])
    assert isinstance(rep, Navigator)
    world = PanoramaWorld(scene, theta=math.radians(-8.0))
    statuses, thetas = [], []
    for _ in range(200):
        out = rep.step(
            world.frame(), Pose2D(world.pose.x, world.pose.y, 0.0) if not statuses else world.pose
        )
        statuses.append(out.status)
        thetas.append(world.pose.theta)
        if out.done:
            break
        world.move(out.command.v, out.command.w, 0.25)
        now[0] += 0.25
    assert statuses[-1] == "done"
    assert "ok" in statuses and "lost" not in statuses
    assert abs(world.pose.theta) < math.radians(1.5) < abs(thetas[0])


def test_replay_never_steers_on_noise_and_stops_after_timeout(scene):
    route, _ = _teach_straight(scene, 0.5)
    now = [0.0]
    cfg = ReplayConfig(lost_timeout_s=1.0)
    rep = Replayer(route, features.create("orb", 300), cfg, clock=lambda: now[0])
    rng = np.random.default_rng(0)
    pose = Pose2D()
    statuses = []
    for _ in range(10):
        noise = rng.integers(0, 256, (240, 320, 3), dtype=np.uint8)  # nothing from the map
        out = rep.step(noise, pose)
        statuses.append(out.status)
        if out.status == "lost":
            assert out.command.w == 0.0  # heading held by odometry, no vision steering
            assert out.command.v == cfg.lost_speed_m_s
        pose = Pose2D(pose.x + out.command.v * 0.3, 0.0, 0.0)
        now[0] += 0.3
    assert statuses[0] == "lost" and statuses[-1] == "stopped"
    assert rep.step(noise, pose).command.v == 0.0


def test_replay_turns_by_alpha_first():
    seg = Segment.empty(math.pi / 2, 1.0, 32)
    from exanav.maps.landmarks import Route

    rep = Replayer(Route([seg], scheme="orb"), features.create("orb", 50), clock=lambda: 0.0)
    frame = np.zeros((240, 320, 3), np.uint8)
    out = rep.step(frame, Pose2D(0, 0, 0.3))
    assert out.status == "turning" and out.command.w > 0 and out.command.v == 0
    out = rep.step(frame, Pose2D(0, 0, 0.3 + math.pi / 2))
    assert out.status == "lost"  # turn finished, the empty segment gives no votes
    with pytest.raises(ValueError, match="route has no segments"):
        Replayer(Route([]))


def test_overlay_draws_figure_5_2(scene):
    from exanav.pipeline.landmarks.overlay import draw_overlay

    route, _ = _teach_straight(scene, 0.3)
    ext = features.create("orb", 300)
    frame = view(scene, 520)
    feats = ext.extract(frame)
    corr = correct_heading(route.segments[0], feats, 0.1)
    img = draw_overlay(frame, corr, feats, status="ok seg 0")
    assert img.shape == (320, 320, 3) and img.dtype == np.uint8
    assert not np.array_equal(img[:240], frame)  # markers drawn
    strip = img[240:]
    peak_col = int(corr.histogram.peak_bin * 320 / 31) + 2  # inside the bar, off the mode line
    assert tuple(strip[70, peak_col]) == (40, 220, 40)  # the highest bar is green
    with pytest.raises(ValueError, match="histogram_height=5"):
        draw_overlay(frame, corr, feats, histogram_height=5)


def test_loops_start_with_the_closing_turn():
    from exanav.maps.landmarks import Route

    segs = [Segment.empty(a, 0.2, 32) for a in (0.0, math.pi / 2, math.pi / 2, math.pi / 2)]
    rep = Replayer(
        Route(segs, scheme="orb"),
        features.create("orb", 10),
        loops=2,
        config=ReplayConfig(lost_timeout_s=1e9),
        clock=lambda: 0.0,
    )
    frame = np.zeros((240, 320, 3), np.uint8)
    pose, turns = Pose2D(), []
    for _ in range(1000):
        out = rep.step(frame, pose)
        if out.done:
            break
        if out.status == "turning":
            turns.append((rep.loop, rep.segment_index))
        th = pose.theta + out.command.w * 0.1
        pose = Pose2D(
            pose.x + out.command.v * 0.1 * math.cos(th),
            pose.y + out.command.v * 0.1 * math.sin(th),
            th,
        )
    assert out.done and rep.loop == 1
    # loop 2 turns at its first segment (+90 deg back to the first heading)
    assert (1, 0) in turns and (0, 0) not in turns
    assert math.hypot(pose.x, pose.y) < 0.1


# ------------------------------------------------- a short experiment in the simulator
def test_short_simulated_teach_and_replay_beats_odometry_only():
    pytest.importorskip("exanav.robot.sim.simulation")
    from exanav.pipeline.experiments.landmarks import Scenario, run_scenario

    scenario = Scenario(
        "square",
        waypoints=np.array([[0.0, 0.0], [3.0, 0.0], [3.0, 2.0]]),
        replay_appearance={"gain": 0.85, "sun_azimuth_deg": 210.0},
    )
    r = run_scenario("short", scenario, seed=0, device="cpu", algorithm5_only=False)
    assert r["experiment"] == "short" and r["path_length_m"] == pytest.approx(5.0)
    assert r["map"]["segments"] == 2 and r["map"]["landmarks"] > 200
    (entry,) = r["loops"]
    assert entry["statuses"].get("ok", 0) > 0.8 * sum(entry["statuses"].values()) - 25
    assert entry["final_error_m"] < 0.2
    assert r["odometry_only_final_error_m"] > 2 * entry["final_error_m"]


def test_visual_distance_inverts_the_row_interpolation():
    from exanav.pipeline.landmarks.features import Features
    from exanav.pipeline.landmarks.replay import estimate_distance

    n = 8
    rng = np.random.default_rng(3)
    u = np.stack([rng.uniform(20, 300, n), rng.uniform(20, 100, n)], axis=1)
    v = u + np.array([0.0, 20.0])  # each landmark moves 20 rows down between f = 1 and g = 2 m
    seg = Segment(
        0.0, 3.0, rng.integers(0, 256, (n, 32), dtype=np.uint8), [3] * n, u, v, [1.0] * n, [2.0] * n
    )
    # the robot is really at 1.75 m: landmarks are 15 rows down (heading shift 12 px)
    feats = Features(
        (u + np.array([-12.0, 15.0])).astype(np.float32),
        seg.descriptors.copy(),
        np.ones(n, np.float32),
    )
    corr = correct_heading(seg, feats, 1.5)  # odometry says 1.5 m
    assert corr.histogram.mode == pytest.approx(12.0, abs=1e-3)
    d, votes = estimate_distance(seg, corr, feats)
    assert votes == n and d == pytest.approx(1.75)
    d, votes = estimate_distance(seg, corr, feats, max_track_m=0.5)  # tracks too long
    assert d is None and votes == 0


def test_simulated_teaching_is_deterministic():
    pytest.importorskip("exanav.robot.sim.simulation")
    from exanav.pipeline.experiments.landmarks import default_extractor, teach_route
    from exanav.robot.sim import Simulation

    routes = []
    for _ in range(2):
        sim = Simulation("square", seed=4, device="cpu")
        routes.append(
            teach_route(sim, np.array([[0.0, 0.0], [1.0, 0.0]]), Teacher(default_extractor()))
        )
    assert routes[0].n_landmarks > 100 and routes[0].equals(routes[1])


def test_scripted_operator_teaches_turn_move_in_the_loop():
    pytest.importorskip("exanav.robot.sim.simulation")
    from exanav.pipeline.experiments.landmarks import default_extractor
    from exanav.pipeline.landmarks.operator import ScriptedOperator
    from exanav.pipeline.runner import run
    from exanav.robot.sim import Simulation

    sim = Simulation("square", seed=5, device="cpu")
    ends: list = []
    operator = ScriptedOperator(Teacher(default_extractor()), np.array([[0.0, 0.0], [1.0, 0.0],
                                                                        [1.0, 0.6]]),
                                lambda: sim.true_pose, segment_ends=ends)
    log = run(operator, sim, rate_hz=5.0, max_time_s=120.0)
    assert log.stop_reason == "done" and operator.route is not None
    assert len(operator.route.segments) == 2 and len(ends) == 2
    assert abs(ends[0].x - 1.0) < 0.1 and abs(ends[1].y - 0.6) < 0.1
    assert operator.route.segments[1].alpha == pytest.approx(math.pi / 2, abs=0.15)
    assert log.status.count("teaching") == len(log) - 1
    with pytest.raises(ValueError, match="N >= 2"):
        ScriptedOperator(Teacher(default_extractor()), np.zeros((1, 2)), lambda: sim.true_pose)
    with pytest.raises(ValueError, match="max_steps=0"):
        ScriptedOperator(Teacher(default_extractor()), np.zeros((2, 2)), lambda: sim.true_pose,
                         max_steps=0)


# ------------------------------------------------------- the shared heading estimator
def test_replayer_votes_come_from_the_shared_estimator(scene, monkeypatch):
    """The replayer's correspondences are heading_votes' (no ratio test of its own)."""
    from exanav.pipeline.landmarks import replay as replay_module
    from exanav.pipeline.landmarks.matching import PRODUCT_VOTES, THESIS_VOTES, heading_votes, knn2

    route, _ = _teach_straight(scene, 0.4)
    seg = route.segments[0]
    feats = features.create("orb", 300).extract(view(scene, 520))
    corr = correct_heading(seg, feats, 0.2)
    index, p = predict(seg, 0.2)
    ref = heading_votes(p, seg.descriptors[index], feats.xy, feats.descriptors, PRODUCT_VOTES,
                        binary=seg.binary)
    assert corr.votes is not None and len(corr.votes) == len(ref) > len(corr.pairs)
    np.testing.assert_array_equal(corr.votes.dx, ref.dx)
    np.testing.assert_array_equal(corr.votes.weight, ref.weight)
    np.testing.assert_array_equal(corr.pairs, np.c_[ref.idx_a[ref.is_match],
                                                    ref.idx_b[ref.is_match]])
    expected = vote(ref.dx, weights=ref.weight, refine=ref.is_match)
    np.testing.assert_array_equal(corr.histogram.counts, expected.counts)
    assert corr.histogram.mode == expected.mode
    # the thesis's rule through the same function: the one-way ratio test 0.8
    thesis = correct_heading(seg, feats, 0.2, votes=THESIS_VOTES)
    idx1, dist1, idx2, dist2 = knn2(seg.descriptors[index], feats.descriptors)
    ok = np.flatnonzero((idx2 >= 0) & (dist1 < np.float32(0.8) * dist2))
    np.testing.assert_array_equal(thesis.pairs, np.c_[ok, idx1[ok]])
    np.testing.assert_array_equal(thesis.histogram.counts,
                                  vote(p[ok, 0] - feats.xy[idx1[ok], 0]).counts)

    # a Replayer step goes through heading_votes with its config's estimator
    seen = []

    def spy(*args, **kwargs):
        seen.append(args[4])
        return heading_votes(*args, **kwargs)

    monkeypatch.setattr(replay_module, "heading_votes", spy)
    cfg = ReplayConfig(votes=THESIS_VOTES, min_confidence=0.0)
    rep = Replayer(route, features.create("orb", 300), cfg, clock=lambda: 0.0)
    rep.step(view(scene, 500), Pose2D())
    rep.step(view(scene, 500), Pose2D(0.05, 0.0, 0.0))
    assert seen and all(v == THESIS_VOTES for v in seen)
    assert ReplayConfig().votes == PRODUCT_VOTES


def test_replay_cli_estimator_options_build_the_eval_features_estimators():
    import argparse

    from exanav.pipeline.cli.replay import replay_votes
    from exanav.pipeline.landmarks.matching import PRODUCT_VOTES, THESIS_VOTES

    def ns(**kw):
        base = {"protocol": "grief", "voting": "weighted", "knn": 4, "match_weight": 4.0}
        return argparse.Namespace(**(base | kw))

    assert replay_votes(ns()) == {"votes": PRODUCT_VOTES, "min_confidence": 0.3}
    assert replay_votes(ns(protocol="thesis", voting="matches")) == {
        "votes": THESIS_VOTES, "min_confidence": 0.0}


def test_product_votes_lock_on_the_route_and_not_on_unrelated_views(scene):
    """Candidates' floor: without min_confidence, unrelated views would lock (peak > second + 2)."""
    from exanav.pipeline.landmarks.matching import THESIS_VOTES

    route, _ = _teach_straight(scene, 0.4)
    seg, cfg = route.segments[0], ReplayConfig()
    ext = features.create("orb", 300)
    rng = np.random.default_rng(1)
    noise = [ext.extract(rng.integers(0, 256, (240, 320, 3), np.uint8)) for _ in range(12)]
    other = [ext.extract(view(panorama(seed=s, width=1400), 500 + 7 * s)) for s in range(1, 13)]
    true = [ext.extract(view(scene, 500 + s)) for s in (-90, 0, 70)]

    def locks(frames, votes=cfg.votes, floor=cfg.min_confidence):
        return [correct_heading(seg, f, 0.2, votes=votes).histogram.locked(
            cfg.min_matches, cfg.margin, floor) for f in frames]

    assert all(locks(true)) and all(locks(true, THESIS_VOTES, 0.0))
    assert sum(locks(noise)) <= 1  # 10 % of 60 random images lock at 0.3 (0 % with the thesis)
    # no more unrelated scenes lock than with the thesis's votes and rule
    assert sum(locks(other)) <= sum(locks(other, THESIS_VOTES, 0.0))
    assert sum(locks(noise + other, floor=0.0)) >= 12  # the thesis's e alone fails here


def test_a_first_turn_is_taught_and_replayed_from_the_entry_heading(scene):
    # a hybrid node after an edge: alpha is measured from the path's heading, not from
    # the heading at the first frame, and the replay turns from the path's heading too
    world = PanoramaWorld(scene, theta=0.4)  # the follower had turned into the area
    teacher = Teacher(features.create("orb", 300))
    teacher.entry_heading = 0.0  # the path's heading
    teacher.forward()
    while teacher.segment_distance_m < 0.3:
        out = teacher.step(world.frame(), world.pose)
        world.move(out.command.v, out.command.w, 0.25)
    (seg,) = teacher.finish().segments
    assert seg.alpha == pytest.approx(0.4)

    from exanav.maps.landmarks import Route

    rep = Replayer(Route([Segment.empty(0.4, 1.0, 32)], scheme="orb"),
                   features.create("orb", 50), clock=lambda: 0.0)
    rep.entry_heading = 0.0
    frame = np.zeros((240, 320, 3), np.uint8)
    out = rep.step(frame, Pose2D(0, 0, 0.4))  # already facing the taught direction
    assert out.status != "turning" and out.command.v >= 0
    rep = Replayer(Route([Segment.empty(0.4, 1.0, 32)], scheme="orb"),
                   features.create("orb", 50), clock=lambda: 0.0)
    assert rep.step(frame, Pose2D(0, 0, 0.4)).status == "turning"  # no entry heading
