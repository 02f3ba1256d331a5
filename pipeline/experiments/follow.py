"""Closed-loop path following in the simulator (thesis 4.9.2, figure 4.6).

The path-following navigator of chapter 4
(:class:`~exanav.pipeline.path_following.navigator.PathNavigator`, the product that
``exanav follow`` runs) alone drives the simulated ExaBot along a path of the ``campus``
world from a set of starts: on the centre line, 0.5 m left and right of it, at the
path's edge pointing 30 and 45 degrees away from it, and on the centre line under a
changed appearance (a low autumn sun with hard shadows). Every run begins with the
path-acquisition scan (``acquire=True``: turn on the spot, score each view for a path
band ahead, turn back to the best view), then the navigator follows; the scan's time
counts in the run. This module only sets up the worlds and starts, seeds the runs and
measures them. Frames are 320x240 at 4 Hz of simulated time; each command reaches the
wheels after the navigator's step time measured on the chosen device (the latency),
applied in simulated time by :func:`exanav.pipeline.runner.run` (``latency_s``): the previous
command keeps driving the robot while the frame is being processed.

``exanav experiment follow [--seed N] [--device D] [--json]`` prints::

    {"experiment": "follow", "runs": [{"start": NAME, "completed": bool, "distance_m": d,
      "lateral_rms_m": r, "lateral_max_m": m, "time_off_path_s": t}, ...], ...}

and ``exanav experiment follow-beta`` repeats every start for a series of speed gains
``beta`` of the control law and reports the largest at which every run still completes.

Measures (all from the simulator's ground truth, sampled every 50 ms of simulated time):

* ``distance_m``: progress along the path's true centre line from the start [m];
* ``completed``: the robot's centre reached the end of the course on the path;
* ``lateral_rms_m``, ``lateral_max_m``: distance of the robot's centre from the centre
  line [m], after the first ``settle_m`` (3 m) of travel, which the starts off the centre
  line need to get back;
* ``time_off_path_s``: simulated time with the robot's centre off the path (the world's
  traversable map, edges included as rendered), after the first ``settle_m``.

The control gains and the look-ahead band come from the robot profile
(:class:`exanav.robot.config.RobotConfig`); the navigator scales the gains with the frame size
(the law sums pixel offsets over rows), so a 160x120 run drives like a 320x240 one.
"""

from __future__ import annotations

import itertools
import logging
import math
import time
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from exanav.maps.atomic import atomic_write_text
from exanav.pipeline.experiments import Experiment
from exanav.pipeline.experiments.params import Parameter, parameters_of, parser_for
from exanav.pipeline.path_following.acquisition import OPTIONS as ACQUISITION_OPTIONS
from exanav.pipeline.path_following.config import METHODS, PathFollowerConfig, method_config
from exanav.pipeline.path_following.follower import PathFollower
from exanav.pipeline.path_following.navigator import REFERENCE_SIZE, PathNavigator
from exanav.robot.config import RobotConfig
from exanav.robot.types import Command, Pose2D

__all__ = [
    "EXPERIMENTS",
    "CentreLine",
    "FollowSettings",
    "RunOutcome",
    "SampledPlant",
    "Start",
    "course_frames",
    "format_beta_table",
    "format_table",
    "measure_latency",
    "path_line",
    "run_beta_sweep",
    "run_follow",
    "run_start",
    "standard_starts",
]

_log = logging.getLogger(__name__)

#: Appearance of the changed-appearance run: a low autumn sun with hard shadows, the
#: camera's exposure raised for the low sun. (Without the gain, or with an 18 degree
#: sun from 200 degrees and 0.75 shadows, the shadowed asphalt is ~12/255 and the
#: follower reports "the ROI is too dark" and stops: the run never starts. From 150
#: degrees, the default azimuth, the west building's shadow covers the whole first leg
#: and the bend, shadowed grass and asphalt look alike, and the robot follows the
#: shadow's edge off the path.)
CHANGED_APPEARANCE: dict[str, Any] = {
    "season": "autumn",
    "sun_elevation_deg": 24.0,  # default 42
    "sun_azimuth_deg": 300.0,  # from the south-east: the trees south of the path
    "shadow_strength": 0.6,  # default 0.45; shadows cross the path
    "shadows": True,
    "color_temperature_k": 4500.0,  # a warmer, lower sun (default 6500)
    "clouds": 0.2,
    "gain": 1.4,
}


