"""Faults injected into a closed loop: camera, wheels, pose and the link, on a schedule.

Each injector sits where the fault happens on a real robot, so the product code above it
meets the fault as it would in the field:

- :class:`FaultyFrames` is a frame source (:class:`exanav.robot.camera.FrameSource`) that drops
  frames, freezes (hands back the same frame), blanks, over-exposes and occludes them;
- :class:`FaultyTransport` is a link (:class:`exanav.robot.link.Transport`) that flips bits at a
  bit error rate, goes silent for an outage and carries a hostile sender's frames;
- :class:`FaultyPlant` wraps any run-loop plant and, through the simulator, makes the
  tracks slip (:meth:`exanav.robot.sim.Simulation.set_slip`) or carries the robot away
  (:meth:`exanav.robot.sim.Simulation.carry`);
- :class:`LinkedSimulation` is the simulator driven as a real robot: its wheels belong to
  the firmware emulator (:class:`exanav.robot.firmware.FirmwareEmulator`), served over a pty to
  an :class:`exanav.robot.exabot.ExaBot` driver inside a :class:`exanav.robot.plant.RobotPlant`,
  with the rendered camera as its frame source. :meth:`LinkedSimulation.reset_board` restarts
  the board mid-run.

Every schedule is in the plant's time (the simulator's clock, injected as ``clock``) and
every random choice comes from a seed. The injectors keep what ground truth needs:
:attr:`FaultyFrames.lost` and :attr:`FaultyTransport.lost` are the intervals in which
fresh input was withheld, and :attr:`LinkedSimulation.wheels` samples, every PID period,
whether the board's wheels were commanded to turn.
"""

from __future__ import annotations

import logging
import math
import os
import tty
from collections.abc import Callable
from dataclasses import dataclass, replace
from typing import Any

import numpy as np
import serial

from exanav.robot.camera import FrameSource
from exanav.robot.config import RobotConfig
from exanav.robot.exabot import ExaBot
from exanav.robot.firmware import FirmwareEmulator, FirmwareServer
from exanav.robot.link import FdTransport, Transport
from exanav.robot.plant import RobotPlant
from exanav.robot.protocol import SetWheelSpeeds, Telemetry, encode
from exanav.robot.signing import Role, Signing
from exanav.robot.types import Command, Pose2D

__all__ = [
    "FaultyFrames",
    "FaultyPlant",
    "FaultyTransport",
    "LinkedSimulation",
    "SimulatedCamera",
    "Window",
]

_log = logging.getLogger(__name__)

Clock = Callable[[], float]


@dataclass(frozen=True)
class Window:
    """A span of plant time ``[start_s, start_s + duration_s)`` [s]."""

    start_s: float
    duration_s: float

    def __post_init__(self) -> None:
        """Validate; the message names the field and the fix."""
        if not (math.isfinite(self.start_s) and self.start_s >= 0):
            raise ValueError(f"start_s={self.start_s!r} must be a time >= 0 [s]")
        if not (math.isfinite(self.duration_s) and self.duration_s > 0):
            raise ValueError(f"duration_s={self.duration_s!r} must be a duration > 0 [s]")

    @property
    def end_s(self) -> float:
        """The first time after the window [s]."""
        return self.start_s + self.duration_s

    def __contains__(self, t: float) -> bool:
        return self.start_s <= t < self.end_s


class _LostInput:
    """Intervals of plant time in which fresh input was withheld."""

    def __init__(self) -> None:
        self.intervals: list[tuple[float, float]] = []
        self._since: float | None = None

    def withheld(self, t: float) -> None:
        if self._since is None:
            self._since = t

    def fresh(self, t: float) -> None:
        if self._since is not None:
            self.intervals.append((self._since, t))
            self._since = None

    def until(self, t: float) -> list[tuple[float, float]]:
        """Return the intervals, an open one closed at ``t``."""
        tail = [] if self._since is None else [(self._since, max(t, self._since))]
        return [*self.intervals, *tail]


