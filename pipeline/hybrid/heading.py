"""The path's heading at an edge's end: the reference of the turn into the next open area.

A node's first landmark segment starts with a turn ``alpha`` on the spot (Algorithm 5),
taught as the odometric heading change from the moment the node began. After an edge,
that moment is the hand-over from path following, and in its last metre the follower may
already be steering towards the open area's middle (the region widens into the area), by
a different amount in the teach and in each replay. A turn taught from a swerved heading
and replayed from an unswerved one faces a view the map does not hold. The median heading
over the edge's last metres is the path's own direction in both runs, so the teach
measures ``alpha`` from it and the replay turns from it.
"""

from __future__ import annotations

import math
from collections import deque

import numpy as np

from exanav.robot.types import Pose2D

__all__ = ["ENTRY_WINDOW_M", "PathHeading"]

#: Metres of path following, before the hand-over, whose headings give the path's
#: direction: several times the last metre in which the follower can turn into the area.
ENTRY_WINDOW_M = 5.0


class PathHeading:
    """The median odometric heading over the last ``window_m`` metres driven.

    Parameters
    ----------
    window_m : float
        Metres of travel kept (> 0).
    """

    def __init__(self, window_m: float = ENTRY_WINDOW_M) -> None:
        if not (math.isfinite(window_m) and window_m > 0):
            raise ValueError(f"window_m={window_m!r} must be a number of metres > 0")
        self.window_m = float(window_m)
        self._samples: deque[tuple[float, float]] = deque()  # (distance driven, heading)
        self._driven = 0.0
        self._last: Pose2D | None = None

    def add(self, odometry: Pose2D) -> None:
        """Add the pose of one frame; a frame that has not moved adds nothing."""
        if self._last is not None:
            step = math.hypot(odometry.x - self._last.x, odometry.y - self._last.y)
            if step <= 0.0:
                return
            self._driven += step
            self._samples.append((self._driven, float(odometry.theta)))
            while self._samples and self._samples[0][0] < self._driven - self.window_m:
                self._samples.popleft()
        self._last = odometry

    def heading(self) -> float | None:
        """Return the median heading [rad] in (-pi, pi], or None before the robot moved."""
        if not self._samples:
            return None
        thetas = np.array([t for _, t in self._samples])
        ref = thetas[-1]
        # headings as offsets from the last one: the median does not cross the +-pi seam
        offsets = np.arctan2(np.sin(thetas - ref), np.cos(thetas - ref))
        h = ref + float(np.median(offsets))
        return math.atan2(math.sin(h), math.cos(h))
