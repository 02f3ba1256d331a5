"""NumPy references of the path class kernels (``exanav.kernels.classify``), for the tests only.

The product computes equations 4.3 and 4.4, the ROI merging, the shadow rules and the
blanket test once, in Warp (:mod:`exanav.kernels._classify_kernels`); these are the same rules
written independently in NumPy (the floored distance by ``eigh`` instead of the closed
form), so the tests can hold the kernels to them.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from exanav.pipeline.path_following.model import PathModel, SegmentModels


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
    pairwise: Callable[..., np.ndarray] | None = None,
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
        :class:`exanav.pipeline.path_following.distance.WarpPairwise`.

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

    pairwise = pairwise or pairwise_mahalanobis_sq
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


def match_segments(
    segments: SegmentModels,
    path: PathModel,
    *,
    classify_floor: tuple[float, float, float],
    threshold: float = 1.0,
    min_saturation_for_hue: float = 0.0,
    pairwise: Callable[..., np.ndarray] | None = None,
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
        :class:`exanav.pipeline.path_following.distance.WarpPairwise`.
    extra_d2 : ndarray of shape (K, M), optional
        Squared distances of further channels independent of HSV, one column per kept
        model (e.g. :func:`.texture.texture_distance_sq`), added to the HSV term before
        the threshold: equation 4.3 with a block-diagonal covariance.
    veto : ndarray of shape (K, M), bool, optional
        Segment-model pairs that must not match whatever their distance (e.g.
        :func:`.shadow.not_a_shadow`).

    Returns
    -------
    ndarray of shape (K, M), bool
    """
    kept = path.models
    if len(kept) == 0 or len(segments) == 0:
        return np.zeros((len(segments), len(kept)), dtype=bool)
    pairwise = pairwise or pairwise_mahalanobis_sq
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
    pairwise: Callable[..., np.ndarray] | None = None,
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
    """Kept models whose matches cover the crop like a blanket.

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
        :func:`exanav.kernels.stats.row_flag_counts_launch`, on the device).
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




def chromaticity(rgb_mean: np.ndarray) -> np.ndarray:
    """Return the chromaticity ``rgb / (r + g + b)`` of mean colours.

    Parameters
    ----------
    rgb_mean : ndarray of shape (K, 3)
        Mean RGB in 0..255.

    Returns
    -------
    ndarray of shape (K, 3), float64
        Rows summing to 1; ``(1/3, 1/3, 1/3)`` for black.
    """
    rgb = np.asarray(rgb_mean, dtype=np.float64)
    if rgb.ndim != 2 or rgb.shape[1] != 3:
        raise ValueError(f"rgb_mean has shape {rgb.shape}; pass (K, 3) mean RGB values")
    total = rgb.sum(axis=1, keepdims=True)
    safe = np.where(total > 0, total, 1.0)
    return np.where(total > 0, rgb / safe, 1.0 / 3.0)


@dataclass(frozen=True)
class ChromaModels:
    """Mean colour of each kept path model, for :func:`shadow_match`.

    Attributes
    ----------
    rgb_mean : ndarray of shape (M, 3), float64
        Pixel-weighted mean RGB (0..255) of each model's segments.
    """

    rgb_mean: np.ndarray

    def __len__(self) -> int:
        return int(np.shape(self.rgb_mean)[0])

    @classmethod
    def from_groups(
        cls, rgb_mean: np.ndarray, count: np.ndarray, groups: list[np.ndarray]
    ) -> ChromaModels:
        """Pool segments' mean colours into one mean per group.

        Parameters
        ----------
        rgb_mean : ndarray of shape (K, 3)
            Mean RGB of every segment (label ``k`` at row ``k``).
        count : ndarray of shape (K,)
            Pixels of every segment.
        groups : list of ndarray of int
            Segment labels of each model (empty groups give black).
        """
        # the product's pooling (host code, no kernel twin needed): the tests' fixed
        # values then check it
        from exanav.pipeline.path_following.model import pool_colours

        return cls(pool_colours(rgb_mean, count, groups))

    def concat(self, other: ChromaModels) -> ChromaModels:
        """Return this model's rows, then ``other``'s."""
        return ChromaModels(np.concatenate([self.rgb_mean, other.rgb_mean]))


def shadow_match(
    rgb_mean: np.ndarray,
    models: ChromaModels,
    *,
    tolerance: float,
    max_ratio: float,
    min_sum: float,
    min_ratio: float = 1.0,
    min_blue_shift: float | None = None,
) -> np.ndarray:
    """Segments whose chromaticity matches a path model at another brightness.

    Parameters
    ----------
    rgb_mean : ndarray of shape (K, 3)
        Mean RGB (0..255) of every segment.
    models : ChromaModels
        The kept path models' mean colours (M).
    tolerance : float
        Largest Euclidean distance between chromaticities (rows summing to 1) > 0.
    max_ratio : float
        Largest brightness factor ``(R + G + B)`` between segment and model, either
        way (>= 1).
    min_sum : float
        Segments and models with a mean ``R + G + B`` below this (0..765) never match:
        their chromaticity is quantisation noise.
    min_ratio : float
        Smallest brightness factor of a match, either way (>= 1).
    min_blue_shift : float, optional
        The darker of the pair must have a blue chromaticity higher by at least this
        (None: no direction test).

    Returns
    -------
    ndarray of shape (K,), bool
        True where some model matches.
    """
    if not tolerance > 0:
        raise ValueError(f"tolerance={tolerance} must be > 0 (a chromaticity distance)")
    if not max_ratio >= 1:
        raise ValueError(f"max_ratio={max_ratio} must be >= 1 (a brightness factor)")
    if not 1.0 <= min_ratio <= max_ratio:
        raise ValueError(f"min_ratio={min_ratio} must be in [1, max_ratio={max_ratio}]")
    if not min_sum >= 0:
        raise ValueError(f"min_sum={min_sum} must be >= 0 (sum of mean R, G, B in 0..765)")
    seg = np.asarray(rgb_mean, dtype=np.float64)
    k = seg.shape[0] if seg.ndim == 2 else -1
    if len(models) == 0 or k <= 0:
        return np.zeros(max(k, 0), dtype=bool)
    seg_sum = seg.sum(axis=1)
    mod_sum = models.rgb_mean.sum(axis=1)
    diff = chromaticity(seg)[:, None, :] - chromaticity(models.rgb_mean)[None, :, :]
    d = np.linalg.norm(diff, axis=-1)
    lo = np.maximum(seg_sum, 1e-9)[:, None]
    hi = np.maximum(mod_sum, 1e-9)[None, :]
    ratio = np.maximum(lo / hi, hi / lo)
    bright = (seg_sum >= min_sum)[:, None] & (mod_sum >= min_sum)[None, :]
    ok = (d <= tolerance) & (ratio <= max_ratio) & (ratio >= min_ratio) & bright
    if min_blue_shift is not None:
        # The darker of the pair is lit by the sky only: bluer by at least this much.
        darker = np.where(lo < hi, 1.0, -1.0)
        ok &= darker * diff[..., 2] >= min_blue_shift
    return np.any(ok, axis=1)


def not_a_shadow(
    rgb_mean: np.ndarray,
    models: ChromaModels,
    *,
    min_ratio: float,
    min_sum: float,
    min_red_shift: float,
) -> np.ndarray:
    """Segment-model pairs whose brightness difference a shadow cannot explain.

    A pair at least ``min_ratio`` apart in brightness (mean ``R + G + B``) whose darker
    side is *less* blue (blue chromaticity lower by at least ``min_red_shift``) is not
    one surface in sun and shade: a shadow is lit by the sky alone and turns bluer, so
    the darker side is another, darker material (a brown verge beside a grey trail).

    Parameters
    ----------
    rgb_mean : ndarray of shape (K, 3)
        Mean RGB (0..255) of every segment.
    models : ChromaModels
        The kept path models' mean colours (M).
    min_ratio : float
        Smallest brightness factor, either way (>= 1).
    min_sum : float
        Pairs with a side darker than this mean ``R + G + B`` are never flagged.
    min_red_shift : float
        How much less blue the darker side must be (>= 0).

    Returns
    -------
    ndarray of shape (K, M), bool
    """
    if not min_ratio >= 1:
        raise ValueError(f"min_ratio={min_ratio} must be >= 1 (a brightness factor)")
    if not min_red_shift >= 0:
        raise ValueError(f"min_red_shift={min_red_shift} must be >= 0 (a chromaticity shift)")
    if not min_sum >= 0:
        raise ValueError(f"min_sum={min_sum} must be >= 0 (sum of mean R, G, B in 0..765)")
    seg = np.asarray(rgb_mean, dtype=np.float64)
    k = seg.shape[0] if seg.ndim == 2 else 0
    if len(models) == 0 or k == 0:
        return np.zeros((k, len(models)), dtype=bool)
    seg_sum = seg.sum(axis=1)[:, None]
    mod_sum = models.rgb_mean.sum(axis=1)[None, :]
    lo = np.maximum(seg_sum, 1e-9)
    hi = np.maximum(mod_sum, 1e-9)
    ratio = np.maximum(lo / hi, hi / lo)
    blue = chromaticity(seg)[:, None, 2] - chromaticity(models.rgb_mean)[None, :, 2]
    darker = np.where(lo < hi, 1.0, -1.0)  # +1: the segment is the darker side
    bright = (seg_sum >= min_sum) & (mod_sum >= min_sum)
    return bright & (ratio >= min_ratio) & (darker * blue <= -min_red_shift)


def same_surface(
    rgb_a: np.ndarray,
    rgb_b: np.ndarray,
    *,
    tolerance: float,
    max_ratio: float,
    min_sum: float,
    min_red_shift: float,
) -> np.ndarray:
    """Pairs of mean colours that can be one surface, in the same light or in sun and shade.

    Chromaticities within ``tolerance``, brightness within ``max_ratio`` either way, and
    no :func:`not_a_shadow` contradiction at any brightness factor (the darker side is
    not less blue by ``min_red_shift`` or more).

    Parameters
    ----------
    rgb_a, rgb_b : ndarray of shape (A, 3) and (B, 3)
        Mean RGB (0..255).
    tolerance : float
        Largest chromaticity distance (> 0).
    max_ratio : float
        Largest brightness factor (>= 1).
    min_sum : float
        See :func:`not_a_shadow`.
    min_red_shift : float
        See :func:`not_a_shadow`.

    Returns
    -------
    ndarray of shape (A, B), bool
    """
    if not tolerance > 0:
        raise ValueError(f"tolerance={tolerance} must be > 0 (a chromaticity distance)")
    if not max_ratio >= 1:
        raise ValueError(f"max_ratio={max_ratio} must be >= 1 (a brightness factor)")
    a = np.asarray(rgb_a, dtype=np.float64).reshape(-1, 3)
    b = np.asarray(rgb_b, dtype=np.float64).reshape(-1, 3)
    if a.shape[0] == 0 or b.shape[0] == 0:
        return np.zeros((a.shape[0], b.shape[0]), dtype=bool)
    d = np.linalg.norm(chromaticity(a)[:, None] - chromaticity(b)[None], axis=-1)
    sa = np.maximum(a.sum(axis=1), 1e-9)[:, None]
    sb = np.maximum(b.sum(axis=1), 1e-9)[None, :]
    ratio = np.maximum(sa / sb, sb / sa)
    other = not_a_shadow(
        a, ChromaModels(b), min_ratio=1.0, min_sum=min_sum, min_red_shift=min_red_shift
    )
    return (d <= tolerance) & (ratio <= max_ratio) & ~other


# -- the online classifier (exanav.kernels.segment_features) ---------------------------------------
def online_features(rgb: np.ndarray, labels: np.ndarray, roi_col: float) -> np.ndarray:
    """Return the (K, 13) feature table of :mod:`exanav.kernels.segment_features`, in NumPy.

    Written from the module's table of features by bincounts over every pixel, not by
    the kernel's runs of labels.
    """
    img = np.asarray(rgb, dtype=np.int64)
    lab = np.asarray(labels).astype(np.int64)
    h, w = lab.shape
    k = int(lab.max()) + 1
    inten = img.sum(axis=2)
    pad = np.pad(inten, 1, mode="edge")
    grad = np.abs(pad[1:-1, 2:] - pad[1:-1, :-2]) + np.abs(pad[2:, 1:-1] - pad[:-2, 1:-1])
    rows, cols = np.mgrid[0:h, 0:w]
    flat = lab.reshape(-1)

    def total(values: np.ndarray) -> np.ndarray:
        return np.bincount(flat, weights=values.reshape(-1).astype(np.float64), minlength=k)

    n = np.bincount(flat, minlength=k).astype(np.float64)
    r, g, b = (total(img[..., c]) for c in range(3))
    table = np.zeros((k, 13))
    used = n > 0
    rgb_sum = r + g + b
    with np.errstate(invalid="ignore", divide="ignore"):
        cr = np.where(rgb_sum > 0, r / rgb_sum, 1.0 / 3.0)
        cg = np.where(rgb_sum > 0, g / rgb_sum, 1.0 / 3.0)
        mean_i = rgb_sum / n
        hi = np.maximum(r, np.maximum(g, b))
        lo = np.minimum(r, np.minimum(g, b))
        sat = np.where(hi > 0, (hi - lo) / hi, 0.0)
        rmin = np.full(k, h, np.int64)
        rmax = np.full(k, -1, np.int64)
        cmin = np.full(k, w, np.int64)
        cmax = np.full(k, -1, np.int64)
        np.minimum.at(rmin, flat, rows.reshape(-1))
        np.maximum.at(rmax, flat, rows.reshape(-1))
        np.minimum.at(cmin, flat, cols.reshape(-1))
        np.maximum.at(cmax, flat, cols.reshape(-1))
        bw = (cmax - cmin + 1).astype(np.float64)
        bh = (rmax - rmin + 1).astype(np.float64)
        feats = [
            cr, cg, mean_i / 765.0, sat, (total(grad) / n) / (mean_i + 24.0),
            (total(rows) / n) / max(h - 1, 1), np.abs(total(cols) / n - roi_col) / (0.5 * w),
            n / (h * w), np.log(bw / bh), n / (bw * bh), n,
            ((cmin == 0) | (cmax == w - 1)).astype(np.float64), (rmin == 0).astype(np.float64),
        ]  # fmt: skip
    for c, values in enumerate(feats):
        table[used, c] = values[used]
    return table


def online_targets(
    table: np.ndarray, positives: np.ndarray, negative_rows: float,
    exclude: np.ndarray | None = None,
) -> np.ndarray:
    """Return the training labels: 1 positive, 0 negative, -1 neither (module notes)."""
    k = table.shape[0]
    target = np.full(k, -1, np.int32)
    target[np.asarray(positives, dtype=np.int64)] = 1
    excluded = np.zeros(k, bool) if exclude is None else np.asarray(exclude, bool)
    negative = ((target != 1) & (table[:, 10] > 0) & ~excluded & (table[:, 11] > 0)
                & (table[:, 5] < negative_rows))  # fmt: skip
    target[negative] = 0
    return target


def _sigmoid(x: np.ndarray) -> np.ndarray:
    return 1.0 / (1.0 + np.exp(-x))


def train_online(
    table: np.ndarray, target: np.ndarray, *, ridge: float, iterations: int,
    use: tuple[bool, ...], pixel_weights: bool = False,
) -> np.ndarray:
    """Return the (31,) model: class-balanced, standardised, ridge logistic regression.

    The same estimator as the kernel, fitted with NumPy's dense solve (not Cholesky).
    """
    nf = 10
    model = np.zeros(1 + 3 * nf)
    model[1 + 2 * nf:] = 1.0
    pos, neg = target == 1, target == 0
    if not pos.any() or not neg.any():
        return model
    mass = table[:, 10] if pixel_weights else np.ones(table.shape[0])
    weight = np.zeros(table.shape[0])
    weight[pos] = mass[pos] / mass[pos].sum()
    weight[neg] = mass[neg] / mass[neg].sum()
    x = table[:, :nf]
    mean = (weight[:, None] * x).sum(axis=0) / 2.0
    scale = np.sqrt((weight[:, None] * (x - mean) ** 2).sum(axis=0) / 2.0) + 1e-3
    flags = np.asarray(use, bool)
    z = np.where(flags, (x - mean) / scale, 0.0)
    design = np.hstack([np.ones((x.shape[0], 1)), z])[pos | neg]
    y = pos[pos | neg].astype(np.float64)
    wt = weight[pos | neg]
    beta = np.zeros(nf + 1)
    penalty = np.full(nf + 1, ridge)
    penalty[0] = 0.0
    for _ in range(iterations):
        q = _sigmoid(design @ beta)
        g = design.T @ (wt * (q - y)) + penalty * beta
        hess = (design * (wt * np.maximum(q * (1 - q), 1e-9))[:, None]).T @ design
        hess += np.diag(penalty)
        hess[0, 0] += 1e-9
        beta = beta - np.linalg.solve(hess, g)
    model[: nf + 1] = beta
    model[1 + nf: 1 + 2 * nf] = mean
    model[1 + 2 * nf:] = scale
    return model


def decide_online(
    table: np.ndarray, target: np.ndarray, model: np.ndarray, *, threshold: float,
    use: tuple[bool, ...],
) -> tuple[np.ndarray, np.ndarray]:
    """Return (probability, decision) per segment for a model of :func:`train_online`."""
    nf = 10
    trained = (target == 1).any() and (target == 0).any()
    z = np.where(np.asarray(use, bool),
                 (table[:, :nf] - model[1 + nf: 1 + 2 * nf]) / model[1 + 2 * nf:], 0.0)  # fmt: skip
    prob = _sigmoid(model[0] + z @ model[1: nf + 1]) if trained else np.zeros(table.shape[0])
    prob = np.where(table[:, 10] > 0, prob, 0.0)
    return prob, ((target == 1) | (prob > threshold)).astype(np.uint8)
