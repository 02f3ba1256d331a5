"""Descriptor matching: two nearest neighbours and the ratio test (thesis 6.10.1, Alg. 4, 5).

For each descriptor of ``a`` the two closest descriptors of ``b`` are found (Hamming
distance for packed binary descriptors, L2 for SIFT). The pair is a tentative
correspondence when the closest is clearly closer than the second:
``d1 < ratio * d2`` with ``ratio = 0.8``.

Binary matching runs either in OpenCV (``cv2.BFMatcher``, the CPU default) or in the Warp
popcount kernel of :mod:`exanav.kernels.hamming` (pass a ``device``), with identical results,
ties included.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np

__all__ = [
    "GRIEF_VOTES",
    "PRODUCT_VOTES",
    "PROTOCOLS",
    "THESIS_VOTES",
    "VOTINGS",
    "Matches",
    "Neighbours",
    "VoteConfig",
    "Votes",
    "heading_votes",
    "knn2",
    "match",
    "nearest_neighbours",
    "select_votes",
    "vote_config",
]

_NO_DISTANCE = np.float32(np.inf)


@dataclass(frozen=True)
class Matches:
    """Tentative correspondences ``a[idx_a[m]] <-> b[idx_b[m]]``.

    Attributes
    ----------
    idx_a : ndarray of shape (M,), int32
        Rows of ``a``, increasing.
    idx_b : ndarray of shape (M,), int32
        The nearest row of ``b`` for each.
    distance : ndarray of shape (M,), float32
        Their descriptor distance (bits for Hamming, L2 norm for SIFT).
    """

    idx_a: np.ndarray
    idx_b: np.ndarray
    distance: np.ndarray

    def __len__(self) -> int:
        return int(self.idx_a.shape[0])


def _validate_pair(
    desc_a: np.ndarray, desc_b: np.ndarray, binary: bool
) -> tuple[np.ndarray, np.ndarray]:
    """Validate two descriptor sets that are to be compared (same width D)."""
    a = _validate(desc_a, "desc_a", binary)
    b = _validate(desc_b, "desc_b", binary)
    if a.shape[1] != b.shape[1]:
        raise ValueError(
            f"desc_a has D={a.shape[1]} but desc_b has D={b.shape[1]}; descriptors must "
            "come from the same feature scheme"
        )
    return a, b


def _validate(desc: np.ndarray, name: str, binary: bool) -> np.ndarray:
    desc = np.asarray(desc)
    if desc.ndim != 2:
        raise ValueError(f"{name} shape={desc.shape} must be 2-D (N, D), one descriptor a row")
    if binary and desc.dtype != np.uint8:
        raise ValueError(
            f"{name} dtype={desc.dtype} must be uint8 packed bits for binary=True; "
            "pass binary=False for float descriptors such as SIFT"
        )
    if not binary:
        if not np.issubdtype(desc.dtype, np.floating):
            raise ValueError(
                f"{name} dtype={desc.dtype} must be floating point for binary=False; "
                "pass binary=True for packed binary descriptors (BRIEF, ORB, BRISK)"
            )
        desc = desc.astype(np.float32, copy=False)
    return np.ascontiguousarray(desc)


def knn2(
    desc_a: np.ndarray, desc_b: np.ndarray, *, binary: bool = True, device: str | None = None
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Return the two nearest rows of ``desc_b`` for every row of ``desc_a``.

    Parameters
    ----------
    desc_a : ndarray of shape (N, D)
        Query descriptors (uint8 if ``binary``, else float).
    desc_b : ndarray of shape (M, D)
        Train descriptors of the same kind.
    binary : bool
        Hamming distance on packed bits (True) or L2 (False).
    device : str, optional
        None: OpenCV's brute-force matcher. A Warp device (``"cpu"``, ``"cuda:0"``): the
        popcount kernel (binary only; L2 always uses OpenCV).

    Returns
    -------
    idx1, dist1, idx2, dist2 : ndarrays of shape (N,)
        int32 indices (-1 when ``desc_b`` has too few rows) and float32 distances
        (``inf`` where the index is -1).

    Raises
    ------
    ValueError
        On arrays that are not 2-D, of the wrong dtype, or of different D.
    """
    a, b = _validate_pair(desc_a, desc_b, binary)
    n = a.shape[0]
    idx1 = np.full(n, -1, np.int32)
    idx2 = np.full(n, -1, np.int32)
    dist1 = np.full(n, _NO_DISTANCE, np.float32)
    dist2 = np.full(n, _NO_DISTANCE, np.float32)
    if n == 0 or b.shape[0] == 0:
        return idx1, dist1, idx2, dist2
    if binary and device is not None:
        from exanav.kernels.hamming import knn2_hamming

        r = knn2_hamming(a, b, device=device)
        has1, has2 = r.idx1 >= 0, r.idx2 >= 0
        idx1[has1], dist1[has1] = r.idx1[has1], r.dist1[has1]
        idx2[has2], dist2[has2] = r.idx2[has2], r.dist2[has2]
        return idx1, dist1, idx2, dist2
    matcher = cv2.BFMatcher(cv2.NORM_HAMMING if binary else cv2.NORM_L2)
    for i, pair in enumerate(matcher.knnMatch(a, b, k=2)):
        if len(pair) >= 1:
            idx1[i], dist1[i] = pair[0].trainIdx, pair[0].distance
        if len(pair) >= 2:
            idx2[i], dist2[i] = pair[1].trainIdx, pair[1].distance
    return idx1, dist1, idx2, dist2


