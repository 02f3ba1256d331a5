"""Warp kernels of the path class (thesis 4.6.2), wrapped by :mod:`exanav.kernels.classify`.

The floored distance, the ROI merging and the classification of every segment.

Segment statistics come as rows of the (C, 18) table of :mod:`exanav.kernels.stats` (mean RGB
in columns 1-3, HSV mean in 4-6, the HSV covariance row-major in 7-15); path models as
packed (M, 12) rows (HSV mean, then the covariance row-major) with their mean RGB in a
separate (M, 3) array. Every per-frame value (K, M, the parameters) is read from device
memory, so a classification records into one CUDA graph per crop.
"""

import warp as wp

wp.set_module_options({"enable_backward": False})

TINY = wp.constant(wp.float64(1e-300))
INF = wp.constant(wp.float64(1e300))
#: Below this bound on every eigenvalue, nothing is floored up (see floored_distance_units).
BELOW_ONE = wp.constant(wp.float64(1.0 - 1.0e-6))

#: Bits of the per-pair flags written by :func:`pair_flags`.
MATCH = wp.constant(1)
VETO = wp.constant(2)
SHADOW = wp.constant(4)


@wp.struct
class ClassifyParams:
    """The classification's parameters (one element of a device array).

    ``floor`` is the eq. 4.4 floor (H deg^2, S, V), ``min_sat`` the saturation below which
    the hue difference is scaled down, ``threshold`` the right-hand side of eq. 4.3. The
    shadow match (``shadow`` != 0) uses ``tolerance``, ``min_ratio``, ``max_ratio``,
    ``min_sum`` and, when ``blue_test`` != 0, ``min_blue_shift``; the veto (``veto`` != 0)
    uses ``min_ratio``, ``min_sum`` and ``veto_shift``; the blanket test (``blanket`` !=
    0) drops models covering ``width_frac`` of the width on more than ``blanket_rows`` of
    the rows, except (``same_surface`` != 0) one surface with a model that is no blanket.
    """

    floor: wp.vec3d
    min_sat: wp.float64
    threshold: wp.float64
    shadow: wp.int32
    tolerance: wp.float64
    min_ratio: wp.float64
    max_ratio: wp.float64
    min_sum: wp.float64
    blue_test: wp.int32
    min_blue_shift: wp.float64
    veto: wp.int32
    veto_shift: wp.float64
    blanket: wp.int32
    blanket_rows: wp.float64
    width_frac: wp.float64
    same_surface: wp.int32


# -- the floored Mahalanobis distance (eq. 4.3 with the floor of eq. 4.4) ----------------
@wp.func
def hue_difference(a: wp.vec3d, b: wp.vec3d, min_sat: wp.float64) -> wp.float64:
    """``a[0] - b[0]`` wrapped to [-180, 180) degrees, scaled by ``min(S) / min_sat`` <= 1."""
    dh = a[0] - b[0] + wp.float64(180.0)
    dh = dh - wp.float64(360.0) * wp.floor(dh / wp.float64(360.0)) - wp.float64(180.0)
    if min_sat > wp.float64(0.0):
        dh = dh * wp.clamp(wp.min(a[1], b[1]) / min_sat, wp.float64(0.0), wp.float64(1.0))
    return dh


@wp.func
def clamp_dd1(a: wp.float64, b: wp.float64, a1: wp.float64, b1: wp.float64) -> wp.float64:
    """``f[a, b]`` of ``f(x) = 1 - 1/max(x, 1)`` for ``a >= b``; ``a1, b1`` clamped."""
    ratio = wp.float64(1.0)
    if not (b > wp.float64(1.0)):
        ratio = (a1 - b1) / wp.max(a - b, TINY)
    return ratio / (a1 * b1)


@wp.func
def floored_distance(
    ma: wp.vec3d, ca: wp.mat33d, mb: wp.vec3d, cb: wp.mat33d, floor: wp.vec3d, min_sat: wp.float64
) -> wp.float64:
    """``d^T floor(ca + cb)^-1 d`` of one pair, ``d = ma - mb`` (hue on the circle).

    See :func:`floored_distance_r`, which takes the floor's square roots.
    """
    r = wp.vec3d(wp.sqrt(floor[0]), wp.sqrt(floor[1]), wp.sqrt(floor[2]))
    return floored_distance_r(ma, ca, mb, cb, r, min_sat)


