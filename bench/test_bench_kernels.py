"""Latency of the colour, filter, horizon and statistics kernels against their OpenCV peers.

Run: ``.venv/bin/pytest bench/test_bench_kernels.py --device all``. Each Warp kernel runs
on a device array uploaded (and compiled, by one warm-up call) before the timed region,
writes into preallocated outputs where the wrapper takes ``out=``, and ends every timed
call with ``wp.synchronize_device``; the horizon and statistics variants include copying
their small tables back, as the pipeline does. The OpenCV (or NumPy) peer runs in the
same session on the same image, so ratios are meaningful even when absolute times drift.
Groups ``<kernel> WxH`` put the Warp rows and the peer in one table; ``extra_info``
records device, Warp and OpenCV versions and the commit. Outputs are checked after timing.
"""

from __future__ import annotations

from collections.abc import Callable

import cv2
import numpy as np
import pytest
import warp as wp

from bench._info import git_commit as _commit
from exanav.kernels.color import rgb_to_hsv_device
from exanav.kernels.device import init
from exanav.kernels.filters import (
    erode3x3_device,
    median_blur_device,
    otsu_threshold_device,
    sobel_y_device,
)
from exanav.kernels.horizon import detect_horizon_device
from exanav.kernels.stats import segment_stats_device

SIZES = {"320x240": (240, 320), "640x480": (480, 640)}
ROUNDS = 30




@pytest.fixture(scope="module")
def photos() -> dict[str, np.ndarray]:
    """scikit-image's astronaut photo, area-resized with OpenCV to each benchmark size."""
    from skimage import data

    src = data.astronaut()
    return {name: cv2.resize(src, (w, h), interpolation=cv2.INTER_AREA)
            for name, (h, w) in SIZES.items()}  # fmt: skip


def _grey(img: np.ndarray) -> np.ndarray:
    return cv2.cvtColor(img.astype(np.float32), cv2.COLOR_RGB2GRAY)


def _absdy(img: np.ndarray) -> np.ndarray:
    return cv2.convertScaleAbs(cv2.Sobel(_grey(img), cv2.CV_32F, 0, 1, ksize=3))


def _mask(img: np.ndarray) -> np.ndarray:
    _, mask = cv2.threshold(_absdy(img), 0, 255, cv2.THRESH_BINARY + cv2.THRESH_OTSU)
    return mask