# --------------------------------------------------------------------- geometry
class CentreLine:
    """The true centre line of a path: a polyline with arc-length parameter.

    Parameters
    ----------
    points : array_like of shape (N, 2)
        Vertices [m], N >= 2, consecutive vertices distinct.
    half_width_m : float
        Half the path's width [m] (> 0).
    """

    def __init__(self, points: np.ndarray, half_width_m: float) -> None:
        pts = np.asarray(points, dtype=np.float64)
        if pts.ndim != 2 or pts.shape[1] != 2 or pts.shape[0] < 2:
            raise ValueError(f"points has shape {pts.shape}; pass an (N >= 2, 2) polyline")
        seg = np.diff(pts, axis=0)
        lengths = np.linalg.norm(seg, axis=1)
        if not np.all(lengths > 1e-9):
            raise ValueError("points has repeated consecutive vertices; remove them")
        if not half_width_m > 0:
            raise ValueError(f"half_width_m={half_width_m} must be > 0")
        self.points = pts
        self.half_width_m = float(half_width_m)
        self._a = pts[:-1]
        self._d = seg
        self._len = lengths
        self._cum = np.concatenate([[0.0], np.cumsum(lengths)])

    @property
    def length_m(self) -> float:
        """Length of the centre line [m]."""
        return float(self._cum[-1])

    def project(self, x: float, y: float) -> tuple[float, float]:
        """Return the arc length and signed offset of the nearest centre-line point.

        Returns
        -------
        (float, float)
            ``s`` [m] along the line and the signed distance to it [m], > 0 left of the
            direction of travel (the sign convention of ``Route.lateral_error``).
        """
        p = np.array([x, y], np.float64)
        t = np.clip(((p - self._a) * self._d).sum(axis=1) / self._len**2, 0.0, 1.0)
        q = self._a + t[:, None] * self._d
        dist = np.linalg.norm(p - q, axis=1)
        k = int(np.argmin(dist))
        cross = self._d[k, 0] * (p[1] - self._a[k, 1]) - self._d[k, 1] * (p[0] - self._a[k, 0])
        lateral = math.copysign(float(dist[k]), cross) if dist[k] > 0 else 0.0
        return float(self._cum[k] + t[k] * self._len[k]), lateral

    def pose_at(self, s: float, lateral_m: float = 0.0, heading_rad: float = 0.0) -> Pose2D:
        """Return the pose ``lateral_m`` [m] left of the centre line at arc length ``s`` [m].

        Its heading is ``heading_rad`` counter-clockwise from the direction of travel.
        """
        if not 0.0 <= s <= self.length_m:
            raise ValueError(f"s={s} must be in [0, {self.length_m:.2f}] m (the line's length)")
        k = int(np.clip(np.searchsorted(self._cum, s, side="right") - 1, 0, len(self._len) - 1))
        u = self._d[k] / self._len[k]
        p = self._a[k] + (s - self._cum[k]) * u + lateral_m * np.array([-u[1], u[0]])
        theta = math.atan2(u[1], u[0]) + heading_rad
        return Pose2D(float(p[0]), float(p[1]), math.atan2(math.sin(theta), math.cos(theta)))


# ----------------------------------------------------------------------- starts
@dataclass(frozen=True)
class Start:
    """Where and how a run starts, relative to the path.

    Attributes
    ----------
    name : str
        Run name (the JSON ``start`` field and the report sub-directory).
    lateral_m : float
        Offset of the robot's centre from the centre line [m], > 0 to the left.
    heading_deg : float
        Heading relative to the path's direction [deg], > 0 turned left (CCW).
    appearance : dict
        Keyword arguments of :class:`exanav.robot.sim.Appearance` (empty: the world's default).
    """

    name: str
    lateral_m: float = 0.0
    heading_deg: float = 0.0
    appearance: dict[str, Any] = field(default_factory=dict)


def standard_starts(half_width_m: float, margin_m: float = 0.1) -> tuple[Start, ...]:
    """Return the closed-loop starts for a path of half-width ``half_width_m`` [m].

    The edge starts stand literally at the path's edge, the robot's centre ``margin_m``
    inside the edge line (``half_width_m - margin_m`` from the centre line: 0.9 m on the
    2 m south path, the outer wheel on the edge line of the 0.19 m track), turned 30 or
    45 degrees away from the path (left at the left edge, right at the right edge).
    From there the camera does not see the path ahead: its bottom row meets the ground
    0.64 m ahead of the robot's centre, 0.22 m (30 degrees) or 0.36 m (45 degrees)
    beyond the edge, and its ROI shows the verge. Every run therefore starts with the
    acquisition scan (:class:`~exanav.pipeline.path_following.navigator.PathNavigator`,
    docs/FOLLOW.md).

    Raises
    ------
    ValueError
        If ``margin_m`` is negative or not inside the path's half-width.
    """
    if not 0 <= margin_m < half_width_m:
        raise ValueError(
            f"margin_m={margin_m} must be in [0, half_width_m={half_width_m}) m: the edge "
            f"starts stand margin_m inside the path's edge"
        )
    edge = round(half_width_m - margin_m, 3)
    return (
        Start("centre"),
        Start("left_0.5m", lateral_m=0.5),
        Start("right_0.5m", lateral_m=-0.5),
        Start("edge_left_30deg", lateral_m=edge, heading_deg=30.0),
        Start("edge_right_30deg", lateral_m=-edge, heading_deg=-30.0),
        Start("edge_left_45deg", lateral_m=edge, heading_deg=45.0),
        Start("edge_right_45deg", lateral_m=-edge, heading_deg=-45.0),
        Start("appearance_autumn_low_sun", appearance=dict(CHANGED_APPEARANCE)),
    )


