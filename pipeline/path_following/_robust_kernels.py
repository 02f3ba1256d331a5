"""Warp kernels: the robust method's classification of every segment, on the device (issue 6).

Only Warp functions and kernels live here; :meth:`.fused.FusedFrames.classify_robust`
stages their inputs and launches them. Each kernel mirrors a NumPy function on the host,
which the tests hold it to, in float64 and in the same order of operations:

- :func:`pair_flags`: per segment and kept model, equation 4.3
  (:func:`.model.match_segments`), the shadow veto (:func:`.shadow.not_a_shadow`) and the
  shadow match (:func:`.shadow.shadow_match` before its ``any``);
- :func:`full_row_counts`: per model, the crop rows its matches cover to the blanket width
  (:func:`kernels.stats.row_flag_counts_launch` on the match bit, then the row test of
  :func:`.model.blankets_from_coverage`), one thread per row and model;
- :func:`drop_blankets`: the rest of :func:`.model.blankets_from_coverage` and the same-surface
  exception of :meth:`.follower.PathFollower._blankets` (:func:`.shadow.same_surface`);
- :func:`decide`: a segment is path when an undropped model matches it and does not veto
  it, or shadow-matches it.

Every per-frame value (K, M, the parameters) is read from device memory, so the four
launches and the paint record into one CUDA graph per crop.
"""

import warp as wp

from pipeline.path_following._mahalanobis_kernels import (
    floored_distance,
    table_cov,
    table_mean,
    unpack,
)

wp.set_module_options({"enable_backward": False})

#: Bits of the per-pair flags written by :func:`pair_flags`.
MATCH = 1
VETO = 2
SHADOW = 4

# Slots of the float64 parameter array.
P_FLOOR = 0  # 0..2: classification floor (H, S, V)
P_MIN_SAT = 3
P_THRESHOLD = 4
P_TOLERANCE = 5  # shadow chromaticity tolerance; <= 0: no shadow match
P_MAX_RATIO = 6
P_MIN_RATIO = 7
P_MIN_SUM = 8
P_BLUE_SHIFT = 9
P_VETO_SHIFT = 10  # < 0: no veto
P_BLANKET_ROWS = 11  # < 0: no blanket test
P_WIDTH_FRAC = 12
P_SAME_SURFACE = 13  # > 0: a blanket of the same surface as a non-blanket model is kept
P_WIDTH = 14  # crop width W [px]
P_USE_BLUE = 15  # > 0: the shadow match's direction test (P_BLUE_SHIFT) is on
N_PARAMS = 16


@wp.func
def chroma(rgb: wp.vec3d) -> wp.vec3d:
    """``rgb / (r + g + b)``, ``(1/3, 1/3, 1/3)`` for black (:func:`.shadow.chromaticity`)."""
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
    """+1 when side ``a`` is the darker (floored sums as :func:`brightness_ratio`), else -1."""
    lo = wp.max(sum_a, wp.float64(1e-9))
    hi = wp.max(sum_b, wp.float64(1e-9))
    if lo < hi:
        return wp.float64(1.0)
    return wp.float64(-1.0)


@wp.func
def chroma_distance(ca: wp.vec3d, cb: wp.vec3d) -> wp.float64:
    """Euclidean distance of two chromaticities, summed in NumPy's order."""
    dx = ca[0] - cb[0]
    dy = ca[1] - cb[1]
    dz = ca[2] - cb[2]
    return wp.sqrt(dx * dx + dy * dy + dz * dz)


@wp.func
def contradicts_shadow(
    rgb_a: wp.vec3d, rgb_b: wp.vec3d, min_ratio: wp.float64, min_sum: wp.float64,
    min_red_shift: wp.float64,
) -> bool:
    """:func:`.shadow.not_a_shadow` of one pair (``a`` the segment, ``b`` the model)."""
    sum_a = rgb_a[0] + rgb_a[1] + rgb_a[2]
    sum_b = rgb_b[0] + rgb_b[1] + rgb_b[2]
    if sum_a < min_sum or sum_b < min_sum:
        return False
    if brightness_ratio(sum_a, sum_b) < min_ratio:
        return False
    blue = chroma(rgb_a)[2] - chroma(rgb_b)[2]
    return darker_sign(sum_a, sum_b) * blue <= -min_red_shift


