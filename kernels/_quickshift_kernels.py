"""Warp kernels for Quick shift (private; the API is :func:`exanav.kernels.quickshift`).

Four kernels, launched in this order on ``dim=(rows, width)`` (``density``, ``link``,
``relabel``) or ``dim=height * width`` (``find_roots``), with an exclusive prefix sum
(``wp.utils.array_scan``) between ``find_roots`` and ``relabel``:

1. ``density``: Parzen density of every pixel over a square window, accumulated in
   integers so that every device produces the same bits. On the CPU,
   ``density_scatter`` (with ``clear`` and ``accumulate``) computes the same integers
   with half the work.
2. ``link``: the nearest pixel of higher (density, index) within joint distance tau.
3. ``find_roots``: walk each chain to its root; mark the roots.
4. ``relabel``: label = number of roots before this pixel's root in raster order.

Floating point is used only for products of table values (density; the one addition,
``+ 0.5`` after an exact power-of-two scaling, rounds the same with or without FMA) and
for sums of table values (link distances; no products to fuse). The module also turns
FMA contraction off. With IEEE rounding, CPU and CUDA therefore compute identical
densities, distances and labels; the density sum itself is an integer. The tables are
built on the host by :func:`exanav.kernels.quickshift`.
"""

from __future__ import annotations

import warp as wp

wp.set_module_options({"enable_backward": False, "fuse_fp": False})


@wp.kernel
def density(
    image: wp.array3d[wp.uint8],
    spatial: wp.array2d[float],
    colour: wp.array1d[float],
    radius: int,
    scale: float,
    row0: int,
    dens: wp.array2d[wp.int32],
):
    """Integer Parzen density of pixel (row0 + i, j).

    ``dens = sum_y round(spatial[|dr|, |dc|] * colour[|dR|] * colour[|dG|] *
    colour[|dB|] * scale)`` over the pixels y of the (2 radius + 1)^2 window clipped to
    the image, the pixel itself included. The products are float32, left to right;
    ``scale`` is a power of two, so ``w * scale`` is exact and adding 0.5 before the
    truncation is the only rounding (the same with or without FMA).
    """
    i, j = wp.tid()
    i = i + row0
    height = image.shape[0]
    width = image.shape[1]
    r = int(image[i, j, 0])
    g = int(image[i, j, 1])
    b = int(image[i, j, 2])
    r_lo = wp.max(i - radius, 0)
    r_hi = wp.min(i + radius, height - 1)
    c_lo = wp.max(j - radius, 0)
    c_hi = wp.min(j + radius, width - 1)
    acc = int(0)  # noqa: UP018, RUF046 (Warp: a bare literal is a constant in loops)
    for y in range(r_lo, r_hi + 1):
        dy = wp.abs(y - i)
        for x in range(c_lo, c_hi + 1):
            w = spatial[dy, wp.abs(x - j)]
            w = w * colour[wp.abs(int(image[y, x, 0]) - r)]
            w = w * colour[wp.abs(int(image[y, x, 1]) - g)]
            w = w * colour[wp.abs(int(image[y, x, 2]) - b)]
            acc += int(w * scale + 0.5)  # w * scale is exact: one rounding, FMA or not
    dens[i, j] = acc


@wp.kernel
def density_scatter(
    image: wp.array3d[wp.uint8],
    spatial: wp.array2d[float],
    colour: wp.array1d[float],
    radius: int,
    scale: float,
    row0: int,
    acc: wp.array2d[wp.int32],
):
    """Add pixel (row0 + i, j)'s share of the density to ``acc`` (zeroed beforehand).

    The same integer density as ``density`` at half the work, for the CPU: each term is
    symmetric in its two pixels, so every pair within the window is weighed once, by
    the pixel that comes first in raster order, and added to both. The additions are
    atomic (plain adds on Warp's serial CPU backend); integer sums do not depend on their
    order, so the result has the same bits as ``density``.
    """
    i, j = wp.tid()
    i = i + row0
    height = image.shape[0]
    width = image.shape[1]
    r = int(image[i, j, 0])
    g = int(image[i, j, 1])
    b = int(image[i, j, 2])
    r_hi = wp.min(i + radius, height - 1)
    c_lo = wp.max(j - radius, 0)
    c_hi = wp.min(j + radius, width - 1)
    w0 = spatial[0, 0] * colour[0]
    w0 = w0 * colour[0]
    w0 = w0 * colour[0]
    own = int(w0 * scale + 0.5)
    for x in range(j + 1, c_hi + 1):  # the rest of this row
        w = spatial[0, x - j]
        w = w * colour[wp.abs(int(image[i, x, 0]) - r)]
        w = w * colour[wp.abs(int(image[i, x, 1]) - g)]
        w = w * colour[wp.abs(int(image[i, x, 2]) - b)]
        q = int(w * scale + 0.5)
        own += q
        wp.atomic_add(acc, i, x, q)
    for y in range(i + 1, r_hi + 1):  # the rows below
        dy = y - i
        for x in range(c_lo, c_hi + 1):
            w = spatial[dy, wp.abs(x - j)]
            w = w * colour[wp.abs(int(image[y, x, 0]) - r)]
            w = w * colour[wp.abs(int(image[y, x, 1]) - g)]
            w = w * colour[wp.abs(int(image[y, x, 2]) - b)]
            q = int(w * scale + 0.5)
            own += q
            wp.atomic_add(acc, y, x, q)
    wp.atomic_add(acc, i, j, own)


