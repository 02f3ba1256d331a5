"""Per-segment features and a classifier trained on every frame (thesis 4.6, self-supervised).

The thesis learns the path's appearance from the ROI in front of the robot (4.6). This
module goes one step further on the same idea: every frame, the segments of the ROI's
path model are positive examples, segments far from the ROI on the crop's side borders
are negative examples, and a small logistic regression over richer per-segment features
than the HSV Gaussian, trained on those examples, decides every segment.

Features of each segment (columns of the (K, 13) float64 table, :data:`FEATURE_NAMES`):

===== ============== =======================================================================
col   name           value
===== ============== =======================================================================
0, 1  chroma_r, _g   ``R / (R + G + B)``, ``G / (R + G + B)`` of the summed colour: the same
                     under a shadow that scales all three channels
2     intensity      mean ``(R + G + B) / 765``
3     saturation     ``(max - min) / max`` of the mean colour
4     texture        mean ``|dI/dcol| + |dI/drow|`` of ``I = R + G + B`` (central
                     differences, clamped at the borders) over ``mean I + 24``
5     row            centroid row / (crop rows - 1): 0 at the crop's top, 1 at its bottom
6     roi_offset     ``|centroid col - ROI centre col| / (W / 2)``
7     area           pixels / crop pixels
8     aspect         ``log(bbox width / bbox height)``
9     fill           pixels / bbox area
10    count          pixels (not a feature)
11    border         1 if the bbox touches the left or right border (not a feature)
12    top            1 if the bbox touches the crop's top row (not a feature)
===== ============== =======================================================================

Training (:func:`online_classify`, :class:`OnlineBuffers`): ``target`` is 1 for the
positives given by the caller, 0 for the negatives (not positive, centroid row above
``negative_rows`` of the crop, bbox on the left or right border), -1 otherwise. Each class
weighs 1 in total; the features are standardised by the class-balanced training set;
``iterations`` Newton steps from zero fit a logistic regression with a ridge penalty
``ridge / 2 * |w|^2``. A segment is path when it is a positive or its probability exceeds
``threshold``; without positives or negatives only the positives are path.

Determinism: the per-pixel sums are integer atomics (and integer min/max), exact in every
order; the features and decisions are one thread per segment; each sum of the training
is one thread walking the segments in label order. The same inputs give the same table, model and
decisions on the CPU and CUDA up to the last bits of ``exp``/``log``/``sqrt``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import warp as wp

from exanav.kernels import _segment_features_kernels as _k
from exanav.kernels import stats
from exanav.kernels._image_checks import check_device_array
from exanav.kernels.device import init, resolve_device

__all__ = [
    "FEATURE_NAMES",
    "N_COLUMNS",
    "N_MODEL",
    "OnlineBuffers",
    "OnlineResult",
    "online_classify",
]

#: Names of the feature columns 0..9 of the table.
FEATURE_NAMES = ("chroma_r", "chroma_g", "intensity", "saturation", "texture", "row",
                 "roi_offset", "area", "aspect", "fill")  # fmt: skip
#: Columns of the feature table (features, then count, border and top flags).
N_COLUMNS = _k.N_COLUMNS
#: Length of a model: bias, weights, standardisation means and scales (one per feature).
N_MODEL = _k.N_MODEL
#: Columns walked by one thread of the sums kernel (results do not depend on it).
RUN_CHUNK_CPU = 64
RUN_CHUNK_CUDA = 8
#: Largest per-pixel gradient (two differences of 0..765) of the int32 sums.
_MAX_GRADIENT = 2 * 765


def _check_use(use: object) -> tuple[int, ...]:
    flags = tuple(int(bool(u)) for u in np.asarray(use).reshape(-1))
    if len(flags) != _k.N_FEATURES or not any(flags):
        raise ValueError(
            f"use={use!r} must be {_k.N_FEATURES} feature flags ({', '.join(FEATURE_NAMES)}) "
            "with at least one set"
        )
    return flags


def _check_knobs(ridge: float, iterations: int, negative_rows: float, threshold: float) -> None:
    if not ridge > 0:
        raise ValueError(f"ridge={ridge} must be > 0 (it keeps separable training sets finite)")
    if isinstance(iterations, bool) or not isinstance(iterations, int | np.integer) or not (
        1 <= iterations <= 50
    ):
        raise ValueError(f"iterations={iterations!r} must be an int in 1..50 (Newton steps)")
    if not 0.0 < negative_rows <= 1.0:
        raise ValueError(f"negative_rows={negative_rows} must be a fraction of the crop in (0, 1]")
    if not 0.0 < threshold < 1.0:
        raise ValueError(f"threshold={threshold} must be a probability in (0, 1)")


class OnlineBuffers:
    """Staging and device buffers of the online classification of one crop size.

    Parameters
    ----------
    device : str or warp Device
        Where the kernels run.
    segments : int
        Most labels K it handles.
    pinned : bool
        Pinned host staging buffers (CUDA: asynchronous copies inside a graph).

    Notes
    -----
    :meth:`stage` writes a frame's positives and knobs into host buffers; :meth:`launch`
    uploads them and runs every kernel without waiting, so a CUDA graph can record it.
    After the device has finished, :attr:`counts_view` holds (positives, negatives).
    """

    def __init__(self, device: object, *, segments: int, pinned: bool = False) -> None:
        init()
        if isinstance(segments, bool) or not isinstance(segments, int | np.integer) or not (
            1 <= segments <= stats.MAX_LABELS
        ):
            raise ValueError(f"segments={segments!r} must be an int in 1..{stats.MAX_LABELS}")
        self.device = wp.get_device(device)
        self.segments = int(segments)
        dev, c = self.device, self.segments

        def host(shape: tuple[int, ...], dtype: object) -> tuple[wp.array, np.ndarray]:
            a = wp.zeros(shape, dtype=dtype, device="cpu", pinned=pinned)
            return a, a.numpy()

        self.params_host, self.params_view = host((1,), _k.OnlineParams)
        self.target_host, self.target_view = host((c,), wp.int32)
        self.counts_host, self.counts_view = host((2,), wp.int32)
        self.params = wp.zeros(1, dtype=_k.OnlineParams, device=dev)
        self.target = wp.zeros(c, dtype=wp.int32, device=dev)
        self.sums = wp.zeros((c, _k.N_SUMS), dtype=wp.int32, device=dev)
        self.table = wp.zeros((c, _k.N_COLUMNS), dtype=wp.float64, device=dev)
        n_par = _k.N_FEATURES + 1
        self.hess = wp.zeros((n_par, n_par), dtype=wp.float64, device=dev)
        self.grad = wp.zeros(n_par, dtype=wp.float64, device=dev)
        self.masses = wp.zeros(4, dtype=wp.float64, device=dev)
        self.terms = wp.zeros((c, n_par + 2), dtype=wp.float64, device=dev)
        self.iterations = 1
        self.model = wp.zeros(_k.N_MODEL, dtype=wp.float64, device=dev)
        self.counts = wp.zeros(2, dtype=wp.int32, device=dev)
        self.prob = wp.zeros(c, dtype=wp.float64, device=dev)
        self.decided = wp.zeros(c, dtype=wp.uint8, device=dev)
        self.no_exclude = wp.zeros(c, dtype=wp.uint8, device=dev)

    def stage(
        self,
        n_labels: int,
        positives: np.ndarray,
        *,
        ridge: float,
        iterations: int,
        negative_rows: float,
        threshold: float,
        use: object,
        pixel_weights: bool = False,
    ) -> None:
        """Write one frame's positives and knobs into the host staging buffers.

        Parameters
        ----------
        n_labels : int
            K of the frame.
        positives : ndarray of int
            Labels of the positive segments (the ROI's path model), in ``0..K-1``.
        ridge, iterations, negative_rows, threshold
            See the module notes.
        use : sequence of 10 bool
            Which features take part (:data:`FEATURE_NAMES` order).
        pixel_weights : bool
            Weigh the segments of a class by their pixels (False: equally).
        """
        flags = _check_use(use)
        _check_knobs(ridge, iterations, negative_rows, threshold)
        k = int(n_labels)
        if not 1 <= k <= self.segments:
            raise ValueError(f"n_labels={k} must be in 1..{self.segments}")
        pos = np.asarray(positives, dtype=np.int64).reshape(-1)
        if pos.size and (pos.min() < 0 or pos.max() >= k):
            raise ValueError(
                f"positives must be labels in 0..{k - 1}; got {pos.min()}..{pos.max()}"
            )
        self.target_view[:k] = -1
        self.target_view[pos] = 1
        view = self.params_view
        view["ridge"][0] = ridge
        view["iterations"][0] = iterations
        self.iterations = int(iterations)
        view["negative_rows"][0] = negative_rows
        view["threshold"][0] = threshold
        view["pixel_weights"][0] = int(bool(pixel_weights))
        view["use"][0] = flags

    def launch(
        self,
        rgb: wp.array,
        labels: wp.array,
        n_labels: wp.array,
        mask: wp.array,
        *,
        roi_col: float,
        dim: int,
        exclude: wp.array | None = None,
    ) -> None:
        """Upload the staged inputs, compute the features, train, decide, paint ``mask``.

        Parameters
        ----------
        rgb : wp.array3d of shape (H, W, 3), uint8
            The (blurred) crop the labels segment.
        labels : wp.array2d of shape (H, W), int32
            Its labels.
        n_labels : wp.array of shape (1,), int32
            K on the device (rows ``>= K`` are skipped).
        mask : wp.array2d of shape (H, W), uint8
            Out: 1 on path segments.
        roi_col : float
            Column of the ROI's centre [px] (the ``roi_offset`` feature).
        dim : int
            Threads of the per-segment kernels: K when known on the host, else the capacity.
        exclude : wp.array of shape (>= K,), uint8, optional
            Segments never taken as negatives where != 0 (None: none excluded).
        """
        dev = self.device
        h, w = _check_pair(rgb, labels)
        if not 0 < dim <= self.segments:
            raise ValueError(f"dim={dim} must be in 1..{self.segments}")
        if exclude is None:
            exclude = self.no_exclude
        elif (not isinstance(exclude, wp.array) or exclude.dtype != wp.uint8
              or exclude.shape[0] < dim or exclude.device != dev):  # fmt: skip
            raise ValueError(f"exclude must be a uint8 warp array of >= {dim} values on {dev}")
        wp.copy(self.params, self.params_host)
        wp.copy(self.target, self.target_host, count=dim)
        chunk = RUN_CHUNK_CUDA if dev.is_cuda else RUN_CHUNK_CPU
        wp.launch(_k.reset_sums, dim=dim, inputs=[], outputs=[self.sums], device=dev)
        wp.launch(_k.feature_sums, dim=(h, -(-w // chunk)), inputs=[rgb, labels, n_labels, chunk],
                  outputs=[self.sums], device=dev)  # fmt: skip
        wp.launch(_k.finalize_features, dim=dim,
                  inputs=[self.sums, n_labels, float(roi_col), h, w], outputs=[self.table],
                  device=dev)  # fmt: skip
        wp.launch(_k.label_negatives, dim=dim,
                  inputs=[self.table, n_labels, self.params, exclude], outputs=[self.target],
                  device=dev)  # fmt: skip
        self._train(n_labels, dim)
        wp.launch(_k.decide_online, dim=dim,
                  inputs=[self.table, self.target, n_labels, self.params, self.model,
                          self.counts], outputs=[self.prob, self.decided], device=dev)  # fmt: skip
        stats.lookup_labels_launch(labels, self.decided, out=mask)
        wp.copy(self.counts_host, self.counts)

    def _train(self, n_labels: wp.array, dim: int) -> None:
        """Fit the ridge-regularised logistic regression on the labelled segments.

        Each class weighs 1 in total (its segments equally, or by their pixels), the
        features are standardised by the weighted mean and standard deviation of the
        training set, and :attr:`iterations` Newton steps from zero minimise the weighted
        log-loss plus ``ridge / 2 * |w|^2`` (the bias is not shrunk), each solved by
        Cholesky. Every sum runs over the segments in their order (one thread per sum),
        so the model is the same on every device. Without positives or negatives the
        model is all zeros but for unit scales.
        """
        dev, n_par = self.device, _k.N_FEATURES + 1
        base = [self.table, self.target, n_labels, self.params]
        wp.launch(_k.train_masses, dim=4, inputs=base, outputs=[self.masses, self.counts],
                  device=dev)  # fmt: skip
        wp.launch(_k.train_standardise, dim=_k.N_FEATURES, inputs=[*base, self.masses],
                  outputs=[self.model], device=dev)  # fmt: skip
        for _ in range(self.iterations):
            wp.launch(_k.train_terms, dim=dim, inputs=[*base, self.masses, self.model],
                      outputs=[self.terms], device=dev)  # fmt: skip
            wp.launch(_k.train_sums, dim=n_par + n_par * (n_par + 1) // 2,
                      inputs=[self.target, n_labels, self.masses, self.terms],
                      outputs=[self.hess, self.grad], device=dev)  # fmt: skip
            wp.launch(_k.train_step, dim=1,
                      inputs=[self.params, self.masses, self.model, self.hess, self.grad],
                      device=dev)  # fmt: skip


def _check_pair(rgb: wp.array, labels: wp.array) -> tuple[int, int]:
    check_device_array(rgb, "rgb", 3, (wp.uint8,), channels=3)
    check_device_array(labels, "labels", 2, (wp.int32,))
    h, w = (int(s) for s in labels.shape)
    if tuple(rgb.shape[:2]) != (h, w):
        raise ValueError(f"labels {tuple(labels.shape)} and rgb {tuple(rgb.shape)} must cover "
                         "the same (H, W) pixels")  # fmt: skip
    if rgb.device != labels.device:
        raise ValueError(f"labels is on {labels.device} but rgb on {rgb.device}; use one device")
    if max(h, w, _MAX_GRADIENT) * h * w > 2**31 - 1:
        raise ValueError(f"a {h}x{w} crop overflows the int32 sums; use at most ~1.4 Mpx")
    return h, w


@dataclass(frozen=True)
class OnlineResult:
    """Everything :func:`online_classify` computed (host arrays).

    Attributes
    ----------
    table : ndarray of shape (K, 13), float64
        Features and bookkeeping columns (module notes).
    target : ndarray of shape (K,), int32
        1 positive, 0 negative, -1 not in the training set.
    model : ndarray of shape (31,), float64
        Bias, 10 weights, 10 standardisation means, 10 scales.
    counts : tuple of 2 int
        Positives and negatives.
    prob : ndarray of shape (K,), float64
        Path probability (0 without a trained model).
    decided : ndarray of shape (K,), uint8
        1 for path segments.
    mask : ndarray of shape (H, W), uint8
        ``decided`` painted through the labels.
    """

    table: np.ndarray
    target: np.ndarray
    model: np.ndarray
    counts: tuple[int, int]
    prob: np.ndarray
    decided: np.ndarray
    mask: np.ndarray


def online_classify(
    rgb: np.ndarray,
    labels: np.ndarray,
    positives: np.ndarray,
    *,
    roi_col: float,
    ridge: float = 1.0,
    iterations: int = 8,
    negative_rows: float = 0.5,
    threshold: float = 0.5,
    use: object = (True,) * 10,
    pixel_weights: bool = False,
    exclude: np.ndarray | None = None,
    device: str | None = None,
) -> OnlineResult:
    """Compute the features of every segment, train on the frame, decide every segment.

    Parameters
    ----------
    rgb : ndarray of shape (H, W, 3), uint8
        The crop (the follower passes its median-blurred crop).
    labels : ndarray of shape (H, W), int
        Contiguous segment labels 0..K-1.
    positives : ndarray of int
        Labels of the positive segments.
    roi_col : float
        Column of the ROI's centre [px].
    ridge, iterations, negative_rows, threshold, use, pixel_weights
        See the module notes and :meth:`OnlineBuffers.stage`; ``use`` flags the features
        of :data:`FEATURE_NAMES`.
    exclude : ndarray of shape (K,), bool, optional
        Segments never taken as negatives.
    device : str, optional
        Warp device (default: :func:`exanav.kernels.device.resolve_device`).

    Returns
    -------
    OnlineResult
    """
    init()
    img = np.ascontiguousarray(rgb)
    if img.ndim != 3 or img.shape[2] != 3 or img.dtype != np.uint8:
        raise ValueError(f"rgb must be (H, W, 3) uint8; got {img.shape} {img.dtype}")
    lab = np.asarray(labels)
    if lab.shape != img.shape[:2] or not np.issubdtype(lab.dtype, np.integer):
        raise ValueError(f"labels must be (H, W) integers of the rgb's {img.shape[:2]}; got "
                         f"{lab.shape} {lab.dtype}")  # fmt: skip
    if lab.size == 0 or lab.min() < 0:
        raise ValueError("labels must be non-empty, contiguous labels 0..K-1")
    k = int(lab.max()) + 1
    dev = resolve_device(device)
    with wp.ScopedDevice(dev):
        buffers = OnlineBuffers(dev, segments=k)
        buffers.stage(k, positives, ridge=ridge, iterations=iterations,
                      negative_rows=negative_rows, threshold=threshold, use=use,
                      pixel_weights=pixel_weights)  # fmt: skip
        excl = None
        if exclude is not None:
            flags = np.asarray(exclude).reshape(-1)
            if flags.shape != (k,):
                raise ValueError(f"exclude must hold one flag per label ({k}); got {flags.shape}")
            excl = wp.array(flags.astype(np.uint8), dtype=wp.uint8, device=dev)
        rgb_dev = wp.array(img, dtype=wp.uint8, device=dev)
        lab_dev = wp.array(np.ascontiguousarray(lab, dtype=np.int32), dtype=wp.int32, device=dev)
        n_dev = wp.array([k], dtype=wp.int32, device=dev)
        mask = wp.zeros(lab.shape, dtype=wp.uint8, device=dev)
        buffers.launch(rgb_dev, lab_dev, n_dev, mask, roi_col=roi_col, dim=k, exclude=excl)
        wp.synchronize_device(dev)
        counts = buffers.counts_view
        return OnlineResult(
            table=buffers.table.numpy()[:k].copy(), target=buffers.target.numpy()[:k].copy(),
            model=buffers.model.numpy().copy(), counts=(int(counts[0]), int(counts[1])),
            prob=buffers.prob.numpy()[:k].copy(), decided=buffers.decided.numpy()[:k].copy(),
            mask=mask.numpy(),
        )  # fmt: skip
