"""The one navigator interface every mode implements (docs/ARCHITECTURE.md).

A navigator turns a camera frame and the current odometry pose into a velocity command.
The path follower (ch. 4), the landmark replayer (ch. 5), the teacher and the hybrid
navigator (ch. 7) all implement :class:`Navigator`, so the same runner drives them on a
real robot, a recording or the simulator.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Protocol, runtime_checkable

import numpy as np

from exanav.robot.types import Command, Pose2D

__all__ = ["Command", "Navigator", "NavigatorOutput", "Pose2D"]


@dataclass
class NavigatorOutput:
    """What a navigator returns for one frame.

    Attributes
    ----------
    command : Command
        The velocity command to send (REP-103).
    status : str
        A short machine-readable state, e.g. ``"ok"``, ``"no_path"``, ``"lost"``, ``"done"``.
    timings_ms : dict of str to float
        Per-stage wall time of this step.
    info : dict
        Mode-specific details (horizon row, histogram, matches, ...).
    """

    command: Command
    status: str = "ok"
    timings_ms: dict[str, float] = field(default_factory=dict)
    info: dict[str, Any] = field(default_factory=dict)

    @property
    def done(self) -> bool:
        """True once the navigator has finished its route."""
        return self.status == "done"


@runtime_checkable
class Navigator(Protocol):
    """Anything that steers from a frame and an odometry pose."""

    def step(self, frame: np.ndarray, odometry: Pose2D) -> NavigatorOutput:
        """Process one RGB frame (H, W, 3) uint8 with the robot's odometric pose."""
        ...
