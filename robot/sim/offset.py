"""Start poses moved sideways from a world's start (replays from beside the taught path)."""

from __future__ import annotations

import math

from exanav.robot.types import Pose2D

__all__ = ["pose_right_of"]


def pose_right_of(pose: Pose2D, metres: float) -> Pose2D:
    """Return ``pose`` moved ``metres`` to its right (negative: to its left), same heading.

    Parameters
    ----------
    pose : Pose2D
    metres : float
        Sideways offset [m], perpendicular to the heading; > 0 is to the right (REP-103:
        -y in the robot's frame).

    Returns
    -------
    Pose2D
    """
    if not math.isfinite(metres):
        raise ValueError(f"metres={metres!r} must be a finite offset in metres")
    return Pose2D(
        pose.x + metres * math.sin(pose.theta), pose.y - metres * math.cos(pose.theta), pose.theta
    )
