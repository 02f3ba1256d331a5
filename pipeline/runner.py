"""The one loop that drives any navigator on any plant, and its trajectory logs.

:func:`run` feeds camera frames and odometry poses from a *plant* (the simulator, a
real robot, anything with the members of :class:`Plant`) into a
:class:`~exanav.pipeline.navigator.Navigator` and sends the navigator's commands back, one
camera period at a time (15 Hz by default; the thesis camera gives 30 Hz at 320x240
and 15 Hz at 640x480). Every mode runs through it: path following, teach (keyboard
or scripted operator), replay, on the simulator or on the robot. The loop owns
timing (camera rate, frame-to-command latency) and stale input (no frame, no
telemetry: the robot is stopped); navigators own only their decisions; sinks
(:mod:`exanav.pipeline.sinks`) see every step. The true and estimated trajectories,
commands and statuses are logged in a :class:`RunLog`, which writes
``trajectory.csv``, ``summary.json`` and a ``trajectory.png`` plot (drawn with
OpenCV), all atomically.

:class:`RouteOdometryNavigator` is the baseline navigator: it drives a route's
turn-move segments on odometry alone, ignoring the camera (dead reckoning).
"""

from __future__ import annotations

import contextlib
import copy
import csv
import io
import itertools
import json
import logging
import math
import time
from collections import deque
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Protocol, runtime_checkable

import cv2
import numpy as np

from exanav.maps.atomic import atomic_write_bytes, atomic_write_text
from exanav.pipeline.navigator import Navigator, NavigatorOutput
from exanav.robot.errors import LinkError
from exanav.robot.types import Command, Pose2D

__all__ = [
    "STOP_REASONS",
    "Plant",
    "RouteOdometryNavigator",
    "RunLog",
    "Sink",
    "StepRecord",
    "run",
]

_log = logging.getLogger(__name__)

#: Why a run ended (:attr:`RunLog.stop_reason`).
STOP_REASONS = ("done", "time", "stop_when", "stale", "failed", "stopped", "interrupted")

# Navigator statuses that end a run, and the stop reason each gives.
_FINAL_STATUSES = {"done": "done", "failed": "failed", "stopped": "stopped"}

# A latency remainder below this is rounding of whole periods, not a split [s].
_LATENCY_EPS_S = 1e-9


@runtime_checkable
class Plant(Protocol):
    """What :func:`run` drives: a camera, an odometry pose and a command input.

    :class:`exanav.robot.sim.Simulation` is one; :class:`exanav.robot.plant.RobotPlant` (a frame
    source plus an ExaBot link) is another.

    Notes
    -----
    ``camera()`` returning None, ``odometry_pose`` being None, or either raising
    :class:`exanav.robot.errors.LinkError` or :class:`OSError` is *stale input*: the loop
    commands a stop for that cycle and ends the run after ``stale_timeout_s`` of it.
    A plant may also have ``halt() -> None``; :func:`run` calls it once when the run
    ends, for any reason (a real robot stops its motors there); and ``take_alerts() ->
    sequence of str``, which :func:`run` calls once a cycle and reports in the cycle's
    ``info["alerts"]`` (faults the plant saw: a frozen camera, link trouble).
    """

    def camera(self) -> np.ndarray | None:
        """Return the current RGB frame (H, W, 3) uint8, or None without a fresh one."""
        ...

    @property
    def odometry_pose(self) -> Pose2D | None:
        """The robot's odometric pose, or None without telemetry."""
        ...

    @property
    def true_pose(self) -> Pose2D | None:
        """Ground truth when the plant knows it (the simulator), else None."""
        ...

    def step(self, command: Command, dt: float) -> Any:
        """Apply ``command`` for ``dt`` seconds."""
        ...