@wp.kernel
def clear(acc: wp.array2d[wp.int32]):
    """``acc = 0``."""
    i, j = wp.tid()
    acc[i, j] = 0


@wp.kernel
def accumulate(total: wp.array2d[wp.int32], part: wp.array2d[wp.int32]):
    """``total += part``."""
    i, j = wp.tid()
    total[i, j] = total[i, j] + part[i, j]


@wp.kernel
def link(
    image: wp.array3d[wp.uint8],
    dens: wp.array2d[wp.int32],
    colour_sq: wp.array1d[float],
    offsets: wp.array2d[wp.int32],
    bound: float,
    row0: int,
    parent: wp.array1d[wp.int32],
    root: wp.array1d[wp.int32],
):
    """Link pixel (row0 + i, j) to its nearest neighbour of higher density.

    A neighbour y ranks higher than x when ``(dens[y], index(y)) > (dens[x], index(x))``
    (index = row * width + col), a strict total order, so the links form a forest. The
    squared joint distance is ``float(dr^2 + dc^2) + colour_sq[|dR|] + colour_sq[|dG|]
    + colour_sq[|dB|]`` (added in that order). Candidates are higher neighbours with
    distance < ``bound`` (the next float32 above tau^2, i.e. distance <= tau^2); the
    smallest distance wins and, among equal distances, the smallest index (the first in
    raster order). Pixels without a candidate are roots (parent = own index). Also
    resets ``root`` to -1.

    ``offsets`` rows are (dr, dc, dr^2 + dc^2) for every offset with ``float32(dr^2 +
    dc^2) <= tau^2``, sorted by dr^2 + dc^2. The joint distance is at least the spatial
    one, so the scan stops at the first offset spatially farther than the best distance
    so far: most pixels have a higher neighbour at 1-2 px and look at a dozen offsets.
    """
    i, j = wp.tid()
    i = i + row0
    height = image.shape[0]
    width = image.shape[1]
    me = i * width + j
    d0 = dens[i, j]
    r = int(image[i, j, 0])
    g = int(image[i, j, 1])
    b = int(image[i, j, 2])
    best = bound
    best_idx = me
    for k in range(offsets.shape[0]):
        spatial = float(offsets[k, 2])
        if spatial > best:
            break
        y = i + offsets[k, 0]
        x = j + offsets[k, 1]
        if y >= 0 and y < height and x >= 0 and x < width:
            idx = y * width + x
            dn = dens[y, x]
            if dn > d0 or (dn == d0 and idx > me):
                dist = spatial + colour_sq[wp.abs(int(image[y, x, 0]) - r)]
                dist = dist + colour_sq[wp.abs(int(image[y, x, 1]) - g)]
                dist = dist + colour_sq[wp.abs(int(image[y, x, 2]) - b)]
                if dist < best or (dist == best and idx < best_idx):
                    best = dist
                    best_idx = idx
    parent[me] = best_idx
    root[me] = -1


@wp.kernel
def find_roots(
    parent: wp.array1d[wp.int32],
    root: wp.array1d[wp.int32],
    is_root: wp.array1d[wp.int32],
):
    """Walk the chain of pixel k to its root; ``is_root[k] = 1`` if k is a root.

    The walk stops early at a node whose ``root`` is already known (>= 0). Entries are
    written once, with their final value, so reading one that another thread is writing
    sees either -1 or the correct root: the result does not depend on thread order.
    """
    k = wp.tid()
    p = k
    result = int(-1)  # noqa: UP018, RUF046 (Warp: a bare literal is a constant in loops)
    while result < 0:
        known = root[p]
        if known >= 0:
            result = known
        else:
            q = parent[p]
            if q == p:
                result = p
            else:
                p = q
    root[k] = result
    if parent[k] == k:
        is_root[k] = 1
    else:
        is_root[k] = 0


@wp.kernel
def relabel(
    root: wp.array1d[wp.int32],
    is_root: wp.array1d[wp.int32],
    offsets: wp.array1d[wp.int32],
    labels: wp.array2d[wp.int32],
    n_labels: wp.array1d[wp.int32],
):
    """``labels = offsets[root]`` (offsets: exclusive prefix sum of ``is_root``)."""
    i, j = wp.tid()
    width = labels.shape[1]
    labels[i, j] = offsets[root[i * width + j]]
    if i == 0 and j == 0:
        last = labels.shape[0] * width - 1
        n_labels[0] = offsets[last] + is_root[last]
