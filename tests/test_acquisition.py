"""Tests of the path-acquisition scan: geometry, view score, state machine.

The ground geometry is checked against the simulator's own camera projection; the view
score on synthetic masks with known answers and on rendered campus views (facing along
the path from its edge must beat facing the verge); the scan's state machine on a fake
turntable (the navigator around it: tests/test_path_navigator.py); one short closed
loop starts literally at the edge.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from exanav.pipeline.path_following.acquisition import (
    GroundCamera,
    Scan,
    band_score,
    best_heading,
)
from exanav.robot.config import RobotConfig
from exanav.robot.types import Command, Pose2D


# ------------------------------------------------------------------- geometry
def test_ground_rows_match_the_simulators_projection():
    from exanav.robot.sim import CameraConfig

    cfg = CameraConfig()
    ground = GroundCamera(cfg.height_m, cfg.tilt_deg, cfg.hfov_deg, cfg.forward_m)
    edges, lateral = ground.rows(cfg.width, cfg.height)
    rot, origin = cfg.pose_matrices(Pose2D())
    model = cfg.model()
    rng = np.random.default_rng(0)
    for ahead, left in zip(rng.uniform(0.7, 15.0, 20), rng.uniform(-0.4, 0.4, 20),
                           strict=True):
        left = left * ahead  # inside the 66 degree field
        cam = (np.array([ahead, left, 0.0]) - origin) @ rot
        row, col = model.project(cam[None])[0]
        r, c = math.floor(row + 0.5), math.floor(col + 0.5)
        assert edges[r + 1] <= ahead + 1e-9 <= edges[r] + 2e-9  # the row that sees it
        assert lateral[r, c] == pytest.approx(left, abs=0.02 * ahead)
    # documented numbers: the bottom row meets the ground 0.59 m ahead of the camera
    # (0.64 m ahead of the robot's centre), the optical axis 0.40 / tan(8 deg) + 0.05 =
    # 2.90 m ahead, the top row never meets it
    assert edges[-1] - cfg.forward_m == pytest.approx(0.59, abs=0.01)
    assert np.interp(cfg.height / 2, np.arange(cfg.height + 1), edges) == pytest.approx(
        0.40 / math.tan(math.radians(8.0)) + 0.05, rel=1e-6)
    assert np.isinf(edges[0]) and np.isnan(lateral[0]).all()
    assert np.all(np.diff(edges[np.isfinite(edges)]) < 0)  # further up, further away


def test_the_ground_camera_of_the_robot_profile_is_the_simulators():
    from exanav.robot.sim import CameraConfig

    cfg, ground = CameraConfig(), GroundCamera.from_robot(RobotConfig())
    assert (ground.height_m, ground.tilt_deg, ground.hfov_deg, ground.forward_m) == (
        cfg.height_m, cfg.tilt_deg, cfg.hfov_deg, cfg.forward_m)
    assert GroundCamera.from_robot(RobotConfig(camera_tilt_deg=12.0)).tilt_deg == 12.0


@pytest.mark.parametrize(("size", "rows"), [((320, 240), (140, 165)), ((160, 120), (70, 82)),
                                            ((640, 480), (280, 330))])
def test_band_rows_are_the_rows_whose_ground_lies_between_two_distances(size, rows):
    ground = GroundCamera()
    top, bottom = ground.band_rows(*size, 1.25, 1.85)
    assert (top, bottom) == rows
    edges, _ = ground.rows(*size)
    assert edges[top] <= 1.85 and edges[bottom] >= 1.25  # every band row inside
    assert edges[top - 1] > 1.85 and edges[bottom + 1] < 1.25  # the next ones are not
    near, far = ground.band_rows(*size, 1.0, 3.0)
    assert near < top and far > bottom  # a wider band: more rows on both sides


def test_band_rows_reject_bands_no_row_sees():
    ground = GroundCamera()
    with pytest.raises(ValueError, match="no whole image row"):
        ground.band_rows(320, 240, 0.1, 0.5)  # under the bottom row (0.64 m)
    with pytest.raises(ValueError, match="no whole image row"):
        ground.band_rows(320, 240, 1.500, 1.501)  # thinner than a row
    with pytest.raises(ValueError, match="near_m"):
        ground.band_rows(320, 240, 2.0, 1.0)


def test_ground_camera_rejects_bad_mountings():
    with pytest.raises(ValueError, match="height_m"):
        GroundCamera(height_m=0.0)
    with pytest.raises(ValueError, match="tilt_deg"):
        GroundCamera(tilt_deg=0.0)
    with pytest.raises(ValueError, match="hfov_deg"):
        GroundCamera(hfov_deg=200.0)


# ----------------------------------------------------------------- band score
def _band_mask(width: int, height: int, centre_m: float, width_m: float,
               ground: GroundCamera | None = None) -> np.ndarray:
    """A mask of the ground strip ``|lateral - centre_m| <= width_m / 2`` (a straight path)."""
    _, lateral = (ground or GroundCamera()).rows(width, height)
    with np.errstate(invalid="ignore"):
        return (np.abs(lateral - centre_m) <= width_m / 2).astype(np.uint8)


def test_a_path_seen_along_scores_the_depth_over_which_both_edges_are_in_view():
    ground = GroundCamera()
    edges, _ = ground.rows(320, 240)
    mask = _band_mask(320, 240, 0.0, 2.0)
    # both edges (1 m to each side) are in view beyond 1 / tan(33 deg) ~ 1.5 m ahead
    first = 1.0 / math.tan(math.radians(33.0))
    got = band_score(mask, max_range_m=12.0)
    assert got == pytest.approx(12.0 - first, abs=0.15)
    # off centre, the far edge comes into view later: less of the band is seen
    off = band_score(_band_mask(320, 240, -0.9, 2.0), max_range_m=12.0)
    assert off == pytest.approx(12.0 - 1.9 / math.tan(math.radians(33.0)), abs=0.3)
    assert off < got
    # mirrored mask, same score; a larger range counts more
    assert band_score(mask[:, ::-1]) == pytest.approx(got, rel=1e-9)
    assert band_score(mask, max_range_m=20.0) > got
    assert edges[-1] < first  # (the rows below 1.5 m see the band's middle only)


def test_a_lawn_an_empty_view_and_a_path_seen_across_score_nothing():
    h, w = 240, 320
    lawn = np.zeros((h, w), np.uint8)
    lawn[84:] = 1  # the region fills every row below the horizon from side to side
    assert band_score(lawn) == 0.0
    assert band_score(np.zeros((h, w), np.uint8)) == 0.0
    # across a path: full-width rows from the bottom to 2.5 m ahead, nothing beyond
    edges, _ = GroundCamera().rows(w, h)
    across = np.zeros((h, w), np.uint8)
    across[edges[1:] <= 2.5] = 1
    assert band_score(across) == 0.0
    # a strip too wide (6 m) or too narrow (0.2 m) for a path scores nothing either
    assert band_score(_band_mask(w, h, 0.0, 6.0), max_range_m=20.0) == 0.0
    assert band_score(_band_mask(w, h, 0.0, 0.2)) == 0.0


def test_rows_of_another_width_than_the_bands_do_not_count():
    h, w = 240, 320
    mask = _band_mask(w, h, 0.0, 2.0)
    base = band_score(mask)
    edges, lateral = GroundCamera().rows(w, h)
    wide = mask.copy()
    far = (edges[1:] > 6.0) & (edges[1:] <= 8.0)  # 2 m of ground where the region widens
    with np.errstate(invalid="ignore"):
        wide[far] = (np.abs(lateral[far]) <= 1.8).astype(np.uint8)  # 3.6 m wide
    lost = float(np.sum(edges[:-1][far] - edges[1:][far]))
    assert band_score(wide) == pytest.approx(base - lost, rel=0.01)
    # counted (a looser ratio), the wider rows make the width change: penalised
    assert band_score(wide, width_ratio=2.0, width_slope=None) == pytest.approx(
        band_score(mask, width_slope=None), rel=1e-9)
    assert band_score(wide, width_ratio=2.0) < 0.95 * band_score(mask, width_slope=None)


def test_a_wedge_scores_less_than_a_band_of_constant_width():
    h, w = 240, 320
    edges, lateral = GroundCamera().rows(w, h)
    ahead = edges[1:, None]
    with np.errstate(invalid="ignore"):
        wedge = (np.abs(lateral - 0.3) <= 0.2 * ahead).astype(np.uint8)  # 0.4 m per m
    plain = band_score(wedge, width_slope=None)
    assert plain > 2.0
    assert band_score(wedge) == pytest.approx(plain * math.exp(-0.4 / 0.2), rel=0.05)


def test_rows_where_the_region_is_wider_than_the_band_count_against_it():
    h, w = 240, 320
    mask = _band_mask(w, h, 0.0, 2.0)
    base = band_score(mask)
    edges, _ = GroundCamera().rows(w, h)
    lawn = mask.copy()
    near = (edges[1:] > 2.0) & (edges[1:] <= 3.0)  # the image sees 2.6-3.9 m of ground
    lawn[near] = 1  # the region fills those rows: wider than the 2 m band
    depth = float(np.sum(edges[:-1][near] - edges[1:][near]))
    assert band_score(lawn) == pytest.approx(base - 2 * depth, rel=0.01)  # lost, then against


def test_band_score_rejects_bad_arguments():
    mask = np.zeros((240, 320), np.uint8)
    with pytest.raises(ValueError, match="mask has shape"):
        band_score(np.zeros((240, 320, 3), np.uint8))
    with pytest.raises(ValueError, match="max_range_m"):
        band_score(mask, max_range_m=0.0)
    with pytest.raises(ValueError, match="min_width_m"):
        band_score(mask, min_width_m=3.0, max_width_m=2.0)
    with pytest.raises(ValueError, match="width_ratio"):
        band_score(mask, width_ratio=0.5)
    with pytest.raises(ValueError, match="width_slope"):
        band_score(mask, width_slope=0.0)


# ------------------------------------------------------ rendered campus views
@pytest.fixture(scope="module")
def campus_views():
    """Score views from literally at the south path's left edge (0.9 m from its centre)."""
    from exanav.pipeline.experiments.follow import FollowSettings, path_line
    from exanav.robot.sim import CameraConfig, Simulation
    from exanav.robot.sim.world import build_world

    world = build_world("campus")
    line = path_line(world, "south path")
    sim = Simulation(world, seed=0, device="cpu", camera=CameraConfig())
    follower = FollowSettings().make_follower("cpu")

    def score(s_m: float, lateral_m: float, heading_deg: float) -> float:
        rgb, _ = sim.render(line.pose_at(s_m, lateral_m, math.radians(heading_deg)))
        return band_score(follower.step(rgb).mask)

    return score