@dataclass
class StepRecord:
    """One cycle of :func:`run`, as every :class:`Sink` sees it.

    Attributes
    ----------
    index : int
        Cycle number from 0.
    t : float
        Plant time of the cycle since the start [s] (``index / rate_hz``).
    frame : ndarray of shape (H, W, 3), uint8
        The frame the navigator was given (latency applied); (0, 0, 3) on stale
        cycles and with ``grab_frames=False``.
    odometry : Pose2D or None
        The odometric pose given with it (None on a stale cycle without telemetry).
    true : Pose2D or None
        The plant's true pose at the cycle (None when unknown).
    output : NavigatorOutput
        What the navigator returned; on a stale cycle the loop's own stop, with
        status ``"stale"``.
    """

    index: int
    t: float
    frame: np.ndarray
    odometry: Pose2D | None
    true: Pose2D | None
    output: NavigatorOutput


@runtime_checkable
class Sink(Protocol):
    """Something that sees every step of a run (JSON lines, overlays, a live view)."""

    def on_step(self, record: StepRecord) -> None:
        """Take one cycle's record."""
        ...

    def close(self) -> None:
        """Release resources; called once when the run ends, also after an exception."""
        ...


@dataclass
class RunLog:
    """Everything :func:`run` recorded, one row per camera frame.

    Attributes
    ----------
    t : list of float
        Time of each frame since the start [s].
    true : list of Pose2D or None
        True pose when the frame was taken (None for plants without ground truth).
    odometry : list of Pose2D or None
        Odometric pose given to the navigator with the frame (None: stale telemetry).
    command : list of Command
    status : list of str
        The navigator's status per frame; ``"stale"`` where the loop stopped the robot
        for want of input; ``"end"`` for the row after the last command.
    timings_ms : list of dict
    rate_hz : float
    latency_frames : int
        Whole camera periods of frame-to-command latency.
    latency_s : float
        The full frame-to-command latency [s] (whole periods plus the remainder).
    finished : bool
        True if the navigator reported ``done`` before the time limit.
    stop_reason : str
        Why the run ended, one of :data:`STOP_REASONS` (empty before the run ends).
    meta : dict
        Free-form run description (world, route, seed...), written to summary.json.
    """

    t: list[float] = field(default_factory=list)
    true: list[Pose2D | None] = field(default_factory=list)
    odometry: list[Pose2D | None] = field(default_factory=list)
    command: list[Command] = field(default_factory=list)
    status: list[str] = field(default_factory=list)
    timings_ms: list[dict[str, float]] = field(default_factory=list)
    rate_hz: float = 15.0
    latency_frames: int = 0
    latency_s: float = 0.0
    finished: bool = False
    stop_reason: str = ""
    wall_s: float = 0.0
    meta: dict[str, Any] = field(default_factory=dict)

    def __len__(self) -> int:
        return len(self.t)

    def true_xy(self) -> np.ndarray:
        """(N, 2) true positions [m] (NaN where unknown)."""
        return np.array([[p.x, p.y] if p is not None else [np.nan, np.nan] for p in self.true],
                        dtype=np.float64).reshape(-1, 2)

    def odometry_xy(self) -> np.ndarray:
        """(N, 2) odometric positions [m] (NaN where telemetry was stale)."""
        return np.array([[p.x, p.y] if p is not None else [np.nan, np.nan]
                         for p in self.odometry], np.float64).reshape(-1, 2)

    def final_error_m(self) -> float | None:
        """Distance between the last true and odometric positions [m] (None if unknown)."""
        if not self.true or self.true[-1] is None or self.odometry[-1] is None:
            return None
        a, b = self.true[-1], self.odometry[-1]
        return float(math.hypot(a.x - b.x, a.y - b.y))

    def summary(self) -> dict[str, Any]:
        """JSON-ready summary: frames, duration, distance, final poses and drift."""
        def pose(p: Pose2D | None) -> dict[str, float] | None:
            return None if p is None else {"x": p.x, "y": p.y, "theta": p.theta}

        xy = self.true_xy()
        dist = float(np.nansum(np.linalg.norm(np.diff(xy, axis=0), axis=1))) if len(xy) > 1 else 0.0
        statuses: dict[str, int] = {}
        for s in self.status:
            statuses[s] = statuses.get(s, 0) + 1
        return {
            "frames": len(self),
            "duration_s": self.t[-1] if self.t else 0.0,
            "rate_hz": self.rate_hz,
            "latency_frames": self.latency_frames,
            "latency_s": self.latency_s,
            "finished": self.finished,
            "stop_reason": self.stop_reason,
            "distance_m": dist,
            "final_true": pose(self.true[-1]) if self.true else None,
            "final_odometry": pose(self.odometry[-1]) if self.odometry else None,
            "odometry_error_m": self.final_error_m(),
            "statuses": statuses,
            "wall_s": self.wall_s,
            **self.meta,
        }

    def to_csv(self) -> str:
        """Return the per-frame log as CSV text (one header row)."""
        buf = io.StringIO()
        w = csv.writer(buf, lineterminator="\n")
        w.writerow(["t_s", "true_x", "true_y", "true_theta", "odo_x", "odo_y", "odo_theta",
                    "v", "w", "status"])
        for t, tp, op, c, s in zip(self.t, self.true, self.odometry, self.command, self.status,
                                   strict=True):
            tx = ("", "", "") if tp is None else (f"{tp.x:.4f}", f"{tp.y:.4f}", f"{tp.theta:.5f}")
            ox = ("", "", "") if op is None else (f"{op.x:.4f}", f"{op.y:.4f}", f"{op.theta:.5f}")
            w.writerow([f"{t:.4f}", *tx, *ox, f"{c.v:.4f}", f"{c.w:.4f}", s])
        return buf.getvalue()

    def plot(
        self,
        background: np.ndarray | None = None,
        metres_per_px: float | None = None,
        origin_xy: tuple[float, float] = (0.0, 0.0),
        routes: Sequence[np.ndarray] = (),
        size: int = 800,
    ) -> np.ndarray:
        """Draw the trajectories top-down: true in green, odometry in red, routes in blue.

        Parameters
        ----------
        background : ndarray of shape (H, W, 3), uint8, optional
            A north-up map image (e.g. ``World.top_view()``); its lower-left corner is
            ``origin_xy`` and each pixel is ``metres_per_px``.
        metres_per_px : float, optional
            Scale of ``background``; required with it.
        origin_xy : tuple of float
            World position of the background's lower-left corner [m].
        routes : sequence of ndarray of shape (N, 2)
            Polylines to draw (taught routes).
        size : int
            Longest side of the plot without a background [px].

        Returns
        -------
        ndarray of shape (H, W, 3), uint8 RGB
        """
        true_xy = self.true_xy()
        odo_xy = self.odometry_xy()
        if background is not None:
            if metres_per_px is None or not metres_per_px > 0:
                raise ValueError("metres_per_px must be > 0 when a background is given")
            img = np.ascontiguousarray(background.copy())
            scale = 1.0 / metres_per_px
            ox, oy = origin_xy
            height = img.shape[0]
        else:
            pts = [p for p in (true_xy, odo_xy, *routes) if len(p)]
            allp = np.concatenate(pts) if pts else np.zeros((1, 2))
            allp = allp[np.isfinite(allp).all(axis=1)]
            if not len(allp):  # nothing known yet (stale from the start)
                allp = np.zeros((1, 2))
            lo = allp.min(axis=0) - 1.0
            hi = allp.max(axis=0) + 1.0
            span = max(float((hi - lo).max()), 1e-3)
            scale = size / span
            w_px = int((hi[0] - lo[0]) * scale) + 1
            height = int((hi[1] - lo[1]) * scale) + 1
            img = np.full((height, w_px, 3), 245, np.uint8)
            ox, oy = float(lo[0]), float(lo[1])

        def px(xy: np.ndarray) -> np.ndarray:
            ok = np.isfinite(xy).all(axis=1)
            xy = xy[ok]
            c = (xy[:, 0] - ox) * scale
            r = height - 1 - (xy[:, 1] - oy) * scale
            return np.round(np.stack([c, r], axis=1) * 16).astype(np.int32)

        for route in routes:
            cv2.polylines(img, [px(np.asarray(route))], False, (40, 90, 230), 2, cv2.LINE_AA, 4)
        if len(odo_xy) > 1:
            cv2.polylines(img, [px(odo_xy)], False, (220, 40, 40), 2, cv2.LINE_AA, 4)
        if len(true_xy) > 1 and np.isfinite(true_xy).any():
            cv2.polylines(img, [px(true_xy)], False, (20, 170, 40), 2, cv2.LINE_AA, 4)
        if len(true_xy):
            start = px(true_xy[:1])
            if len(start):
                cv2.circle(img, tuple(int(v) for v in start[0]), 6 * 16, (0, 0, 0), 2,
                           cv2.LINE_AA, 4)
        legend = [("true", (20, 170, 40)), ("odometry", (220, 40, 40)), ("route", (40, 90, 230))]
        for k, (name, col) in enumerate(legend):
            y = 18 + 18 * k
            cv2.line(img, (8, y - 5), (28, y - 5), col, 2, cv2.LINE_AA)
            cv2.putText(img, name, (34, y), cv2.FONT_HERSHEY_SIMPLEX, 0.45, (0, 0, 0), 1,
                        cv2.LINE_AA)
        return img

    def save(self, directory: str | Path, plot: np.ndarray | None = None) -> dict[str, Path]:
        """Write ``trajectory.csv``, ``summary.json`` and ``trajectory.png`` atomically.

        Parameters
        ----------
        directory : str or Path
            Created if needed.
        plot : ndarray, optional
            An RGB image from :meth:`plot`; default ``self.plot()``.

        Returns
        -------
        dict of str to Path
            ``{"csv": ..., "summary": ..., "plot": ...}``.
        """
        out = Path(directory)
        img = self.plot() if plot is None else plot
        ok, png = cv2.imencode(".png", np.ascontiguousarray(img[:, :, ::-1]))
        if not ok:
            raise ValueError("could not encode the trajectory plot as PNG")
        paths = {
            "csv": atomic_write_text(out / "trajectory.csv", self.to_csv()),
            "summary": atomic_write_text(
                out / "summary.json", json.dumps(self.summary(), indent=2, allow_nan=False) + "\n"
            ),
            "plot": atomic_write_bytes(out / "trajectory.png", png.tobytes()),
        }
        return paths


