"""The path class of thesis section 4.6.2 on Warp: ROI model merging and segment classification.

Two Gaussians in HSV are similar when (equation 4.3)::

    (mu_1 - mu_2)^T (Sigma_1 + Sigma_2)^-1 (mu_1 - mu_2) <= threshold

with ``Sigma_1 + Sigma_2`` first floored as in equation 4.4: in floor units (``R =
diag(sqrt(T))``, ``R^-1 Sigma R^-1 = V D V^T``) the eigenvalues are raised to at least 1
and the matrix recomposed, so every direction's variance is at least the floor of that
direction, a diagonal ``Sigma`` gets exactly ``max(Sigma_cc, T_c)``, equal floors give the
thesis's eigenvalue clamp, and repeated eigenvalues (one-pixel segments) give a unique
result. The hue difference is taken on the circle and scaled by ``min(1, s_min / s_ref)``
(``s_min`` the smaller saturation of the pair): the hue of a grey segment is noise.
One Warp function computes it (``_classify_kernels.floored_distance``); both kernels
below use it.

- :func:`merge_models`: merge the ROI's segments pairwise, each with its nearest similar
  neighbour, until none merge (one thread on the host CPU: the tables are a few tens of
  rows and already on the host).
- :class:`ClassifyBuffers`: classify every segment of a statistics table against the kept
  path models on the device (eq. 4.3, the shadow match and veto, the blanket test) and
  paint the crop's mask, every per-frame input staged so that the launches record into
  one CUDA graph.
"""

from __future__ import annotations

import itertools
import threading
from dataclasses import dataclass

import numpy as np
import warp as wp

from exanav.kernels import _classify_kernels as _k
from exanav.kernels import stats
from exanav.kernels.device import init

__all__ = ["ClassifyBuffers", "ShadowParams", "check_floor", "merge_models"]

#: Threads per crop row counting a model's matches for the blanket test.
ROW_LANES = 32


def check_floor(floor: object) -> np.ndarray:
    """Return ``floor`` as a float64 (3,) array; raise ValueError unless all > 0."""
    t = np.asarray(floor, dtype=np.float64).reshape(-1)
    if t.shape != (3,) or not np.all(t > 0):
        raise ValueError(f"floor={tuple(t)} must be 3 variances > 0 (H deg^2, S, V)")
    return t


def _set_fields(view: np.ndarray, **fields: object) -> None:
    """Write ``fields`` into element 0 of a host struct array's NumPy view."""
    for name, value in fields.items():
        view[name][0] = value


# -- merging -----------------------------------------------------------------------------
class _MergeScratch:
    """Host buffers of the merging kernel for up to ``capacity`` input models."""

    def __init__(self, capacity: int) -> None:
        s = 2 * capacity
        self.capacity = capacity

        def arr(shape: tuple[int, ...], dtype: type) -> tuple[wp.array, np.ndarray]:
            a = wp.zeros(shape, dtype=dtype, device="cpu")
            return a, a.numpy()

        self.packed, self.packed_np = arr((s, 12), wp.float64)
        self.count, self.count_np = arr((s,), wp.float64)
        self.roi, self.roi_np = arr((s,), wp.float64)
        self.dist, _ = arr((s, s), wp.float64)
        self.order, self.order_np = arr((s,), wp.int32)
        self.order_tmp, _ = arr((s,), wp.int32)
        self.cand_best, _ = arr((s,), wp.float64)
        self.cand_lo, _ = arr((s,), wp.int32)
        self.cand_hi, _ = arr((s,), wp.int32)
        self.used, _ = arr((s,), wp.int32)
        self.left, self.left_np = arr((s,), wp.int32)
        self.right, self.right_np = arr((s,), wp.int32)
        self.n_out, self.n_out_np = arr((2,), wp.int32)
        self.leaves, self.leaves_np = arr((s,), wp.int32)
        self.group_start, self.group_start_np = arr((s + 1,), wp.int32)
        self.params, self.params_np = arr((1,), _k.MergeParams)
        # Every argument is an array: one recorded launch replays without packing its
        # arguments again (about half the launch's host cost).
        self.launch = wp.launch(
            _k.merge_roi_models,
            dim=1,
            inputs=[self.packed, self.count, self.roi, self.params, self.dist, self.order,
                    self.order_tmp, self.cand_best, self.cand_lo, self.cand_hi, self.used,
                    self.left, self.right, self.n_out, self.leaves, self.group_start],
            device="cpu",
            record_cmd=True,
        )  # fmt: skip


