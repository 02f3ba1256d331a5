"""Tests of the path-following navigator (PathNavigator, make_path_navigator).

The look-ahead band is checked against the ground geometry, the law against
``control_law`` on the band's middle points with the scaled gains, and the acquire
modes against a fake follower whose path region depends on the heading of a fake
turntable: a path that appears only after turning, one that never appears (the scan
fails and the navigator stops for good), a path lost for ``lost_frames`` frames, and
frames without odometry.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from exanav.pipeline.navigator import Navigator
from exanav.pipeline.path_following.acquisition import GroundCamera
from exanav.pipeline.path_following.control import control_law
from exanav.pipeline.path_following.follower import PathResult
from exanav.pipeline.path_following.navigator import PathNavigator, make_path_navigator
from exanav.robot.config import RobotConfig
from exanav.robot.types import Command, Pose2D

W, H = 320, 240
FRAME = np.zeros((H, W, 3), np.uint8)


def _band_mask(width: int, height: int, centre_m: float = 0.0, width_m: float = 2.0):
    """The mask of a straight 2 m path seen along it (``centre_m`` left of the axis)."""
    _, lateral = GroundCamera().rows(width, height)
    with np.errstate(invalid="ignore"):
        return (np.abs(lateral - centre_m) <= width_m / 2).astype(np.uint8)


def _midpoints(mask: np.ndarray) -> np.ndarray:
    rows = np.flatnonzero(mask.any(axis=1))
    first = mask[rows].argmax(axis=1)
    last = mask.shape[1] - 1 - mask[rows, ::-1].argmax(axis=1)
    return np.column_stack([rows, 0.5 * (first + last)]).astype(np.float64)


class FakeFollower:
    """A follower whose path region is a path band when facing near ``path_deg``.

    ``heading`` is shared with the turntable (the true heading [rad]); ``path_deg=None``
    never shows a path (the lawn fills the lower image); ``blind`` frames return no path.
    """

    def __init__(self, path_deg: float | None, heading: list[float]) -> None:
        self.path_deg = path_deg
        self.heading = heading
        self.blind = 0
        self.resets = 0
        self.steps = 0

    def reset(self) -> None:
        self.resets += 1

    def step(self, frame, odometry=None):
        self.steps += 1
        h, w = frame.shape[:2]
        if self.blind > 0:
            self.blind -= 1
            return PathResult(command=Command.stop(), status="no_path",
                              mask=np.zeros((h, w), np.uint8))
        off = (math.inf if self.path_deg is None
               else math.degrees(self.heading[0]) - self.path_deg)
        if abs(off) < 25:
            mask = _band_mask(w, h)
        else:
            mask = np.zeros((h, w), np.uint8)
            mask[h // 2:] = 1  # the lawn
        return PathResult(command=Command(0.9, 0.9), status="ok", mask=mask,
                          midpoints=_midpoints(mask), frame=frame)


def _drive(nav, heading, frames: int, dt: float = 0.25, theta0: float = 0.0):
    """Turn the turntable by each command's w; odometry heading = true heading + theta0."""
    outs = []
    for _ in range(frames):
        theta = heading[0] + theta0
        out = nav.step(FRAME, Pose2D(1.0, 2.0, math.atan2(math.sin(theta), math.cos(theta))))
        outs.append(out)
        heading[0] += out.command.w * dt
    return outs


# ------------------------------------------------------------- look-ahead band
def test_the_look_ahead_rows_come_from_the_ground_geometry():
    nav = PathNavigator(FakeFollower(0.0, [0.0]))
    assert isinstance(nav, Navigator)
    assert nav.lookahead(320, 240) == (140, 165)  # the ExaBot camera, 1.25-1.85 m
    assert nav.lookahead(160, 120) == (70, 82)
    assert nav.lookahead(640, 480) == (280, 330)
    far = PathNavigator(FakeFollower(0.0, [0.0]), RobotConfig(lookahead_near_m=2.0,
                                                             lookahead_far_m=3.0))
    top, bottom = far.lookahead(320, 240)
    assert bottom <= 140  # farther ground is higher in the image
    edges, _ = far.ground.rows(320, 240)
    assert edges[top] <= 3.0 and edges[bottom] >= 2.0
    tilted = PathNavigator(FakeFollower(0.0, [0.0]), RobotConfig(camera_tilt_deg=12.0))
    assert tilted.lookahead(320, 240)[0] < 130  # pitched further down: that ground is higher
    with pytest.raises(ValueError, match="no whole image row"):
        PathNavigator(FakeFollower(0.0, [0.0]),
                      RobotConfig(lookahead_near_m=0.1, lookahead_far_m=0.3)).lookahead(320, 240)


