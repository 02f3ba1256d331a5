r"""A DC gear-motor model driven by PWM duty (thesis section 3.6).

The Traxster motor is a permanent-magnet DC motor with a gearbox: 7.2 V, 160 rpm and
300 mA without load, 2 A at most. The model works at the output shaft:

.. math::

    J \dot\omega = K_t i - b \omega - \tau_{load}, \qquad
    i = (d V - K_e \omega) / R

with the armature inductance neglected (its L/R time constant is well below the 8.1 ms
PID period). The constants come from the ratings: ``R = V / I_stall``,
``K_e = K_t = (V - I_0 R) / \omega_0`` and the viscous friction ``b = K_t I_0 / \omega_0``
that draws the no-load current ``I_0`` at the no-load speed ``\omega_0``. For a constant
duty over a step the ODE is linear, so :meth:`DCMotor.step` integrates it exactly
(exponential solution), whatever ``dt`` is.
"""

from __future__ import annotations

import math

from exanav.robot.config import RobotConfig

__all__ = ["DCMotor"]


class DCMotor:
    """One motor + gearbox, integrated exactly for piecewise-constant duty.

    Parameters
    ----------
    config : RobotConfig
        Motor ratings (``motor_voltage_v``, ``no_load_rpm``, ``motor_stall_current_a``,
        ``motor_no_load_current_a``, ``motor_inertia_kg_m2``).

    Attributes
    ----------
    speed_rad_s : float
        Output-shaft speed [rad/s] (positive drives the robot forward).
    position_rad : float
        Output-shaft angle since construction [rad].
    current_a : float
        Armature current during the last step [A] (signed; mean over the step).
    load_torque_nm : float
        External load torque at the output shaft [N m], opposing positive speed when
        positive. The simulator may set it; 0 by default.
    """

    def __init__(self, config: RobotConfig | None = None) -> None:
        cfg = config or RobotConfig()
        self.config = cfg
        self.voltage_v = cfg.motor_voltage_v
        self.resistance_ohm = cfg.motor_voltage_v / cfg.motor_stall_current_a
        omega0 = cfg.no_load_rad_s
        self.ke = (cfg.motor_voltage_v - cfg.motor_no_load_current_a * self.resistance_ohm) / omega0
        self.friction = self.ke * cfg.motor_no_load_current_a / omega0  # [N m s/rad]
        self.inertia = cfg.motor_inertia_kg_m2
        # omega' = -a omega + c duty - load / J
        self._a = (self.ke * self.ke / self.resistance_ohm + self.friction) / self.inertia
        self._c = self.ke * self.voltage_v / (self.resistance_ohm * self.inertia)
        self.speed_rad_s = 0.0
        self.position_rad = 0.0
        self.current_a = 0.0
        self.load_torque_nm = 0.0

    @property
    def time_constant_s(self) -> float:
        """Mechanical time constant ``1 / a`` of the speed response [s]."""
        return 1.0 / self._a

    def steady_speed_rad_s(self, duty: float) -> float:
        """Speed the motor settles to at constant ``duty`` with the current load [rad/s]."""
        return (self._c * duty - self.load_torque_nm / self.inertia) / self._a

    def reset(self) -> None:
        """Stop the shaft and zero its angle and current."""
        self.speed_rad_s = 0.0
        self.position_rad = 0.0
        self.current_a = 0.0

    def step(self, duty: float, dt: float) -> float:
        """Advance the motor by ``dt`` seconds at constant PWM ``duty``.

        Parameters
        ----------
        duty : float
            PWM duty in [-1, 1] (sign is the H-bridge direction); values outside are clipped.
        dt : float
            Step length [s], >= 0.

        Returns
        -------
        float
            The shaft speed at the end of the step [rad/s].
        """
        if not math.isfinite(duty):
            raise ValueError(f"duty={duty!r} must be finite (in [-1, 1])")
        if not (math.isfinite(dt) and dt >= 0.0):
            raise ValueError(f"dt={dt!r} must be a finite number of seconds >= 0")
        if dt == 0.0:
            return self.speed_rad_s
        d = min(1.0, max(-1.0, duty))
        a = self._a
        w0 = self.speed_rad_s
        forcing = self._c * d - self.load_torque_nm / self.inertia
        w_inf = forcing / a
        decay = math.exp(-a * dt)
        w1 = w_inf + (w0 - w_inf) * decay
        # exact angle: integral of w_inf + (w0 - w_inf) e^{-a t}
        self.position_rad += w_inf * dt + (w0 - w_inf) * (1.0 - decay) / a
        mean_speed = w_inf + (w0 - w_inf) * (1.0 - decay) / (a * dt)
        self.current_a = (d * self.voltage_v - self.ke * mean_speed) / self.resistance_ohm
        self.speed_rad_s = w1
        return w1
