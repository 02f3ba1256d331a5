"""Which correspondences vote in histogram voting: the matches, or k nearest neighbours.

Histogram voting (thesis 6.10.3, :func:`pipeline.evaluation.heading.histogram_voting`)
counts the horizontal displacements of tentative correspondences. The thesis and the
GRIEF evaluation take those from a filtered matcher (ratio test; GRIEF: mutual nearest
neighbours), which keeps one correspondence per feature at most and drops every feature
whose true partner is not its single nearest descriptor. Across seasons that is most of
them: on the Stromovka set at 1600 STAR+BRIEF features only about a quarter of the
mutual matches lie within 10 px of the true shift, and in the pairs that GRIEF's
protocol gets wrong the true peak has 10 to 20 votes against a wrong one of 15 to 25.

:data:`VOTINGS` ``"knn"`` lets every feature of either image vote with each of its
``k`` nearest descriptors in the other image (no ratio test, no mutual check; a pair
that is among the ``k`` nearest both ways votes twice). A wrong candidate lands at a
displacement that is spread over the whole image width, so it adds a near-flat floor
to the histogram, while the true partner, when it is the second, third or fourth
nearest, still lands in the true bin: the peak gains more than the floor. The vote
itself is unchanged (the same shifted histograms, the same ``e`` rule and row limit).

``k`` was chosen on the data by leave-one-location-out (docs/FEATURES.md).
"""

from __future__ import annotations

import cv2
import numpy as np

from pipeline.evaluation.heading import HeadingEstimate, histogram_voting

__all__ = ["DEFAULT_KNN", "VOTINGS", "knn_correspondences", "knn_histogram_voting"]

#: ``"matches"``: the protocol's matches vote (thesis, GRIEF); ``"knn"``: every feature
#: votes with its k nearest neighbours, both directions.
VOTINGS: tuple[str, ...] = ("matches", "knn")
#: The k chosen by leave-one-location-out on the Stromovka set (every fold chose 4).
DEFAULT_KNN = 4


def _nearest(query: np.ndarray, train: np.ndarray, k: int, binary: bool) -> np.ndarray:
    """Return (Q * k', 2) rows ``(query row, train row)`` of the k nearest, k' <= k."""
    matcher = cv2.BFMatcher(cv2.NORM_HAMMING if binary else cv2.NORM_L2)
    rows = [
        (m.queryIdx, m.trainIdx) for cands in matcher.knnMatch(query, train, k=k) for m in cands
    ]
    return np.asarray(rows, dtype=np.int64).reshape(-1, 2)


def knn_correspondences(
    desc_a: np.ndarray,
    desc_b: np.ndarray,
    k: int = DEFAULT_KNN,
    *,
    binary: bool = True,
    both: bool = True,
) -> tuple[np.ndarray, np.ndarray]:
    """Candidate correspondences: every descriptor with its ``k`` nearest on the other side.

    Parameters
    ----------
    desc_a, desc_b : ndarray of shape (N, D) and (M, D)
        Descriptors of images ``a`` and ``b`` (uint8 packed bits if ``binary``, else
        float32).
    k : int
        Neighbours per descriptor (>= 1).
    binary : bool
        Hamming distance (True) or L2 (False, SIFT).
    both : bool
        Also take every row of ``desc_b`` with its ``k`` nearest rows of ``desc_a``.

    Returns
    -------
    idx_a, idx_b : ndarrays of shape (V,), int64
        ``a[idx_a[v]] <-> b[idx_b[v]]``; the ``a -> b`` candidates first (in query order,
        nearest first), then the ``b -> a`` ones. A pair found both ways appears twice.

    Raises
    ------
    ValueError
        If ``k`` is not a positive integer or the descriptors are malformed.

    Notes
    -----
    Uses OpenCV's brute-force ``knnMatch`` (the engine of
    :func:`pipeline.landmarks.matching.knn2`, which stops at two neighbours); with fewer
    than ``k`` rows on the other side every row is a neighbour.
    """
    if int(k) != k or k < 1:
        raise ValueError(f"k={k} must be a positive integer (nearest neighbours, e.g. 4)")
    a = np.asarray(desc_a)
    b = np.asarray(desc_b)
    for name, d in (("desc_a", a), ("desc_b", b)):
        if d.ndim != 2:
            raise ValueError(f"{name} shape={d.shape} must be 2-D (N, D), one descriptor a row")
        if binary and d.dtype != np.uint8:
            raise ValueError(
                f"{name} dtype={d.dtype} must be uint8 packed bits for binary=True; "
                "pass binary=False for float descriptors such as SIFT"
            )
    if a.shape[1] != b.shape[1]:
        raise ValueError(
            f"desc_a has D={a.shape[1]} but desc_b has D={b.shape[1]}; descriptors must "
            "come from the same feature scheme"
        )
    empty = np.zeros(0, np.int64)
    if a.shape[0] == 0 or b.shape[0] == 0:
        return empty, empty
    if not binary:
        a, b = a.astype(np.float32), b.astype(np.float32)
    a, b = np.ascontiguousarray(a), np.ascontiguousarray(b)
    ab = _nearest(a, b, int(k), binary)
    idx_a, idx_b = ab[:, 0], ab[:, 1]
    if both:
        ba = _nearest(b, a, int(k), binary)
        idx_a = np.concatenate([idx_a, ba[:, 1]])
        idx_b = np.concatenate([idx_b, ba[:, 0]])
    return idx_a, idx_b


def knn_histogram_voting(
    xy_a: np.ndarray,
    desc_a: np.ndarray,
    xy_b: np.ndarray,
    desc_b: np.ndarray,
    k: int = DEFAULT_KNN,
    *,
    binary: bool = True,
    both: bool = True,
    bin_width: int = 20,
    margin: int | None = 2,
    vertical_limit_px: float | None = None,
) -> HeadingEstimate:
    """Histogram voting over the k-nearest-neighbour candidates of both images.

    Parameters
    ----------
    xy_a, desc_a : ndarrays of shape (N, 2) and (N, D)
        Keypoint positions (col, row) and descriptors of image ``a``.
    xy_b, desc_b : ndarrays of shape (M, 2) and (M, D)
        The same for image ``b``.
    k : int
        Neighbours per descriptor (4, chosen by leave-one-location-out).
    binary : bool
        Hamming (True) or L2 (False) descriptors.
    both : bool
        Votes from ``a -> b`` and ``b -> a`` (True) or ``a -> b`` only.
    bin_width, margin, vertical_limit_px
        As :func:`pipeline.evaluation.heading.histogram_voting` (20 px, ``e``, row limit).

    Returns
    -------
    HeadingEstimate
        ``n_matches`` counts the votes (candidates), ``support`` / ``second`` are
        ``h_max`` / ``h_sec``; a pair without features or candidates is a failure.
    """
    pa = np.asarray(xy_a, dtype=np.float64).reshape(-1, 2)
    pb = np.asarray(xy_b, dtype=np.float64).reshape(-1, 2)
    if pa.shape[0] != np.asarray(desc_a).shape[0] or pb.shape[0] != np.asarray(desc_b).shape[0]:
        raise ValueError(
            f"xy_a {pa.shape} / desc_a {np.asarray(desc_a).shape} and xy_b {pb.shape} / "
            f"desc_b {np.asarray(desc_b).shape} must have one position per descriptor"
        )
    idx_a, idx_b = knn_correspondences(desc_a, desc_b, k, binary=binary, both=both)
    return histogram_voting(
        pa[idx_a], pb[idx_b], bin_width, margin, vertical_limit_px=vertical_limit_px
    )