def run(
    navigator: Navigator,
    plant: Plant,
    *,
    rate_hz: float = 15.0,
    latency_s: float = 0.0,
    latency_frames: int | None = None,
    max_time_s: float = 600.0,
    stop_when: Callable[[RunLog], bool] | None = None,
    clock: Callable[[], float] = time.perf_counter,
    meta: dict[str, Any] | None = None,
    grab_frames: bool = True,
    sinks: Iterable[Sink] = (),
    before_step: Callable[[RunLog], None] | None = None,
    stale_timeout_s: float = 1.0,
) -> RunLog:
    """Drive ``navigator`` on ``plant`` at a fixed camera rate until the run ends.

    Each cycle: call ``before_step``, grab a frame and the odometry pose, hand the
    navigator the frame of ``latency_s // period`` cycles ago (the first frames repeat
    the oldest one) with the current pose, log, show the sinks, and drive the plant
    for one camera period: the previous command for the latency's remainder, the new
    one for the rest. Plant time advances by exactly ``1 / rate_hz`` per cycle,
    independent of how long the navigator takes.

    Parameters
    ----------
    navigator : Navigator
        Anything with ``step(frame, odometry) -> NavigatorOutput``.
    plant : Plant
        The simulator, a real robot (:class:`exanav.robot.plant.RobotPlant`) or any
        :class:`Plant`.
    rate_hz : float
        Camera rate [Hz] (> 0).
    latency_s : float
        Frame-to-command latency in the plant's time [s] (>= 0). Plants that run in
        real time (a robot) pass 0: their latency is real.
    latency_frames : int, optional
        The latency as whole frames (>= 0), instead of ``latency_s``.
    max_time_s : float
        Stop after this much plant time [s] (> 0; ``math.inf``: no limit).
    stop_when : callable, optional
        Extra stop condition, called with the log after each cycle's plant step.
    clock : callable
        Wall clock for the log's ``wall_s`` (injected in tests).
    meta : dict, optional
        Copied into the log's summary.
    grab_frames : bool
        False skips ``plant.camera()`` and hands the navigator an empty (0, 0, 3) frame;
        for navigators that ignore the camera (:class:`RouteOdometryNavigator`), it saves
        the rendering time.
    sinks : iterable of Sink
        Each sees every cycle (:meth:`Sink.on_step`) and is closed once at the end.
    before_step : callable, optional
        Called with the log at the start of each cycle (operator input: keyboard
        teleop, a live view).
    stale_timeout_s : float
        End the run (``stop_reason="stale"``) after this much plant time of
        consecutive stale cycles [s] (> 0).

    Returns
    -------
    RunLog
        ``stop_reason`` says why it ended. When the plant was driven after the last
        logged frame, a last row holds the pose it reached (status ``"end"``).

    Notes
    -----
    Stale input (``camera()`` or ``odometry_pose`` None, or raising
    :class:`exanav.robot.errors.LinkError` or :class:`OSError`): the navigator is not
    stepped; the loop commands :meth:`Command.stop` at once for the whole period and
    logs status ``"stale"``; fresh input resumes normally. A navigator status
    ``"done"`` ends the run with ``finished=True``; ``"failed"`` and ``"stopped"``
    end it with that stop reason; the plant is not driven after such a frame.
    ``KeyboardInterrupt`` ends it with ``"interrupted"`` (the log is returned).
    ``plant.halt()``, when the plant has one, and every sink's ``close`` are called
    once whatever ends the run, exceptions included. A plant with ``take_alerts() ->
    sequence of str`` (:meth:`exanav.robot.plant.RobotPlant.take_alerts`: a frozen camera, a
    board restart, link trouble) has them added to each cycle's ``info["alerts"]``.
    """
    if not (math.isfinite(rate_hz) and rate_hz > 0):
        raise ValueError(f"rate_hz={rate_hz!r} must be a positive camera rate in Hz")
    if not max_time_s > 0:
        raise ValueError(f"max_time_s={max_time_s!r} must be > 0 seconds (math.inf: no limit)")
    if not stale_timeout_s > 0:
        raise ValueError(f"stale_timeout_s={stale_timeout_s!r} must be > 0 seconds")
    dt = 1.0 / rate_hz
    frames_late, remainder_s = _split_latency(latency_s, latency_frames, dt)
    sinks = list(sinks)
    for sink in sinks:
        if not isinstance(sink, Sink):
            raise ValueError(f"sinks: {sink!r} is not a Sink; it needs on_step(record) and close()")
    log = RunLog(rate_hz=rate_hz, latency_frames=frames_late,
                 latency_s=frames_late * dt + remainder_s, meta=dict(meta or {}))
    cycles = (itertools.count() if math.isinf(max_time_s)
              else range(math.ceil(max_time_s * rate_hz - 1e-9)))
    loop = _Loop(navigator, plant, dt, frames_late, remainder_s, grab_frames, sinks,
                 stale_timeout_s)
    start = clock()
    with contextlib.ExitStack() as cleanup:
        for sink in sinks:
            cleanup.callback(sink.close)
        halt = getattr(plant, "halt", None)
        if callable(halt):
            cleanup.callback(halt)  # registered last: the robot stops before sinks close
        try:
            log.stop_reason = "time"
            for k in cycles:
                if before_step is not None:
                    before_step(log)
                reason = loop.cycle(k, log)
                if reason is None and stop_when is not None and stop_when(log):
                    reason = "stop_when"
                if reason is not None:
                    log.stop_reason = reason
                    break
        except KeyboardInterrupt:
            _log.info("run interrupted after %d frames", len(log))
            log.stop_reason = "interrupted"
        log.finished = log.stop_reason == "done"
        if loop.driven_since_row:  # log the pose reached after the last command
            log.t.append(len(log.t) * dt)
            log.true.append(_read_pose(plant, "true_pose"))
            log.odometry.append(_read_pose(plant, "odometry_pose"))
            log.command.append(Command.stop())
            log.status.append("end")
            log.timings_ms.append({})
        log.wall_s = clock() - start
    return log