# --------------------------------------------------------------------- settings
@dataclass(frozen=True)
class FollowSettings:
    """Course, rates and robot of the closed-loop experiment.

    The navigator is the product's
    (:class:`~exanav.pipeline.path_following.navigator.PathNavigator`): its look-ahead band, gains
    and camera mounting come from the robot profile (:class:`exanav.robot.config.RobotConfig`,
    ``robot``); ``alpha``, ``beta``, ``max_v`` and ``max_w`` override the profile's for a run (the
    speed sweep of ``follow-beta``).

    Attributes
    ----------
    world : str
        Simulator world.
    path : str
        Name of the path surface in the world whose centre line is followed.
    start_s_m, end_s_m : float
        Arc lengths [m] along the path where the course starts and ends (the south
        path of ``campus``: from 1.5 m, just out of the west plaza, to 48.5 m, before
        the east plaza's wall; 47 m with a 52 degree bend and three gentle ones).
    size : tuple of int
        Frame (width, height) [px]: 320x240 as the thesis.
    rate_hz : float
        Camera and control rate [Hz] of simulated time (the runs are measured at 4 Hz
        and above).
    alpha, beta : float or None
        Control gains of 4.8 at 320x240 [rad/s per px] and [m/s per middle point]
        (the navigator scales them to ``size``); None: the robot profile's
        ``follow_alpha`` (6e-4) and ``follow_beta`` (1.4e-2).
    max_v, max_w : float or None
        Command clips [m/s], [rad/s]; None: the profile's ``follow_max_v`` (0.5) and
        ``follow_max_w`` (1.5).
    latency_s : float or None
        Frame-to-command latency [s] in simulated time; None measures the navigator's
        median step time on the device (:func:`measure_latency`).
    settle_m : float
        Travel [m] after which the lateral error and off-path time are counted.
    lost_m : float
        A run stops (not completed) when the robot is this far from the centre line [m].
    stall_s : float
        A run stops (not completed) after this long [s] without 0.1 m of progress.
    sample_dt_s : float
        Ground-truth sampling period of the measures [s] (simulated time).
    edge_margin_m : float
        The edge starts' centre stands this far inside the path's edge [m]
        (:func:`standard_starts`).
    acquire : bool
        Start every run with the path-acquisition scan (``PathNavigator(acquire=True)``);
        False hands the first frame to the follower (the runs before the scan existed).
    acquisition : dict
        Options of the scan and its score (``scan_deg``, ``turn_rate_rad_s``,
        ``window_deg``, ``tolerance_deg``, :func:`band_score`'s ``max_range_m``...:
        :data:`exanav.pipeline.path_following.acquisition.OPTIONS`).
    method : str
        The follower's named configuration
        (:func:`~exanav.pipeline.path_following.config.method_config`): ``"thesis"`` (chapter 4 as
        written) or ``"robust"`` (with the changes measured on real photos, docs/PATHS.md).
    follower : dict
        Settings on top of ``method``, by name: ``"stage.field"`` keys
        (``"segment.algorithm"``) or the flat names of
        :data:`exanav.pipeline.path_following.config.FLAT_KEYS` (``segmenter``, ``opening_ksize``).
    robot : dict
        :class:`exanav.robot.config.RobotConfig` fields of the simulated robot and of the
        navigator's profile (default: the ExaBot; ``{"no_load_rpm": 400}`` is the faster
        motor of figure 3.10; ``{"lookahead_far_m": 2.0}`` moves the look-ahead band).
    """

    world: str = "campus"
    path: str = "south path"
    start_s_m: float = 1.5
    end_s_m: float = 48.5
    size: tuple[int, int] = REFERENCE_SIZE
    rate_hz: float = 4.0
    alpha: float | None = None
    beta: float | None = None
    max_v: float | None = None
    max_w: float | None = None
    latency_s: float | None = None
    settle_m: float = 3.0
    lost_m: float = 3.0
    stall_s: float = 20.0
    sample_dt_s: float = 0.05
    edge_margin_m: float = 0.1
    method: str = "robust"
    follower: dict[str, Any] = field(default_factory=dict)
    robot: dict[str, Any] = field(default_factory=dict)
    acquire: bool = True
    acquisition: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        """Validate; errors name the field, its value and the fix."""
        if self.method not in METHODS:
            raise ValueError(f"method={self.method!r} is not known; use one of {METHODS}")
        bad = sorted(set(self.robot) - set(RobotConfig.__dataclass_fields__))
        if bad:
            raise ValueError(f"robot={self.robot}: {bad} are not RobotConfig fields")
        if not self.end_s_m > self.start_s_m >= 0:
            raise ValueError(
                f"start_s_m={self.start_s_m}, end_s_m={self.end_s_m}: need 0 <= start < end"
            )
        w, h = self.size
        if min(w, h) < 32:
            raise ValueError(f"size={self.size} must be at least 32x32 px (thesis: 320x240)")
        for name in ("rate_hz", "sample_dt_s", "stall_s", "lost_m"):
            if not getattr(self, name) > 0:
                raise ValueError(f"{name}={getattr(self, name)} must be > 0")
        for name in ("alpha", "beta", "max_v", "max_w"):
            value = getattr(self, name)
            if value is not None and not value > 0:
                raise ValueError(f"{name}={value} must be > 0 (or None: the robot profile's)")
        if self.latency_s is not None and not (math.isfinite(self.latency_s)
                                               and self.latency_s >= 0):
            raise ValueError(
                f"latency_s={self.latency_s} must be >= 0 seconds (or None to measure it)"
            )
        if self.settle_m < 0:
            raise ValueError(f"settle_m={self.settle_m} must be >= 0")
        if self.acquire not in (True, False):
            raise ValueError(f"acquire={self.acquire!r} must be true or false")
        bad = sorted(set(self.acquisition) - set(ACQUISITION_OPTIONS))
        if bad:
            raise ValueError(f"acquisition={self.acquisition}: {bad} are not acquisition "
                             f"options; use {', '.join(ACQUISITION_OPTIONS)}")
        self.robot_config()  # validates the profile with the gains set here
        self.follower_config()  # and the follower's settings, before any run starts

    def follower_config(self) -> PathFollowerConfig:
        """Return the segmentation follower's configuration (``method`` and ``follower``)."""
        return method_config(self.method, **self.follower)

    def robot_config(self) -> RobotConfig:
        """Return the robot profile: ``robot`` with the gains and clips set here."""
        gains = {f"follow_{name}": getattr(self, name)
                 for name in ("alpha", "beta", "max_v", "max_w")
                 if getattr(self, name) is not None}
        return RobotConfig(**{**self.robot, **gains})

    def camera_config(self) -> Any:
        """Return the simulated camera: ``size``, mounted as the robot profile says."""
        from exanav.robot.sim import CameraConfig

        cfg = self.robot_config()
        return CameraConfig(width=self.size[0], height=self.size[1],
                            height_m=cfg.camera_height_m, tilt_deg=cfg.camera_tilt_deg,
                            hfov_deg=cfg.camera_hfov_deg, forward_m=cfg.camera_forward_m)

    def make_follower(self, device: str | None = None) -> PathFollower:
        """Build the segmentation follower the navigator steers with."""
        return PathFollower(self.follower_config(), device=device)

    def make_navigator(
        self,
        device: str | None = None,
        *,
        follower: PathFollower | None = None,
        frame_delay: int = 0,
        acquire: bool | None = None,
    ) -> PathNavigator:
        """Build what drives a run: the product's :class:`PathNavigator` for these settings.

        Parameters
        ----------
        device : str, optional
            Warp device of a follower built here.
        follower : PathFollower, optional
            Reuse this follower (one per experiment: its kernels compile once).
        frame_delay : int
            The runner's latency in whole frames (frames older than the odometry that
            comes with them).
        acquire : bool, optional
            Override :attr:`acquire` (the latency probe runs without the scan).
        """
        navigator = PathNavigator(
            follower if follower is not None else self.make_follower(device),
            self.robot_config(),
            acquire=self.acquire if acquire is None else acquire,
            frame_delay=frame_delay,
            acquisition=dict(self.acquisition),
        )
        navigator.lookahead(*self.size)  # the band must be visible at this size
        return navigator