def test_the_gains_are_given_at_320x240_and_scaled_with_the_frame_size():
    nav = PathNavigator(FakeFollower(0.0, [0.0]), RobotConfig(follow_alpha=2e-4,
                                                             follow_beta=8e-3))
    assert nav.gains(320, 240) == (2e-4, 8e-3)
    alpha, beta = nav.gains(160, 120)
    assert alpha == pytest.approx(4 * 2e-4) and beta == pytest.approx(2 * 8e-3)
    alpha, beta = nav.gains(640, 480)
    assert alpha == pytest.approx(2e-4 / 4) and beta == pytest.approx(8e-3 / 2)


class FixedFollower:
    def __init__(self, midpoints: np.ndarray, status: str = "ok") -> None:
        self.midpoints = midpoints
        self.status = status

    def step(self, frame, odometry=None):
        h, w = frame.shape[:2]
        return PathResult(command=Command(0.123, 0.456), status=self.status,
                          mask=np.zeros((h, w), np.uint8), midpoints=self.midpoints)


def test_the_law_steers_by_the_band_only_with_the_profiles_gains():
    rows = np.arange(100, 240, dtype=np.float64)
    x = np.where(rows < 165, 200.0, 100.0)  # band rows right, near rows left
    robot = RobotConfig()
    nav = PathNavigator(FixedFollower(np.column_stack([rows, x])), robot, acquire=False)
    out = nav.step(FRAME)
    want = control_law(np.full(25, 200.0), W, alpha=robot.follow_alpha,
                       beta=robot.follow_beta, max_v=robot.follow_max_v,
                       max_w=robot.follow_max_w, slowdown=robot.follow_slowdown)
    assert out.status == "ok" and out.command == want and out.command.w < 0  # turn right
    assert out.info["lookahead_rows"] == [140, 165] and out.info["n_midpoints"] == 25
    assert nav.last_result.command == want and nav.last_result.midpoints.shape == (25, 2)
    assert nav.last_result.max_v == robot.follow_max_v
    mirrored = PathNavigator(FixedFollower(np.column_stack([rows, W - 1.0 - x])), robot,
                             acquire=False)
    assert mirrored.step(FRAME).command.w == pytest.approx(-want.w)
    # 160x120: the band's rows (70-81) and the scaled gains
    small = PathNavigator(FixedFollower(np.column_stack([rows / 2, np.full(140, 100.0)])),
                          robot, acquire=False)
    got = small.step(np.zeros((120, 160, 3), np.uint8))
    alpha, beta = small.gains(160, 120)
    in_band = ((rows / 2 >= 70) & (rows / 2 < 82)).sum()
    assert got.command == control_law(np.full(in_band, 100.0), 160, alpha=alpha, beta=beta,
                                      max_v=robot.follow_max_v, max_w=robot.follow_max_w,
                                      slowdown=robot.follow_slowdown)


def test_a_region_short_of_the_band_steers_by_its_rows_nearest_the_band():
    rows = np.arange(200, 240, dtype=np.float64)
    x = np.where(rows < 225, 250.0, 100.0)
    robot = RobotConfig()
    out = PathNavigator(FixedFollower(np.column_stack([rows, x])), robot,
                        acquire=False).step(FRAME)
    want = control_law(np.full(25, 250.0), W, alpha=robot.follow_alpha,
                       beta=robot.follow_beta, max_v=robot.follow_max_v,
                       max_w=robot.follow_max_w,
                       slowdown=robot.follow_slowdown)  # rows 200..224: as many as the band has
    assert out.command == want


def test_no_middle_points_is_no_path_and_a_stop():
    for follower in (FixedFollower(np.zeros((0, 2)), "low_confidence"),
                     FixedFollower(np.zeros((0, 2)), "no_path")):
        out = PathNavigator(follower, acquire=False).step(FRAME)
        assert out.status == "no_path" and out.command == Command.stop()


