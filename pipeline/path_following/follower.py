"""The segmentation-based path follower of thesis chapter 4, frame in, command out.

A frame runs through named stages, in order, each reported in the timings of figure 4.9
(:data:`STAGES`):

=============== =============================================================================
stage           what runs
=============== =============================================================================
rgb2hsv         validation of the frame (the thesis converts the whole frame to HSV here;
                the statistics kernel converts the blurred crop's pixels as it
                accumulates, so no HSV image is made and ``rgb2hsv2`` costs nothing)
horizon         upload, horizon detection (Sobel y, Otsu, erosion, stripe histogram, 4.4),
                the plausible band and prior, temporal smoothing of the row
blur            median blur of the crop below the horizon (4.3, 4.5), timed with ``segment``
segment         graph segmentation (OpenCV, host) or Quick shift (device), and the segment
                statistics: HSV mean, covariance and ROI overlap per segment (4.5, 4.6.1)
detect_segments the segment table on the host (ROI weights)
classify        ROI model merging (eq. 4.3, 4.4) and coverage ``c`` (4.6.2); every segment
                against the kept models on the device (eq. 4.3, shadows, blankets) and the
                crop's mask
contour         largest path region, opening, perspective cut (4.7)
control         middle points and the control law (4.8)
=============== =============================================================================

The device work is three pieces (:mod:`.frame`) run by one :class:`~.scheduler.Scheduler`:
eager launches on the CPU, recorded CUDA graphs on CUDA; only the horizon counts, the
segment table, the ROI's labels and the mask come back to the host.
"""

from __future__ import annotations

import dataclasses
import functools
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import warp as wp

from exanav.kernels import horizon
from exanav.kernels.classify import ShadowParams
from exanav.kernels.device import init, resolve_device
from exanav.pipeline.navigator import NavigatorOutput
from exanav.pipeline.path_following.config import PathFollowerConfig
from exanav.pipeline.path_following.contour import extract_path_contour, middle_points_of_contour
from exanav.pipeline.path_following.control import control_law
from exanav.pipeline.path_following.frame import DeviceFrame, SegmentedCrop
from exanav.pipeline.path_following.model import (
    PathModel,
    SegmentModels,
    build_path_model,
    pool_colours,
    roi_spread,
)
from exanav.pipeline.path_following.overlay import draw_overlay
from exanav.pipeline.path_following.scheduler import Scheduler
from exanav.pipeline.path_following.segmentation import graph_segment, resolve_segmenter
from exanav.robot.types import Command, Pose2D

__all__ = [
    "MIN_FRAME_SIDE",
    "STAGES",
    "PathFollower",
    "PathResult",
    "centre_weighted_roi_count",
    "check_frame",
    "resolve_blur",
]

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

    def overlay(self, frame: np.ndarray | None = None, *, notes: Sequence[str] = ()) -> np.ndarray:
        """Draw figure 4.5 on a copy of the frame (see :mod:`.overlay`).

        Parameters
        ----------
        frame : ndarray of shape (H, W, 3), uint8, optional
            Frame to draw on; default: the frame this result was computed from.
        notes : sequence of str
            Lines written under the status (a score, a method).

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
            v=self.v,
            w=self.w,
            status=self.status,
            notes=notes,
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
    rgb : ndarray of shape (M, 3)
        Their mean colours.
    """

    row: float
    prob: np.ndarray
    models: SegmentModels
    rgb: np.ndarray


@dataclass
class _Classes:
    """The models that classify one frame: this frame's kept models, then the memory's."""

    own: int
    mean: np.ndarray
    cov: np.ndarray
    rgb: np.ndarray


