"""ROI model merging (section 4.6.2) as one native launch: the follower's fast path.

:func:`merge_roi_segments_native` returns what
:func:`pipeline.path_following.model.merge_roi_segments` returns, computed by a
single-thread Warp kernel on the host CPU (``_merge_kernels.merge_roi_models``). The
NumPy version spends most of its time in per-call overheads on tables of a few tens of
models (about 0.5 ms per frame on the H100 machine's host, a third of the 1.5 ms frame
budget); the kernel does the same rounds, in the same order, in compiled code. It runs
on the CPU whatever the follower's device: the ROI tables are small and on the host.

Equal to the NumPy version up to float ties: the distances are the closed form of
:func:`~.distance.pairwise_closed_form` (~1e-12 relative of the ``eigh`` reference).
"""

from __future__ import annotations

import threading

import numpy as np
import warp as wp

from kernels.device import init
from pipeline.path_following import _merge_kernels as _k
from pipeline.path_following.model import SegmentModels, check_floor

__all__ = ["merge_roi_segments_native"]


#: Entries of the kernel's ``params`` array: n_in, floor (3), min_sat, threshold.
N_PARAMS = 6


class _Scratch:
    """Host buffers of the kernel for up to ``capacity`` input models."""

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
        self.params, self.params_np = arr((N_PARAMS,), wp.float64)
        # Every argument is an array: one recorded launch replays without packing its
        # arguments again (about half the launch's host cost).
        self.launch = wp.launch(
            _k.merge_roi_models,
            dim=1,
            inputs=[self.packed, self.count, self.roi, self.params, self.dist, self.order,
                    self.order_tmp, self.cand_best, self.cand_lo, self.cand_hi, self.used,
                    self.left, self.right, self.n_out],
            device="cpu",
            record_cmd=True,
        )  # fmt: skip


_lock = threading.Lock()
_scratch: _Scratch | None = None


def _get_scratch(n: int) -> _Scratch:
    global _scratch
    if _scratch is None or _scratch.capacity < n:
        _scratch = _Scratch(max(64, 1 << (n - 1).bit_length()))
    return _scratch


def merge_roi_segments_native(
    models: SegmentModels,
    floor: tuple[float, float, float],
    *,
    threshold: float = 1.0,
    min_saturation_for_hue: float = 0.0,
    labels: np.ndarray | None = None,
) -> tuple[SegmentModels, list[np.ndarray]]:
    """Merge similar segments pairwise until none merge (see :func:`.model.merge_roi_segments`).

    Parameters
    ----------
    models, floor, threshold, min_saturation_for_hue, labels
        As in :func:`pipeline.path_following.model.merge_roi_segments`.

    Returns
    -------
    merged : SegmentModels
    groups : list of ndarray
        Labels merged into each merged model, in the NumPy version's order.
    """
    init()
    t = check_floor(floor)
    k = len(models)
    labs = np.arange(k) if labels is None else np.asarray(labels).reshape(-1)
    if labs.shape[0] != k:
        raise ValueError(f"labels has {labs.shape[0]} entries for {k} models")
    if k == 0:
        return models, []
    with _lock:
        s = _get_scratch(k)
        s.packed_np[:k, :3] = models.mean
        s.packed_np[:k, 3:] = np.reshape(models.cov, (k, 9))
        s.count_np[:k] = models.count
        s.roi_np[:k] = models.roi_count
        s.params_np[:] = (k, *t, min_saturation_for_hue, threshold)
        s.launch.launch()
        n = int(s.n_out_np[0])
        slots = s.order_np[:n].copy()
        left, right = s.left_np.copy(), s.right_np.copy()
        merged = SegmentModels(
            s.count_np[slots].copy(),
            s.packed_np[slots, :3].copy(),
            s.packed_np[slots, 3:].reshape(n, 3, 3).copy(),
            s.roi_np[slots].copy(),
        )
    groups = []
    for slot in slots.tolist():
        out: list[int] = []
        stack = [slot]
        while stack:  # left subtree's labels first, as the NumPy version concatenates
            x = stack.pop()
            if left[x] < 0:
                out.append(int(labs[x]))
            else:
                stack.append(int(right[x]))
                stack.append(int(left[x]))
        groups.append(np.asarray(out, dtype=labs.dtype))
    return merged, groups
