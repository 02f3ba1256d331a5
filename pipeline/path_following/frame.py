"""The follower's device work for one frame: buffers, and the pieces its scheduler runs.

:class:`DeviceFrame` holds, per frame size, the staging buffers and device arrays of the
three pieces of device work of a frame, each handed to the
:class:`~.scheduler.Scheduler` (eager on the CPU, one recorded CUDA graph per piece on
CUDA):

1. **horizon** (per frame size): copy the frame from a host staging buffer to the
   device, the three horizon kernels, copy the per-row counts back (H int32).
2. **crop** (per horizon row and ROI, least recently used of :data:`MAX_CROPS` dropped):
   with Quick shift, the median blur, Quick shift and the segment statistics sized for
   the largest possible K (so nothing waits for K), and the copies back of K, the first
   :data:`TABLE_PREFIX_ROWS` rows of the table and the ROI's rows of labels. With the
   graph segmenter the host segments (OpenCV) between the blur and the statistics, so
   this piece runs as launches.
3. **classify** (per crop): the path models and parameters go up from staging buffers,
   the kernels of :class:`exanav.kernels.classify.ClassifyBuffers` decide every segment and
   paint the crop's mask, and the mask and the dropped models come back.

Only the small tables and the mask cross the bus; the host merges the ROI models, finds
the contour and applies the control law.
"""

from __future__ import annotations

from collections import OrderedDict
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import cv2
import numpy as np
import warp as wp

from exanav.kernels import filters, horizon, quickshift_launch, stats
from exanav.kernels.classify import ROW_LANES, ClassifyBuffers, ShadowParams
from exanav.kernels.segment_features import OnlineBuffers
from exanav.pipeline.path_following.scheduler import Recording, Scheduler

__all__ = ["MAX_CROPS", "DeviceFrame", "SegmentedCrop"]

#: Crops kept per frame size (one per horizon row seen; a video's horizon row wanders
#: over a few tens of rows).
MAX_CROPS = 48
#: Rows of the statistics table copied back with the crop, before K is known (320x240
#: frames give ~200-300 segments; more costs one more copy and wait).
TABLE_PREFIX_ROWS = 1024
#: Path models the classification holds before its buffers grow.
MODEL_CAPACITY = 64


@dataclass(frozen=True)
class SegmentedCrop:
    """What comes back to the host for one crop.

    Attributes
    ----------
    n_labels : int
        K, the number of segments.
    stats : exanav.kernels.stats.SegmentStats
        Statistics of the K segments (host arrays, owned).
    roi_labels : ndarray of shape (r1 - r0, W), int32
        Labels of the ROI's rows of the crop.
    """

    n_labels: int
    stats: stats.SegmentStats
    roi_labels: np.ndarray


@dataclass
class _Crop:
    """Buffers and recordings of one crop (horizon row, ROI)."""

    rows: int
    blur: wp.array
    mask: wp.array
    labels: wp.array | None = None
    n_labels: wp.array | None = None
    keepalive: Any = None
    segment: Recording = field(default_factory=Recording)
    classify: Recording = field(default_factory=Recording)
    online: Recording = field(default_factory=Recording)
    online_iterations: int = 0


@dataclass
class _Size:
    """Buffers of one frame size."""

    frame: tuple[wp.array, np.ndarray]
    frame_dev: wp.array
    counts_dev: wp.array
    counts: tuple[wp.array, np.ndarray]
    stats_buffers: stats.StatsBuffers
    n_labels: tuple[wp.array, np.ndarray]
    table: tuple[wp.array, np.ndarray]
    labels: tuple[wp.array, np.ndarray]
    mask: tuple[wp.array, np.ndarray]
    classify: ClassifyBuffers
    online: OnlineBuffers | None
    horizon: Recording = field(default_factory=Recording)
    crops: OrderedDict = field(default_factory=OrderedDict)