# ------------------------------------------------------------------ acquire modes
def test_auto_follows_at_once_when_the_first_frame_shows_a_band():
    heading = [0.0]
    follower = FakeFollower(0.0, heading)
    nav = PathNavigator(follower)
    out = nav.step(FRAME, Pose2D())
    assert out.status == "ok" and out.info["phase"] == "follow"
    assert out.command.v > 0 and out.command.w == pytest.approx(0.0, abs=1e-9)
    assert follower.steps == 1  # the check is the follower's own frame


def test_auto_scans_when_the_path_appears_only_after_turning():
    heading = [0.0]
    follower = FakeFollower(-50.0, heading)
    nav = PathNavigator(follower)
    outs = _drive(nav, heading, 60, theta0=3.0)  # the odometric heading wraps past pi
    statuses = [o.status for o in outs]
    assert statuses[0] == "acquiring" and outs[0].command == Command(0.0, -0.8)
    phases = [o.info["phase"] for o in outs]
    first = {p: phases.index(p) for p in ("scan_right", "scan_left", "return", "follow")}
    assert first["scan_right"] < first["scan_left"] < first["return"] < first["follow"]
    assert all(o.command.v == 0.0 for o in outs[: first["follow"]])
    assert math.degrees(nav.scan.target_rad) == pytest.approx(-50.0, abs=12.0)
    assert all(o.status == "ok" and o.command.v > 0 for o in outs[first["follow"]:])
    assert math.degrees(heading[0]) == pytest.approx(-50.0, abs=15.0)
    assert follower.resets >= len(nav.scan.scores)  # every view scored on its own


def test_acquire_true_scans_even_facing_the_path_and_false_never_does():
    heading = [0.0]
    nav = PathNavigator(FakeFollower(0.0, heading), acquire=True)
    outs = _drive(nav, heading, 60)
    assert outs[0].status == "acquiring" and outs[-1].status == "ok"
    assert math.degrees(nav.scan.target_rad) == pytest.approx(0.0, abs=12.0)
    heading = [0.0]
    lawn = PathNavigator(FakeFollower(-50.0, heading), acquire=False)
    assert [o.status for o in _drive(lawn, heading, 5)] == ["ok"] * 5  # follows the lawn
    assert heading[0] == pytest.approx(0.0)


def test_a_scan_that_finds_no_band_fails_and_stops_from_then_on():
    heading = [0.0]
    follower = FakeFollower(None, heading)
    nav = PathNavigator(follower)
    outs = _drive(nav, heading, 60)
    statuses = [o.status for o in outs]
    k = statuses.index("failed")
    assert set(statuses[:k]) == {"acquiring"}
    assert set(statuses[k:]) == {"failed"}
    assert all(o.command == Command.stop() for o in outs[k:])
    assert "no view of the scan" in outs[-1].info["failure"] == nav.failure
    steps = follower.steps
    nav.step(FRAME, Pose2D())
    assert follower.steps == steps and nav.last_result is None  # final: nothing runs
    nav.reset()
    assert nav.phase == "start" and nav.failure == ""
    assert nav.step(FRAME, Pose2D()).status == "acquiring"  # a new run looks again


def test_after_lost_frames_without_a_path_it_looks_again():
    heading = [0.0]
    follower = FakeFollower(0.0, heading)
    nav = PathNavigator(follower, lost_frames=3)
    assert nav.step(FRAME, Pose2D()).status == "ok"
    follower.blind = 3
    lost = _drive(nav, heading, 3)
    assert [o.status for o in lost] == ["no_path"] * 3
    assert all(o.command == Command.stop() for o in lost)
    follower.path_deg = 60.0  # the path is now to the left
    out = nav.step(FRAME, Pose2D())
    assert out.status == "acquiring" and out.info["phase"] == "scan_right"
    never = PathNavigator(FakeFollower(0.0, [0.0]), acquire=False, lost_frames=1)
    never.follower.blind = 5
    assert {never.step(FRAME, Pose2D()).status for _ in range(5)} == {"no_path"}


