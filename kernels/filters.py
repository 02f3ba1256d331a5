"""Image filters on the device: median blur, vertical Sobel, Otsu threshold, 3x3 erosion.

These are the thesis's 'blur' step (section 4.3) and the building blocks of the horizon
detector (section 4.4). Each has a numpy-in/numpy-out wrapper and a ``*_device`` variant
that reads Warp arrays on their device and leaves its result there.

Border semantics, chosen to equal OpenCV's defaults for the same call:

- ``median_blur``: replicate (``aaa|abcd|ddd``), as ``cv2.medianBlur`` always does.
- ``sobel_y``: reflect-101 (``cba|abcd|cba`` without repeating the edge), as
  ``cv2.Sobel(..., borderType=cv2.BORDER_DEFAULT)``; the first and last rows are 0.
- ``erode3x3``: pixels outside the image are ignored (OpenCV's default constant border
  of +inf for erosion), so borders never erode.
"""

from __future__ import annotations

import numpy as np
import warp as wp

from exanav.kernels import _filters_kernels as _k
from exanav.kernels._image_checks import (
    check_device_array,
    check_grey_u8,
    check_u8_image,
    output_array,
)
from exanav.kernels.device import init, resolve_device

__all__ = [
    "erode3x3",
    "erode3x3_device",
    "median_blur",
    "median_blur_device",
    "otsu_from_histogram_launch",
    "otsu_threshold",
    "otsu_threshold_device",
    "sobel_y",
    "sobel_y_device",
]

_KSIZES = (3, 5)
# columns per thread of Sobel, histogram and erosion: CPU launches cost ~2 ns per thread
CHUNK_CPU = 64
CHUNK_CUDA = 1


