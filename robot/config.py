"""Physical parameters of the ExaBot (thesis sections 3.3 to 3.7).

One frozen dataclass holds every number the robot layer needs, so the simulator, the
firmware emulator, the driver and the odometry agree on geometry and units. It is also
the robot profile of the path follower: the camera's mounting (which the simulated
camera, :class:`exanav.robot.sim.CameraConfig`, takes its defaults from) and the gains and
look-ahead band of the control law (4.8).

Notes
-----
The thesis is internally inconsistent about top speed. The Traxster motor is rated
160 rpm without load at 7.2 V (section 3.6) and the encoder gives 624 pulses per output
revolution, so at full duty a wheel turns ``160 / 60 * 624 * 0.0081 = 13.5`` pulses per
8.1 ms PID period (0.53 m/s with the 63.5 mm wheel). Yet figure 3.10 shows setpoints up to
30 pulses per period and section 3.7.3 quotes 1.30 m/s at 30 pulses, which needs about
356 rpm (390 rpm for 1.30 m/s). The defaults keep the rated motor (160 rpm), so commands
above :attr:`RobotConfig.reachable_pulses_per_period` saturate the PWM; the figure 3.10
reproduction in ``tests/test_pid.py`` uses :meth:`RobotConfig.fig_3_10` (a 400 rpm motor,
everything else unchanged) so that every setpoint of the figure can be reached.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields, replace
from typing import Any

__all__ = ["RobotConfig"]


@dataclass(frozen=True, slots=True)
class RobotConfig:
    """Geometry, encoders, motors, control timing, camera and path-following gains of the ExaBot.

    Attributes
    ----------
    wheel_diameter_m : float
        Drive wheel (sprocket) diameter [m]; 63.5 mm Traxster wheels (section 3.5.2).
    pulses_per_rev : int
        Quadrature encoder pulses per output-shaft revolution (624).
    track_m : float
        Distance between the two caterpillar contact lines [m] (about 0.19 m).
    pid_period_s : float
        PID control period [s]; 8.1 ms (section 3.7.3).
    max_pulses_per_period : int
        Largest wheel speed command [pulses per PID period]; the thesis's 0..30 range.
    motor_voltage_v : float
        Motor supply voltage at full PWM duty [V].
    no_load_rpm : float
        Output-shaft speed without load at ``motor_voltage_v`` [rpm].
    camera_height_m : float
        Height of the camera's optical centre above the floor [m] (thesis 4.9.1: the
        ExaBot's camera is 40 cm above the ground).
    camera_tilt_deg : float
        Downward pitch of the camera's optical axis [deg]. 8 degrees puts the optical
        axis on the ground 2.9 m ahead and the bottom image row 0.64 m ahead of the
        robot's centre, so the ROI of 4.6.2 (the bottom rows under the horizon) sees the
        ground just ahead and the horizon stays in the upper half of the frame.
    camera_hfov_deg : float
        Horizontal field of view [deg]: the thesis's 3.5-8 mm lens at its widest
        (3.5 mm) on a 1/3" sensor (4.8 mm wide) gives about 66 degrees.
    camera_forward_m : float
        Optical centre ahead of the robot's rotation centre [m] (0.05).
    follow_alpha : float
        Angular gain of the path-following law 4.8 [rad/s per px of summed middle-point
        offset] at 320x240, applied to the look-ahead band's middle points
        (:class:`exanav.pipeline.path_following.navigator.PathNavigator` scales it by
        ``(320 / W) * (240 / H)`` for a W x H frame: the sum has H / 240 times the rows,
        each offset W / 320 times the pixels). 6e-4 was tuned in closed loop on the
        simulated campus path with the look-ahead band below (docs/FOLLOW.md: lateral
        RMS 0.128 m over 47 m, against 0.234 m with the thesis's every-row law).
    follow_beta : float
        Linear gain of 4.8 [m/s per middle point] at 320x240 (scaled by ``240 / H``):
        the 25 rows of the band give ``v = 25 * 0.014 = 0.35 m/s`` minus ``|w|`` when the
        path is centred, two thirds of the drive's 0.53 m/s, which keeps every start of
        the closed-loop experiment on the path (docs/FOLLOW.md, follow-beta: up to
        0.042 completes too, at the motors' limit).
    follow_slowdown : {"inverse", "subtract"}
        How the path-following law slows down for a turn
        (:func:`exanav.pipeline.path_following.control.control_law`): ``"inverse"``, the
        thesis's "inversely proportional", never stops the robot while the look-ahead
        band shows path; ``"subtract"``, its printed formula ``v = beta n - |w|``, turns
        it on the spot when the path lies far off centre.
    follow_max_v, follow_max_w : float
        Clips of the path follower's commands [m/s], [rad/s]: 0.5 m/s is just under the
        drive's 0.53 m/s top speed; 1.5 rad/s turns the 0.19 m track at 0.14 m/s per
        wheel, well inside the motors' range.
    lookahead_near_m, lookahead_far_m : float
        The look-ahead band of the path following law, as ground distances ahead of the
        robot's centre [m]: the law steers by the middle points of the image rows whose
        whole ground strip lies between these distances (1.25-1.85 m: rows 140-164 of
        a 320x240 frame with the camera above). Nearer rows of this camera see less
        ground than a 2 m path is wide, so both edges are out of the frame and the
        middle point is the image centre whatever the robot's offset; farther rows span
        metres of path each and pull the robot to the inside of a bend before it gets
        there (docs/FOLLOW.md, "Control: the look-ahead band").
    motor_stall_current_a : float
        Motor current at stall [A]; section 3.6 gives a 2 A maximum.
    motor_no_load_current_a : float
        Motor current without load [A]; section 3.6 gives 300 mA.
    motor_inertia_kg_m2 : float
        Inertia seen at the output shaft (rotor through the gearbox plus half the robot's
        mass on the wheel radius) [kg m^2].
    pid_kp, pid_ki, pid_kd : float
        Firmware PID gains in PWM duty fractions per pulse per period: the thesis's
        Kp = 8 and Ki = 4 duty counts per pulse and the Ziegler-Nichols-consistent
        Kd = Kp Pu / 8 = 4 (Pu = 2 Kp / Ki = 4 loops; the printed Kd = 400 is not
        consistent with its own Kp and Ki, see :func:`exanav.robot.pid.ziegler_nichols`),
        divided by :attr:`pwm_full_scale`.
    pwm_full_scale : int
        Duty register counts that mean 100 % duty. The thesis does not give it; 128
        counts makes its gains settle the motor model in under 100 loops (figure 3.10).
    pid_form : {"velocity", "thesis", "positional"}
        PID form the firmware runs (see :mod:`exanav.robot.pid`). Equation 3.4 as printed
        ("thesis") does not settle with any duty scale (``tests/test_pid.py``); the textbook
        velocity form does, so it is the default.
    watchdog_s : float
        Firmware watchdog: motors stop when no valid command arrives for this long [s].
    battery_low_v : float
        Motor battery voltage below which the firmware flags "battery low" [V].
    """

    wheel_diameter_m: float = 0.0635
    pulses_per_rev: int = 624
    track_m: float = 0.19
    pid_period_s: float = 0.0081
    max_pulses_per_period: int = 30
    motor_voltage_v: float = 7.2
    no_load_rpm: float = 160.0
    camera_height_m: float = 0.40
    camera_tilt_deg: float = 8.0
    camera_hfov_deg: float = 66.0
    camera_forward_m: float = 0.05
    follow_alpha: float = 6.0e-4
    follow_beta: float = 1.4e-2
    follow_slowdown: str = "inverse"
    follow_max_v: float = 0.5
    follow_max_w: float = 1.5
    lookahead_near_m: float = 1.25
    lookahead_far_m: float = 1.85
    motor_stall_current_a: float = 2.0
    motor_no_load_current_a: float = 0.3
    motor_inertia_kg_m2: float = 1.5e-3
    pid_kp: float = 8.0 / 128.0
    pid_ki: float = 4.0 / 128.0
    pid_kd: float = 4.0 / 128.0
    pwm_full_scale: int = 128
    pid_form: str = "velocity"
    watchdog_s: float = 0.25
    battery_low_v: float = 6.6

    def __post_init__(self) -> None:
        positive = (
            "wheel_diameter_m",
            "pulses_per_rev",
            "track_m",
            "pid_period_s",
            "max_pulses_per_period",
            "motor_voltage_v",
            "no_load_rpm",
            "motor_stall_current_a",
            "motor_inertia_kg_m2",
            "pwm_full_scale",
            "watchdog_s",
            "follow_alpha",
            "follow_beta",
            "follow_max_v",
            "follow_max_w",
            "lookahead_near_m",
            "lookahead_far_m",
        )
        for name in positive:
            value = getattr(self, name)
            if not (isinstance(value, int | float) and math.isfinite(value) and value > 0):
                raise ValueError(f"RobotConfig.{name}={value!r} must be a finite number > 0")
        if not 0 <= self.motor_no_load_current_a < self.motor_stall_current_a:
            raise ValueError(
                f"RobotConfig.motor_no_load_current_a={self.motor_no_load_current_a!r} must be "
                f"in [0, motor_stall_current_a={self.motor_stall_current_a!r})"
            )
        if self.follow_slowdown not in ("inverse", "subtract"):
            raise ValueError(f"RobotConfig.follow_slowdown={self.follow_slowdown!r}; choose "
                             "'inverse' or 'subtract'")
        if self.pid_form not in ("thesis", "velocity", "positional"):
            raise ValueError(
                f"RobotConfig.pid_form={self.pid_form!r} must be 'thesis', 'velocity' or "
                "'positional'"
            )
        for name in ("pid_kp", "pid_ki", "pid_kd", "camera_height_m", "battery_low_v"):
            value = getattr(self, name)
            if not (isinstance(value, int | float) and math.isfinite(value) and value >= 0):
                raise ValueError(f"RobotConfig.{name}={value!r} must be a finite number >= 0")
        for name, lo, hi in (("camera_tilt_deg", -80.0, 80.0), ("camera_hfov_deg", 1.0, 170.0),
                             ("camera_forward_m", -5.0, 5.0)):
            value = getattr(self, name)
            if not (isinstance(value, int | float) and lo <= value <= hi):
                raise ValueError(
                    f"RobotConfig.{name}={value!r} must be a number in [{lo:g}, {hi:g}]"
                )
        if not self.lookahead_near_m < self.lookahead_far_m:
            raise ValueError(
                f"RobotConfig.lookahead_near_m={self.lookahead_near_m!r} must be < "
                f"lookahead_far_m={self.lookahead_far_m!r} (the band's near and far ground "
                f"distances ahead [m])"
            )

    # ----------------------------------------------------------------- derived values
    @property
    def wheel_radius_m(self) -> float:
        """Wheel radius [m]."""
        return 0.5 * self.wheel_diameter_m

    @property
    def metres_per_pulse(self) -> float:
        """Linear wheel travel per encoder pulse [m] (about 0.32 mm)."""
        return math.pi * self.wheel_diameter_m / self.pulses_per_rev

    @property
    def no_load_rad_s(self) -> float:
        """Output-shaft no-load speed at full duty [rad/s]."""
        return self.no_load_rpm * 2.0 * math.pi / 60.0

    @property
    def reachable_pulses_per_period(self) -> float:
        """Wheel speed at full duty without load [pulses per PID period]."""
        return self.no_load_rpm / 60.0 * self.pulses_per_rev * self.pid_period_s

    @property
    def max_speed_m_s(self) -> float:
        """Linear wheel speed of :attr:`max_pulses_per_period` [m/s]."""
        return self.max_pulses_per_period * self.metres_per_pulse / self.pid_period_s

    def pulses_per_period_to_m_s(self, pulses: float) -> float:
        """Convert a wheel speed in pulses per PID period to metres per second."""
        return pulses * self.metres_per_pulse / self.pid_period_s

    def m_s_to_pulses_per_period(self, speed_m_s: float) -> float:
        """Convert a wheel speed in metres per second to pulses per PID period."""
        return speed_m_s * self.pid_period_s / self.metres_per_pulse

    # ------------------------------------------------------------------- constructors
    @classmethod
    def fig_3_10(cls, **overrides: Any) -> RobotConfig:
        """Return the configuration that makes figure 3.10 reachable (400 rpm motor).

        See the module notes: the rated 160 rpm motor tops out at 13.5 pulses per period,
        below the figure's 15..30 pulse setpoints.
        """
        return cls(**{"no_load_rpm": 400.0, **overrides})

    def with_(self, **changes: Any) -> RobotConfig:
        """Return a copy with ``changes`` applied (validated like the constructor)."""
        known = {f.name for f in fields(self)}
        unknown = sorted(set(changes) - known)
        if unknown:
            raise ValueError(f"RobotConfig has no field(s) {unknown}; known: {sorted(known)}")
        return replace(self, **changes)
