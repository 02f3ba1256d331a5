"""Independent references, tolerances and test images for the colour, filter, horizon and
statistics kernels (tests/test_color.py, test_filters.py, test_horizon.py, test_stats.py).

The references are plain NumPy or OpenCV, written from the definitions, not from the
kernels' code.
"""

from __future__ import annotations

import functools
from pathlib import Path

import cv2
import numpy as np

from tests.data_sets import data_root

# one table of tolerances (absolute), with the reason for each
TOL = {
    # OpenCV adds FLT_EPSILON to (max - min) and to V before dividing: ~1e-3 degrees at
    # max - min = 1/255, and a relative 3e-5 on S at V = 1/255
    "hue_deg": 5e-3,
    "sat": 1e-4,
    "val": 1e-6,
    # float32 kernel against the float64 NumPy definition
    "hue_deg_exact": 1e-3,
    "sat_exact": 1e-6,
    # float32 sums of 0.299 R + 0.587 G + 0.114 B in [0, 255]
    "grey": 1e-4,
    # float32 sums of six terms of up to 2 * 255
    "sobel": 1e-3,
    # float64 stats against a float64 NumPy reference (relative)
    "stats_rel": 1e-9,
}



def photo_dir() -> Path:
    """The shared ``paths-dev`` photographs (see :mod:`tests.data_sets`)."""
    return data_root() / "paths-dev" / "images"


@functools.cache
def natural_images() -> dict[str, np.ndarray]:
    """Bundled scikit-image photographs (RGB uint8), halved to keep tests fast."""
    from skimage import data

    return {
        "astronaut": np.ascontiguousarray(data.astronaut()[::2, ::2]),
        "coffee": np.ascontiguousarray(data.coffee()[::2, ::2]),
        "chelsea": np.ascontiguousarray(data.chelsea()[::2, ::2]),
    }


@functools.cache
def path_photos() -> dict[str, np.ndarray]:
    """Real path photographs from the shared data set, resized to 320 columns (RGB uint8).

    Empty when the data set is missing: tests take them through the ``photos`` fixture
    (tests/conftest.py), which then skips and names the missing folder.
    """
    out = {}
    for path in sorted(photo_dir().glob("*.png")):
        bgr = cv2.imread(str(path), cv2.IMREAD_COLOR)
        if bgr is None:
            continue
        h, w = bgr.shape[:2]
        small = cv2.resize(bgr, (320, round(h * 320 / w)), interpolation=cv2.INTER_AREA)
        out[path.stem] = np.ascontiguousarray(small[..., ::-1])
    return out


def hsv_reference(rgb: np.ndarray) -> np.ndarray:
    """HSV in float64 from the textbook definition: H degrees [0, 360), S, V in [0, 1].

    ``rgb`` is (..., 3) in [0, 255] (any dtype). Greys have H = S = 0.
    """
    x = np.asarray(rgb, dtype=np.float64) / 255.0
    r, g, b = x[..., 0], x[..., 1], x[..., 2]
    v = x.max(axis=-1)
    d = v - x.min(axis=-1)
    s = np.divide(d, v, out=np.zeros_like(v), where=v > 0)
    safe = np.where(d > 0, d, 1.0)
    h = np.where(
        v == r, 60.0 * (g - b) / safe, np.where(v == g, 120.0 + 60.0 * (b - r) / safe,
                                                240.0 + 60.0 * (r - g) / safe)
    )  # fmt: skip
    h = np.where(d > 0, h, 0.0)
    h = np.where(h < 0, h + 360.0, h)
    h = np.where(h >= 360.0, h - 360.0, h)
    return np.stack([h, s, v], axis=-1)


def wrap_deg(d: np.ndarray) -> np.ndarray:
    """Wrap angles in degrees to (-180, 180]."""
    w = np.mod(np.asarray(d, dtype=np.float64) + 180.0, 360.0) - 180.0
    return np.where(w == -180.0, 180.0, w)


def hue_distance(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Circular distance between hues in degrees, in [0, 180]."""
    return np.abs(wrap_deg(np.asarray(a, np.float64) - np.asarray(b, np.float64)))


def horizon_reference_rows(rgb: np.ndarray) -> np.ndarray:
    """Eroded-foreground pixels per row, by OpenCV calls (thesis section 4.4)."""
    grey = cv2.cvtColor(rgb.astype(np.float32), cv2.COLOR_RGB2GRAY)
    dy = cv2.Sobel(grey, cv2.CV_32F, 0, 1, ksize=3)
    absdy = cv2.convertScaleAbs(dy)
    _, mask = cv2.threshold(absdy, 0, 255, cv2.THRESH_BINARY + cv2.THRESH_OTSU)
    eroded = cv2.erode(mask, np.ones((3, 3), np.uint8))
    return (eroded > 0).sum(axis=1)