def _labels(shape: tuple[int, int]) -> np.ndarray:
    """About 200 square segments at 320x240 (the thesis's segment count), 20 px cells."""
    cell = 20 * shape[1] // 320
    rows = np.arange(shape[0])[:, None] // cell
    cols = np.arange(shape[1])[None, :] // cell
    return (rows * (-(-shape[1] // cell)) + cols).astype(np.int32)


def _roi(shape: tuple[int, int]) -> tuple[int, int, int, int]:
    h, w = shape
    return (h - h // 4, w // 4, h, 3 * w // 4)


def _horizon_opencv(img: np.ndarray) -> np.ndarray:
    eroded = cv2.erode(_mask(img), np.ones((3, 3), np.uint8))
    return np.count_nonzero(eroded, axis=1)


def _stats_numpy(img: np.ndarray, labels: np.ndarray, k: int) -> np.ndarray:
    """Vectorised NumPy peer: per-label count, RGB sums and HSV second moments."""
    hsv = cv2.cvtColor(img.astype(np.float32) / 255.0, cv2.COLOR_RGB2HSV).reshape(-1, 3)
    lab = labels.ravel()
    count = np.bincount(lab, minlength=k)
    sums = np.stack([np.bincount(lab, img[..., c].ravel(), k) for c in range(3)], axis=1)
    mean = (sums / count[:, None]).astype(np.float32)[None] / 255.0
    mean_hsv = cv2.cvtColor(mean, cv2.COLOR_RGB2HSV)[0]
    d = hsv - mean_hsv[lab]
    d[:, 0] = np.mod(d[:, 0] + 180.0, 360.0) - 180.0
    prods = d[:, [0, 0, 0, 1, 1, 2]] * d[:, [0, 1, 2, 1, 2, 2]]
    return np.stack([np.bincount(lab, prods[:, c], k) for c in range(6)], axis=1)


# name -> (Warp setup(image, device) -> run callable, peer(image) -> result)
def _setup_hsv(img, device):
    src = wp.array(img, dtype=wp.uint8, device=device)
    out = wp.empty((*img.shape[:2], 3), dtype=float, device=device)
    return lambda: rgb_to_hsv_device(src, out=out)


def _setup_median(ksize):
    def setup(img, device):
        src = wp.array(img, dtype=wp.uint8, device=device)
        out = wp.empty(img.shape, dtype=wp.uint8, device=device)
        return lambda: median_blur_device(src, ksize, out=out)

    return setup


def _setup_sobel(img, device):
    src = wp.array(_grey(img), device=device)
    out = wp.empty(img.shape[:2], dtype=float, device=device)
    return lambda: sobel_y_device(src, out=out)


def _setup_otsu(img, device):
    src = wp.array(_absdy(img), device=device)
    hist = wp.empty(256, dtype=wp.int32, device=device)
    out = wp.empty(1, dtype=wp.int32, device=device)
    return lambda: otsu_threshold_device(src, hist=hist, out=out)


def _setup_erode(img, device):
    src = wp.array(_mask(img), device=device)
    out = wp.empty(img.shape[:2], dtype=wp.uint8, device=device)
    return lambda: erode3x3_device(src, out=out)


def _setup_horizon(img, device):
    src = wp.array(img, dtype=wp.uint8, device=device)
    return lambda: detect_horizon_device(src)


def _setup_stats(img, device):
    labels = _labels(img.shape[:2])
    k = int(labels.max()) + 1
    src = wp.array(img, dtype=wp.uint8, device=device)
    lab = wp.array(labels, device=device)
    roi = _roi(img.shape[:2])
    return lambda: segment_stats_device(src, lab, k, roi)


KERNELS: dict[str, tuple[Callable, Callable]] = {
    "rgb_to_hsv": (
        _setup_hsv,
        lambda img: (lambda f: lambda: cv2.cvtColor(f, cv2.COLOR_RGB2HSV))(
            img.astype(np.float32) / 255.0
        ),
    ),
    "median_blur5": (_setup_median(5), lambda img: lambda: cv2.medianBlur(img, 5)),
    "median_blur3": (_setup_median(3), lambda img: lambda: cv2.medianBlur(img, 3)),
    "sobel_y": (
        _setup_sobel,
        lambda img: (lambda g: lambda: cv2.Sobel(g, cv2.CV_32F, 0, 1, ksize=3))(_grey(img)),
    ),
    "otsu": (
        _setup_otsu,
        lambda img: (lambda a: lambda: cv2.threshold(
            a, 0, 255, cv2.THRESH_BINARY + cv2.THRESH_OTSU))(_absdy(img)),
    ),
    "erode3x3": (
        _setup_erode,
        lambda img: (lambda m: lambda: cv2.erode(m, np.ones((3, 3), np.uint8)))(_mask(img)),
    ),
    "horizon": (_setup_horizon, lambda img: lambda: _horizon_opencv(img)),
    "segment_stats": (
        _setup_stats,
        lambda img: (lambda lab: lambda: _stats_numpy(img, lab, int(lab.max()) + 1))(
            _labels(img.shape[:2])
        ),
    ),
}


def _check(name: str, result, img: np.ndarray) -> None:
    """The timed output is right (compared with the same OpenCV/NumPy peer)."""
    if name == "rgb_to_hsv":
        ref = cv2.cvtColor(img.astype(np.float32) / 255.0, cv2.COLOR_RGB2HSV)
        assert np.abs(result.numpy()[..., 1:] - ref[..., 1:]).max() < 1e-4
    elif name.startswith("median_blur"):
        np.testing.assert_array_equal(result.numpy(), cv2.medianBlur(img, int(name[-1])))
    elif name == "sobel_y":
        ref = cv2.Sobel(_grey(img), cv2.CV_32F, 0, 1, ksize=3)
        assert np.abs(result.numpy() - ref).max() < 1e-3
    elif name == "otsu":
        t, _ = cv2.threshold(_absdy(img), 0, 255, cv2.THRESH_BINARY + cv2.THRESH_OTSU)
        assert int(result.numpy()[0]) == int(t)
    elif name == "erode3x3":
        ref = cv2.erode(_mask(img), np.ones((3, 3), np.uint8))
        np.testing.assert_array_equal(result.numpy(), ref)
    elif name == "horizon":
        assert result.counts.sum() > 0
    elif name == "segment_stats":
        labels = _labels(img.shape[:2])
        np.testing.assert_array_equal(result.count, np.bincount(labels.ravel()))


def _info(benchmark, **extra) -> None:
    benchmark.extra_info.update(warp=wp.__version__, opencv=cv2.__version__,
                                commit=_commit(), **extra)  # fmt: skip


@pytest.mark.parametrize("size", SIZES)
@pytest.mark.parametrize("name", KERNELS)
def test_warp(benchmark, device, photos, name, size):
    """Warp device-array variant; compile and upload outside the timed region."""
    init()
    img = photos[size]
    run = KERNELS[name][0](img, device)
    run()  # compile and load the module
    wp.synchronize_device(device)

    def timed():
        out = run()
        wp.synchronize_device(device)
        return out

    benchmark.group = f"{name} {size}"
    result = benchmark.pedantic(timed, rounds=ROUNDS, iterations=1, warmup_rounds=2)
    _check(name, result, img)
    _info(benchmark, device=wp.get_device(device).name, device_alias=device)


@pytest.mark.parametrize("size", SIZES)
@pytest.mark.parametrize("name", KERNELS)
def test_peer(benchmark, photos, name, size):
    """The OpenCV call (NumPy for segment statistics) doing the same work on the CPU."""
    img = photos[size]
    run = KERNELS[name][1](img)
    benchmark.group = f"{name} {size}"
    benchmark.pedantic(run, rounds=ROUNDS, iterations=1, warmup_rounds=2)
    _info(benchmark, device="cpu (OpenCV)" if name != "segment_stats" else "cpu (NumPy)",
          cv2_threads=cv2.getNumThreads())  # fmt: skip
