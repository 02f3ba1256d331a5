"""Warp perception kernels for exanav, one source for CUDA and CPU.

Public wrappers validate their inputs and take numpy arrays (or Warp device arrays, in
the ``*_device`` variants used by the pipeline). Names are imported lazily so that
importing :mod:`kernels` does not compile anything.
"""

from __future__ import annotations

import importlib
from typing import Any

from exanav.kernels.device import cuda_available, init, is_cuda, resolve_device

# public name -> module that defines it
_LAZY = {
    "rgb_to_hsv": "exanav.kernels.color",
    "rgb_to_grey": "exanav.kernels.color",
    "rgb_to_hsv_device": "exanav.kernels.color",
    "rgb_to_grey_device": "exanav.kernels.color",
    "median_blur": "exanav.kernels.filters",
    "sobel_y": "exanav.kernels.filters",
    "erode3x3": "exanav.kernels.filters",
    "otsu_threshold": "exanav.kernels.filters",
    "median_blur_device": "exanav.kernels.filters",
    "sobel_y_device": "exanav.kernels.filters",
    "erode3x3_device": "exanav.kernels.filters",
    "otsu_threshold_device": "exanav.kernels.filters",
    "detect_horizon": "exanav.kernels.horizon",
    "HorizonResult": "exanav.kernels.horizon",
    "detect_horizon_device": "exanav.kernels.horizon",
    "stripe_bounds": "exanav.kernels.horizon",
    "horizon_row_counts_launch": "exanav.kernels.horizon",
    "horizon_from_row_counts": "exanav.kernels.horizon",
    "quickshift": "exanav.kernels._quickshift",
    "quickshift_device": "exanav.kernels._quickshift",
    "quickshift_launch": "exanav.kernels._quickshift",
    "knn2_hamming": "exanav.kernels.hamming",
    "segment_stats": "exanav.kernels.stats",
    "SegmentStats": "exanav.kernels.stats",
    "segment_stats_device": "exanav.kernels.stats",
    "segment_stats_launch": "exanav.kernels.stats",
    "segment_stats_counted_launch": "exanav.kernels.stats",
    "StatsBuffers": "exanav.kernels.stats",
    "lookup_labels_launch": "exanav.kernels.stats",
    "row_flag_counts_launch": "exanav.kernels.stats",
}

__all__ = ["cuda_available", "init", "is_cuda", "resolve_device", *sorted(_LAZY)]


def __getattr__(name: str) -> Any:
    module = _LAZY.get(name)
    if module is None:
        raise AttributeError(f"module 'exanav.kernels' has no attribute {name!r}")
    return getattr(importlib.import_module(module), name)