@wp.func
def floor_units_difference(
    ma: wp.vec3d, mb: wp.vec3d, r: wp.vec3d, min_sat: wp.float64
) -> wp.vec3d:
    """``y = R^-1 (ma - mb)`` (hue on the circle, scaled by :func:`hue_difference`)."""
    return wp.vec3d(hue_difference(ma, mb, min_sat) / r[0], (ma[1] - mb[1]) / r[1],
                    (ma[2] - mb[2]) / r[2])  # fmt: skip


@wp.func
def floor_units_diagonal(ca: wp.mat33d, cb: wp.mat33d, r: wp.vec3d) -> wp.vec3d:
    """Return the diagonal of ``A = R^-1 (ca + cb) R^-1``."""
    return wp.vec3d((ca[0, 0] + cb[0, 0]) / (r[0] * r[0]), (ca[1, 1] + cb[1, 1]) / (r[1] * r[1]),
                    (ca[2, 2] + cb[2, 2]) / (r[2] * r[2]))  # fmt: skip


@wp.func
def floor_units_off_diagonal(ca: wp.mat33d, cb: wp.mat33d, r: wp.vec3d) -> wp.vec3d:
    """Return ``(A_01, A_02, A_12)`` of ``A = R^-1 (ca + cb) R^-1``, symmetrised."""
    half = wp.float64(0.5)
    return wp.vec3d(half * (ca[0, 1] + ca[1, 0] + cb[0, 1] + cb[1, 0]) / (r[0] * r[1]),
                    half * (ca[0, 2] + ca[2, 0] + cb[0, 2] + cb[2, 0]) / (r[0] * r[2]),
                    half * (ca[1, 2] + ca[2, 1] + cb[1, 2] + cb[2, 1]) / (r[1] * r[2]))  # fmt: skip


@wp.func
def largest_eigenvalue_bound(diag: wp.vec3d, off: wp.vec3d) -> wp.float64:
    """Gershgorin's bound: no eigenvalue of the symmetric ``A`` exceeds this."""
    return wp.max(wp.max(diag[0] + wp.abs(off[0]) + wp.abs(off[1]),
                         diag[1] + wp.abs(off[0]) + wp.abs(off[2])),
                  diag[2] + wp.abs(off[1]) + wp.abs(off[2]))  # fmt: skip


@wp.func
def floored_distance_r(
    ma: wp.vec3d, ca: wp.mat33d, mb: wp.vec3d, cb: wp.mat33d, r: wp.vec3d, min_sat: wp.float64
) -> wp.float64:
    """:func:`floored_distance` with ``r = sqrt(floor)`` per channel.

    A loop over many pairs takes the square roots once.
    """
    return floored_distance_units(floor_units_difference(ma, mb, r, min_sat),
                                  floor_units_diagonal(ca, cb, r),
                                  floor_units_off_diagonal(ca, cb, r))  # fmt: skip