# ------------------------------------------------------------------ the plant
@dataclass
class _Sample:
    t: float
    pose: Pose2D
    travel_m: float
    s_m: float
    lateral_m: float
    on_path: bool


class SampledPlant:
    """The simulator as the runner's plant, its true pose sampled for the measures.

    :func:`exanav.pipeline.runner.run` applies the latency (``latency_s``: the previous command
    drives for the latency's remainder of each period, the new one for the rest); this
    plant drives each piece in steps of at most ``sample_dt_s`` and records the true
    pose after each, projected on the centre line.

    Parameters
    ----------
    sim : exanav.robot.sim.Simulation
    line : CentreLine
        Centre line the samples are projected on.
    sample_dt_s : float
        Ground-truth sampling period [s] (> 0).
    """

    def __init__(self, sim: Any, line: CentreLine, sample_dt_s: float = 0.05) -> None:
        if not sample_dt_s > 0:
            raise ValueError(f"sample_dt_s={sample_dt_s} must be > 0")
        self.sim = sim
        self.line = line
        self.sample_dt_s = float(sample_dt_s)
        self.samples: list[_Sample] = []
        self._travel = 0.0
        self.best_s_m = -math.inf
        self._record()

    # Plant protocol --------------------------------------------------------------------
    def camera(self) -> np.ndarray:
        """Render the frame at the true pose."""
        return self.sim.camera()

    @property
    def odometry_pose(self) -> Pose2D:
        """The robot's odometric pose."""
        return self.sim.odometry_pose

    @property
    def true_pose(self) -> Pose2D:
        """The true pose."""
        return self.sim.true_pose

    def step(self, command: Command, dt: float) -> None:
        """Drive ``command`` for ``dt`` seconds, sampling the true pose on the way."""
        if not dt >= 0:
            raise ValueError(f"dt={dt} must be >= 0 seconds")
        self._drive(command, dt)

    # measures --------------------------------------------------------------------------
    def _drive(self, command: Command, duration: float) -> None:
        n = math.ceil(duration / self.sample_dt_s - 1e-9)
        for _ in range(n):
            piece = min(self.sample_dt_s, duration)
            self.sim.step(command, piece)
            duration -= piece
            self._record()

    def _record(self) -> None:
        pose = self.sim.true_pose
        if self.samples:
            last = self.samples[-1].pose
            self._travel += math.hypot(pose.x - last.x, pose.y - last.y)
        s, lat = self.line.project(pose.x, pose.y)
        self.best_s_m = max(self.best_s_m, s)
        self.samples.append(_Sample(self.sim.time_s, pose, self._travel, s, lat,
                                    bool(self.sim.on_path(pose))))


# --------------------------------------------------------------------- latency
def measure_latency(
    follower: Any,
    frames: Sequence[np.ndarray],
    *,
    warmup: int = 2,
    clock: Callable[[], float] = time.perf_counter,
) -> float:
    """Median wall time [s] of ``follower.step`` over ``frames`` after ``warmup`` of them.

    Parameters
    ----------
    follower : Navigator
        Anything with ``step(frame, odometry)``.
    frames : sequence of ndarray of shape (H, W, 3), uint8
        More than ``warmup`` frames; the first ``warmup`` compile and fill caches.
    warmup : int
        Untimed leading frames (>= 0).
    clock : callable
        Seconds (injected in tests).
    """
    if warmup < 0:
        raise ValueError(f"warmup={warmup} must be >= 0")
    if len(frames) <= warmup:
        raise ValueError(f"{len(frames)} frames given; pass more than warmup={warmup}")
    times = []
    for k, frame in enumerate(frames):
        t0 = clock()
        follower.step(frame, Pose2D())
        if k >= warmup:
            times.append(clock() - t0)
    return float(np.median(times))


# ------------------------------------------------------------------------ runs
def path_line(world: Any, path: str) -> CentreLine:
    """Return the true centre line of the path surface named ``path`` in ``world``.

    Raises
    ------
    ValueError
        If the world has no path of that name (the message lists those it has).
    """
    for s in world.spec.surfaces:
        if s.kind == "path" and s.name == path:
            return CentreLine(s.points, s.width_m / 2)
    names = [s.name for s in world.spec.surfaces if s.kind == "path"]
    raise ValueError(f"path={path!r} is not in world {world.name!r}; choose one of {names}")


def _seed(seed: int, k: int) -> int:
    return int(np.random.SeedSequence([int(seed), 0xF011, k]).generate_state(1)[0] & 0x7FFFFFFF)


