"""Warp kernels: the ROI model merging of section 4.6.2 as one native launch on the host.

Only Warp functions and kernels live here; the validated wrapper is
:func:`pipeline.path_following.merging.merge_roi_segments_native`. The distance is the
closed form of :func:`pipeline.path_following.distance.pairwise_closed_form` in float64
scalar code; the merging rounds follow :func:`pipeline.path_following.model.merge_roi_segments`
step for step (same candidate order, same ties, same order of the models after a round).
"""

import warp as wp

from pipeline.path_following._mahalanobis_kernels import unpack

wp.set_module_options({"enable_backward": False})

TINY = wp.constant(wp.float64(1e-300))
INF = wp.constant(wp.float64(1e300))


@wp.func
def clamp_dd1(a: wp.float64, b: wp.float64, a1: wp.float64, b1: wp.float64) -> wp.float64:
    """``f[a, b]`` of ``f(x) = 1 - 1/max(x, 1)`` for ``a >= b``; ``a1, b1`` clamped."""
    ratio = wp.float64(1.0)
    if not (b > wp.float64(1.0)):
        ratio = (a1 - b1) / wp.max(a - b, TINY)
    return ratio / (a1 * b1)


@wp.func
def closed_form_distance(
    ma: wp.vec3d, ca: wp.mat33d, mb: wp.vec3d, cb: wp.mat33d, floor: wp.vec3d, min_sat: wp.float64
) -> wp.float64:
    """Floored squared Mahalanobis distance of one pair (closed form, no eigenvectors)."""
    one = wp.float64(1.0)
    r0 = wp.sqrt(floor[0])
    r1 = wp.sqrt(floor[1])
    r2 = wp.sqrt(floor[2])
    dh = ma[0] - mb[0] + wp.float64(180.0)
    dh = dh - wp.float64(360.0) * wp.floor(dh / wp.float64(360.0)) - wp.float64(180.0)
    if min_sat > wp.float64(0.0):
        dh = dh * wp.clamp(wp.min(ma[1], mb[1]) / min_sat, wp.float64(0.0), one)
    y0 = dh / r0
    y1 = (ma[1] - mb[1]) / r1
    y2 = (ma[2] - mb[2]) / r2
    half = wp.float64(0.5)
    a00 = (ca[0, 0] + cb[0, 0]) / (r0 * r0)
    a11 = (ca[1, 1] + cb[1, 1]) / (r1 * r1)
    a22 = (ca[2, 2] + cb[2, 2]) / (r2 * r2)
    a01 = half * (ca[0, 1] + ca[1, 0] + cb[0, 1] + cb[1, 0]) / (r0 * r1)
    a02 = half * (ca[0, 2] + ca[2, 0] + cb[0, 2] + cb[2, 0]) / (r0 * r2)
    a12 = half * (ca[1, 2] + ca[2, 1] + cb[1, 2] + cb[2, 1]) / (r1 * r2)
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
    l2 = wp.clamp(wp.float64(3.0) * q - l1 - l3, l3, l1)
    u0 = a00 * y0 + a01 * y1 + a02 * y2
    u1 = a01 * y0 + a11 * y1 + a12 * y2
    u2 = a02 * y0 + a12 * y1 + a22 * y2
    yy = y0 * y0 + y1 * y1 + y2 * y2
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
def slot_mean(packed: wp.array2d[wp.float64], s: int) -> wp.vec3d:
    return wp.vec3d(packed[s, 0], packed[s, 1], packed[s, 2])


@wp.func
def slot_distance(
    packed: wp.array2d[wp.float64], a: int, b: int, floor: wp.vec3d, min_sat: wp.float64
) -> wp.float64:
    return closed_form_distance(
        slot_mean(packed, a), unpack(packed, a), slot_mean(packed, b), unpack(packed, b),
        floor, min_sat,
    )


@wp.kernel
def merge_roi_models(
    packed: wp.array2d[wp.float64],
    count: wp.array[wp.float64],
    roi: wp.array[wp.float64],
    params: wp.array[wp.float64],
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
):
    """Merge similar models pairwise, each with its nearest neighbour, until none merge.

    One thread. ``params`` holds ``n_in``, the floor's three entries, the hue's
    saturation limit and the threshold (an array, so that one recorded launch serves
    every call). Slots ``0 .. n_in-1`` of ``packed`` (mean, then covariance row-major),
    ``count`` and ``roi`` hold the ROI segments; every merge writes a new slot (so up to
    ``2 n_in - 1`` are used) and records its two parents in ``left``/``right``. On
    return ``order[:n_out[0]]`` lists the final models' slots in the order of
    :func:`~pipeline.path_following.model.merge_roi_segments`; ``n_out[1]`` is the
    number of slots used. Every buffer has at least ``2 n_in`` entries per dimension.
    """
    n_in = int(params[0])
    floor = wp.vec3d(params[1], params[2], params[3])
    min_sat = params[4]
    threshold = params[5]
    n = n_in
    nslots = n_in
    for p in range(n):
        order[p] = p
        left[p] = -1
        right[p] = -1
        for q in range(n):
            v = INF
            if p != q:
                v = slot_distance(packed, p, q, floor, min_sat)
            dist[p, q] = v
    while n > 1:
        # Every model proposes its nearest neighbour (first minimum, as argmin).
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
                # Insertion by (distance, lower index, higher index), as np.lexsort.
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
        if ncand == 0:
            break
        for p in range(n):
            used[p] = 0
        npairs = int(0)  # noqa: UP018, RUF046 - Warp: a mutable loop variable
        for c in range(ncand):
            a = int(cand_lo[c])
            b = int(cand_hi[c])
            if used[a] == 0 and used[b] == 0:
                used[a] = 1
                used[b] = 1
                # Pairs are kept in cand_lo/cand_hi's first entries (npairs <= c).
                cand_lo[npairs] = a
                cand_hi[npairs] = b
                npairs += 1
        nk = int(0)  # noqa: UP018, RUF046 - Warp: a mutable loop variable
        for p in range(n):
            if used[p] == 0:
                order_tmp[nk] = order[p]
                nk += 1
        for c in range(npairs):
            si = int(order[int(cand_lo[c])])
            sj = int(order[int(cand_hi[c])])
            s = nslots
            nslots += 1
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
            left[s] = si
            right[s] = sj
            order_tmp[nk + c] = s
        n = nk + npairs
        for p in range(n):
            order[p] = order_tmp[p]
        # Distances among kept models are unchanged; only the new models' rows are new.
        for i in range(nk, n):
            si = int(order[i])
            for j in range(n):
                sj = int(order[j])
                v = INF
                if i != j:
                    v = slot_distance(packed, si, sj, floor, min_sat)
                dist[si, sj] = v
                dist[sj, si] = v
    n_out[0] = n
    n_out[1] = nslots
