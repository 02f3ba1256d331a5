"""Segment Gaussian models and the path class mixture (thesis 4.6).

Every segment is a Gaussian ``N(mu, Sigma)`` in HSV (hue in degrees [0, 360), S and V in
[0, 1]), as computed by :func:`exanav.kernels.segment_stats` (4.6.1: the hue mean comes from the
RGB mean, hue deviations are taken on the circle). The segments that overlap the ROI are
merged pairwise while similar (equation 4.3 with the floor of equation 4.4;
:func:`exanav.kernels.classify.merge_models`), and the merged models covering more than ``c`` of
the ROI are the path class (4.6.2).
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import numpy as np

from exanav.kernels.classify import merge_models

__all__ = ["PathModel", "SegmentModels", "build_path_model", "pool_colours", "roi_spread"]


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
        """Build from a :class:`exanav.kernels.SegmentStats` (``count``, ``hsv_mean``, ...)."""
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


def build_path_model(
    segments: SegmentModels,
    roi_area: int,
    *,
    merge_floor: tuple[float, float, float],
    coverage: float,
    threshold: float = 1.0,
    min_saturation_for_hue: float = 0.0,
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
        Saturation below which hue differences are scaled down (0: never).

    Returns
    -------
    PathModel
    """
    if roi_area <= 0:
        raise ValueError(f"roi_area={roi_area} must be > 0 pixels")
    if not 0.0 <= coverage < 1.0:
        raise ValueError(f"coverage={coverage} must be in [0, 1)")
    inside = np.flatnonzero(segments.roi_count > 0)
    part = segments.take(inside)
    count, mean, cov, roi, groups = merge_models(
        part.mean, part.cov, part.count, part.roi_count, merge_floor,
        threshold=threshold, min_saturation_for_hue=min_saturation_for_hue,
    )  # fmt: skip
    merged = SegmentModels(count, mean, cov, roi)
    cov_frac = merged.roi_count / float(roi_area)
    return PathModel(merged=merged, coverage=cov_frac, kept=cov_frac > coverage,
                     groups=[inside[g] for g in groups])  # fmt: skip


def pool_colours(rgb_mean: np.ndarray, count: np.ndarray, groups: list[np.ndarray]) -> np.ndarray:
    """Pixel-weighted mean RGB of each group of segments (an empty group gives black).

    Parameters
    ----------
    rgb_mean : ndarray of shape (K, 3)
        Mean RGB of every segment (label ``k`` at row ``k``).
    count : ndarray of shape (K,)
        Pixels of every segment.
    groups : list of ndarray of int
        Segment labels of each model.

    Returns
    -------
    ndarray of shape (len(groups), 3), float64
    """
    rgb = np.asarray(rgb_mean, dtype=np.float64)
    n = np.asarray(count, dtype=np.float64)
    out = np.zeros((len(groups), 3))
    for m, g in enumerate(groups):
        if len(g) == 0:
            continue
        ng = n[g]
        total = ng.sum()
        if total > 0:
            out[m] = (ng[:, None] * rgb[g]).sum(axis=0) / total
    return out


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
    dev = kept.mean - kept.mean[int(np.argmax(w))]  # around the dominant model
    dev[:, 0] = np.mod(dev[:, 0] + 180.0, 360.0) - 180.0  # hue on the circle
    wc = w[:, None]
    centre = (wc * dev).sum(axis=0)
    diag = kept.cov.reshape(-1, 9)[:, ::4]  # the three variances
    return (wc * (diag + (dev - centre) ** 2)).sum(axis=0)
