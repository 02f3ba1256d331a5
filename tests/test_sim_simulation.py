"""The simulated ExaBot: determinism, features, path mask, odometry error and drift."""

from __future__ import annotations

import itertools
import math

import cv2
import numpy as np
import pytest

from exanav.pipeline.runner import RouteOdometryNavigator, run
from exanav.robot.config import RobotConfig
from exanav.robot.odometry import velocity_to_pulse_rates
from exanav.robot.sim import Appearance, CameraConfig, Simulation
from exanav.robot.sim.odometry_error import OdometryErrorModel, OdometryErrorProcess
from exanav.robot.types import Command, Pose2D

SMALL = CameraConfig(width=96, height=72)


def _drive(sim: Simulation, n: int = 12) -> tuple[list[np.ndarray], list[Pose2D]]:
    frames, poses = [], []
    for k in range(n):
        frames.append(sim.camera())
        sim.step(Command(0.3, 0.4 if k % 4 < 2 else -0.2), 1 / 15)
        poses.append(sim.true_pose)
    return frames, poses


def test_same_seed_same_frames_and_trajectory(device: str) -> None:
    app = Appearance(pedestrians=3)
    cam = CameraConfig(width=96, height=72, noise_sigma=2.0)
    a = _drive(Simulation("square", seed=4, device=device, appearance=app, camera=cam))
    b = _drive(Simulation("square", seed=4, device=device, appearance=app, camera=cam))
    for fa, fb in zip(a[0], b[0], strict=True):
        np.testing.assert_array_equal(fa, fb)
    assert a[1] == b[1]
    c = _drive(Simulation("square", seed=5, device=device, appearance=app, camera=cam))
    assert any((fa != fc).any() for fa, fc in zip(a[0], c[0], strict=True))
    assert a[1][-1] != c[1][-1]


def test_commands_move_the_true_pose_and_odometry_follows() -> None:
    sim = Simulation("square", seed=0, device="cpu", camera=SMALL,
                     odometry_error=OdometryErrorModel.perfect())
    for _ in range(30):
        sim.step(Command(0.3, 0.0), 0.1)
    assert sim.true_pose.x == pytest.approx(0.3 * 3.0, abs=0.15)  # after the spin-up
    assert abs(sim.true_pose.y) < 0.01
    # perfect model: odometry equals the truth up to one encoder pulse
    assert sim.odometry_pose.x == pytest.approx(sim.true_pose.x, abs=1e-3)
    # wheel pulse rates are an alternative input
    left, right = velocity_to_pulse_rates(0.0, 1.0, sim.config)
    sim.step((left, right), 1.0)
    assert sim.true_pose.theta == pytest.approx(sim.odometry_pose.theta, abs=0.01)
    assert sim.true_pose.theta > 0.5
    with pytest.raises(ValueError, match="dt=-1"):
        sim.step(Command(0, 0), -1)
    with pytest.raises(ValueError, match="command="):
        sim.step("fast", 0.1)  # type: ignore[arg-type]


def test_path_mask_matches_ground_truth_map(device: str) -> None:
    sim = Simulation("campus", seed=0, device=device, camera=CameraConfig(width=160, height=120))
    pose = Pose2D(20.0, 21.0, math.atan2(-2, 10))  # on the main path, looking along it
    mask = sim.path_mask(pose)
    assert mask.dtype == np.uint8 and set(np.unique(mask)) <= {0, 1}
    assert 0.1 < mask.mean() < 0.7
    # cast the ray of a few pixels by hand (ground plane) and compare with the world map
    cfg = sim.camera_config
    rot, origin = cfg.pose_matrices(pose)
    rays = cfg.model().ray_table()
    rng = np.random.default_rng(0)
    checked = agree = 0
    for _ in range(300):
        r, c = int(rng.integers(60, 120)), int(rng.integers(0, 160))
        d = rot @ rays[r, c]
        if d[2] >= -1e-3:
            continue
        t = -origin[2] / d[2]
        x, y = origin[0] + t * d[0], origin[1] + t * d[1]
        if t > 15:  # trees may occlude far ground
            continue
        checked += 1
        agree += int(sim.world.on_path(x, y)) == int(mask[r, c])
    assert checked > 100
    assert agree / checked > 0.97


