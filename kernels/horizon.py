"""Horizon detection (thesis section 4.4) on the device.

The frame is converted to BT.601 grey, differentiated along rows with a 3x3 Sobel
(reflect-101 border), and ``|dy|`` is rounded and saturated to uint8 (as OpenCV's
``convertScaleAbs``). The grey levels are exact integers in thousandths, so every step is
integer arithmetic and CPU and CUDA give identical results. Otsu's threshold of that
image is found on the device (256-bin histogram by atomic adds, then the between-class
variance search in one thread); the binary mask ``|dy| > t`` is eroded with a 3x3
square and its foreground counted per row.

The image is divided into ``stripes`` horizontal stripes of equal height, and a second
time into stripes offset by half a stripe. Both passes together give ``2 * stripes - 1``
candidate stripes, numbered from the top: candidate ``j`` covers rows
``floor(j * H / (2 * stripes))`` to ``floor((j + 2) * H / (2 * stripes)) - 1``, so even
``j`` are the first pass's stripes and odd ``j`` the offset pass's. The candidate with most
foreground pixels wins (the topmost on ties); the horizon is expected inside it.

``row``, the first image row the rest of the pipeline keeps (rows ``>= row``), is the
centre row of the winning stripe: the best estimate of where the horizon lies inside it,
keeping at most half a stripe above the horizon and dropping at most half a stripe of
ground. When no pixel survives the erosion (a featureless frame) there is no horizon:
``stripe`` is -1 and ``row`` is 0 (keep the whole frame).

Limits of the method (as the thesis states it, not of this implementation): the horizon is
taken to be the band with the most strong vertical intensity changes, so tree canopies or
corridor reflections with many horizontal edges can win over a weak horizon; and an edge
that is perfectly sharp gives a Sobel response only two rows high, which the 3x3 erosion
removes as a thin line (camera images are blurred enough not to hit this).
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

import numpy as np
import warp as wp

from exanav.kernels import _horizon_kernels as _k
from exanav.kernels._image_checks import check_device_array, check_rgb, output_array
from exanav.kernels.device import init, resolve_device
from exanav.kernels.filters import otsu_from_histogram_launch

# columns walked by one thread of the horizon kernels (results do not depend on it)
ROW_CHUNK_CPU = 64
ROW_CHUNK_CUDA = 8

__all__ = [
    "HorizonResult",
    "detect_horizon",
    "detect_horizon_device",
    "horizon_from_row_counts",
    "horizon_row_counts_launch",
    "stripe_bounds",
]


@dataclass(frozen=True)
class HorizonResult:
    """Where the horizon is.

    Attributes
    ----------
    row : int
        First image row kept by the pipeline (rows ``>= row``): the centre of the winning
        stripe, or 0 when no horizon was found.
    stripe : int
        Index of the winning candidate stripe in ``counts`` (see :func:`stripe_bounds`),
        or -1 when no foreground pixel survived the erosion.
    counts : ndarray of shape (2 * stripes - 1,), int64
        Foreground pixels of each candidate stripe, top to bottom; even indices are the
        first pass, odd indices the pass offset by half a stripe.
    """

    row: int
    stripe: int
    counts: np.ndarray


def _check_stripes(stripes: int, height: int) -> int:
    if isinstance(stripes, bool) or not isinstance(stripes, int | np.integer):
        raise ValueError(f"stripes={stripes!r} must be an int >= 1 (the thesis uses 10)")
    if stripes < 1:
        raise ValueError(f"stripes={stripes} must be >= 1 (the thesis uses 10)")
    if 2 * stripes > height:
        raise ValueError(
            f"stripes={stripes} is too many for an image of {height} rows: half a stripe "
            f"must be at least one row; use stripes <= {max(height // 2, 1)}"
            + (" (or a taller image)" if height < 2 else "")
        )
    return int(stripes)


def stripe_bounds(height: int, stripes: int, index: int) -> tuple[int, int]:
    """Rows ``[start, stop)`` of candidate stripe ``index`` in an image of ``height`` rows.

    Parameters
    ----------
    height : int
        Image height H in rows.
    stripes : int
        Stripes per pass, 1 <= stripes <= H // 2.
    index : int
        Candidate index in ``0 .. 2 * stripes - 2``.

    Returns
    -------
    (int, int)
        ``(floor(index * H / (2 * stripes)), floor((index + 2) * H / (2 * stripes)))``.

    Raises
    ------
    ValueError
        If ``stripes`` or ``index`` is out of range.
    """
    _check_stripes(stripes, height)
    if not 0 <= index <= 2 * stripes - 2:
        raise ValueError(f"index={index} must be in [0, {2 * stripes - 2}] for stripes={stripes}")
    return (index * height) // (2 * stripes), ((index + 2) * height) // (2 * stripes)


@functools.lru_cache(maxsize=64)
def _half_stripe_edges(height: int, stripes: int) -> np.ndarray:
    """Return the ``2 * stripes + 1`` half-stripe boundaries (strictly increasing), read-only."""
    edges = (np.arange(2 * stripes + 1) * height) // (2 * stripes)
    edges.flags.writeable = False
    return edges


def _result(row_counts: np.ndarray, stripes: int) -> HorizonResult:
    edges = _half_stripe_edges(row_counts.shape[0], stripes)
    # Half-stripe sums (the edges increase strictly: 2 * stripes <= H), then each
    # candidate stripe is two neighbouring halves.
    halves = np.add.reduceat(row_counts, edges[:-1], dtype=np.int64)
    counts = halves[:-1] + halves[1:]
    best = int(np.argmax(counts))
    if counts[best] == 0:
        return HorizonResult(row=0, stripe=-1, counts=counts)
    start, stop = int(edges[best]), int(edges[best + 2])
    return HorizonResult(row=start + (stop - start) // 2, stripe=best, counts=counts)


def horizon_row_counts_launch(
    frame_dev: wp.array, *, out: wp.array | None = None
) -> wp.array:
    """Launch the three horizon kernels; return the per-row foreground counts on the device.

    Nothing is copied to the host and nothing waits, so a CUDA graph can capture this
    call; :func:`horizon_from_row_counts` finishes on the host.

    Parameters
    ----------
    frame_dev : wp.array3d of shape (H, W, 3), uint8
        RGB frame on any Warp device; it is only read.
    out : wp.array of shape (H,), int32, optional
        Preallocated counts on the same device (zeroed here).

    Returns
    -------
    wp.array of shape (H,), int32
        Foreground pixels of each row after Otsu thresholding and erosion.
    """
    init()
    check_device_array(frame_dev, "frame_dev", 3, (wp.uint8,), channels=3)
    h, w = frame_dev.shape[0], frame_dev.shape[1]
    dev = frame_dev.device
    row_counts = output_array(out, (h,), wp.int32, dev)
    chunk = ROW_CHUNK_CUDA if dev.is_cuda else ROW_CHUNK_CPU
    dim = (h, -(-w // chunk))
    with wp.ScopedDevice(dev):  # every buffer and launch on the frame's device
        row_counts.zero_()
        absdy = wp.empty((h, w), dtype=wp.uint8)
        hist = wp.zeros(256, dtype=wp.int32)
        threshold = wp.empty(1, dtype=wp.int32)
        wp.launch(_k.abs_sobel_y_histogram, dim=dim, inputs=[frame_dev, chunk],
                  outputs=[absdy, hist])  # fmt: skip
        otsu_from_histogram_launch(hist, threshold)
        wp.launch(_k.count_eroded_rows, dim=dim, inputs=[absdy, threshold, chunk],
                  outputs=[row_counts])  # fmt: skip
    return row_counts


def horizon_from_row_counts(row_counts: np.ndarray, stripes: int = 10) -> HorizonResult:
    """Pick the horizon stripe from per-row foreground counts (host side, O(H)).

    Parameters
    ----------
    row_counts : ndarray of shape (H,), integer
        From :func:`horizon_row_counts_launch`, copied back.
    stripes : int
        Stripes per pass, 1 <= stripes <= H // 2.

    Returns
    -------
    HorizonResult
    """
    counts = np.asarray(row_counts)
    if counts.ndim != 1 or counts.shape[0] == 0:
        raise ValueError(f"row_counts must be a non-empty 1-D array; got shape {counts.shape}")
    stripes = _check_stripes(stripes, counts.shape[0])
    return _result(counts, stripes)


def detect_horizon_device(frame_dev: wp.array, stripes: int = 10) -> HorizonResult:
    """Detect the horizon in an RGB uint8 device frame (see the module notes).

    Parameters
    ----------
    frame_dev : wp.array3d of shape (H, W, 3), uint8
        RGB frame on any Warp device; it is only read.
    stripes : int
        Stripes per pass, 1 <= stripes <= H // 2; the thesis uses 10.

    Returns
    -------
    HorizonResult
        Only the per-row counts (H int32) come back to the host.

    Raises
    ------
    ValueError
        On a bad array or ``stripes``.
    """
    check_device_array(frame_dev, "frame_dev", 3, (wp.uint8,), channels=3)
    _check_stripes(stripes, frame_dev.shape[0])
    return horizon_from_row_counts(horizon_row_counts_launch(frame_dev).numpy(), stripes)


def detect_horizon(
    image: np.ndarray, stripes: int = 10, *, device: str | None = None
) -> HorizonResult:
    """Find the stripe of the image that contains the horizon (thesis section 4.4).

    Parameters
    ----------
    image : ndarray of shape (H, W, 3), uint8
        RGB frame.
    stripes : int
        Stripes per pass, 1 <= stripes <= H // 2; the thesis uses 10.
    device : str, optional
        Warp device; None resolves as in :func:`exanav.kernels.device.resolve_device`.

    Returns
    -------
    HorizonResult
        ``row`` (first row to keep), ``stripe`` (winning candidate) and ``counts``.

    Raises
    ------
    ValueError
        If ``image`` is not a non-empty (H, W, 3) uint8 array, or ``stripes`` is < 1 or
        more than H // 2.

    Notes
    -----
    The stripe layout, tie rule and choice of ``row`` are in the module docstring.

    References
    ----------
    De Cristoforis (2013), section 4.4; the stripe histogram follows its reference [142].
    """
    arr = check_rgb(image, allow_float=False)
    _check_stripes(stripes, arr.shape[0])
    with wp.ScopedDevice(resolve_device(device)):
        return detect_horizon_device(wp.array(arr), stripes)
