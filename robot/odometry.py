r"""Differential-drive odometry from encoder counters (thesis section 3.5.2).

Between two encoder readings each caterpillar is assumed to move at constant speed, so
the robot's centre follows a circular arc (or a straight line, or turns on the spot).
:func:`integrate` applies that arc exactly:

.. math::

    \Delta s = (d_l + d_r) / 2, \quad \Delta\theta = (d_r - d_l) / b, \quad
    \Delta x = \Delta s \,\mathrm{sinc}(\Delta\theta / 2) \cos(\theta + \Delta\theta / 2)

(and the same with ``sin`` for ``y``), where ``sinc(u) = sin(u) / u``. The chord form is
exact for arcs, reduces to a straight line as ``Δθ -> 0`` without a special case, and
keeps its accuracy for tiny angles (``sinc`` is evaluated from its series there).

Also here: the inverse kinematics, (v, w) to wheel pulse rates per PID period, and back.
Frames follow REP-103 (x forward, y left, theta counter-clockwise).
"""

from __future__ import annotations

import math

from exanav.robot.config import RobotConfig
from exanav.robot.types import Pose2D

__all__ = [
    "Odometry",
    "integrate",
    "pulse_rates_to_velocity",
    "velocity_to_pulse_rates",
    "wrap_angle",
]

_COUNTER_BITS = 32


def wrap_angle(theta: float) -> float:
    """Wrap an angle to [-pi, pi) [rad]."""
    return (theta + math.pi) % (2.0 * math.pi) - math.pi


def _sinc(u: float) -> float:
    """``sin(u) / u`` with its Taylor series near 0 (full precision)."""
    if abs(u) < 1e-4:
        u2 = u * u
        return 1.0 - u2 / 6.0 + u2 * u2 / 120.0
    return math.sin(u) / u


def integrate(pose: Pose2D, d_left_m: float, d_right_m: float, track_m: float) -> Pose2D:
    """Move ``pose`` along the arc given by the two wheels' travel.

    Parameters
    ----------
    pose : Pose2D
        Start pose (x, y in metres, theta in radians).
    d_left_m, d_right_m : float
        Signed travel of the left and right wheel contact since ``pose`` [m].
    track_m : float
        Distance between the wheels' contact lines [m], > 0.

    Returns
    -------
    Pose2D
        The end pose; theta wrapped to [-pi, pi).
    """
    if not (math.isfinite(track_m) and track_m > 0):
        raise ValueError(f"track_m={track_m!r} must be a finite width > 0 in metres")
    if not (math.isfinite(d_left_m) and math.isfinite(d_right_m)):
        raise ValueError(f"wheel travel ({d_left_m!r}, {d_right_m!r}) must be finite metres")
    ds = 0.5 * (d_left_m + d_right_m)
    dtheta = (d_right_m - d_left_m) / track_m
    chord = ds * _sinc(0.5 * dtheta)
    heading = pose.theta + 0.5 * dtheta
    return Pose2D(
        pose.x + chord * math.cos(heading),
        pose.y + chord * math.sin(heading),
        wrap_angle(pose.theta + dtheta),
    )


def _counter_delta(new: int, old: int) -> int:
    """Difference of two signed 32-bit counters, robust to wrap-around."""
    span = 1 << _COUNTER_BITS
    return (new - old + span // 2) % span - span // 2


class Odometry:
    """Pose estimate from the two absolute encoder counters.

    Parameters
    ----------
    config : RobotConfig, optional
        Wheel diameter, encoder resolution and track width.
    pose : Pose2D, optional
        Initial pose (default: the origin).
    counts : tuple of int, optional
        Counter values that correspond to ``pose`` (default (0, 0)).

    Attributes
    ----------
    pose : Pose2D
        Current estimate.
    distance_m : float
        Path length travelled by the robot's centre (sum of ``|Δs|``) [m].
    rotation_rad : float
        Total absolute heading change (sum of ``|Δθ|``) [rad].

    Notes
    -----
    Counters are treated as signed 32-bit values, so wrap-around of the firmware's
    counters between two updates is handled.
    """

    def __init__(
        self,
        config: RobotConfig | None = None,
        pose: Pose2D | None = None,
        counts: tuple[int, int] = (0, 0),
    ) -> None:
        self.config = config or RobotConfig()
        self.reset(pose or Pose2D(), counts)

    def reset(self, pose: Pose2D | None = None, counts: tuple[int, int] | None = None) -> None:
        """Restart from ``pose`` (default origin); ``counts`` defaults to the last counters."""
        self.pose = pose if pose is not None else Pose2D()
        if counts is not None:
            self._counts = (int(counts[0]), int(counts[1]))
        self.distance_m = 0.0
        self.rotation_rad = 0.0

    @property
    def counts(self) -> tuple[int, int]:
        """The last counters used."""
        return self._counts

    def update(self, left_count: int, right_count: int) -> Pose2D:
        """Integrate the motion since the last counters and return the new pose.

        Parameters
        ----------
        left_count, right_count : int
            Absolute encoder counters [pulses] (signed, as reported by the firmware).
        """
        dl = _counter_delta(int(left_count), self._counts[0])
        dr = _counter_delta(int(right_count), self._counts[1])
        self._counts = (int(left_count), int(right_count))
        m = self.config.metres_per_pulse
        d_left, d_right = dl * m, dr * m
        self.pose = integrate(self.pose, d_left, d_right, self.config.track_m)
        self.distance_m += abs(0.5 * (d_left + d_right))
        self.rotation_rad += abs((d_right - d_left) / self.config.track_m)
        return self.pose


def velocity_to_pulse_rates(v: float, w: float, config: RobotConfig) -> tuple[float, float]:
    """Wheel speeds for a body velocity (inverse differential-drive kinematics).

    Parameters
    ----------
    v : float
        Forward speed [m/s].
    w : float
        Turn rate [rad/s], > 0 counter-clockwise.
    config : RobotConfig
        Track width, wheel size, encoder resolution and PID period.

    Returns
    -------
    (left, right) : tuple of float
        Pulses per PID period (signed, not rounded, not clamped).
    """
    if not (math.isfinite(v) and math.isfinite(w)):
        raise ValueError(f"(v, w)=({v!r}, {w!r}) must be finite (m/s, rad/s)")
    half = 0.5 * config.track_m * w
    return (
        config.m_s_to_pulses_per_period(v - half),
        config.m_s_to_pulses_per_period(v + half),
    )


def pulse_rates_to_velocity(left: float, right: float, config: RobotConfig) -> tuple[float, float]:
    """Body velocity ``(v [m/s], w [rad/s])`` of wheel speeds in pulses per PID period."""
    if not (math.isfinite(left) and math.isfinite(right)):
        raise ValueError(f"pulse rates ({left!r}, {right!r}) must be finite")
    vl = config.pulses_per_period_to_m_s(left)
    vr = config.pulses_per_period_to_m_s(right)
    return 0.5 * (vl + vr), (vr - vl) / config.track_m
