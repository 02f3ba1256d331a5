"""The path-following navigator: chapter 4's follower in closed loop (4.8, 4.9.2).

:class:`PathNavigator` is what drives a robot along a path, in the simulator
(``exanav experiment follow``, ``exanav follow --sim``), on a real robot
(``exanav follow --robot``) or on recorded frames (``exanav follow --images``). Per frame
it runs the segmentation follower (:class:`~exanav.pipeline.path_following.PathFollower`) and
steers by the control law of 4.8 applied to the middle points of a *look-ahead band* of
image rows, not of every row; and it finds the path first when the robot does not face
one, by the acquisition scan of :mod:`exanav.pipeline.path_following.acquisition`.

The look-ahead band and the gains come from the robot profile
(:class:`exanav.robot.config.RobotConfig`): the band as ground distances ahead
(``lookahead_near_m``, ``lookahead_far_m``: 1.25-1.85 m on the ExaBot), turned into
image rows by the camera's mounting (:meth:`GroundCamera.band_rows`: rows 140-164 at
320x240) for any frame size; the gains (``follow_alpha``, ``follow_beta``) given at
320x240 and scaled with the frame size, ``alpha * (320 / W) * (240 / H)`` and
``beta * 240 / H`` (the law sums pixel offsets over rows), so a 160x120 frame steers like
a 320x240 one. docs/FOLLOW.md says why each value.

Statuses (:attr:`NavigatorOutput.status`):

``"ok"``
    The look-ahead law's command (the follower found a path; its own ``"low_confidence"``
    is ``info["follower_status"]``).
``"acquiring"``
    The acquisition scan is turning on the spot (``info["phase"]``: ``scan_right``,
    ``scan_left``, ``return``).
``"no_path"``
    Transient: nothing to follow on this frame (or a scan is needed and no odometry came
    with the frame); the command is a stop.
``"failed"``
    Final: a scan found no path band anywhere (``info["failure"]`` says so); the command
    is a stop on this and every later frame, until :meth:`PathNavigator.reset`.
"""

from __future__ import annotations

import dataclasses
import logging
import math
from typing import Any

import numpy as np

from exanav.pipeline.navigator import NavigatorOutput
from exanav.pipeline.path_following.acquisition import (
    OPTIONS,
    SCAN_OPTIONS,
    GroundCamera,
    Scan,
    band_score,
)
from exanav.pipeline.path_following.control import control_law
from exanav.pipeline.path_following.crossing import CROSSING, CrossingConfig, CrossingHold
from exanav.pipeline.path_following.follower import PathFollower, PathResult
from exanav.robot.config import RobotConfig
from exanav.robot.types import Command, Pose2D

__all__ = ["ACQUIRE", "REFERENCE_SIZE", "STATUSES", "PathNavigator", "make_path_navigator"]

_log = logging.getLogger(__name__)

#: Frame size the robot profile's gains are given for [px] (width, height).
REFERENCE_SIZE = (320, 240)
#: The values of ``acquire``.
ACQUIRE = (True, False, "auto")
#: The statuses a :class:`PathNavigator` reports.
STATUSES = ("ok", "acquiring", "no_path", "failed")

# Middle points the band needs before the law falls back to the rows nearest it, as a
# fraction of the band's rows (5 of the 25 rows at 320x240).
_MIN_POINTS_FRAC = 0.2


