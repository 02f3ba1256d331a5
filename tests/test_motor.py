from __future__ import annotations

import math

import pytest

from exanav.robot.config import RobotConfig
from exanav.robot.motor import DCMotor


def test_ratings_reproduced():
    cfg = RobotConfig()
    motor = DCMotor(cfg)
    for _ in range(2000):
        motor.step(1.0, 0.001)
    # no load at full duty: 160 rpm drawing 0.3 A
    assert motor.speed_rad_s * 60 / (2 * math.pi) == pytest.approx(160.0, rel=1e-6)
    assert motor.current_a == pytest.approx(0.3, rel=1e-3)
    stalled = DCMotor(cfg)
    stalled.step(1.0, 1e-9)
    assert stalled.current_a == pytest.approx(cfg.motor_stall_current_a, rel=1e-3)
    # stall torque: Kt * I_stall, the rated 7.2 kg cm within 5 %
    assert stalled.ke * cfg.motor_stall_current_a == pytest.approx(7.2 * 9.81 / 100, rel=0.05)


def test_exact_integration_independent_of_step_size():
    a, b = DCMotor(), DCMotor()
    a.step(0.6, 0.1)
    for _ in range(1000):
        b.step(0.6, 0.0001)
    assert a.speed_rad_s == pytest.approx(b.speed_rad_s, rel=1e-9)
    assert a.position_rad == pytest.approx(b.position_rad, rel=1e-9)


def test_first_order_response_and_linearity():
    motor = DCMotor()
    tau = motor.time_constant_s
    motor.step(0.5, tau)
    assert motor.speed_rad_s == pytest.approx(motor.steady_speed_rad_s(0.5) * (1 - math.exp(-1)))
    rev = DCMotor()
    rev.step(-0.5, tau)
    assert rev.speed_rad_s == pytest.approx(-motor.speed_rad_s)
    assert rev.position_rad == pytest.approx(-motor.position_rad)


def test_load_torque_slows_the_motor():
    motor = DCMotor()
    motor.load_torque_nm = 0.2
    motor.step(1.0, 2.0)
    free = DCMotor()
    free.step(1.0, 2.0)
    assert 0 < motor.speed_rad_s < free.speed_rad_s
    assert motor.current_a > free.current_a


def test_duty_clipped_and_validated():
    a, b = DCMotor(), DCMotor()
    a.step(5.0, 0.05)
    b.step(1.0, 0.05)
    assert a.speed_rad_s == b.speed_rad_s
    with pytest.raises(ValueError, match="duty=nan"):
        a.step(math.nan, 0.01)
    with pytest.raises(ValueError, match=r"dt=-0\.1"):
        a.step(0.1, -0.1)
    assert a.step(0.3, 0.0) == a.speed_rad_s


def test_config_validation_names_the_field():
    with pytest.raises(ValueError, match="no_load_rpm=0"):
        RobotConfig(no_load_rpm=0)
    with pytest.raises(ValueError, match="pid_form='x'"):
        RobotConfig(pid_form="x")
    with pytest.raises(ValueError, match="no field"):
        RobotConfig().with_(bogus=1)
    assert RobotConfig().metres_per_pulse == pytest.approx(0.3197e-3, rel=1e-3)
    assert RobotConfig.fig_3_10().reachable_pulses_per_period > 30