def _split_latency(latency_s: float, latency_frames: int | None, dt: float) -> tuple[int, float]:
    """Return (whole periods, remainder [s]) of the frame-to-command latency."""
    if latency_frames is not None:
        if latency_s != 0.0:
            raise ValueError(
                f"latency_s={latency_s!r} and latency_frames={latency_frames!r}: give one "
                "(latency_frames is latency_s in whole frames)"
            )
        if (isinstance(latency_frames, bool) or latency_frames < 0
                or int(latency_frames) != latency_frames):
            raise ValueError(f"latency_frames={latency_frames!r} must be an integer >= 0")
        return int(latency_frames), 0.0
    if not (math.isfinite(latency_s) and latency_s >= 0):
        raise ValueError(f"latency_s={latency_s!r} must be a finite number of seconds >= 0")
    frames = int(latency_s // dt)
    remainder = latency_s - frames * dt
    if remainder >= dt - _LATENCY_EPS_S:  # a whole period lost to rounding
        frames, remainder = frames + 1, 0.0
    return frames, (remainder if remainder > _LATENCY_EPS_S else 0.0)


def _read_pose(plant: Plant, name: str) -> Pose2D | None:
    """Read a pose member of ``plant``; None when its input is stale."""
    try:
        return getattr(plant, name)
    except (LinkError, OSError) as exc:
        _log.debug("plant.%s is stale: %s", name, exc)
        return None


_BLANK = np.zeros((0, 0, 3), np.uint8)


class _Loop:
    """The per-cycle work of :func:`run`: inputs, navigator, log, sinks, plant."""

    def __init__(self, navigator: Navigator, plant: Plant, dt: float, frames_late: int,
                 remainder_s: float, grab_frames: bool, sinks: list[Sink],
                 stale_timeout_s: float) -> None:
        self.navigator = navigator
        self.plant = plant
        self.dt = dt
        self.remainder_s = remainder_s
        self.grab_frames = grab_frames
        self.sinks = sinks
        self.stale_cycles_max = max(1, math.ceil(stale_timeout_s / dt - 1e-9))
        self.queue: deque[np.ndarray] = deque(maxlen=frames_late + 1)
        self.previous = Command.stop()
        self.stale_cycles = 0
        self.driven_since_row = False

    def take_alerts(self) -> tuple[str, ...]:
        """Return the plant's alerts since the last cycle (``take_alerts()``, if it has one)."""
        take = getattr(self.plant, "take_alerts", None)
        return tuple(take()) if callable(take) else ()

    def _inputs(self) -> tuple[np.ndarray | None, Pose2D | None, str]:
        """(frame, odometry, why stale or "")."""
        try:
            frame = self.plant.camera() if self.grab_frames else _BLANK
        except (LinkError, OSError) as exc:
            return None, _read_pose(self.plant, "odometry_pose"), f"camera: {exc}"
        odometry = _read_pose(self.plant, "odometry_pose")
        if frame is None:
            return None, odometry, "camera: no frame"
        if odometry is None:
            return frame, None, "odometry: no telemetry"
        return frame, odometry, ""

    def cycle(self, k: int, log: RunLog) -> str | None:
        """Run cycle ``k``; return a stop reason when the run ends here."""
        frame, odometry, stale = self._inputs()
        true = _read_pose(self.plant, "true_pose")
        if stale:
            self.stale_cycles += 1
            out = NavigatorOutput(Command.stop(), "stale", info={"stale": stale})
            seen = _BLANK
        else:
            self.stale_cycles = 0
            assert frame is not None and odometry is not None
            self.queue.append(frame)
            seen = self.queue[0]
            out = self.navigator.step(seen, odometry)
        alerts = self.take_alerts()
        if alerts:  # on a copy: the navigator may keep its output and its info dict
            out = copy.copy(out)
            out.info = {**out.info, "alerts": list(alerts)}
        log.t.append(k * self.dt)
        log.true.append(true)
        log.odometry.append(odometry)
        log.command.append(out.command)
        log.status.append(out.status)
        log.timings_ms.append(dict(out.timings_ms))
        self.driven_since_row = False
        record = StepRecord(k, k * self.dt, seen, odometry, true, out)
        for sink in self.sinks:
            sink.on_step(record)
        final = _FINAL_STATUSES.get(out.status)
        if final is not None:
            return final
        if stale:
            # the loop's own decision, made without processing: it stops at once
            self.plant.step(out.command, self.dt)
        elif self.remainder_s > 0.0:
            self.plant.step(self.previous, self.remainder_s)
            self.plant.step(out.command, self.dt - self.remainder_s)
        else:
            self.plant.step(out.command, self.dt)
        self.previous = out.command
        self.driven_since_row = True
        if stale and self.stale_cycles >= self.stale_cycles_max:
            _log.warning("run ended: stale input for %d cycles (%s)", self.stale_cycles, stale)
            return "stale"
        return None


class RouteOdometryNavigator:
    """Drive turn-move segments on odometry alone (dead reckoning; ignores the frame).

    Each segment turns on the spot to the odometric heading the segment asks for, then
    drives straight until the odometric distance is covered, with proportional
    heading correction; ``done`` after the last segment.

    Parameters
    ----------
    segments : sequence of (turn_rad, move_m)
        As produced by :meth:`exanav.robot.sim.world.Route.segments`.
    speed_m_s : float
        Forward speed [m/s].
    turn_rate_rad_s : float
        Turn-on-the-spot rate [rad/s].
    heading_gain : float
        Proportional gain of the heading correction while driving [1/s].
    """

    def __init__(
        self,
        segments: Sequence[tuple[float, float]],
        *,
        speed_m_s: float = 0.3,
        turn_rate_rad_s: float = 0.8,
        heading_gain: float = 2.0,
    ) -> None:
        if not speed_m_s > 0:
            raise ValueError(f"speed_m_s={speed_m_s} must be > 0")
        if not turn_rate_rad_s > 0:
            raise ValueError(f"turn_rate_rad_s={turn_rate_rad_s} must be > 0")
        self.segments = [(float(t), float(m)) for t, m in segments]
        self.speed = speed_m_s
        self.turn_rate = turn_rate_rad_s
        self.gain = heading_gain
        self._k = 0
        self._phase = "start"
        self._target_heading = 0.0
        self._origin: Pose2D | None = None

    def step(self, frame: np.ndarray, odometry: Pose2D) -> NavigatorOutput:
        """Advance the segment state machine and return the command."""
        del frame  # dead reckoning
        if self._phase == "start":
            self._target_heading = odometry.theta
            self._begin_turn(odometry)
        while True:
            if self._k >= len(self.segments):
                return NavigatorOutput(Command.stop(), "done", info={"segment": self._k})
            if self._phase == "turn":
                err = _wrap(self._target_heading - odometry.theta)
                if abs(err) < 0.01:
                    self._phase = "move"
                    self._origin = odometry
                    continue
                w = math.copysign(min(self.turn_rate, max(0.15, 2.0 * abs(err))), err)
                return NavigatorOutput(Command(0.0, w), "turn", info={"segment": self._k})
            assert self._origin is not None
            _, move = self.segments[self._k]
            done_m = math.hypot(odometry.x - self._origin.x, odometry.y - self._origin.y)
            left = move - done_m
            if left <= 0.005:
                self._k += 1
                self._begin_turn(odometry)
                continue
            v = min(self.speed, max(0.05, 1.5 * left))
            err = _wrap(self._target_heading - odometry.theta)
            return NavigatorOutput(Command(v, self.gain * err), "move",
                                   info={"segment": self._k, "left_m": left})

    def _begin_turn(self, odometry: Pose2D) -> None:
        if self._k < len(self.segments):
            self._target_heading = _wrap(self._target_heading + self.segments[self._k][0])
        self._phase = "turn"


def _wrap(a: float) -> float:
    return math.atan2(math.sin(a), math.cos(a))
