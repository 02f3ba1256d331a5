"""Heading (relative rotation) from one image pair, two ways (thesis section 6.10).

Both methods take tentative correspondences: ``xy_a[i]`` in image ``a`` matches
``xy_b[i]`` in image ``b`` (pixel (col, row)). Their answer is the horizontal shift
``x_a - x_b`` [px] of the scene between the images, the quantity the ground truth gives
(``O_a - O_b``), or a failure: the method declined.

- :func:`histogram_voting` (6.10.3): n histograms of bin width n over the horizontal
  displacements, the winner's highest bin averaged; failure when ``h_max <= h_sec + e``.
- :func:`epipolar_heading` (6.10.2): RANSAC fundamental matrix, essential matrix
  ``E = K^T F K``, its four decompositions, the cheirality test, yaw from ``R``.

The camera intrinsics of the Stromovka images are not published: :func:`camera_matrix`
derives a pinhole ``K`` from the image size and either a horizontal field of view or the
``px_per_degree`` scale of the evaluation (focal length ``px_per_degree * 180 / pi``,
which makes one degree at the image centre ``px_per_degree`` pixels).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from enum import StrEnum

import cv2
import numpy as np

__all__ = [
    "HeadingEstimate",
    "Outcome",
    "camera_matrix",
    "decompose_essential",
    "epipolar_heading",
    "histogram_voting",
    "judge",
]


class Outcome(StrEnum):
    """The three outcomes of thesis section 6.11.2."""

    CORRECT = "correct"
    INCORRECT = "incorrect"
    FAILURE = "failure"


@dataclass(frozen=True)
class HeadingEstimate:
    """A heading estimate from one pair.

    Attributes
    ----------
    shift_px : float
        Estimated ``x_a - x_b`` [px]; NaN when the method failed.
    failure : str or None
        Why the method declined (None on success).
    n_matches : int
        Tentative correspondences given to the method.
    support : int or float
        Histogram voting: ``h_max`` (a float with weighted votes); epipolar: RANSAC
        inliers in front of both cameras.
    second : int or float
        Histogram voting: ``h_sec``; epipolar: RANSAC inliers of F.
    yaw_rad : float
        Epipolar: yaw of ``R`` [rad] (positive turns the scene right in ``a``); histogram
        voting: NaN.
    """

    shift_px: float
    failure: str | None
    n_matches: int
    support: float = 0
    second: float = 0
    yaw_rad: float = math.nan

    @property
    def ok(self) -> bool:
        """True when the method gave an answer."""
        return self.failure is None


def judge(shift_px: float, truth_px: float, tolerance_px: float) -> Outcome:
    """Judge one estimate against the ground truth.

    Parameters
    ----------
    shift_px : float
        The estimate [px]; NaN means the method declined.
    truth_px : float
        The ground truth [px].
    tolerance_px : float
        The largest error still judged correct [px] (20, 35, or 2 degrees in px).

    Returns
    -------
    Outcome
        FAILURE for NaN, CORRECT when ``|shift - truth| <= tolerance``, else INCORRECT.
    """
    if not tolerance_px > 0:
        raise ValueError(f"tolerance_px={tolerance_px} must be > 0 (pixels, e.g. 35)")
    if not math.isfinite(shift_px):
        return Outcome.FAILURE
    if abs(shift_px - truth_px) <= tolerance_px:
        return Outcome.CORRECT
    return Outcome.INCORRECT


def _as_points(name: str, xy: np.ndarray) -> np.ndarray:
    pts = np.asarray(xy, dtype=np.float64)
    if pts.ndim != 2 or pts.shape[1] != 2:
        raise ValueError(f"{name} has shape {pts.shape}; pass (M, 2) pixel (col, row) points")
    return pts


def histogram_voting(
    xy_a: np.ndarray,
    xy_b: np.ndarray,
    bin_width: int = 20,
    margin: float | None = 2,
    *,
    vertical_limit_px: float | None = None,
    weights: np.ndarray | None = None,
) -> HeadingEstimate:
    """Estimate the horizontal shift by histogram voting (thesis 6.10.3).

    Parameters
    ----------
    xy_a, xy_b : ndarray of shape (M, 2)
        Matched pixel positions (col, row) in images ``a`` and ``b``.
    bin_width : int
        ``n``: the number of shifted histograms and their bin width [px] (20, as the
        thesis's navigation histogram of section 5.3.5).
    margin : int or None
        ``e``: failure when ``h_max <= h_sec + e`` (2 in the thesis). None: never fail
        on the histogram (a tie goes to the lowest tied bin), as the GRIEF evaluation
        (``tools/match_all.cpp`` has no failure outcome); only a pair without
        correspondences is then a failure.
    vertical_limit_px : float or None
        Ignore correspondences whose rows differ by this much or more (None: keep all).
    weights : ndarray of shape (M,) or None
        Each correspondence's vote (None: 1 each, the thesis); bins sum the weights, so
        ``h_max``, ``h_sec`` and ``e`` are in units of one unit vote
        (:class:`exanav.pipeline.landmarks.matching.VoteConfig`).

    Returns
    -------
    HeadingEstimate
        ``shift_px`` is the weighted mean ``x_a - x_b`` of the winning bin;
        ``support = h_max``, ``second = h_sec``.

    Notes
    -----
    Histogram ``H_i`` (``i = 0 .. n-1``) counts ``floor((d_j + i) / n)`` over the
    displacements ``d_j = x_a - x_b``. The histogram with the highest bin wins (the
    lowest ``i`` on a tie); ``h_sec`` is its second highest bin, which equals ``h_max``
    when two bins tie, so a tie is a failure.
    """
    a = _as_points("xy_a", xy_a)
    b = _as_points("xy_b", xy_b)
    if a.shape != b.shape:
        raise ValueError(f"xy_a {a.shape} and xy_b {b.shape} must have the same shape")
    if int(bin_width) != bin_width or bin_width < 1:
        raise ValueError(f"bin_width={bin_width} must be a positive integer (pixels, e.g. 20)")
    if margin is not None and not (math.isfinite(margin) and margin >= 0):
        raise ValueError(
            f"margin={margin} must be a number >= 0 (the thesis uses e = 2), or None "
            "for no failure outcome (GRIEF)"
        )
    if weights is None:
        w = np.ones(a.shape[0])
    else:
        w = np.asarray(weights, dtype=np.float64)
        if w.shape != (a.shape[0],) or not np.all(np.isfinite(w)) or np.any(w <= 0):
            raise ValueError(
                f"weights shape={w.shape} must be ({a.shape[0]},), one finite weight > 0 "
                "per correspondence"
            )
    n = int(bin_width)
    if vertical_limit_px is not None:
        keep = np.abs(a[:, 1] - b[:, 1]) < vertical_limit_px
        a, b, w = a[keep], b[keep], w[keep]
    d = a[:, 0] - b[:, 0]
    if d.size == 0:
        return HeadingEstimate(math.nan, "no correspondences", 0)
    best_max, best_counts, best_idx = -1.0, np.zeros(0), np.zeros(0, np.int64)
    for i in range(n):
        idx = np.floor((d + i) / n).astype(np.int64)
        # bincount sums each bin in input order: the same sums on every run
        counts = np.bincount(idx - idx.min(), weights=w)
        top = float(counts.max())
        if top > best_max:
            best_max, best_counts, best_idx = top, counts, idx
    ordered = np.sort(best_counts)[::-1]
    h_max = _count(ordered[0])
    h_sec = _count(ordered[1]) if ordered.size > 1 else 0
    if margin is not None and h_max <= h_sec + margin:
        return HeadingEstimate(
            math.nan, f"h_max={h_max} <= h_sec={h_sec} + e={margin}", int(d.size), h_max, h_sec
        )
    winner = int(np.argmax(best_counts)) + int(best_idx.min())
    inside = best_idx == winner
    shift = float(np.sum(d[inside] * w[inside]) / np.sum(w[inside]))
    return HeadingEstimate(shift, None, int(d.size), h_max, h_sec)


def _count(value: float) -> float | int:
    """Return a bin's votes: an int when whole (unit votes), else the weighted float."""
    return int(value) if float(value).is_integer() else float(value)


def camera_matrix(
    width: int,
    height: int,
    *,
    hfov_deg: float | None = None,
    px_per_degree: float | None = None,
) -> np.ndarray:
    """Derive a pinhole camera matrix from the image size (no published calibration).

    Parameters
    ----------
    width, height : int
        Image size [px].
    hfov_deg : float or None
        Horizontal field of view [deg]: ``f = (width / 2) / tan(hfov / 2)``.
    px_per_degree : float or None
        Used when ``hfov_deg`` is None: ``f = px_per_degree * 180 / pi``, so one degree
        of yaw moves the image centre by ``px_per_degree`` pixels.

    Returns
    -------
    ndarray of shape (3, 3), float64
        ``[[f, 0, cx], [0, f, cy], [0, 0, 1]]`` with the principal point at the centre.
    """
    if width < 2 or height < 2:
        raise ValueError(f"image size {width}x{height} must be at least 2x2 pixels")
    if hfov_deg is not None:
        if not 0 < hfov_deg < 180:
            raise ValueError(f"hfov_deg={hfov_deg} must be in (0, 180) degrees")
        f = (width / 2.0) / math.tan(math.radians(hfov_deg) / 2.0)
    elif px_per_degree is not None:
        if not px_per_degree > 0:
            raise ValueError(f"px_per_degree={px_per_degree} must be > 0 (e.g. 35)")
        f = px_per_degree * 180.0 / math.pi
    else:
        raise ValueError("pass hfov_deg or px_per_degree to derive the focal length")
    return np.array([[f, 0.0, (width - 1) / 2.0], [0.0, f, (height - 1) / 2.0], [0.0, 0.0, 1.0]])


def _triangulate_depths(
    R: np.ndarray, t: np.ndarray, n1: np.ndarray, n2: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Depths of linearly triangulated points in camera 1 ([I|0]) and camera 2 ([R|t]).

    ``n1``, ``n2``: (N, 2) normalised image coordinates. Returns two (N,) arrays.
    """
    P1 = np.hstack([np.eye(3), np.zeros((3, 1))])
    P2 = np.hstack([R, t.reshape(3, 1)])
    A = np.empty((n1.shape[0], 4, 4))
    A[:, 0] = n1[:, :1] * P1[2] - P1[0]
    A[:, 1] = n1[:, 1:] * P1[2] - P1[1]
    A[:, 2] = n2[:, :1] * P2[2] - P2[0]
    A[:, 3] = n2[:, 1:] * P2[2] - P2[1]
    X = np.linalg.svd(A)[2][:, -1, :]  # (N, 4) homogeneous points
    w = X[:, 3]
    depth1 = X[:, 2] * w  # sign of X3 * X4 (the thesis's test)
    depth2 = (X @ P2.T)[:, 2] * w
    return depth1, depth2


def decompose_essential(
    E: np.ndarray, n1: np.ndarray, n2: np.ndarray
) -> tuple[np.ndarray, np.ndarray, int]:
    """Pick ``(R, t)`` from the four decompositions of ``E`` by the cheirality test.

    Parameters
    ----------
    E : ndarray of shape (3, 3)
        Essential matrix with ``x2^T E x1 = 0`` for normalised points.
    n1, n2 : ndarray of shape (N, 2)
        Normalised image coordinates (``K^-1 x``) of correspondences in views 1 and 2.

    Returns
    -------
    R : ndarray of shape (3, 3)
        Rotation of view 2 relative to view 1 (``P2 = [R | t]``).
    t : ndarray of shape (3,)
        Unit translation.
    in_front : int
        How many of the points lie in front of both cameras for that choice.

    Notes
    -----
    ``E = U diag(1, 1, 0) V^T`` gives ``R = U W V^T`` or ``U W^T V^T`` and ``t = +-u3``
    (thesis Theorem 1). Each candidate triangulates every point; the one with the most
    points with ``X3 X4 > 0`` and ``(P2 X)3 X4 > 0`` wins (the thesis tests one point;
    counting all makes the choice robust to a single outlier).
    """
    U, _, Vt = np.linalg.svd(E)
    if np.linalg.det(U) < 0:
        U = -U
    if np.linalg.det(Vt) < 0:
        Vt = -Vt
    W = np.array([[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])
    best = (np.eye(3), np.zeros(3), -1)
    for R in (U @ W @ Vt, U @ W.T @ Vt):
        for t in (U[:, 2], -U[:, 2]):
            z1, z2 = _triangulate_depths(R, t, n1, n2)
            count = int(np.count_nonzero((z1 > 0) & (z2 > 0)))
            if count > best[2]:
                best = (R, t, count)
    return best


def epipolar_heading(
    xy_a: np.ndarray,
    xy_b: np.ndarray,
    K: np.ndarray,
    *,
    ransac_threshold_px: float = 1.0,
    confidence: float = 0.99,
    min_inliers: int = 8,
    seed: int = 0,
) -> HeadingEstimate:
    """Estimate the heading from epipolar geometry (thesis 6.10.2).

    Parameters
    ----------
    xy_a, xy_b : ndarray of shape (M, 2)
        Matched pixel positions (col, row) in images ``a`` and ``b``.
    K : ndarray of shape (3, 3)
        Camera matrix shared by both images (see :func:`camera_matrix`).
    ransac_threshold_px : float
        RANSAC distance to the epipolar line for an inlier [px].
    confidence : float
        RANSAC confidence in (0, 1).
    min_inliers : int
        Failure below this many correspondences or RANSAC inliers (8, the 8-point
        algorithm's minimum).
    seed : int
        Seeds OpenCV's RANSAC so the result is deterministic.

    Returns
    -------
    HeadingEstimate
        ``yaw_rad`` from ``R`` and ``shift_px = f * tan(yaw)``, the horizontal shift of a
        distant point at the image centre under that rotation.

    Notes
    -----
    View 1 is ``b`` (``P = K[I|0]``) and view 2 is ``a`` (``P' = K[R|t]``), so that for a
    pure rotation ``x_a = K R K^-1 x_b``. The yaw is the rotation about the camera's
    vertical axis, ``atan2(R[0, 2], R[2, 2])``; with ``R = R_y(yaw)`` a point ahead in ``b``
    lands at ``cx + f tan(yaw)`` in ``a``.
    """
    a = _as_points("xy_a", xy_a)
    b = _as_points("xy_b", xy_b)
    if a.shape != b.shape:
        raise ValueError(f"xy_a {a.shape} and xy_b {b.shape} must have the same shape")
    K = np.asarray(K, dtype=np.float64)
    if K.shape != (3, 3):
        raise ValueError(f"K has shape {K.shape}; pass a (3, 3) camera matrix")
    if not 0 < confidence < 1:
        raise ValueError(f"confidence={confidence} must be in (0, 1), e.g. 0.99")
    if min_inliers < 8:
        raise ValueError(f"min_inliers={min_inliers} must be >= 8 (the 8-point algorithm)")
    m = a.shape[0]
    if m < min_inliers:
        return HeadingEstimate(math.nan, f"{m} correspondences < {min_inliers}", m)
    cv2.setRNGSeed(int(seed))
    F, mask = cv2.findFundamentalMat(
        b.astype(np.float32),
        a.astype(np.float32),
        cv2.FM_RANSAC,
        float(ransac_threshold_px),
        float(confidence),
    )
    if F is None or F.shape != (3, 3) or mask is None:
        return HeadingEstimate(math.nan, "no fundamental matrix", m)
    inliers = mask.ravel().astype(bool)
    n_in = int(inliers.sum())
    if n_in < min_inliers:
        return HeadingEstimate(math.nan, f"{n_in} RANSAC inliers < {min_inliers}", m, 0, n_in)
    E = K.T @ F @ K
    Kinv = np.linalg.inv(K)
    n1 = (np.c_[b[inliers], np.ones(n_in)] @ Kinv.T)[:, :2]
    n2 = (np.c_[a[inliers], np.ones(n_in)] @ Kinv.T)[:, :2]
    R, _, in_front = decompose_essential(E, n1, n2)
    if in_front == 0:
        return HeadingEstimate(math.nan, "no decomposition passes cheirality", m, 0, n_in)
    yaw = math.atan2(R[0, 2], R[2, 2])
    if abs(yaw) >= math.pi / 2:
        return HeadingEstimate(math.nan, f"yaw {math.degrees(yaw):.1f} deg", m, in_front, n_in)
    shift = float(K[0, 0] * math.tan(yaw))
    return HeadingEstimate(shift, None, m, in_front, n_in, yaw)
