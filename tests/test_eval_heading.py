"""Heading from correspondences: histogram voting (6.10.3), epipolar geometry (6.10.2)."""

from __future__ import annotations

import math

import cv2
import numpy as np
import pytest

from exanav.pipeline.evaluation.heading import (
    Outcome,
    camera_matrix,
    decompose_essential,
    epipolar_heading,
    histogram_voting,
    judge,
)


def _pts(dx: np.ndarray, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    b = np.c_[rng.uniform(0, 1024, dx.size), rng.uniform(0, 384, dx.size)]
    return b + np.c_[dx, np.zeros(dx.size)], b


def test_histogram_voting_finds_the_mode_among_outliers(rng):
    dx = np.r_[rng.normal(57.0, 1.5, 40), rng.uniform(-400, 400, 60)]
    a, b = _pts(dx, rng)
    est = histogram_voting(a, b)
    assert est.ok
    assert abs(est.shift_px - 57.0) < 2.0
    assert est.support >= 35 and est.n_matches == 100


def test_histogram_voting_shifted_histograms_catch_a_straddling_peak(rng):
    # a peak at a bin edge of the unshifted histogram (bin width 20): 20 votes at 39..41
    dx = np.r_[np.full(10, 39.5), np.full(10, 40.5), rng.uniform(-300, -100, 10)]
    est = histogram_voting(*_pts(dx, rng))
    assert est.ok and est.support == 20
    assert est.shift_px == pytest.approx(40.0)


@pytest.mark.parametrize(("extra", "ok"), [(2, False), (3, True)])
def test_histogram_voting_margin_e_is_strict(extra, ok, rng):
    # winner h_max = 5 + extra, runner-up h_sec = 5: ok only when h_max > h_sec + 2
    dx = np.r_[np.full(5 + extra, 100.0), np.full(5, -200.0)]
    est = histogram_voting(*_pts(dx, rng), margin=2)
    assert est.ok is ok
    assert (est.support, est.second) == (5 + extra, 5)
    if not ok:
        assert math.isnan(est.shift_px) and "h_max" in est.failure


def test_histogram_voting_ties_and_empty_input_fail(rng):
    flat = histogram_voting(*_pts(np.array([-300.0, -100.0, 100.0, 300.0]), rng), margin=0)
    assert not flat.ok  # h_max == h_sec
    empty = histogram_voting(np.zeros((0, 2)), np.zeros((0, 2)))
    assert not empty.ok and empty.failure == "no correspondences"


def test_histogram_voting_vertical_limit_drops_far_rows(rng):
    a, b = _pts(np.r_[np.full(10, 30.0), np.full(30, -150.0)], rng)
    a[10:, 1] += 200.0  # the -150 votes come from rows 200 px away
    assert histogram_voting(a, b).shift_px == pytest.approx(-150.0)
    assert histogram_voting(a, b, vertical_limit_px=100).shift_px == pytest.approx(30.0)


def test_histogram_voting_validates_arguments():
    pts = np.zeros((3, 2))
    with pytest.raises(ValueError, match="bin_width=0"):
        histogram_voting(pts, pts, bin_width=0)
    with pytest.raises(ValueError, match="margin=-1"):
        histogram_voting(pts, pts, margin=-1)
    with pytest.raises(ValueError, match=r"xy_a has shape \(3,\)"):
        histogram_voting(np.zeros(3), pts)
    with pytest.raises(ValueError, match="same shape"):
        histogram_voting(pts, np.zeros((4, 2)))


def test_judge_outcomes():
    assert judge(10.0, 40.0, 35.0) is Outcome.CORRECT
    assert judge(-10.0, 40.0, 35.0) is Outcome.INCORRECT
    assert judge(float("nan"), 40.0, 35.0) is Outcome.FAILURE
    assert judge(75.0, 40.0, 35.0) is Outcome.CORRECT  # boundary is inclusive
    with pytest.raises(ValueError, match="tolerance_px=0"):
        judge(0.0, 0.0, 0.0)


def test_camera_matrix_is_derived_from_fov_or_px_per_degree():
    K = camera_matrix(1024, 384, px_per_degree=35.0)
    assert K[0, 0] == pytest.approx(35.0 * 180.0 / math.pi)
    assert (K[0, 2], K[1, 2]) == (511.5, 191.5)
    # one degree of yaw moves the centre by px_per_degree pixels (to first order)
    assert K[0, 0] * math.tan(math.radians(1.0)) == pytest.approx(35.0, rel=1e-3)
    K60 = camera_matrix(640, 480, hfov_deg=60.0)
    assert K60[0, 0] == pytest.approx(320.0 / math.tan(math.radians(30.0)))
    with pytest.raises(ValueError, match="hfov_deg=200"):
        camera_matrix(640, 480, hfov_deg=200.0)
    with pytest.raises(ValueError, match="pass hfov_deg or px_per_degree"):
        camera_matrix(640, 480)


def _two_views(yaw_deg: float, t: np.ndarray, rng: np.random.Generator, noise: float = 0.3):
    """Project a random 3-D cloud into view b (K[I|0]) and view a (K[R|t])."""
    K = camera_matrix(1024, 384, px_per_degree=35.0)
    X = np.c_[rng.uniform(-20, 20, 300), rng.uniform(-3, 3, 300), rng.uniform(10, 80, 300)]
    th = math.radians(yaw_deg)
    R = np.array([[math.cos(th), 0, math.sin(th)], [0, 1, 0], [-math.sin(th), 0, math.cos(th)]])
    xb = X @ K.T
    xa = (X @ R.T + t) @ K.T
    xb, xa = xb[:, :2] / xb[:, 2:], xa[:, :2] / xa[:, 2:]
    return xa + rng.normal(0, noise, xa.shape), xb + rng.normal(0, noise, xb.shape), K, R


@pytest.mark.parametrize("yaw_deg", [-4.0, -1.0, 0.0, 1.5, 3.0])
def test_epipolar_heading_recovers_yaw_with_translation(yaw_deg, rng):
    xa, xb, K, _ = _two_views(yaw_deg, np.array([0.5, 0.05, 0.3]), rng)
    est = epipolar_heading(xa, xb, K, seed=3)
    assert est.ok
    assert math.degrees(est.yaw_rad) == pytest.approx(yaw_deg, abs=0.3)
    assert est.shift_px == pytest.approx(K[0, 0] * math.tan(math.radians(yaw_deg)), abs=12.0)
    assert est.support > 200  # inliers in front of both cameras


def test_epipolar_heading_is_deterministic_for_a_seed(rng):
    xa, xb, K, _ = _two_views(2.0, np.array([0.3, 0.0, 0.5]), rng, noise=1.0)
    xa[:60] = rng.uniform(0, 1024, (60, 2))  # 20 % outliers
    runs = {epipolar_heading(xa, xb, K, seed=11).shift_px for _ in range(3)}
    assert len(runs) == 1


def test_decompose_essential_matches_opencv_recover_pose(rng):
    xa, xb, K, R_true = _two_views(2.5, np.array([0.4, -0.05, 0.6]), rng, noise=0.0)
    E, _ = cv2.findEssentialMat(xb, xa, K, cv2.RANSAC, 0.999, 0.5)
    Kinv = np.linalg.inv(K)
    n1 = (np.c_[xb, np.ones(len(xb))] @ Kinv.T)[:, :2]
    n2 = (np.c_[xa, np.ones(len(xa))] @ Kinv.T)[:, :2]
    R, t, in_front = decompose_essential(E[:3], n1, n2)
    _, R_cv, t_cv, _ = cv2.recoverPose(E[:3], xb, xa, K)
    np.testing.assert_allclose(R, R_cv, atol=1e-9)
    np.testing.assert_allclose(t, t_cv.ravel(), atol=1e-9)
    np.testing.assert_allclose(R, R_true, atol=2e-3)
    assert in_front == len(xa)


def test_epipolar_heading_fails_politely():
    K = camera_matrix(1024, 384, px_per_degree=35.0)
    few = epipolar_heading(np.zeros((5, 2)), np.zeros((5, 2)), K)
    assert not few.ok and "5 correspondences < 8" in few.failure
    same = np.tile([[100.0, 100.0]], (20, 1))
    assert not epipolar_heading(same, same, K).ok  # all points identical: no geometry
    with pytest.raises(ValueError, match="min_inliers=5"):
        epipolar_heading(same, same, K, min_inliers=5)
    with pytest.raises(ValueError, match=r"K has shape \(2, 2\)"):
        epipolar_heading(same, same, np.eye(2))