def _metrics(plant: SampledPlant, settings: FollowSettings, completed: bool,
             start_s: float) -> dict[str, Any]:
    samples = plant.samples
    after = [p for p in samples if p.travel_m >= settings.settle_m] or samples
    lat = np.array([p.lateral_m for p in after])
    off = 0.0
    for a, b in itertools.pairwise(samples):
        if b.travel_m >= settings.settle_m and not b.on_path:
            off += b.t - a.t
    return {
        "completed": bool(completed),
        "distance_m": round(float(max(plant.best_s_m - start_s, 0.0)), 3),
        "lateral_rms_m": round(float(np.sqrt(np.mean(lat**2))), 4),
        "lateral_max_m": round(float(np.abs(lat).max()), 4),
        "time_off_path_s": round(off, 3),
    }


@dataclass
class RunOutcome:
    """What :func:`run_start` returns.

    Attributes
    ----------
    record : dict
        The run's JSON record (``start``, ``completed``, ``distance_m``,
        ``lateral_rms_m``, ``lateral_max_m``, ``time_off_path_s``).
    log : exanav.pipeline.runner.RunLog
        Per-frame log (true and odometric poses, commands, statuses).
    world : exanav.robot.sim.World
        The baked world it ran in.
    line : CentreLine
        The path's true centre line.
    duration_s : float
        Simulated time of the run [s].
    stop_reason : str
        ``"end"`` (completed), ``"lost"``, ``"stalled"``, ``"failed"`` (the acquisition
        scan found no path band) or ``"time"``.
    """

    record: dict[str, Any]
    log: Any
    world: Any
    line: CentreLine
    duration_s: float
    stop_reason: str


def run_start(
    start: Start,
    settings: FollowSettings,
    *,
    latency_s: float,
    seed: int = 0,
    device: str | None = None,
    navigator: PathNavigator | None = None,
    world: Any = None,
) -> RunOutcome:
    """Drive one start to the end of the course (or until lost, stalled or failed).

    Parameters
    ----------
    start : Start
    settings : FollowSettings
    latency_s : float
        Frame-to-command latency in simulated time [s] (>= 0), applied by the runner.
    seed : int
        Seeds the simulator (odometry errors, sensor noise).
    device : str, optional
        Warp device of the renderer and of a navigator built here.
    navigator : PathNavigator, optional
        Reused across runs (its ``reset`` is called first: a new run); its
        ``frame_delay`` must be the latency's whole frames at ``settings.rate_hz``.
        Built from ``settings`` when None (:meth:`FollowSettings.make_navigator`).
    world : exanav.robot.sim.World, optional
        A baked world whose spec to use (default: ``settings.world``); it is rendered
        with the start's appearance (the world's default when the start gives none).

    Returns
    -------
    RunOutcome
    """
    from exanav.pipeline.runner import run
    from exanav.pipeline.sinks import ProgressSink
    from exanav.robot.sim import Appearance, Simulation
    from exanav.robot.sim.world import build_world

    if not (math.isfinite(latency_s) and latency_s >= 0):
        raise ValueError(f"latency_s={latency_s} must be >= 0 seconds")
    frames_late = latency_frames(latency_s, settings.rate_hz)
    if navigator is None:
        navigator = settings.make_navigator(device, frame_delay=frames_late)
    elif navigator.frame_delay != frames_late:
        raise ValueError(
            f"navigator.frame_delay={navigator.frame_delay} but latency_s={latency_s} is "
            f"{frames_late} whole frames at {settings.rate_hz} Hz; build it with "
            f"settings.make_navigator(frame_delay={frames_late})"
        )
    appearance = Appearance(**start.appearance) if start.appearance else None
    baked = build_world(world.spec if world is not None else settings.world, appearance)
    robot = settings.robot_config()
    line = path_line(baked, settings.path)
    end_s = min(settings.end_s_m, line.length_m)
    pose = line.pose_at(settings.start_s_m, start.lateral_m, math.radians(start.heading_deg))
    sim = Simulation(baked, robot, seed=seed, device=device, start=pose,
                     camera=settings.camera_config())
    plant = SampledPlant(sim, line, settings.sample_dt_s)
    navigator.reset()  # a new run: forget the scan and any temporal state
    state = {"completed": False, "reason": "time", "best": plant.best_s_m, "since": 0.0}
    course = end_s - settings.start_s_m
    max_time = 4.0 * course / max(robot.follow_max_v, 1e-3) + 60.0

    def stop_when(_log: Any) -> bool:
        last = plant.samples[-1]
        if last.s_m >= end_s and abs(last.lateral_m) <= line.half_width_m:
            state["completed"], state["reason"] = True, "end"
            return True
        if abs(last.lateral_m) > settings.lost_m:
            state["reason"] = "lost"
            return True
        if plant.best_s_m > state["best"] + 0.1:
            state["best"], state["since"] = plant.best_s_m, last.t
        elif last.t - state["since"] > settings.stall_s:
            state["reason"] = "stalled"
            return True
        return False

    meta = {"world": baked.name, "path": settings.path, "start": start.name,
            "latency_s": latency_s, "seed": seed}

    def driven(_record: Any) -> float:
        return (plant.best_s_m - settings.start_s_m) / course

    progress = ProgressSink(lambda r: f"{start.name} {driven(r) * course:.1f}/{course:.1f} m",
                            fraction=driven, label=f"start {start.name}")
    log = run(navigator, plant, rate_hz=settings.rate_hz, latency_s=latency_s,
              max_time_s=max_time, stop_when=stop_when, meta=meta, sinks=[progress])
    if log.stop_reason == "failed":  # the scan saw no path band: the navigator stopped
        state["reason"] = "failed"
    record = {"start": start.name,
              **_metrics(plant, settings, state["completed"], settings.start_s_m)}
    log.meta["stop_reason"] = state["reason"]
    log.meta.update(record)
    _log.info("follow %s: %s (%s)", start.name, record, state["reason"])
    return RunOutcome(record, log, baked, line, plant.samples[-1].t, state["reason"])