def _launch_rows(kernel, arr: wp.array, inputs: list, outputs: list) -> None:
    """Launch ``kernel`` over (rows, column chunks) of 2-D ``arr`` with the device's chunk."""
    dev = arr.device
    chunk = CHUNK_CUDA if dev.is_cuda else CHUNK_CPU
    wp.launch(kernel, dim=(arr.shape[0], -(-arr.shape[1] // chunk)), inputs=[*inputs, chunk],
              outputs=outputs, device=dev)  # fmt: skip

MEDIAN_METHODS = ("auto", "network", "histogram")


def _check_ksize(ksize: int) -> int:
    if isinstance(ksize, bool) or not isinstance(ksize, int | np.integer) or ksize not in _KSIZES:
        raise ValueError(f"ksize={ksize!r} is not supported; use 3 or 5")
    return int(ksize)


def _check_method(method: str) -> str:
    if method not in MEDIAN_METHODS:
        raise ValueError(f"method={method!r} is not one of {', '.join(MEDIAN_METHODS)}")
    return method


def median_blur_device(
    image_dev: wp.array,
    ksize: int = 5,
    *,
    method: str = "auto",
    out: wp.array | None = None,
) -> wp.array:
    """Median-blur a uint8 device image on its device.

    Parameters
    ----------
    image_dev : wp.array2d of shape (H, W) or wp.array3d of shape (H, W, C), uint8
        Image on any Warp device; each channel is filtered on its own.
    ksize : {3, 5}
        Side of the square window.
    method : {"auto", "network", "histogram"}
        ``"network"``: selection without a histogram, in registers (fastest on CUDA): for
        ksize 5 one thread per pixel and channel runs a comparator network; for ksize 3
        each thread slides along a chunk of a row with sorted columns. ``"histogram"``: one
        thread per row and channel slides a 256-bin histogram along the row (fastest on
        the CPU for ksize 5). ``"auto"`` picks the histogram for ksize 5 on the CPU and
        the network otherwise. Both give identical results.
    out : wp.array of the same shape and dtype, optional
        Where to write the result; allocated when None. Must not alias ``image_dev``.

    Returns
    -------
    wp.array of the same shape, uint8
        The filtered image, on ``image_dev.device``.

    Raises
    ------
    ValueError
        On a bad ``ksize``, array type, dtype or shape.
    """
    init()
    k = _check_ksize(ksize)
    method = _check_method(method)
    if not isinstance(image_dev, wp.array) or image_dev.ndim not in (2, 3):
        raise ValueError(
            f"image_dev must be a 2-D or 3-D uint8 warp array; got "
            f"{type(image_dev).__name__} with ndim {getattr(image_dev, 'ndim', None)}"
        )
    check_device_array(image_dev, "image_dev", image_dev.ndim, (wp.uint8,))
    shape = tuple(image_dev.shape)
    out = output_array(out, shape, wp.uint8, image_dev.device)
    if out.ptr == image_dev.ptr:
        raise ValueError("out aliases image_dev; the median filter cannot run in place")
    src, dst = image_dev, out
    if image_dev.ndim == 2:
        src = _as_3d(image_dev)
        dst = _as_3d(out)
    dev = image_dev.device
    if method == "auto":
        # measured on one CPU core at 320x240 RGB: ksize 5 histogram 7.7 ms vs network
        # 15 ms; for ksize 3 the sorted-column method beats the histogram
        method = "histogram" if (k == 5 and dev.is_cpu) else "network"
    if method == "network" and k == 3:
        chunk = CHUNK_CUDA if dev.is_cuda else CHUNK_CPU
        wp.launch(_k.median3, dim=(src.shape[0], -(-src.shape[1] // chunk), src.shape[2]),
                  inputs=[src, chunk], outputs=[dst], device=dev)  # fmt: skip
    elif method == "network":
        wp.launch(_k.median5, dim=src.shape, inputs=[src], outputs=[dst], device=dev)
    else:
        rows, channels = src.shape[0], src.shape[2]
        hist = wp.empty((rows * channels, 256), dtype=wp.int32, device=dev)
        wp.launch(_k.median_histogram, dim=(rows, channels), inputs=[src, k // 2, hist],
                  outputs=[dst], device=dev)  # fmt: skip
    return out


def _as_3d(arr: wp.array) -> wp.array:
    """View an (H, W) array as (H, W, 1) with the same strides."""
    return wp.array(
        ptr=arr.ptr,
        dtype=arr.dtype,
        shape=(arr.shape[0], arr.shape[1], 1),
        strides=(arr.strides[0], arr.strides[1], arr.strides[1]),
        device=arr.device,
    )


def median_blur(
    image: np.ndarray, ksize: int = 5, *, method: str = "auto", device: str | None = None
) -> np.ndarray:
    """Median-blur an image, each channel on its own (thesis section 4.3, 'blur').

    Parameters
    ----------
    image : ndarray of shape (H, W) or (H, W, C), uint8
        Image to filter (usually RGB, C = 3).
    ksize : {3, 5}
        Side of the square window; the thesis uses 5.
    method : {"auto", "network", "histogram"}
        Algorithm (see :func:`median_blur_device`); all give the same result.
    device : str, optional
        Warp device; None resolves as in :func:`exanav.kernels.device.resolve_device`.

    Returns
    -------
    ndarray of the same shape, uint8
        Equal to ``cv2.medianBlur(image, ksize)``.

    Raises
    ------
    ValueError
        If ``ksize`` is not 3 or 5, ``method`` is unknown, or ``image`` is empty, not
        uint8 or not 2-D/3-D.

    Notes
    -----
    Borders replicate the edge pixels, as OpenCV. The network method selects the median
    of 25 values with a comparator network (see :mod:`exanav.kernels._median_network`) and of 9
    values from sorted columns, without data-dependent branches; the histogram method is
    Huang's sliding histogram.
    """
    _check_ksize(ksize)
    _check_method(method)
    arr = check_u8_image(image, "image")
    dev = resolve_device(device)
    with wp.ScopedDevice(dev):
        return median_blur_device(wp.array(arr, device=dev), ksize, method=method).numpy()


def sobel_y_device(grey_dev: wp.array, *, out: wp.array | None = None) -> wp.array:
    """Vertical derivative of a float32 grey device image (see :func:`sobel_y`).

    Parameters
    ----------
    grey_dev : wp.array2d of shape (H, W), float32
        Grey image on any Warp device.
    out : wp.array2d of shape (H, W), float32, optional
        Where to write the result; allocated when None. Must not alias ``grey_dev``.

    Returns
    -------
    wp.array2d of shape (H, W), float32
        The derivative along rows (positive where the image gets brighter downwards).
    """
    init()
    check_device_array(grey_dev, "grey_dev", 2, (wp.float32,))
    out = output_array(out, tuple(grey_dev.shape), wp.float32, grey_dev.device)
    if out.ptr == grey_dev.ptr:
        raise ValueError("out aliases grey_dev; the Sobel filter cannot run in place")
    _launch_rows(_k.sobel_y, grey_dev, [grey_dev], [out])
    return out


def sobel_y(grey: np.ndarray, *, device: str | None = None) -> np.ndarray:
    """Vertical Sobel derivative, as ``cv2.Sobel(grey, cv2.CV_32F, dx=0, dy=1, ksize=3)``.

    Parameters
    ----------
    grey : ndarray of shape (H, W), uint8 or float32/float64
        Grey image (any finite values; floats are converted to float32).
    device : str, optional
        Warp device; None resolves as in :func:`exanav.kernels.device.resolve_device`.

    Returns
    -------
    ndarray of shape (H, W), float32
        ``[1 2 1]`` smoothing across columns times ``[-1 0 1]`` down the rows.

    Raises
    ------
    ValueError
        If ``grey`` is not 2-D, is empty, has another dtype or non-finite values.

    Notes
    -----
    Border: reflect-101, OpenCV's default, so rows 0 and H - 1 are 0.
    """
    arr = np.asarray(grey)
    if arr.ndim != 2:
        raise ValueError(f"grey must be a 2-D (H, W) image; got shape {arr.shape}")
    if arr.shape[0] == 0 or arr.shape[1] == 0:
        raise ValueError(f"grey is empty (shape {arr.shape}); pass a non-empty image")
    if arr.dtype not in (np.uint8, np.float32, np.float64):
        raise ValueError(f"grey has dtype {arr.dtype}; pass uint8, float32 or float64")
    arr = np.ascontiguousarray(arr, dtype=np.float32)
    if not np.all(np.isfinite(arr)):
        raise ValueError("grey has NaN or infinite values; pass finite values")
    dev = resolve_device(device)
    with wp.ScopedDevice(dev):
        return sobel_y_device(wp.array(arr, device=dev)).numpy()


def otsu_threshold_device(
    values_dev: wp.array, *, hist: wp.array | None = None, out: wp.array | None = None
) -> wp.array:
    """Otsu's threshold of a 2-D uint8 device array, computed on its device.

    Parameters
    ----------
    values_dev : wp.array2d of shape (H, W), uint8
        Values to threshold (a 1-D array of N values can be passed as ``(1, N)``).
    hist : wp.array of shape (256,), int32, optional
        Scratch histogram (zeroed here); allocated when None.
    out : wp.array of shape (1,), int32, optional
        Where to write the threshold; allocated when None.

    Returns
    -------
    wp.array of shape (1,), int32
        The threshold t (foreground is ``value > t``), left on the device.
    """
    init()
    check_device_array(values_dev, "values_dev", 2, (wp.uint8,))
    dev = values_dev.device
    hist = output_array(hist, (256,), wp.int32, dev)
    out = output_array(out, (1,), wp.int32, dev)
    hist.zero_()
    _launch_rows(_k.histogram_u8, values_dev, [values_dev], [hist])
    otsu_from_histogram_launch(hist, out)
    return out


def otsu_from_histogram_launch(hist: wp.array, out: wp.array) -> None:
    """Launch Otsu's threshold of a 256-bin int32 device histogram into ``out[0]``.

    Three launches of at most 32 threads and no waits (a CUDA graph can capture them):
    the sums of each group of eight bins, each group's first threshold of largest
    variance, the first of the groups' maxima. The first threshold of largest variance
    wins; thresholds that leave a class empty are skipped, as in OpenCV; one occupied
    bin gives 0.
    """
    dev = hist.device
    count = wp.empty(32, dtype=wp.float64, device=dev)
    value = wp.empty(32, dtype=wp.float64, device=dev)
    best = wp.empty(32, dtype=wp.float64, device=dev)
    at = wp.empty(32, dtype=wp.int32, device=dev)
    wp.launch(_k.otsu_group_sums, dim=32, inputs=[hist], outputs=[count, value], device=dev)
    wp.launch(_k.otsu_group_best, dim=32, inputs=[hist, count, value], outputs=[best, at],
              device=dev)  # fmt: skip
    wp.launch(_k.otsu_pick, dim=1, inputs=[best, at], outputs=[out], device=dev)


def otsu_threshold(values_uint8: np.ndarray, *, device: str | None = None) -> int:
    """Otsu's threshold of uint8 values (histogram and search on the device).

    Parameters
    ----------
    values_uint8 : ndarray of any shape, uint8
        The values (an image, or a flat sample).
    device : str, optional
        Warp device; None resolves as in :func:`exanav.kernels.device.resolve_device`.

    Returns
    -------
    int
        The threshold t in [0, 254] maximising the between-class variance of
        ``values <= t`` and ``values > t``; that of ``cv2.threshold(values, 0, 255,
        cv2.THRESH_BINARY + cv2.THRESH_OTSU)``. 0 when all values are equal.

    Raises
    ------
    ValueError
        If ``values_uint8`` is empty, not uint8, or has more than 2**31 - 1 values.

    Notes
    -----
    Ties between thresholds with exactly the same variance go to the lowest; the
    variance is compared in a form whose numerator is exact, so CPU and CUDA agree.
    """
    arr = np.asarray(values_uint8)
    if arr.dtype != np.uint8:
        raise ValueError(
            f"values_uint8 has dtype {arr.dtype}; pass uint8 (e.g. cv2.convertScaleAbs(x))"
        )
    if arr.size == 0:
        raise ValueError(f"values_uint8 is empty (shape {arr.shape}); pass at least one value")
    if arr.size >= 2**31:
        raise ValueError(f"values_uint8 has {arr.size} values; at most 2**31 - 1 are supported")
    flat = np.ascontiguousarray(arr.reshape(1, -1))
    dev = resolve_device(device)
    with wp.ScopedDevice(dev):
        return int(otsu_threshold_device(wp.array(flat, device=dev)).numpy()[0])


def erode3x3_device(mask_dev: wp.array, *, out: wp.array | None = None) -> wp.array:
    """3x3 erosion (minimum filter) of a uint8 device image (see :func:`erode3x3`).

    Parameters
    ----------
    mask_dev : wp.array2d of shape (H, W), uint8
        Mask or grey image on any Warp device.
    out : wp.array2d of shape (H, W), uint8, optional
        Where to write the result; allocated when None. Must not alias ``mask_dev``.

    Returns
    -------
    wp.array2d of shape (H, W), uint8
    """
    init()
    check_device_array(mask_dev, "mask_dev", 2, (wp.uint8,))
    out = output_array(out, tuple(mask_dev.shape), wp.uint8, mask_dev.device)
    if out.ptr == mask_dev.ptr:
        raise ValueError("out aliases mask_dev; erosion cannot run in place")
    _launch_rows(_k.erode3x3, mask_dev, [mask_dev], [out])
    return out


def erode3x3(mask: np.ndarray, *, device: str | None = None) -> np.ndarray:
    """Erode with a 3x3 square, as ``cv2.erode(mask, np.ones((3, 3), np.uint8))``.

    Parameters
    ----------
    mask : ndarray of shape (H, W), uint8
        Binary mask (any two levels, e.g. 0/255) or grey image.
    device : str, optional
        Warp device; None resolves as in :func:`exanav.kernels.device.resolve_device`.

    Returns
    -------
    ndarray of shape (H, W), uint8
        Each pixel is the minimum of its 3x3 neighbourhood.

    Raises
    ------
    ValueError
        If ``mask`` is not a non-empty 2-D uint8 array.

    Notes
    -----
    Pixels outside the image are ignored (OpenCV's default border for erosion), so a
    foreground region touching the border keeps its border pixels.
    """
    arr = check_grey_u8(mask, "mask")
    dev = resolve_device(device)
    with wp.ScopedDevice(dev):
        return erode3x3_device(wp.array(arr, device=dev)).numpy()
