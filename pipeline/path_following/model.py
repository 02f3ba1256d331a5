"""Segment Gaussian models, the path class mixture and segment classification (4.6).

Every segment is a Gaussian ``N(mu, Sigma)`` in HSV (hue in degrees [0, 360), S and V in
[0, 1]), as computed by :func:`kernels.segment_stats` (4.6.1: the hue mean comes from the
RGB mean, hue deviations are taken on the circle). Two Gaussians are *similar* when
(equation 4.3)::

    (mu_1 - mu_2)^T (Sigma_1 + Sigma_2)^-1 (mu_1 - mu_2) <= 1

where ``Sigma_1 + Sigma_2`` is first floored as in equation 4.4: its eigenvalues ``D`` are
raised to at least the minimum ``T``, and the matrix recomposed from the eigenvectors.

Notes
-----
The thesis pairs a diagonal ``T`` of per-channel minimums with the eigenvalues of
``Sigma = Sigma_1 + Sigma_2`` without saying which eigenvalue goes with which channel.
Here the decomposition is taken in floor units: with ``R = diag(sqrt(T))``,
``R^-1 Sigma R^-1 = V D V^T``, ``D' = max(D, 1)`` and ``Sigma' = R V D' V^T R``. Every
direction's variance is raised to at least the floor of that direction; a diagonal
``Sigma`` gets exactly ``max(Sigma_cc, T_c)`` per channel; with equal floors this is
exactly the thesis's eigenvalue clamp; and, unlike pairing eigenvectors with channels,
the result is unique when eigenvalues repeat (single-pixel segments, whose covariance
is 0, are the common case). Floors must therefore be > 0.

The hue difference is taken on the circle (in [-180, 180) degrees). The hue of a grey
segment is noise, so the hue difference is scaled by ``min(1, s_min / s_ref)`` where
``s_min`` is the smaller mean saturation of the pair and ``s_ref`` the configured
``min_saturation_for_hue`` (an addition to the thesis, documented in docs/PATHS.md).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from functools import cached_property

import numpy as np

__all__ = [
    "Pairwise",
    "PathModel",
    "SegmentModels",
    "blanket_models",
    "blankets_from_coverage",
    "build_path_model",
    "check_floor",
    "classify_segments",
    "floor_covariance",
    "hsv_difference",
    "mahalanobis_sq",
    "match_segments",
    "merge_roi_segments",
    "pairwise_mahalanobis_sq",
    "roi_spread",
]


@dataclass(frozen=True)
class SegmentModels:
    """Gaussian models of segments (or of merged groups of segments).

    Attributes
    ----------
    count : ndarray of shape (K,), float64
        Pixels of each segment.
    mean : ndarray of shape (K, 3), float64
        HSV mean: H [deg, 0..360), S, V [0..1].
    cov : ndarray of shape (K, 3, 3), float64
        HSV covariance (H in deg^2).
    roi_count : ndarray of shape (K,), float64
        Pixels of each segment inside the ROI.
    """

    count: np.ndarray
    mean: np.ndarray
    cov: np.ndarray
    roi_count: np.ndarray

    def __post_init__(self) -> None:
        k = np.shape(self.count)[0] if np.ndim(self.count) == 1 else -1
        if (
            k < 0
            or np.shape(self.mean) != (k, 3)
            or np.shape(self.cov) != (k, 3, 3)
            or np.shape(self.roi_count) != (k,)
        ):
            raise ValueError(
                "SegmentModels needs count (K,), mean (K, 3), cov (K, 3, 3), roi_count (K,); "
                f"got {np.shape(self.count)}, {np.shape(self.mean)}, {np.shape(self.cov)}, "
                f"{np.shape(self.roi_count)}"
            )

    def __len__(self) -> int:
        return int(self.count.shape[0])

    @classmethod
    def from_stats(cls, stats: object) -> SegmentModels:
        """Build from a :class:`kernels.SegmentStats` (``count``, ``hsv_mean``, ...)."""
        return cls(
            count=np.asarray(stats.count, dtype=np.float64),  # type: ignore[attr-defined]
            mean=np.asarray(stats.hsv_mean, dtype=np.float64),  # type: ignore[attr-defined]
            cov=np.asarray(stats.hsv_cov, dtype=np.float64),  # type: ignore[attr-defined]
            roi_count=np.asarray(stats.roi_count, dtype=np.float64),  # type: ignore[attr-defined]
        )

    def take(self, index: np.ndarray) -> SegmentModels:
        """Return the models at ``index`` (an integer or boolean index array)."""
        return SegmentModels(
            self.count[index], self.mean[index], self.cov[index], self.roi_count[index]
        )


@dataclass(frozen=True)
class PathModel:
    """The path class: a mixture of merged ROI Gaussians (4.6.2).

    Attributes
    ----------
    merged : SegmentModels
        Every model left after pairwise merging of the ROI segments.
    coverage : ndarray of shape (M,)
        Fraction of the ROI covered by each merged model.
    kept : ndarray of shape (M,), bool
        Models with coverage > ``c``; only these classify.
    groups : list of ndarray
        Segment labels merged into each model.
    """

    merged: SegmentModels
    coverage: np.ndarray
    kept: np.ndarray
    groups: list[np.ndarray]

    @cached_property
    def models(self) -> SegmentModels:
        """The kept models (taken once per path model: the follower reads them often)."""
        return self.merged.take(self.kept)

    @property
    def kept_coverage(self) -> float:
        """Fraction of the ROI covered by the kept models together."""
        return float(self.coverage[self.kept].sum())


def hsv_difference(
    mean_a: np.ndarray, mean_b: np.ndarray, min_saturation_for_hue: float = 0.0
) -> np.ndarray:
    """Return ``mean_a - mean_b`` with the hue difference on the circle.

    Parameters
    ----------
    mean_a, mean_b : ndarray of shape (..., 3)
        HSV means (H in degrees). Broadcast against each other.
    min_saturation_for_hue : float
        Hue differences are scaled by ``min(1, min(S_a, S_b) / min_saturation_for_hue)``
        (0 disables the scaling).

    Returns
    -------
    ndarray of shape (..., 3), float64
        Differences; hue in [-180, 180) degrees.
    """
    a = np.asarray(mean_a, dtype=np.float64)
    b = np.asarray(mean_b, dtype=np.float64)
    diff = a - b
    dh = np.mod(diff[..., 0] + 180.0, 360.0) - 180.0
    if min_saturation_for_hue > 0:
        s_min = np.minimum(a[..., 1], b[..., 1])
        dh = dh * np.clip(s_min / min_saturation_for_hue, 0.0, 1.0)
    diff[..., 0] = dh
    return diff


def floor_covariance(cov: np.ndarray, floor: tuple[float, float, float] | np.ndarray) -> np.ndarray:
    """Raise the variance of covariance matrices to per-channel minimums (eq. 4.4).

    Parameters
    ----------
    cov : ndarray of shape (..., 3, 3)
        Symmetric matrices (sums of two covariances).
    floor : sequence of 3 float
        Minimum variances per HSV channel ``T`` (H [deg^2], S, V), all > 0.

    Returns
    -------
    ndarray of shape (..., 3, 3), float64
        ``R V max(D, 1) V^T R`` where ``R = diag(sqrt(T))`` and ``V D V^T`` is the
        eigendecomposition of ``R^-1 cov R^-1`` (module notes).
    """
    r = np.sqrt(check_floor(floor))
    c = np.asarray(cov, dtype=np.float64)
    c = 0.5 * (c + np.swapaxes(c, -1, -2)) / (r[:, None] * r[None, :])
    eigval, eigvec = np.linalg.eigh(c)
    d = np.maximum(eigval, 1.0)
    out = np.einsum("...ij,...j,...kj->...ik", eigvec, d, eigvec)
    return out * (r[:, None] * r[None, :])


def check_floor(floor: tuple[float, float, float] | np.ndarray) -> np.ndarray:
    """Return ``floor`` as a float64 (3,) array; raise ValueError unless all > 0."""
    t = np.asarray(floor, dtype=np.float64).reshape(-1)
    if t.shape != (3,) or not np.all(t > 0):
        raise ValueError(f"floor={tuple(t)} must be 3 variances > 0 (H deg^2, S, V)")
    return t


def mahalanobis_sq(
    mean_a: np.ndarray,
    cov_a: np.ndarray,
    mean_b: np.ndarray,
    cov_b: np.ndarray,
    floor: tuple[float, float, float] | np.ndarray,
    min_saturation_for_hue: float = 0.0,
) -> np.ndarray:
    """Squared Mahalanobis distance between Gaussians, left side of equation 4.3.

    Parameters
    ----------
    mean_a, mean_b : ndarray of shape (..., 3)
        HSV means; broadcast against each other.
    cov_a, cov_b : ndarray of shape (..., 3, 3)
        HSV covariances; broadcast like the means.
    floor : sequence of 3 float
        Minimum variances of equation 4.4 applied to ``cov_a + cov_b``.
    min_saturation_for_hue : float
        See :func:`hsv_difference`.

    Returns
    -------
    ndarray of shape (...)
        ``d^T floor(cov_a + cov_b)^-1 d``.
    """
    r = np.sqrt(check_floor(floor))
    d = hsv_difference(mean_a, mean_b, min_saturation_for_hue) / r
    s = np.asarray(cov_a, dtype=np.float64) + np.asarray(cov_b, dtype=np.float64)
    s = 0.5 * (s + np.swapaxes(s, -1, -2)) / (r[:, None] * r[None, :])
    eigval, eigvec = np.linalg.eigh(s)
    # In floor units: d^T (V D' V^T)^-1 d = sum_j (v_j . d)^2 / max(D_j, 1).
    proj = (eigvec * d[..., :, None]).sum(axis=-2)
    return (proj**2 / np.maximum(eigval, 1.0)).sum(axis=-1)


#: ``pairwise(mean_a, cov_a, mean_b, cov_b, floor, min_saturation_for_hue) -> (Na, Nb)``
Pairwise = Callable[
    [np.ndarray, np.ndarray, np.ndarray, np.ndarray, tuple[float, float, float], float],
    np.ndarray,
]


def pairwise_mahalanobis_sq(
    mean_a: np.ndarray,
    cov_a: np.ndarray,
    mean_b: np.ndarray,
    cov_b: np.ndarray,
    floor: tuple[float, float, float],
    min_saturation_for_hue: float = 0.0,
) -> np.ndarray:
    """Return all ``(Na, Nb)`` distances of :func:`mahalanobis_sq` (NumPy reference).

    Parameters
    ----------
    mean_a, mean_b : ndarray of shape (Na, 3) and (Nb, 3)
        HSV means.
    cov_a, cov_b : ndarray of shape (Na, 3, 3) and (Nb, 3, 3)
        HSV covariances.
    floor : sequence of 3 float
        Floor of equation 4.4.
    min_saturation_for_hue : float
        See :func:`hsv_difference`.

    Returns
    -------
    ndarray of shape (Na, Nb), float64
    """
    ma, mb = np.asarray(mean_a, np.float64), np.asarray(mean_b, np.float64)
    ca, cb = np.asarray(cov_a, np.float64), np.asarray(cov_b, np.float64)
    if ma.shape[0] == 0 or mb.shape[0] == 0:
        return np.zeros((ma.shape[0], mb.shape[0]))
    return mahalanobis_sq(
        ma[:, None], ca[:, None], mb[None], cb[None], floor, min_saturation_for_hue
    )


def _merge_pairs(
    count: np.ndarray,
    mean: np.ndarray,
    cov: np.ndarray,
    roi: np.ndarray,
    i: np.ndarray,
    j: np.ndarray,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Merge models ``i[p]`` and ``j[p]`` for every pair ``p`` (section 4.6.2 weights)."""
    n = count[i] + count[j]
    w2 = np.where(n > 0, count[j] / np.where(n > 0, n, 1.0), 0.5)
    diff = hsv_difference(mean[j], mean[i])  # hue on the circle, no saturation scaling
    m = mean[i] + w2[:, None] * diff
    m[:, 0] = np.mod(m[:, 0], 360.0)
    c = (1.0 - w2)[:, None, None] * cov[i] + w2[:, None, None] * cov[j]
    return n, m, c, roi[i] + roi[j]