@pytest.mark.parametrize("s_m", [1.5, 30.0])
def test_rendered_views_along_the_path_beat_views_of_the_verge(campus_views, s_m):
    # (at 30 m the sunlit lawn between the path and a tree's shadow is the best verge
    # view, 4.0 against 6.6 along the path)
    along = [campus_views(s_m, 0.9, h) for h in (-15.0, 0.0)]  # facing along the path
    verge = [campus_views(s_m, 0.9, h) for h in (30.0, 45.0, 60.0)]  # facing away
    assert min(along) > 1.5 * max(verge), (along, verge)
    right = [campus_views(s_m, -0.9, h) for h in (15.0, 0.0)]  # the right edge: mirrored
    lawn = [campus_views(s_m, -0.9, h) for h in (-30.0, -45.0, -60.0)]
    assert min(right) > 1.5 * max(lawn), (right, lawn)


# ---------------------------------------------------------------- best heading
def test_best_heading_takes_the_middle_of_the_best_plateau():
    h = np.radians(np.arange(-90.0, 91.0, 10.0))
    s = np.zeros_like(h)
    s[np.isclose(h, np.radians(-40))] = 9.0  # one spike
    s[(h >= np.radians(20)) & (h <= np.radians(50))] = 6.0  # a plateau 20..50
    got, score = best_heading(h, s, window_rad=math.radians(30))
    assert math.degrees(got) == pytest.approx(35.0, abs=5.1) and score == pytest.approx(6.0)
    spike, _ = best_heading(h, s, window_rad=0.0)  # no averaging: the spike
    assert math.degrees(spike) == pytest.approx(-40.0)
    tie, _ = best_heading(np.radians([-30.0, 20.0, 60.0]), np.array([1.0, 1.0, 1.0]), 0.0)
    assert math.degrees(tie) == pytest.approx(20.0)  # ties: the least turning
    with pytest.raises(ValueError, match="headings_rad"):
        best_heading(np.zeros(0), np.zeros(0))
    with pytest.raises(ValueError, match="window_rad"):
        best_heading(np.zeros(2), np.zeros(2), window_rad=-1.0)


