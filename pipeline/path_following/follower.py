"""The segmentation-based path follower of thesis chapter 4, frame in, command out.

Every step of section 4.3, in order, with the per-stage timings of figure 4.9:

========== ==================================================================
stage      what runs
========== ==================================================================
rgb2hsv    validation and upload of the frame to the Warp device (the thesis
           converts the whole frame to HSV here; this pipeline needs HSV only of
           the blurred crop, so the upload is what this stage costs)
blur       median blur of the RGB crop below the horizon (kernels; OpenCV on the
           CPU with the graph segmenter unless ``blur="kernels"``, see the config)
horizon    horizon detection (Sobel y, Otsu, erosion, stripe histogram; kernels)
rgb2hsv2   HSV of the blurred crop: done per pixel inside ``detect_segments`` (the
           statistics kernel converts as it accumulates), so this stage is ~0
segment    graph segmentation (host, OpenCV) or Quick shift (device, kernels)
detect_segments  per-segment HSV mean and covariance and ROI overlap (kernels)
classify   ROI model merging (eq. 4.3, 4.4), coverage ``c``, classification
contour    mask from the classified segments, largest contour, opening, contour
control    middle points and the control law of 4.8
========== ==================================================================

The horizon is found before the blur (the issue's order; figure 4.9 lists the blur
second), so only the crop is blurred. The frame is uploaded once; on CUDA only the
horizon row, the per-segment tables and the labels of the crop come back to the host.
"""

from __future__ import annotations

import functools
import logging
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import cv2
import numpy as np
import warp as wp

from kernels import filters, horizon, quickshift, stats
from kernels.device import init, resolve_device
from pipeline.navigator import NavigatorOutput
from pipeline.path_following.config import PathFollowerConfig
from pipeline.path_following.contour import extract_path_contour, middle_points_of_contour
from pipeline.path_following.control import control_law
from pipeline.path_following.distance import pairwise_host
from pipeline.path_following.fused import FusedFrames
from pipeline.path_following.merging import merge_roi_segments_native
from pipeline.path_following.model import (
    PathModel,
    SegmentModels,
    blanket_models,
    blankets_from_coverage,
    build_path_model,
    match_segments,
    roi_spread,
)
from pipeline.path_following.overlay import draw_overlay
from pipeline.path_following.segmentation import graph_segment, resolve_segmenter
from pipeline.path_following.shadow import (
    ChromaModels,
    not_a_shadow,
    same_surface,
    shadow_match,
)
from pipeline.path_following.texture import TextureStats, local_contrast, texture_distance_sq
from robot.types import Command, Pose2D

__all__ = [
    "MIN_FRAME_SIDE",
    "STAGES",
    "PathFollower",
    "PathResult",
    "check_frame",
    "resolve_blur",
]

_log = logging.getLogger(__name__)

#: Stage names of figure 4.9, in the order they are reported.
STAGES = (
    "rgb2hsv",
    "blur",
    "horizon",
    "rgb2hsv2",
    "segment",
    "detect_segments",
    "classify",
    "contour",
    "control",
)
#: Smallest accepted frame side [px].
MIN_FRAME_SIDE = 32