def merge_roi_segments(
    models: SegmentModels,
    floor: tuple[float, float, float],
    *,
    threshold: float = 1.0,
    min_saturation_for_hue: float = 0.0,
    labels: np.ndarray | None = None,
    pairwise: Pairwise = pairwise_mahalanobis_sq,
) -> tuple[SegmentModels, list[np.ndarray]]:
    """Merge similar segments pairwise, each with its nearest neighbour, until none merge.

    Parameters
    ----------
    models : SegmentModels
        The segments that overlap the ROI.
    floor : sequence of 3 float
        Merging floor ``T`` of equation 4.4.
    threshold : float
        Right-hand side of equation 4.3.
    min_saturation_for_hue : float
        See :func:`hsv_difference`.
    labels : ndarray of shape (K,), optional
        Segment labels of ``models`` (default ``0..K-1``), reported in the groups.
    pairwise : callable
        Distance back end (:data:`Pairwise`): the NumPy reference by default, or
        :class:`pipeline.path_following.distance.WarpPairwise`.

    Returns
    -------
    merged : SegmentModels
        The merged models.
    groups : list of ndarray
        Labels merged into each merged model.

    Notes
    -----
    In each round every model proposes its nearest similar neighbour; candidate pairs
    are taken in order of increasing distance, each model merging at most once per round
    (merging "by pairs", 4.6.2). Rounds repeat until no two models satisfy 4.3. The result
    is deterministic: ties break on the lower index.
    """
    k = len(models)
    groups = [np.array([lab]) for lab in (np.arange(k) if labels is None else labels)]
    count = np.asarray(models.count, dtype=np.float64)
    mean = np.asarray(models.mean, dtype=np.float64)
    cov = np.asarray(models.cov, dtype=np.float64)
    roi = np.asarray(models.roi_count, dtype=np.float64)

    d2 = pairwise(mean, cov, mean, cov, floor, min_saturation_for_hue)
    np.fill_diagonal(d2, np.inf)
    while len(count) > 1:
        nearest = np.argmin(d2, axis=1)
        best = d2[np.arange(len(count)), nearest]
        ok = np.flatnonzero(best <= threshold)
        if ok.size == 0:
            break
        # Candidate pairs by increasing distance (ties: lower indices first); each model
        # merges at most once per round.
        lo, hi = np.minimum(ok, nearest[ok]), np.maximum(ok, nearest[ok])
        order = np.lexsort((hi, lo, best[ok]))
        used = np.zeros(len(count), dtype=bool)
        pi: list[int] = []
        pj: list[int] = []
        for a, b in zip(lo[order].tolist(), hi[order].tolist(), strict=True):
            if used[a] or used[b]:
                continue
            used[a] = used[b] = True
            pi.append(a)
            pj.append(b)
        ii, jj = np.asarray(pi), np.asarray(pj)
        new_n, new_m, new_c, new_r = _merge_pairs(count, mean, cov, roi, ii, jj)
        keep = np.flatnonzero(~used)
        groups = [groups[k] for k in keep] + [
            np.concatenate([groups[a], groups[b]]) for a, b in zip(pi, pj, strict=True)
        ]
        count = np.concatenate([count[keep], new_n])
        mean = np.concatenate([mean[keep], new_m])
        cov = np.concatenate([cov[keep], new_c])
        roi = np.concatenate([roi[keep], new_r])
        # Distances among kept models are unchanged; only the new models' rows are new.
        n, nk = len(count), len(keep)
        grown = np.full((n, n), np.inf)
        grown[:nk, :nk] = d2[np.ix_(keep, keep)]
        fresh = np.arange(nk, n)
        rows = pairwise(mean[fresh], cov[fresh], mean, cov, floor, min_saturation_for_hue)
        grown[nk:, :] = rows
        grown[:, nk:] = rows.T
        np.fill_diagonal(grown, np.inf)
        d2 = grown
    merged = SegmentModels(
        count.reshape(-1), mean.reshape(-1, 3), cov.reshape(-1, 3, 3), roi.reshape(-1)
    )
    return merged, groups


