"""Warp kernels of the horizon detector; wrapped by :mod:`exanav.kernels.horizon`.

Per frame: grey + Sobel + |.| + histogram fused, Otsu's threshold
(:func:`exanav.kernels.filters.otsu_from_histogram_launch`), erosion + per-row foreground
counts fused.
"""

import warp as wp

from exanav.kernels._color_kernels import grey_milli_at
from exanav.kernels._filters_kernels import reflect101_index

wp.set_module_options({"enable_backward": False})



@wp.kernel
def abs_sobel_y_histogram(
    image: wp.array3d[wp.uint8],
    chunk: int,
    absdy: wp.array2d[wp.uint8],
    hist: wp.array[wp.int32],
):
    """|Sobel dy| of the BT.601 grey image, rounded and saturated to uint8, plus its histogram.

    The grey levels are kept in exact integer thousandths (``299 R + 587 G + 114 B``), so
    ``|dy|`` is the exactly rounded (halves up) value of the real BT.601 derivative and
    every device gives the same bits. OpenCV's float32 ``convertScaleAbs(Sobel(grey))``
    differs only where its rounding error crosses a half (a few pixels in 10^5 on
    photographs; the stripe counts agree in the tests). Reflect-101 border. Thread (i, k)
    walks columns ``k * chunk`` to ``(k + 1) * chunk - 1`` of row i and keeps the grey
    levels of the last three columns, so each costs two conversions.
    """
    i, k = wp.tid()
    h = image.shape[0]
    w = image.shape[1]
    up = reflect101_index(i - 1, h)
    down = reflect101_index(i + 1, h)
    start = k * chunk
    stop = wp.min(start + chunk, w)
    left = reflect101_index(start - 1, w)
    up_l = grey_milli_at(image, up, left)
    down_l = grey_milli_at(image, down, left)
    up_c = grey_milli_at(image, up, start)
    down_c = grey_milli_at(image, down, start)
    # Neighbouring pixels mostly share a value: one atomic add per run of equal values
    # (most pixels fall in a few bins, whose atomics would otherwise queue).
    run_v = int(-1)  # noqa: UP018, RUF046 - Warp: a mutable loop variable
    run_n = int(0)  # noqa: UP018, RUF046 - Warp: a mutable loop variable
    for j in range(start, stop):
        right = reflect101_index(j + 1, w)
        up_r = grey_milli_at(image, up, right)
        down_r = grey_milli_at(image, down, right)
        dy = down_l + 2 * down_c + down_r - up_l - 2 * up_c - up_r
        v = wp.min((wp.abs(dy) + 500) // 1000, 255)
        absdy[i, j] = wp.uint8(v)
        if v == run_v:
            run_n += 1
        else:
            if run_n > 0:
                wp.atomic_add(hist, run_v, run_n)
            run_v = v
            run_n = 1
        up_l = up_c
        up_c = up_r
        down_l = down_c
        down_c = down_r
    if run_n > 0:
        wp.atomic_add(hist, run_v, run_n)


@wp.func
def column_above(
    absdy: wp.array2d[wp.uint8], r0: int, r1: int, c: int, w: int, t: int
) -> wp.int32:
    """1 if column ``c`` is outside the image or all its rows r0..r1 are ``> t``, else 0."""
    ok = wp.int32(1)
    if c >= 0 and c < w:
        for r in range(r0, r1 + 1):
            if int(absdy[r, c]) <= t:
                ok = 0
    return ok


@wp.kernel
def count_eroded_rows(
    absdy: wp.array2d[wp.uint8],
    threshold: wp.array[wp.int32],
    chunk: int,
    row_counts: wp.array[wp.int32],
):
    """Add to ``row_counts[i]`` the foreground pixels of row ``i`` after a 3x3 erosion.

    A pixel is foreground when it and its in-image 3x3 neighbours are all ``> threshold``
    (erosion of the Otsu mask with OpenCV's default border, which ignores pixels outside
    the image). Thread (i, k) walks columns ``k * chunk`` to ``(k + 1) * chunk - 1`` of
    row i, testing each column of three rows once, and adds its count once.
    """
    i, k = wp.tid()
    h = absdy.shape[0]
    w = absdy.shape[1]
    t = int(threshold[0])
    r0 = wp.max(i - 1, 0)
    r1 = wp.min(i + 1, h - 1)
    count = wp.int32(0)
    start = k * chunk
    stop = wp.min(start + chunk, w)
    prev = column_above(absdy, r0, r1, start - 1, w, t)
    cur = column_above(absdy, r0, r1, start, w, t)
    for j in range(start, stop):
        nxt = column_above(absdy, r0, r1, j + 1, w, t)
        count += prev * cur * nxt
        prev = cur
        cur = nxt
    if count > 0:
        wp.atomic_add(row_counts, i, count)