# ----------------------------------------------------------------------------- camera
class SimulatedCamera:
    """The simulator's rendered camera as a :class:`~exanav.robot.camera.FrameSource`."""

    def __init__(self, sim: Any) -> None:
        self.sim = sim

    def read(self) -> np.ndarray:
        """Render the frame at the true pose."""
        return self.sim.camera()

    def close(self) -> None:
        """Nothing to release."""


class FaultyFrames:
    """A frame source that drops, freezes, blanks, over-exposes or occludes frames.

    Parameters
    ----------
    source : FrameSource
        The camera; it is read every time, also for a frame that is then dropped (the
        sensor still exposes it).
    clock : callable
        ``clock() -> s``, the plant's time, against which the windows are read.
    drop : float
        Probability in [0, 1] that a frame is lost (``read`` gives None).
    freeze : Window, optional
        The camera hands back the last frame it gave before the window, unchanged.
    black, overexpose : Window, optional
        Frames are black, or saturated towards white (the sensor's gain stuck high).
    occlude : Window, optional
        A pedestrian close to the lens covers the left half of the view.
    seed : int
        Seeds the drops and the occluder's texture.

    Attributes
    ----------
    lost : list of (start_s, end_s)
        Where no usable frame was given (dropped, frozen, black or over-exposed), up to
        the next usable one.
    dropped, frozen, altered : int
        Frames dropped, repeated by the freeze, and blanked, saturated or occluded.
    """

    def __init__(self, source: FrameSource, clock: Clock, *, drop: float = 0.0,
                 freeze: Window | None = None, black: Window | None = None,
                 overexpose: Window | None = None, occlude: Window | None = None,
                 seed: int = 0) -> None:
        if not 0.0 <= drop <= 1.0:
            raise ValueError(f"drop={drop!r} must be a probability in [0, 1]")
        self.source, self.clock, self.drop = source, clock, float(drop)
        self.freeze, self.black, self.overexpose, self.occlude = freeze, black, overexpose, occlude
        self._rng = np.random.default_rng([seed, 0xF4A])
        self._held: np.ndarray | None = None
        self._last: np.ndarray | None = None
        self._occluder: np.ndarray | None = None
        self._lost = _LostInput()
        self.dropped = self.frozen = self.altered = 0

    @property
    def lost(self) -> list[tuple[float, float]]:
        """Intervals in which fresh frames were withheld [s]."""
        return self._lost.until(self.clock())

    def read(self) -> np.ndarray | None:
        """Return the next frame with the faults active now applied, or None (dropped)."""
        t = self.clock()
        frame = self.source.read()
        if frame is None:
            return None
        if self.freeze is not None and t in self.freeze and self._last is not None:
            if self._held is None:
                self._held = self._last
            self.frozen += 1
            self._lost.withheld(t)
            return self._held.copy()
        self._held = None
        if self.drop and self._rng.random() < self.drop:
            self.dropped += 1
            self._lost.withheld(t)
            return None
        blind = self._blind(frame, t)
        if blind is not None:
            self.altered += 1
            self._lost.withheld(t)
            self._last = blind
            return blind
        self._lost.fresh(t)
        frame = self._occluded(frame, t)
        self._last = frame
        return frame

    def _blind(self, frame: np.ndarray, t: float) -> np.ndarray | None:
        """Return the black or over-exposed frame due at ``t``, else None."""
        if self.black is not None and t in self.black:
            return np.zeros_like(frame)
        if self.overexpose is not None and t in self.overexpose:
            return np.clip(frame.astype(np.float32) * 6.0 + 96.0, 0, 255).astype(np.uint8)
        return None

    def _occluded(self, frame: np.ndarray, t: float) -> np.ndarray:
        if self.occlude is not None and t in self.occlude:
            self.altered += 1
            out = frame.copy()
            half = frame.shape[1] // 2
            out[:, :half] = self._person(frame.shape[0], half)
            return out
        return frame

    def _person(self, height: int, width: int) -> np.ndarray:
        """Return a dark coat seen from very close: a textured block, the same every frame."""
        if self._occluder is None or self._occluder.shape[:2] != (height, width):
            coat = np.array([52.0, 46.0, 64.0])
            weave = self._rng.normal(0.0, 9.0, (height, width, 1))
            folds = 14.0 * np.sin(np.arange(width) / 7.0)[None, :, None]
            self._occluder = np.clip(coat + weave + folds, 0, 255).astype(np.uint8)
        return self._occluder

    def close(self) -> None:
        """Close the source."""
        self.source.close()