def match(
    desc_a: np.ndarray,
    desc_b: np.ndarray,
    ratio: float = 0.8,
    *,
    binary: bool = True,
    device: str | None = None,
) -> Matches:
    """Match descriptors with the two-nearest-neighbour ratio test.

    Parameters
    ----------
    desc_a : ndarray of shape (N, D)
        Query descriptors (uint8 packed bits if ``binary``, else float32).
    desc_b : ndarray of shape (M, D)
        Train descriptors of the same kind.
    ratio : float
        Accept when ``d1 < ratio * d2`` (0.8, thesis 6.10.1); in (0, 1].
    binary : bool
        Hamming distance (True) or L2 (False, SIFT).
    device : str, optional
        None uses OpenCV's ``BFMatcher``; a Warp device runs the popcount kernel
        (:func:`exanav.kernels.hamming.knn2_hamming`) for binary descriptors.

    Returns
    -------
    Matches
        One entry per accepted row of ``desc_a``, in increasing ``idx_a``.

    Raises
    ------
    ValueError
        If ``ratio`` is outside (0, 1] or the descriptors are malformed.

    Notes
    -----
    A row with fewer than two candidates in ``desc_b`` is never matched (the ratio test
    needs a second neighbour). Equal first and second distances fail the strict test, so
    a landmark that looks like two features is not paired. Several rows of ``desc_a`` may
    match the same row of ``desc_b``.

    References
    ----------
    De Cristóforis (2013), section 6.10.1; Lowe (2004).
    """
    if not 0.0 < ratio <= 1.0:
        raise ValueError(f"ratio={ratio} must be in (0, 1]; the thesis uses 0.8")
    idx1, dist1, idx2, dist2 = knn2(desc_a, desc_b, binary=binary, device=device)
    ok = (idx2 >= 0) & (dist1 < np.float32(ratio) * dist2)
    rows = np.flatnonzero(ok).astype(np.int32)
    return Matches(rows, idx1[rows], dist1[rows])