def test_without_odometry_no_scan_is_possible_and_nothing_crashes():
    heading = [0.0]
    follower = FakeFollower(-50.0, heading)  # the first view shows the lawn
    nav = PathNavigator(follower)
    out = nav.step(FRAME, None)
    assert out.status == "no_path" and out.command == Command.stop()
    assert "odometry" in out.info["reason"] and nav.last_result is not None
    heading[0] = math.radians(-50.0)  # turned by hand: the next frame shows the path
    assert nav.step(FRAME, None).status == "ok"
    always = PathNavigator(FakeFollower(0.0, [0.0]), acquire=True)
    assert {always.step(FRAME, None).status for _ in range(3)} == {"no_path"}
    scanning = PathNavigator(FakeFollower(None, [0.0]), acquire=True)
    assert scanning.step(FRAME, Pose2D()).status == "acquiring"
    assert scanning.step(FRAME, None).status == "no_path"  # odometry lost mid-scan


def test_reset_forgets_the_run():
    heading = [0.0]
    follower = FakeFollower(-50.0, heading)
    nav = PathNavigator(follower)
    _drive(nav, heading, 4)
    assert nav.phase == "scan_right" and nav.last_result is not None
    resets = follower.resets
    nav.reset()
    assert nav.phase == "start" and nav.last_result is None and follower.resets == resets + 1
    heading[0] = math.radians(-50.0)
    assert nav.step(FRAME, Pose2D()).status == "ok"  # a first frame again: the band is seen


def test_the_scan_sees_views_at_the_heading_they_were_taken():
    nav = PathNavigator(FakeFollower(0.0, [0.0]), frame_delay=2,
                        acquisition={"scan_deg": 60, "max_range_m": 8.0})
    assert nav.frame_delay == 2 and math.degrees(nav.scan.scan_rad) == pytest.approx(60)
    assert nav.score_options == {"max_range_m": 8.0}


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [({"acquire": "sometimes"}, "acquire"), ({"acquire": 1}, "acquire"),
     ({"lost_frames": 0}, "lost_frames"), ({"frame_delay": -1}, "frame_delay"),
     ({"acquisition": {"scan_rate": 1.0}}, "scan_rate"),
     ({"acquisition": {"width_ratio": 0.5}}, "width_ratio"),
     ({"robot": {"follow_beta": 0.1}}, "RobotConfig")],
)
def test_navigator_rejects_bad_arguments(kwargs, match):
    with pytest.raises(ValueError, match=match):
        PathNavigator(FakeFollower(0.0, [0.0]), **kwargs)


def test_navigator_rejects_followers_without_step_or_mask():
    with pytest.raises(ValueError, match="no step"):
        PathNavigator(object())

    class NoMask:
        def step(self, frame, odometry=None):
            return PathResult(command=Command.stop(), mask=None)

    with pytest.raises(ValueError, match="no mask"):
        PathNavigator(NoMask()).step(FRAME, Pose2D())


def test_robot_profile_rejects_bad_gains_and_bands():
    with pytest.raises(ValueError, match="follow_alpha"):
        RobotConfig(follow_alpha=0.0)
    with pytest.raises(ValueError, match="lookahead_near_m"):
        RobotConfig(lookahead_near_m=2.0, lookahead_far_m=1.0)
    with pytest.raises(ValueError, match="camera_hfov_deg"):
        RobotConfig(camera_hfov_deg=200.0)


def test_the_simulated_camera_takes_its_mounting_from_the_robot_profile():
    from exanav.robot.sim import CameraConfig

    robot, cam = RobotConfig(), CameraConfig()
    assert (cam.height_m, cam.tilt_deg, cam.hfov_deg, cam.forward_m) == (
        robot.camera_height_m, robot.camera_tilt_deg, robot.camera_hfov_deg,
        robot.camera_forward_m)


# ------------------------------------------------------------ make_path_navigator
def test_make_path_navigator_on_a_centred_path_drives_forward(device):
    from tests.scenes import make_scene

    nav = make_path_navigator("robust", "graph", size=(160, 120), device=device)
    assert nav.acquire == "auto" and nav.lookahead(160, 120) == (70, 82)
    out = nav.step(make_scene("straight", 160, 120, seed=0).image)
    assert out.status == "ok" and out.command.v > 0.2
    assert abs(out.command.w) < 0.05
    assert nav.last_result.overlay().shape == (120, 160, 3)


def test_make_path_navigator_rejects_bad_sizes():
    with pytest.raises(ValueError, match="size="):
        make_path_navigator(size=(16, 16), device="cpu")
    with pytest.raises(ValueError, match="size="):
        make_path_navigator(size=(320.5, 240), device="cpu")
    with pytest.raises(ValueError, match="size="):
        make_path_navigator(size="320x240", device="cpu")
