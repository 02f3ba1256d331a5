"""Per-segment colour statistics on the device (thesis section 4.6.1).

For every label of a segmentation: the pixel count, the mean RGB colour, the HSV of that
mean (the thesis's way around averaging a circular hue), the HSV covariance with each
pixel's hue deviation from the mean hue wrapped to (-180, 180] degrees, and how many of
the segment's pixels fall inside a rectangular region of interest (the ROI in front of
the robot, section 4.6.2).

Three launches: integer sums (exact on every device), float64 sums of HSV deviation
products (atomic float64 adds: CPU and CUDA agree to ~1e-12 relative, not bit for bit),
and a per-label finalisation; only the (K, 18) float64 table comes back to the host.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import warp as wp

from exanav.kernels import _stats_kernels as _k
from exanav.kernels._image_checks import check_device_array, check_rgb, output_array
from exanav.kernels.device import init, resolve_device

__all__ = [
    "TABLE_COLUMNS",
    "SegmentStats",
    "StatsBuffers",
    "lookup_labels_launch",
    "row_flag_counts_launch",
    "segment_stats",
    "segment_stats_counted_launch",
    "segment_stats_device",
    "segment_stats_launch",
]

#: Columns of the (K, 18) float64 statistics table: count, mean R, G, B (1-3), mean H, S,
#: V (4-6), the HSV covariance row-major (7-15), the ROI count (16) and its fraction (17).
TABLE_COLUMNS = _k.N_OUT

# int32 sums of 0-255 values must not overflow: 255 * pixels < 2**31
MAX_PIXELS = (2**31 - 1) // 255
# labels are int32 on the device, and the (K, 18) table must stay small
MAX_LABELS = 2**24
# columns walked by one thread of the sum kernels (results do not depend on it)
RUN_CHUNK_CPU = 64
RUN_CHUNK_CUDA = 8


@dataclass(frozen=True)
class SegmentStats:
    """Colour statistics of K segments (index = label).

    Attributes
    ----------
    count : ndarray of shape (K,), int64
        Pixels with this label (0 for an unused label, whose other fields are all 0).
    rgb_mean : ndarray of shape (K, 3), float64
        Mean R, G, B in [0, 255].
    hsv_mean : ndarray of shape (K, 3), float64
        HSV of ``rgb_mean``: H in degrees [0, 360), S and V in [0, 1].
    hsv_cov : ndarray of shape (K, 3, 3), float64
        Sample covariance (denominator count - 1; zeros when count < 2) of the pixels'
        (H, S, V), hue deviations from ``hsv_mean[:, 0]`` wrapped to (-180, 180] degrees.
    roi_count : ndarray of shape (K,), int64
        Pixels of the segment inside the ROI.
    roi_fraction : ndarray of shape (K,), float64
        ``roi_count / count`` (0 for an unused label).
    """

    count: np.ndarray
    rgb_mean: np.ndarray
    hsv_mean: np.ndarray
    hsv_cov: np.ndarray
    roi_count: np.ndarray
    roi_fraction: np.ndarray

    @property
    def n_labels(self) -> int:
        """Number of labels K."""
        return int(self.count.shape[0])

    @classmethod
    def from_table(cls, table: np.ndarray) -> SegmentStats:
        """Split the (K, 18) float64 table of :func:`segment_stats_launch` into fields.

        Columns: count, R, G, B means, H, S, V of the mean, the 3x3 HSV covariance (row
        major), roi_count, roi_fraction.
        """
        t = np.asarray(table, dtype=np.float64)
        if t.ndim != 2 or t.shape[1] != _k.N_OUT:
            raise ValueError(f"table must have shape (K, {_k.N_OUT}); got {t.shape}")
        k = t.shape[0]
        return cls(
            count=t[:, 0].astype(np.int64),
            rgb_mean=np.ascontiguousarray(t[:, 1:4]),
            hsv_mean=np.ascontiguousarray(t[:, 4:7]),
            hsv_cov=np.ascontiguousarray(t[:, 7:16]).reshape(k, 3, 3),
            roi_count=t[:, 16].astype(np.int64),
            roi_fraction=np.ascontiguousarray(t[:, 17]),
        )


def _check_roi(roi: object, height: int, width: int) -> tuple[int, int, int, int]:
    if roi is None:
        return (0, 0, height, width)
    try:
        values = tuple(roi)  # type: ignore[arg-type]
    except TypeError:
        values = ()
    if len(values) != 4 or not all(
        isinstance(v, int | np.integer) and not isinstance(v, bool) for v in values
    ):
        raise ValueError(f"roi={roi!r} must be 4 ints (r0, c0, r1, c1), half-open")
    r0, c0, r1, c1 = (int(v) for v in values)
    if not (0 <= r0 < r1 <= height and 0 <= c0 < c1 <= width):
        raise ValueError(
            f"roi={roi!r} is outside the {height}x{width} image or empty: need "
            f"0 <= r0 < r1 <= {height} and 0 <= c0 < c1 <= {width} (rows r0..r1-1, "
            f"cols c0..c1-1)"
        )
    return r0, c0, r1, c1


def _check_n_labels(n_labels: object) -> int:
    if isinstance(n_labels, bool) or not isinstance(n_labels, int | np.integer) or n_labels < 1:
        raise ValueError(f"n_labels={n_labels!r} must be an int >= 1 (labels are 0..n_labels-1)")
    if n_labels > MAX_LABELS:
        raise ValueError(
            f"n_labels={n_labels} is more than {MAX_LABELS}; relabel to contiguous labels "
            f"0..K-1 first"
        )
    return int(n_labels)


def _check_image_pair(rgb_dev: wp.array, labels_dev: wp.array) -> tuple[int, int]:
    """Check an RGB and a label device array of one (H, W) on one device; return (H, W)."""
    check_device_array(rgb_dev, "rgb_dev", 3, (wp.uint8,), channels=3)
    check_device_array(labels_dev, "labels_dev", 2, (wp.int32,))
    h, w = labels_dev.shape
    if tuple(rgb_dev.shape[:2]) != (h, w):
        raise ValueError(
            f"labels_dev has shape {tuple(labels_dev.shape)} but rgb_dev is "
            f"{tuple(rgb_dev.shape)}; they must cover the same (H, W) pixels"
        )
    if labels_dev.device != rgb_dev.device:
        raise ValueError(
            f"labels_dev is on {labels_dev.device} but rgb_dev on {rgb_dev.device}; use one device"
        )
    if h * w > MAX_PIXELS:
        raise ValueError(f"rgb_dev has {h * w} pixels; at most {MAX_PIXELS} are supported")
    return int(h), int(w)


def segment_stats_launch(
    rgb_dev: wp.array,
    labels_dev: wp.array,
    n_labels: int,
    roi: tuple[int, int, int, int] | None = None,
    *,
    out: wp.array | None = None,
) -> wp.array:
    """Launch the statistics kernels and return the (K, 18) float64 table on the device.

    Nothing is copied to the host and nothing waits, so a CUDA graph can capture this
    call; :meth:`SegmentStats.from_table` turns the table, once copied back, into fields.
    Parameters are those of :func:`segment_stats_device`; ``out`` is an optional
    preallocated (K, 18) float64 table on the same device.
    """
    init()
    h, w = _check_image_pair(rgb_dev, labels_dev)
    k = _check_n_labels(n_labels)
    r0, c0, r1, c1 = _check_roi(roi, h, w)
    dev = rgb_dev.device
    table = output_array(out, (k, _k.N_OUT), wp.float64, dev)
    sums = wp.zeros((k, _k.N_SUMS), dtype=wp.int32, device=dev)
    moments = wp.zeros((k, 6), dtype=wp.float64, device=dev)
    chunk = RUN_CHUNK_CUDA if dev.is_cuda else RUN_CHUNK_CPU
    dim = (h, -(-w // chunk))
    wp.launch(_k.segment_sums, dim=dim,
              inputs=[rgb_dev, labels_dev, wp.vec4i(r0, c0, r1, c1), chunk], outputs=[sums],
              device=dev)  # fmt: skip
    wp.launch(_k.segment_hsv_moments, dim=dim, inputs=[rgb_dev, labels_dev, sums, chunk],
              outputs=[moments], device=dev)  # fmt: skip
    wp.launch(_k.segment_finalize, dim=k, inputs=[sums, moments], outputs=[table], device=dev)
    return table


@dataclass(frozen=True)
class StatsBuffers:
    """Preallocated device buffers of :func:`segment_stats_counted_launch`.

    Attributes
    ----------
    sums : wp.array2d of shape (C, 5), int32
        Integer sums; zero between frames (the finalisation clears the rows it used).
    moments : wp.array2d of shape (C, 6), float64
        HSV deviation products; zero between frames likewise.
    table : wp.array2d of shape (C, 18), float64
        The output table; rows ``>= K`` are stale.
    """

    sums: wp.array
    moments: wp.array
    table: wp.array

    @classmethod
    def allocate(cls, capacity: int, device: str | wp.context.Device) -> StatsBuffers:
        """Return zeroed buffers for up to ``capacity`` labels on ``device``."""
        if isinstance(capacity, bool) or not isinstance(capacity, int | np.integer) or not (
            1 <= capacity <= MAX_LABELS
        ):
            raise ValueError(f"capacity={capacity!r} must be an int in 1..{MAX_LABELS}")
        c = int(capacity)
        return cls(
            sums=wp.zeros((c, _k.N_SUMS), dtype=wp.int32, device=device),
            moments=wp.zeros((c, 6), dtype=wp.float64, device=device),
            table=wp.zeros((c, _k.N_OUT), dtype=wp.float64, device=device),
        )

    @property
    def capacity(self) -> int:
        """Most labels the buffers hold."""
        return int(self.table.shape[0])


def segment_stats_counted_launch(
    rgb_dev: wp.array,
    labels_dev: wp.array,
    n_labels_dev: wp.array,
    roi: tuple[int, int, int, int] | None,
    buffers: StatsBuffers,
) -> wp.array:
    """Launch the statistics for a label count that is only known on the device.

    The variant of :func:`segment_stats_launch` for a CUDA graph that runs a segmentation
    and its statistics without waiting for K: the passes run over ``buffers``' capacity
    and the finalisation skips labels ``>= n_labels_dev[0]``. Nothing is allocated,
    copied or waited for. Copy rows ``[:K]`` of the returned table once K is known.

    Parameters
    ----------
    rgb_dev, labels_dev, roi
        As in :func:`segment_stats_device`; labels must be ``< buffers.capacity``.
    n_labels_dev : wp.array of shape (1,), int32
        K on the same device (e.g. from :func:`exanav.kernels.quickshift_launch`).
    buffers : StatsBuffers
        Zeroed buffers (from :meth:`StatsBuffers.allocate`; they stay zero between calls).

    Returns
    -------
    wp.array2d of shape (C, 18), float64
        ``buffers.table``.
    """
    init()
    h, w = _check_image_pair(rgb_dev, labels_dev)
    if not isinstance(buffers, StatsBuffers):
        raise ValueError(f"buffers must be StatsBuffers; got {type(buffers).__name__}")
    if buffers.capacity < h * w:
        raise ValueError(
            f"buffers hold {buffers.capacity} labels but the image has {h * w} pixels (its "
            f"largest possible K); allocate StatsBuffers.allocate({h * w}, device)"
        )
    r0, c0, r1, c1 = _check_roi(roi, h, w)
    dev = rgb_dev.device
    chunk = RUN_CHUNK_CUDA if dev.is_cuda else RUN_CHUNK_CPU
    dim = (h, -(-w // chunk))
    wp.launch(_k.segment_sums, dim=dim,
              inputs=[rgb_dev, labels_dev, wp.vec4i(r0, c0, r1, c1), chunk],
              outputs=[buffers.sums], device=dev)  # fmt: skip
    wp.launch(_k.segment_hsv_moments, dim=dim,
              inputs=[rgb_dev, labels_dev, buffers.sums, chunk], outputs=[buffers.moments],
              device=dev)  # fmt: skip
    wp.launch(_k.segment_finalize_counted, dim=buffers.capacity,
              inputs=[buffers.sums, buffers.moments, n_labels_dev], outputs=[buffers.table],
              device=dev)  # fmt: skip
    return buffers.table


def lookup_labels_launch(
    labels_dev: wp.array, values_dev: wp.array, *, out: wp.array | None = None
) -> wp.array:
    """Paint a per-label value into an image: ``out[i, j] = values[labels[i, j]]``.

    Turns a per-segment decision (path or not) into a mask on the device, so only the
    uint8 mask comes back instead of the int32 labels. Nothing waits.

    Parameters
    ----------
    labels_dev : wp.array2d of shape (H, W), int32
        Labels on any Warp device.
    values_dev : wp.array of shape (C,), uint8
        Value of each label on the same device; labels outside ``0 .. C-1`` get 0.
    out : wp.array2d of shape (H, W), uint8, optional
        Preallocated output on the same device.

    Returns
    -------
    wp.array2d of shape (H, W), uint8
    """
    init()
    check_device_array(labels_dev, "labels_dev", 2, (wp.int32,))
    if not isinstance(values_dev, wp.array) or values_dev.ndim != 1 or values_dev.dtype != wp.uint8:
        raise ValueError("values_dev must be a 1-D uint8 warp array (one value per label)")
    dev = labels_dev.device
    if values_dev.device != dev:
        raise ValueError(f"values_dev is on {values_dev.device} but labels_dev on {dev}")
    h, w = labels_dev.shape
    result = output_array(out, (h, w), wp.uint8, dev)
    wp.launch(_k.lookup_labels, dim=(h, w), inputs=[labels_dev, values_dev], outputs=[result],
              device=dev)  # fmt: skip
    return result


def row_flag_counts_launch(
    labels_dev: wp.array, flags_dev: wp.array, *, out: wp.array | None = None
) -> wp.array:
    """Count, per image row and per flag column, the pixels whose label has the flag set.

    With ``flags[k, m]`` = "segment k matches model m", ``out[i, m]`` is how much of row
    ``i`` model ``m`` covers (the robust follower's blanket test) without the labels
    leaving the device. Nothing waits.

    Parameters
    ----------
    labels_dev : wp.array2d of shape (H, W), int32
        Labels on any Warp device.
    flags_dev : wp.array2d of shape (C, M), uint8
        Flags per label on the same device; labels outside ``0 .. C-1`` count for none.
    out : wp.array2d of shape (H, M), int32, optional
        Preallocated output on the same device.

    Returns
    -------
    wp.array2d of shape (H, M), int32
    """
    init()
    check_device_array(labels_dev, "labels_dev", 2, (wp.int32,))
    if not isinstance(flags_dev, wp.array) or flags_dev.ndim != 2 or flags_dev.dtype != wp.uint8:
        raise ValueError("flags_dev must be a 2-D uint8 warp array (labels x flags)")
    dev = labels_dev.device
    if flags_dev.device != dev:
        raise ValueError(f"flags_dev is on {flags_dev.device} but labels_dev on {dev}")
    h = labels_dev.shape[0]
    m = flags_dev.shape[1]
    result = output_array(out, (h, m), wp.int32, dev)
    if m:
        wp.launch(_k.row_flag_counts, dim=(h, m), inputs=[labels_dev, flags_dev],
                  outputs=[result], device=dev)  # fmt: skip
    return result


def segment_stats_device(
    rgb_dev: wp.array,
    labels_dev: wp.array,
    n_labels: int,
    roi: tuple[int, int, int, int] | None = None,
) -> SegmentStats:
    """Segment statistics of device arrays (see :func:`segment_stats`).

    Parameters
    ----------
    rgb_dev : wp.array3d of shape (H, W, 3), uint8
        RGB image (the blurred frame) on any Warp device.
    labels_dev : wp.array2d of shape (H, W), int32
        Labels on the same device. Labels outside ``0 .. n_labels - 1`` are ignored (a
        kernel cannot raise; the numpy wrapper checks them).
    n_labels : int
        Number of labels K.
    roi : (r0, c0, r1, c1), optional
        Half-open rectangle; None means the whole image.

    Returns
    -------
    SegmentStats
        Host arrays; one (K, 18) table is copied back.

    Raises
    ------
    ValueError
        On bad arrays, mismatched shapes or devices, ``n_labels`` < 1, an ROI outside the
        image, or more than ``MAX_PIXELS`` pixels.
    """
    return SegmentStats.from_table(
        segment_stats_launch(rgb_dev, labels_dev, n_labels, roi).numpy()
    )


def segment_stats(
    rgb: np.ndarray,
    labels: np.ndarray,
    roi: tuple[int, int, int, int] | None = None,
    *,
    n_labels: int | None = None,
    device: str | None = None,
) -> SegmentStats:
    """Colour statistics of every segment (thesis section 4.6.1).

    Parameters
    ----------
    rgb : ndarray of shape (H, W, 3), uint8
        RGB image (in the pipeline, the median-blurred frame).
    labels : ndarray of shape (H, W), integer
        Segment labels in ``0 .. n_labels - 1`` (e.g. from :func:`exanav.kernels.quickshift`).
    roi : (r0, c0, r1, c1), optional
        Region of interest, half-open: rows r0..r1-1, cols c0..c1-1; None is the whole
        image.
    n_labels : int, optional
        Number of labels K; default ``labels.max() + 1``. Labels without pixels get a
        count of 0.
    device : str, optional
        Warp device; None resolves as in :func:`exanav.kernels.device.resolve_device`.

    Returns
    -------
    SegmentStats
        ``count``, ``rgb_mean``, ``hsv_mean``, ``hsv_cov``, ``roi_count``,
        ``roi_fraction``, each indexed by label.

    Raises
    ------
    ValueError
        If ``rgb`` is not a non-empty (H, W, 3) uint8 image, ``labels`` is not an
        integer array of shape (H, W) with values in ``0 .. n_labels - 1``, ``n_labels``
        < 1, or ``roi`` is not inside the image.

    Notes
    -----
    Pixel HSV is computed from the RGB values as in :func:`exanav.kernels.color.rgb_to_hsv` but
    in float64. The mean hue of a segment is the hue of its mean RGB colour, never an
    average of hues; grey pixels (S = 0) have H = 0 by convention, so a segment mixing
    greys with colours has a large hue variance.

    References
    ----------
    De Cristoforis (2013), section 4.6.1, equation (4.2).
    """
    arr = check_rgb(rgb, "rgb", allow_float=False)
    lab = np.asarray(labels)
    if lab.ndim != 2 or lab.shape != arr.shape[:2]:
        raise ValueError(
            f"labels must have the image's shape {arr.shape[:2]}; got shape {lab.shape}"
        )
    if not np.issubdtype(lab.dtype, np.integer):
        raise ValueError(f"labels has dtype {lab.dtype}; pass an integer array (e.g. int32)")
    lo, hi = int(lab.min()), int(lab.max())
    if lo < 0:
        raise ValueError(f"labels has a negative value ({lo}); labels must be >= 0")
    k = hi + 1 if n_labels is None else _check_n_labels(n_labels)
    if hi >= k:
        raise ValueError(
            f"labels has value {hi} but n_labels={n_labels}; labels must be < n_labels "
            f"(omit n_labels to use labels.max() + 1)"
        )
    _check_roi(roi, arr.shape[0], arr.shape[1])
    dev = resolve_device(device)
    with wp.ScopedDevice(dev):
        return segment_stats_device(
            wp.array(arr, device=dev),
            wp.array(np.ascontiguousarray(lab, dtype=np.int32), device=dev),
            k,
            roi,
        )
