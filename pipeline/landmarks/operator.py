"""A scripted operator who teaches a route turn-move in the simulator (thesis 5.3.3).

:class:`ScriptedOperator` is a :class:`~exanav.pipeline.navigator.Navigator`: each step it
watches the robot (the true pose: a person looking at it), gives the
:class:`~exanav.pipeline.landmarks.teach.Teacher` its operator commands and returns the
teacher's output, so :func:`exanav.pipeline.runner.run` drives the teaching like any other
mode (``exanav teach --sim WORLD --auto`` and the chapter-5 experiments).
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable

import numpy as np

from exanav.maps.landmarks import Route
from exanav.pipeline.landmarks.teach import Teacher
from exanav.pipeline.navigator import NavigatorOutput
from exanav.robot.odometry import wrap_angle
from exanav.robot.types import Command, Pose2D

__all__ = ["ScriptedOperator"]

ALIGNED_RAD = math.radians(0.5)  # the turn ends when the target is this close ahead
MAX_TURN_RATE_RAD_S = 0.5
MIN_TURN_RATE_RAD_S = 0.04
TURN_GAIN = 1.5  # turn rate per radian of heading error [1/s]
STEER_GAIN = 0.8  # steering while driving [1/s] ...
MAX_STEER_RAD_S = 0.15  # ... within this rate
STEER_UNTIL_M = 0.3  # no steering in the last metres of a leg (the turn aligns it)
REST_CYCLES = 2  # stopped periods after the segment's closing frame, before the next turn


class ScriptedOperator:
    """Drive a :class:`Teacher` along waypoints turn-move, as a person would.

    For each leg it turns on the spot towards the next waypoint (rate proportional to
    the heading error, within 0.04..0.5 rad/s) until the waypoint is within 0.5
    degrees ahead; stops (the teacher closes nothing: no segment is open); drives
    forward, steering gently towards the waypoint until 0.3 m before it, until the
    waypoint is reached along the leg; stops (the teacher closes the segment at that
    frame) and rests two more periods. After the last leg it reports ``"done"`` and
    :attr:`route` holds the taught route.

    Parameters
    ----------
    teacher : Teacher
        Records the route; its :meth:`~Teacher.step` gives the command.
    waypoints : array_like of shape (N, 2)
        Positions [m] to drive through, the first being where the robot starts; N >= 2.
    true_pose : callable
        ``true_pose() -> Pose2D``: where the robot really is.
    max_steps : int
        Most frames of one turn or one drive before the operator moves on (>= 1).
    on_step : callable, optional
        Called with the teacher's output of every driving frame.
    segment_ends : list, optional
        The true pose at the end of each leg (after the rest) is appended to it.

    Attributes
    ----------
    route : Route or None
        The taught route once done.
    """

    def __init__(
        self,
        teacher: Teacher,
        waypoints: np.ndarray,
        true_pose: Callable[[], Pose2D],
        *,
        max_steps: int = 20000,
        on_step: Callable[[NavigatorOutput], None] | None = None,
        segment_ends: list[Pose2D] | None = None,
    ) -> None:
        pts = np.asarray(waypoints, dtype=float)
        if pts.ndim != 2 or pts.shape[1] != 2 or len(pts) < 2 or not np.isfinite(pts).all():
            raise ValueError(
                f"waypoints of shape {pts.shape} must be (N, 2) finite positions in metres "
                "with N >= 2 (the start and at least one more)"
            )
        if isinstance(max_steps, bool) or not isinstance(max_steps, int) or max_steps < 1:
            raise ValueError(f"max_steps={max_steps!r} must be an integer >= 1")
        if not callable(true_pose):
            raise ValueError(f"true_pose={true_pose!r} must be a callable returning a Pose2D")
        self.teacher = teacher
        self.waypoints = pts
        self.true_pose = true_pose
        self.max_steps = max_steps
        self.on_step = on_step
        self.segment_ends = segment_ends
        self.route: Route | None = None
        self._leg = 0
        self._phase = "turn"  # turn, turn_stop, drive, drive_stop, rest, done
        self._count = 0  # frames in the current turn or drive
        self._rest = 0

    @property
    def leg(self) -> int:
        """Index of the leg being driven (len(waypoints) - 1 once done)."""
        return self._leg

    def _output(self, out: NavigatorOutput, command: Command | None = None) -> NavigatorOutput:
        info = {**out.info, "leg": self._leg, "phase": self._phase}
        if command is None:
            return dataclasses.replace(out, info=info)
        return dataclasses.replace(out, command=command, info=info)

    def step(self, frame: np.ndarray, odometry: Pose2D) -> NavigatorOutput:
        """Give the teacher this frame's operator command and return its output."""
        teacher = self.teacher
        while True:
            if self._phase == "done":
                if self.route is None:
                    self.route = teacher.finish()
                return NavigatorOutput(Command.stop(), "done",
                                       info={"leg": self._leg, "phase": "done"})
            target = self.waypoints[self._leg + 1]
            if self._phase == "turn":
                p = self.true_pose()
                err = wrap_angle(math.atan2(target[1] - p.y, target[0] - p.x) - p.theta)
                if self._count >= self.max_steps or abs(err) < ALIGNED_RAD:
                    self._phase, self._count = "turn_stop", 0
                    continue
                self._count += 1
                rate = min(MAX_TURN_RATE_RAD_S, max(TURN_GAIN * abs(err), MIN_TURN_RATE_RAD_S))
                teacher.turn(err, rate)
                return self._output(teacher.step(frame, odometry))
            if self._phase == "turn_stop":
                teacher.stop()
                out = self._output(teacher.step(frame, odometry), Command.stop())
                self._phase = "drive"
                return out
            if self._phase == "drive":
                p = self.true_pose()
                origin = self.waypoints[self._leg]
                leg = target - origin
                leg_dir = leg / max(float(np.linalg.norm(leg)), 1e-9)
                to_go = float(np.dot(target - np.array([p.x, p.y]), leg_dir))
                if self._count >= self.max_steps or to_go <= 0.0:
                    self._phase, self._count = "drive_stop", 0
                    continue
                self._count += 1
                err = wrap_angle(math.atan2(target[1] - p.y, target[0] - p.x) - p.theta)
                w = (float(np.clip(STEER_GAIN * err, -MAX_STEER_RAD_S, MAX_STEER_RAD_S))
                     if to_go > STEER_UNTIL_M else 0.0)
                teacher.forward(w)
                out = teacher.step(frame, odometry)
                if self.on_step is not None:
                    self.on_step(out)
                return self._output(out)
            if self._phase == "drive_stop":
                teacher.stop()
                out = self._output(teacher.step(frame, odometry), Command.stop())
                self._phase, self._rest = "rest", REST_CYCLES
                return out
            # rest: come to a standstill before the next turn
            if self._rest > 0:
                self._rest -= 1
                return NavigatorOutput(Command.stop(), "teaching",
                                       info={"leg": self._leg, "phase": "rest"})
            if self.segment_ends is not None:
                self.segment_ends.append(self.true_pose())
            self._leg += 1
            self._phase = "done" if self._leg >= len(self.waypoints) - 1 else "turn"
