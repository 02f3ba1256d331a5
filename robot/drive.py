"""The ExaBot drive train: two motors, their encoders and per-wheel PIDs (section 3.7).

Each wheel runs what one PIC18F2431 does in the robot: every PID period (8.1 ms) it reads
the encoder counter, takes the pulses counted during the last period as the measured
speed, runs the PID of :mod:`exanav.robot.pid` against the commanded pulses per period and
applies the new PWM duty to the motor for the next period.

The simulator uses :attr:`DriveTrain.wheel_travel_m` as the true motion of each
caterpillar and :attr:`DriveTrain.encoder_counts` as what the encoders report.
"""

from __future__ import annotations

import math

from exanav.robot.config import RobotConfig
from exanav.robot.motor import DCMotor
from exanav.robot.pid import PID, Form

__all__ = ["DriveTrain", "Wheel", "whole_periods"]


def whole_periods(pending_s: float, dt: float, period_s: float) -> tuple[int, float]:
    """Split accumulated time into whole control periods and the remainder carried over.

    Parameters
    ----------
    pending_s : float
        Time left over from earlier calls [s].
    dt : float
        Time elapsed since the last call [s].
    period_s : float
        The control period [s].

    Returns
    -------
    n : int
        Whole periods in ``pending_s + dt``.
    pending_s : float
        The time left over for the next call [s], never negative.
    """
    pending_s += dt
    # the tolerance makes time summed from period-sized steps count its last period
    n = int(pending_s / period_s + 1e-9)
    return n, max(0.0, pending_s - n * period_s)


class Wheel:
    """One motor, its quadrature encoder and its speed PID.

    Parameters
    ----------
    config : RobotConfig
        Motor, encoder and PID parameters.
    form : {"thesis", "velocity", "positional"}, optional
        PID form (see :class:`exanav.robot.pid.PID`); default ``config.pid_form``.
    """

    def __init__(self, config: RobotConfig, *, form: Form | None = None) -> None:
        self.config = config
        form = form or config.pid_form  # type: ignore[assignment]
        self.motor = DCMotor(config)
        self.pid = PID(config.pid_kp, config.pid_ki, config.pid_kd, -1.0, 1.0, form=form)
        self.setpoint = 0.0  # [pulses / period]
        self.duty = 0.0
        self.measured = 0  # pulses counted in the last period
        self._last_count = 0
        self._counts_per_rad = config.pulses_per_rev / (2.0 * math.pi)

    @property
    def count(self) -> int:
        """The encoder counter: whole pulses since start (signed)."""
        return math.floor(self.motor.position_rad * self._counts_per_rad + 1e-9)

    def control_period(self) -> None:
        """Run one PID period: drive the motor, then measure and compute the next duty."""
        period = self.config.pid_period_s
        self.motor.step(self.duty, period)
        count = self.count
        self.measured = count - self._last_count
        self._last_count = count
        if self.setpoint == 0.0:
            # A zero command brakes (zero duty: the H-bridge shorts the armature) instead
            # of regulating around zero, where encoder quantisation makes the PID hunt.
            self.pid.reset()
            self.duty = 0.0
            return
        self.duty = self.pid.update(self.setpoint, self.measured)

    def brake(self) -> None:
        """Cut the PWM at once and clear the PID state (e-stop, watchdog, bumper)."""
        self.setpoint = 0.0
        self.duty = 0.0
        self.pid.reset()


class DriveTrain:
    """Two wheels, each with a motor, encoder and PID, stepped in whole PID periods.

    Parameters
    ----------
    config : RobotConfig, optional
        Robot parameters (default: ``RobotConfig()``).
    form : {"thesis", "velocity", "positional"}, optional
        PID form used by both wheels; default ``config.pid_form``.

    Notes
    -----
    :meth:`step` runs as many whole PID periods as fit in the accumulated time and carries
    the remainder to the next call, so ``step(0.004)`` twice runs one period. Setpoints
    are clamped to ``+-config.max_pulses_per_period``.
    """

    def __init__(self, config: RobotConfig | None = None, *, form: Form | None = None) -> None:
        self.config = config or RobotConfig()
        self.left = Wheel(self.config, form=form)
        self.right = Wheel(self.config, form=form)
        self._pending_s = 0.0
        self.periods = 0

    def set_pulse_rates(self, left: float, right: float) -> None:
        """Command wheel speeds in pulses per PID period (signed, clamped to the max).

        Raises
        ------
        ValueError
            If a rate is not finite.
        """
        limit = float(self.config.max_pulses_per_period)
        for name, value in (("left", left), ("right", right)):
            if not math.isfinite(value):
                raise ValueError(f"{name}={value!r} must be a finite pulse rate per period")
        self.left.setpoint = min(limit, max(-limit, float(left)))
        self.right.setpoint = min(limit, max(-limit, float(right)))

    @property
    def pulse_rates(self) -> tuple[float, float]:
        """The current (left, right) setpoints [pulses per PID period]."""
        return self.left.setpoint, self.right.setpoint

    def brake(self) -> None:
        """Zero both setpoints and cut the PWM immediately."""
        self.left.brake()
        self.right.brake()

    def step(self, dt: float) -> int:
        """Advance by ``dt`` seconds; return the number of PID periods run.

        Raises
        ------
        ValueError
            If ``dt`` is negative or not finite.
        """
        if not (math.isfinite(dt) and dt >= 0.0):
            raise ValueError(f"dt={dt!r} must be a finite number of seconds >= 0")
        n, self._pending_s = whole_periods(self._pending_s, dt, self.config.pid_period_s)
        for _ in range(n):
            self.left.control_period()
            self.right.control_period()
        self.periods += n
        return n

    @property
    def encoder_counts(self) -> tuple[int, int]:
        """The (left, right) encoder counters [pulses]."""
        return self.left.count, self.right.count

    @property
    def measured_pulse_rates(self) -> tuple[int, int]:
        """Pulses counted by each encoder during the last PID period."""
        return self.left.measured, self.right.measured

    @property
    def wheel_travel_m(self) -> tuple[float, float]:
        """True travel of each wheel's contact since start [m] (signed)."""
        r = self.config.wheel_radius_m
        return self.left.motor.position_rad * r, self.right.motor.position_rad * r

    @property
    def wheel_speeds_m_s(self) -> tuple[float, float]:
        """True linear speed of each wheel [m/s]."""
        r = self.config.wheel_radius_m
        return self.left.motor.speed_rad_s * r, self.right.motor.speed_rad_s * r

    @property
    def motor_currents_a(self) -> tuple[float, float]:
        """Armature current of each motor during the last period [A]."""
        return self.left.motor.current_a, self.right.motor.current_a
