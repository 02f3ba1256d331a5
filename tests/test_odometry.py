from __future__ import annotations

import math

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from exanav.robot.config import RobotConfig
from exanav.robot.drive import DriveTrain
from exanav.robot.odometry import (
    Odometry,
    integrate,
    pulse_rates_to_velocity,
    velocity_to_pulse_rates,
    wrap_angle,
)
from exanav.robot.types import Pose2D

CFG = RobotConfig()


def drive_counts(odo: Odometry, rate_l: int, rate_r: int, periods: int, start=(0, 0)):
    """Feed the odometry counters of wheels turning at constant whole-pulse rates."""
    cl, cr = start
    for _ in range(periods):
        cl += rate_l
        cr += rate_r
        odo.update(cl, cr)
    return cl, cr


def pose_error(a: Pose2D, b: Pose2D) -> float:
    return math.hypot(a.x - b.x, a.y - b.y)


def test_straight_line_exact():
    odo = Odometry(CFG)
    drive_counts(odo, 12, 12, 1000)
    d = 12 * 1000 * CFG.metres_per_pulse
    assert odo.pose.x == pytest.approx(d, rel=1e-12)
    assert abs(odo.pose.y) < 1e-12 and abs(odo.pose.theta) < 1e-12
    assert odo.distance_m == pytest.approx(d)


@pytest.mark.parametrize(("rate_l", "rate_r"), [(10, 14), (20, 3), (-7, 9), (25, 24)])
def test_arc_matches_circle(rate_l, rate_r):
    odo = Odometry(CFG)
    n = 900
    drive_counts(odo, rate_l, rate_r, n)
    m = CFG.metres_per_pulse
    dl, dr = rate_l * n * m, rate_r * n * m
    theta = (dr - dl) / CFG.track_m
    radius = 0.5 * (dl + dr) / theta
    expected = Pose2D(radius * math.sin(theta), radius * (1 - math.cos(theta)), wrap_angle(theta))
    distance = abs(0.5 * (dl + dr)) + abs(theta) * CFG.track_m / 2
    assert pose_error(odo.pose, expected) < 1e-3 * distance  # the bar: 0.1 % of distance
    assert pose_error(odo.pose, expected) < 1e-9  # exact arcs are in fact exact
    assert abs(wrap_angle(odo.pose.theta - expected.theta)) < 1e-9


def test_spin_on_the_spot():
    odo = Odometry(CFG)
    drive_counts(odo, -9, 9, 700)
    theta = 2 * 9 * 700 * CFG.metres_per_pulse / CFG.track_m
    assert math.hypot(odo.pose.x, odo.pose.y) < 1e-12
    assert odo.pose.theta == pytest.approx(wrap_angle(theta), abs=1e-9)
    assert odo.rotation_rad == pytest.approx(theta, rel=1e-12)
    assert odo.distance_m == 0.0


@settings(max_examples=60, deadline=None, derandomize=True)
@given(
    st.floats(-0.5, 0.5),
    st.floats(-0.5, 0.5),
    st.floats(0.1, 0.3),
    st.integers(1, 50),
)
def test_splitting_an_arc_changes_nothing(dl, dr, track, parts):
    whole = integrate(Pose2D(0.1, -0.2, 0.3), dl, dr, track)
    pose = Pose2D(0.1, -0.2, 0.3)
    for _ in range(parts):
        pose = integrate(pose, dl / parts, dr / parts, track)
    assert pose_error(pose, whole) < 1e-9
    assert abs(wrap_angle(pose.theta - whole.theta)) < 1e-9


def test_tiny_turns_keep_precision():
    pose = integrate(Pose2D(), 1.0, 1.0 + 1e-12, 0.19)
    assert pose.x == pytest.approx(1.0, rel=1e-12)
    assert pose.y == pytest.approx(0.5e-12 / 0.19, rel=1e-6)


def test_counter_wraparound():
    odo = Odometry(CFG, counts=(2**31 - 5, -(2**31) + 5))
    odo.update(-(2**31) + 5, 2**31 - 5)  # +10 and -10 pulses through the wrap
    assert odo.rotation_rad == pytest.approx(20 * CFG.metres_per_pulse / CFG.track_m)


def test_reset_keeps_counters():
    odo = Odometry(CFG)
    drive_counts(odo, 5, 5, 10)
    odo.reset(Pose2D(1, 2, 0.5))
    assert odo.counts == (50, 50) and odo.pose == Pose2D(1, 2, 0.5) and odo.distance_m == 0
    odo.update(50, 50)
    assert odo.pose == Pose2D(1, 2, 0.5)


@settings(max_examples=80, deadline=None, derandomize=True)
@given(st.floats(-1.0, 1.0), st.floats(-6.0, 6.0))
def test_inverse_kinematics_round_trip(v, w):
    left, right = velocity_to_pulse_rates(v, w, CFG)
    v2, w2 = pulse_rates_to_velocity(left, right, CFG)
    assert v2 == pytest.approx(v, abs=1e-12) and w2 == pytest.approx(w, abs=1e-12)


def test_inverse_kinematics_values():
    # 30 pulses per 8.1 ms is 1.18 m/s (the thesis rounds it to "1.30 m/s")
    assert pulse_rates_to_velocity(30, 30, CFG)[0] == pytest.approx(1.184, abs=1e-3)
    left, right = velocity_to_pulse_rates(0.0, 1.0, CFG)
    assert left == pytest.approx(-right)
    with pytest.raises(ValueError, match="must be finite"):
        velocity_to_pulse_rates(math.inf, 0, CFG)
    with pytest.raises(ValueError, match="track_m=0"):
        integrate(Pose2D(), 0, 0, 0)


def test_odometry_tracks_the_drivetrain():
    """Closed loop: DriveTrain true wheel travel vs odometry from its encoders."""
    drive = DriveTrain(CFG)
    odo = Odometry(CFG)
    truth = Pose2D()
    last = (0.0, 0.0)
    drive.set_pulse_rates(*velocity_to_pulse_rates(0.3, 0.8, CFG))
    for _ in range(400):
        drive.step(CFG.pid_period_s)
        odo.update(*drive.encoder_counts)
        travel = drive.wheel_travel_m
        truth = integrate(truth, travel[0] - last[0], travel[1] - last[1], CFG.track_m)
        last = travel
    # only quantisation (< 1 pulse per wheel) separates them
    assert pose_error(odo.pose, truth) < 2 * CFG.metres_per_pulse
