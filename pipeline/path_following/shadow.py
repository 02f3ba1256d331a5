"""Shadow-tolerant matching of segments to the path models by chromaticity (issues 6, 8).

A hard shadow scales a surface's RGB by roughly one factor per frame (the direct sun is
missing, the sky still lights it), so its brightness falls several times while its
chromaticity ``(R, G, B) / (R + G + B)`` barely moves. In HSV, the thesis's colour space,
a shadowed patch of path is far from the sunlit path model in V and, at V ~ 0.1, its hue
and saturation are noise: equation 4.3 rejects it, and the path region becomes the
shadow (or stops at it). This module adds a second, shadow-tolerant test: a segment
whose mean chromaticity is within ``tolerance`` of a kept model's, and whose brightness
is within a bounded factor of the model's, joins the path class.

The brightness factor is bounded in both directions (the ROI may be in the shadow with
the sunlit path ahead, or the reverse), from below (segments at about the model's
brightness are left to equation 4.3) and from above. Segments too dark to have a reliable
chromaticity (mean ``R + G + B`` below ``min_sum``) never match this way.

Colour alone would also join a darker verge of similar chromaticity (the brown bushes
of the Freiburg trails: dev mean IoU 0.710 -> 0.56 with a tolerance of 0.05). The
physics of a shadow separates them: the shadowed surface is lit by the sky alone, which
is bluer than the sun, so the darker side of a shadow pair has the higher blue
chromaticity (Finlayson et al. build their illumination-invariant image on the same
shift along the illuminant direction). With ``min_blue_shift`` the darker of the pair
must be bluer by at least that much; the bushes are darker and redder.

The same physics gives a veto (:func:`not_a_shadow`): a pair at least ``min_ratio``
apart in brightness whose darker side is *less* blue is two materials, not one in sun and
shade; equation 4.3 with the wide classification floors of the robust method would
otherwise join a dark verge to a brighter trail of similar hue (``freiburg_nb2``).
:func:`same_surface` combines both: one surface seen in one light or in sun and shade.

References
----------
G. D. Finlayson, S. D. Hordley, C. Lu, M. S. Drew, "On the removal of shadows from
images", IEEE TPAMI 28(1), 2006.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["ChromaModels", "chromaticity", "not_a_shadow", "same_surface", "shadow_match"]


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
        return cls(out)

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