@wp.func
def floored_distance_units(y: wp.vec3d, diag: wp.vec3d, off: wp.vec3d) -> wp.float64:
    """Return the floored distance of ``y = R^-1 d`` and ``A = R^-1 (ca + cb) R^-1``.

    The distance is ``sum_i (v_i . y)^2 / max(l_i, 1)`` over the eigenpairs of ``A``, i.e.
    ``|y|^2 - y^T f(A) y`` with ``f(x) = 1 - 1/max(x, 1)``. The eigenvalues come from the
    trigonometric solution of the characteristic cubic and ``f(A)`` from Newton's divided
    differences ``f[l1] I + f[l1, l2] (A - l1) + f[l1, l2, l3] (A - l1)(A - l2)``, each in
    a form without cancellation on either side of the clamp, so repeated eigenvalues (the
    zero covariance of a one-pixel segment) need no special case and no eigenvector is
    formed. When Gershgorin's bound puts every eigenvalue below 1 (by 1e-6, far more
    than the rounding of the eigenvalues), every ``f`` is 0 and the distance is
    ``|y|^2``, which the cubic would give to the bit: it is not solved.
    """
    one = wp.float64(1.0)
    y0 = y[0]
    y1 = y[1]
    y2 = y[2]
    yy = y0 * y0 + y1 * y1 + y2 * y2
    if largest_eigenvalue_bound(diag, off) < BELOW_ONE:
        return wp.max(yy, wp.float64(0.0))
    a00 = diag[0]
    a11 = diag[1]
    a22 = diag[2]
    a01 = off[0]
    a02 = off[1]
    a12 = off[2]
    q = (a00 + a11 + a22) / wp.float64(3.0)
    b00 = a00 - q
    b11 = a11 - q
    b22 = a22 - q
    p2 = (b00 * b00 + b11 * b11 + b22 * b22
          + wp.float64(2.0) * (a01 * a01 + a02 * a02 + a12 * a12)) / wp.float64(6.0)  # fmt: skip
    p = wp.sqrt(p2)
    det_b = (b00 * (b11 * b22 - a12 * a12) - a01 * (a01 * b22 - a12 * a02)
             + a02 * (a01 * a12 - b11 * a02))  # fmt: skip
    c = wp.clamp(det_b / wp.max(wp.float64(2.0) * p2 * p, TINY), -one, one)
    phi = wp.acos(c) / wp.float64(3.0)
    l1 = q + wp.float64(2.0) * p * wp.cos(phi)
    l3 = q + wp.float64(2.0) * p * wp.cos(phi + wp.float64(2.0943951023931953))
    l2 = wp.clamp(wp.float64(3.0) * q - l1 - l3, l3, l1)  # rounding can put it a hair outside
    u0 = a00 * y0 + a01 * y1 + a02 * y2
    u1 = a01 * y0 + a11 * y1 + a12 * y2
    u2 = a02 * y0 + a12 * y1 + a22 * y2
    yay = y0 * u0 + y1 * u1 + y2 * u2
    uu = u0 * u0 + u1 * u1 + u2 * u2
    m1 = wp.max(l1, one)
    m2 = wp.max(l2, one)
    m3 = wp.max(l3, one)
    f1 = one - one / m1
    f12 = clamp_dd1(l1, l2, m1, m2)
    f23 = clamp_dd1(l2, l3, m2, m3)
    f123 = -one / (m1 * m2 * m3)
    if not (l3 > one):
        f123 = (f12 - f23) / wp.max(l1 - l3, TINY)
    quad = f1 * yy + f12 * (yay - l1 * yy) + f123 * (uu - (l1 + l2) * yay + l1 * l2 * yy)
    return wp.max(yy - quad, wp.float64(0.0))


@wp.func
def matrix_at(rows: wp.array2d[wp.float64], i: int, c: int) -> wp.mat33d:
    """Return the 3x3 matrix stored row-major in columns ``c .. c + 8`` of row ``i``."""
    return wp.mat33d(
        rows[i, c], rows[i, c + 1], rows[i, c + 2],
        rows[i, c + 3], rows[i, c + 4], rows[i, c + 5],
        rows[i, c + 6], rows[i, c + 7], rows[i, c + 8],
    )  # fmt: skip


@wp.func
def vec_at(rows: wp.array2d[wp.float64], i: int, c: int) -> wp.vec3d:
    """Return columns ``c .. c + 2`` of row ``i``."""
    return wp.vec3d(rows[i, c], rows[i, c + 1], rows[i, c + 2])


@wp.func
def packed_distance_within(
    packed: wp.array2d[wp.float64], a: int, b: int, r: wp.vec3d, min_sat: wp.float64,
    threshold: wp.float64,
) -> wp.float64:
    """:func:`floored_distance_r` of packed rows ``a`` and ``b``, or INF if surely > threshold.

    In floor units the distance is at least ``|y|^2 / max(g, 1)`` with ``g`` Gershgorin's
    bound of ``A``'s eigenvalues (every floored one lies in ``[1, max(g, 1)]``, whatever
    the signs of the others); a pair whose bound exceeds the threshold
    by 1 % can be neither similar nor a row's nearest similar neighbour, so the merging
    decides the same without its exact distance (about half the ROI's pairs).
    """
    ma, ca = vec_at(packed, a, 0), matrix_at(packed, a, 3)
    mb, cb = vec_at(packed, b, 0), matrix_at(packed, b, 3)
    y = floor_units_difference(ma, mb, r, min_sat)
    diag = floor_units_diagonal(ca, cb, r)
    off = floor_units_off_diagonal(ca, cb, r)
    top = wp.max(largest_eigenvalue_bound(diag, off), wp.float64(1.0))
    if (y[0] * y[0] + y[1] * y[1] + y[2] * y[2]) / top > wp.float64(1.01) * threshold:
        return INF
    return floored_distance_units(y, diag, off)