@wp.func
def shadow_pair(
    rgb_a: wp.vec3d, rgb_b: wp.vec3d, tolerance: wp.float64, max_ratio: wp.float64,
    min_ratio: wp.float64, min_sum: wp.float64, use_blue: bool, min_blue_shift: wp.float64,
) -> bool:
    """:func:`.shadow.shadow_match` of one pair (``use_blue``: with the direction test)."""
    sum_a = rgb_a[0] + rgb_a[1] + rgb_a[2]
    sum_b = rgb_b[0] + rgb_b[1] + rgb_b[2]
    ca = chroma(rgb_a)
    cb = chroma(rgb_b)
    ratio = brightness_ratio(sum_a, sum_b)
    ok = chroma_distance(ca, cb) <= tolerance and ratio <= max_ratio and ratio >= min_ratio
    ok = ok and sum_a >= min_sum and sum_b >= min_sum
    if ok and use_blue:
        ok = darker_sign(sum_a, sum_b) * (ca[2] - cb[2]) >= min_blue_shift
    return ok


@wp.func
def same_surface_pair(rgb_a: wp.vec3d, rgb_b: wp.vec3d, params: wp.array[wp.float64]) -> bool:
    """:func:`.shadow.same_surface` of one pair, with its options from ``params``."""
    sum_a = rgb_a[0] + rgb_a[1] + rgb_a[2]
    sum_b = rgb_b[0] + rgb_b[1] + rgb_b[2]
    close = chroma_distance(chroma(rgb_a), chroma(rgb_b)) <= params[P_TOLERANCE]
    ratio = brightness_ratio(sum_a, sum_b)
    other = contradicts_shadow(rgb_a, rgb_b, wp.float64(1.0), params[P_MIN_SUM],
                               params[P_VETO_SHIFT])  # fmt: skip
    return close and ratio <= params[P_MAX_RATIO] and not other


@wp.func
def rgb_row(rows: wp.array2d[wp.float64], i: int, c: int) -> wp.vec3d:
    """Return columns ``c .. c + 2`` of row ``i`` (a mean colour)."""
    return wp.vec3d(rows[i, c], rows[i, c + 1], rows[i, c + 2])


@wp.kernel
def pair_flags(
    table: wp.array2d[wp.float64],
    models: wp.array2d[wp.float64],
    models_rgb: wp.array2d[wp.float64],
    params: wp.array[wp.float64],
    n_labels: wp.array[wp.int32],
    n_models: wp.array[wp.int32],
    flags: wp.array2d[wp.uint8],
):
    """``flags[k, m]``: :data:`MATCH`, :data:`VETO` and :data:`SHADOW` bits of each pair.

    ``table`` is the (C, 18) statistics table (RGB means in columns 1-3, HSV in 4-6, the
    covariance in 7-15), ``models`` the packed (M, 12) kept models, ``models_rgb`` their
    (M, 3) mean RGB. Threads ``>= K`` do nothing.
    """
    k = wp.tid()
    if k >= n_labels[0]:
        return
    floor = wp.vec3d(params[P_FLOOR], params[P_FLOOR + 1], params[P_FLOOR + 2])
    min_sat = params[P_MIN_SAT]
    threshold = params[P_THRESHOLD]
    tolerance = params[P_TOLERANCE]
    veto_shift = params[P_VETO_SHIFT]
    mean_a = table_mean(table, k)
    cov_a = table_cov(table, k)
    rgb_a = rgb_row(table, k, 1)
    for m in range(n_models[0]):
        bits = int(0)  # noqa: UP018, RUF046 - Warp: a mutable loop variable
        mean_b = wp.vec3d(models[m, 0], models[m, 1], models[m, 2])
        d2 = floored_distance(mean_a, cov_a, mean_b, unpack(models, m), floor, min_sat)
        if d2 <= threshold:
            bits = bits | MATCH
        rgb_b = rgb_row(models_rgb, m, 0)
        if veto_shift >= wp.float64(0.0):
            if contradicts_shadow(rgb_a, rgb_b, params[P_MIN_RATIO], params[P_MIN_SUM],
                                  veto_shift):  # fmt: skip
                bits = bits | VETO
        if tolerance > wp.float64(0.0):
            if shadow_pair(rgb_a, rgb_b, tolerance, params[P_MAX_RATIO], params[P_MIN_RATIO],
                           params[P_MIN_SUM], params[P_USE_BLUE] > wp.float64(0.0),
                           params[P_BLUE_SHIFT]):  # fmt: skip
                bits = bits | SHADOW
        flags[k, m] = wp.uint8(bits)


