"""Warp kernels of the segment statistics; wrapped by :mod:`exanav.kernels.stats`.

Pass 1 sums integer counts and RGB values per label (exact, so identical on every device);
pass 2 sums the HSV deviations from each label's mean in float64 (order-dependent only in
the last bits); pass 3 turns the sums into means, covariances and ROI fractions. Each
thread of passes 1 and 2 walks ``chunk`` columns of one row and adds to global memory
only when the label changes, so segments (runs of equal labels) cost few atomics. The
wrapper picks the chunk: long on the CPU (fewer flushes), short on CUDA (more threads,
closer loads).
"""

import warp as wp

from exanav.kernels._color_kernels import hsv_from_rgb64

wp.set_module_options({"enable_backward": False})

# columns of the int32 sums table
SUM_COUNT = wp.constant(0)
SUM_R = wp.constant(1)
SUM_ROI = wp.constant(4)
N_SUMS = 5
# columns of the float64 table written by finalize
N_OUT = 18


@wp.func
def wrap_hue(d: wp.float64) -> wp.float64:
    """Wrap a hue difference in degrees to (-180, 180]."""
    r = d
    if r > wp.float64(180.0):
        r -= wp.float64(360.0)
    elif r <= wp.float64(-180.0):
        r += wp.float64(360.0)
    return r


@wp.func
def mean_hsv(sums: wp.array2d[wp.int32], k: int) -> wp.vec3d:
    """HSV of label ``k``'s mean RGB colour (H in degrees, S and V in [0, 1])."""
    n = wp.float64(sums[k, SUM_COUNT]) * wp.float64(255.0)
    return hsv_from_rgb64(
        wp.float64(sums[k, SUM_R]) / n,
        wp.float64(sums[k, SUM_R + 1]) / n,
        wp.float64(sums[k, SUM_R + 2]) / n,
    )


@wp.kernel
def segment_sums(
    rgb: wp.array3d[wp.uint8],
    labels: wp.array2d[wp.int32],
    roi: wp.vec4i,
    chunk: int,
    sums: wp.array2d[wp.int32],
):
    """Pass 1: per label pixel count, R, G, B sums and pixels inside the ROI.

    ``roi`` is (r0, c0, r1, c1), half-open. Labels outside ``[0, sums.shape[0])`` are
    skipped. ``sums`` must be zeroed.
    """
    i, k = wp.tid()
    w = labels.shape[1]
    n_labels = sums.shape[0]
    start = k * chunk
    stop = wp.min(start + chunk, w)
    in_rows = i >= roi[0] and i < roi[2]
    current = labels[i, start]
    n = wp.int32(0)
    r = wp.int32(0)
    g = wp.int32(0)
    b = wp.int32(0)
    inside = wp.int32(0)
    for j in range(start, stop + 1):
        lab = wp.int32(-1)
        if j < stop:
            lab = labels[i, j]
        if lab != current:
            if current >= 0 and current < n_labels:
                wp.atomic_add(sums, current, SUM_COUNT, n)
                wp.atomic_add(sums, current, SUM_R, r)
                wp.atomic_add(sums, current, SUM_R + 1, g)
                wp.atomic_add(sums, current, SUM_R + 2, b)
                if inside > 0:
                    wp.atomic_add(sums, current, SUM_ROI, inside)
            current = lab
            n = 0
            r = 0
            g = 0
            b = 0
            inside = 0
        if j < stop:
            n += 1
            r += int(rgb[i, j, 0])
            g += int(rgb[i, j, 1])
            b += int(rgb[i, j, 2])
            if in_rows and j >= roi[1] and j < roi[3]:
                inside += 1


@wp.kernel
def segment_hsv_moments(
    rgb: wp.array3d[wp.uint8],
    labels: wp.array2d[wp.int32],
    sums: wp.array2d[wp.int32],
    chunk: int,
    moments: wp.array2d[wp.float64],
):
    """Pass 2: per label sums of products of HSV deviations from the label's mean HSV.

    Columns of ``moments`` (zeroed): hh, hs, hv, ss, sv, vv, with the hue deviation
    wrapped to (-180, 180] degrees.
    """
    i, k = wp.tid()
    w = labels.shape[1]
    n_labels = sums.shape[0]
    start = k * chunk
    stop = wp.min(start + chunk, w)
    current = labels[i, start]
    mean = wp.vec3d()
    if current >= 0 and current < n_labels:
        mean = mean_hsv(sums, current)
    zero = wp.float64(0.0)
    hh = zero
    hs = zero
    hv = zero
    ss = zero
    sv = zero
    vv = zero
    scale = wp.float64(1.0 / 255.0)
    for j in range(start, stop + 1):
        lab = wp.int32(-1)
        if j < stop:
            lab = labels[i, j]
        if lab != current:
            if current >= 0 and current < n_labels:
                wp.atomic_add(moments, current, 0, hh)
                wp.atomic_add(moments, current, 1, hs)
                wp.atomic_add(moments, current, 2, hv)
                wp.atomic_add(moments, current, 3, ss)
                wp.atomic_add(moments, current, 4, sv)
                wp.atomic_add(moments, current, 5, vv)
            current = lab
            if current >= 0 and current < n_labels:
                mean = mean_hsv(sums, current)
            hh = zero
            hs = zero
            hv = zero
            ss = zero
            sv = zero
            vv = zero
        if j < stop:
            p = hsv_from_rgb64(
                wp.float64(rgb[i, j, 0]) * scale,
                wp.float64(rgb[i, j, 1]) * scale,
                wp.float64(rgb[i, j, 2]) * scale,
            )
            dh = wrap_hue(p[0] - mean[0])
            ds = p[1] - mean[1]
            dv = p[2] - mean[2]
            hh += dh * dh
            hs += dh * ds
            hv += dh * dv
            ss += ds * ds
            sv += ds * dv
            vv += dv * dv