def latency_frames(latency_s: float, rate_hz: float) -> int:
    """Return the whole camera periods in a latency, as :func:`pipeline.runner.run` splits it.

    The navigator's ``frame_delay`` (its scan views are that many frames older than
    their odometry).
    """
    from exanav.pipeline.runner import _split_latency

    frames, _ = _split_latency(latency_s, None, 1.0 / rate_hz)
    return frames


def course_frames(settings: FollowSettings, device: str | None, n: int = 10) -> list[np.ndarray]:
    """Render ``n`` frames on the centre line, evenly along the course, for timing.

    Returns
    -------
    list of ndarray of shape (H, W, 3), uint8
        At :attr:`FollowSettings.size`, the world's default appearance.
    """
    from exanav.robot.sim import Simulation
    from exanav.robot.sim.world import build_world

    world = build_world(settings.world)
    line = path_line(world, settings.path)
    sim = Simulation(world, settings.robot_config(), seed=0, device=device,
                     camera=settings.camera_config())
    frames = []
    for s in np.linspace(settings.start_s_m, min(settings.end_s_m, line.length_m), n):
        rgb, _ = sim.render(line.pose_at(float(s)))
        frames.append(rgb)
    return frames


def _plot(log: Any, world: Any, line: CentreLine, margin_m: float = 3.0) -> np.ndarray:
    """Trajectory plot on the world's top view, cropped around the path."""
    top, mpp = world.top_view(max_size=2000)
    x0, y0, _, _ = world.spec.extent
    lo = line.points.min(axis=0) - margin_m
    hi = line.points.max(axis=0) + margin_m
    h = top.shape[0]
    c0 = max(0, int((lo[0] - x0) / mpp))
    c1 = min(top.shape[1], math.ceil((hi[0] - x0) / mpp))
    r_bottom = min(h, h - int((lo[1] - y0) / mpp))
    r_top = max(0, h - math.ceil((hi[1] - y0) / mpp))
    crop = np.ascontiguousarray(top[r_top:r_bottom, c0:c1])
    origin = (x0 + c0 * mpp, y0 + (h - r_bottom) * mpp)
    return log.plot(crop, metres_per_px=mpp, origin_xy=origin, routes=[line.points])


def _options(options: dict[str, Any]) -> tuple[FollowSettings, list[str] | None, Path | None]:
    known = set(FollowSettings.__dataclass_fields__)
    report = options.pop("report_dir", None)
    names = options.pop("starts", None)
    if isinstance(names, str):
        names = [n for n in names.split(",") if n]
    if "size" in options and isinstance(options["size"], str):
        w, h = options["size"].lower().split("x")
        options["size"] = (int(w), int(h))
    bad = sorted(set(options) - known)
    if bad:
        raise ValueError(
            f"unknown option(s) {bad}; use report_dir, starts or FollowSettings fields "
            f"({', '.join(sorted(known))})"
        )
    return FollowSettings(**options), names, (Path(report) if report else None)


def _select(starts: Iterable[Start], names: list[str] | None) -> list[Start]:
    starts = list(starts)
    if names is None:
        return starts
    by_name = {s.name: s for s in starts}
    missing = [n for n in names if n not in by_name]
    if missing:
        raise ValueError(f"starts={missing} unknown; choose from {', '.join(by_name)}")
    return [by_name[n] for n in names]


def _run_all(
    settings: FollowSettings,
    names: list[str] | None,
    *,
    seed: int,
    device: str | None,
    report: Path | None,
    latency_s: float | None = None,
    follower: PathFollower | None = None,
    stop_on_failure: bool = False,
    label: str = "experiment follow",
) -> tuple[list[dict[str, Any]], float, str, list[float]]:
    from exanav.kernels.device import resolve_device
    from exanav.pipeline.progress import task
    from exanav.robot.sim.world import build_world

    device = resolve_device(device)
    follower = follower or settings.make_follower(device)
    if latency_s is None:
        latency_s = settings.latency_s
    if latency_s is None:
        latency_s = _measure_navigator(settings, follower, device)
    navigator = settings.make_navigator(
        follower=follower, frame_delay=latency_frames(latency_s, settings.rate_hz)
    )
    world = build_world(settings.world)
    line = path_line(world, settings.path)
    starts = _select(standard_starts(line.half_width_m, settings.edge_margin_m), names)
    runs: list[dict[str, Any]] = []
    speeds: list[float] = []
    with task(label, total=len(starts), unit="runs"):  # each run's progress is one unit
        for k, start in enumerate(starts):
            out = run_start(start, settings, latency_s=latency_s, seed=_seed(seed, k),
                            device=device, navigator=navigator, world=world)
            runs.append(out.record)
            speeds.append(out.record["distance_m"] / max(out.duration_s, 1e-9))
            if report is not None:
                out.log.save(report / start.name, plot=_plot(out.log, out.world, out.line))
            if stop_on_failure and not out.record["completed"]:
                break
    return runs, latency_s, device, speeds


def _measure_navigator(settings: FollowSettings, follower: PathFollower, device: str) -> float:
    """Median step time [s] of the navigator following (no scan) on frames of the course."""
    probe = settings.make_navigator(follower=follower, acquire=False)
    latency_s = measure_latency(probe, course_frames(settings, device))
    _log.info("follow: measured latency %.1f ms on %s", 1e3 * latency_s, device)
    return latency_s