@wp.kernel
def full_row_counts(
    labels: wp.array2d[wp.int32],
    flags: wp.array2d[wp.uint8],
    n_labels: wp.array[wp.int32],
    n_models: wp.array[wp.int32],
    params: wp.array[wp.float64],
    full: wp.array[wp.int32],
):
    """``full[m]`` += 1 for each crop row whose matches of model ``m`` cover the blanket width.

    Thread ``(i, m)`` counts the pixels of crop row ``i`` whose segment matches model ``m``
    (eq. 4.3; :func:`kernels.stats.row_flag_counts_launch` on the match bit) and adds the row
    to ``full[m]`` (zeroed before the launch) when they reach ``width_frac * W``: an integer
    atomic, so the count is the same in every order.
    """
    i, m = wp.tid()
    if m >= n_models[0]:
        return
    k = n_labels[0]
    n = int(0)  # noqa: UP018, RUF046 - Warp: a mutable loop variable
    for j in range(labels.shape[1]):
        lab = labels[i, j]
        if lab >= 0 and lab < k:
            if (int(flags[lab, m]) & MATCH) != 0:
                n += 1
    if wp.float64(n) >= params[P_WIDTH_FRAC] * params[P_WIDTH]:
        wp.atomic_add(full, m, 1)


@wp.kernel
def drop_blankets(
    full: wp.array[wp.int32],
    crop_rows: int,
    models_rgb: wp.array2d[wp.float64],
    params: wp.array[wp.float64],
    n_models: wp.array[wp.int32],
    blanket: wp.array[wp.uint8],
    drop: wp.array[wp.uint8],
):
    """``drop[m]`` = 1 for a blanket model to drop (one thread; ``blanket`` is scratch).

    A model is a blanket when its matches cover ``>= width_frac * W`` of more than
    ``blanket_rows`` of the ``crop_rows`` rows (``full`` from :func:`full_row_counts`);
    nothing drops unless some model is not a blanket, and with the same-surface test on, a
    blanket that can be one surface with a non-blanket model stays.
    """
    n = n_models[0]
    for m in range(n):
        drop[m] = wp.uint8(0)
        blanket[m] = wp.uint8(0)
    max_rows = params[P_BLANKET_ROWS]
    if max_rows < wp.float64(0.0) or n < 2 or crop_rows == 0:
        return
    n_blanket = int(0)  # noqa: UP018, RUF046 - Warp: a mutable loop variable
    for m in range(n):
        if wp.float64(full[m]) / wp.float64(crop_rows) > max_rows:
            blanket[m] = wp.uint8(1)
            n_blanket += 1
    if n_blanket == 0 or n_blanket == n:
        return
    same_on = params[P_SAME_SURFACE] > wp.float64(0.0)
    for b in range(n):
        if blanket[b] != wp.uint8(0):
            keep = int(0)  # noqa: UP018, RUF046 - Warp: a mutable loop variable
            if same_on:
                for o in range(n):
                    if blanket[o] == wp.uint8(0) and keep == 0:
                        if same_surface_pair(rgb_row(models_rgb, b, 0), rgb_row(models_rgb, o, 0),
                                             params):  # fmt: skip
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
    """``out[k]`` = 1 when an undropped model matches segment ``k`` unvetoed or shadow-matches."""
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