class PathNavigator:
    """Follow a path: the look-ahead control law behind the acquisition scan (a Navigator).

    Parameters
    ----------
    follower : PathFollower
        The segmentation follower (anything with ``step(frame, odometry)`` returning a
        :class:`PathResult`, and optionally ``reset()``). Its own command and gains are
        not used: the law runs here, with the robot profile's gains.
    robot : RobotConfig, optional
        The robot profile: camera mounting, gains and look-ahead band (default: the
        ExaBot).
    acquire : {True, False, "auto"}
        ``True``: every run begins with the acquisition scan (the closed-loop experiment);
        ``False``: never scan; ``"auto"``: scan only when the first frame shows no path
        band (:func:`band_score` of its path region is 0). Unless False, the navigator
        also looks again after ``lost_frames`` consecutive frames without a path: the
        next frame is treated as a first frame.
    frame_delay : int
        Frames by which each frame is older than the odometry that comes with it (the
        runner's latency in whole frames, >= 0), so that scan views are scored where they
        were taken.
    lost_frames : int
        Consecutive frames without a path (follower status ``"no_path"`` or no middle
        points) after which the path is looked for again (>= 1).
    acquisition : dict, optional
        Options of the scan (:class:`Scan`: ``scan_deg``, ``turn_rate_rad_s``,
        ``tolerance_deg``, ``window_deg``) and of :func:`band_score` (``max_range_m``,
        ``min_width_m``, ``max_width_m``, ``width_ratio``, ``width_slope``).
    crossing : CrossingConfig or None
        Hold the path's heading by odometry across a band of another surface with the
        path going on beyond it (a crossing or joining path:
        :mod:`~exanav.pipeline.path_following.crossing`); None: steer by the law there too.

    Attributes
    ----------
    last_result : PathResult or None
        The follower's result on the latest frame, with the navigator's command and the
        middle points the law used (so :meth:`PathResult.overlay` draws what steered);
        None before the first frame and on frames where the follower did not run (after
        a failure).
    ground : GroundCamera
        The camera mounting used by the look-ahead band and the scan's score.
    robot : RobotConfig
    phase : str
        ``"start"``, ``"scan_right"``, ``"scan_left"``, ``"return"``, ``"follow"`` or
        ``"failed"``.
    failure : str
        Why the navigator failed ("" until it does).

    Notes
    -----
    Without odometry (frames without a robot) no scan is possible: a frame that needs
    one gets status ``"no_path"`` and a stop, and the next frame is looked at afresh.
    With ``acquire=True`` and no odometry every frame is ``"no_path"``.

    References
    ----------
    Thesis sections 4.8 (the control law) and 4.9.2 (starts off the path, figure 4.6);
    docs/FOLLOW.md (the band, the gains and the scan, measured in closed loop).
    """

    def __init__(
        self,
        follower: PathFollower,
        robot: RobotConfig | None = None,
        *,
        acquire: bool | str = "auto",
        frame_delay: int = 0,
        lost_frames: int = 8,
        acquisition: dict | None = None,
        crossing: CrossingConfig | None = CROSSING,
    ) -> None:
        if not callable(getattr(follower, "step", None)):
            raise ValueError(
                f"follower={follower!r} has no step(frame, odometry); pass a PathFollower"
            )
        robot = RobotConfig() if robot is None else robot
        if not isinstance(robot, RobotConfig):
            raise ValueError(f"robot must be a RobotConfig (or None: the ExaBot); got "
                             f"{type(robot).__name__}")
        if not (acquire is True or acquire is False or acquire == "auto"):
            raise ValueError(f"acquire={acquire!r} must be True, False or 'auto'")
        if isinstance(lost_frames, bool) or int(lost_frames) != lost_frames or lost_frames < 1:
            raise ValueError(f"lost_frames={lost_frames!r} must be an integer >= 1 (frames)")
        options = dict(acquisition or {})
        bad = sorted(set(options) - set(OPTIONS))
        if bad:
            raise ValueError(f"acquisition={options}: {bad} are not acquisition options; use "
                             f"{', '.join(OPTIONS)}")
        self.follower = follower
        self.robot = robot
        self.acquire = acquire
        self.lost_frames = int(lost_frames)
        self.ground = GroundCamera.from_robot(robot)
        self._scan = Scan(frame_delay=frame_delay,
                          **{k: v for k, v in options.items() if k in SCAN_OPTIONS})
        self.score_options = {k: v for k, v in options.items() if k not in SCAN_OPTIONS}
        band_score(np.zeros((2, 2), np.uint8), self.ground, **self.score_options)  # validate
        self._bands: dict[tuple[int, int], tuple[int, int]] = {}
        if crossing is not None and not isinstance(crossing, CrossingConfig):
            raise ValueError(f"crossing must be a CrossingConfig or None (no crossing hold); "
                             f"got {type(crossing).__name__}")
        self.crossing = (None if crossing is None else
                         CrossingHold(self.ground, crossing, max_w=robot.follow_max_w))
        self.reset()

    @property
    def frame_delay(self) -> int:
        """Frames by which each frame is older than its odometry (the scan's)."""
        return self._scan.frame_delay

    @property
    def scan(self) -> Scan:
        """The acquisition scan (its views' headings and scores, the chosen heading)."""
        return self._scan

    # ------------------------------------------------------------------ geometry
    def lookahead(self, width: int, height: int) -> tuple[int, int]:
        """Look-ahead band ``(top, bottom)`` of a ``width`` x ``height`` frame [rows].

        The rows ``top <= row < bottom`` whose ground strip lies between the robot's
        ``lookahead_near_m`` and ``lookahead_far_m`` (:meth:`GroundCamera.band_rows`).

        Raises
        ------
        ValueError
            If no row of that frame sees the band's ground.
        """
        key = (int(width), int(height))
        if key not in self._bands:
            self._bands[key] = self.ground.band_rows(
                key[0], key[1], self.robot.lookahead_near_m, self.robot.lookahead_far_m
            )
        return self._bands[key]

    def gains(self, width: int, height: int) -> tuple[float, float]:
        """Return the law's ``(alpha, beta)`` for a ``width`` x ``height`` frame.

        The robot's ``follow_alpha`` and ``follow_beta`` are given at 320x240; the law
        sums per-row pixel offsets, so alpha scales by ``(320 / W) * (240 / H)`` and beta
        (per middle point, one per row) by ``240 / H``.
        """
        if width < 1 or height < 1:
            raise ValueError(f"frame size {width}x{height} must be at least 1x1 px")
        rw, rh = REFERENCE_SIZE
        return (self.robot.follow_alpha * (rw / width) * (rh / height),
                self.robot.follow_beta * rh / height)

    # --------------------------------------------------------------------- state
    def reset(self) -> None:
        """Forget everything (a new run, a new edge): the next frame is a first frame."""
        if hasattr(self.follower, "reset"):
            self.follower.reset()
        self._mode = "start"
        self._scan_first = self.acquire is True
        if self.acquire is False:
            self._mode = "follow"
        self._lost = 0
        self.failure = ""
        self.last_result: PathResult | None = None
        if self.crossing is not None:
            self.crossing.reset()

    @property
    def phase(self) -> str:
        """The current phase (see the class's Attributes)."""
        if self._mode == "scan":
            return self._scan.phase
        return self._mode

    # ---------------------------------------------------------------------- step
    def step(self, frame: np.ndarray, odometry: Pose2D | None = None) -> NavigatorOutput:
        """Steer by one RGB frame (H, W, 3) uint8 with the robot's odometric pose.

        Parameters
        ----------
        frame : ndarray of shape (H, W, 3), uint8
        odometry : Pose2D, optional
            The robot's odometric pose; None when there is no robot (the scan then
            cannot run).

        Returns
        -------
        NavigatorOutput
            ``info`` has ``phase``, and when the follower ran ``horizon_row``,
            ``n_midpoints`` (the middle points the law used), ``lookahead_rows`` and
            ``follower_status``; scan frames add ``heading_deg`` (and ``score_m``,
            ``target_deg``); a failure ``failure``.
        """
        if self._mode == "failed":
            self.last_result = None
            return NavigatorOutput(Command.stop(), "failed", {},
                                   {"phase": "failed", "failure": self.failure})
        if self._mode == "follow":
            return self._follow(self.follower.step(frame, odometry), frame, odometry)
        if self._mode == "scan":
            if odometry is None:
                return self._no_odometry(self.follower.step(frame, odometry), frame)
            return self._scan_step(frame, odometry)
        # A first frame: of a run, or after lost_frames frames without a path.
        if self._scan_first:
            if odometry is None:
                return self._no_odometry(self.follower.step(frame, odometry), frame)
            self._scan.begin(odometry.theta)
            self._mode = "scan"
            return self._scan_step(frame, odometry)
        result = self.follower.step(frame, odometry)
        score = self._score(result)
        if score > 0:
            self._mode = "follow"
            self._lost = 0
            return self._follow(result, frame, odometry)
        if odometry is None:
            return self._no_odometry(result, frame)
        _log.info("path navigator: no path band in view; acquisition scan")
        self._scan.begin(odometry.theta)
        self._mode = "scan"
        return self._scan_step(frame, odometry, result, score)

    # ------------------------------------------------------------------ internals
    def _score(self, result: PathResult) -> float:
        mask = getattr(result, "mask", None)
        if mask is None:
            raise ValueError(
                f"{type(self.follower).__name__}.step returned no mask; the navigator needs "
                f"the path region (PathResult.mask)"
            )
        return band_score(mask, self.ground, **self.score_options) if mask.size else 0.0

    def _scan_step(self, frame: np.ndarray, odometry: Pose2D, result: PathResult | None = None,
                   score: float | None = None) -> NavigatorOutput:
        scan = self._scan
        heading = scan.track(odometry.theta)
        if scan.scanning:
            if result is None:
                result = self.follower.step(frame, odometry)
                score = self._score(result)
            if hasattr(self.follower, "reset"):
                self.follower.reset()  # each view is scored on its own
            scan.view(heading, score)
        if scan.phase == "failed":
            return self._fail(scan.failure, result, frame)
        command = scan.turn(heading)
        if command is None:  # within tolerance of the chosen heading: hand over
            self._mode = "follow"
            self._lost = 0
            if hasattr(self.follower, "reset"):
                self.follower.reset()
            return self._follow(self.follower.step(frame, odometry), frame, odometry)
        if result is None:  # returning: the view is shown, not scored
            result = self.follower.step(frame, odometry)
            if hasattr(self.follower, "reset"):
                self.follower.reset()
        info = self._result_info(result, frame, scan.phase)
        info["heading_deg"] = math.degrees(heading)
        if score is not None:
            info["score_m"] = score
        if scan.phase == "return":
            info["target_deg"] = math.degrees(scan.target_rad)
        self.last_result = dataclasses.replace(result, command=command)
        return NavigatorOutput(command, "acquiring", dict(result.timings_ms), info)

    def _follow(self, result: PathResult, frame: np.ndarray,
                odometry: Pose2D | None) -> NavigatorOutput:
        h, w = frame.shape[:2]
        command, mids = self._law(result, w, h)
        info = self._result_info(result, frame, "follow")
        if self.crossing is not None:
            hold = self.crossing.step(frame, odometry, command)
            if hold is not None:  # across a band of another surface, by odometry
                self._lost = 0
                info["n_midpoints"] = int(mids.shape[0])
                info["crossing_m"] = self.crossing.remaining_m
                self.last_result = dataclasses.replace(
                    result, command=hold, midpoints=mids, max_v=self.robot.follow_max_v,
                    max_w=self.robot.follow_max_w)
                return NavigatorOutput(hold, "ok", dict(result.timings_ms), info)
        if command is None:
            self._lost += 1
            self.last_result = dataclasses.replace(result, command=Command.stop())
            info["n_midpoints"] = 0
            if self.acquire is not False and self._lost >= self.lost_frames:
                _log.info("path navigator: no path for %d frames; looking again", self._lost)
                self._mode, self._scan_first, self._lost = "start", False, 0
            return NavigatorOutput(Command.stop(), "no_path", dict(result.timings_ms), info)
        self._lost = 0
        info["n_midpoints"] = int(mids.shape[0])
        self.last_result = dataclasses.replace(result, command=command, midpoints=mids,
                                               max_v=self.robot.follow_max_v,
                                               max_w=self.robot.follow_max_w)
        return NavigatorOutput(command, "ok", dict(result.timings_ms), info)

    def _law(self, result: PathResult, width: int, height: int) -> tuple[Command | None,
                                                                        np.ndarray]:
        """Return the look-ahead law's command and the middle points it used (None: no path)."""
        every = np.asarray(result.midpoints, np.float64).reshape(-1, 2)
        if result.status == "no_path" or every.shape[0] == 0:
            return None, every
        top, bottom = self.lookahead(width, height)
        mids = every[(every[:, 0] >= top) & (every[:, 0] < bottom)]
        if mids.shape[0] < max(1, round(_MIN_POINTS_FRAC * (bottom - top))):
            # The path region does not reach the band (a shadow edge or a bend cuts it
            # short): steer by as many of its rows as the band holds, those nearest
            # the band, rather than stop or speed up on a different count of rows.
            order = np.argsort(np.abs(every[:, 0] - 0.5 * (top + bottom - 1)), kind="stable")
            mids = every[np.sort(order[: bottom - top])]
        alpha, beta = self.gains(width, height)
        command = control_law(mids[:, 1], width, alpha=alpha, beta=beta,
                              max_v=self.robot.follow_max_v, max_w=self.robot.follow_max_w,
                              slowdown=self.robot.follow_slowdown)
        return command, mids

    def _result_info(self, result: PathResult, frame: np.ndarray, phase: str) -> dict[str, Any]:
        h, w = frame.shape[:2]
        return {
            "phase": phase,
            "horizon_row": int(getattr(result, "horizon_row", 0)),
            "n_midpoints": int(np.asarray(result.midpoints).reshape(-1, 2).shape[0]),
            "lookahead_rows": list(self.lookahead(w, h)),
            "follower_status": result.status,
        }

    def _no_odometry(self, result: PathResult, frame: np.ndarray) -> NavigatorOutput:
        """Stop on a frame that needs the scan but has no odometry to turn by; look again next."""
        if hasattr(self.follower, "reset"):
            self.follower.reset()
        self.last_result = dataclasses.replace(result, command=Command.stop())
        info = self._result_info(result, frame, self.phase)
        info["reason"] = "no path band in view and no odometry to scan by"
        return NavigatorOutput(Command.stop(), "no_path", dict(result.timings_ms), info)

    def _fail(self, failure: str, result: PathResult | None, frame: np.ndarray) -> NavigatorOutput:
        self._mode = "failed"
        self.failure = failure
        info: dict[str, Any] = {"phase": "failed", "failure": failure}
        timings: dict[str, float] = {}
        if result is not None:
            info.update(self._result_info(result, frame, "failed"))
            timings = dict(result.timings_ms)
            self.last_result = dataclasses.replace(result, command=Command.stop())
        return NavigatorOutput(Command.stop(), "failed", timings, info)