def test_pedestrians_occlude_the_path() -> None:
    calm = Simulation("corridor", seed=0, device="cpu", camera=SMALL)
    busy = Simulation("corridor", seed=0, device="cpu", camera=SMALL,
                      appearance=Appearance(pedestrians=12))
    differs = 0
    for _ in range(5):
        differs += int((calm.path_mask() != busy.path_mask()).any())
        calm.step(Command.stop(), 2.0)
        busy.step(Command.stop(), 2.0)
    assert differs >= 1


def _route_poses(waypoints: np.ndarray, step_m: float) -> list[Pose2D]:
    poses = []
    for a, b in itertools.pairwise(waypoints):
        length = float(np.linalg.norm(b - a))
        heading = math.atan2(b[1] - a[1], b[0] - a[0])
        for s in np.arange(0.0, length, step_m):
            p = a + (b - a) * s / length
            poses.append(Pose2D(float(p[0]), float(p[1]), heading))
    return poses


@pytest.mark.parametrize(
    ("world", "route"), [("campus", "short"), ("campus", "long"), ("corridor", "main")]
)
def test_star_finds_300_keypoints_on_typical_frames(world: str, route: str) -> None:
    # frames every 6 m along the taught route, as the robot sees them while teaching
    sim = Simulation(world, seed=0, device="cpu", camera=CameraConfig().with_size("640x480"))
    star = cv2.xfeatures2d.StarDetector_create()
    counts = []
    for pose in _route_poses(sim.route(route).waypoints, 6.0):
        rgb, _ = sim.render(pose)
        counts.append(len(star.detect(cv2.cvtColor(rgb, cv2.COLOR_RGB2GRAY))))
    assert np.median(counts) >= 300, counts


def test_odometry_error_statistics_match_the_model() -> None:
    model = OdometryErrorModel(scale_bias=0.01, scale_sigma=0.02, differential_sigma=0.004,
                               slip_sigma=0.01, turn_slip_mean=0.06, turn_slip_sigma=0.02,
                               turn_noise=0.02)
    track = 0.19
    n_runs, step = 400, 0.01
    d, theta = 4.0, math.pi
    ratios, rot = [], []
    for seed in range(n_runs):
        proc = OdometryErrorProcess(model, np.random.default_rng(seed))
        gl = gr = 0.0
        for _ in range(int(d / step)):  # straight: both tracks roll `step`
            a, b = proc.ground_motion(step, step, track)
            gl, gr = gl + a, gr + b
        ratios.append(0.5 * (gl + gr) / d)
        turn = 0.0
        half = theta * track / 2 / 100
        for _ in range(100):  # on the spot: tracks roll in opposite directions
            a, b = proc.ground_motion(-half, half, track)
            turn += (b - a) / track
        rot.append(turn / theta)
    ratios, rot = np.array(ratios), np.array(rot)
    # straight: mean 1 + bias; var = scale^2 + diff^2 / 2 + slip^2 / (2 d)
    sd = math.sqrt(0.02**2 + 0.004**2 / 2 + 0.01**2 / (2 * d))
    assert ratios.mean() == pytest.approx(1.01, abs=3 * sd / math.sqrt(n_runs))
    assert ratios.std() == pytest.approx(sd, rel=0.15)
    # turning: scale (1 + common) (1 - s) plus turn noise
    sd_t = math.sqrt(0.02**2 + 0.004**2 / 2 + 0.02**2 + 0.02**2 / theta)
    assert rot.mean() == pytest.approx(1.01 * 0.94, abs=3 * sd_t / math.sqrt(n_runs))
    assert rot.std() == pytest.approx(sd_t, rel=0.15)