@wp.kernel
def pairwise_distances(
    a: wp.array2d[wp.float64],
    b: wp.array2d[wp.float64],
    floor: wp.vec3d,
    min_sat: wp.float64,
    out: wp.array2d[wp.float64],
):
    """``out[i, j]``: :func:`floored_distance` of packed rows ``a[i]`` and ``b[j]``."""
    i, j = wp.tid()
    out[i, j] = floored_distance(vec_at(a, i, 0), matrix_at(a, i, 3), vec_at(b, j, 0),
                                 matrix_at(b, j, 3), floor, min_sat)  # fmt: skip


# -- ROI merging (4.6.2) -------------------------------------------------------------------
@wp.struct
class MergeParams:
    """The merging's parameters: ``n_in`` input models, the eq. 4.4 floor, eq. 4.3's test."""

    n_in: wp.int32
    floor: wp.vec3d
    min_sat: wp.float64
    threshold: wp.float64


@wp.func
def propose(
    n: int, order: wp.array[wp.int32], dist: wp.array2d[wp.float64], threshold: wp.float64,
    cand_best: wp.array[wp.float64], cand_lo: wp.array[wp.int32], cand_hi: wp.array[wp.int32],
) -> int:  # fmt: skip
    """Every model proposes its nearest neighbour (first minimum, as argmin) if similar.

    Returns the number of candidate pairs, sorted by (distance, lower index, higher
    index) as np.lexsort would.
    """
    ncand = int(0)  # noqa: UP018, RUF046 - Warp: a mutable loop variable
    for p in range(n):
        best = INF
        nearest = int(0)  # noqa: UP018, RUF046 - Warp: a mutable loop variable
        sp = int(order[p])
        for q in range(n):
            v = dist[sp, int(order[q])]
            if v < best:
                best = v
                nearest = q
        if best <= threshold:
            lo = wp.min(p, nearest)
            hi = wp.max(p, nearest)
            c = ncand
            while c > 0 and (
                cand_best[c - 1] > best
                or (cand_best[c - 1] == best and (
                    cand_lo[c - 1] > lo or (cand_lo[c - 1] == lo and cand_hi[c - 1] > hi)))
            ):  # fmt: skip
                cand_best[c] = cand_best[c - 1]
                cand_lo[c] = cand_lo[c - 1]
                cand_hi[c] = cand_hi[c - 1]
                c -= 1
            cand_best[c] = best
            cand_lo[c] = lo
            cand_hi[c] = hi
            ncand += 1
    return ncand


@wp.func
def take_pairs(
    n: int, ncand: int, cand_lo: wp.array[wp.int32], cand_hi: wp.array[wp.int32],
    used: wp.array[wp.int32],
) -> int:  # fmt: skip
    """Take the candidates in order, each model at most once ("by pairs", 4.6.2).

    The pairs are kept in the first entries of ``cand_lo``/``cand_hi``; returns their number.
    """
    for p in range(n):
        used[p] = 0
    npairs = int(0)  # noqa: UP018, RUF046 - Warp: a mutable loop variable
    for c in range(ncand):
        a = int(cand_lo[c])
        b = int(cand_hi[c])
        if used[a] == 0 and used[b] == 0:
            used[a] = 1
            used[b] = 1
            cand_lo[npairs] = a
            cand_hi[npairs] = b
            npairs += 1
    return npairs


