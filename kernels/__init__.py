"""Warp perception kernels for exanav, one source for CUDA and CPU.

Public wrappers validate their inputs and take numpy arrays (or Warp device arrays, in
the ``*_device`` variants used by the pipeline). Names are imported lazily so that
importing :mod:`kernels` does not compile anything.
"""

from __future__ import annotations

import importlib
from typing import Any

from kernels.device import cuda_available, init, is_cuda, resolve_device

# public name -> module that defines it
_LAZY = {
    "rgb_to_hsv": "kernels.color",
    "rgb_to_grey": "kernels.color",
    "rgb_to_hsv_device": "kernels.color",
    "rgb_to_grey_device": "kernels.color",
    "median_blur": "kernels.filters",
    "sobel_y": "kernels.filters",
    "erode3x3": "kernels.filters",
    "otsu_threshold": "kernels.filters",
    "median_blur_device": "kernels.filters",
    "sobel_y_device": "kernels.filters",
    "erode3x3_device": "kernels.filters",
    "otsu_threshold_device": "kernels.filters",
    "detect_horizon": "kernels.horizon",
    "HorizonResult": "kernels.horizon",
    "detect_horizon_device": "kernels.horizon",
    "stripe_bounds": "kernels.horizon",
    "horizon_row_counts_launch": "kernels.horizon",
    "horizon_from_row_counts": "kernels.horizon",
    "quickshift": "kernels._quickshift",
    "quickshift_device": "kernels._quickshift",
    "quickshift_launch": "kernels._quickshift",
    "knn2_hamming": "kernels.hamming",
    "segment_stats": "kernels.stats",
    "SegmentStats": "kernels.stats",
    "segment_stats_device": "kernels.stats",
    "segment_stats_launch": "kernels.stats",
    "segment_stats_counted_launch": "kernels.stats",
    "StatsBuffers": "kernels.stats",
    "lookup_labels_launch": "kernels.stats",
    "row_flag_counts_launch": "kernels.stats",
}

__all__ = ["cuda_available", "init", "is_cuda", "resolve_device", *sorted(_LAZY)]


def __getattr__(name: str) -> Any:
    module = _LAZY.get(name)
    if module is None:
        raise AttributeError(f"module 'kernels' has no attribute {name!r}")
    return getattr(importlib.import_module(module), name)
