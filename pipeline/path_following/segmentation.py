"""Segmentation of the blurred crop below the horizon (thesis 4.5).

Two back ends, both returning contiguous labels ``0..K-1``:

- ``graph``: Felzenszwalb and Huttenlocher's graph-based segmentation (4.5.1) through
  OpenCV ximgproc, with the thesis's threshold t = 140 (4.9.3). Runs on the host.
- ``quickshift``: Quick shift (4.5.2, 4.5.3) through :func:`exanav.kernels.quickshift` on the
  Warp device, labels staying on the device.
"""

from __future__ import annotations

import cv2
import numpy as np

__all__ = ["graph_segment", "resolve_segmenter"]


def resolve_segmenter(segmenter: str, device: str) -> str:
    """Resolve ``"auto"`` to ``"quickshift"`` on CUDA and ``"graph"`` on the CPU."""
    if segmenter == "auto":
        return "quickshift" if device.startswith("cuda") else "graph"
    if segmenter not in ("graph", "quickshift"):
        raise ValueError(f"segmenter={segmenter!r} is not known; use graph, quickshift or auto")
    return segmenter


def graph_segment(
    image: np.ndarray, k: float = 140.0, *, sigma: float = 0.0, min_size: int = 50
) -> tuple[np.ndarray, int]:
    """Segment an RGB image with graph-based segmentation (4.5.1).

    Parameters
    ----------
    image : ndarray of shape (H, W, 3), uint8
        RGB image (the median-blurred crop).
    k : float
        Threshold t of the thesis: larger values give larger segments.
    sigma : float
        Gaussian pre-smoothing inside OpenCV (0: none, the crop is already blurred).
    min_size : int
        Segments smaller than this [px] are merged into a neighbour.

    Returns
    -------
    labels : ndarray of shape (H, W), int32
        Segment of each pixel, ``0..K-1``.
    n_labels : int
        K.
    """
    img = np.asarray(image)
    if img.dtype != np.uint8 or img.ndim != 3 or img.shape[2] != 3:
        raise ValueError(
            f"image has dtype {img.dtype} and shape {img.shape}; pass (H, W, 3) uint8 RGB"
        )
    if not k > 0:
        raise ValueError(f"k={k} must be > 0")
    ximgproc = getattr(cv2, "ximgproc", None)
    if ximgproc is None:
        raise ImportError(
            "segmenter='graph' needs OpenCV's contrib module ximgproc, which this OpenCV "
            f"({cv2.__version__}) lacks; install opencv-contrib-python-headless (and uninstall "
            "opencv-python-headless), or use segmenter='quickshift'"
        )
    seg = ximgproc.segmentation.createGraphSegmentation(
        sigma=float(sigma), k=float(k), min_size=int(min_size)
    )
    labels = seg.processImage(np.ascontiguousarray(img))
    labels = np.ascontiguousarray(labels, dtype=np.int32)
    return labels, int(labels.max()) + 1 if labels.size else 0