# --------------------------------------------------------------- state machine
def _turntable(scan: Scan, score_at, theta0: float, frames: int, dt: float = 0.25,
               delay: int = 0):
    """Turn on the spot by the scan's commands; odometry heading = true heading + theta0.

    ``score_at(true_heading_rad)`` scores a view; with ``delay`` the view is the one
    taken that many frames before. Returns the commands and the true headings.
    """
    heading, seen, commands = 0.0, [], []
    scan.begin(theta0)
    for _ in range(frames):
        seen.append(heading)
        h = scan.track(math.atan2(math.sin(heading + theta0), math.cos(heading + theta0)))
        if scan.scanning:
            scan.view(h, score_at(seen[max(0, len(seen) - 1 - delay)]))
        if scan.phase == "failed":
            break
        command = scan.turn(h)
        if command is None:
            break
        assert command.v == 0.0
        commands.append(command)
        heading += command.w * dt
    return commands, heading, seen


def _path_at(path_deg: float):
    return lambda heading: 3.0 if abs(math.degrees(heading) - path_deg) < 25 else 0.0


@pytest.mark.parametrize("path_deg", [-50.0, 40.0])
def test_the_scan_turns_right_then_left_then_back_to_the_best_view(path_deg):
    scan = Scan(scan_deg=90, turn_rate_rad_s=0.8)
    commands, heading, _ = _turntable(scan, _path_at(path_deg), theta0=3.0, frames=60)
    assert scan.phase == "done"
    w = [c.w for c in commands]
    first_left = next(k for k, x in enumerate(w) if x > 0)
    assert all(x == -0.8 for x in w[:first_left])  # right first, at the scan's rate
    assert math.degrees(min(scan.headings)) <= -90 and math.degrees(max(scan.headings)) >= 90
    assert math.degrees(scan.target_rad) == pytest.approx(path_deg, abs=12.0)
    assert math.degrees(heading) == pytest.approx(math.degrees(scan.target_rad), abs=3.5)
    scan.begin(0.0)
    assert scan.phase == "scan_right" and scan.scores == []


