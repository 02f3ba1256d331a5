"""Plain NumPy Quick shift, the test oracle for :func:`exanav.kernels.quickshift` (small images).

Written from the algorithm's definition (thesis Algorithm 3; Vedaldi & Soatto 2008), not
from the Warp code: it loops over window offsets in raster order and vectorises over
pixels. Two density modes:

- ``exact=False`` (default): the discretisation that :func:`exanav.kernels.quickshift`
  documents (float32 table products, scaled by a power of two and rounded to integers;
  float32 distances added in a fixed order). The Warp kernels must match this bit for
  bit, so the labels must be identical, not just equal up to renumbering.
- ``exact=True``: float64 ``exp`` per neighbour and float64 distances, the textbook
  algorithm; it differs from the above only where two densities are within rounding of
  each other.

Ties are broken the same way in both: density ties by the larger pixel index, equal
link distances by the first neighbour in raster order.
"""

from __future__ import annotations

import math

import numpy as np

FLUSH = 2.0**-30


def _window_slices(h: int, w: int, dy: int, dx: int) -> tuple[tuple[slice, slice], ...] | None:
    """Slices (target, neighbour) of all pixels (i, j) whose (i + dy, j + dx) is inside."""
    r0, r1 = max(0, -dy), min(h, h - dy)
    c0, c1 = max(0, -dx), min(w, w - dx)
    if r0 >= r1 or c0 >= c1:
        return None
    return (slice(r0, r1), slice(c0, c1)), (slice(r0 + dy, r1 + dy), slice(c0 + dx, c1 + dx))


def density(image: np.ndarray, sigma: float, ratio: float, *, exact: bool = False) -> np.ndarray:
    """Parzen density over the square window of half-width ceil(3 sigma), border-clipped.

    Returns int64 (exact=False) or float64 (exact=True), shape (H, W).
    """
    img = image.astype(np.int64)
    h, w = img.shape[:2]
    radius = math.ceil(3.0 * sigma)
    inv = 1.0 / (2.0 * sigma * sigma)
    if exact:
        dens = np.zeros((h, w), dtype=np.float64)
    else:
        dens = np.zeros((h, w), dtype=np.int64)
        levels = np.arange(256, dtype=np.float64)
        colour = np.exp(-((ratio * levels) ** 2) * inv).astype(np.float32)
        colour[colour < FLUSH] = 0.0
        bits = math.floor(math.log2((2**31 - 1) / (2 * radius + 1) ** 2))
        scale = np.float32(2.0 ** min(bits, 24))
        d = np.arange(radius + 1, dtype=np.float64)
        spatial = np.exp(-(d[:, None] ** 2 + d[None, :] ** 2) * inv).astype(np.float32)
        spatial[spatial < FLUSH] = 0.0
    for dy in range(-radius, radius + 1):
        for dx in range(-radius, radius + 1):
            sl = _window_slices(h, w, dy, dx)
            if sl is None:
                continue
            (ti, tj), (ni, nj) = sl
            diff = np.abs(img[ti, tj] - img[ni, nj])
            s = dy * dy + dx * dx
            if exact:
                dens[ti, tj] += np.exp(-(s + (ratio**2) * (diff**2).sum(axis=2)) * inv)
            else:
                wgt = spatial[abs(dy), abs(dx)] * colour[diff[..., 0]]
                wgt = wgt * colour[diff[..., 1]]
                wgt = wgt * colour[diff[..., 2]]
                dens[ti, tj] += (wgt * scale + np.float32(0.5)).astype(np.int64)
    if not exact:
        assert dens.max() < 2**31, "density overflowed int32"
    return dens


def link(
    image: np.ndarray, dens: np.ndarray, tau: float, ratio: float, *, exact: bool = False
) -> np.ndarray:
    """Parent (flat index) of every pixel: nearest higher neighbour within tau, or itself."""
    img = image.astype(np.int64)
    h, w = img.shape[:2]
    index = np.arange(h * w, dtype=np.int64).reshape(h, w)
    parent = index.copy()
    if exact:
        tau_sq = tau * tau
        best = np.full((h, w), np.inf)
    else:
        tau_sq = np.float32(tau * tau)
        best = np.full((h, w), np.inf, dtype=np.float32)
        levels = np.arange(256, dtype=np.float64)
        colour_sq = ((ratio * levels) ** 2).astype(np.float32)
    reach = math.floor(tau) + 1
    for dy in range(-reach, reach + 1):
        for dx in range(-reach, reach + 1):
            sl = _window_slices(h, w, dy, dx)
            if sl is None:
                continue
            (ti, tj), (ni, nj) = sl
            diff = np.abs(img[ti, tj] - img[ni, nj])
            s = dy * dy + dx * dx
            if exact:
                dist = s + (ratio**2) * (diff**2).sum(axis=2)
            else:
                dist = np.float32(s) + colour_sq[diff[..., 0]]
                dist = dist + colour_sq[diff[..., 1]]
                dist = dist + colour_sq[diff[..., 2]]
            d_me, d_nb = dens[ti, tj], dens[ni, nj]
            higher = (d_nb > d_me) | ((d_nb == d_me) & (index[ni, nj] > index[ti, tj]))
            better = higher & (dist <= tau_sq) & (dist < best[ti, tj])
            best[ti, tj] = np.where(better, dist, best[ti, tj])
            parent[ti, tj] = np.where(better, index[ni, nj], parent[ti, tj])
    return parent.ravel()


def roots(parent: np.ndarray) -> np.ndarray:
    """Root of every node of the forest ``parent`` (pointer jumping)."""
    root = parent.copy()
    while True:
        nxt = root[root]
        if np.array_equal(nxt, root):
            return root
        root = nxt


def quickshift_reference(
    image: np.ndarray,
    sigma: float = 2.0,
    tau: float = 8.0,
    ratio: float = 1.0 / 255.0,
    *,
    exact: bool = False,
) -> np.ndarray:
    """Quick shift labels (H, W) int32, numbered by the raster order of segment roots."""
    dens = density(image, sigma, ratio, exact=exact)
    parent = link(image, dens, tau, ratio, exact=exact)
    root = roots(parent)
    labels = np.unique(root, return_inverse=True)[1]
    return labels.reshape(image.shape[:2]).astype(np.int32)


def partition_agreement(a: np.ndarray, b: np.ndarray) -> float:
    """Fraction of pixels on which two labellings agree after the best one-to-one match.

    Pairs of labels are matched greedily by the size of their overlap (contingency
    table), each label used once; 1.0 means identical partitions.
    """
    a = np.asarray(a).ravel()
    b = np.asarray(b).ravel()
    pairs, counts = np.unique(np.stack([a, b]), axis=1, return_counts=True)
    order = np.argsort(-counts, kind="stable")
    used_a: set[int] = set()
    used_b: set[int] = set()
    agree = 0
    for k in order:
        la, lb = int(pairs[0, k]), int(pairs[1, k])
        if la in used_a or lb in used_b:
            continue
        used_a.add(la)
        used_b.add(lb)
        agree += int(counts[k])
    return agree / a.size