@dataclass(frozen=True)
class VoteConfig:
    """Which correspondences vote in histogram voting, and with what weight.

    One estimator for the replayer (section 5.3.5) and the feature study (6.10.3): the
    *matches* (the ratio test of :func:`match`, optionally mutual) and the *candidates*
    (every feature of either side with its ``knn`` nearest descriptors on the other).

    Attributes
    ----------
    ratio : float
        Ratio test of the matches, ``d1 < ratio * d2``, in (0, 1] (1.0: unique nearest).
    cross_check : bool
        Keep only mutual matches (``a -> b`` and ``b -> a`` agree).
    knn : int
        Candidates per feature and direction (0: only the matches vote, the thesis's and
        GRIEF's rule).
    match_weight : float
        Weight of a match's vote; a candidate's vote weighs 1. With ``knn = 0`` only the
        matches vote (any weight > 0 gives the same mode); with ``knn > 0`` and weight 0
        only the candidates vote (plain k-NN voting).
    vertical_limit_px : float or None
        Correspondences whose rows differ by this much or more do not vote (None: all).

    Notes
    -----
    A match is also among its features' nearest candidates, so with ``knn > 0`` it votes
    ``match_weight + 2`` in all. Weighting the matches above the candidates keeps the
    candidates' gain across seasons (a true partner ranked 2nd to 4th still lands in the
    true bin) while a repeated structure (windows, a fence), whose copies are all near
    candidates of each other and pile up at the period's shift, cannot outvote the
    distinctive matches as easily (docs/FEATURES.md).
    """

    ratio: float = 1.0
    cross_check: bool = True
    knn: int = 4
    match_weight: float = 4.0
    vertical_limit_px: float | None = 100.0

    def __post_init__(self) -> None:
        if not 0.0 < self.ratio <= 1.0:
            raise ValueError(f"ratio={self.ratio} must be in (0, 1]; the thesis uses 0.8")
        if int(self.knn) != self.knn or self.knn < 0:
            raise ValueError(f"knn={self.knn} must be an integer >= 0 (0: matches only)")
        if not (math.isfinite(self.match_weight) and self.match_weight >= 0):
            raise ValueError(f"match_weight={self.match_weight} must be a finite number >= 0")
        if self.knn == 0 and self.match_weight == 0:
            raise ValueError(
                "knn=0 with match_weight=0 leaves nothing to vote; give knn >= 1 or "
                "match_weight > 0"
            )
        if self.vertical_limit_px is not None and not self.vertical_limit_px > 0:
            raise ValueError(
                f"vertical_limit_px={self.vertical_limit_px} must be > 0 or None (no limit)"
            )

    @property
    def neighbours(self) -> int:
        """Neighbours to search per feature: ``knn``, at least the 2 of the ratio test."""
        return max(int(self.knn), 2)


#: The thesis's rule (6.10.1, Algorithm 5): one-way ratio test 0.8, unit votes.
THESIS_VOTES = VoteConfig(ratio=0.8, cross_check=False, knn=0, match_weight=1.0,
                          vertical_limit_px=None)
#: GRIEF's (``tools/match_all.cpp``): mutual nearest neighbours, rows within 100 px.
GRIEF_VOTES = VoteConfig(ratio=1.0, cross_check=True, knn=0, match_weight=1.0,
                         vertical_limit_px=100.0)
#: exanav's estimator, the default of both the replayer and ``exanav eval-features``:
#: GRIEF's mutual matches weighted 4, plus every feature's 4 nearest descriptors in
#: both directions at weight 1 (chosen leave-one-source-out, docs/FEATURES.md).
PRODUCT_VOTES = VoteConfig()


#: The match presets by name (``--protocol``): the thesis's and GRIEF's.
PROTOCOLS: dict[str, VoteConfig] = {"thesis": THESIS_VOTES, "grief": GRIEF_VOTES}
#: Vote families (``--voting``): ``"weighted"`` (matches weighted above the candidates,
#: the product), ``"matches"`` (the matches only), ``"knn"`` (the candidates only).
VOTINGS: tuple[str, ...] = ("weighted", "matches", "knn")


def vote_config(
    protocol: str = "grief",
    voting: str = "weighted",
    knn: int = PRODUCT_VOTES.knn,
    match_weight: float = PRODUCT_VOTES.match_weight,
) -> VoteConfig:
    """Build the estimator named by the ``--protocol`` / ``--voting`` options.

    Parameters
    ----------
    protocol : {"grief", "thesis"}
        The matches: mutual nearest neighbours with rows within 100 px (GRIEF's), or the
        one-way ratio test 0.8 without a row limit (the thesis's).
    voting : {"weighted", "matches", "knn"}
        Which correspondences vote: the matches (weight ``match_weight``) and the
        ``knn`` candidates (weight 1), the matches only (unit votes), or the candidates
        only.
    knn, match_weight
        As :class:`VoteConfig` (ignored where the family does not use them).

    Returns
    -------
    VoteConfig
        The defaults give :data:`PRODUCT_VOTES`; ``("thesis", "matches")`` gives
        :data:`THESIS_VOTES`.
    """
    if protocol not in PROTOCOLS:
        raise ValueError(f"protocol={protocol!r} is unknown; use {' or '.join(PROTOCOLS)}")
    if voting not in VOTINGS:
        raise ValueError(f"voting={voting!r} is unknown; use {' or '.join(VOTINGS)}")
    base = PROTOCOLS[protocol]
    if voting == "matches":
        knn, match_weight = 0, 1.0
    elif voting == "knn":
        match_weight = 0.0
    return VoteConfig(base.ratio, base.cross_check, int(knn), float(match_weight),
                      base.vertical_limit_px)


