"""Offline replay: a recording played as a plant of :func:`exanav.pipeline.runner.run`.

:class:`RecordingPlant` gives the loop the recorded frames and odometry in recorded
time: its clock starts at the first frame and advances by each ``step``'s ``dt``.
Replay is *open loop*: the commands a navigator sends are kept in
:attr:`RecordingPlant.commands` (and in a new recording with ``--record``) but move
nothing, so the frames and poses are those of the recorded drive whatever the
navigator decides. It answers how a method, or a setting, would have decided on the
same data, not where the robot would have gone.
"""

from __future__ import annotations

import bisect
import logging
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from exanav.pipeline.recording.channels import Topics
from exanav.pipeline.recording.reader import Recording, RecordingError, read_recording
from exanav.robot.types import Command, Pose2D

__all__ = ["RecordingPlant"]

_log = logging.getLogger(__name__)

_NS = 1_000_000_000


class RecordingPlant:
    """Play a :class:`~exanav.pipeline.recording.reader.Recording` as a plant, open loop.

    Parameters
    ----------
    recording : Recording
        Frames (at least one) and odometry (at least one pose).
    tolerance_s : float
        A sample stamped up to this long after the plant's time counts as already there
        (absorbs the nanosecond rounding of stamps) [s].
    odometry_max_age_s : float
        Odometry older than this is stale (None), as lost telemetry is [s].

    Attributes
    ----------
    commands : list of (float, Command)
        Every command sent with :meth:`step`, with the plant time it was sent at [s].
    skipped_frames : int
        Frames never given because the loop ran slower than the recording.
    bad_frames : int
        Frames that could not be decoded (given as stale input).

    Notes
    -----
    ``camera()`` returns the newest frame stamped at or before the plant's time, once:
    a later call before the next frame's time returns None (no fresh frame), so a
    cycle that was stale when recorded is stale again. ``odometry_pose`` is the newest
    pose at or before the plant's time. ``true_pose`` is the ground truth the status
    channel carries (recordings of the simulator), else None. :attr:`finished` turns
    True once the plant's time has passed the last frame.
    """

    def __init__(self, recording: Recording, *, tolerance_s: float = 1e-3,
                 odometry_max_age_s: float = 0.5) -> None:
        if not recording.frames:
            raise RecordingError(f"{recording.path}: no frames to play")
        if not recording.odometry:
            found = ", ".join(sorted(recording.topics_found))
            raise RecordingError(f"{recording.path}: no odometry (nav_msgs/msg/Odometry) to play "
                                 f"(topics: {found}); name it with --topic odom=NAME")
        if not (tolerance_s >= 0 and odometry_max_age_s > 0):
            raise ValueError(f"tolerance_s={tolerance_s!r} must be >= 0 and "
                             f"odometry_max_age_s={odometry_max_age_s!r} > 0 seconds")
        self.recording = recording
        self.tolerance_ns = round(tolerance_s * _NS)
        self.odometry_max_age_ns = round(odometry_max_age_s * _NS)
        self.commands: list[tuple[float, Command]] = []
        self.skipped_frames = 0
        self.bad_frames = 0
        self._t0 = recording.start_ns
        self._now = recording.start_ns
        self._frame_times = [f.t_ns for f in recording.frames]
        self._odometry_times = [t for t, _ in recording.odometry]
        self._true = [(t, s["true"]) for t, s in recording.statuses
                      if isinstance(s.get("true"), dict)]
        self._true_times = [t for t, _ in self._true]
        self._given = -1  # index of the last frame returned
        self._period_checked = False

    @classmethod
    def open(cls, path: str | Path, topics: Topics | None = None, **options: float
             ) -> RecordingPlant:
        """Read the recording at ``path`` (:func:`read_recording`) and return its player."""
        return cls(read_recording(path, topics), **options)

    @property
    def time_s(self) -> float:
        """Recorded time since the first frame [s]."""
        return (self._now - self._t0) / _NS

    @property
    def finished(self) -> bool:
        """True once the plant's time is past the last frame: nothing more to play."""
        return self._now > self.recording.end_ns + self.tolerance_ns

    def _newest(self, times: Sequence[int]) -> int:
        """Index of the newest sample at or before now (-1: none yet)."""
        return bisect.bisect_right(times, self._now + self.tolerance_ns) - 1

    # Plant protocol ----------------------------------------------------------------
    def camera(self) -> np.ndarray | None:
        """Return the newest frame not given before, or None (no fresh frame: stale)."""
        k = self._newest(self._frame_times)
        if k <= self._given:
            return None
        self.skipped_frames += k - self._given - 1
        self._given = k
        try:
            return self.recording.frames[k].decode()
        except ValueError as exc:
            self.bad_frames += 1
            _log.warning("%s: frame %d skipped: %s", self.recording.path, k, exc)
            return None

    @property
    def odometry_pose(self) -> Pose2D | None:
        """The newest recorded pose, or None before the first or when it is too old."""
        k = self._newest(self._odometry_times)
        if k < 0 or self._now - self._odometry_times[k] > self.odometry_max_age_ns:
            return None
        return self.recording.odometry[k][1]

    @property
    def true_pose(self) -> Pose2D | None:
        """Recorded ground truth (the simulator's), or None."""
        k = self._newest(self._true_times)
        if k < 0:
            return None
        p = self._true[k][1]
        try:
            return Pose2D(float(p["x"]), float(p["y"]), float(p["theta"]))
        except (KeyError, TypeError, ValueError):
            return None

    def step(self, command: Command, dt: float) -> None:
        """Keep ``command`` in :attr:`commands` and advance the plant's time by ``dt`` [s]."""
        if not dt >= 0:
            raise ValueError(f"dt={dt!r} must be >= 0 seconds")
        if not self._period_checked and dt > 0:
            self._check_period(dt)
        self.commands.append((self.time_s, command))
        self._now += round(dt * _NS)

    def _check_period(self, dt: float) -> None:
        self._period_checked = True
        period = self.recording.frame_period_s()
        if period is not None and abs(dt - period) > 0.1 * period:
            _log.warning("%s has a frame every %.3f s but the loop runs every %.3f s: frames "
                         "are skipped or cycles stale; run at %.3f Hz to see every frame",
                         self.recording.path, period, dt, 1.0 / period)

    def halt(self) -> None:
        """Nothing moves: an offline replay has no motors to stop."""

    def close(self) -> None:
        """Nothing is held open: the recording was read when the plant was made."""