class DeviceFrame:
    """Device buffers and the device work of the follower's frames (module notes).

    Parameters
    ----------
    scheduler : Scheduler
        Runs the work (its device is the frame's).
    blur_ksize : int
        Median window (3 or 5).
    quickshift : tuple of 3 float, optional
        Quick shift's ``(sigma, tau, ratio)``; None for a follower that segments on the host.
    online : bool
        Allocate the online classifier's buffers (:meth:`classify_online`).
    """

    def __init__(self, scheduler: Scheduler, *, blur_ksize: int,
                 quickshift: tuple[float, float, float] | None = None,
                 online: bool = False) -> None:  # fmt: skip
        self.scheduler = scheduler
        self.device = scheduler.device
        self.blur_ksize = int(blur_ksize)
        self.quickshift = quickshift
        self.online = bool(online)
        self._sizes: dict[tuple[int, int], _Size] = {}
        self._size: _Size | None = None
        self._crop: _Crop | None = None

    # -- buffers ------------------------------------------------------------------------------
    def _get_size(self, h: int, w: int) -> _Size:
        entry = self._sizes.get((h, w))
        if entry is not None:
            return entry
        host, dev = self.scheduler.host, self.device
        entry = _Size(
            frame=host((h, w, 3), wp.uint8),
            frame_dev=wp.zeros((h, w, 3), dtype=wp.uint8, device=dev),
            counts_dev=wp.zeros(h, dtype=wp.int32, device=dev),
            counts=host((h,), wp.int32),
            stats_buffers=stats.StatsBuffers.allocate(h * w, dev),
            n_labels=host((1,), wp.int32),
            table=host((h * w * stats.TABLE_COLUMNS,), wp.float64),
            labels=host((h * w,), wp.int32),
            mask=host((h * w,), wp.uint8),
            classify=ClassifyBuffers(dev, segments=h * w, models=MODEL_CAPACITY,
                                     pinned=dev.is_cuda),
            online=OnlineBuffers(dev, segments=h * w, pinned=dev.is_cuda) if self.online else None,
        )
        self._sizes[(h, w)] = entry
        return entry

    def _get_crop(self, size: _Size, key: tuple) -> _Crop:
        crop = size.crops.get(key)
        if crop is None:
            rows, w = size.frame_dev.shape[0] - key[0], size.frame_dev.shape[1]
            crop = _Crop(rows=rows,
                         blur=wp.zeros((rows, w, 3), dtype=wp.uint8, device=self.device),
                         mask=wp.zeros((rows, w), dtype=wp.uint8, device=self.device))  # fmt: skip
            size.crops[key] = crop
            while len(size.crops) > MAX_CROPS:
                size.crops.popitem(last=False)
        size.crops.move_to_end(key)
        return crop

    # -- 1: upload and horizon ------------------------------------------------------------------
    def horizon_counts(self, frame: np.ndarray) -> np.ndarray:
        """Upload ``frame`` (H, W, 3) uint8; return the horizon's per-row counts.

        The counts are a host view, valid until the next call.
        """
        h, w = frame.shape[:2]
        size = self._get_size(h, w)
        self._size = size
        np.copyto(size.frame[1], frame)

        def work() -> None:
            wp.copy(size.frame_dev, size.frame[0])
            horizon.horizon_row_counts_launch(size.frame_dev, out=size.counts_dev)
            wp.copy(size.counts[0], size.counts_dev)

        self.scheduler.run(size.horizon, work)
        self.scheduler.wait()
        return size.counts[1]

    # -- 2: the crop's segments -------------------------------------------------------------------
    def segment(
        self,
        row: int,
        roi: tuple[int, int, int, int],
        host_segment: Callable[[np.ndarray], tuple[np.ndarray, int]] | None = None,
        host_blur: bool = False,
    ) -> SegmentedCrop:
        """Blur and segment the crop from ``row`` down and return its statistics.

        Parameters
        ----------
        row : int
            First frame row of the crop (after :meth:`horizon_counts`).
        roi : tuple of 4 int
            ``(r0, c0, r1, c1)`` in crop coordinates, for the ROI counts.
        host_segment : callable, optional
            ``labels, K = host_segment(blurred_crop)`` on the host (the graph segmenter);
            None: Quick shift on the device.
        host_blur : bool
            Blur on the host with OpenCV (the CPU device and a host segmenter only).
        """
        size = self._size
        if size is None:
            raise RuntimeError("segment() needs horizon_counts() first for this frame")
        h = size.frame_dev.shape[0]
        if not 0 <= row < h:
            raise ValueError(f"row={row} is outside the frame's rows 0..{h - 1}")
        crop = self._get_crop(size, (row, roi))
        self._crop = crop
        if host_segment is None:
            return self._segment_device(size, crop, row, roi)
        return self._segment_host(size, crop, row, roi, host_segment, host_blur)

    def _segment_device(self, size: _Size, crop: _Crop, row: int,
                        roi: tuple[int, int, int, int]) -> SegmentedCrop:  # fmt: skip
        if self.quickshift is None:
            raise ValueError("this DeviceFrame was built without Quick shift parameters")
        sigma, tau, ratio = self.quickshift
        n_out, w = stats.TABLE_COLUMNS, size.frame_dev.shape[1]
        prefix = min(TABLE_PREFIX_ROWS, size.stats_buffers.capacity)
        r0, _, r1, _ = roi

        def work() -> None:
            filters.median_blur_device(size.frame_dev[row:], self.blur_ksize, out=crop.blur)
            labels, n_labels, keep = quickshift_launch(crop.blur, sigma, tau, ratio=ratio)
            stats.segment_stats_counted_launch(crop.blur, labels, n_labels, roi,
                                               size.stats_buffers)  # fmt: skip
            wp.copy(size.n_labels[0], n_labels)
            # Copied before K is known, so that the usual frame needs one round trip.
            wp.copy(size.table[0], size.stats_buffers.table.flatten(), count=prefix * n_out)
            wp.copy(size.labels[0], labels.flatten(), src_offset=r0 * w, count=(r1 - r0) * w)
            crop.labels, crop.n_labels, crop.keepalive = labels, n_labels, keep

        self.scheduler.run(crop.segment, work)
        self.scheduler.wait()
        k = int(size.n_labels[1][0])
        if k > prefix:
            wp.copy(size.table[0], size.stats_buffers.table.flatten(), dest_offset=prefix * n_out,
                    src_offset=prefix * n_out, count=(k - prefix) * n_out)  # fmt: skip
            self.scheduler.wait()
        table = size.table[1][: k * n_out].reshape(k, n_out).copy()
        roi_labels = size.labels[1][: (r1 - r0) * w].reshape(r1 - r0, w).copy()
        return SegmentedCrop(k, stats.SegmentStats.from_table(table), roi_labels)

    def _segment_host(self, size: _Size, crop: _Crop, row: int, roi: tuple[int, int, int, int],
                      host_segment: Callable[[np.ndarray], tuple[np.ndarray, int]],
                      host_blur: bool) -> SegmentedCrop:  # fmt: skip
        """Blur, segment on the host, upload the labels, and the statistics (launches)."""
        if host_blur:
            blurred = cv2.medianBlur(size.frame[1][row:], self.blur_ksize)
            wp.copy(crop.blur, wp.array(blurred, dtype=wp.uint8, device="cpu", copy=False))
        else:
            filters.median_blur_device(size.frame_dev[row:], self.blur_ksize, out=crop.blur)
            blurred = crop.blur.numpy()
        labels, k = host_segment(blurred)
        if crop.labels is None:
            crop.labels = wp.zeros(labels.shape, dtype=wp.int32, device=self.device)
            crop.n_labels = wp.zeros(1, dtype=wp.int32, device=self.device)
        wp.copy(crop.labels, wp.array(labels, dtype=wp.int32, device="cpu", copy=False))
        size.n_labels[1][0] = k
        wp.copy(crop.n_labels, size.n_labels[0])
        table = stats.segment_stats_launch(crop.blur, crop.labels, k, roi,
                                           out=size.stats_buffers.table[:k])  # fmt: skip
        r0, _, r1, _ = roi
        return SegmentedCrop(k, stats.SegmentStats.from_table(table.numpy()), labels[r0:r1].copy())

    def labels(self) -> np.ndarray:
        """Return a host copy of the last crop's labels, (crop rows, W) int32."""
        crop, size = self._crop, self._size
        if crop is None or size is None or crop.labels is None:
            raise RuntimeError("labels() needs segment() first")
        n = crop.rows * size.frame_dev.shape[1]
        wp.copy(size.labels[0], crop.labels.flatten(), count=n)
        self.scheduler.wait()
        return size.labels[1][:n].reshape(crop.rows, -1).copy()

    # -- 3: classify and paint -----------------------------------------------------------------
    def classify(
        self,
        mean: np.ndarray,
        cov: np.ndarray,
        rgb: np.ndarray,
        *,
        floor: np.ndarray,
        threshold: float,
        min_saturation_for_hue: float,
        shadow: ShadowParams | None,
        blanket_rows: float | None,
    ) -> tuple[np.ndarray, np.ndarray]:
        """Classify the last crop's segments against the path models.

        Returns the crop's mask (rows, W) uint8 and the (M,) models dropped as blankets.

        The arguments are those of :meth:`exanav.kernels.classify.ClassifyBuffers.stage`.
        """
        size, crop = self._size, self._crop
        if size is None or crop is None or crop.labels is None:
            raise RuntimeError("classify() needs segment() first")
        m = int(np.shape(mean)[0])
        if m > size.classify.models:  # grow: recorded classifications read the old buffers
            size.classify = ClassifyBuffers(self.device, segments=size.classify.segments,
                                            models=max(m, 2 * size.classify.models),
                                            pinned=self.device.is_cuda)  # fmt: skip
            for other in size.crops.values():
                # the online piece reads the classification's decisions too
                other.classify, other.online = Recording(), Recording()
        buffers = size.classify
        buffers.stage(mean, cov, rgb, floor=floor, threshold=threshold,
                      min_saturation_for_hue=min_saturation_for_hue, shadow=shadow,
                      blanket_rows=blanket_rows)  # fmt: skip
        k = int(size.n_labels[1][0])
        n = crop.rows * size.frame_dev.shape[1]
        dim = self.scheduler.dim(k, buffers.segments)
        models_dim = self.scheduler.dim(m, buffers.models)
        lanes = self.scheduler.lanes(ROW_LANES)
        table = size.stats_buffers.table

        def work() -> None:
            buffers.launch(table, crop.labels, crop.n_labels, crop.mask, dim=dim,
                           models_dim=models_dim, lanes=lanes)  # fmt: skip
            wp.copy(size.mask[0], crop.mask.flatten(), count=n)

        self.scheduler.run(crop.classify, work)
        self.scheduler.wait()
        mask = size.mask[1][:n].reshape(crop.rows, -1).copy()
        return mask, buffers.drop_view[:m].astype(bool)

    def classify_online(
        self,
        positives: np.ndarray,
        *,
        roi_col: float,
        ridge: float,
        iterations: int,
        negative_rows: float,
        threshold: float,
        use: tuple[bool, ...],
        pixel_weights: bool = False,
        exclude_decided: bool = False,
    ) -> tuple[np.ndarray, tuple[int, int]]:
        """Classify the last crop's segments with a classifier trained on this frame.

        Returns the crop's mask (rows, W) uint8 and the training set's (positives,
        negatives). The arguments are those of
        :meth:`exanav.kernels.segment_features.OnlineBuffers.stage` and ``launch``;
        ``exclude_decided``: the segments :meth:`classify` last called path (this crop's)
        are never negatives.
        """
        size, crop = self._size, self._crop
        if size is None or crop is None or crop.labels is None:
            raise RuntimeError("classify_online() needs segment() first")
        buffers = size.online
        if buffers is None:
            raise RuntimeError("this DeviceFrame was built without online=True")
        k = int(size.n_labels[1][0])
        buffers.stage(k, positives, ridge=ridge, iterations=iterations,
                      negative_rows=negative_rows, threshold=threshold, use=use,
                      pixel_weights=pixel_weights)  # fmt: skip
        exclude = size.classify.decided if exclude_decided else None
        n = crop.rows * size.frame_dev.shape[1]
        dim = self.scheduler.dim(k, buffers.segments)
        if crop.online_iterations != iterations:  # a recording holds one launch per step
            crop.online, crop.online_iterations = Recording(), iterations

        def work() -> None:
            buffers.launch(crop.blur, crop.labels, crop.n_labels, crop.mask, roi_col=roi_col,
                           dim=dim, exclude=exclude)  # fmt: skip
            wp.copy(size.mask[0], crop.mask.flatten(), count=n)

        self.scheduler.run(crop.online, work)
        self.scheduler.wait()
        mask = size.mask[1][:n].reshape(crop.rows, -1).copy()
        counts = buffers.counts_view
        return mask, (int(counts[0]), int(counts[1]))