@dataclass(frozen=True)
class Neighbours:
    """The ``k`` nearest descriptors of every feature, both ways (rank order).

    Attributes
    ----------
    ab_idx, ab_dist : ndarrays of shape (N, k)
        For each row of ``a`` its nearest rows of ``b`` (-1 / ``inf`` where ``b`` has
        fewer than ``k`` rows).
    ba_idx, ba_dist : ndarrays of shape (M, k)
        The same from ``b`` to ``a``.
    """

    ab_idx: np.ndarray
    ab_dist: np.ndarray
    ba_idx: np.ndarray
    ba_dist: np.ndarray

    @property
    def k(self) -> int:
        """Neighbours per row."""
        return int(self.ab_idx.shape[1])


def _knn_table(
    a: np.ndarray, b: np.ndarray, k: int, binary: bool, device: str | None
) -> tuple[np.ndarray, np.ndarray]:
    """(N, k) nearest rows of ``b`` and distances for every row of ``a``."""
    n = a.shape[0]
    idx = np.full((n, k), -1, np.int64)
    dist = np.full((n, k), _NO_DISTANCE, np.float32)
    if n == 0 or b.shape[0] == 0:
        return idx, dist
    if k == 2:
        # the two nearest are the ratio test's, from the same engine as match()
        i1, d1, i2, d2 = knn2(a, b, binary=binary, device=device)
        idx[:, 0], dist[:, 0], idx[:, 1], dist[:, 1] = i1, d1, i2, d2
        return idx, dist
    matcher = cv2.BFMatcher(cv2.NORM_HAMMING if binary else cv2.NORM_L2)
    for i, cands in enumerate(matcher.knnMatch(a, b, k=k)):
        for r, m in enumerate(cands):
            idx[i, r], dist[i, r] = m.trainIdx, m.distance
    return idx, dist


def nearest_neighbours(
    desc_a: np.ndarray,
    desc_b: np.ndarray,
    k: int,
    *,
    binary: bool = True,
    device: str | None = None,
) -> Neighbours:
    """Search the ``k`` nearest descriptors of every feature, ``a -> b`` and ``b -> a``.

    Parameters
    ----------
    desc_a, desc_b : ndarrays of shape (N, D) and (M, D)
        Descriptors (uint8 packed bits if ``binary``, else float).
    k : int
        Neighbours per feature (>= 2, so that the ratio test can be read off).
    binary : bool
        Hamming (True) or L2 (False) distance.
    device : str, optional
        With ``k == 2``, a Warp device runs the popcount kernel (as :func:`match`);
        larger ``k`` always uses OpenCV's brute-force ``knnMatch``.

    Returns
    -------
    Neighbours
    """
    if int(k) != k or k < 2:
        raise ValueError(f"k={k} must be an integer >= 2 (the ratio test reads two)")
    a, b = _validate_pair(desc_a, desc_b, binary)
    ab_idx, ab_dist = _knn_table(a, b, int(k), binary, device)
    ba_idx, ba_dist = _knn_table(b, a, int(k), binary, device)
    return Neighbours(ab_idx, ab_dist, ba_idx, ba_dist)


@dataclass(frozen=True)
class Votes:
    """Weighted correspondences ``a[idx_a[v]] <-> b[idx_b[v]]`` for histogram voting.

    Attributes
    ----------
    idx_a, idx_b : ndarrays of shape (V,), int64
        The rows voting: the matches first (increasing ``idx_a``), then the ``a -> b``
        candidates (query order, nearest first), then the ``b -> a`` ones.
    dx : ndarray of shape (V,), float64
        ``x_a - x_b`` [px] of each vote.
    weight : ndarray of shape (V,), float64
        Each vote's weight (> 0).
    is_match : ndarray of shape (V,), bool
        True for the matches' votes.
    """

    idx_a: np.ndarray
    idx_b: np.ndarray
    dx: np.ndarray
    weight: np.ndarray
    is_match: np.ndarray

    def __len__(self) -> int:
        return int(self.idx_a.shape[0])


def _matches(nb: Neighbours, config: VoteConfig) -> tuple[np.ndarray, np.ndarray]:
    """Rows ``(idx_a, idx_b)`` passing the ratio test (and the mutual check)."""
    r = np.float32(config.ratio)
    i1, d1, i2, d2 = nb.ab_idx[:, 0], nb.ab_dist[:, 0], nb.ab_idx[:, 1], nb.ab_dist[:, 1]
    ia = np.flatnonzero((i2 >= 0) & (d1 < r * d2))
    ib = i1[ia]
    if config.cross_check:
        j1, e1, j2, e2 = nb.ba_idx[:, 0], nb.ba_dist[:, 0], nb.ba_idx[:, 1], nb.ba_dist[:, 1]
        back = np.where((j2 >= 0) & (e1 < r * e2), j1, -1)
        keep = back[ib] == ia
        ia, ib = ia[keep], ib[keep]
    return ia.astype(np.int64), ib.astype(np.int64)


