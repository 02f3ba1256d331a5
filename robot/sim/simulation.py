"""The simulated ExaBot in a simulated world: true motion, drifting odometry, a camera.

Commands go in as a :class:`exanav.robot.types.Command` (v, w) or as wheel pulse rates; the
robot layer's :class:`exanav.robot.drive.DriveTrain` (motor model + per-wheel PID at 8.1 ms)
turns them into true sprocket motion and encoder counts. The
:class:`~exanav.robot.sim.odometry_error.OdometryErrorProcess` turns sprocket motion into
ground motion (radius mismatch, slip, skid in turns), which moves the true pose; the
encoder counts feed :class:`exanav.robot.odometry.Odometry`, the robot's own estimate.

Seam for the firmware emulator (:class:`exanav.robot.firmware.FirmwareEmulator`): build it on
the simulation's own drive train, ``FirmwareEmulator(sim.config, drive=sim.drive)``, and
:meth:`Simulation.attach_firmware` it. From then on the emulator steps the drive train
(watchdog, safety rules, PIDs) while the simulator integrates the true pose from the
same wheels; commands arrive as protocol bytes (``firmware.receive``) and
``sim.step(None, dt)`` only advances time.
"""

from __future__ import annotations

import logging
import math
from collections import deque
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from exanav.kernels.render import MAX_OUTSIDE_M, RECT_FIELDS, ground_bounds
from exanav.robot.config import RobotConfig
from exanav.robot.drive import DriveTrain
from exanav.robot.odometry import Odometry, integrate, velocity_to_pulse_rates
from exanav.robot.sim.camera import Camera, CameraConfig
from exanav.robot.sim.odometry_error import OdometryErrorModel, OdometryErrorProcess
from exanav.robot.sim.world import Appearance, Route, World, WorldSpec, build_world
from exanav.robot.types import Command, Pose2D

__all__ = ["Pedestrians", "Simulation"]

_log = logging.getLogger(__name__)


@dataclass
class _Walker:
    way: np.ndarray  # (N, 2) polyline
    cum: np.ndarray  # cumulative length at each vertex
    phase_m: float
    speed: float
    offset_m: float
    texture: tuple[int, int, int, int]


class Pedestrians:
    """People walking back and forth along a world's walkways (moving occluders).

    Parameters
    ----------
    world : World
    count : int
        Number of people.
    rng : numpy.random.Generator
        Seeds where each starts, how fast it walks (0.9-1.5 m/s) and its lateral offset.
    """

    WIDTH_M = 0.55
    HEIGHT_M = 1.72

    def __init__(self, world: World, count: int, rng: np.random.Generator) -> None:
        ways = list(world.spec.walkways)
        if not ways:  # walk the taught routes and the paths when no walkways are given
            ways = [r.waypoints for r in world.routes.values()]
            ways += [s.points for s in world.spec.surfaces if s.kind == "path"]
        people = sorted(n for n in world.atlas.regions if n.startswith("person"))
        self.walkers: list[_Walker] = []
        for _ in range(count):
            way = ways[int(rng.integers(len(ways)))]
            seg = np.linalg.norm(np.diff(way, axis=0), axis=1)
            cum = np.concatenate([[0.0], np.cumsum(seg)])
            self.walkers.append(_Walker(
                way=way, cum=cum, phase_m=float(rng.uniform(0, 2 * cum[-1])),
                speed=float(rng.uniform(0.9, 1.5)), offset_m=float(rng.uniform(-0.6, 0.6)),
                texture=world.atlas.region(people[int(rng.integers(len(people)))]),
            ))

    def positions(self, time_s: float) -> np.ndarray:
        """(N, 2) positions [m] at ``time_s`` (ping-pong along each walkway)."""
        out = np.zeros((len(self.walkers), 2))
        for k, w in enumerate(self.walkers):
            total = w.cum[-1]
            s = (w.phase_m + w.speed * time_s) % (2 * total)
            s = s if s <= total else 2 * total - s
            i = int(np.clip(np.searchsorted(w.cum, s) - 1, 0, len(w.way) - 2))
            d = w.way[i + 1] - w.way[i]
            ll = max(float(np.linalg.norm(d)), 1e-9)
            p = w.way[i] + d * (s - w.cum[i]) / ll
            out[k] = p + w.offset_m * np.array([-d[1], d[0]]) / ll
        return out

    def rects(self, time_s: float, eye_xy: np.ndarray) -> np.ndarray:
        """Billboards facing ``eye_xy``: (N, 16) rectangle records."""
        pos = self.positions(time_s)
        out = np.zeros((len(pos), RECT_FIELDS), np.float32)
        for k, (p, w) in enumerate(zip(pos, self.walkers, strict=True)):
            view = p - eye_xy
            n = max(float(np.linalg.norm(view)), 1e-6)
            u = np.array([view[1], -view[0]]) / n  # perpendicular to the line of sight
            out[k, 0:2] = p - u * self.WIDTH_M / 2
            out[k, 3:5] = u
            out[k, 5], out[k, 6] = self.WIDTH_M, self.HEIGHT_M
            out[k, 7:11] = w.texture
            out[k, 11:13] = 1.0
            out[k, 13:16] = 0.95
        return out