def build_path_model(
    segments: SegmentModels,
    roi_area: int,
    *,
    merge_floor: tuple[float, float, float],
    coverage: float,
    threshold: float = 1.0,
    min_saturation_for_hue: float = 0.0,
    pairwise: Pairwise = pairwise_mahalanobis_sq,
    merge: Callable[..., tuple[SegmentModels, list[np.ndarray]]] | None = None,
) -> PathModel:
    """Build the path class mixture from the segments overlapping the ROI (4.6.2).

    Parameters
    ----------
    segments : SegmentModels
        Models of every segment of the crop (label ``k`` at index ``k``).
    roi_area : int
        Pixels in the ROI rectangle.
    merge_floor : sequence of 3 float
        Floor of equation 4.4 for merging.
    coverage : float
        The threshold ``c``: merged models covering at most this fraction of the ROI are
        dropped.
    threshold : float
        Right-hand side of equation 4.3.
    min_saturation_for_hue : float
        See :func:`hsv_difference`.
    pairwise : callable
        Distance back end (:data:`Pairwise`): the NumPy reference by default, or
        :class:`pipeline.path_following.distance.WarpPairwise`.
    merge : callable, optional
        Replaces :func:`merge_roi_segments` (same arguments but ``pairwise``), e.g.
        :func:`pipeline.path_following.merging.merge_roi_segments_native`.

    Returns
    -------
    PathModel
    """
    if roi_area <= 0:
        raise ValueError(f"roi_area={roi_area} must be > 0 pixels")
    if not 0.0 <= coverage < 1.0:
        raise ValueError(f"coverage={coverage} must be in [0, 1)")
    inside = np.flatnonzero(segments.roi_count > 0)
    if merge is None:
        merged, groups = merge_roi_segments(
            segments.take(inside),
            merge_floor,
            threshold=threshold,
            min_saturation_for_hue=min_saturation_for_hue,
            labels=inside,
            pairwise=pairwise,
        )
    else:
        merged, groups = merge(
            segments.take(inside),
            merge_floor,
            threshold=threshold,
            min_saturation_for_hue=min_saturation_for_hue,
            labels=inside,
        )
    cov_frac = merged.roi_count / float(roi_area)
    return PathModel(merged=merged, coverage=cov_frac, kept=cov_frac > coverage, groups=groups)