@wp.func
def merge_slots(
    packed: wp.array2d[wp.float64], count: wp.array[wp.float64], roi: wp.array[wp.float64],
    si: int, sj: int, s: int,
):  # fmt: skip
    """Write into slot ``s`` the pixel-weighted merge of slots ``si`` and ``sj``.

    The hue mean is taken on the circle.
    """
    total = count[si] + count[sj]
    w2 = wp.float64(0.5)
    if total > wp.float64(0.0):
        w2 = count[sj] / total
    dh = packed[sj, 0] - packed[si, 0] + wp.float64(180.0)
    dh = dh - wp.float64(360.0) * wp.floor(dh / wp.float64(360.0)) - wp.float64(180.0)
    h = packed[si, 0] + w2 * dh
    packed[s, 0] = h - wp.float64(360.0) * wp.floor(h / wp.float64(360.0))
    packed[s, 1] = packed[si, 1] + w2 * (packed[sj, 1] - packed[si, 1])
    packed[s, 2] = packed[si, 2] + w2 * (packed[sj, 2] - packed[si, 2])
    for e in range(9):
        packed[s, 3 + e] = ((wp.float64(1.0) - w2) * packed[si, 3 + e]
                            + w2 * packed[sj, 3 + e])  # fmt: skip
    count[s] = total
    roi[s] = roi[si] + roi[sj]


@wp.func
def new_rows(
    packed: wp.array2d[wp.float64], order: wp.array[wp.int32], nk: int, n: int, r: wp.vec3d,
    min_sat: wp.float64, threshold: wp.float64, dist: wp.array2d[wp.float64],
):  # fmt: skip
    """Write the distances of the new models ``order[nk:n]``, one evaluation per pair.

    Distances among kept models are unchanged; a pair of new models is evaluated with
    the later one first. With ``nk`` = 0 it writes the whole matrix.
    """
    for i in range(nk, n):
        si = int(order[i])
        dist[si, si] = INF
        for j in range(i):
            sj = int(order[j])
            v = packed_distance_within(packed, si, sj, r, min_sat, threshold)
            dist[si, sj] = v
            dist[sj, si] = v


@wp.func
def list_groups(
    order: wp.array[wp.int32], n: int, left: wp.array[wp.int32], right: wp.array[wp.int32],
    stack: wp.array[wp.int32], leaves: wp.array[wp.int32], group_start: wp.array[wp.int32],
):  # fmt: skip
    """List each final model's input models, the left parent's first (a depth-first walk)."""
    nl = int(0)  # noqa: UP018, RUF046 - Warp: a mutable loop variable
    for g in range(n):
        group_start[g] = nl
        top = int(1)  # noqa: UP018, RUF046 - Warp: a mutable loop variable
        stack[0] = order[g]
        while top > 0:
            top -= 1
            x = int(stack[top])
            if left[x] < 0:
                leaves[nl] = x
                nl += 1
            else:
                stack[top] = right[x]
                stack[top + 1] = left[x]
                top += 2
    group_start[n] = nl


