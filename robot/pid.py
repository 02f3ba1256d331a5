r"""The ExaBot's discrete PID (thesis section 3.7.2, Algorithm 1 / equation 3.4).

Equation 3.4 as printed is

.. math::

    u(t) = u(t-1) + K_p e(t) + K_i \sum_{\tau=1}^{t} e(\tau) + K_d (e(t) - e(t-1))

and Algorithm 1 implements exactly that (``output <- previous_output + Kp error +
Ki integral + Kd derivative``). Because ``u(t-1)`` is added back, this is *not* the
textbook positional PID, nor the textbook velocity (incremental) form

.. math::

    u(t) = u(t-1) + K_p (e(t) - e(t-1)) + K_i e(t) + K_d (e(t) - 2 e(t-1) + e(t-2)).

Unrolled, the printed law is ``u = K_d e + K_p \sum e + K_i \sum\sum e``: ``K_d`` acts
as the proportional gain, ``K_p`` as the integral gain and ``K_i`` on the double sum of the
error. The thesis's Ziegler-Nichols gains are Kp = 8, Ki = 4, Kd = 400 duty counts per
pulse; they are not one consistent Ziegler-Nichols triple (Kp and Ki give Pu = 4 loops,
hence Kd = 4). ``tests/test_pid.py`` runs the forms on the motor model over duty scales
of 32..65536 counts: equation 3.4 as printed never settles within 100 loops (its double
sum leaves a slow, lightly damped mode), with Kd = 400 or Kd = 4; Kd = 400 fails in every
form; the textbook velocity (or positional) form with Kp = 8, Ki = 4, Kd = 4 reproduces
figure 3.10 (all setpoints 5..30 settled in under 100 loops). The three forms are
selectable (``form="thesis" | "velocity" | "positional"``); this class defaults to the
printed one, the firmware (:class:`exanav.robot.config.RobotConfig`) to the velocity form.

Anti-windup: the output is clamped to ``[out_min, out_max]`` (the PWM duty range), the
stored ``u(t-1)`` is the clamped value, and the error is not added to the sum while the
output is saturated in the direction the error pushes (conditional integration).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal

__all__ = ["FORMS", "PID", "ZieglerNicholsGains", "ziegler_nichols"]

Form = Literal["thesis", "velocity", "positional"]
FORMS: tuple[str, ...] = ("thesis", "velocity", "positional")


def _finite(name: str, value: float) -> float:
    if not (isinstance(value, int | float) and math.isfinite(value)):
        raise ValueError(f"{name}={value!r} must be a finite number")
    return float(value)


class PID:
    """Discrete PID controller, one update per control loop (sampling time 1).

    Parameters
    ----------
    kp, ki, kd : float
        Gains (>= 0), in output units per unit of error (PWM duty per pulse per period in
        the firmware).
    out_min, out_max : float
        Output clamp, the PWM duty range (default [-1, 1]); ``out_min < out_max``.
    form : {"thesis", "velocity", "positional"}
        ``"thesis"`` (default) is Algorithm 1 / equation 3.4 exactly as printed;
        ``"velocity"`` the textbook incremental form; ``"positional"`` the textbook
        ``Kp e + Ki sum(e) + Kd (e - e_prev)``.

    Notes
    -----
    State starts at zero as in Algorithm 1 (``previous_output``, ``previous_error`` and
    ``integral`` all 0). ``update`` must be called once per control period.
    """

    def __init__(
        self,
        kp: float,
        ki: float,
        kd: float,
        out_min: float = -1.0,
        out_max: float = 1.0,
        *,
        form: Form = "thesis",
    ) -> None:
        for name, value in (("kp", kp), ("ki", ki), ("kd", kd)):
            if _finite(name, value) < 0:
                raise ValueError(f"{name}={value!r} must be >= 0 (PID gains are non-negative)")
        lo, hi = _finite("out_min", out_min), _finite("out_max", out_max)
        if not lo < hi:
            raise ValueError(f"out_min={out_min!r} must be < out_max={out_max!r}")
        if form not in FORMS:
            raise ValueError(f"form={form!r} is not one of {FORMS}")
        self.kp, self.ki, self.kd = float(kp), float(ki), float(kd)
        self.out_min, self.out_max = lo, hi
        self.form: Form = form
        self.reset()

    def reset(self) -> None:
        """Zero the state (previous output, previous errors, integral)."""
        self.previous_output = 0.0
        self.previous_error = 0.0
        self.previous_error2 = 0.0
        self.integral = 0.0
        self.saturated = False

    def set_gains(self, kp: float, ki: float, kd: float) -> None:
        """Change the gains without resetting the state (bumpless for ``thesis``/``velocity``)."""
        for name, value in (("kp", kp), ("ki", ki), ("kd", kd)):
            if _finite(name, value) < 0:
                raise ValueError(f"{name}={value!r} must be >= 0 (PID gains are non-negative)")
        self.kp, self.ki, self.kd = float(kp), float(ki), float(kd)

    def _raw(self, error: float, integral: float) -> float:
        e1, e2 = self.previous_error, self.previous_error2
        if self.form == "thesis":
            return (
                self.previous_output + self.kp * error + self.ki * integral + self.kd * (error - e1)
            )
        if self.form == "velocity":
            return (
                self.previous_output
                + self.kp * (error - e1)
                + self.ki * error
                + self.kd * (error - 2.0 * e1 + e2)
            )
        return self.kp * error + self.ki * integral + self.kd * (error - e1)

    def update(self, setpoint: float, measured: float) -> float:
        """Run one control loop and return the clamped output.

        Parameters
        ----------
        setpoint : float
            Desired value (pulses per PID period in the firmware).
        measured : float
            Measured value in the same units.

        Returns
        -------
        float
            The output in ``[out_min, out_max]`` (the next PWM duty).
        """
        error = _finite("setpoint", setpoint) - _finite("measured", measured)
        integral = self.integral + error
        raw = self._raw(error, integral)
        pushing_up = raw > self.out_max and error > 0
        pushing_down = raw < self.out_min and error < 0
        if (pushing_up or pushing_down) and self.form != "velocity":
            integral = self.integral  # conditional integration: freeze the sum
            raw = self._raw(error, integral)
        output = min(self.out_max, max(self.out_min, raw))
        self.saturated = output != raw
        self.integral = integral
        self.previous_error2 = self.previous_error
        self.previous_error = error
        self.previous_output = output
        return output


@dataclass(frozen=True, slots=True)
class ZieglerNicholsGains:
    """PID gains from the Ziegler-Nichols ultimate-gain method."""

    kp: float
    ki: float
    kd: float


def ziegler_nichols(ku: float, pu: float) -> ZieglerNicholsGains:
    """Classic Ziegler-Nichols PID gains (thesis section 3.7.2).

    Parameters
    ----------
    ku : float
        Ultimate gain: the proportional gain (Ki = Kd = 0) at which the loop oscillates
        with constant amplitude; > 0.
    pu : float
        Period of that oscillation, in control loops (the thesis uses Δt = 1); > 0.

    Returns
    -------
    ZieglerNicholsGains
        ``Kp = 0.6 Ku``, ``Ki = 2 Kp / Pu``, ``Kd = Kp Pu / 8``.

    Notes
    -----
    The thesis's gains Kp = 8, Ki = 4, Kd = 400 are not a consistent Ziegler-Nichols
    triple: Kp = 8 and Ki = 4 give Pu = 4 loops, hence Kd = 4, not 400 (Kd = 400 with
    Kp = 8 would need Pu = 400 loops). ``tests/test_pid.py`` checks this arithmetic.
    """
    if not (math.isfinite(ku) and ku > 0):
        raise ValueError(f"ku={ku!r} must be a finite ultimate gain > 0")
    if not (math.isfinite(pu) and pu > 0):
        raise ValueError(f"pu={pu!r} must be a finite oscillation period > 0 (in loops)")
    kp = 0.6 * ku
    return ZieglerNicholsGains(kp=kp, ki=2.0 * kp / pu, kd=kp * pu / 8.0)
