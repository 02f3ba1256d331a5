"""Exact commands of the control law (thesis section 4.8) for given middle points.

The signs and the mirror symmetry are in test_path_units.py; here every case pins the
value of ``v`` and ``w``, computed by hand from ``w = -alpha * sum(x_i - (W - 1) / 2)``
and, for ``v``, ``beta n - |w|`` ("subtract") or ``(beta n)^2 / (beta n + |w|)``
("inverse"), both before the clips.
"""

from __future__ import annotations

import numpy as np
import pytest

from exanav.pipeline.path_following.control import SLOWDOWNS, control_law
from exanav.robot.types import Command

# small gains so that neither clip is reached unless a case asks for it
GAINS = {"alpha": 0.001, "beta": 0.02, "max_v": 1.0, "max_w": 1.0}


def law(x, width=101, **overrides):
    return control_law(np.asarray(x, dtype=np.float64), width, **{**GAINS, **overrides})


def test_slowdowns_are_the_two_documented_rules():
    assert SLOWDOWNS == ("subtract", "inverse")


def test_default_rule_is_the_printed_formula():
    # width 101: centre column 50; offsets 10 + 20 = 30 px -> w = -0.03 rad/s
    assert law([60.0, 70.0]) == law([60.0, 70.0], slowdown="subtract")


@pytest.mark.parametrize(
    ("x", "slowdown", "v", "w"),
    [
        # centre 50: offsets +10, +20 -> w = -0.001 * 30; beta n = 0.04
        ([60.0, 70.0], "subtract", 0.04 - 0.03, -0.03),
        ([60.0, 70.0], "inverse", 0.04**2 / (0.04 + 0.03), -0.03),
        # path left of centre: offsets -10, -25 -> w = +0.035
        ([40.0, 25.0], "subtract", 0.04 - 0.035, 0.035),
        ([40.0, 25.0], "inverse", 0.04**2 / (0.04 + 0.035), 0.035),
        # three points, offsets -5, 0, +2 -> w = +0.003; beta n = 0.06
        ([45.0, 50.0, 52.0], "subtract", 0.06 - 0.003, 0.003),
        ([45.0, 50.0, 52.0], "inverse", 0.06**2 / (0.06 + 0.003), 0.003),
        # one point exactly on the centre column: straight ahead at beta
        ([50.0], "subtract", 0.02, 0.0),
        ([50.0], "inverse", 0.02, 0.0),
    ],
)
def test_command_for_middle_points(x, slowdown, v, w):
    cmd = law(x, slowdown=slowdown)
    assert cmd.v == pytest.approx(v, rel=1e-12, abs=1e-15)
    assert cmd.w == pytest.approx(w, rel=1e-12, abs=1e-15)


def test_centre_is_between_pixel_centres():
    # width 100: centre (100 - 1) / 2 = 49.5, not W / 2 = 50
    cmd = law([49.5, 49.5], width=100)
    assert cmd == Command(v=0.04, w=0.0)
    assert law([50.0], width=100).w == pytest.approx(-0.0005, rel=1e-12)


def test_one_pixel_wide_image_is_accepted():
    # W = 1: the only column 0 is the centre
    assert law([0.0], width=1) == Command(v=0.02, w=0.0)


def test_a_single_middle_point_drives():
    cmd = law([60.0])
    assert cmd.v == pytest.approx(0.02 - 0.01, rel=1e-12)
    assert cmd.w == pytest.approx(-0.01, rel=1e-12)


def test_no_middle_points_stop():
    assert law([]) == Command(0.0, 0.0)
    assert law(np.zeros((0, 3))) == Command.stop()


def test_sum_is_taken_in_float64():
    # float32 would sum 2^24 + 1 + 1 to 2^24 and lose the 2 px
    x = np.array([2.0**24, 1.0, 1.0], dtype=np.float32)
    width = 2 * 2**24 + 1  # centre 2^24
    cmd = control_law(x, width, alpha=1.0, beta=1e9, max_v=1e9, max_w=1e12)
    expected_w = -(2.0**24 + 2.0 - 3 * 2.0**24)
    assert cmd.w == expected_w


def test_a_column_of_points_is_flattened():
    # (n, 1) middle points are n points, not one row
    assert law(np.array([[60.0], [70.0]])) == law([60.0, 70.0])


@pytest.mark.parametrize("slowdown", SLOWDOWNS)
def test_linear_speed_is_clipped_to_max_v(slowdown):
    # 100 points on the centre: beta n = 2 m/s, max_v = 0.5
    cmd = law(np.full(100, 50.0), max_v=0.5, slowdown=slowdown)
    assert cmd == Command(v=0.5, w=0.0)


@pytest.mark.parametrize("slowdown", SLOWDOWNS)
def test_speed_exactly_at_max_v_is_kept(slowdown):
    cmd = law([50.0, 50.0], max_v=0.04, slowdown=slowdown)
    assert cmd == Command(v=0.04, w=0.0)


def test_subtract_stops_on_a_sharp_turn_and_inverse_drives_the_arc():
    # offsets 40 + 40 = 80 px -> w = -0.08 > beta n = 0.04
    sub = law([90.0, 90.0], slowdown="subtract")
    inv = law([90.0, 90.0], slowdown="inverse")
    assert sub == Command(v=0.0, w=pytest.approx(-0.08, rel=1e-12))
    assert inv.v == pytest.approx(0.04**2 / (0.04 + 0.08), rel=1e-12)
    assert inv.w == pytest.approx(-0.08, rel=1e-12)


@pytest.mark.parametrize("sign", [1.0, -1.0])
def test_angular_speed_is_clipped_both_ways_and_v_uses_the_unclipped_w(sign):
    # offsets 2 x 40 px with alpha 0.01 -> |w| = 0.8 before the clip at 0.25
    x = [50.0 + sign * 40.0] * 2
    inv = law(x, alpha=0.01, max_w=0.25, slowdown="inverse")
    assert inv.w == -sign * 0.25
    assert inv.v == pytest.approx(0.04**2 / (0.04 + 0.8), rel=1e-12)
    sub = law(x, alpha=0.01, max_w=0.25, slowdown="subtract")
    assert sub == Command(v=0.0, w=-sign * 0.25)


def test_angular_speed_exactly_at_max_w_is_kept():
    cmd = law([60.0, 70.0], max_w=0.03)
    assert cmd.w == pytest.approx(-0.03, rel=1e-12)
    cmd = law([40.0, 30.0], max_w=0.03)
    assert cmd.w == pytest.approx(0.03, rel=1e-12)


@pytest.mark.parametrize("width", [0, -1])
def test_width_below_one_pixel_is_refused(width):
    with pytest.raises(ValueError, match=rf"^width={width} must be >= 1 pixel$"):
        law([0.0], width=width)


@pytest.mark.parametrize("name", ["alpha", "beta", "max_v", "max_w"])
@pytest.mark.parametrize("value", [0.0, -0.5, float("nan")])
def test_non_positive_gains_are_refused_by_name(name, value):
    with pytest.raises(ValueError, match=rf"^{name}={value} must be > 0$"):
        law([50.0], **{name: value})


def test_unknown_slowdown_is_refused_listing_the_choices():
    with pytest.raises(
        ValueError, match=r"^slowdown='divide'; choose one of subtract, inverse$"
    ):
        law([50.0], slowdown="divide")