class Simulation:
    """A simulated ExaBot driving in a world, with a rendered camera.

    Parameters
    ----------
    world : str, Path, WorldSpec or World
        A bundled world name (``"campus"``, ``"corridor"``, ``"square"``), a JSON path, a
        parsed spec or an already baked world.
    robot_config : RobotConfig, optional
        Robot parameters (default ``RobotConfig()``); its ``camera_height_m`` is the
        default camera height.
    seed : int
        Seeds the odometry error draw and noise, pedestrians and sensor noise. The world's
        look (textures, layout) is fixed by the world file, not by this seed.
    device : str, optional
        Warp device of the renderer.
    appearance : Appearance, optional
        Illumination, season, shadows, pedestrians.
    camera : CameraConfig, optional
        Camera optics and mounting (default: 320x240, 66 deg, tilted 8 deg down).
    odometry_error : OdometryErrorModel, optional
        Default: :class:`OdometryErrorModel` () (a few percent, mostly in turns).
    start : Pose2D, optional
        Initial true (and odometry) pose; default the world's start pose.

    Attributes
    ----------
    time_s : float
        Simulated time since the start [s].
    drive : exanav.robot.drive.DriveTrain
        The motor/PID/encoder model (true sprocket motion).
    odometry : exanav.robot.odometry.Odometry
        The robot's odometric estimate from the encoder counts.
    """

    def __init__(
        self,
        world: str | Path | WorldSpec | World,
        robot_config: RobotConfig | None = None,
        seed: int = 0,
        *,
        device: str | None = None,
        appearance: Appearance | None = None,
        camera: CameraConfig | None = None,
        odometry_error: OdometryErrorModel | None = None,
        start: Pose2D | None = None,
    ) -> None:
        self.config = robot_config or RobotConfig()
        if isinstance(world, World):
            self.world = world if appearance is None else build_world(world.spec, appearance)
        else:
            self.world = build_world(world, appearance)
        self.appearance = self.world.appearance
        self.seed = int(seed)
        ss = np.random.SeedSequence([self.seed, 0x51A])
        odo_seq, ped_seq, noise_seq = ss.spawn(3)
        self._noise_base = int(noise_seq.generate_state(1)[0]) & 0x7FFFFFFF
        cam_cfg = camera or CameraConfig(height_m=self.config.camera_height_m)
        self.camera_config = cam_cfg
        self._camera = Camera(self.world.scene, cam_cfg, device=device)
        self.device = self._camera.device
        self._error = OdometryErrorProcess(odometry_error or OdometryErrorModel(),
                                           np.random.default_rng(odo_seq))
        self._pedestrians = Pedestrians(self.world, self.appearance.pedestrians,
                                        np.random.default_rng(ped_seq))
        self.drive = DriveTrain(self.config)
        start = start or self.world.start
        self.check_pose(start, "start")
        self._true = start
        self.odometry = Odometry(self.config, pose=start, counts=self.drive.encoder_counts)
        self._last_travel = self.drive.wheel_travel_m
        self.time_s = 0.0
        self.frame_index = 0
        self.firmware = None
        self._slip = (0.0, 0.0)
        # (time, true pose) after each PID period, for motion blur
        self._history: deque[tuple[float, Pose2D]] = deque([(0.0, start)], maxlen=128)
        self._illumination = self._camera.illumination(gain=self.appearance.channel_gain,
                                                       gamma=self.appearance.gamma)

    @classmethod
    def at_offset(
        cls,
        world: str | Path | WorldSpec | World,
        right_m: float = 0.0,
        *,
        appearance: Appearance | None = None,
        start: Pose2D | None = None,
        **options,
    ) -> Simulation:
        """Return a simulation that starts ``right_m`` to the right of the start pose.

        Parameters
        ----------
        world : str, Path, WorldSpec or World
            As for :class:`Simulation`.
        right_m : float
            Sideways offset from ``start`` [m] (> 0: right; < 0: left), same heading.
        appearance : Appearance, optional
            As for :class:`Simulation`.
        start : Pose2D, optional
            The pose to offset (default: the world's start pose).
        **options
            The other arguments of :class:`Simulation` (``robot_config``, ``seed``,
            ``device``, ``camera``, ``odometry_error``).

        Returns
        -------
        Simulation
        """
        from exanav.robot.sim.offset import pose_right_of

        if isinstance(world, World):
            baked = world if appearance is None else build_world(world.spec, appearance)
        else:
            baked = build_world(world, appearance)
        if not math.isfinite(right_m):
            raise ValueError(f"right_m={right_m!r} must be a finite sideways offset [m]")
        moved = pose_right_of(start or baked.start, right_m)
        try:
            _check_pose_in(baked, moved, "start")
        except ValueError as exc:
            raise ValueError(f"right_m={right_m:g} [m] moves the start too far: {exc}") from None
        return cls(baked, start=moved, **options)

    def check_pose(self, pose: Pose2D, what: str = "pose") -> None:
        """Raise ValueError unless the camera can render ``pose`` in this world.

        A pose needs finite coordinates within the world's ground map or
        :data:`exanav.kernels.render.MAX_OUTSIDE_M` around it; ``what`` names it in the message.
        """
        _check_pose_in(self.world, pose, what)

    # ------------------------------------------------------------------ state
    @property
    def true_pose(self) -> Pose2D:
        """Where the robot really is."""
        return self._true

    @property
    def odometry_pose(self) -> Pose2D:
        """Where the robot's odometry believes it is."""
        return self.odometry.pose

    @property
    def encoder_counts(self) -> tuple[int, int]:
        """The (left, right) encoder counters [pulses]."""
        return self.drive.encoder_counts

    @property
    def odometry_error_draw(self):
        """Systematic odometry errors of this run (:class:`OdometryErrorDraw`)."""
        return self._error.draw

    # ---------------------------------------------------------------- control
    def set_pulse_rates(self, left: float, right: float) -> None:
        """Set the wheel speed setpoints [pulses per PID period] (firmware seam)."""
        self.drive.set_pulse_rates(left, right)

    def attach_firmware(self, firmware) -> None:
        """Let a firmware emulator own the drive train (serial protocol end to end).

        Parameters
        ----------
        firmware : exanav.robot.firmware.FirmwareEmulator
            Built with ``drive=sim.drive``; its clock is advanced by :meth:`step`.

        Raises
        ------
        ValueError
            If the emulator runs another drive train.
        """
        if getattr(firmware, "drive", None) is not self.drive:
            raise ValueError(
                "firmware.drive is not this simulation's drive train; build it with "
                "FirmwareEmulator(sim.config, drive=sim.drive)"
            )
        self.firmware = firmware

    def step(self, command: Command | tuple[float, float] | None, dt: float) -> Pose2D:
        """Apply a command for ``dt`` seconds and return the new true pose.

        Parameters
        ----------
        command : Command, (left, right) or None
            Body velocity (v [m/s], w [rad/s]) or wheel pulse rates [pulses per PID
            period]; both are clamped by the drive train to its maximum wheel speed.
            None keeps the current setpoints (the only choice with firmware attached,
            whose setpoints come over the protocol).
        dt : float
            Duration [s], >= 0. Motion is integrated one PID period at a time.
        """
        if not (math.isfinite(dt) and dt >= 0):
            raise ValueError(f"dt={dt!r} must be a finite number of seconds >= 0")
        if command is None:
            self.advance(dt)
            return self._true
        if self.firmware is not None:
            raise ValueError(
                f"command={command!r}: with firmware attached, send SetWheelSpeeds frames "
                "to sim.firmware and call step(None, dt)"
            )
        if isinstance(command, Command):
            left, right = velocity_to_pulse_rates(command.v, command.w, self.config)
        else:
            try:
                left, right = (float(c) for c in command)
            except (TypeError, ValueError):
                raise ValueError(
                    f"command={command!r} must be a Command(v, w) or (left, right) pulse rates"
                ) from None
        self.drive.set_pulse_rates(left, right)
        self.advance(dt)
        return self._true

    def carry(self, pose: Pose2D) -> None:
        """Lift the robot and put it down at ``pose``, as a person carrying it would.

        The wheels do not turn, so the encoders and the odometric pose stay as they were
        (what a real robot's odometry does when it is carried); only the true pose moves.
        The robot is put down stopped.
        """
        if not all(math.isfinite(v) for v in (pose.x, pose.y, pose.theta)):
            raise ValueError(f"pose={pose!r} must have finite x, y and theta")
        self.drive.set_pulse_rates(0.0, 0.0)
        self._true = Pose2D(float(pose.x), float(pose.y), float(pose.theta))
        self._history.clear()
        self._history.append((self.time_s, self._true))

    @property
    def slip(self) -> tuple[float, float]:
        """The (left, right) fraction of each track's travel lost to slip now (see set_slip)."""
        return self._slip

    def set_slip(self, left: float = 0.0, right: float = 0.0) -> None:
        """Make the tracks slip: a fraction of each sprocket's travel does not move the ground.

        0 is grip (the odometry error model alone), 1 a track spinning in place (mud,
        ice, the robot held). The encoders still count every pulse, so the odometry
        believes the full travel: a slip burst is ``set_slip(...)`` then ``set_slip()``.
        """
        for name, value in (("left", left), ("right", right)):
            if not (math.isfinite(value) and 0.0 <= value <= 1.0):
                raise ValueError(f"{name}={value!r} must be a slip fraction in [0, 1]")
        self._slip = (float(left), float(right))

    def advance(self, dt: float) -> None:
        """Run the drive train for ``dt`` seconds at the current setpoints."""
        period = self.config.pid_period_s
        remaining = dt
        stepper = self.drive.step if self.firmware is None else self.firmware.advance
        elapsed = 0.0
        while remaining > 1e-12:
            chunk = min(period, remaining)
            if stepper(chunk):
                self._integrate_true()
            remaining -= chunk
            elapsed += chunk
            self._history.append((self.time_s + elapsed, self._true))
        self.odometry.update(*self.drive.encoder_counts)
        self.time_s += dt

    def _integrate_true(self) -> None:
        travel = self.drive.wheel_travel_m
        dl = travel[0] - self._last_travel[0]
        dr = travel[1] - self._last_travel[1]
        self._last_travel = travel
        if dl == 0.0 and dr == 0.0:
            return
        dl *= 1.0 - self._slip[0]
        dr *= 1.0 - self._slip[1]
        gl, gr = self._error.ground_motion(dl, dr, self.config.track_m)
        self._true = integrate(self._true, gl, gr, self.config.track_m)

    # ----------------------------------------------------------------- camera
    def _rects(self, pose: Pose2D) -> np.ndarray:
        if not self._pedestrians.walkers:
            return self.world.rects
        _rot, origin = self.camera_config.pose_matrices(pose)
        ped = self._pedestrians.rects(self.time_s, origin[:2])
        return np.concatenate([self.world.rects, ped])

    def render(self, pose: Pose2D | None = None) -> tuple[np.ndarray, np.ndarray]:
        """Render (rgb, traversable mask) from ``pose`` (default: the true pose)."""
        pose = pose or self._true
        seed = (self._noise_base + 7919 * self.frame_index) & 0x7FFFFFFF
        rgb, mask = self._camera.render(pose, self._rects(pose), self._illumination, seed=seed)
        return rgb, mask

    def camera(self) -> np.ndarray:
        """Render the camera frame at the true pose: (H, W, 3) uint8 RGB.

        With ``CameraConfig.motion_blur_samples = n > 1`` the frame is the mean of n
        renders at poses interpolated along the true trajectory of the last
        ``exposure_s`` seconds (sensor noise is added once, after averaging).
        """
        cfg = self.camera_config
        if cfg.motion_blur_samples == 1:
            rgb, _ = self.render()
        else:
            rgb = self._blurred(cfg.motion_blur_samples, cfg.exposure_s)
        self.frame_index += 1
        return rgb

    def pose_at(self, time_s: float) -> Pose2D:
        """Return the true pose at a recent time (interpolated over the last ~1 s)."""
        hist = self._history
        if time_s <= hist[0][0]:
            return hist[0][1]
        for (t0, p0), (t1, p1) in zip(list(hist)[:-1], list(hist)[1:], strict=True):
            if t0 <= time_s <= t1:
                f = 0.0 if t1 <= t0 else (time_s - t0) / (t1 - t0)
                dth = math.atan2(math.sin(p1.theta - p0.theta), math.cos(p1.theta - p0.theta))
                return Pose2D(p0.x + f * (p1.x - p0.x), p0.y + f * (p1.y - p0.y),
                              p0.theta + f * dth)
        return hist[-1][1]

    def _blurred(self, n: int, exposure_s: float) -> np.ndarray:
        clean = replace(self._illumination, noise_sigma=0.0)
        acc = None
        for k in range(n):
            pose = self.pose_at(self.time_s - exposure_s * k / (n - 1))
            rgb, _ = self._camera.render(pose, self._rects(pose), clean)
            acc = rgb.astype(np.float32) if acc is None else acc + rgb
        out = acc / n
        sigma = self._illumination.noise_sigma
        if sigma > 0:
            rng = np.random.default_rng([self._noise_base, self.frame_index])
            out = out + rng.normal(0.0, sigma, out.shape)
        return np.clip(np.round(out), 0, 255).astype(np.uint8)

    def path_mask(self, pose: Pose2D | None = None) -> np.ndarray:
        """Ground-truth traversable mask (H, W) uint8 in {0, 1} as the camera sees it.

        1 where the visible surface is path or plaza ground (traversable weight >= 0.5),
        0 for off-path ground, objects, pedestrians and sky; same geometry as
        :meth:`camera`.
        """
        _, mask = self.render(pose)
        return mask

    def project(self, points_world: np.ndarray, pose: Pose2D | None = None) -> np.ndarray:
        """Pixel (row, col) of world points in the camera at ``pose`` (default true pose)."""
        return self._camera.project(pose or self._true, points_world)

    # ---------------------------------------------------------------- metrics
    def route(self, name: str) -> Route:
        """Return a taught route of the world by name."""
        try:
            return self.world.routes[name]
        except KeyError:
            raise ValueError(
                f"route {name!r} is not in world {self.world.name!r}; "
                f"choose one of {', '.join(self.world.routes)}"
            ) from None

    def lateral_error(self, route: str | Route, pose: Pose2D | None = None) -> float:
        """Signed distance of the true pose (or ``pose``) from a route's centre line [m]."""
        r = self.route(route) if isinstance(route, str) else route
        p = pose or self._true
        return r.lateral_error(p.x, p.y)

    def on_path(self, pose: Pose2D | None = None) -> bool:
        """Return True if the true pose (or ``pose``) stands on a path or plaza."""
        p = pose or self._true
        return self.world.on_path(p.x, p.y)


def _check_pose_in(world: World, pose: Pose2D, what: str = "pose") -> None:
    """Raise ValueError unless ``pose`` is finite and within ``world`` (see check_pose)."""
    if not all(math.isfinite(v) for v in (pose.x, pose.y, pose.theta)):
        raise ValueError(
            f"{what}=({pose.x}, {pose.y}, {pose.theta}) must be finite x, y [m] and theta [rad]"
        )
    x_min, y_min, x_max, y_max = ground_bounds(world.scene.ground)
    if not (x_min <= pose.x <= x_max and y_min <= pose.y <= y_max):
        raise ValueError(
            f"{what}=({pose.x:g}, {pose.y:g}) [m] is outside world {world.name!r}: keep x in "
            f"[{x_min:g}, {x_max:g}] and y in [{y_min:g}, {y_max:g}] (its ground map and "
            f"{MAX_OUTSIDE_M:g} m around it)"
        )