@dataclass
class PathResult(NavigatorOutput):
    """The follower's output for one frame (also a :class:`NavigatorOutput`).

    Attributes
    ----------
    command : Command
        ``v`` [m/s] >= 0 and ``w`` [rad/s], REP-103 (w > 0 turns left).
    status : str
        ``"ok"``, ``"no_path"`` (nothing to follow: the command is a stop) or
        ``"low_confidence"`` (a path was found, but few middle points or little of the
        ROI is explained by the path model; the command is still the control law's).
    timings_ms : dict of str to float
        Wall time of each stage of :data:`STAGES` [ms].
    info : dict
        ``n_segments``, ``n_models``, ``kept_coverage``, ``segmenter``, ``reason``.
    horizon_row : int
        Frame row where the crop starts (the detected horizon).
    mask : ndarray of shape (H, W), uint8
        Full-frame path mask: 1 = path, 0 elsewhere (rows above the horizon are 0).
    contour : ndarray of shape (N, 2), int32
        Path contour as (col, row) frame coordinates.
    midpoints : ndarray of shape (n, 2), float64
        Middle points as (row, x) frame coordinates.
    roi : tuple of 4 int
        ``(r0, c0, r1, c1)`` half-open ROI rectangle in frame coordinates.
    frame : ndarray of shape (H, W, 3), uint8 or None
        The input frame (a reference, not a copy), for :meth:`overlay`.
    max_v, max_w : float
        Full scales of the overlay's speed bars.
    """

    horizon_row: int = 0
    mask: np.ndarray = field(default_factory=lambda: np.zeros((0, 0), np.uint8))
    contour: np.ndarray = field(default_factory=lambda: np.zeros((0, 2), np.int32))
    midpoints: np.ndarray = field(default_factory=lambda: np.zeros((0, 2), np.float64))
    roi: tuple[int, int, int, int] = (0, 0, 0, 0)
    frame: np.ndarray | None = None
    max_v: float = 1.0
    max_w: float = 1.0

    @property
    def v(self) -> float:
        """Linear speed [m/s]."""
        return self.command.v

    @property
    def w(self) -> float:
        """Angular speed [rad/s], REP-103."""
        return self.command.w

    @property
    def n_midpoints(self) -> int:
        """Number of middle points the control law used."""
        return int(self.midpoints.shape[0])

    def overlay(self, frame: np.ndarray | None = None) -> np.ndarray:
        """Draw figure 4.5 on a copy of the frame (see :mod:`.overlay`).

        Parameters
        ----------
        frame : ndarray of shape (H, W, 3), uint8, optional
            Frame to draw on; default: the frame this result was computed from.

        Returns
        -------
        ndarray of shape (H, W, 3), uint8
        """
        img = self.frame if frame is None else frame
        if img is None:
            raise ValueError("this PathResult holds no frame; pass frame=... to overlay()")
        return draw_overlay(
            img,
            roi=self.roi,
            horizon_row=self.horizon_row,
            contour=self.contour,
            midpoints=self.midpoints,
            v_frac=self.v / self.max_v,
            w_frac=self.w / self.max_w,
        )

    def to_json(self, frame_name: str | int) -> dict[str, Any]:
        """Return the per-frame JSON record of ``exanav follow --json``."""
        return {
            "frame": frame_name,
            "v": round(self.v, 6),
            "w": round(self.w, 6),
            "status": self.status,
            "horizon_row": int(self.horizon_row),
            "n_midpoints": self.n_midpoints,
            "timings_ms": {k: round(float(self.timings_ms.get(k, 0.0)), 4) for k in STAGES},
        }


def check_frame(frame: object, name: str = "frame") -> np.ndarray:
    """Validate a camera frame and return it as a C-contiguous (H, W, 3) uint8 array.

    Raises
    ------
    ValueError
        If ``frame`` is not an (H, W, 3) uint8 RGB array with both sides >= 32 px.
    """
    if not isinstance(frame, np.ndarray):
        raise ValueError(f"{name} must be a numpy array (H, W, 3) uint8 RGB; got {type(frame)}")
    if frame.ndim == 2 or (frame.ndim == 3 and frame.shape[2] == 1):
        raise ValueError(
            f"{name} has shape {frame.shape}: a grey frame; the path follower needs colour "
            f"(H, W, 3) RGB (cv2.cvtColor(img, cv2.COLOR_GRAY2RGB) if grey is all you have)"
        )
    if frame.ndim != 3 or frame.shape[2] != 3:
        raise ValueError(f"{name} has shape {frame.shape}; pass an (H, W, 3) RGB frame")
    if frame.dtype != np.uint8:
        raise ValueError(
            f"{name} has dtype {frame.dtype}; pass uint8 RGB in 0..255 "
            f"(e.g. (img * 255).round().astype(np.uint8) for floats in [0, 1])"
        )
    h, w = frame.shape[:2]
    if min(h, w) < MIN_FRAME_SIDE:
        raise ValueError(
            f"{name} is {w}x{h} px; the path follower needs at least "
            f"{MIN_FRAME_SIDE}x{MIN_FRAME_SIDE} (the thesis uses 320x240)"
        )
    return np.ascontiguousarray(frame)


def resolve_blur(blur: str, device: str, segmenter: str) -> str:
    """Resolve the ``blur`` option to ``"kernels"`` or ``"opencv"``.

    ``"auto"`` is ``"opencv"`` on the CPU with the graph segmenter (the whole frame path
    is then host code, as on the thesis's laptop, and OpenCV's median is an order of
    magnitude faster than the Warp CPU kernel), else ``"kernels"``. ``"opencv"`` needs the
    CPU device: on CUDA the frame stays on the GPU.
    """
    if blur not in ("auto", "kernels", "opencv"):
        raise ValueError(f"blur={blur!r} is not known; use auto, kernels or opencv")
    if blur == "auto":
        return "opencv" if (device == "cpu" and segmenter == "graph") else "kernels"
    if blur == "opencv" and device != "cpu":
        raise ValueError(
            f"blur='opencv' runs on the host; with device={device!r} use blur='kernels' (or 'auto')"
        )
    return blur