def match_segments(
    segments: SegmentModels,
    path: PathModel,
    *,
    classify_floor: tuple[float, float, float],
    threshold: float = 1.0,
    min_saturation_for_hue: float = 0.0,
    pairwise: Pairwise = pairwise_mahalanobis_sq,
    extra_d2: np.ndarray | None = None,
    veto: np.ndarray | None = None,
) -> np.ndarray:
    """Which segment matches which kept path model (equation 4.3).

    Parameters
    ----------
    segments : SegmentModels
        All segments (K).
    path : PathModel
        The path class; only its kept models (M) are used.
    classify_floor : sequence of 3 float
        Floor of equation 4.4 for classification (separate from merging).
    threshold : float
        Right-hand side of equation 4.3.
    min_saturation_for_hue : float
        See :func:`hsv_difference`.
    pairwise : callable
        Distance back end (:data:`Pairwise`): the NumPy reference by default, or
        :class:`pipeline.path_following.distance.WarpPairwise`.
    extra_d2 : ndarray of shape (K, M), optional
        Squared distances of further channels independent of HSV, one column per kept
        model (e.g. :func:`.texture.texture_distance_sq`), added to the HSV term before
        the threshold: equation 4.3 with a block-diagonal covariance.
    veto : ndarray of shape (K, M), bool, optional
        Segment-model pairs that must not match whatever their distance (e.g.
        :func:`.shadow.not_a_shadow`; issue 6).

    Returns
    -------
    ndarray of shape (K, M), bool
    """
    kept = path.models
    if len(kept) == 0 or len(segments) == 0:
        return np.zeros((len(segments), len(kept)), dtype=bool)
    d2 = pairwise(
        segments.mean, segments.cov, kept.mean, kept.cov, classify_floor, min_saturation_for_hue
    )
    for name, extra in (("extra_d2", extra_d2), ("veto", veto)):
        if extra is not None and np.shape(extra) != d2.shape:
            raise ValueError(
                f"{name} has shape {np.shape(extra)}; pass one column per kept model and "
                f"one row per segment, {d2.shape}"
            )
    if extra_d2 is not None:
        d2 = d2 + extra_d2
    match = d2 <= threshold
    if veto is not None:
        match &= ~np.asarray(veto, dtype=bool)
    return match


