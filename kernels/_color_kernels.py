"""Warp kernels for colour conversion; wrapped by :mod:`exanav.kernels.color`.

The helpers are shared with the horizon and segment-statistics kernels so that every
stage converts colour with exactly the same arithmetic.
"""

from typing import Any

import warp as wp

wp.set_module_options({"enable_backward": False})

# ITU-R BT.601 luma weights, as OpenCV's RGB2GRAY
GREY_R = wp.constant(0.299)
GREY_G = wp.constant(0.587)
GREY_B = wp.constant(0.114)


@wp.func
def hsv_from_rgb(r: float, g: float, b: float) -> wp.vec3:
    """HSV of one RGB colour with channels in [0, 1]: H in degrees [0, 360), S, V in [0, 1].

    The same formula as OpenCV's floating-point ``RGB2HSV`` (without its FLT_EPSILON
    guards): grey colours (max == min) have H = 0 and S = 0, black has S = 0.
    """
    v = wp.max(r, wp.max(g, b))
    diff = v - wp.min(r, wp.min(g, b))
    s = wp.float32(0.0)
    h = wp.float32(0.0)
    if v > 0.0:
        s = diff / v
    if diff > 0.0:
        if v == r:
            h = 60.0 * (g - b) / diff
        elif v == g:
            h = 120.0 + 60.0 * (b - r) / diff
        else:
            h = 240.0 + 60.0 * (r - g) / diff
        if h < 0.0:
            h += 360.0
        if h >= 360.0:
            h -= 360.0
    return wp.vec3(h, s, v)


@wp.func
def hsv_from_rgb64(r: wp.float64, g: wp.float64, b: wp.float64) -> wp.vec3d:
    """Float64 twin of :func:`hsv_from_rgb` (used for segment means and covariances)."""
    zero = wp.float64(0.0)
    v = wp.max(r, wp.max(g, b))
    diff = v - wp.min(r, wp.min(g, b))
    s = zero
    h = zero
    if v > zero:
        s = diff / v
    if diff > zero:
        if v == r:
            h = wp.float64(60.0) * (g - b) / diff
        elif v == g:
            h = wp.float64(120.0) + wp.float64(60.0) * (b - r) / diff
        else:
            h = wp.float64(240.0) + wp.float64(60.0) * (r - g) / diff
        if h < zero:
            h += wp.float64(360.0)
        if h >= wp.float64(360.0):
            h -= wp.float64(360.0)
    return wp.vec3d(h, s, v)


@wp.func
def grey_at(image: wp.array3d[wp.uint8], i: int, j: int) -> float:
    """BT.601 grey level in [0, 255] of pixel (row ``i``, col ``j``) of an RGB uint8 image."""
    return (
        GREY_R * float(image[i, j, 0])
        + GREY_G * float(image[i, j, 1])
        + GREY_B * float(image[i, j, 2])
    )


@wp.func
def grey_milli_at(image: wp.array3d[wp.uint8], i: int, j: int) -> int:
    """1000 x the BT.601 grey level of pixel (i, j), exactly, as an int in [0, 255000]."""
    return 299 * int(image[i, j, 0]) + 587 * int(image[i, j, 1]) + 114 * int(image[i, j, 2])


@wp.kernel
def rgb_to_hsv(
    image: wp.array3d(dtype=Any), scale: float, chunk: int, out: wp.array3d[float]
):
    """Per pixel HSV of an RGB image whose channels times ``scale`` lie in [0, 1].

    Thread (i, k) converts columns ``k * chunk`` to ``(k + 1) * chunk - 1`` of row i.
    """
    i, k = wp.tid()
    start = k * chunk
    stop = wp.min(start + chunk, image.shape[1])
    for j in range(start, stop):
        hsv = hsv_from_rgb(
            float(image[i, j, 0]) * scale,
            float(image[i, j, 1]) * scale,
            float(image[i, j, 2]) * scale,
        )
        out[i, j, 0] = hsv[0]
        out[i, j, 1] = hsv[1]
        out[i, j, 2] = hsv[2]


@wp.kernel
def rgb_to_grey(image: wp.array3d(dtype=Any), scale: float, chunk: int, out: wp.array2d[float]):
    """Per pixel BT.601 grey level of an RGB image, times ``scale`` (chunked as rgb_to_hsv)."""
    i, k = wp.tid()
    start = k * chunk
    stop = wp.min(start + chunk, image.shape[1])
    for j in range(start, stop):
        out[i, j] = scale * (
            GREY_R * float(image[i, j, 0])
            + GREY_G * float(image[i, j, 1])
            + GREY_B * float(image[i, j, 2])
        )


for _dtype in (wp.uint8, wp.float32):
    wp.overload(rgb_to_hsv, {"image": wp.array3d(dtype=_dtype)})
    wp.overload(rgb_to_grey, {"image": wp.array3d(dtype=_dtype)})