def select_votes(
    nb: Neighbours, xy_a: np.ndarray, xy_b: np.ndarray, config: VoteConfig
) -> Votes:
    """Build the weighted votes of ``config`` from a neighbour search.

    Parameters
    ----------
    nb : Neighbours
        From :func:`nearest_neighbours` with ``k >= config.neighbours``.
    xy_a, xy_b : ndarrays of shape (N, 2) and (M, 2)
        Positions (col, row) [px] of the rows of ``a`` and ``b``.
    config : VoteConfig

    Returns
    -------
    Votes
        Only correspondences within ``config.vertical_limit_px`` rows.
    """
    if nb.k < config.neighbours:
        raise ValueError(
            f"the neighbour search has k={nb.k} but config needs {config.neighbours}; "
            "search with k=config.neighbours"
        )
    pa = np.asarray(xy_a, dtype=np.float64).reshape(-1, 2)
    pb = np.asarray(xy_b, dtype=np.float64).reshape(-1, 2)
    if pa.shape[0] != nb.ab_idx.shape[0] or pb.shape[0] != nb.ba_idx.shape[0]:
        raise ValueError(
            f"xy_a has {pa.shape[0]} and xy_b {pb.shape[0]} positions but the search has "
            f"{nb.ab_idx.shape[0]} and {nb.ba_idx.shape[0]} rows; one position per descriptor"
        )
    parts_a, parts_b, weights, flags = [], [], [], []
    if config.match_weight > 0:
        ma, mb = _matches(nb, config)
        parts_a.append(ma)
        parts_b.append(mb)
        weights.append(np.full(ma.size, float(config.match_weight)))
        flags.append(np.ones(ma.size, bool))
    for table, forward in ((nb.ab_idx, True), (nb.ba_idx, False)):
        cand = table[:, : config.knn]
        rows, ranks = np.nonzero(cand >= 0)  # row-major: query order, nearest first
        query, other = rows.astype(np.int64), cand[rows, ranks].astype(np.int64)
        parts_a.append(query if forward else other)
        parts_b.append(other if forward else query)
        weights.append(np.ones(query.size))
        flags.append(np.zeros(query.size, bool))
    ia, ib = np.concatenate(parts_a), np.concatenate(parts_b)
    w, is_match = np.concatenate(weights), np.concatenate(flags)
    dx = pa[ia, 0] - pb[ib, 0]
    if config.vertical_limit_px is not None:
        keep = np.abs(pa[ia, 1] - pb[ib, 1]) < config.vertical_limit_px
        ia, ib, dx, w, is_match = ia[keep], ib[keep], dx[keep], w[keep], is_match[keep]
    return Votes(ia, ib, dx, w, is_match)


def heading_votes(
    xy_a: np.ndarray,
    desc_a: np.ndarray,
    xy_b: np.ndarray,
    desc_b: np.ndarray,
    config: VoteConfig = PRODUCT_VOTES,
    *,
    binary: bool = True,
    device: str | None = None,
) -> Votes:
    """Return the votes of the heading estimator between two feature sets.

    The one place that decides which correspondences vote and with what weight, for the
    replayer (``a``: the map's landmarks at their predicted positions, ``b``: the current
    features) and the feature study (``a``, ``b``: two images of a place).

    Parameters
    ----------
    xy_a, desc_a : ndarrays of shape (N, 2) and (N, D)
        Positions (col, row) [px] and descriptors of ``a``.
    xy_b, desc_b : ndarrays of shape (M, 2) and (M, D)
        The same for ``b``.
    config : VoteConfig
        The estimator (default: :data:`PRODUCT_VOTES`).
    binary : bool
        Hamming (True) or L2 (False) descriptors.
    device : str, optional
        Warp device for the two-neighbour search (see :func:`nearest_neighbours`).

    Returns
    -------
    Votes
        ``dx = x_a - x_b`` per vote; empty when either side has no features.
    """
    nb = nearest_neighbours(desc_a, desc_b, config.neighbours, binary=binary, device=device)
    return select_votes(nb, xy_a, xy_b, config)