def classify_segments(
    segments: SegmentModels,
    path: PathModel,
    *,
    classify_floor: tuple[float, float, float],
    threshold: float = 1.0,
    min_saturation_for_hue: float = 0.0,
    pairwise: Pairwise = pairwise_mahalanobis_sq,
    extra_d2: np.ndarray | None = None,
    veto: np.ndarray | None = None,
) -> np.ndarray:
    """Classify every segment against the kept path models (equation 4.3).

    Parameters are those of :func:`match_segments`.

    Returns
    -------
    ndarray of shape (K,), bool
        True for segments similar to at least one kept model.
    """
    match = match_segments(
        segments,
        path,
        classify_floor=classify_floor,
        threshold=threshold,
        min_saturation_for_hue=min_saturation_for_hue,
        pairwise=pairwise,
        extra_d2=extra_d2,
        veto=veto,
    )
    return np.any(match, axis=1)


def blanket_models(
    match: np.ndarray,
    labels: np.ndarray,
    max_rows: float,
    *,
    min_width_frac: float = 0.95,
) -> np.ndarray:
    """Kept models whose matches cover the crop like a blanket (issue 6).

    A model is a blanket when the segments it matches cover at least ``min_width_frac``
    of the crop's width on more than ``max_rows`` of its rows. A path seen from on it
    narrows towards the horizon; a verge model that also matches the trees and the far
    field does not.

    Parameters
    ----------
    match : ndarray of shape (K, M), bool
        :func:`match_segments`.
    labels : ndarray of shape (H, W), int
        Segment labels of the crop (``0 .. K - 1``).
    max_rows : float
        Fraction of the rows in [0, 1].
    min_width_frac : float
        Fraction of the width in (0, 1].

    Returns
    -------
    ndarray of shape (M,), bool
    """
    m = np.asarray(match, dtype=bool)
    lab = np.asarray(labels)
    if m.ndim != 2 or lab.ndim != 2:
        raise ValueError(
            f"match has shape {m.shape} and labels {lab.shape}; pass (K, M) and (H, W)"
        )
    if not 0.0 <= max_rows <= 1.0:
        raise ValueError(f"max_rows={max_rows} must be a fraction of the rows in [0, 1]")
    if not 0.0 < min_width_frac <= 1.0:
        raise ValueError(f"min_width_frac={min_width_frac} must be in (0, 1]")
    k = m.shape[0]
    h, w = lab.shape
    if m.shape[1] == 0 or lab.size == 0:
        return np.zeros(m.shape[1], dtype=bool)
    if lab.min() < 0 or lab.max() >= k:
        raise ValueError(f"labels must lie in 0..{k - 1} (one row of match per segment)")
    rows = np.repeat(np.arange(h), w) * k + lab.reshape(-1)
    per_row = np.bincount(rows, minlength=h * k).reshape(h, k).astype(np.float64)
    covered = per_row @ m.astype(np.float64)  # (H, M) pixels per row
    return blankets_from_coverage(covered, w, max_rows, min_width_frac=min_width_frac)


