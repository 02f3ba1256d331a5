"""The follower's device work with Quick shift, fused: few launches, few waits, small copies.

:class:`FusedFrames` runs the per-frame kernels of :class:`~.follower.PathFollower` with
the Quick shift segmenter as three recorded CUDA graphs per frame:

1. **horizon graph** (one per frame size): the copy of the frame from a pinned staging
   buffer to the device, the three horizon kernels, and the copy of the per-row counts
   back (H int32). One wait.
2. **crop graph** (one per horizon row, least recently used of :data:`MAX_ROW_GRAPHS`
   dropped): the median blur of the crop, Quick shift (density, link, roots, labels and
   K), the segment statistics sized for the largest possible K (so nothing waits for K),
   and the copies back of K, of the table's first :data:`TABLE_PREFIX_ROWS` rows and
   (for the robust method's centre weighting) of the ROI's rows of labels. One wait
   (a second only when K exceeds the prefix). With speculation (the default with CUDA
   graphs) the last frame's crop graph is launched right after the horizon graph, so
   that the device segments while the host decides the row; when the row or ROI
   differs, the right crop graph runs after it, and the answers are the same either way.
3. **classify and paint graph** (one per horizon row): the M kept path models, the
   floors and the K forced flags (segments the host already decided, e.g. shadow
   matches) go up from staging buffers, one kernel classifies every segment against the
   models (eq. 4.3) straight from the statistics table on the device, one kernel turns
   the decisions into the crop's mask, and the uint8 mask comes back. One wait. The
   robust method (issue 6) has its own graph in place of this one
   (:meth:`FusedFrames.classify_robust`): the models and their mean colours go up, four
   kernels of :mod:`._robust_kernels` flag every segment-model pair (equation 4.3, the
   shadow veto, the shadow match), count each model's matches per crop row, drop the
   blanket models and decide every segment, the paint follows, and the mask and the
   dropped models come back. One wait. When a frame does not fit it (more segments than
   the table prefix, more than :data:`MODEL_CAPACITY` models, texture or the previous
   frame's models) the host decides and the kernel paints exactly that decision.

So only the small per-segment tables and the mask cross the bus; the host runs the ROI
model merging, the contour and the control law. On the CPU the
same launches run eagerly (no graphs), which is how the tests check on CI that the fused
frame gives exactly the follower's unfused answers.
"""

from __future__ import annotations

import logging
from collections import OrderedDict
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np
import warp as wp

from kernels import filters, horizon, quickshift, stats
from pipeline.path_following import _mahalanobis_kernels as _mk
from pipeline.path_following import _robust_kernels as _rk
from pipeline.path_following.model import check_floor

__all__ = ["MAX_ROW_GRAPHS", "FusedFrames", "SegmentedCrop"]

_log = logging.getLogger(__name__)

#: Crop graphs kept per frame size (one per horizon row seen; a video's horizon row
#: wanders over a few tens of rows).
MAX_ROW_GRAPHS = 48
#: Rows of the statistics table copied back inside the crop graph, before K is known
#: (320x240 frames give ~200-300 segments; more costs one more copy and wait).
TABLE_PREFIX_ROWS = 1024
#: Kept models the classification's staging buffers hold without reallocating.
MODEL_CAPACITY = 64


@dataclass(frozen=True)
class SegmentedCrop:
    """What comes back to the host for one crop.

    Attributes
    ----------
    n_labels : int
        K, the number of Quick shift segments.
    stats : kernels.stats.SegmentStats
        Statistics of the K segments (host arrays, owned: not overwritten later).
    roi_labels : ndarray of shape (r1 - r0, W), int32, or None
        Labels of the ROI's rows of the crop, when asked for.
    """

    n_labels: int
    stats: stats.SegmentStats
    roi_labels: np.ndarray | None


@dataclass
class _Row:
    """Buffers and the recorded graph of one horizon row."""

    crop_rows: int
    blur: wp.array
    labels: wp.array | None = None
    n_labels: wp.array | None = None
    mask: wp.array | None = None
    graph: Any = None
    keepalive: Any = None
    captured: bool = False
    paint_graph: Any = None
    paint_captured: bool = False
    robust_graph: Any = None
    robust_captured: bool = False


