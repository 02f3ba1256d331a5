"""Colour conversion on the device: RGB to HSV (thesis section 4.3) and to grey.

HSV follows OpenCV's floating-point convention: H in degrees [0, 360), S and V in [0, 1].
Grey levels use the ITU-R BT.601 weights (0.299, 0.587, 0.114) as OpenCV's ``RGB2GRAY``,
kept as float32 in [0, 255] (OpenCV rounds uint8 input to integers; we do not).

Each conversion has a numpy-in/numpy-out wrapper and a ``*_device`` variant that reads a
Warp array already on the device and returns a new Warp array there.
"""

from __future__ import annotations

import numpy as np
import warp as wp

from exanav.kernels import _color_kernels as _k
from exanav.kernels._image_checks import check_device_array, check_rgb, output_array
from exanav.kernels.device import init, resolve_device

__all__ = ["rgb_to_grey", "rgb_to_grey_device", "rgb_to_hsv", "rgb_to_hsv_device"]

# columns per thread: CPU launches cost ~2 ns per thread, CUDA wants one pixel per thread
CHUNK_CPU = 64
CHUNK_CUDA = 1


def _chunk(device: wp.Device) -> int:
    return CHUNK_CUDA if device.is_cuda else CHUNK_CPU


def _scale(dtype: type, hsv: bool) -> float:
    # uint8 -> [0, 1] for HSV, [0, 255] already for grey; float [0, 1] -> [0, 255] for grey
    if dtype == wp.uint8:
        return 1.0 / 255.0 if hsv else 1.0
    return 1.0 if hsv else 255.0


def rgb_to_hsv_device(image_dev: wp.array, *, out: wp.array | None = None) -> wp.array:
    """Convert an RGB device image to HSV on its device.

    Parameters
    ----------
    image_dev : wp.array3d of shape (H, W, 3), uint8 in [0, 255] or float32 in [0, 1]
        RGB image on any Warp device. Float values are not range-checked here (a kernel
        cannot raise); the numpy wrapper :func:`rgb_to_hsv` checks them.
    out : wp.array3d of shape (H, W, 3), float32, optional
        Where to write the result (same device); allocated when None.

    Returns
    -------
    wp.array3d of shape (H, W, 3), float32
        H in degrees [0, 360), S and V in [0, 1], on ``image_dev.device``.

    Raises
    ------
    ValueError
        If ``image_dev`` or ``out`` has the wrong type, shape or dtype.
    """
    init()
    check_device_array(image_dev, "image_dev", 3, (wp.uint8, wp.float32), channels=3)
    h, w = image_dev.shape[0], image_dev.shape[1]
    out = output_array(out, (h, w, 3), wp.float32, image_dev.device)
    chunk = _chunk(image_dev.device)
    wp.launch(
        _k.rgb_to_hsv,
        dim=(h, -(-w // chunk)),
        inputs=[image_dev, _scale(image_dev.dtype, True), chunk],
        outputs=[out],
        device=image_dev.device,
    )
    return out


def rgb_to_grey_device(image_dev: wp.array, *, out: wp.array | None = None) -> wp.array:
    """Convert an RGB device image to BT.601 grey levels in [0, 255] on its device.

    Parameters
    ----------
    image_dev : wp.array3d of shape (H, W, 3), uint8 in [0, 255] or float32 in [0, 1]
        RGB image on any Warp device.
    out : wp.array2d of shape (H, W), float32, optional
        Where to write the result (same device); allocated when None.

    Returns
    -------
    wp.array2d of shape (H, W), float32
        ``0.299 R + 0.587 G + 0.114 B`` in [0, 255], on ``image_dev.device``.
    """
    init()
    check_device_array(image_dev, "image_dev", 3, (wp.uint8, wp.float32), channels=3)
    h, w = image_dev.shape[0], image_dev.shape[1]
    out = output_array(out, (h, w), wp.float32, image_dev.device)
    chunk = _chunk(image_dev.device)
    wp.launch(
        _k.rgb_to_grey,
        dim=(h, -(-w // chunk)),
        inputs=[image_dev, _scale(image_dev.dtype, False), chunk],
        outputs=[out],
        device=image_dev.device,
    )
    return out


def rgb_to_hsv(image: np.ndarray, *, device: str | None = None) -> np.ndarray:
    """Convert an RGB image to HSV.

    Parameters
    ----------
    image : ndarray of shape (H, W, 3), uint8 in [0, 255] or float32/float64 in [0, 1]
        RGB image (not BGR: OpenCV's ``imread`` returns BGR; flip it with ``[..., ::-1]``).
    device : str, optional
        Warp device (``"cpu"``, ``"cuda:0"``); None resolves as in
        :func:`exanav.kernels.device.resolve_device`.

    Returns
    -------
    ndarray of shape (H, W, 3), float32
        H in degrees [0, 360), S and V in [0, 1].

    Raises
    ------
    ValueError
        If ``image`` is not (H, W, 3), is empty, has another dtype, or is a float image
        outside [0, 1].

    Notes
    -----
    Matches ``cv2.cvtColor(image_float01, cv2.COLOR_RGB2HSV)``: pixels with max == min
    (greys) get H = 0 and S = 0; black gets S = 0.

    References
    ----------
    De Cristoforis (2013), section 4.3 (colour space conversion) and 4.6.1.
    """
    arr = check_rgb(image, "image")
    dev = resolve_device(device)
    with wp.ScopedDevice(dev):
        out = rgb_to_hsv_device(wp.array(arr, device=dev))
        return out.numpy()


def rgb_to_grey(image: np.ndarray, *, device: str | None = None) -> np.ndarray:
    """Convert an RGB image to BT.601 grey levels.

    Parameters
    ----------
    image : ndarray of shape (H, W, 3), uint8 in [0, 255] or float32/float64 in [0, 1]
        RGB image.
    device : str, optional
        Warp device; None resolves as in :func:`exanav.kernels.device.resolve_device`.

    Returns
    -------
    ndarray of shape (H, W), float32
        ``0.299 R + 0.587 G + 0.114 B`` in [0, 255] (float inputs are scaled by 255).

    Raises
    ------
    ValueError
        As :func:`rgb_to_hsv`.

    Notes
    -----
    Equals ``cv2.cvtColor(image.astype(np.float32), cv2.COLOR_RGB2GRAY)`` for uint8
    input; OpenCV's uint8 path rounds to integers, this one does not.
    """
    arr = check_rgb(image, "image")
    dev = resolve_device(device)
    with wp.ScopedDevice(dev):
        out = rgb_to_grey_device(wp.array(arr, device=dev))
        return out.numpy()

