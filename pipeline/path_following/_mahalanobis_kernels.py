"""Warp kernel: floored pairwise Mahalanobis distances between HSV Gaussians (eq. 4.3, 4.4).

Only Warp functions and kernels live here; the validated wrapper is
:class:`pipeline.path_following.distance.WarpPairwise`. The arithmetic mirrors
:func:`pipeline.path_following.model.mahalanobis_sq` in float64.
"""

import warp as wp

wp.set_module_options({"enable_backward": False})


@wp.func
def hue_scaled_difference(a: wp.vec3d, b: wp.vec3d, min_sat: wp.float64) -> wp.vec3d:
    """Return ``a - b``, the hue difference wrapped to [-180, 180) and scaled for grey."""
    dh = a[0] - b[0] + wp.float64(180.0)
    dh = dh - wp.float64(360.0) * wp.floor(dh / wp.float64(360.0)) - wp.float64(180.0)
    if min_sat > wp.float64(0.0):
        s = wp.min(a[1], b[1]) / min_sat
        dh = dh * wp.clamp(s, wp.float64(0.0), wp.float64(1.0))
    return wp.vec3d(dh, a[1] - b[1], a[2] - b[2])


@wp.func
def matrix_at(rows: wp.array2d[wp.float64], i: int, c: int) -> wp.mat33d:
    """Return the 3x3 matrix stored row-major in columns ``c .. c + 8`` of row ``i``."""
    return wp.mat33d(
        rows[i, c], rows[i, c + 1], rows[i, c + 2],
        rows[i, c + 3], rows[i, c + 4], rows[i, c + 5],
        rows[i, c + 6], rows[i, c + 7], rows[i, c + 8],
    )  # fmt: skip


@wp.func
def unpack(rows: wp.array2d[wp.float64], i: int) -> wp.mat33d:
    """Return the covariance stored in columns 3..11 of packed row ``i``."""
    return matrix_at(rows, i, 3)


@wp.func
def floored_distance(
    mean_a: wp.vec3d, cov_a: wp.mat33d, mean_b: wp.vec3d, cov_b: wp.mat33d, floor: wp.vec3d,
    min_sat: wp.float64,
) -> wp.float64:
    """``d^T floor(cov_a + cov_b)^-1 d`` of one pair (see :func:`pairwise_mahalanobis`)."""
    r = wp.vec3d(wp.sqrt(floor[0]), wp.sqrt(floor[1]), wp.sqrt(floor[2]))
    d = wp.cw_div(hue_scaled_difference(mean_a, mean_b, min_sat), r)
    s = cov_a + cov_b
    s = wp.float64(0.5) * (s + wp.transpose(s))
    for p in range(3):
        for q in range(3):
            s[p, q] = s[p, q] / (r[p] * r[q])
    vecs, ev = wp.eig3(s)
    acc = wp.float64(0.0)
    for c in range(3):
        v = wp.vec3d(vecs[0, c], vecs[1, c], vecs[2, c])
        x = wp.dot(v, d)
        acc = acc + x * x / wp.max(ev[c], wp.float64(1.0))
    return acc


@wp.kernel
def pairwise_mahalanobis(
    a: wp.array2d[wp.float64],
    b: wp.array2d[wp.float64],
    floor: wp.vec3d,
    min_sat: wp.float64,
    out: wp.array2d[wp.float64],
):
    """Compute ``d^T floor(cov_a[i] + cov_b[j])^-1 d``, ``d = mean_a[i] - mean_b[j]``.

    ``a`` and ``b`` are packed (N, 12) rows: the HSV mean (3) then the covariance,
    row-major (9). The floor is applied in floor units (``floor`` > 0; model notes).
    """
    i, j = wp.tid()
    mean_a = wp.vec3d(a[i, 0], a[i, 1], a[i, 2])
    mean_b = wp.vec3d(b[j, 0], b[j, 1], b[j, 2])
    out[i, j] = floored_distance(mean_a, unpack(a, i), mean_b, unpack(b, j), floor, min_sat)