def test_perfect_model_is_exact() -> None:
    proc = OdometryErrorProcess(OdometryErrorModel.perfect(), np.random.default_rng(0))
    assert proc.ground_motion(0.1, -0.05, 0.19) == pytest.approx((0.1, -0.05))
    with pytest.raises(ValueError, match="slip_sigma=-1"):
        OdometryErrorModel(slip_sigma=-1)


def _corridor_drift(seed: int) -> float:
    sim = Simulation("corridor", seed=seed, device="cpu", camera=SMALL)
    route = sim.route("main")
    log = run(RouteOdometryNavigator(route.segments(sim.world.start.theta)), sim,
              grab_frames=False, max_time_s=300)
    assert log.finished
    end = route.waypoints[-1]
    odo = sim.odometry_pose
    assert math.hypot(odo.x - end[0], odo.y - end[1]) < 0.05  # it believes it arrived
    return math.hypot(sim.true_pose.x - end[0], sim.true_pose.y - end[1])


def test_corridor_route_on_odometry_alone_drifts_over_a_metre() -> None:
    drifts = [_corridor_drift(seed) for seed in range(5)]
    assert drifts[0] >= 1.0
    assert np.median(drifts) >= 1.0
    assert max(drifts) < 0.15 * 32  # "a few percent", not a random walk


def test_robot_config_sets_camera_height() -> None:
    sim = Simulation("square", RobotConfig(camera_height_m=0.7), seed=0, device="cpu",
                     camera=None)
    assert sim.camera_config.height_m == 0.7
    with pytest.raises(ValueError, match="route 'nope'"):
        sim.route("nope")


def test_firmware_emulator_drives_the_simulated_robot() -> None:
    from exanav.robot.firmware import FirmwareEmulator
    from exanav.robot.protocol import SetWheelSpeeds, encode

    sim = Simulation("square", seed=0, device="cpu", camera=SMALL,
                     odometry_error=OdometryErrorModel.perfect())
    with pytest.raises(ValueError, match=r"drive=sim\.drive"):
        sim.attach_firmware(FirmwareEmulator(sim.config))
    fw = FirmwareEmulator(sim.config, drive=sim.drive)
    sim.attach_firmware(fw)
    left, right = velocity_to_pulse_rates(0.25, 0.0, sim.config)
    for _ in range(20):  # keep the 250 ms watchdog fed
        assert fw.receive(encode(SetWheelSpeeds(left, right)))
        sim.step(None, 0.1)
    assert sim.true_pose.x == pytest.approx(0.25 * 2.0, abs=0.1)
    assert fw.time_s == pytest.approx(2.0)
    sim.step(None, 1.0)  # no more commands: the watchdog stops the robot
    x = sim.true_pose.x
    sim.step(None, 1.0)
    assert sim.true_pose.x == pytest.approx(x, abs=1e-3)
    with pytest.raises(ValueError, match="firmware attached"):
        sim.step(Command(0.1, 0.0), 0.1)


def test_motion_blur_is_off_by_default_and_smears_when_on() -> None:
    assert CameraConfig().motion_blur_samples == 1
    cam = CameraConfig(width=96, height=72, motion_blur_samples=5, exposure_s=0.1)
    sharp = Simulation("square", seed=0, device="cpu", camera=SMALL)
    blur = Simulation("square", seed=0, device="cpu", camera=cam)
    for sim in (sharp, blur):
        for _ in range(10):
            sim.step(Command(0.0, 1.5), 1 / 15)  # spinning: strong horizontal blur
    a, b = sharp.camera().astype(float), blur.camera().astype(float)
    grad_a = np.abs(np.diff(a, axis=1)).mean()
    grad_b = np.abs(np.diff(b, axis=1)).mean()
    assert grad_b < 0.8 * grad_a
    # standing still, blur changes nothing
    still = Simulation("square", seed=0, device="cpu", camera=cam)
    ref = Simulation("square", seed=0, device="cpu", camera=SMALL)
    np.testing.assert_array_equal(still.camera(), ref.camera())
    with pytest.raises(ValueError, match="motion_blur_samples=0"):
        CameraConfig(motion_blur_samples=0)