def centre_weighted_roi_count(
    labels: np.ndarray, roi: tuple[int, int, int, int], n_labels: int
) -> np.ndarray:
    """ROI pixels per segment, weighted by a triangle across the ROI's width .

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


class PathFollower:
    """Segmentation-based path following (thesis chapter 4) as a :class:`Navigator`.

    Parameters
    ----------
    config : PathFollowerConfig, optional
        Thresholds and constants, one config per stage (default: the thesis's values,
        :data:`~exanav.pipeline.path_following.config.THESIS`).
    device : str, optional
        Warp device for the kernels (``"cpu"``, ``"cuda:0"``; default: see
        :func:`exanav.kernels.device.resolve_device`).
    clock : callable, optional
        Returns seconds; used for the stage timings (default ``time.perf_counter``).

    Examples
    --------
    >>> follower = PathFollower(method_config("thesis", segmenter="graph"), device="cpu")
    >>> result = follower.step(frame)          # doctest: +SKIP
    >>> result.command, result.status          # doctest: +SKIP
    """

    def __init__(
        self,
        config: PathFollowerConfig | None = None,
        device: str | None = None,
        *,
        clock: Callable[[], float] = time.perf_counter,
    ) -> None:
        init()
        self.config = config if config is not None else PathFollowerConfig()
        if not isinstance(self.config, PathFollowerConfig):
            raise ValueError(
                f"config must be a PathFollowerConfig; got {type(self.config).__name__}"
            )
        cfg = self.config
        self.device = resolve_device(device)
        self.segmenter = resolve_segmenter(cfg.segment.algorithm, self.device)
        self.blur_backend = resolve_blur(cfg.blur.backend, self.device, self.segmenter)
        self._clock = clock
        self._memory: _Memory | None = None
        shadow = cfg.classify.shadow
        self._shadow = None if shadow is None else ShadowParams(**dataclasses.asdict(shadow))
        seg = cfg.segment
        self._frame = DeviceFrame(
            Scheduler(self.device), blur_ksize=cfg.blur.ksize,
            quickshift=(seg.quickshift_sigma, seg.quickshift_tau, seg.quickshift_ratio),
            online=cfg.classify.online is not None,
        )  # fmt: skip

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
            :class:`~exanav.pipeline.navigator.Navigator` protocol).

        Returns
        -------
        PathResult
        """
        t0 = self._clock()
        frame = check_frame(frame)
        with wp.ScopedDevice(self.device):
            return self._step(frame, t0)

    # -- the stages -----------------------------------------------------------------------
    def _step(self, frame: np.ndarray, t0: float) -> PathResult:
        clock, t = self._clock, {name: 0.0 for name in STAGES}
        h, w = frame.shape[:2]
        memory = self._memory if self.config.temporal_alpha > 0 else None
        if memory is not None and memory.prob.shape != (h, w):
            memory = None  # a new frame size: a new sequence
        t1 = clock()
        t["rgb2hsv"] = t1 - t0
        row = self._horizon(frame, memory)
        roi = self._roi(h - row, w)
        t2 = clock()
        t["horizon"] = t2 - t1
        crop = self._segment(row, roi)
        t3 = clock()
        t["segment"] = t3 - t2
        segments = self._segment_table(crop, roi)
        t4 = clock()
        t["detect_segments"] = t4 - t3
        path = self._path_model(segments, roi)
        crop_mask, path, own_rgb = self._classify(segments, crop, path, memory, roi)
        if self.config.temporal_alpha > 0:
            crop_mask = self._remember(crop_mask, row, path, own_rgb, memory, (h, w))
        t5 = clock()
        t["classify"] = t5 - t4
        region_cfg = self.config.region
        region = extract_path_contour(
            crop_mask, region_cfg.opening_ksize,
            roi=roi if region_cfg.select == "roi_overlap" else None, widen=region_cfg.widen,
        )  # fmt: skip
        t6 = clock()
        t["contour"] = t6 - t5
        result = self._control(frame, row, roi, path, region, crop.n_labels)
        t["control"] = clock() - t6
        result.timings_ms = {name: 1000.0 * t[name] for name in STAGES}
        return result

    def _horizon(self, frame: np.ndarray, memory: _Memory | None) -> int:
        """Return the crop's first row: the detected horizon, its band and prior, smoothed."""
        cfg, alpha = self.config.horizon, self.config.temporal_alpha
        h = frame.shape[0]
        hz = horizon.horizon_from_row_counts(self._frame.horizon_counts(frame), cfg.stripes)
        row = int(hz.row)
        implausible = not cfg.min_frac * h <= row <= cfg.max_frac * h
        if (hz.stripe < 0 or implausible) and cfg.prior_frac is not None:
            row = round(cfg.prior_frac * h)
        if memory is not None:
            row = round(alpha * row + (1.0 - alpha) * memory.row)
        return min(max(int(row), 0), max(h - cfg.min_crop_rows, 0))

    def _roi(self, crop_rows: int, width: int) -> tuple[int, int, int, int]:
        """Return the ROI rectangle at the bottom centre of the crop, in crop coordinates."""
        cfg = self.config.path_model
        roi_h = max(1, round(cfg.roi_height_frac * crop_rows))
        roi_w = max(1, round(cfg.roi_width_frac * width))
        c0 = (width - roi_w) // 2
        return (crop_rows - roi_h, c0, crop_rows, c0 + roi_w)

    def _segment(self, row: int, roi: tuple[int, int, int, int]) -> SegmentedCrop:
        """Return the crop's segment statistics (blur and segmentation on the device or host)."""
        cfg = self.config.segment
        if self.segmenter == "quickshift":
            return self._frame.segment(row, roi)

        def segment(blurred: np.ndarray) -> tuple[np.ndarray, int]:
            return graph_segment(blurred, cfg.graph_k, sigma=cfg.graph_sigma,
                                 min_size=cfg.graph_min_size)  # fmt: skip

        return self._frame.segment(row, roi, segment, host_blur=self.blur_backend == "opencv")

    def _segment_table(self, crop: SegmentedCrop, roi: tuple[int, int, int, int]) -> SegmentModels:
        """Return the segments' Gaussian models (centre-weighted ROI counts when configured)."""
        segments = SegmentModels.from_stats(crop.stats)
        if self.config.path_model.roi_weighting != "centre":
            return segments
        r0, c0, r1, c1 = roi
        weighted = centre_weighted_roi_count(crop.roi_labels, (0, c0, r1 - r0, c1), crop.n_labels)
        return SegmentModels(segments.count, segments.mean, segments.cov, weighted)

    def _path_model(self, segments: SegmentModels, roi: tuple[int, int, int, int]) -> PathModel:
        """Merge the ROI's segments and keep the models covering more than ``c`` (4.6.2)."""
        cfg = self.config.path_model
        return build_path_model(
            segments, (roi[2] - roi[0]) * (roi[3] - roi[1]), merge_floor=cfg.merge_floor,
            coverage=cfg.coverage, threshold=cfg.mahalanobis_threshold,
            min_saturation_for_hue=cfg.min_saturation_for_hue,
        )  # fmt: skip

    def _classify(
        self, segments: SegmentModels, crop: SegmentedCrop, path: PathModel,
        memory: _Memory | None, roi: tuple[int, int, int, int],
    ) -> tuple[np.ndarray, PathModel, np.ndarray]:
        """Classify every segment: against the kept models (and the memory's), or online.

        Returns the mask, the path model without the models dropped as blankets, and the
        kept models' mean colours.
        """
        online = self.config.classify.online
        kept = [g for g, k in zip(path.groups, path.kept, strict=True) if k]
        own_rgb = pool_colours(crop.stats.rgb_mean, segments.count, kept)
        if online is None:
            return self._classify_models(path, own_rgb, memory)
        positives = np.concatenate(kept) if kept else np.zeros(0, np.int64)
        first = online.exclude_matched or online.combine == "and"
        if first:
            models_mask, models_path, models_rgb = self._classify_models(path, own_rgb, memory)
        mask, (_, n_neg) = self._frame.classify_online(
            positives, roi_col=0.5 * (roi[1] + roi[3] - 1), ridge=online.ridge,
            iterations=online.iterations, negative_rows=online.negative_rows,
            threshold=online.threshold, use=online.use, pixel_weights=online.pixel_weights,
            exclude_decided=online.exclude_matched,
        )  # fmt: skip
        if n_neg > 0 and online.combine == "replace":
            return mask, path, own_rgb
        # No negatives (a path as wide as the crop's upper part): nothing to learn the
        # verge from, so equation 4.3 decides; "and" keeps what both call path.
        if not first:
            models_mask, models_path, models_rgb = self._classify_models(path, own_rgb, memory)
        if n_neg > 0:
            models_mask = models_mask & mask
        return models_mask, models_path, models_rgb

    def _classify_models(
        self, path: PathModel, own_rgb: np.ndarray, memory: _Memory | None
    ) -> tuple[np.ndarray, PathModel, np.ndarray]:
        """Classify every segment against the kept models (eq. 4.3, shadows, blankets)."""
        cfg, distance = self.config.classify, self.config.path_model
        floor = np.asarray(cfg.floor, dtype=np.float64)
        if cfg.floor_gain is not None:
            # Floors that follow the ROI's own spread, never below the fixed ones.
            floor = np.maximum(floor, cfg.floor_gain * roi_spread(path))
        classes = _classes(path.models, own_rgb, memory)
        mask, drop = self._frame.classify(
            classes.mean, classes.cov, classes.rgb, floor=floor,
            threshold=distance.mahalanobis_threshold,
            min_saturation_for_hue=distance.min_saturation_for_hue,
            shadow=self._shadow, blanket_rows=cfg.blanket_rows,
        )  # fmt: skip
        own = drop[: classes.own]
        if own.any():  # blankets leave the path model (its kept flags, memory and status)
            keep = path.kept.copy()
            keep[np.flatnonzero(path.kept)[own]] = False
            path = PathModel(path.merged, path.coverage, keep, path.groups)
            own_rgb = own_rgb[~own]
        return mask, path, own_rgb

    def _remember(
        self, crop_mask: np.ndarray, row: int, path: PathModel, own_rgb: np.ndarray,
        memory: _Memory | None, shape: tuple[int, int],
    ) -> np.ndarray:
        """Smooth the mask exponentially over frames; a pixel is path at >= 1/2."""
        alpha = self.config.temporal_alpha
        prob = np.zeros(shape, np.float32)
        prob[row:] = crop_mask
        if memory is not None:
            prob = alpha * prob + (1.0 - alpha) * memory.prob
        self._memory = _Memory(row=float(row), prob=prob, models=path.models, rgb=own_rgb)
        return (prob[row:] >= 0.5).astype(np.uint8)

    def _control(
        self, frame: np.ndarray, row: int, roi: tuple[int, int, int, int], path: PathModel,
        region: Any, n_labels: int,
    ) -> PathResult:
        """Return the full-frame result: middle points, control law (4.8), status."""
        cfg = self.config.control
        h, w = frame.shape[:2]
        mids = middle_points_of_contour(region.contour)  # = middle_points(region.mask)
        status, reason = self._status(path, region.found, mids.shape[0], h - row)
        mask = np.zeros((h, w), np.uint8)
        contour = np.zeros((0, 2), np.int32)
        if status == "no_path":
            command, mids = Command.stop(), np.zeros((0, 2), np.float64)
        else:
            command = control_law(mids[:, 1], w, alpha=cfg.alpha, beta=cfg.beta,
                                  max_v=cfg.max_v, max_w=cfg.max_w)  # fmt: skip
            mask[row:] = region.mask
            contour = region.contour + np.array([0, row], np.int32)
            mids = mids + np.array([row, 0.0])
        return PathResult(
            command=command, status=status, timings_ms={},
            info={"n_segments": int(n_labels), "n_models": int(path.kept.sum()),
                  "kept_coverage": path.kept_coverage, "segmenter": self.segmenter,
                  "reason": reason},
            horizon_row=row, mask=mask, contour=contour, midpoints=mids,
            roi=(roi[0] + row, roi[1], roi[2] + row, roi[3]), frame=frame,
            max_v=cfg.max_v, max_w=cfg.max_w,
        )  # fmt: skip

    def _status(self, path: PathModel, found: bool, n_mid: int, crop_rows: int) -> tuple[str, str]:
        """Return ``(status, reason)`` for one frame."""
        cfg = self.config.control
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


def _classes(models: SegmentModels, rgb: np.ndarray, memory: _Memory | None) -> _Classes:
    """Return this frame's kept models, then (video) the previous frame's.

    A one-frame change of what the ROI holds cannot replace the path model at once.
    """
    if memory is None or not len(models) or not len(memory.models):
        return _Classes(len(models), models.mean, models.cov, rgb)
    return _Classes(
        len(models),
        np.concatenate([models.mean, memory.models.mean]),
        np.concatenate([models.cov, memory.models.cov]),
        np.concatenate([rgb, memory.rgb]),
    )