@dataclass
class _Memory:
    """Temporal state of :class:`PathFollower` (``temporal_alpha > 0``).

    Attributes
    ----------
    row : float
        Smoothed horizon row [px].
    prob : ndarray of shape (H, W), float32
        Smoothed classified path mask in [0, 1].
    models : SegmentModels
        The previous frame's kept path models.
    models_tex : TextureStats or None
        Their texture statistics (``texture=True``).
    models_chroma : ChromaModels or None
        Their mean colours (``shadow_tolerance > 0``).
    """

    row: float
    prob: np.ndarray
    models: SegmentModels
    models_tex: TextureStats | None = None
    models_chroma: ChromaModels | None = None


def _union_model(current: SegmentModels, previous: SegmentModels) -> PathModel:
    """Return a path model whose kept models are ``current``, then ``previous``."""
    both = SegmentModels(
        np.concatenate([current.count, previous.count]),
        np.concatenate([current.mean, previous.mean]),
        np.concatenate([current.cov, previous.cov]),
        np.concatenate([current.roi_count, previous.roi_count]),
    )
    n = len(both)
    return PathModel(
        merged=both,
        coverage=np.ones(n),
        kept=np.ones(n, dtype=bool),
        groups=[np.zeros(0, np.int64)] * n,
    )


def _concat_texture(a: TextureStats, b: TextureStats) -> TextureStats:
    """Return the texture statistics of ``a``'s entries, then ``b``'s."""
    return TextureStats(
        np.concatenate([a.count, b.count]),
        np.concatenate([a.total, b.total]),
        np.concatenate([a.total_sq, b.total_sq]),
    )


def centre_weighted_roi_count(
    labels: np.ndarray, roi: tuple[int, int, int, int], n_labels: int
) -> np.ndarray:
    """ROI pixels per segment, weighted by a triangle across the ROI's width (issue 6).

    A pixel at column offset ``x`` from the ROI centre weighs ``1 - |x| / (w / 2)``, the
    weights scaled to a mean of 1 so coverages stay comparable with the uniform count.

    Parameters
    ----------
    labels : ndarray of shape (H, W), int
        Segment labels of the crop.
    roi : tuple of 4 int
        ``(r0, c0, r1, c1)`` half-open ROI in crop coordinates.
    n_labels : int
        Number of segments K.

    Returns
    -------
    ndarray of shape (K,), float64
        Weighted ROI pixel counts; > 0 exactly where the uniform count is > 0 (the
        outermost columns weigh ``1 / w`` before the scaling).
    """
    r0, c0, r1, c1 = roi
    sub = np.asarray(labels)[r0:r1, c0:c1]
    if sub.size == 0:
        raise ValueError(f"roi={roi} selects no pixels of labels {np.shape(labels)}")
    weights = _centre_weights(*sub.shape)
    return np.bincount(sub.reshape(-1), weights=weights, minlength=n_labels)[:n_labels]


@functools.lru_cache(maxsize=16)
def _centre_weights(rows: int, width: int) -> np.ndarray:
    """Return the triangle weights of :func:`centre_weighted_roi_count`, flattened, read-only."""
    x = np.arange(width) + 0.5 - width / 2.0
    wx = np.maximum(1.0 - np.abs(x) / (width / 2.0), 0.0)
    wx = wx / wx.mean()
    weights = np.ascontiguousarray(np.broadcast_to(wx[None, :], (rows, width)).reshape(-1))
    weights.flags.writeable = False
    return weights


def _mixture_var(models: TextureStats) -> float:
    """Pixel-weighted variance of the union of ``models`` (texture units squared)."""
    n = float(models.count.sum())
    if n <= 0:
        return 0.0
    mean = float(models.total.sum()) / n
    return max(float(models.total_sq.sum()) / n - mean * mean, 0.0)


