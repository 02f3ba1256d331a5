"""The real robot as a plant of :func:`exanav.pipeline.runner.run`: a frame source plus an ExaBot.

:class:`RobotPlant` reads frames from a :class:`~exanav.robot.camera.FrameSource`, integrates
the odometry from the firmware's encoder counts (:class:`exanav.robot.odometry.Odometry`),
sends each command with :meth:`exanav.robot.exabot.ExaBot.set_velocity` and paces the loop
to real time. A missing frame or a failed telemetry request is *stale input* (None),
which the loop turns into a stop; :meth:`RobotPlant.halt` stops the motors when the
run ends.

Faults of real hardware are caught here, where the frames and the telemetry arrive:

- a blind camera: a black or over-exposed frame (:func:`exanav.robot.exposure.exposure_fault`)
  is stale input, not a picture to steer by;
- a frozen camera (a driver handing back its last buffer): a frame identical to the
  previous one while the robot was commanded to move is stale, and so is every identical
  frame after it, until the picture changes. A moving robot's camera never gives the
  same bytes twice (the view changes, and a sensor adds noise), while a robot standing
  still may see a noiseless scene unchanged, so only motion makes a repeat suspicious;
- a person or an object close to the lens: a large share of the frame suddenly unlike
  the frame before (:data:`OCCLUSION_SHARE` of a coarse grid of cells changing by more
  than :data:`OCCLUSION_LEVEL` grey levels in one frame) is reported, not refused: the
  navigators cope with part of the view covered, and a sudden change of light looks
  the same. A moving robot's view drifts by a few cells' worth per frame (in the faults
  experiment's fault-free replay at most 2 % of the cells changed between two frames,
  15 % while the tracks slipped; the pedestrian's arrival changed 38 %);
- a track slipping more than the other (mud, sand, a wet kerb): the odometry turns
  while the camera does not, or the other way round. Between consecutive fresh frames
  the horizontal shift of the upper band of the view (:data:`SLIP_BAND`; distant scene,
  so a turn by ``dyaw`` shifts it by ``focal_px * dyaw`` and driving forward barely
  moves it) is the camera's turn; summed over :data:`SLIP_WINDOW_S` and compared with
  the odometry's turn over the same frames, a disagreement above :data:`SLIP_DEG` is
  reported as ``wheel_slip``, never acted on. Both tracks slipping alike leaves the
  heading right and is not seen (it needs visual translation or an IMU); a band
  without texture, or one that changed too much to match, gives no estimate, and
  frames around stale ones are not compared;
- a board that restarted (power dip, brown-out, a firmware reset): its clock and encoder
  counters start again from zero, which integrated as motion would throw the odometry
  back by the whole distance driven. A telemetry clock that runs backwards re-origins
  the odometry at the pose it had.

:meth:`RobotPlant.take_alerts` says which of these, and which link troubles (failed or
retried requests, frames the board refused as unauthenticated, a watchdog trip), happened
since it was last called; the run loop adds them to each cycle's status.
"""

from __future__ import annotations

import logging
import math
import time
from collections import deque
from collections.abc import Callable

import cv2
import numpy as np

from exanav.robot.camera import FrameSource
from exanav.robot.config import RobotConfig
from exanav.robot.errors import LinkError
from exanav.robot.exabot import ExaBot
from exanav.robot.exposure import exposure_fault
from exanav.robot.odometry import Odometry
from exanav.robot.protocol import Flags, Telemetry
from exanav.robot.types import Command, Pose2D

__all__ = ["ALERTS", "RobotPlant"]

_log = logging.getLogger(__name__)

#: What :meth:`RobotPlant.take_alerts` may report.
ALERTS = ("auth_refused", "board_reset", "camera_black", "camera_frozen",
          "camera_occluded", "camera_overexposed", "link_error", "link_retry",
          "watchdog_tripped", "wheel_slip")

#: The occlusion check's grid (rows, columns) of mean grey cells.
OCCLUSION_CELLS = (6, 8)
#: A cell has changed when its mean grey moved by more than this between two frames.
OCCLUSION_LEVEL = 25.0
#: ``camera_occluded`` when at least this share of the cells changed at once.
OCCLUSION_SHARE = 0.3

#: The slip check uses this upper share of the frame's rows (the distant scene).
SLIP_BAND = 0.4
#: The camera's and the odometry's turns are summed over this much time [s].
SLIP_WINDOW_S = 1.0
#: ``wheel_slip`` when the two sums differ by more than this [deg].
SLIP_DEG = 6.0
#: A band's shift counts only when its phase-correlation peak reaches this (below it
#: the view changed too much between the frames to be one shifted picture).
SLIP_MIN_RESPONSE = 0.2
#: A band whose grey levels vary less than this (standard deviation) has no texture
#: to measure a shift on.
SLIP_MIN_TEXTURE = 4.0