@wp.kernel
def merge_roi_models(
    packed: wp.array2d[wp.float64],
    count: wp.array[wp.float64],
    roi: wp.array[wp.float64],
    params: wp.array[MergeParams],
    dist: wp.array2d[wp.float64],
    order: wp.array[wp.int32],
    order_tmp: wp.array[wp.int32],
    cand_best: wp.array[wp.float64],
    cand_lo: wp.array[wp.int32],
    cand_hi: wp.array[wp.int32],
    used: wp.array[wp.int32],
    left: wp.array[wp.int32],
    right: wp.array[wp.int32],
    n_out: wp.array[wp.int32],
    leaves: wp.array[wp.int32],
    group_start: wp.array[wp.int32],
):
    """Merge similar models pairwise, each with its nearest neighbour, until none merge.

    One thread. ``params[0]`` holds the input count, the floor and the eq. 4.3 test (an
    array, so that one recorded launch serves every call). Slots ``0 .. n_in-1`` of
    ``packed`` (mean, then covariance row-major), ``count`` and ``roi`` hold the ROI
    segments; every merge writes a new slot (so up to ``2 n_in - 1`` are used) and
    records its two parents in ``left``/``right``. On return ``order[:n_out[0]]`` lists
    the final models' slots (those that did not merge in their order, then each round's
    new ones); ``n_out[1]`` is the number of slots used. The input models of final
    model ``g`` are ``leaves[group_start[g] : group_start[g + 1]]``. Every buffer has at
    least ``2 n_in`` entries per dimension.
    """
    n_in = int(params[0].n_in)
    floor = params[0].floor
    r = wp.vec3d(wp.sqrt(floor[0]), wp.sqrt(floor[1]), wp.sqrt(floor[2]))
    min_sat = params[0].min_sat
    threshold = params[0].threshold
    n = n_in
    nslots = n_in
    for p in range(n):  # the inputs are leaves, in order
        order[p] = p
        left[p] = -1
        right[p] = -1
    new_rows(packed, order, 0, n, r, min_sat, threshold, dist)  # every pair is new
    while n > 1:
        ncand = propose(n, order, dist, threshold, cand_best, cand_lo, cand_hi)
        if ncand == 0:
            break
        npairs = take_pairs(n, ncand, cand_lo, cand_hi, used)
        nk = int(0)  # noqa: UP018, RUF046 - Warp: a mutable loop variable
        for p in range(n):
            if used[p] == 0:
                order_tmp[nk] = order[p]
                nk += 1
        for c in range(npairs):
            si = int(order[int(cand_lo[c])])
            sj = int(order[int(cand_hi[c])])
            merge_slots(packed, count, roi, si, sj, nslots)
            left[nslots] = si
            right[nslots] = sj
            order_tmp[nk + c] = nslots
            nslots += 1
        n = nk + npairs
        for p in range(n):
            order[p] = order_tmp[p]
        new_rows(packed, order, nk, n, r, min_sat, threshold, dist)
    n_out[0] = n
    n_out[1] = nslots
    list_groups(order, n, left, right, used, leaves, group_start)  # ``used`` as the stack


# -- shadows by chromaticity ---------------------------------------------------------------
@wp.func
def chroma(rgb: wp.vec3d) -> wp.vec3d:
    """``rgb / (r + g + b)``; ``(1/3, 1/3, 1/3)`` for black."""
    total = rgb[0] + rgb[1] + rgb[2]
    if total > wp.float64(0.0):
        return wp.vec3d(rgb[0] / total, rgb[1] / total, rgb[2] / total)
    third = wp.float64(1.0) / wp.float64(3.0)
    return wp.vec3d(third, third, third)


@wp.func
def brightness_ratio(sum_a: wp.float64, sum_b: wp.float64) -> wp.float64:
    """``max(a / b, b / a)`` of the two sums, each floored at 1e-9."""
    lo = wp.max(sum_a, wp.float64(1e-9))
    hi = wp.max(sum_b, wp.float64(1e-9))
    return wp.max(lo / hi, hi / lo)


@wp.func
def darker_sign(sum_a: wp.float64, sum_b: wp.float64) -> wp.float64:
    """+1 when side ``a`` is the darker (sums floored as in :func:`brightness_ratio`), else -1."""
    lo = wp.max(sum_a, wp.float64(1e-9))
    hi = wp.max(sum_b, wp.float64(1e-9))
    if lo < hi:
        return wp.float64(1.0)
    return wp.float64(-1.0)


@wp.func
def chroma_distance(ca: wp.vec3d, cb: wp.vec3d) -> wp.float64:
    """Euclidean distance of two chromaticities."""
    dx = ca[0] - cb[0]
    dy = ca[1] - cb[1]
    dz = ca[2] - cb[2]
    return wp.sqrt(dx * dx + dy * dy + dz * dz)


@wp.func
def not_a_shadow(
    rgb_a: wp.vec3d,
    rgb_b: wp.vec3d,
    min_ratio: wp.float64,
    min_sum: wp.float64,
    min_red_shift: wp.float64,
) -> bool:
    """Whether ``a`` and ``b``, ``min_ratio`` or more apart in brightness, are two materials.

    A shadow is lit by the sky alone and turns bluer, so a darker side that is less blue
    by ``min_red_shift`` or more is another, darker surface.
    """
    sum_a = rgb_a[0] + rgb_a[1] + rgb_a[2]
    sum_b = rgb_b[0] + rgb_b[1] + rgb_b[2]
    if sum_a < min_sum or sum_b < min_sum:
        return False
    if brightness_ratio(sum_a, sum_b) < min_ratio:
        return False
    blue = chroma(rgb_a)[2] - chroma(rgb_b)[2]
    return darker_sign(sum_a, sum_b) * blue <= -min_red_shift