# ------------------------------------------------------------------------------- link
class FaultyTransport:
    """A link that corrupts bits, goes silent for an outage and carries a hostile sender.

    It wraps the board's end of the link, so both directions pass through it.

    Parameters
    ----------
    inner : Transport
        The board's end of the real link.
    clock : callable
        ``clock() -> s``, the plant's time, against which the windows are read.
    bit_error_rate : float
        Probability in [0, 1) that each bit is flipped, in both directions.
    outage : Window, optional
        Nothing passes in either direction.
    hostile : Window, optional
        A second sender on the link: at each new plant time in the window, just before
        the host's first frame of that time, one ``SetWheelSpeeds(20, 20)`` frame reaches
        the board, alternately unsigned and signed with a key that is not the link's.
    seed : int
        Seeds the bit errors and the hostile sender's key.

    Attributes
    ----------
    lost : list of (start_s, end_s)
        The outage, as it happened (empty before it starts).
    flipped_bits, dropped_bytes, hostile_frames : int
        What the faults did.
    """

    def __init__(self, inner: Transport, clock: Clock, *, bit_error_rate: float = 0.0,
                 outage: Window | None = None, hostile: Window | None = None,
                 seed: int = 0) -> None:
        if not 0.0 <= bit_error_rate < 1.0:
            raise ValueError(f"bit_error_rate={bit_error_rate!r} must be in [0, 1)")
        self.inner, self.clock = inner, clock
        self.bit_error_rate = float(bit_error_rate)
        self.outage, self.hostile = outage, hostile
        rng = np.random.default_rng([seed, 0x11E])
        self._rng = rng
        self._forger = Signing(rng.bytes(32), Role.CONTROLLER)
        self._hostile_at: float | None = None
        self._outage_seen: tuple[float, float] | None = None
        self.flipped_bits = self.dropped_bytes = self.hostile_frames = 0

    @property
    def lost(self) -> list[tuple[float, float]]:
        """The outage as it happened: from its start to the first time after it [s]."""
        return [] if self._outage_seen is None else [self._outage_seen]

    def _silent(self) -> bool:
        t = self.clock()
        if self.outage is None or t not in self.outage:
            return False
        if self._outage_seen is None:
            self._outage_seen = (self.outage.start_s, self.outage.end_s)
        return True

    def _corrupt(self, data: bytes) -> bytes:
        if not self.bit_error_rate or not data:
            return data
        n_bits = 8 * len(data)
        flips = int(self._rng.binomial(n_bits, self.bit_error_rate))
        if not flips:
            return data
        buf = bytearray(data)
        for bit in self._rng.choice(n_bits, size=flips, replace=False):
            buf[bit // 8] ^= 1 << (bit % 8)
        self.flipped_bits += flips
        return bytes(buf)

    def _hostile_frame(self) -> bytes:
        t = self.clock()
        if self.hostile is None or t not in self.hostile or t == self._hostile_at:
            return b""
        self._hostile_at = t
        self.hostile_frames += 1
        message = SetWheelSpeeds(20.0, 20.0, seq=self.hostile_frames & 0xFFFF)
        return encode(message, self._forger if self.hostile_frames % 2 else None)

    def read(self, size: int = 4096) -> bytes:
        """Return what the board receives: the host's bytes (faulted), a hostile frame first."""
        data = self.inner.read(size)
        if self._silent():
            self.dropped_bytes += len(data)
            return b""
        if not data:
            return b""
        # the host writes whole frames, so a read that brings its bytes starts with a frame
        return self._hostile_frame() + self._corrupt(data)

    def write(self, data: bytes) -> int:
        """Send the board's reply towards the host (faulted, or lost in an outage)."""
        if self._silent():
            self.dropped_bytes += len(data)
            return len(data)
        return self.inner.write(self._corrupt(data)) or len(data)

    def close(self) -> None:
        """Close the inner transport."""
        self.inner.close()


# ------------------------------------------------------------------------------ plant
class FaultyPlant:
    """Wrap a plant and, through the simulator, make the tracks slip or carry the robot.

    Parameters
    ----------
    plant : Plant
        Any run-loop plant; every member is passed through.
    sim : exanav.robot.sim.Simulation
        The simulator behind it (``set_slip``, ``carry``, ``true_pose``, ``time_s``).
    slip : (Window, left, right), optional
        A slip burst: in the window a fraction ``left`` / ``right`` of each track's travel
        is lost (:meth:`exanav.robot.sim.Simulation.set_slip`).
    kidnap : (time_s, right_m), optional
        At ``time_s`` the robot is lifted and put down ``right_m`` to its right
        (negative: left), stopped; its odometry does not see it.

    Attributes
    ----------
    kidnapped_at : Pose2D or None
        Where the robot was put down.
    """

    def __init__(self, plant: Any, sim: Any, *, slip: tuple[Window, float, float] | None = None,
                 kidnap: tuple[float, float] | None = None) -> None:
        self.plant, self.sim, self.slip, self.kidnap = plant, sim, slip, kidnap
        self.kidnapped_at: Pose2D | None = None

    def camera(self) -> np.ndarray | None:
        """Return the wrapped plant's frame."""
        return self.plant.camera()

    @property
    def odometry_pose(self) -> Pose2D | None:
        """The wrapped plant's odometry."""
        return self.plant.odometry_pose

    @property
    def true_pose(self) -> Pose2D | None:
        """The wrapped plant's ground truth."""
        return self.plant.true_pose

    def step(self, command: Command, dt: float) -> Any:
        """Apply the faults due now, then step the wrapped plant."""
        t = self.sim.time_s
        if self.slip is not None:
            window, left, right = self.slip
            self.sim.set_slip(*((left, right) if t in window else (0.0, 0.0)))
        if self.kidnap is not None and self.kidnapped_at is None and t >= self.kidnap[0]:
            from exanav.robot.sim.offset import pose_right_of

            self.kidnapped_at = pose_right_of(self.sim.true_pose, self.kidnap[1])
            _log.info("kidnap: robot carried to %s", self.kidnapped_at)
            self.sim.carry(self.kidnapped_at)
        return self.plant.step(command, dt)

    def halt(self) -> None:
        """Halt the wrapped plant, when it can."""
        halt = getattr(self.plant, "halt", None)
        if callable(halt):
            halt()

    def take_alerts(self) -> tuple[str, ...]:
        """Return the wrapped plant's alerts (none for a plant without them)."""
        take = getattr(self.plant, "take_alerts", None)
        return tuple(take()) if callable(take) else ()


class _RestartedBoard(FirmwareEmulator):
    """The board after a restart: its clock and encoder counters start again from zero.

    The drive train (the simulator's wheels) keeps its physical state, so the counters
    are reported from where they stood at the restart.
    """

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        super().__init__(*args, **kwargs)
        self._origin = self.drive.encoder_counts

    def telemetry(self, *, seq: int = 0) -> Telemetry:
        """Return the telemetry, its counters from the restart."""
        with self.lock:
            tel = super().telemetry(seq=seq)
            left, right = self._origin

            def int32(v: int) -> int:
                return (v + (1 << 31)) % (1 << 32) - (1 << 31)

            return replace(tel, left_count=int32(tel.left_count - left),
                           right_count=int32(tel.right_count - right))


class LinkedSimulation:
    """The simulator as a real robot: camera frames, and wheels behind a serial link.

    The firmware emulator owns the simulator's drive train (``sim.attach_firmware``) and
    is served on a pty by a :class:`~exanav.robot.firmware.FirmwareServer` thread; a signed
    :class:`~exanav.robot.exabot.ExaBot` on the other end is the driver of a
    :class:`~exanav.robot.plant.RobotPlant`, whose frames are the rendered camera and whose
    clock is the simulator's: its ``sleep`` advances the simulation (and so the board)
    one PID period at a time. Nothing depends on the wall clock except the driver's
    reply timeouts.

    Parameters
    ----------
    sim : exanav.robot.sim.Simulation
        A simulation without firmware attached.
    key : bytes
        The link's 32-byte signing key (both ends).
    frames : callable, optional
        ``frames(source) -> FrameSource``: wraps the rendered camera (a
        :class:`FaultyFrames`).
    link : callable, optional
        ``link(transport) -> Transport``: wraps the board's end of the pty (a
        :class:`FaultyTransport`).
    timeout_s, retries : float, int
        The driver's reply timeout [s, wall clock] and retries.

    Attributes
    ----------
    wheels : list of (time_s, turning)
        After every PID period: whether the board's wheel setpoints were non-zero.
    robot : RobotPlant
        The plant the loop talks to (alerts, link error counts).
    board : FirmwareEmulator
        The board now (a new one after :meth:`reset_board`).
    """

    def __init__(self, sim: Any, key: bytes, *,
                 frames: Callable[[FrameSource], FrameSource] | None = None,
                 link: Callable[[Transport], Transport] | None = None,
                 timeout_s: float = 0.25, retries: int = 2) -> None:
        self.sim, self.key = sim, key
        self.config: RobotConfig = sim.config
        self.board = FirmwareEmulator(self.config, drive=sim.drive, key=key)
        sim.attach_firmware(self.board)
        master, self._slave = os.openpty()
        tty.setraw(self._slave)
        board_end: Transport = FdTransport(master)
        self.link = link(board_end) if link is not None else board_end
        self.server = FirmwareServer(self.board, self.link).start()
        port = serial.serial_for_url(os.ttyname(self._slave), baudrate=115200, timeout=0.01)
        bot = ExaBot(port, config=self.config, heartbeat_s=None, timeout_s=timeout_s,
                     retries=retries, key=key)
        source: FrameSource = SimulatedCamera(sim)
        self.frames = frames(source) if frames is not None else source
        self.wheels: list[tuple[float, bool]] = []
        self.robot = RobotPlant(self.frames, bot, self.config, clock=lambda: sim.time_s,
                                sleep=self._advance)
        self._closed = False

    def _advance(self, seconds: float) -> None:
        """Run the simulation (and the board) for ``seconds``: the plant's sleep."""
        period = self.config.pid_period_s
        left = seconds
        while left > 1e-12:
            chunk = min(period, left)
            self.sim.step(None, chunk)
            self.wheels.append((self.sim.time_s, self.sim.drive.pulse_rates != (0.0, 0.0)))
            left -= chunk

    def reset_board(self) -> None:
        """Restart the board now: motors off, its clock and counters from zero.

        The watchdog, the PIDs and the signing replay guard start afresh, as after a
        power dip; the host is not told.
        """
        self.sim.drive.brake()
        board = _RestartedBoard(self.config, drive=self.sim.drive, key=self.key)
        self.sim.attach_firmware(board)
        self.server.emulator = board
        self.board = board
        _log.info("board restarted at t=%.2f s", self.sim.time_s)

    # Plant protocol ----------------------------------------------------------------
    def camera(self) -> np.ndarray | None:
        """Return the robot plant's frame (None: stale)."""
        return self.robot.camera()

    @property
    def odometry_pose(self) -> Pose2D | None:
        """Odometry from the board's telemetry (None: stale)."""
        return self.robot.odometry_pose

    @property
    def true_pose(self) -> Pose2D:
        """The simulator's ground truth."""
        return self.sim.true_pose

    def step(self, command: Command, dt: float) -> None:
        """Send ``command`` over the link and run the simulation for ``dt``."""
        self.robot.step(command, dt)

    def halt(self) -> None:
        """Stop the motors over the link (best effort)."""
        self.robot.halt()

    def take_alerts(self) -> tuple[str, ...]:
        """Return the robot plant's alerts since the last call."""
        return self.robot.take_alerts()

    def close(self) -> None:
        """Stop the robot, close the driver, the frames, the server and the pty (once)."""
        if self._closed:
            return
        self._closed = True
        try:
            self.robot.close()
        finally:
            self.server.stop()
            os.close(self._slave)

    def __enter__(self) -> LinkedSimulation:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