def test_views_older_than_their_odometry_are_scored_where_they_were_taken():
    scan = Scan(frame_delay=2)
    _, _, seen = _turntable(scan, _path_at(-50.0), theta0=0.0, frames=60, delay=2)
    n = len(scan.scores)
    np.testing.assert_allclose(scan.headings, [seen[max(0, k - 2)] for k in range(n)],
                               atol=1e-9)
    assert math.degrees(scan.target_rad) == pytest.approx(-50.0, abs=12.0)


def test_a_scan_with_no_band_in_any_view_fails():
    scan = Scan(scan_deg=60)
    commands, _, _ = _turntable(scan, lambda h: 0.0, theta0=0.0, frames=40)
    assert scan.phase == "failed" and max(scan.scores) == 0.0
    assert "no view of the scan" in scan.failure and "+-60 deg" in scan.failure
    assert len(commands) >= 2 * 60 / math.degrees(0.8 * 0.25)  # it turned both ways first
    with pytest.raises(ValueError, match="failed"):
        scan.turn(0.0)


def test_scan_rejects_bad_options_and_scores():
    for kwargs, match in [({"scan_deg": 0.0}, "scan_deg"),
                          ({"turn_rate_rad_s": 0.0}, "turn_rate"),
                          ({"tolerance_deg": 0.0}, "tolerance_deg"),
                          ({"window_deg": -1.0}, "window_deg"),
                          ({"frame_delay": -1}, "frame_delay"),
                          ({"frame_delay": 1.5}, "frame_delay")]:
        with pytest.raises(ValueError, match=match):
            Scan(**kwargs)
    scan = Scan()
    with pytest.raises(ValueError, match="score=nan"):
        scan.view(0.0, float("nan"))
    scan.phase = "return"
    with pytest.raises(ValueError, match="while scanning"):
        scan.view(0.0, 1.0)
    assert scan.turn(scan.target_rad) is None and scan.phase == "done"
    assert Scan().turn(0.0) == Command(0.0, -0.8)


# ----------------------------------------------------------------- closed loop
def test_short_closed_loop_from_literally_at_the_edge_pointing_45_degrees_away():
    """From 0.9 m left of the centre (the outer wheel on the edge), 45 degrees away.

    Without the scan the follower models the verge in its ROI and follows it off the
    path; with it, the robot turns to the path and drives the first 5 m on it.
    """
    from exanav.pipeline.experiments.follow import run_follow

    opts = dict(seed=0, device="cpu", starts=["edge_left_45deg"], start_s_m=1.5,
                end_s_m=6.5, latency_s=0.04)
    (run,) = run_follow(**opts)["runs"]
    assert run["completed"] is True, run
    assert run["time_off_path_s"] == 0.0
    assert run["lateral_max_m"] <= 0.5
    (blind,) = run_follow(**opts, acquire=False)["runs"]
    assert blind["completed"] is False, blind