@wp.func
def finalize_row(
    sums: wp.array2d[wp.int32], moments: wp.array2d[wp.float64], k: int,
    out: wp.array2d[wp.float64],
):
    """Write row ``k`` of the table of :func:`segment_finalize` from the sums."""
    for c in range(N_OUT):
        out[k, c] = wp.float64(0.0)
    count = sums[k, SUM_COUNT]
    if count > 0:
        n = wp.float64(count)
        out[k, 0] = n
        for c in range(3):
            out[k, 1 + c] = wp.float64(sums[k, SUM_R + c]) / n
        mean = mean_hsv(sums, k)
        for c in range(3):
            out[k, 4 + c] = mean[c]
        if count > 1:
            d = n - wp.float64(1.0)
            out[k, 7] = moments[k, 0] / d
            out[k, 8] = moments[k, 1] / d
            out[k, 9] = moments[k, 2] / d
            out[k, 10] = moments[k, 1] / d
            out[k, 11] = moments[k, 3] / d
            out[k, 12] = moments[k, 4] / d
            out[k, 13] = moments[k, 2] / d
            out[k, 14] = moments[k, 4] / d
            out[k, 15] = moments[k, 5] / d
        out[k, 16] = wp.float64(sums[k, SUM_ROI])
        out[k, 17] = wp.float64(sums[k, SUM_ROI]) / n


@wp.kernel
def segment_finalize(
    sums: wp.array2d[wp.int32], moments: wp.array2d[wp.float64], out: wp.array2d[wp.float64]
):
    """Pass 3, one thread per label: the table of :func:`exanav.kernels.stats.segment_stats`.

    Columns: count, R, G, B means, H, S, V of the mean colour, the 3x3 HSV covariance
    (row major, denominator count - 1; 0 when count < 2), roi_count, roi_fraction. Empty
    labels get a row of zeros.
    """
    finalize_row(sums, moments, wp.tid(), out)


@wp.kernel
def segment_finalize_counted(
    sums: wp.array2d[wp.int32],
    moments: wp.array2d[wp.float64],
    n_labels: wp.array[wp.int32],
    out: wp.array2d[wp.float64],
):
    """Pass 3 for a label count held on the device: rows ``k >= n_labels[0]`` are skipped.

    Rows below the count get the table of :func:`segment_finalize`; their ``sums`` and
    ``moments`` are then cleared, so the buffers are zero again for the next frame without
    a memset over their whole capacity.
    """
    k = wp.tid()
    if k >= n_labels[0]:
        return
    finalize_row(sums, moments, k, out)
    for c in range(N_SUMS):
        sums[k, c] = 0
    for c in range(6):
        moments[k, c] = wp.float64(0.0)


@wp.kernel
def lookup_labels(
    labels: wp.array2d[wp.int32],
    values: wp.array[wp.uint8],
    out: wp.array2d[wp.uint8],
):
    """``out[i, j] = values[labels[i, j]]`` (0 for a label outside ``values``)."""
    i, j = wp.tid()
    lab = labels[i, j]
    v = wp.uint8(0)
    if lab >= 0 and lab < values.shape[0]:
        v = values[lab]
    out[i, j] = v


@wp.kernel
def row_flag_counts(
    labels: wp.array2d[wp.int32],
    flags: wp.array2d[wp.uint8],
    out: wp.array2d[wp.int32],
):
    """``out[i, m]``: pixels of row ``i`` whose label ``l`` has ``flags[l, m]`` set."""
    i, m = wp.tid()
    n = int(0)  # noqa: UP018, RUF046 - Warp: a mutable loop variable
    for j in range(labels.shape[1]):
        lab = labels[i, j]
        if lab >= 0 and lab < flags.shape[0]:
            if flags[lab, m] != wp.uint8(0):
                n += 1
    out[i, m] = n