# Telemetry's clock is uint32 milliseconds: a step back by less than half its range is a
# restart, a step back by more is the counter wrapping (every 49.7 days).
_CLOCK_WRAP_MS = 1 << 32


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
    frozen_frames : int
        Frames refused as a frozen camera's repeats.
    board_resets : int
        Restarts of the board seen in its telemetry clock.
    yaw_disagreement_deg : float or None
        The slip check's newest disagreement between the camera's and the odometry's
        turn over the last :data:`SLIP_WINDOW_S` [deg]; None before the first pair of
        fresh frames with an estimate.
    last_telemetry : Telemetry or None
        The board's newest telemetry (battery, sensors, flags), kept for the run's
        displays; None before the first reply.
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
        self.frozen_frames = 0
        self.board_resets = 0
        self.last_telemetry: Telemetry | None = None
        self._alerts: set[str] = set()
        self._last_frame: np.ndarray | None = None
        self._frozen = False
        self._cells: np.ndarray | None = None
        self.yaw_disagreement_deg: float | None = None
        self._band: np.ndarray | None = None
        self._hanning: np.ndarray | None = None
        self._frame_turn: tuple[float | None] | None = None  # set until odometry is read
        self._frame_theta: float | None = None
        self._turns: deque[tuple[float, float, float]] = deque()
        self._slipping = False
        self._moving = False
        self._clock_ms: int | None = None
        self._retries = 0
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
        """Return the next RGB frame, or None when there is no fresh one (stale).

        None when the source has no frame; for a frozen camera's repeats (see the
        module notes), counted in :attr:`frozen_frames` and alerted as
        ``camera_frozen``; and for a black or over-exposed frame
        (:func:`exanav.robot.exposure.exposure_fault`), alerted as ``camera_black`` or
        ``camera_overexposed``.
        """
        self._start()
        frame = self.frames.read()
        if frame is None:
            self._band = self._frame_turn = None
            return None
        exposure = exposure_fault(frame)
        if exposure is not None:
            self._alerts.add(f"camera_{exposure}")
            self._band = self._frame_turn = None
            return None
        last = self._last_frame
        if last is not None and (self._frozen or self._moving) and np.array_equal(frame, last):
            if not self._frozen:
                _log.warning("camera frozen: the same frame again while driving; stopping")
            self._frozen = True
            self.frozen_frames += 1
            self._alerts.add("camera_frozen")
            self._band = self._frame_turn = None
            return None
        self._frozen = False
        self._last_frame = frame.copy()  # a source may reuse its buffer
        grey = cv2.cvtColor(np.ascontiguousarray(frame), cv2.COLOR_RGB2GRAY)
        self._note_occlusion(grey)
        self._note_camera_turn(grey)
        return frame

    def _note_camera_turn(self, grey: np.ndarray) -> None:
        """Measure the camera's turn since the previous fresh frame, for the slip check.

        The turn waits in ``_frame_turn`` for the odometry read of the same cycle.
        """
        if self._frame_turn is not None:
            # the previous frame's odometry was never read: its heading is unknown
            self._frame_theta = None
        rows = max(16, round(grey.shape[0] * SLIP_BAND))
        # at half resolution: a quarter of the cost, and the peak's sub-pixel fit keeps
        # the shift to a fraction of a (half-size) pixel
        small = (max(8, grey.shape[1] // 2), rows // 2)
        band = cv2.resize(grey[:rows], small, interpolation=cv2.INTER_AREA).astype(np.float32)
        textured = float(cv2.meanStdDev(band)[1][0, 0]) >= SLIP_MIN_TEXTURE
        previous, self._band = self._band, (band if textured else None)
        turn: float | None = None
        if textured and previous is not None and previous.shape == band.shape:
            if self._hanning is None or self._hanning.shape != band.shape:
                self._hanning = cv2.createHanningWindow(band.shape[::-1], cv2.CV_32F)
            (dx, _), response = cv2.phaseCorrelate(previous, band, self._hanning)
            if response >= SLIP_MIN_RESPONSE:
                # turning left (yaw up) moves the distant scene right in the image
                half_fov = math.radians(self.config.camera_hfov_deg) / 2
                focal_px = band.shape[1] / 2 / math.tan(half_fov)
                turn = math.atan2(dx, focal_px)
        self._frame_turn = (turn,)

    def _note_odometry_turn(self, theta: float | None) -> None:
        """Pair the odometry's heading with the frame of this cycle; alert ``wheel_slip``."""
        pending, self._frame_turn = self._frame_turn, None
        if theta is None:  # no telemetry: this frame cannot be compared, nor the next
            self._frame_theta = None
            return
        if pending is None:
            return
        previous, self._frame_theta = self._frame_theta, theta
        camera_turn = pending[0]
        if camera_turn is None or previous is None:
            return
        odometry_turn = math.remainder(theta - previous, math.tau)
        now = self.clock()
        self._turns.append((now, camera_turn, odometry_turn))
        while self._turns and self._turns[0][0] <= now - SLIP_WINDOW_S:
            self._turns.popleft()
        camera_sum = sum(c for _, c, _ in self._turns)
        odometry_sum = sum(o for _, _, o in self._turns)
        self.yaw_disagreement_deg = math.degrees(abs(camera_sum - odometry_sum))
        slipping = self.yaw_disagreement_deg > SLIP_DEG
        if slipping:
            self._alerts.add("wheel_slip")
            if not self._slipping:
                _log.warning("wheel slip: over %.1f s the camera turned %.1f deg, the "
                             "odometry %.1f deg", SLIP_WINDOW_S, math.degrees(camera_sum),
                             math.degrees(odometry_sum))
        self._slipping = slipping

    def _note_occlusion(self, grey: np.ndarray) -> None:
        """Alert ``camera_occluded`` when much of the frame changed since the last one."""
        rows, cols = OCCLUSION_CELLS
        cells = cv2.resize(grey, (cols, rows), interpolation=cv2.INTER_AREA).astype(np.float32)
        previous, self._cells = self._cells, cells
        if previous is None:
            return
        share = float(np.mean(np.abs(cells - previous) > OCCLUSION_LEVEL))
        if share >= OCCLUSION_SHARE:
            self._alerts.add("camera_occluded")
            _log.warning("camera: %.0f %% of the view changed at once (something close to "
                         "the lens, or the light)", 100 * share)

    @property
    def odometry_pose(self) -> Pose2D | None:
        """Integrate the telemetry's encoder counts; None when the link fails (stale)."""
        try:
            tel = self.bot.telemetry()
        except LinkError as exc:
            self.link_errors += 1
            self._alerts.add("link_error")
            _log.warning("robot telemetry failed: %s", exc)
            self._note_odometry_turn(None)
            return None
        finally:
            self._note_retries()
        self.last_telemetry = tel
        self._note_flags(tel)
        restarted = self._board_restarted(tel)
        if self._odometry is None or restarted:  # counts start here: keep the pose
            pose = self._odometry.pose if self._odometry is not None else None
            self._odometry = Odometry(self.config, pose=pose,
                                      counts=(tel.left_count, tel.right_count))
            now = self._odometry.pose
        else:
            now = self._odometry.update(tel.left_count, tel.right_count)
        self._note_odometry_turn(now.theta)
        return now

    def _board_restarted(self, tel: Telemetry) -> bool:
        """Return True when the board's clock ran backwards since the last telemetry."""
        previous, self._clock_ms = self._clock_ms, tel.time_ms
        if previous is None or tel.time_ms >= previous:
            return False
        if previous - tel.time_ms > _CLOCK_WRAP_MS // 2:
            return False  # the uint32 clock wrapped
        self.board_resets += 1
        self._alerts.add("board_reset")
        _log.warning("the board restarted (its clock went from %d ms to %d ms): odometry "
                     "continues from the last pose", previous, tel.time_ms)
        return True

    def _note_flags(self, tel: Telemetry) -> None:
        if tel.flags & Flags.AUTH_REFUSED:
            self._alerts.add("auth_refused")
        if tel.flags & Flags.WATCHDOG_TRIPPED and self._moving:
            self._alerts.add("watchdog_tripped")

    def _note_retries(self) -> None:
        stats = getattr(self.bot, "stats", None)
        retries = getattr(stats, "retries", 0)
        if retries > self._retries:
            self._alerts.add("link_retry")
        self._retries = retries

    def take_alerts(self) -> tuple[str, ...]:
        """Return (sorted) and forget the alerts raised since the last call.

        Names from :data:`ALERTS`: ``camera_frozen``, ``camera_black``,
        ``camera_overexposed``, ``camera_occluded`` (much of the view changed at once:
        see the module notes), ``board_reset``, ``link_error`` (a
        request failed), ``link_retry`` (a request needed another attempt),
        ``auth_refused`` (the board refused unauthenticated frames: another sender on
        the link), ``watchdog_tripped`` (the board stopped the motors while commanded
        to move), ``wheel_slip`` (the camera's and the odometry's turns over the last
        second disagree: see the module notes).
        """
        out = tuple(sorted(self._alerts))
        self._alerts.clear()
        return out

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
        self._moving = command.v != 0.0 or command.w != 0.0
        try:
            self.bot.set_velocity(command.v, command.w)
        except LinkError as exc:
            self.link_errors += 1
            self._alerts.add("link_error")
            _log.warning("robot command %s failed: %s", command, exc)
        finally:
            self._note_retries()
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