class PathFollower:
    """Segmentation-based path following (thesis chapter 4) as a :class:`Navigator`.

    Parameters
    ----------
    config : PathFollowerConfig, optional
        Thresholds and constants (default: the thesis's values).
    device : str, optional
        Warp device for the kernels (``"cpu"``, ``"cuda:0"``; default: see
        :func:`kernels.device.resolve_device`).
    clock : callable, optional
        Returns seconds; used for the stage timings (default ``time.perf_counter``).
    fused : bool, optional
        Run the device work as :class:`~.fused.FusedFrames` (two recorded CUDA graphs and
        one lookup per frame; only the segment tables and the mask come back). Default:
        on with Quick shift on CUDA. Same results as unfused; ``True`` on the CPU runs
        the same launches eagerly (for tests).

    Examples
    --------
    >>> follower = PathFollower(PathFollowerConfig(segmenter="graph"), device="cpu")
    >>> result = follower.step(frame)          # doctest: +SKIP
    >>> result.command, result.status          # doctest: +SKIP
    """

    def __init__(
        self,
        config: PathFollowerConfig | None = None,
        device: str | None = None,
        *,
        clock: Callable[[], float] = time.perf_counter,
        fused: bool | None = None,
    ) -> None:
        init()
        self.config = config if config is not None else PathFollowerConfig()
        if not isinstance(self.config, PathFollowerConfig):
            raise ValueError(
                f"config must be a PathFollowerConfig; got {type(self.config).__name__}"
            )
        self.device = resolve_device(device)
        self.segmenter = resolve_segmenter(self.config.segmenter, self.device)
        self.blur_backend = resolve_blur(self.config.blur, self.device, self.segmenter)
        # The segment tables are on the host already: closed-form distances there beat a
        # launch and two copies per merging round (pipeline.path_following.distance).
        self._pairwise = pairwise_host
        self._clock = clock
        self._is_cuda = self.device.startswith("cuda")
        self._memory: _Memory | None = None
        if fused is None:
            fused = self._is_cuda and self.segmenter == "quickshift"
        if fused and self.segmenter != "quickshift":
            raise ValueError(
                f"fused=True needs the quickshift segmenter, not {self.segmenter!r} "
                f"(the graph segmenter runs on the host)"
            )
        self._fused = (
            FusedFrames(
                self.device,
                blur_ksize=self.config.blur_ksize,
                sigma=self.config.quickshift_sigma,
                tau=self.config.quickshift_tau,
                ratio=self.config.quickshift_ratio,
            )
            if fused
            else None
        )

    def reset(self) -> None:
        """Forget the temporal state (``temporal_alpha``): the next frame starts afresh.

        Call it between unrelated sequences (a new video, a jump of the robot).
        """
        self._memory = None

    # -- Navigator protocol -------------------------------------------------------------
    def step(self, frame: np.ndarray, odometry: Pose2D | None = None) -> PathResult:
        """Process one frame and return the command and everything behind it.

        Parameters
        ----------
        frame : ndarray of shape (H, W, 3), uint8
            RGB camera frame, any size with both sides >= 32 px.
        odometry : Pose2D, optional
            Ignored: the path follower is purely reactive (accepted for the
            :class:`~pipeline.navigator.Navigator` protocol).

        Returns
        -------
        PathResult
        """
        frame = check_frame(frame)
        with wp.ScopedDevice(self.device):
            return self._step(frame)

    # -- the pipeline ---------------------------------------------------------------------
    def _sync(self) -> None:
        if self._is_cuda:
            wp.synchronize_device(self.device)

    def _step(self, frame: np.ndarray) -> PathResult:
        cfg = self.config
        clock = self._clock
        t: dict[str, float] = {}
        h, w = frame.shape[:2]

        fused = self._fused
        t0 = clock()
        # On the CPU device Warp arrays can share numpy's memory: no copy, no allocation.
        host = not self._is_cuda
        if fused is None:
            frame_dev = wp.array(frame, dtype=wp.uint8, device=self.device, copy=not host)
            self._sync()
        t1 = clock()
        t["rgb2hsv"] = t1 - t0

        if fused is None:
            hz = horizon.detect_horizon_device(frame_dev, cfg.horizon_stripes)
        else:
            # Fused: the upload runs inside the horizon graph (so it is timed here).
            hz = horizon.horizon_from_row_counts(fused.horizon_counts(frame), cfg.horizon_stripes)
        row = int(hz.row)
        if hz.stripe < 0 or not cfg.horizon_min_frac * h <= row <= cfg.horizon_max_frac * h:
            # No horizon, or one outside the plausible band: use the prior (issue 6).
            row = round(cfg.horizon_prior_frac * h) if cfg.horizon_prior_frac >= 0 else row
        memory = self._memory if cfg.temporal_alpha > 0 else None
        if memory is not None and memory.prob.shape != (h, w):
            memory = None  # a new frame size: a new sequence
        if memory is not None:
            # Issue 6, video: exponential smoothing of the horizon row.
            row = round(cfg.temporal_alpha * row + (1.0 - cfg.temporal_alpha) * memory.row)
        row = int(np.clip(row, 0, max(h - cfg.min_crop_rows, 0)))
        t2 = clock()
        t["horizon"] = t2 - t1

        hc = h - row
        roi_h = max(1, round(cfg.roi_height_frac * hc))
        roi_w = max(1, round(cfg.roi_width_frac * w))
        c0 = (w - roi_w) // 2
        roi_crop = (hc - roi_h, c0, hc, c0 + roi_w)
        if fused is not None:
            return self._finish_fused(frame, row, roi_crop, t, t2, memory)

        crop_dev = frame_dev[row:]
        if self.blur_backend == "opencv":
            # Only on the CPU device (resolve_blur): share the host buffer with Warp.
            blurred = cv2.medianBlur(frame[row:], cfg.blur_ksize)
            blur_dev = wp.array(blurred, dtype=wp.uint8, device=self.device, copy=False)
        else:
            blur_dev = filters.median_blur_device(crop_dev, cfg.blur_ksize)
        self._sync()
        t3 = clock()
        t["blur"] = t3 - t2

        # The statistics kernel converts every pixel of the blurred crop to HSV as it
        # accumulates (4.6.1), so no separate HSV image is made: this stage costs nothing.
        t4 = clock()
        t["rgb2hsv2"] = t4 - t3

        if self.segmenter == "graph":
            labels, n_labels = graph_segment(
                blur_dev.numpy(), cfg.graph_k, sigma=cfg.graph_sigma, min_size=cfg.graph_min_size
            )
            labels_dev = wp.array(labels, dtype=wp.int32, device=self.device, copy=not host)
        else:
            labels_dev, n_labels = quickshift.quickshift_device(
                blur_dev, cfg.quickshift_sigma, cfg.quickshift_tau, ratio=cfg.quickshift_ratio
            )
            labels = None
        self._sync()
        t5 = clock()
        t["segment"] = t5 - t4

        seg_stats = stats.segment_stats_device(blur_dev, labels_dev, n_labels, roi_crop)
        segments = SegmentModels.from_stats(seg_stats)
        texture = None
        if cfg.texture:
            # Issue 6: local contrast of the unblurred crop (host; the frame came from it).
            if labels is None:
                labels = labels_dev.numpy()
            texture = TextureStats.from_labels(
                labels, local_contrast(frame[row:], cfg.texture_ksize), int(n_labels)
            )
        if cfg.roi_weighting == "centre":
            # Issue 6: the path's centre is under the ROI's centre; verge at the sides
            # counts less towards the coverage c.
            if labels is None:
                labels = labels_dev.numpy()
            segments = SegmentModels(
                segments.count,
                segments.mean,
                segments.cov,
                centre_weighted_roi_count(labels, roi_crop, int(n_labels)),
            )
        t6 = clock()
        t["detect_segments"] = t6 - t5

        cache: dict[str, np.ndarray] = {}
        if labels is not None:
            cache["labels"] = labels
        labels_on_device = labels_dev

        def crop_labels() -> np.ndarray:
            if "labels" not in cache:
                cache["labels"] = labels_on_device.numpy()
            return cache["labels"]

        def paint(is_path: np.ndarray) -> np.ndarray:
            return is_path.astype(np.uint8)[crop_labels()]

        return self._finish(frame, row, roi_crop, segments, seg_stats, texture, int(n_labels),
                            paint, t, t6, memory, crop_labels)

    def _finish_fused(
        self,
        frame: np.ndarray,
        row: int,
        roi_crop: tuple[int, int, int, int],
        t: dict[str, float],
        t2: float,
        memory: _Memory | None,
    ) -> PathResult:
        """Run the fused device work (:class:`~.fused.FusedFrames`), then :meth:`_finish`."""
        cfg, clock, fused = self.config, self._clock, self._fused
        assert fused is not None
        centre = cfg.roi_weighting == "centre"
        crop = fused.segment(row, roi_crop, roi_labels=centre)
        t5 = clock()
        # Blur, HSV and Quick shift run in one recorded graph: one time for all three.
        t["blur"] = 0.0
        t["rgb2hsv2"] = 0.0
        t["segment"] = t5 - t2
        seg_stats, n_labels = crop.stats, crop.n_labels
        segments = SegmentModels.from_stats(seg_stats)
        texture = None
        if cfg.texture:
            texture = TextureStats.from_labels(
                fused.labels(), local_contrast(frame[row:], cfg.texture_ksize), n_labels
            )
        if centre:
            assert crop.roi_labels is not None
            r0, c0, r1, c1 = roi_crop
            segments = SegmentModels(
                segments.count,
                segments.mean,
                segments.cov,
                centre_weighted_roi_count(crop.roi_labels, (0, c0, r1 - r0, c1), n_labels),
            )
        t6 = clock()
        t["detect_segments"] = t6 - t5
        return self._finish(frame, row, roi_crop, segments, seg_stats, texture, n_labels,
                            None, t, t6, memory, fused.labels)

    def _finish(
        self,
        frame: np.ndarray,
        row: int,
        roi_crop: tuple[int, int, int, int],
        segments: SegmentModels,
        seg_stats: Any,
        texture: TextureStats | None,
        n_labels: int,
        paint: Callable[[np.ndarray], np.ndarray] | None,
        t: dict[str, float],
        t6: float,
        memory: _Memory | None,
        crop_labels: Callable[[], np.ndarray],
    ) -> PathResult:
        """ROI model, classification, contour and control (the host's part of a frame)."""
        cfg, clock = self.config, self._clock
        h, w = frame.shape[:2]
        hc = h - row
        roi_h = roi_crop[2] - roi_crop[0]
        roi_w = roi_crop[3] - roi_crop[1]
        path = build_path_model(
            segments,
            roi_h * roi_w,
            merge_floor=cfg.merge_floor,
            coverage=cfg.coverage,
            threshold=cfg.mahalanobis_threshold,
            min_saturation_for_hue=cfg.min_saturation_for_hue,
            pairwise=self._pairwise,
            merge=merge_roi_segments_native,
        )
        floor = np.asarray(cfg.classify_floor, dtype=np.float64)
        if cfg.classify_floor_gain > 0:
            # Issue 6: floors that follow the ROI's own spread, never below the fixed ones.
            floor = np.maximum(floor, cfg.classify_floor_gain * roi_spread(path))
        models = path.models
        own_tex = models_tex = None
        if texture is not None:
            own_tex = models_tex = texture.pool(
                [g for g, k in zip(path.groups, path.kept, strict=True) if k]
            )
        classifier = path
        if memory is not None and len(models) and len(memory.models):
            # Issue 6, video: the previous frame's path models classify too (a one-frame
            # change of what the ROI holds cannot replace the path model at once).
            classifier = _union_model(models, memory.models)
            if own_tex is not None and memory.models_tex is not None:
                models_tex = _concat_texture(own_tex, memory.models_tex)
        extra = None
        if texture is not None and own_tex is not None and len(own_tex.count):
            tex_floor = cfg.texture_floor
            if cfg.classify_floor_gain > 0:
                tex_floor = max(tex_floor, cfg.classify_floor_gain * _mixture_var(own_tex))
            extra = texture_distance_sq(texture, models_tex, tex_floor)
        robust = (
            cfg.shadow_tolerance > 0 or cfg.shadow_veto_shift is not None
            or cfg.blanket_rows is not None
        )  # fmt: skip
        # Fused, the device classifies every segment (with the paint): the thesis method
        # in one kernel, the robust one (veto, blanket test, shadow match) in four.
        on_device = self._fused is not None and not robust
        robust_on_device = (
            self._fused is not None and robust and extra is None and classifier is path
            and self._fused.fits_robust(len(segments), len(models))
        )  # fmt: skip
        own_chroma = chroma = None
        if cfg.shadow_tolerance > 0 or cfg.shadow_veto_shift is not None:
            own_chroma = ChromaModels.from_groups(
                seg_stats.rgb_mean,
                segments.count,
                [g for g, k in zip(path.groups, path.kept, strict=True) if k],
            )
            chroma = own_chroma
            if classifier is not path and memory is not None and memory.models_chroma is not None:
                # The previous frame's models classify too (temporal_alpha), in the
                # order of _union_model.
                chroma = own_chroma.concat(memory.models_chroma)
            if len(chroma) != len(classifier.models):
                chroma = None  # a previous frame without colours: no veto, no spare
        is_path = None
        if not robust_on_device:
            is_path, drop = self._classify_host(
                segments, seg_stats, classifier, floor, extra, chroma, on_device, crop_labels
            )
        if robust_on_device:
            assert self._fused is not None
            # Without the shadow options (no colours) the kernels read no colour.
            rgb = np.zeros((len(models), 3)) if own_chroma is None else own_chroma.rgb_mean
            crop_mask, drop = self._fused.classify_robust(
                models.mean,
                models.cov,
                rgb,
                floor=tuple(floor),
                threshold=cfg.mahalanobis_threshold,
                min_saturation_for_hue=cfg.min_saturation_for_hue,
                shadow_tolerance=cfg.shadow_tolerance,
                shadow_max_ratio=cfg.shadow_max_ratio,
                shadow_min_ratio=cfg.shadow_min_ratio,
                shadow_min_sum=cfg.shadow_min_sum,
                shadow_min_blue_shift=cfg.shadow_min_blue_shift,
                veto_shift=cfg.shadow_veto_shift,
                blanket_rows=cfg.blanket_rows,
            )
        elif self._fused is None:
            assert paint is not None and is_path is not None  # unfused: paint on the host
            crop_mask = paint(is_path)
        else:
            # With the decision made on the host, no models go up: the kernel paints
            # exactly ``is_path`` (its forced segments).
            assert is_path is not None
            kept = classifier.models if on_device else classifier.models.take(np.zeros(0, int))
            crop_mask = self._fused.classify_paint(
                kept.mean,
                kept.cov,
                floor=tuple(floor),
                threshold=cfg.mahalanobis_threshold,
                min_saturation_for_hue=cfg.min_saturation_for_hue,
                forced=is_path,
                extra_d2=extra if on_device else None,
            )
        # The classification's time includes the device's (and its mask's readback).
        t7 = clock()
        t["classify"] = t7 - t6

        if drop.any():
            # Blankets leave the path model (its kept flags, the memory and the status).
            own = drop[: len(models)]
            keep = path.kept.copy()
            keep[np.flatnonzero(path.kept)[own]] = False
            path = PathModel(path.merged, path.coverage, keep, path.groups)
            models = path.models
            if own_chroma is not None:
                own_chroma = ChromaModels(own_chroma.rgb_mean[~own])
            if own_tex is not None:
                own_tex = TextureStats(
                    own_tex.count[~own], own_tex.total[~own], own_tex.total_sq[~own]
                )
        if cfg.temporal_alpha > 0:
            # Issue 6, video: exponential smoothing of the classified mask over frames;
            # a pixel is path when its smoothed value reaches 1/2.
            prob = np.zeros((h, w), np.float32)
            prob[row:] = crop_mask
            if memory is not None:
                prob = cfg.temporal_alpha * prob + (1.0 - cfg.temporal_alpha) * memory.prob
            self._memory = _Memory(
                row=float(row), prob=prob, models=models, models_tex=own_tex,
                models_chroma=own_chroma,
            )
            crop_mask = (prob[row:] >= 0.5).astype(np.uint8)
        region = extract_path_contour(
            crop_mask, cfg.opening_ksize, roi=roi_crop if cfg.region == "roi_overlap" else None,
            widen=cfg.widen,
        )
        t8 = clock()
        t["contour"] = t8 - t7

        mids = middle_points_of_contour(region.contour)  # = middle_points(region.mask)
        status, reason = self._status(path, region.found, mids.shape[0], hc)
        if status == "no_path":
            command = Command.stop()
        else:
            command = control_law(
                mids[:, 1], w, alpha=cfg.alpha, beta=cfg.beta, max_v=cfg.max_v, max_w=cfg.max_w
            )
        t9 = clock()
        t["control"] = t9 - t8

        mask = np.zeros((h, w), np.uint8)
        contour = np.zeros((0, 2), np.int32)
        if status != "no_path":
            mask[row:] = region.mask
            contour = region.contour + np.array([0, row], np.int32)
            mids = mids + np.array([row, 0.0])
        else:
            mids = np.zeros((0, 2), np.float64)
        roi = (roi_crop[0] + row, roi_crop[1], roi_crop[2] + row, roi_crop[3])
        return PathResult(
            command=command,
            status=status,
            timings_ms={name: 1000.0 * t[name] for name in STAGES},
            info={
                "n_segments": int(n_labels),
                "n_models": int(path.kept.sum()),
                "kept_coverage": path.kept_coverage,
                "segmenter": self.segmenter,
                "reason": reason,
            },
            horizon_row=row,
            mask=mask,
            contour=contour,
            midpoints=mids,
            roi=roi,
            frame=frame,
            max_v=cfg.max_v,
            max_w=cfg.max_w,
        )

    def _classify_host(
        self,
        segments: SegmentModels,
        seg_stats: Any,
        classifier: PathModel,
        floor: np.ndarray,
        extra: np.ndarray | None,
        chroma: ChromaModels | None,
        on_device: bool,
        crop_labels: Callable[[], np.ndarray],
    ) -> tuple[np.ndarray, np.ndarray]:
        """Equation 4.3 and the issue-6 tests on the host: the path segments and the blankets.

        Returns ``(is_path, drop)``: per segment (K,) whether it is path, and per
        classifier model (M,) whether it was dropped as a blanket. With ``on_device`` (the
        fused thesis method) nothing is matched here: ``is_path`` holds only the shadow
        matches and the device adds equation 4.3.
        """
        cfg = self.config
        veto = None
        if cfg.shadow_veto_shift is not None and chroma is not None:
            # Issue 6: a darker match that is not bluer is another material, not shade.
            veto = not_a_shadow(
                seg_stats.rgb_mean,
                chroma,
                min_ratio=cfg.shadow_min_ratio,
                min_sum=cfg.shadow_min_sum,
                min_red_shift=cfg.shadow_veto_shift,
            )
        n_models = len(classifier.models)
        drop = np.zeros(n_models, dtype=bool)
        if on_device:
            match = np.zeros((len(segments), 0), dtype=bool)  # the device decides
        else:
            match = match_segments(
                segments,
                classifier,
                classify_floor=tuple(floor),
                threshold=cfg.mahalanobis_threshold,
                min_saturation_for_hue=cfg.min_saturation_for_hue,
                pairwise=self._pairwise,
                extra_d2=extra,
            )
        if cfg.blanket_rows is not None and match.shape[1] > 1:
            # Issue 6: a model whose equation 4.3 matches cover nearly the whole width on
            # most rows, of another material than a kept model that does not, is the
            # verge, not the path (measured before the veto, which cuts holes in it).
            drop = self._blankets(match, crop_labels, chroma)
            if drop.any():
                match = match[:, ~drop]
                veto = None if veto is None else veto[:, ~drop]
                if chroma is not None:
                    chroma = ChromaModels(chroma.rgb_mean[~drop])
        if veto is not None:
            match &= ~veto
        is_path = match.any(axis=1)
        if cfg.shadow_tolerance > 0 and chroma is not None:
            # Issues 6 and 8: a shadow changes brightness, not chromaticity; segments
            # matching a kept model's chromaticity at another brightness are path too.
            is_path = is_path | shadow_match(
                seg_stats.rgb_mean,
                chroma,
                tolerance=cfg.shadow_tolerance,
                max_ratio=cfg.shadow_max_ratio,
                min_sum=cfg.shadow_min_sum,
                min_ratio=cfg.shadow_min_ratio,
                min_blue_shift=cfg.shadow_min_blue_shift,
            )
        return is_path, drop

    def _blankets(
        self,
        match: np.ndarray,
        crop_labels: Callable[[], np.ndarray],
        chroma: ChromaModels | None,
    ) -> np.ndarray:
        """Classifier columns to drop as blankets (issue 6; ``blanket_rows``).

        Nothing is dropped unless some model is not a blanket. With shadow matching and
        its veto on, a blanket of the same surface as a non-blanket model
        (:func:`.shadow.same_surface`: a square in sun and shade, or in one light) is kept.
        """
        cfg = self.config
        if self._fused is not None:
            # Fused: the per-row coverage is counted on the device (the labels stay there).
            covered = self._fused.row_coverage(match)
            blanket = blankets_from_coverage(covered, self._fused.crop_width,
                                             float(cfg.blanket_rows))  # fmt: skip
        else:
            blanket = blanket_models(match, crop_labels(), float(cfg.blanket_rows))
        if not blanket.any() or blanket.all():
            return np.zeros_like(blanket)
        if chroma is not None and cfg.shadow_tolerance > 0 and cfg.shadow_veto_shift is not None:
            same = same_surface(
                chroma.rgb_mean[blanket],
                chroma.rgb_mean[~blanket],
                tolerance=cfg.shadow_tolerance,
                max_ratio=cfg.shadow_max_ratio,
                min_sum=cfg.shadow_min_sum,
                min_red_shift=cfg.shadow_veto_shift,
            ).any(axis=1)
            blanket[np.flatnonzero(blanket)[same]] = False
        return blanket

    def _status(self, path: PathModel, found: bool, n_mid: int, crop_rows: int) -> tuple[str, str]:
        """Return ``(status, reason)`` for one frame."""
        cfg = self.config
        kept = path.models
        if len(kept) == 0:
            return "no_path", "no ROI model covers more than c of the ROI"
        if float(kept.mean[:, 2].max()) < cfg.min_path_value:
            return "no_path", "the ROI is too dark to model the path"
        if not found or n_mid == 0:
            return "no_path", "no path region"
        if n_mid < cfg.min_midpoints_frac * crop_rows:
            return "low_confidence", "few middle points"
        if path.kept_coverage < cfg.min_model_coverage:
            return "low_confidence", "the kept models explain little of the ROI"
        return "ok", ""