def blankets_from_coverage(
    covered: np.ndarray, width: int, max_rows: float, *, min_width_frac: float = 0.95
) -> np.ndarray:
    """Apply the test of :func:`blanket_models` to per-row coverage counted elsewhere.

    Parameters
    ----------
    covered : ndarray of shape (H, M)
        Pixels of each crop row that each model's matched segments cover (e.g. from
        :func:`kernels.stats.row_flag_counts_launch`, on the device).
    width : int
        Crop width W [px].
    max_rows, min_width_frac
        As in :func:`blanket_models`.

    Returns
    -------
    ndarray of shape (M,), bool
    """
    c = np.asarray(covered, dtype=np.float64)
    if c.ndim != 2 or width < 1:
        raise ValueError(f"covered has shape {c.shape} and width={width}; pass (H, M) and >= 1")
    if c.shape[0] == 0 or c.shape[1] == 0:
        return np.zeros(c.shape[1], dtype=bool)
    full = (c >= min_width_frac * width).mean(axis=0)
    return full > max_rows


def roi_spread(path: PathModel) -> np.ndarray:
    """Per-channel HSV variance of the ROI as the kept models describe it.

    The coverage-weighted mixture variance ``sum_k w_k (Sigma_k,cc + (mu_k,c - mu_c)^2)``
    of the kept models (hue deviations on the circle), in the floor units of eq. 4.4
    (H [deg^2], S, V). Zeros when no model is kept.

    Returns
    -------
    ndarray of shape (3,), float64
    """
    if not path.kept.any():
        return np.zeros(3)
    kept = path.models
    w = path.coverage[path.kept]
    w = w / w.sum()
    dev = hsv_difference(kept.mean, kept.mean[int(np.argmax(w))])  # around the dominant
    wc = w[:, None]
    centre = (wc * dev).sum(axis=0)
    diag = kept.cov.reshape(-1, 9)[:, ::4]  # the three variances
    return (wc * (diag + (dev - centre) ** 2)).sum(axis=0)