_lock = threading.Lock()
_scratch: _MergeScratch | None = None


def _get_scratch(n: int) -> _MergeScratch:
    global _scratch
    if _scratch is None or _scratch.capacity < n:
        _scratch = _MergeScratch(max(64, 1 << (n - 1).bit_length()))
    return _scratch


def merge_models(
    mean: np.ndarray,
    cov: np.ndarray,
    count: np.ndarray,
    roi_count: np.ndarray,
    floor: object,
    *,
    threshold: float = 1.0,
    min_saturation_for_hue: float = 0.0,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, list[np.ndarray]]:
    """Merge similar Gaussians pairwise, each with its nearest neighbour, until none merge.

    Parameters
    ----------
    mean : ndarray of shape (K, 3)
        HSV means (H in degrees).
    cov : ndarray of shape (K, 3, 3)
        HSV covariances.
    count, roi_count : ndarray of shape (K,)
        Pixels of each model, and its pixels inside the ROI.
    floor : sequence of 3 float
        The merging floor ``T`` of equation 4.4 (all > 0).
    threshold : float
        Right-hand side of equation 4.3.
    min_saturation_for_hue : float
        Saturation below which hue differences are scaled down (0: never).

    Returns
    -------
    count, mean, cov, roi_count : ndarray
        The merged models, (N,), (N, 3), (N, 3, 3), (N,).
    groups : list of ndarray of int
        Indices of the input models merged into each.

    Notes
    -----
    In each round every model proposes its nearest similar neighbour (the first minimum);
    candidate pairs are taken by increasing distance, ties on the lower then the higher
    index, each model merging at most once per round ("by pairs", 4.6.2). A merged
    model's weights are its parents' pixel counts; its hue mean is taken on the circle.
    Rounds repeat until no two models are similar. Models that did not merge keep their
    order, the round's new models follow in the order they were merged.
    """
    init()
    t = check_floor(floor)
    k = int(np.shape(count)[0])
    if np.shape(mean) != (k, 3) or np.shape(cov) != (k, 3, 3) or np.shape(roi_count) != (k,):
        raise ValueError(
            f"mean {np.shape(mean)}, cov {np.shape(cov)}, count ({k},) and roi_count "
            f"{np.shape(roi_count)} must be (K, 3), (K, 3, 3), (K,) and (K,)"
        )
    if k == 0:
        return (np.zeros(0), np.zeros((0, 3)), np.zeros((0, 3, 3)), np.zeros(0), [])
    with _lock:
        s = _get_scratch(k)
        s.packed_np[:k, :3] = mean
        s.packed_np[:k, 3:] = np.reshape(cov, (k, 9))
        s.count_np[:k] = count
        s.roi_np[:k] = roi_count
        _set_fields(
            s.params_np, n_in=k, floor=t, min_sat=min_saturation_for_hue, threshold=threshold
        )
        s.launch.launch()
        n = int(s.n_out_np[0])
        slots = s.order_np[:n].copy()
        # Fancy indexing copies: nothing returned shares the scratch buffers.
        merged = (
            s.count_np[slots],
            s.packed_np[slots, :3],
            s.packed_np[slots, 3:].reshape(n, 3, 3),
            s.roi_np[slots],
        )
        leaves = s.leaves_np[:k].astype(np.int64)
        bounds = s.group_start_np[: n + 1].tolist()
    return (*merged, [leaves[a:b] for a, b in itertools.pairwise(bounds)])


# -- classification ------------------------------------------------------------------------
@dataclass(frozen=True)
class ShadowParams:
    """Shadow-tolerant matching by chromaticity ``rgb / (r + g + b)`` (see the kernels).

    Attributes
    ----------
    tolerance : float
        Largest chromaticity distance of a shadow match (> 0).
    min_ratio, max_ratio : float
        Brightness factors (mean ``R + G + B``) of a shadow match, either way
        (``1 <= min_ratio <= max_ratio``); ``min_ratio`` is also the veto's smallest step.
    min_sum : float
        Sides darker than this mean ``R + G + B`` (0..765) never match nor veto.
    min_blue_shift : float or None
        The darker side of a shadow match must be bluer by this much (None: no test).
    veto_shift : float or None
        A brightness step whose darker side is less blue by this much is two materials:
        no eq. 4.3 match, and a blanket of the same surface as another model stays
        (None: no veto).
    """

    tolerance: float
    min_ratio: float
    max_ratio: float
    min_sum: float
    min_blue_shift: float | None
    veto_shift: float | None