def make_path_navigator(
    method: str = "robust",
    segmenter: str = "auto",
    *,
    robot: RobotConfig | None = None,
    size: tuple[int, int] = REFERENCE_SIZE,
    device: str | None = None,
    acquire: bool | str = "auto",
    temporal_alpha: float = 0.0,
    frame_delay: int = 0,
    crossing: CrossingConfig | None = CROSSING,
) -> PathNavigator:
    """Build the path-following navigator: a :class:`PathFollower` behind a :class:`PathNavigator`.

    Parameters
    ----------
    method : {"robust", "thesis"}
        The follower's named configuration
        (:func:`~exanav.pipeline.path_following.config.method_config`).
    segmenter : {"auto", "quickshift", "graph"}
        Segmentation back end (``"auto"``: Quick shift on CUDA, graph on the CPU).
    robot : RobotConfig, optional
        Robot profile: camera mounting, gains, look-ahead (default: the ExaBot).
    size : tuple of 2 int
        Frame (width, height) [px] the navigator is prepared for: the look-ahead band is
        computed and checked for it here (frames of another size get their own band when
        first seen).
    device : str, optional
        Warp device of the follower (see :func:`exanav.kernels.device.resolve_device`).
    acquire : {True, False, "auto"}
        See :class:`PathNavigator`.
    temporal_alpha : float
        The follower's temporal smoothing weight in [0, 1] (0: every frame on its own).
    frame_delay : int
        The runner's latency in whole frames (>= 0).
    crossing : CrossingConfig or None
        See :class:`PathNavigator` (None: no crossing hold).

    Returns
    -------
    PathNavigator

    Raises
    ------
    ValueError
        If ``size`` is not two integers >= 32, the method or segmenter is unknown, or the
        robot's look-ahead band is not visible in a ``size`` frame.
    """
    from exanav.pipeline.path_following.config import method_config

    try:
        width, height = (int(v) for v in size)
    except (TypeError, ValueError):
        raise ValueError(f"size={size!r} must be (width, height) in pixels, e.g. (320, 240)"
                         ) from None
    if min(width, height) < 32 or (width, height) != tuple(size):
        raise ValueError(f"size={size!r} must be two integers >= 32 px (the thesis: 320x240)")
    config = method_config(method, segmenter=segmenter, temporal_alpha=temporal_alpha)
    navigator = PathNavigator(PathFollower(config, device=device), robot, acquire=acquire,
                              frame_delay=frame_delay, crossing=crossing)
    navigator.lookahead(width, height)
    return navigator
