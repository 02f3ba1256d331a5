"""The real robot as a plant of :func:`pipeline.runner.run`: a frame source plus an ExaBot.

:class:`RobotPlant` reads frames from a :class:`~robot.camera.FrameSource`, integrates
the odometry from the firmware's encoder counts (:class:`robot.odometry.Odometry`),
sends each command with :meth:`robot.exabot.ExaBot.set_velocity` and paces the loop
to real time. A missing frame or a failed telemetry request is *stale input* (None),
which the loop turns into a stop; :meth:`RobotPlant.halt` stops the motors when the
run ends.
"""

from __future__ import annotations

import logging
import math
import time
from collections.abc import Callable

import numpy as np

from robot.camera import FrameSource
from robot.config import RobotConfig
from robot.errors import LinkError
from robot.exabot import ExaBot
from robot.odometry import Odometry
from robot.types import Command, Pose2D

__all__ = ["RobotPlant"]

_log = logging.getLogger(__name__)


class RobotPlant:
    """A camera and an ExaBot link, stepped in real time.

    Parameters
    ----------
    frames : FrameSource
        Gives RGB frames (camera, video, image folder); the plant owns it.
    bot : ExaBot
        An open driver; the plant owns it.
    config : RobotConfig, optional
        Kinematics for the odometry (default: the driver's ``config``).
    clock : callable
        ``clock() -> seconds``, monotonic (pacing and :attr:`time_s`).
    sleep : callable
        ``sleep(seconds)``, waits on ``clock``'s time (injected in tests).

    Attributes
    ----------
    link_errors : int
        Commands and telemetry requests that failed on the link.
    """

    def __init__(
        self,
        frames: FrameSource,
        bot: ExaBot,
        config: RobotConfig | None = None,
        *,
        clock: Callable[[], float] = time.monotonic,
        sleep: Callable[[float], None] = time.sleep,
    ) -> None:
        if not isinstance(frames, FrameSource):
            raise ValueError(f"frames={frames!r} must be a frame source with read() and close()")
        if not callable(clock) or not callable(sleep):
            raise ValueError("clock and sleep must be callables (time.monotonic, time.sleep)")
        self.frames = frames
        self.bot = bot
        self.config = config or getattr(bot, "config", None) or RobotConfig()
        self.clock = clock
        self.sleep = sleep
        self.link_errors = 0
        self._odometry: Odometry | None = None
        self._t0: float | None = None
        self._next: float | None = None
        self._closed = False

    @classmethod
    def open(
        cls,
        url: str,
        frames: FrameSource,
        config: RobotConfig | None = None,
        *,
        clock: Callable[[], float] = time.monotonic,
        sleep: Callable[[float], None] = time.sleep,
        **driver_options: object,
    ) -> RobotPlant:
        """Open the ExaBot at ``url`` (:meth:`ExaBot.open`) and return the plant.

        ``driver_options`` go to the driver (``timeout_s``, ``heartbeat_s``, ...). The
        frame source is closed if the link cannot be opened.
        """
        try:
            bot = ExaBot.open(url, config=config, **driver_options)
        except BaseException:
            frames.close()
            raise
        return cls(frames, bot, config, clock=clock, sleep=sleep)

    def _start(self) -> None:
        if self._t0 is None:
            self._t0 = self._next = self.clock()

    @property
    def time_s(self) -> float:
        """Seconds since the first frame or command, on ``clock``."""
        self._start()
        assert self._t0 is not None
        return self.clock() - self._t0

    # Plant protocol ----------------------------------------------------------------
    def camera(self) -> np.ndarray | None:
        """Return the next RGB frame, or None when the source has none (stale)."""
        self._start()
        return self.frames.read()

    @property
    def odometry_pose(self) -> Pose2D | None:
        """Integrate the telemetry's encoder counts; None when the link fails (stale)."""
        try:
            tel = self.bot.telemetry()
        except LinkError as exc:
            self.link_errors += 1
            _log.warning("robot telemetry failed: %s", exc)
            return None
        if self._odometry is None:  # the first counts are the origin
            self._odometry = Odometry(self.config, counts=(tel.left_count, tel.right_count))
            return self._odometry.pose
        return self._odometry.update(tel.left_count, tel.right_count)

    @property
    def true_pose(self) -> Pose2D | None:
        """Unknown on a real robot: None."""
        return None

    def step(self, command: Command, dt: float) -> None:
        """Send ``command`` and wait until ``dt`` seconds after the previous period.

        A link failure is logged and counted, not raised: the next telemetry request
        fails too and the loop stops the robot as stale input. If the loop is late the
        schedule restarts from now instead of hurrying.
        """
        if not (math.isfinite(dt) and dt >= 0):
            raise ValueError(f"dt={dt!r} must be a finite number of seconds >= 0")
        self._start()
        try:
            self.bot.set_velocity(command.v, command.w)
        except LinkError as exc:
            self.link_errors += 1
            _log.warning("robot command %s failed: %s", command, exc)
        assert self._next is not None
        self._next += dt
        delay = self._next - self.clock()
        if delay > 0:
            self.sleep(delay)
        else:
            self._next = self.clock()

    def halt(self) -> None:
        """Stop the motors (best effort: a dead link is logged; the firmware watchdog stops)."""
        try:
            self.bot.stop()
        except LinkError as exc:
            self.link_errors += 1
            _log.warning("robot stop failed (the firmware watchdog stops the motors): %s", exc)

    def close(self) -> None:
        """Stop the robot, close the link and the frame source (once)."""
        if self._closed:
            return
        self._closed = True
        try:
            self.halt()
        finally:
            try:
                self.bot.close()
            finally:
                self.frames.close()

    def __enter__(self) -> RobotPlant:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