def run_follow(seed: int = 0, device: str | None = None, **options: Any) -> dict[str, Any]:
    """Run every start once (``exanav experiment follow``).

    Parameters
    ----------
    seed : int
        Seeds the simulator runs.
    device : str, optional
        Warp device of the follower and the renderer.
    **options
        ``report_dir`` (write per-run ``trajectory.png/csv``, ``summary.json`` and
        ``follow.json``/``follow.txt`` there), ``starts`` (names, list or comma
        separated), and any :class:`FollowSettings` field (``beta``, ``rate_hz``,
        ``latency_s``, ``size`` as ``"160x120"``, ``end_s_m``...).

    Returns
    -------
    dict
        ``{"experiment": "follow", "runs": [...], "device", "latency_ms", "rate_hz",
        "size", "alpha", "beta", "course_m"}``.
    """
    settings, names, report = _options(dict(options))
    runs, latency_s, dev, _ = _run_all(settings, names, seed=seed, device=device,
                                       report=report)
    result = {
        "experiment": "follow",
        "runs": runs,
        "device": dev,
        "latency_ms": round(1e3 * latency_s, 2),
        "rate_hz": settings.rate_hz,
        "size": f"{settings.size[0]}x{settings.size[1]}",
        "alpha": settings.robot_config().follow_alpha,
        "beta": settings.robot_config().follow_beta,
        "course_m": round(settings.end_s_m - settings.start_s_m, 2),
    }
    if report is not None:
        _write_report(report, "follow", result, format_table(result))
    return result


#: Frame rate of the simulated camera [Hz]: the cap of ``rate_hz="device"``.
CAMERA_HZ = 30.0


def device_rate_hz(latency_s: float, camera_hz: float = CAMERA_HZ) -> float:
    """Return the frame rate of perception run back to back: ``min(camera, 1 / latency)``.

    A hair under ``1 / latency``, so each command takes effect within its own period.
    """
    if not latency_s > 0:
        return float(camera_hz)
    return float(min(camera_hz, (1.0 - 1e-9) / latency_s))


#: Multiples of the settings' beta tried by ``follow-beta``.
BETA_FACTORS = (1.0, 1.25, 1.5, 2.0, 3.0)


def run_beta_sweep(seed: int = 0, device: str | None = None, **options: Any) -> dict[str, Any]:
    """Repeat every start for each beta of ``betas`` (``exanav experiment follow-beta``).

    Options as :func:`run_follow`, plus ``betas`` (list or comma-separated; default
    :data:`BETA_FACTORS` times the settings' beta), ``rate_hz="device"`` (frames back to
    back: :func:`device_rate_hz` of the latency, so slower perception also sees fewer
    frames) and ``camera_hz`` (its cap, default :data:`CAMERA_HZ`). Betas are tried from the largest
    down; a beta's runs stop at its first failure, and the sweep stops at the first
    beta whose runs all complete: that is the answer (None if none). ``max_v`` defaults
    to the drive's top speed here (0.53 m/s), so that beta, not the clip, sets the speed
    up to what the motors can do.

    Returns
    -------
    dict
        ``{"experiment": "follow-beta", "device", "latency_ms", "rate_hz", "size",
        "max_v", "sweep": [{"beta", "all_completed", "mean_speed_m_s", "runs": [...]},
        ...], "max_beta": b or None}``.
    """
    from exanav.kernels.device import resolve_device
    from exanav.pipeline.progress import task
    from exanav.robot.config import RobotConfig

    opts = dict(options)
    # rate_hz="device": frames back to back, as fast as the perception's latency allows
    # (capped by the camera's camera_hz): a slower device then also sees fewer frames.
    back_to_back = opts.get("rate_hz") == "device"
    if back_to_back:
        opts.pop("rate_hz")
    camera_hz = float(opts.pop("camera_hz", CAMERA_HZ))
    if not (math.isfinite(camera_hz) and camera_hz > 0):
        raise ValueError(f"camera_hz={camera_hz} must be > 0 frames per second")
    betas = opts.pop("betas", None)
    if isinstance(betas, str):
        betas = [float(b) for b in betas.split(",") if b]
    elif isinstance(betas, int | float):
        betas = [float(betas)]
    cfg = RobotConfig(**opts.get("robot", {}))
    pulses = min(cfg.reachable_pulses_per_period, float(cfg.max_pulses_per_period))
    opts.setdefault("max_v", round(pulses * cfg.metres_per_pulse / cfg.pid_period_s, 3))
    settings, names, report = _options(opts)
    if betas is None:
        betas = [round(f * settings.robot_config().follow_beta, 6) for f in BETA_FACTORS]
    dev = resolve_device(device)
    follower = settings.make_follower(dev)
    latency_s = settings.latency_s
    if latency_s is None:
        latency_s = _measure_navigator(settings, follower, dev)
    if back_to_back:
        settings = FollowSettings(
            **{**settings.__dict__, "rate_hz": device_rate_hz(latency_s, camera_hz)}
        )
    sweep = []
    best = None
    grid = sorted((float(b) for b in betas), reverse=True)
    # the total is the worst case: the sweep ends at the first beta that completes
    with task("experiment follow-beta", total=len(grid), unit="betas (at most)"):
        for beta in grid:
            s = FollowSettings(**{**settings.__dict__, "beta": beta})
            sub = report / f"beta_{beta:g}" if report is not None else None
            runs, _, _, speeds = _run_all(s, names, seed=seed, device=dev, report=sub,
                                          latency_s=latency_s, follower=follower,
                                          stop_on_failure=True, label=f"beta {beta:g}")
            ok = all(r["completed"] for r in runs)
            sweep.append({"beta": beta, "all_completed": ok,
                          "mean_speed_m_s": round(float(np.mean(speeds)), 4), "runs": runs})
            if ok:
                best = beta
                break
    result = {
        "experiment": "follow-beta",
        "device": dev,
        "latency_ms": round(1e3 * latency_s, 2),
        "rate_hz": round(settings.rate_hz, 3),
        "size": f"{settings.size[0]}x{settings.size[1]}",
        "max_v": settings.robot_config().follow_max_v,
        "robot": dict(settings.robot),
        "sweep": sweep,
        "max_beta": best,
        # the first beta tried is the grid's largest: completing it bounds nothing above
        "max_beta_is_grid_top": best is not None and best == grid[0],
    }
    if report is not None:
        _write_report(report, "follow-beta", result, format_beta_table(result))
    return result


