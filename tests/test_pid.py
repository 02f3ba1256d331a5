"""The PID of thesis section 3.7.2 and figure 3.10 on the motor model.

Which form reproduces figure 3.10?  Equation 3.4 as printed (``form="thesis"``) unrolls to
``u = Kd e + Kp sum(e) + Ki sum(sum(e))``: a double integrator whose zeros, the roots of
``400 s^2 + 8 s + 4`` (s per loop), are a pair with damping 0.1 at 0.1 rad per loop. The
closed loop keeps a slow, lightly damped mode, and on the 8.1 ms motor model it never settles
within 100 loops for any duty scale from 32 to 65536 counts, with the printed Kd = 400 or
with the Ziegler-Nichols-consistent Kd = Kp Pu / 8 = 4 (Pu = 2 Kp / Ki = 4 loops). The
printed Kd = 400 fails in every form. The textbook velocity (and positional) form with
Kp = 8, Ki = 4, Kd = 4 settles every setpoint 5..30 in under 100 loops for duty scales of
32..512 counts, with at most 4 pulses of overshoot at 128: that is the firmware default
(``RobotConfig``).
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from exanav.robot.config import RobotConfig
from exanav.robot.drive import DriveTrain, Wheel, whole_periods
from exanav.robot.pid import FORMS, PID, ziegler_nichols

SETPOINTS = (5, 10, 15, 20, 25, 30)


def step_response(config: RobotConfig, setpoint: float, loops: int = 150, form=None) -> list[int]:
    wheel = Wheel(config, form=form)
    wheel.setpoint = setpoint
    measured = []
    for _ in range(loops):
        wheel.control_period()
        measured.append(wheel.measured)
    return measured


def settling_loop(trace: list[int], setpoint: float, tol: float = 1.0) -> int | None:
    """First loop after which every measurement is within ``tol`` pulses (None: never)."""
    ok = np.abs(np.asarray(trace, float) - setpoint) <= tol
    bad = np.flatnonzero(~ok)
    if bad.size == 0:
        return 0
    return None if bad[-1] == len(trace) - 1 else int(bad[-1] + 1)


# ----------------------------------------------------------------- algorithm 1 itself
def test_thesis_form_is_algorithm_1_line_by_line():
    kp, ki, kd = 0.3, 0.05, 0.7
    pid = PID(kp, ki, kd, -1e9, 1e9, form="thesis")
    prev_out = prev_err = integral = 0.0
    rng = np.random.default_rng(3)
    for _ in range(50):
        sp, meas = rng.uniform(-30, 30, 2)
        error = sp - meas
        integral = integral + error
        derivative = error - prev_err
        output = prev_out + kp * error + ki * integral + kd * derivative
        prev_err, prev_out = error, output
        assert pid.update(sp, meas) == pytest.approx(output, rel=1e-12, abs=1e-12)


def test_velocity_and_positional_forms_match_textbook():
    kp, ki, kd = 0.3, 0.05, 0.7
    vel = PID(kp, ki, kd, -1e9, 1e9, form="velocity")
    pos = PID(kp, ki, kd, -1e9, 1e9, form="positional")
    errors = np.random.default_rng(4).uniform(-5, 5, 40)
    total = 0.0
    prev = 0.0
    for e in errors:
        total += e
        expected = kp * e + ki * total + kd * (e - prev)
        prev = e
        assert pos.update(e, 0.0) == pytest.approx(expected, abs=1e-12)
        # the incremental form sums to the positional one when it never saturates
        assert vel.update(e, 0.0) == pytest.approx(expected, abs=1e-9)


@pytest.mark.parametrize("form", FORMS)
def test_output_clamped_and_anti_windup(form):
    pid = PID(0.5, 0.2, 0.1, -1.0, 1.0, form=form)
    for _ in range(200):  # huge sustained error: saturate
        out = pid.update(30.0, 0.0)
        assert -1.0 <= out <= 1.0
    assert out == 1.0 and pid.saturated
    # without windup the output leaves saturation within a few loops once the error flips
    loops = 0
    while pid.update(0.0, 30.0) > 0.0:
        loops += 1
        assert loops < 5, f"{form}: wound up"


def test_pid_rejects_bad_arguments():
    with pytest.raises(ValueError, match="kp=-1"):
        PID(-1, 0, 0)
    with pytest.raises(ValueError, match=r"out_min=1.*out_max=0"):
        PID(1, 0, 0, 1.0, 0.0)
    with pytest.raises(ValueError, match="form='pi'"):
        PID(1, 0, 0, form="pi")
    with pytest.raises(ValueError, match="measured=nan"):
        PID(1, 0, 0).update(1.0, math.nan)


def test_reset_restores_initial_state():
    pid = PID(0.1, 0.1, 0.1)
    first = [pid.update(5, m) for m in (0, 1, 2)]
    pid.reset()
    assert [pid.update(5, m) for m in (0, 1, 2)] == first


# ------------------------------------------------------------------ Ziegler-Nichols
def test_ziegler_nichols_rules():
    g = ziegler_nichols(ku=10.0, pu=4.0)
    assert (g.kp, g.ki, g.kd) == pytest.approx((6.0, 3.0, 3.0))
    with pytest.raises(ValueError, match="ku=0"):
        ziegler_nichols(0, 1)
    with pytest.raises(ValueError, match="pu=-1"):
        ziegler_nichols(1, -1)


def test_thesis_gains_are_not_one_ziegler_nichols_triple():
    # Kp = 8 -> Ku = 40/3; Ki = 2 Kp / Pu = 4 -> Pu = 4 loops -> Kd = Kp Pu / 8 = 4, not 400
    g = ziegler_nichols(ku=8 / 0.6, pu=4.0)
    assert g.kp == pytest.approx(8) and g.ki == pytest.approx(4)
    assert g.kd == pytest.approx(4) and g.kd != pytest.approx(400)


# -------------------------------------------------------------------- figure 3.10
@pytest.mark.parametrize("setpoint", SETPOINTS)
def test_default_firmware_pid_reproduces_figure_3_10(setpoint):
    cfg = RobotConfig.fig_3_10()
    trace = step_response(cfg, setpoint)
    settle = settling_loop(trace, setpoint)
    assert settle is not None and settle < 100, (setpoint, trace)
    assert max(trace) - setpoint <= 4, "overshoot bounded to 4 pulses"
    tail = np.asarray(trace[100:], float)
    assert abs(tail.mean() - setpoint) < 0.5  # no steady-state error


@pytest.mark.parametrize("setpoint", (2, 5, 10))
def test_rated_motor_settles_reachable_setpoints(setpoint):
    cfg = RobotConfig()  # 160 rpm: 13.5 pulses per period at full duty
    trace = step_response(cfg, setpoint)
    settle = settling_loop(trace, setpoint)
    assert settle is not None and settle < 100
    assert max(trace) - setpoint <= 4


def test_rated_motor_saturates_above_its_top_speed_and_recovers():
    cfg = RobotConfig()
    assert cfg.reachable_pulses_per_period == pytest.approx(13.48, abs=0.01)
    wheel = Wheel(cfg)
    wheel.setpoint = 30
    for _ in range(200):
        wheel.control_period()
    assert wheel.duty == 1.0 and 12 <= wheel.measured <= 14
    wheel.setpoint = 5
    trace = []
    for _ in range(100):
        wheel.control_period()
        trace.append(wheel.measured)
    settle = settling_loop(trace, 5)
    assert settle is not None and settle < 60, trace  # no windup from 200 saturated loops


SCALES = np.geomspace(32, 65536, 12)  # duty-register counts meaning 100 % duty


def worst_settling(form: str, kd_counts: float, full_scale: float) -> int:
    cfg = RobotConfig.fig_3_10(
        pid_kp=8 / full_scale, pid_ki=4 / full_scale, pid_kd=kd_counts / full_scale
    )
    worst = 0
    for sp in (5, 15, 30):
        s = settling_loop(step_response(cfg, sp, form=form), sp)
        worst = max(worst, 999 if s is None else s)
    return worst


@pytest.mark.parametrize(
    ("form", "kd_counts"),
    [("thesis", 400), ("thesis", 4), ("velocity", 400), ("positional", 400)],
)
def test_no_duty_scale_reproduces_figure_3_10(form, kd_counts):
    """Eq. 3.4 as printed fails with either Kd; the printed Kd = 400 fails in any form."""
    for full_scale in SCALES:
        assert worst_settling(form, kd_counts, full_scale) >= 100, full_scale


@pytest.mark.parametrize("form", ["velocity", "positional"])
def test_textbook_forms_with_zn_consistent_kd_reproduce_figure_3_10(form):
    """Kp = 8, Ki = 4, Kd = 4 counts settle in < 100 loops over a range of duty scales."""
    for full_scale in SCALES[:5]:  # 32 .. 512 counts
        assert worst_settling(form, 4, full_scale) < 100, full_scale


def test_drivetrain_runs_whole_periods_and_carries_remainder():
    cfg = RobotConfig()
    drive = DriveTrain(cfg)
    drive.set_pulse_rates(8, -8)
    assert drive.step(0.5 * cfg.pid_period_s) == 0
    assert drive.step(0.5 * cfg.pid_period_s) == 1
    assert drive.step(10 * cfg.pid_period_s) == 10
    for _ in range(100):
        drive.step(cfg.pid_period_s)
    left, right = drive.measured_pulse_rates
    assert abs(left - 8) <= 1 and abs(right + 8) <= 1
    vl, vr = drive.wheel_speeds_m_s
    assert vl == pytest.approx(cfg.pulses_per_period_to_m_s(8), rel=0.1)
    assert vr == pytest.approx(-vl, rel=0.1)


def test_whole_periods_counts_whole_periods_and_carries_the_rest():
    period = RobotConfig().pid_period_s
    n, rest = whole_periods(0.0, 2.5 * period, period)
    assert n == 2 and rest == pytest.approx(0.5 * period)
    n, rest = whole_periods(rest, 0.5 * period, period)
    assert n == 1 and 0.0 <= rest < 1e-12
    counted = 0
    for _ in range(1000):  # period-sized steps: rounding must not lose a period
        n, rest = whole_periods(rest, period, period)
        counted += n
        assert rest >= 0.0
    assert counted == 1000


def test_drivetrain_clamps_and_validates():
    drive = DriveTrain()
    drive.set_pulse_rates(99, -99)
    assert drive.pulse_rates == (30.0, -30.0)
    with pytest.raises(ValueError, match="left=nan"):
        drive.set_pulse_rates(math.nan, 0)
    with pytest.raises(ValueError, match="dt=-1"):
        drive.step(-1)


def test_zero_command_brakes_to_rest():
    cfg = RobotConfig()
    drive = DriveTrain(cfg)
    drive.set_pulse_rates(10, 10)
    drive.step(1.0)
    drive.set_pulse_rates(0, 0)
    drive.step(0.5)
    counts = drive.encoder_counts
    drive.step(0.5)
    assert drive.encoder_counts == counts
    assert drive.left.duty == 0.0 and drive.right.duty == 0.0