class ClassifyBuffers:
    """Staging and device buffers of the classification of one crop size (module notes).

    Parameters
    ----------
    device : str or warp Device
        Where the kernels run.
    segments : int
        Rows of the statistics tables it classifies (the largest K).
    models : int
        Models it holds before :meth:`stage` must grow it (and recorded graphs go stale).
    pinned : bool
        Pinned host staging buffers (CUDA: asynchronous copies inside a graph).
    """

    def __init__(self, device: object, *, segments: int, models: int = 64,
                 pinned: bool = False) -> None:  # fmt: skip
        init()
        self.device = wp.get_device(device)
        self.segments, self.models = int(segments), int(models)
        dev, m = self.device, self.models

        def host(shape: tuple[int, ...], dtype: object) -> tuple[wp.array, np.ndarray]:
            a = wp.zeros(shape, dtype=dtype, device="cpu", pinned=pinned)
            return a, a.numpy()

        self.params_host, self.params_view = host((1,), _k.ClassifyParams)
        self.models_host, self.models_view = host((m, 12), wp.float64)
        self.rgb_host, self.rgb_view = host((m, 3), wp.float64)
        self.n_models_host, self.n_models_view = host((1,), wp.int32)
        self.drop_host, self.drop_view = host((m,), wp.uint8)
        self.params = wp.zeros(1, dtype=_k.ClassifyParams, device=dev)
        self.models_dev = wp.zeros((m, 12), dtype=wp.float64, device=dev)
        self.rgb_dev = wp.zeros((m, 3), dtype=wp.float64, device=dev)
        self.n_models = wp.zeros(1, dtype=wp.int32, device=dev)
        self.flags = wp.zeros((self.segments, m), dtype=wp.uint8, device=dev)
        self.full = wp.zeros(m, dtype=wp.int32, device=dev)
        self.blanket = wp.zeros(m, dtype=wp.uint8, device=dev)
        self.drop = wp.zeros(m, dtype=wp.uint8, device=dev)
        self.decided = wp.zeros(self.segments, dtype=wp.uint8, device=dev)

    def stage(
        self,
        mean: np.ndarray,
        cov: np.ndarray,
        rgb: np.ndarray,
        *,
        floor: object,
        threshold: float,
        min_saturation_for_hue: float,
        shadow: ShadowParams | None = None,
        blanket_rows: float | None = None,
        width_frac: float = 0.95,
    ) -> None:
        """Write one frame's models and parameters into the host staging buffers.

        Parameters
        ----------
        mean, cov, rgb : ndarray of shape (M, 3), (M, 3, 3), (M, 3)
            The path models: HSV mean and covariance, mean RGB (0..255).
        floor, threshold, min_saturation_for_hue
            Equations 4.3 and 4.4 (see :func:`merge_models`).
        shadow : ShadowParams, optional
            Shadow match and veto (None: eq. 4.3 alone).
        blanket_rows : float, optional
            Drop models whose matches cover ``width_frac`` of the width on more than this
            fraction of the rows, unless every model is one (None: keep every model).

        Raises
        ------
        ValueError
            On shapes that disagree, more than :attr:`models` models, or a bad floor.
        """
        m = int(np.shape(mean)[0])
        if np.shape(cov) != (m, 3, 3) or np.shape(rgb) != (m, 3):
            raise ValueError(
                f"mean {np.shape(mean)}, cov {np.shape(cov)} and rgb {np.shape(rgb)} must be "
                f"(M, 3), (M, 3, 3) and (M, 3)"
            )
        if m > self.models:
            raise ValueError(f"{m} models do not fit buffers for {self.models}; allocate more")
        if blanket_rows is not None and not 0.0 <= blanket_rows < 1.0:
            raise ValueError(f"blanket_rows={blanket_rows} must be in [0, 1) or None")
        self.models_view[:m, :3] = mean
        self.models_view[:m, 3:] = np.reshape(cov, (m, 9))
        self.rgb_view[:m] = rgb
        self.n_models_view[0] = m
        on = shadow is not None
        _set_fields(
            self.params_view, floor=check_floor(floor), threshold=threshold,
            min_sat=min_saturation_for_hue, shadow=int(on),
            tolerance=shadow.tolerance if on else 0.0,
            min_ratio=shadow.min_ratio if on else 1.0,
            max_ratio=shadow.max_ratio if on else 1.0,
            min_sum=shadow.min_sum if on else 0.0,
            blue_test=int(on and shadow.min_blue_shift is not None),
            min_blue_shift=(shadow.min_blue_shift or 0.0) if on else 0.0,
            veto=int(on and shadow.veto_shift is not None),
            veto_shift=(shadow.veto_shift or 0.0) if on else 0.0,
            blanket=int(blanket_rows is not None), blanket_rows=blanket_rows or 0.0,
            width_frac=width_frac, same_surface=int(on and shadow.veto_shift is not None),
        )  # fmt: skip

    def launch(
        self, table: wp.array, labels: wp.array, n_labels: wp.array, mask: wp.array, *,
        dim: int, models_dim: int | None = None, lanes: int = ROW_LANES,
    ) -> None:  # fmt: skip
        """Upload the staged inputs, classify ``dim`` table rows, paint ``mask``; no waits.

        Parameters
        ----------
        table : wp.array2d of shape (>= dim, 18), float64
            Segment statistics (:mod:`exanav.kernels.stats`).
        labels : wp.array2d of shape (H, W), int32
            The crop's labels.
        n_labels : wp.array of shape (1,), int32
            K (rows ``>= K`` are skipped).
        mask : wp.array2d of shape (H, W), uint8
            Out: 1 on segments of the path class.
        dim : int
            Threads of the per-segment kernels: K when it is known on the host, the
            capacity when the launches are recorded before K is known.
        models_dim : int, optional
            Models covered by the per-model launches: at least the staged number (the
            staged number when it is known on the host; default :attr:`models`).
        lanes : int
            Threads per crop row of the blanket test's counts (1: one thread reads the
            whole row, the cheapest where launches run one thread after another).

        Notes
        -----
        The models dropped as blankets come back into :attr:`drop_view` (host) once the
        device has finished.
        """
        dev = self.device
        m = self.models if models_dim is None else int(models_dim)
        if not 0 < dim <= min(self.segments, table.shape[0]):
            raise ValueError(f"dim={dim} must be in 1..{min(self.segments, table.shape[0])}")
        if not (0 < m <= self.models and int(self.n_models_view[0]) <= m):
            raise ValueError(f"models_dim={m} must cover the {int(self.n_models_view[0])} "
                             f"staged models and at most {self.models}")  # fmt: skip
        if lanes < 1:
            raise ValueError(f"lanes={lanes} must be >= 1")
        for host, device in (
            (self.params_host, self.params),
            (self.models_host, self.models_dev),
            (self.rgb_host, self.rgb_dev),
            (self.n_models_host, self.n_models),
        ):
            wp.copy(device, host)  # fmt: skip
        wp.launch(_k.pair_flags, dim=dim,
                  inputs=[table, self.models_dev, self.rgb_dev, self.params, n_labels,
                          self.n_models], outputs=[self.flags], device=dev)  # fmt: skip
        rows, width = labels.shape
        lanes = min(width, lanes)
        # Allocated here, so that each recorded graph owns its rows' counts.
        counts = wp.zeros((m, rows), dtype=wp.int32, device=dev)
        wp.launch(_k.row_match_counts, dim=(m, rows, lanes),
                  inputs=[labels, self.flags, n_labels, self.n_models, self.params, lanes],
                  outputs=[counts], device=dev)  # fmt: skip
        self.full.zero_()
        wp.launch(_k.full_row_counts, dim=(m, rows),
                  inputs=[counts, width, self.n_models, self.params],
                  outputs=[self.full], device=dev)  # fmt: skip
        wp.launch(_k.drop_blankets, dim=1,
                  inputs=[self.full, labels.shape[0], self.rgb_dev, self.params, self.n_models,
                          self.blanket], outputs=[self.drop], device=dev)  # fmt: skip
        wp.launch(_k.decide, dim=dim, inputs=[self.flags, self.drop, n_labels, self.n_models],
                  outputs=[self.decided], device=dev)  # fmt: skip
        stats.lookup_labels_launch(labels, self.decided, out=mask)
        wp.copy(self.drop_host, self.drop)