@wp.func
def shadow_match(rgb_a: wp.vec3d, rgb_b: wp.vec3d, p: ClassifyParams) -> bool:
    """Whether ``a`` is ``b`` at another brightness.

    Chromaticities within the tolerance, a brightness factor in ``[min_ratio, max_ratio]``,
    both bright enough to have a chromaticity, and (``blue_test``) the darker side bluer
    by ``min_blue_shift``.
    """
    sum_a = rgb_a[0] + rgb_a[1] + rgb_a[2]
    sum_b = rgb_b[0] + rgb_b[1] + rgb_b[2]
    ca = chroma(rgb_a)
    cb = chroma(rgb_b)
    ratio = brightness_ratio(sum_a, sum_b)
    ok = chroma_distance(ca, cb) <= p.tolerance and ratio <= p.max_ratio and ratio >= p.min_ratio
    ok = ok and sum_a >= p.min_sum and sum_b >= p.min_sum
    if ok and p.blue_test != 0:
        ok = darker_sign(sum_a, sum_b) * (ca[2] - cb[2]) >= p.min_blue_shift
    return ok


@wp.func
def same_surface(rgb_a: wp.vec3d, rgb_b: wp.vec3d, p: ClassifyParams) -> bool:
    """Whether ``a`` and ``b`` can be one surface, in one light or in sun and shade."""
    sum_a = rgb_a[0] + rgb_a[1] + rgb_a[2]
    sum_b = rgb_b[0] + rgb_b[1] + rgb_b[2]
    close = chroma_distance(chroma(rgb_a), chroma(rgb_b)) <= p.tolerance
    other = not_a_shadow(rgb_a, rgb_b, wp.float64(1.0), p.min_sum, p.veto_shift)
    return close and brightness_ratio(sum_a, sum_b) <= p.max_ratio and not other


# -- classification --------------------------------------------------------------------------
@wp.kernel
def pair_flags(
    table: wp.array2d[wp.float64],
    models: wp.array2d[wp.float64],
    models_rgb: wp.array2d[wp.float64],
    params: wp.array[ClassifyParams],
    n_labels: wp.array[wp.int32],
    n_models: wp.array[wp.int32],
    flags: wp.array2d[wp.uint8],
):
    """Write ``flags[k, m]``, the MATCH (eq. 4.3), VETO and SHADOW bits of each pair.

    Threads ``>= K`` do nothing.
    """
    k = wp.tid()
    if k >= n_labels[0]:
        return
    p = params[0]
    mean_a = vec_at(table, k, 4)
    cov_a = matrix_at(table, k, 7)
    rgb_a = vec_at(table, k, 1)
    for m in range(n_models[0]):
        bits = int(0)  # noqa: UP018, RUF046 - Warp: a mutable loop variable
        d2 = floored_distance(mean_a, cov_a, vec_at(models, m, 0), matrix_at(models, m, 3),
                              p.floor, p.min_sat)  # fmt: skip
        if d2 <= p.threshold:
            bits = bits | MATCH
        rgb_b = vec_at(models_rgb, m, 0)
        if p.veto != 0:
            if not_a_shadow(rgb_a, rgb_b, p.min_ratio, p.min_sum, p.veto_shift):
                bits = bits | VETO
        if p.shadow != 0:
            if shadow_match(rgb_a, rgb_b, p):
                bits = bits | SHADOW
        flags[k, m] = wp.uint8(bits)