@wp.func
def table_mean(table: wp.array2d[wp.float64], k: int) -> wp.vec3d:
    """HSV mean of row ``k`` of the (C, 18) statistics table of :mod:`kernels.stats`."""
    return wp.vec3d(table[k, 4], table[k, 5], table[k, 6])


@wp.func
def table_cov(table: wp.array2d[wp.float64], k: int) -> wp.mat33d:
    """HSV covariance of row ``k`` of the statistics table (columns 7-15, row-major)."""
    return matrix_at(table, k, 7)


@wp.func
def matches_a_model(
    table: wp.array2d[wp.float64],
    k: int,
    models: wp.array2d[wp.float64],
    n_models: int,
    floor: wp.vec3d,
    min_sat: wp.float64,
    threshold: wp.float64,
    extra: wp.array2d[wp.float64],
) -> bool:
    """Whether segment ``k`` of a statistics table satisfies eq. 4.3 for one of the models.

    ``table`` is the (C, 18) table of :mod:`kernels.stats` (HSV mean in columns 4-6, the
    covariance in 7-15); ``extra[k, m]`` is added to each distance when it has rows.
    """
    mean_a = table_mean(table, k)
    cov_a = table_cov(table, k)
    use_extra = extra.shape[0] > 0
    for m in range(n_models):
        mean_b = wp.vec3d(models[m, 0], models[m, 1], models[m, 2])
        d2 = floored_distance(mean_a, cov_a, mean_b, unpack(models, m), floor, min_sat)
        if use_extra:
            d2 = d2 + extra[k, m]
        if d2 <= threshold:
            return True
    return False


@wp.kernel
def classify_table(
    table: wp.array2d[wp.float64],
    models: wp.array2d[wp.float64],
    floor: wp.vec3d,
    min_sat: wp.float64,
    threshold: wp.float64,
    extra: wp.array2d[wp.float64],
    forced: wp.array[wp.uint8],
    out: wp.array[wp.uint8],
):
    """Equation 4.3 for every segment of a statistics table against the kept models.

    ``table`` is the (C, 18) table of :mod:`kernels.stats` (HSV mean in columns 4-6, the
    covariance in 7-15); ``models`` packed (M, 12) rows as in :func:`pairwise_mahalanobis`.
    ``extra`` (K, M) is added to each distance when it has rows (texture), ``forced``
    marks segments that are path whatever their distance (shadow matches). Writes 1 for
    path, 0 otherwise, for the ``out.shape[0]`` segments launched.
    """
    k = wp.tid()
    hit = forced[k] != wp.uint8(0)
    if not hit:
        hit = matches_a_model(table, k, models, models.shape[0], floor, min_sat, threshold, extra)
    out[k] = wp.uint8(1) if hit else wp.uint8(0)


@wp.kernel
def classify_counted(
    table: wp.array2d[wp.float64],
    models: wp.array2d[wp.float64],
    params: wp.array[wp.float64],
    n_labels: wp.array[wp.int32],
    n_models: wp.array[wp.int32],
    forced: wp.array[wp.uint8],
    no_extra: wp.array2d[wp.float64],
    out: wp.array[wp.uint8],
):
    """:func:`classify_table` with every per-frame value read from device memory.

    For a recorded CUDA graph: ``params`` = (floor H, S, V, min_sat, threshold),
    ``n_labels[0]`` = K (threads ``>= K`` do nothing), ``n_models[0]`` = M; no texture
    (``no_extra`` has no rows).
    """
    k = wp.tid()
    if k >= n_labels[0]:
        return
    floor = wp.vec3d(params[0], params[1], params[2])
    hit = forced[k] != wp.uint8(0)
    if not hit:
        hit = matches_a_model(table, k, models, n_models[0], floor, params[3], params[4], no_extra)
    out[k] = wp.uint8(1) if hit else wp.uint8(0)