def _write_report(report: Path, name: str, result: dict[str, Any], table: str) -> None:
    import json

    atomic_write_text(report / f"{name}.json", json.dumps(result, indent=2, allow_nan=False) + "\n")
    atomic_write_text(report / f"{name}.txt", table + "\n")


# ---------------------------------------------------------------------- tables
def _run_rows(runs: list[dict[str, Any]]) -> list[str]:
    head = (f"{'start':<27} {'done':>4} {'dist m':>7} {'lat rms m':>9} {'lat max m':>9} "
            f"{'off s':>6}")
    rows = [head, "-" * len(head)]
    for r in runs:
        rows.append(
            f"{r['start']:<27} {'yes' if r['completed'] else 'NO':>4} {r['distance_m']:>7.2f} "
            f"{r['lateral_rms_m']:>9.3f} {r['lateral_max_m']:>9.3f} {r['time_off_path_s']:>6.2f}"
        )
    return rows


def format_table(result: dict[str, Any]) -> str:
    """Human-readable table of a ``follow`` result."""
    head = [f"follow: {result.get('course_m', '?')} m course, {result.get('size', '?')} at "
            f"{result.get('rate_hz', '?')} Hz, latency {result.get('latency_ms', '?')} ms on "
            f"{result.get('device', '?')}, alpha {result.get('alpha', '?')}, beta "
            f"{result.get('beta', '?')}"]
    runs = result["runs"]
    done = sum(r["completed"] for r in runs)
    tail = [f"{done}/{len(runs)} completed; lateral measures after the first 3 m"]
    return "\n".join(head + _run_rows(runs) + tail)


def format_beta_table(result: dict[str, Any]) -> str:
    """Human-readable table of a ``follow-beta`` result (largest beta first)."""
    lines = [f"follow-beta: {result['size']} at {result['rate_hz']} Hz, latency "
             f"{result['latency_ms']} ms on {result['device']}, max_v {result['max_v']} m/s"
             + (f", robot {result['robot']}" if result.get("robot") else "")]
    head = (f"{'beta':>8} {'runs done':>9} {'mean v m/s':>10} {'worst rms m':>11} "
            f"{'worst max m':>11} {'off s':>6}")
    lines += [head, "-" * len(head)]
    for row in result["sweep"]:
        runs = row["runs"]
        done = sum(r["completed"] for r in runs)
        lines.append(
            f"{row['beta']:>8.4g} {f'{done}/{len(runs)}':>9} {row['mean_speed_m_s']:>10.3f} "
            f"{max(r['lateral_rms_m'] for r in runs):>11.3f} "
            f"{max(r['lateral_max_m'] for r in runs):>11.3f} "
            f"{sum(r['time_off_path_s'] for r in runs):>6.2f}"
        )
    lines.append(f"largest beta with every run completed: {result['max_beta']} "
                 f"(runs of a failing beta stop at its first failure)")
    tried = [row["beta"] for row in result["sweep"]]
    if result.get("max_beta_is_grid_top"):
        lines.append(f"{result['max_beta']:g} is the largest beta of the grid, so the limit "
                     "may be higher: try larger ones with --set betas=B1,B2,...")
    elif result["max_beta"] is None and tried:
        lines.append(f"no beta of the grid completed every run: the limit is below "
                     f"{min(tried):g}; try smaller ones with --set betas=B1,B2,...")
    return "\n".join(lines)


def _rate_or_device(text: str) -> float | str:
    """``rate_hz`` of ``follow-beta``: a rate [Hz], or ``device`` (frames back to back)."""
    if text.strip().lower() == "device":
        return "device"
    return parser_for(float)[1](text)


#: The ``--set`` options of ``follow``: the settings' fields, ``report_dir`` and ``starts``.
FOLLOW_PARAMETERS = (
    *parameters_of(FollowSettings),
    Parameter("report_dir", *parser_for(str | None)),
    Parameter("starts", *parser_for(tuple[str, ...])),
)
#: ``follow-beta`` adds ``betas`` and ``camera_hz``; its ``rate_hz`` may be ``device``.
BETA_PARAMETERS = (
    *(p for p in FOLLOW_PARAMETERS if p.name != "rate_hz"),
    Parameter("rate_hz", "number or device", _rate_or_device),
    Parameter("betas", *parser_for(tuple[float, ...])),
    Parameter("camera_hz", *parser_for(float)),
)

EXPERIMENTS = {
    "follow": Experiment(
        name="follow",
        summary="closed-loop path following from bad starts in campus (thesis 4.9.2)",
        run=run_follow,
        format_table=format_table,
        parameters=FOLLOW_PARAMETERS,
    ),
    "follow-beta": Experiment(
        name="follow-beta",
        summary="largest speed gain beta at which every follow run still completes",
        run=run_beta_sweep,
        format_table=format_beta_table,
        parameters=BETA_PARAMETERS,
    ),
}