@wp.kernel
def row_match_counts(
    labels: wp.array2d[wp.int32],
    flags: wp.array2d[wp.uint8],
    n_labels: wp.array[wp.int32],
    n_models: wp.array[wp.int32],
    params: wp.array[ClassifyParams],
    lanes: int,
    counts: wp.array2d[wp.int32],
):
    """``counts[m, i]`` += the pixels of crop row ``i`` whose segment matches model ``m``.

    Thread ``(m, i, c)`` of ``lanes`` per row reads columns ``c, c + lanes, ...`` (the lanes
    of a warp read neighbouring pixels) and adds its count with an integer atomic, so
    the count is the same in every order. ``counts`` is zeroed before the launch.
    """
    m, i, c = wp.tid()
    if m >= n_models[0] or params[0].blanket == 0:
        return
    k = n_labels[0]
    n = int(0)  # noqa: UP018, RUF046 - Warp: a mutable loop variable
    for j in range(c, labels.shape[1], lanes):
        lab = labels[i, j]
        if lab >= 0 and lab < k:
            if (int(flags[lab, m]) & MATCH) != 0:
                n += 1
    if n > 0:
        wp.atomic_add(counts, m, i, n)


@wp.kernel
def full_row_counts(
    counts: wp.array2d[wp.int32],
    width: int,
    n_models: wp.array[wp.int32],
    params: wp.array[ClassifyParams],
    full: wp.array[wp.int32],
):
    """``full[m]`` += 1 for each crop row whose matches of model ``m`` cover the blanket width.

    ``counts`` from :func:`row_match_counts`; ``full`` is zeroed before the launch.
    """
    m, i = wp.tid()
    if m >= n_models[0] or params[0].blanket == 0:
        return
    if wp.float64(counts[m, i]) >= params[0].width_frac * wp.float64(width):
        wp.atomic_add(full, m, 1)


@wp.kernel
def drop_blankets(
    full: wp.array[wp.int32],
    crop_rows: int,
    models_rgb: wp.array2d[wp.float64],
    params: wp.array[ClassifyParams],
    n_models: wp.array[wp.int32],
    blanket: wp.array[wp.uint8],
    drop: wp.array[wp.uint8],
):
    """``drop[m]`` = 1 for a blanket model to drop (one thread; ``blanket`` is scratch).

    A model is a blanket when its matches cover the blanket width on more than
    ``blanket_rows`` of the ``crop_rows`` rows (``full``, from :func:`full_row_counts`): a
    path seen from on it narrows towards the horizon, a verge model that also matches the
    trees does not. Nothing drops unless some model is no blanket; with ``same_surface``
    a blanket that can be one surface with a model that is no blanket stays.
    """
    n = n_models[0]
    p = params[0]
    for m in range(n):
        drop[m] = wp.uint8(0)
        blanket[m] = wp.uint8(0)
    if p.blanket == 0 or n < 2 or crop_rows == 0:
        return
    n_blanket = int(0)  # noqa: UP018, RUF046 - Warp: a mutable loop variable
    for m in range(n):
        if wp.float64(full[m]) / wp.float64(crop_rows) > p.blanket_rows:
            blanket[m] = wp.uint8(1)
            n_blanket += 1
    if n_blanket == 0 or n_blanket == n:
        return
    for b in range(n):
        if blanket[b] != wp.uint8(0):
            keep = int(0)  # noqa: UP018, RUF046 - Warp: a mutable loop variable
            if p.same_surface != 0:
                for o in range(n):
                    if blanket[o] == wp.uint8(0) and keep == 0:
                        if same_surface(vec_at(models_rgb, b, 0), vec_at(models_rgb, o, 0), p):
                            keep = 1
            if keep == 0:
                drop[b] = wp.uint8(1)


@wp.kernel
def decide(
    flags: wp.array2d[wp.uint8],
    drop: wp.array[wp.uint8],
    n_labels: wp.array[wp.int32],
    n_models: wp.array[wp.int32],
    out: wp.array[wp.uint8],
):
    """Write ``out[k]`` = 1 for a path segment.

    A segment is path when a model that was not dropped matches it without a veto, or
    shadow-matches it.
    """
    k = wp.tid()
    if k >= n_labels[0]:
        return
    hit = int(0)  # noqa: UP018, RUF046 - Warp: a mutable loop variable
    for m in range(n_models[0]):
        if drop[m] == wp.uint8(0):
            bits = int(flags[k, m])
            if (bits & MATCH) != 0 and (bits & VETO) == 0:
                hit = 1
            if (bits & SHADOW) != 0:
                hit = 1
    out[k] = wp.uint8(hit)