@dataclass
class _Size:
    """Buffers of one frame size."""

    frame_host: wp.array
    frame_view: np.ndarray
    frame_dev: wp.array
    counts_dev: wp.array
    counts_host: wp.array
    counts_view: np.ndarray
    stats_buffers: stats.StatsBuffers
    n_labels_host: wp.array
    n_labels_view: np.ndarray
    table_host: wp.array
    table_view: np.ndarray
    labels_host: wp.array
    labels_view: np.ndarray
    values_host: wp.array
    values_view: np.ndarray
    values_dev: wp.array
    decided_dev: wp.array
    mask_host: wp.array
    mask_view: np.ndarray
    horizon_graph: Any = None
    horizon_captured: bool = False
    rows: OrderedDict = None  # type: ignore[assignment]
    flags_dev: wp.array | None = None
    last_key: tuple | None = None  # the last crop segmented (row, ROI, ROI labels)
    speculated: tuple | None = None  # the crop already launched for this frame


class FusedFrames:
    """Device buffers and recorded graphs of the fused follower frame (module notes).

    Parameters
    ----------
    device : str
        Warp device (``"cuda:0"``; ``"cpu"`` runs the same launches eagerly).
    blur_ksize : int
        Median window (3 or 5).
    sigma, tau, ratio : float
        Quick shift parameters.
    use_graphs : bool, optional
        Record and replay CUDA graphs (default: on CUDA only).
    staged : bool, optional
        Run the classification and paint in their graph-ready form (every per-frame
        input staged in device memory; default: as ``use_graphs``). On the CPU this runs
        that form eagerly, which is how the tests check it.
    speculate : bool, optional
        Launch the last frame's crop graph right after the horizon graph, while the host
        decides this frame's row (a video's horizon seldom moves); :meth:`segment` keeps
        it when the row and ROI are the same and launches the right crop otherwise, so
        the answers never change (default: as ``use_graphs``; on an H200 it took
        0.06-0.1 ms off a 320x240 frame).
    """

    def __init__(
        self,
        device: str,
        *,
        blur_ksize: int,
        sigma: float,
        tau: float,
        ratio: float,
        use_graphs: bool | None = None,
        staged: bool | None = None,
        speculate: bool | None = None,
    ) -> None:
        self.device = wp.get_device(device)
        self.blur_ksize = int(blur_ksize)
        self.sigma, self.tau, self.ratio = float(sigma), float(tau), float(ratio)
        self.use_graphs = self.device.is_cuda if use_graphs is None else bool(use_graphs)
        if self.use_graphs and not self.device.is_cuda:
            raise ValueError(f"use_graphs=True needs a CUDA device, not {self.device}")
        self.staged = self.use_graphs if staged is None else bool(staged)
        self.speculate = self.use_graphs if speculate is None else bool(speculate)
        # The horizon counts' arrival, waited for alone while a speculative crop runs.
        self._counts_ready = wp.Event(self.device) if self.device.is_cuda else None
        self._sizes: dict[tuple[int, int], _Size] = {}
        self._models_host: wp.array | None = None
        self._models_view = np.zeros((0, 12))
        self._models_dev: wp.array | None = None
        self._no_extra: wp.array | None = None
        self._size: _Size | None = None
        self._row: _Row | None = None

    # -- buffers --------------------------------------------------------------------------
    def _host(self, shape: tuple[int, ...], dtype: Any) -> tuple[wp.array, np.ndarray]:
        arr = wp.zeros(shape, dtype=dtype, device="cpu", pinned=self.device.is_cuda)
        return arr, arr.numpy()

    def _get_size(self, h: int, w: int) -> _Size:
        entry = self._sizes.get((h, w))
        if entry is not None:
            return entry
        dev = self.device
        frame_host, frame_view = self._host((h, w, 3), wp.uint8)
        counts_host, counts_view = self._host((h,), wp.int32)
        n_host, n_view = self._host((1,), wp.int32)
        table_host, table_view = self._host((h * w * stats.TABLE_COLUMNS,), wp.float64)
        labels_host, labels_view = self._host((h * w,), wp.int32)
        values_host, values_view = self._host((h * w,), wp.uint8)
        mask_host, mask_view = self._host((h * w,), wp.uint8)
        entry = _Size(
            frame_host=frame_host,
            frame_view=frame_view,
            frame_dev=wp.zeros((h, w, 3), dtype=wp.uint8, device=dev),
            counts_dev=wp.zeros(h, dtype=wp.int32, device=dev),
            counts_host=counts_host,
            counts_view=counts_view,
            stats_buffers=stats.StatsBuffers.allocate(h * w, dev),
            n_labels_host=n_host,
            n_labels_view=n_view,
            table_host=table_host,
            table_view=table_view,
            labels_host=labels_host,
            labels_view=labels_view,
            values_host=values_host,
            values_view=values_view,
            values_dev=wp.zeros(h * w, dtype=wp.uint8, device=dev),
            decided_dev=wp.zeros(h * w, dtype=wp.uint8, device=dev),
            mask_host=mask_host,
            mask_view=mask_view,
            rows=OrderedDict(),
        )
        self._sizes[(h, w)] = entry
        return entry

    def _wait(self) -> None:
        if self.device.is_cuda:
            wp.synchronize_stream(wp.get_stream(self.device))

    def _replay(self, owner: Any, attr: str, record: Callable[[], None]) -> None:
        """Run ``record``'s launches: eagerly the first time, then as a recorded graph."""
        graph = getattr(owner, attr)
        if graph is not None:
            wp.capture_launch(graph)
            return
        record()  # eager: compiles and allocates; also this frame's result
        if not self.use_graphs or getattr(owner, attr.replace("graph", "captured")):
            return
        setattr(owner, attr.replace("graph", "captured"), True)
        try:
            with wp.ScopedCapture(device=self.device, force_module_load=False) as capture:
                record()
        except RuntimeError as exc:  # a capture Warp cannot make: stay eager
            _log.info("fused frame: graph capture failed, launching eagerly: %s", exc)
            return
        setattr(owner, attr, capture.graph)

    # -- stage 1: upload and horizon --------------------------------------------------------
    def horizon_counts(self, frame: np.ndarray) -> np.ndarray:
        """Upload ``frame`` (H, W, 3) uint8 and return the horizon's per-row counts (host).

        The returned array is a view of a staging buffer: valid until the next call.
        """
        h, w = frame.shape[:2]
        size = self._get_size(h, w)
        self._size = size
        np.copyto(size.frame_view, frame)

        def record() -> None:
            wp.copy(size.frame_dev, size.frame_host)
            horizon.horizon_row_counts_launch(size.frame_dev, out=size.counts_dev)
            wp.copy(size.counts_host, size.counts_dev)

        self._replay(size, "horizon_graph", record)
        size.speculated = None
        key = size.last_key
        entry = size.rows.get(key) if self.speculate and key is not None else None
        if entry is None or (self.use_graphs and entry.graph is None):
            self._wait()
            return size.counts_view
        if self._counts_ready is not None:
            wp.get_stream(self.device).record_event(self._counts_ready)
        self._launch_crop(size, entry, key)
        size.speculated = key
        if self._counts_ready is not None:
            wp.synchronize_event(self._counts_ready)
        return size.counts_view

    # -- stage 2: blur, Quick shift, statistics ---------------------------------------------
    def segment(
        self, row: int, roi: tuple[int, int, int, int], *, roi_labels: bool = False
    ) -> SegmentedCrop:
        """Segment the crop from ``row`` down (after :meth:`horizon_counts`).

        Parameters
        ----------
        row : int
            First frame row of the crop.
        roi : tuple of 4 int
            ``(r0, c0, r1, c1)`` in crop coordinates, for the statistics' ROI counts.
        roi_labels : bool
            Also bring back the labels of the ROI's rows (``r0:r1``, every column).

        Returns
        -------
        SegmentedCrop
        """
        size = self._size
        if size is None:
            raise RuntimeError("segment() needs horizon_counts() first for this frame")
        h, w = size.frame_dev.shape[0], size.frame_dev.shape[1]
        if not 0 <= row < h:
            raise ValueError(f"row={row} is outside the frame's rows 0..{h - 1}")
        key = (row, roi, roi_labels)
        entry = size.rows.get(key)
        if entry is None:
            entry = _Row(
                crop_rows=h - row,
                blur=wp.zeros((h - row, w, 3), dtype=wp.uint8, device=self.device),
            )
            size.rows[key] = entry
            while len(size.rows) > MAX_ROW_GRAPHS:
                size.rows.popitem(last=False)
        size.rows.move_to_end(key)
        self._row = entry
        if size.speculated != key:  # (a speculative crop of another row is overwritten)
            self._launch_crop(size, entry, key)
        size.speculated, size.last_key = None, key
        self._wait()
        n_out = stats.TABLE_COLUMNS
        prefix = min(TABLE_PREFIX_ROWS, size.stats_buffers.capacity)
        r0, _, r1, _ = roi
        k = int(size.n_labels_view[0])
        if k > prefix:
            table_flat = size.stats_buffers.table.flatten()
            wp.copy(size.table_host, table_flat, dest_offset=prefix * n_out,
                    src_offset=prefix * n_out, count=(k - prefix) * n_out)  # fmt: skip
            self._wait()
        table = size.table_view[: k * n_out].reshape(k, n_out).copy()
        sub = size.labels_view[: (r1 - r0) * w].reshape(r1 - r0, w).copy() if roi_labels else None
        return SegmentedCrop(k, stats.SegmentStats.from_table(table), sub)

    def _launch_crop(self, size: _Size, entry: _Row, key: tuple) -> None:
        """Launch the crop graph of ``key`` = (row, ROI, ROI labels); nothing waits."""

        def record() -> None:  # (called only to run eagerly or to capture the graph)
            row, roi, roi_labels = key
            w = size.frame_dev.shape[1]
            n_out = stats.TABLE_COLUMNS
            table_flat = size.stats_buffers.table.flatten()
            prefix = min(TABLE_PREFIX_ROWS, size.stats_buffers.capacity)
            r0, _, r1, _ = roi
            filters.median_blur_device(size.frame_dev[row:], self.blur_ksize, out=entry.blur)
            labels, n_labels, keep = quickshift.quickshift_launch(
                entry.blur, self.sigma, self.tau, ratio=self.ratio
            )
            stats.segment_stats_counted_launch(
                entry.blur, labels, n_labels, roi, size.stats_buffers
            )
            wp.copy(size.n_labels_host, n_labels)
            # Speculative copies, so that the usual frame needs no second round trip: the
            # first rows of the table (K is rarely larger) and the ROI's rows of labels.
            wp.copy(size.table_host, table_flat, count=prefix * n_out)
            if roi_labels:
                wp.copy(size.labels_host, labels.flatten(), src_offset=r0 * w,
                        count=(r1 - r0) * w)  # fmt: skip
            entry.labels, entry.n_labels, entry.keepalive = labels, n_labels, keep

        self._replay(entry, "graph", record)

    def labels(self) -> np.ndarray:
        """Return a host copy of the last crop's labels, (crop rows, W) int32."""
        entry, size = self._row, self._size
        if entry is None or size is None or entry.labels is None:
            raise RuntimeError("labels() needs segment() first")
        hc, w = entry.crop_rows, size.frame_dev.shape[1]
        wp.copy(size.labels_host, entry.labels.flatten(), count=hc * w)  # pinned: no allocation
        self._wait()
        return size.labels_view[: hc * w].reshape(hc, w).copy()

    @property
    def crop_width(self) -> int:
        """Width W [px] of the last crop."""
        if self._size is None:
            raise RuntimeError("crop_width needs horizon_counts() first")
        return int(self._size.frame_dev.shape[1])

    def row_coverage(self, match: np.ndarray) -> np.ndarray:
        """Per crop row, the pixels whose segment matches each model (device count).

        Parameters
        ----------
        match : ndarray of shape (K, M), bool
            Segment-model matches of the last crop.

        Returns
        -------
        ndarray of shape (crop rows, M), int32
        """
        entry, size = self._row, self._size
        if entry is None or size is None or entry.labels is None:
            raise RuntimeError("row_coverage() needs segment() first")
        flags = wp.array(np.ascontiguousarray(match, dtype=np.uint8), dtype=wp.uint8,
                         device=self.device)  # fmt: skip
        out = stats.row_flag_counts_launch(entry.labels, flags)
        return out.numpy()

    # -- stage 3: the mask --------------------------------------------------------------------
    def classify_paint(
        self,
        models_mean: np.ndarray,
        models_cov: np.ndarray,
        *,
        floor: tuple[float, float, float],
        threshold: float,
        min_saturation_for_hue: float,
        forced: np.ndarray,
        extra_d2: np.ndarray | None = None,
    ) -> np.ndarray:
        """Classify the last crop's segments on the device (eq. 4.3) and return its mask.

        The statistics table is already on the device: only the M kept models (and the
        K forced flags) go up, and the mask comes back.

        Parameters
        ----------
        models_mean, models_cov : ndarray of shape (M, 3) and (M, 3, 3)
            The kept path models.
        floor, threshold, min_saturation_for_hue
            As in :func:`~.model.classify_segments`.
        forced : ndarray of shape (K,), bool
            Segments that are path whatever their distance (shadow matches).
        extra_d2 : ndarray of shape (K, M), optional
            Further squared distances added before the threshold (texture).
        """
        entry, size = self._row, self._size
        if entry is None or size is None or entry.labels is None:
            raise RuntimeError("classify_paint() needs segment() first")
        k = int(np.shape(forced)[0])
        hc, w = entry.crop_rows, size.frame_dev.shape[1]
        if k == 0:
            return np.zeros((hc, w), np.uint8)
        t = check_floor(floor)
        m = int(np.shape(models_mean)[0])
        dev = self.device
        self._stage_models(models_mean, models_cov)
        prefix = min(TABLE_PREFIX_ROWS, size.stats_buffers.capacity)
        if self.staged and extra_d2 is None and k <= prefix and m <= MODEL_CAPACITY:
            return self._classify_paint_graph(entry, size, t, min_saturation_for_hue,
                                              threshold, forced, m, prefix)  # fmt: skip
        if m:
            wp.copy(self._models_dev, self._models_host, count=m * 12)
        if extra_d2 is None:
            extra_dev = self._no_extra
        else:
            if np.shape(extra_d2) != (k, m):
                raise ValueError(f"extra_d2 has shape {np.shape(extra_d2)}; expected {(k, m)}")
            extra_dev = wp.array(np.ascontiguousarray(extra_d2, np.float64), dtype=wp.float64,
                                 device=dev)  # fmt: skip
        size.values_view[:k] = forced
        wp.copy(size.values_dev, size.values_host, count=k)
        decided = size.decided_dev[:k]
        wp.launch(_mk.classify_table, dim=k,
                  inputs=[size.stats_buffers.table, self._models_dev[:m],
                          wp.vec3d(*(float(v) for v in t)), wp.float64(min_saturation_for_hue),
                          wp.float64(threshold), extra_dev, size.values_dev[:k]],
                  outputs=[decided], device=dev)  # fmt: skip
        return self._paint_device(decided, entry, size)

    def _stage_models(self, models_mean: np.ndarray, models_cov: np.ndarray) -> None:
        """Write the M kept models into the pinned staging buffer (allocated on first use)."""
        m = int(np.shape(models_mean)[0])
        dev = self.device
        if self._models_host is None or self._models_view.shape[0] < m:
            cap = max(MODEL_CAPACITY, m)
            self._models_host, self._models_view = self._host((cap, 12), wp.float64)
            self._models_dev = wp.zeros((cap, 12), dtype=wp.float64, device=dev)
            self._rgb_host, self._rgb_view = self._host((cap, 3), wp.float64)
            self._rgb_dev = wp.zeros((cap, 3), dtype=wp.float64, device=dev)
            self._no_extra = wp.zeros((0, 1), dtype=wp.float64, device=dev)
            self._params_host, self._params_view = self._host((5,), wp.float64)
            self._params_dev = wp.zeros(5, dtype=wp.float64, device=dev)
            self._robust_host, self._robust_view = self._host((_rk.N_PARAMS,), wp.float64)
            self._robust_dev = wp.zeros(_rk.N_PARAMS, dtype=wp.float64, device=dev)
            self._m_host, self._m_view = self._host((1,), wp.int32)
            self._m_dev = wp.zeros(1, dtype=wp.int32, device=dev)
            self._drop_host, self._drop_view = self._host((cap,), wp.uint8)
            self._drop_dev = wp.zeros(cap, dtype=wp.uint8, device=dev)
            self._blanket_dev = wp.zeros(cap, dtype=wp.uint8, device=dev)
            self._full_dev = wp.zeros(cap, dtype=wp.int32, device=dev)
            for size in self._sizes.values():  # their per-model buffers have the old width
                size.flags_dev = None
                for entry in size.rows.values():
                    entry.robust_graph, entry.robust_captured = None, False
                    entry.paint_graph, entry.paint_captured = None, False
        if m:
            self._models_view[:m, :3] = models_mean
            self._models_view[:m, 3:] = np.reshape(models_cov, (m, 9))

    def fits_robust(self, n_segments: int, n_models: int) -> bool:
        """Whether :meth:`classify_robust` takes a crop of this many segments and models."""
        size = self._size
        if size is None:
            return False
        prefix = min(TABLE_PREFIX_ROWS, size.stats_buffers.capacity)
        return 0 < n_segments <= prefix and n_models <= MODEL_CAPACITY

    def classify_robust(
        self,
        models_mean: np.ndarray,
        models_cov: np.ndarray,
        models_rgb: np.ndarray,
        *,
        floor: tuple[float, float, float],
        threshold: float,
        min_saturation_for_hue: float,
        shadow_tolerance: float,
        shadow_max_ratio: float,
        shadow_min_ratio: float,
        shadow_min_sum: float,
        shadow_min_blue_shift: float | None,
        veto_shift: float | None,
        blanket_rows: float | None,
        min_width_frac: float = 0.95,
    ) -> tuple[np.ndarray, np.ndarray]:
        """Classify the last crop's segments by the robust method on the device; paint them.

        One recorded graph per crop (eager on the CPU) runs the four kernels of
        :mod:`._robust_kernels`: every segment against every kept model (equation 4.3, the
        shadow veto and the shadow match), the per-row coverage of each model's matches,
        the blanket test with its same-surface exception, and the decision; then the
        paint. The mask and the dropped models come back. The arguments are those of
        :func:`.model.match_segments`, :func:`.shadow.not_a_shadow`,
        :func:`.shadow.shadow_match` and :func:`.model.blankets_from_coverage` (from
        :class:`.config.PathFollowerConfig`; ``shadow_tolerance`` 0 turns the shadow
        match off, ``None`` the veto or the blanket test). Check :meth:`fits_robust` first.

        Parameters
        ----------
        models_mean, models_cov : ndarray of shape (M, 3) and (M, 3, 3)
            The kept path models.
        models_rgb : ndarray of shape (M, 3)
            Their mean RGB (:class:`.shadow.ChromaModels`).

        Returns
        -------
        mask : ndarray of shape (crop rows, W), uint8
            1 on the path class.
        drop : ndarray of shape (M,), bool
            Models dropped as blankets.
        """
        entry, size = self._row, self._size
        if entry is None or size is None or entry.labels is None:
            raise RuntimeError("classify_robust() needs segment() first")
        m = int(np.shape(models_mean)[0])
        k = int(size.n_labels_view[0])
        if not self.fits_robust(k, m):
            raise ValueError(
                f"classify_robust() takes 1..{TABLE_PREFIX_ROWS} segments and at most "
                f"{MODEL_CAPACITY} models, not {k} and {m}; classify on the host instead"
            )
        if np.shape(models_rgb) != (m, 3):
            raise ValueError(f"models_rgb has shape {np.shape(models_rgb)}; expected {(m, 3)}")
        t = check_floor(floor)
        self._stage_models(models_mean, models_cov)
        hc, w = entry.crop_rows, size.frame_dev.shape[1]
        prefix = min(TABLE_PREFIX_ROWS, size.stats_buffers.capacity)
        cap = self._models_view.shape[0]
        if size.flags_dev is None:
            size.flags_dev = wp.zeros((prefix, cap), dtype=wp.uint8, device=self.device)
        if entry.mask is None:
            entry.mask = wp.zeros((hc, w), dtype=wp.uint8, device=self.device)
        self._rgb_view[:m] = models_rgb
        p = self._robust_view
        p[_rk.P_FLOOR : _rk.P_FLOOR + 3] = t
        p[_rk.P_MIN_SAT] = min_saturation_for_hue
        p[_rk.P_THRESHOLD] = threshold
        p[_rk.P_TOLERANCE] = shadow_tolerance
        p[_rk.P_MAX_RATIO] = shadow_max_ratio
        p[_rk.P_MIN_RATIO] = shadow_min_ratio
        p[_rk.P_MIN_SUM] = shadow_min_sum
        p[_rk.P_USE_BLUE] = 0.0 if shadow_min_blue_shift is None else 1.0
        p[_rk.P_BLUE_SHIFT] = 0.0 if shadow_min_blue_shift is None else shadow_min_blue_shift
        p[_rk.P_VETO_SHIFT] = -1.0 if veto_shift is None else veto_shift
        p[_rk.P_BLANKET_ROWS] = -1.0 if blanket_rows is None else blanket_rows
        p[_rk.P_WIDTH_FRAC] = min_width_frac
        p[_rk.P_SAME_SURFACE] = float(shadow_tolerance > 0 and veto_shift is not None)
        p[_rk.P_WIDTH] = w
        self._m_view[0] = m
        flags = size.flags_dev

        def record() -> None:
            wp.copy(self._models_dev, self._models_host)
            wp.copy(self._rgb_dev, self._rgb_host)
            wp.copy(self._robust_dev, self._robust_host)
            wp.copy(self._m_dev, self._m_host)
            dev = self.device
            wp.launch(_rk.pair_flags, dim=prefix,
                      inputs=[size.stats_buffers.table, self._models_dev, self._rgb_dev,
                              self._robust_dev, entry.n_labels, self._m_dev],
                      outputs=[flags], device=dev)  # fmt: skip
            self._full_dev.zero_()
            wp.launch(_rk.full_row_counts, dim=(hc, cap),
                      inputs=[entry.labels, flags, entry.n_labels, self._m_dev,
                              self._robust_dev],
                      outputs=[self._full_dev], device=dev)  # fmt: skip
            wp.launch(_rk.drop_blankets, dim=1,
                      inputs=[self._full_dev, hc, self._rgb_dev, self._robust_dev, self._m_dev,
                              self._blanket_dev],
                      outputs=[self._drop_dev], device=dev)  # fmt: skip
            wp.launch(_rk.decide, dim=prefix,
                      inputs=[flags, self._drop_dev, entry.n_labels, self._m_dev],
                      outputs=[size.decided_dev], device=dev)  # fmt: skip
            stats.lookup_labels_launch(entry.labels, size.decided_dev, out=entry.mask)
            wp.copy(size.mask_host, entry.mask.flatten(), count=hc * w)
            wp.copy(self._drop_host, self._drop_dev)

        self._replay(entry, "robust_graph", record)
        self._wait()
        mask = size.mask_view[: hc * w].reshape(hc, w).copy()
        return mask, self._drop_view[:m].astype(bool)

    def _classify_paint_graph(
        self,
        entry: _Row,
        size: _Size,
        floor: np.ndarray,
        min_sat: float,
        threshold: float,
        forced: np.ndarray,
        m: int,
        prefix: int,
    ) -> np.ndarray:
        """:meth:`classify_paint` as one recorded graph per crop (every input staged)."""
        k = int(np.shape(forced)[0])
        hc, w = entry.crop_rows, size.frame_dev.shape[1]
        self._params_view[:3] = floor
        self._params_view[3] = min_sat
        self._params_view[4] = threshold
        self._m_view[0] = m
        size.values_view[:k] = forced
        if entry.mask is None:
            entry.mask = wp.zeros((hc, w), dtype=wp.uint8, device=self.device)

        def record() -> None:
            wp.copy(self._models_dev, self._models_host)
            wp.copy(self._params_dev, self._params_host)
            wp.copy(self._m_dev, self._m_host)
            wp.copy(size.values_dev, size.values_host, count=prefix)
            wp.launch(_mk.classify_counted, dim=prefix,
                      inputs=[size.stats_buffers.table, self._models_dev, self._params_dev,
                              entry.n_labels, self._m_dev, size.values_dev, self._no_extra],
                      outputs=[size.decided_dev], device=self.device)  # fmt: skip
            stats.lookup_labels_launch(entry.labels, size.decided_dev, out=entry.mask)
            wp.copy(size.mask_host, entry.mask.flatten(), count=hc * w)

        self._replay(entry, "paint_graph", record)
        self._wait()
        return size.mask_view[: hc * w].reshape(hc, w).copy()

    def _paint_device(self, values_dev: wp.array, entry: _Row, size: _Size) -> np.ndarray:
        hc, w = entry.crop_rows, size.frame_dev.shape[1]
        if entry.mask is None:
            entry.mask = wp.zeros((hc, w), dtype=wp.uint8, device=self.device)
        stats.lookup_labels_launch(entry.labels, values_dev, out=entry.mask)
        wp.copy(size.mask_host, entry.mask.flatten(), count=hc * w)
        self._wait()
        return size.mask_view[: hc * w].reshape(hc, w).copy()
