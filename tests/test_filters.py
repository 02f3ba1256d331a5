import re
from pathlib import Path

import cv2
import numpy as np
import pytest
import warp as wp

from exanav.kernels import _median_network as net
from exanav.kernels.filters import (
    erode3x3,
    erode3x3_device,
    median_blur,
    median_blur_device,
    otsu_threshold,
    otsu_threshold_device,
    sobel_y,
    sobel_y_device,
)
from tests.kernel_refs import TOL

SHAPES = [(240, 320), (37, 53), (5, 7), (2, 3), (1, 1), (1, 9), (9, 1)]


# --- median blur -------------------------------------------------------------------------


def _input_planes(n: int) -> list[np.ndarray]:
    """Bit-packed 0-1 inputs: bit x of the planes is input vector x (all 2**n, n >= 6)."""
    words = (1 << n) // 64
    low = [0xAAAAAAAAAAAAAAAA, 0xCCCCCCCCCCCCCCCC, 0xF0F0F0F0F0F0F0F0, 0xFF00FF00FF00FF00,
           0xFFFF0000FFFF0000, 0xFFFFFFFF00000000]  # fmt: skip
    q = np.arange(words, dtype=np.uint64)
    planes = []
    for w in range(n):
        if w < 6:
            planes.append(np.full(words, low[w], dtype=np.uint64))
        else:
            bit = (q >> np.uint64(w - 6)) & np.uint64(1)
            planes.append(np.where(bit == 1, ~np.uint64(0), np.uint64(0)).astype(np.uint64))
    return planes


def _count_at_least(planes: list[np.ndarray], m: int) -> np.ndarray:
    """Bit-sliced: for each input vector, is its number of ones >= m?"""
    nbits = max(1, len(planes).bit_length())
    counter = [np.zeros_like(planes[0]) for _ in range(nbits)]
    for x in planes:
        carry = x
        for b in range(nbits):
            counter[b], carry = counter[b] ^ carry, counter[b] & carry
    gt = np.zeros_like(planes[0])
    eq = ~np.zeros_like(planes[0])
    for b in reversed(range(nbits)):
        if (m >> b) & 1:
            eq = eq & counter[b]
        else:
            gt = gt | (eq & counter[b])
    return gt | eq


@pytest.mark.parametrize("n", [9, 25])
def test_median_network_selects_the_median_of_every_binary_input(n):
    # 0-1 principle: a comparator network selects the median of all inputs iff it does
    # so for all 2**n vectors of zeros and ones (checked exhaustively, bit-packed)
    planes = _input_planes(n)
    wires = list(planes)
    for a, b, keep_min, keep_max in net.median_network(n):
        lo, hi = wires[a] & wires[b], wires[a] | wires[b]
        if keep_min:
            wires[a] = lo
        if keep_max:
            wires[b] = hi
    expect = _count_at_least(planes, n // 2 + 1)
    np.testing.assert_array_equal(wires[n // 2], expect)


def test_median_network_counts_and_full_sorting_network_sorts(rng):
    assert len(net.median_network(9)) == 24
    assert len(net.median_network(25)) == 113
    comps = net.batcher_network(25)
    for _ in range(200):
        x = list(rng.integers(0, 10, 25))
        for a, b in comps:
            if x[a] > x[b]:
                x[a], x[b] = x[b], x[a]
        assert x == sorted(x)
    with pytest.raises(ValueError, match="n=4 must be odd"):
        net.median_network(4)


def test_generated_median_block_matches_the_generator():
    source = (Path(net.__file__).parent / "_filters_kernels.py").read_text()
    block = re.search(r"# --- GENERATED.*?---\n(.*)# --- END GENERATED ---", source, re.S)
    assert block is not None
    assert block.group(1).strip() == net.emit_median_func(25).strip()


def test_sorted_column_rule_gives_the_median_of_every_binary_3x3_window():
    # the rule used by the 3x3 kernel, checked on all 512 binary windows (0-1 principle)
    bits = (np.arange(512)[:, None] >> np.arange(9)) & 1
    cols = np.sort(bits.reshape(512, 3, 3), axis=1)  # [window, row, col], columns sorted
    lo, mid, hi = cols[:, 0].max(axis=1), np.median(cols[:, 1], axis=1), cols[:, 2].min(axis=1)
    rule = np.median(np.stack([lo, mid, hi], axis=1), axis=1)
    np.testing.assert_array_equal(rule, np.median(bits, axis=1))


@pytest.mark.parametrize("method", ["network", "histogram"])
@pytest.mark.parametrize("ksize", [3, 5])
@pytest.mark.parametrize("shape", SHAPES)
@pytest.mark.parametrize("channels", [0, 1, 3])
def test_median_matches_opencv_on_random_images(device, rng, ksize, shape, channels, method):
    full = shape if channels == 0 else (*shape, channels)
    img = rng.integers(0, 256, full, dtype=np.uint8)
    out = median_blur(img, ksize, method=method, device=device)
    assert out.dtype == np.uint8 and out.shape == img.shape
    np.testing.assert_array_equal(out, cv2.medianBlur(img, ksize).reshape(img.shape))


@pytest.mark.parametrize("method", ["auto", "network", "histogram"])
@pytest.mark.parametrize("ksize", [3, 5])
def test_median_matches_opencv_on_photos(device, ksize, method, photos):
    for img in photos.values():
        np.testing.assert_array_equal(median_blur(img, ksize, method=method, device=device),
                                      cv2.medianBlur(img, ksize))  # fmt: skip


@pytest.mark.parametrize("method", ["network", "histogram"])
def test_median_of_few_levels_and_constant_images(device, rng, method):
    # many ties: equal values in the network, repeated bins in the histogram
    img = (rng.integers(0, 3, (30, 40, 3)) * 100).astype(np.uint8)
    np.testing.assert_array_equal(median_blur(img, 5, method=method, device=device),
                                  cv2.medianBlur(img, 5))  # fmt: skip
    flat = np.full((8, 8), 77, np.uint8)
    np.testing.assert_array_equal(median_blur(flat, 3, method=method, device=device), flat)
    extremes = np.where(rng.random((20, 20)) > 0.5, 255, 0).astype(np.uint8)
    np.testing.assert_array_equal(median_blur(extremes, 5, method=method, device=device),
                                  cv2.medianBlur(extremes, 5))  # fmt: skip


def test_median_device_variant(device, rng):
    img = rng.integers(0, 256, (20, 24), dtype=np.uint8)
    src = wp.array(img, device=device)
    out = median_blur_device(src, 3)
    assert isinstance(out, wp.array) and out.device == src.device and out.shape == (20, 24)
    np.testing.assert_array_equal(out.numpy(), cv2.medianBlur(img, 3))
    with pytest.raises(ValueError, match="out aliases image_dev"):
        median_blur_device(src, 3, out=src)


@pytest.mark.parametrize("method", ["network", "histogram"])
def test_median_on_strided_device_views(device, rng, method):
    # the pipeline filters the rows below the horizon: a view, not a copy
    img = rng.integers(0, 256, (30, 40, 3), dtype=np.uint8)
    frame = wp.array(img, device=device)
    below = median_blur_device(frame[12:], 5, method=method).numpy()
    np.testing.assert_array_equal(below, cv2.medianBlur(np.ascontiguousarray(img[12:]), 5))
    grey = wp.array(np.ascontiguousarray(img[..., 1]), device=device)[5:, 7:]
    assert not grey.is_contiguous
    np.testing.assert_array_equal(median_blur_device(grey, 3, method=method).numpy(),
                                  cv2.medianBlur(np.ascontiguousarray(img[5:, 7:, 1]), 3))


# --- Sobel -------------------------------------------------------------------------------


@pytest.mark.parametrize("shape", [(240, 320), (37, 53), (2, 3), (3, 2), (1, 5), (5, 1), (1, 1)])
def test_sobel_matches_opencv(device, rng, shape):
    grey = rng.random(shape, dtype=np.float32) * 255
    ref = cv2.Sobel(grey, cv2.CV_32F, 0, 1, ksize=3)
    out = sobel_y(grey, device=device)
    assert out.dtype == np.float32 and out.shape == shape
    assert np.abs(out - ref).max() <= TOL["sobel"]


def test_sobel_matches_opencv_on_photos(device, photos):
    for img in photos.values():
        grey = cv2.cvtColor(img, cv2.COLOR_RGB2GRAY)
        ref = cv2.Sobel(grey.astype(np.float32), cv2.CV_32F, 0, 1, ksize=3)
        assert np.abs(sobel_y(grey, device=device) - ref).max() <= TOL["sobel"]


def test_sobel_of_a_step_and_of_its_border(device):
    grey = np.zeros((6, 4), np.float32)
    grey[3:] = 10.0
    out = sobel_y(grey, device=device)
    # rows 2 and 3 straddle the step: 4 * 10 with the [1 2 1] weights; reflect-101 zeroes
    # the first and last rows
    np.testing.assert_array_equal(out[:, 1], [0, 0, 40, 40, 0, 0])
    np.testing.assert_array_equal(out[0], 0)


def test_sobel_device_variant_and_aliasing(device, rng):
    grey = wp.array(rng.random((9, 8), dtype=np.float32), device=device)
    out = sobel_y_device(grey)
    assert out.device == grey.device and out.dtype == wp.float32
    with pytest.raises(ValueError, match="out aliases grey_dev"):
        sobel_y_device(grey, out=grey)


# --- Otsu --------------------------------------------------------------------------------


def _cv2_otsu(values: np.ndarray) -> int:
    t, _ = cv2.threshold(values.reshape(1, -1), 0, 255, cv2.THRESH_BINARY + cv2.THRESH_OTSU)
    return int(t)


def _between_class_variance(values: np.ndarray) -> np.ndarray:
    hist = np.bincount(values.ravel(), minlength=256).astype(np.float64)
    n, total = hist.sum(), (hist * np.arange(256)).sum()
    c1 = np.cumsum(hist)
    m1 = np.cumsum(hist * np.arange(256))
    with np.errstate(divide="ignore", invalid="ignore"):
        sigma = (n * m1 - total * c1) ** 2 / (c1 * (n - c1))
    return np.where((c1 > 0) & (c1 < n), sigma, 0.0)


def test_otsu_matches_opencv_on_photos_and_their_gradients(device, photos):
    for img in photos.values():
        grey = cv2.cvtColor(img, cv2.COLOR_RGB2GRAY)
        absdy = cv2.convertScaleAbs(cv2.Sobel(grey, cv2.CV_32F, 0, 1, ksize=3))
        for values in (grey, absdy):
            assert otsu_threshold(values, device=device) == _cv2_otsu(values)


def test_otsu_on_random_mixtures_maximises_the_variance(device, rng):
    for _ in range(5):
        mix = np.concatenate([rng.normal(rng.uniform(20, 120), 15, 3000),
                              rng.normal(rng.uniform(130, 230), 20, 2000)])  # fmt: skip
        values = np.clip(mix, 0, 255).astype(np.uint8)
        t = otsu_threshold(values, device=device)
        sigma = _between_class_variance(values)
        assert sigma[t] == sigma.max()
        assert t == _cv2_otsu(values)


def test_otsu_degenerate_histograms(device):
    assert otsu_threshold(np.full(100, 42, np.uint8), device=device) == 0
    two = np.array([10] * 50 + [200] * 50, np.uint8)
    t = otsu_threshold(two, device=device)
    # every t in [10, 199] splits the two levels; the lowest wins, as in OpenCV
    assert t == 10 == _cv2_otsu(two)


def test_otsu_device_variant_stays_on_device(device, rng):
    values = rng.integers(0, 256, (30, 40), dtype=np.uint8)
    out = otsu_threshold_device(wp.array(values, device=device))
    assert isinstance(out, wp.array) and out.shape == (1,) and out.dtype == wp.int32
    assert int(out.numpy()[0]) == _cv2_otsu(values)


# --- erosion -----------------------------------------------------------------------------


@pytest.mark.parametrize("shape", SHAPES)
def test_erode_matches_opencv(device, rng, shape):
    mask = np.where(rng.random(shape) > 0.2, 255, 0).astype(np.uint8)
    grey = rng.integers(0, 256, shape, dtype=np.uint8)
    kernel = np.ones((3, 3), np.uint8)
    for img in (mask, grey):
        out = erode3x3(img, device=device)
        assert out.dtype == np.uint8 and out.shape == shape
        np.testing.assert_array_equal(out, cv2.erode(img, kernel))


def test_erode_keeps_border_foreground_and_removes_thin_lines(device):
    mask = np.zeros((10, 10), np.uint8)
    mask[:4, :] = 255  # touches the top border: rows 0-2 survive
    mask[7, :] = 255  # a one-pixel line disappears
    out = erode3x3(mask, device=device)
    np.testing.assert_array_equal(out[:3], 255)
    np.testing.assert_array_equal(out[3:], 0)
    out_dev = erode3x3_device(wp.array(mask, device=device))
    np.testing.assert_array_equal(out_dev.numpy(), out)


# --- bad input ---------------------------------------------------------------------------


@pytest.mark.parametrize("ksize", [1, 4, 7, 2.5, True, "5"])
def test_median_bad_ksize(ksize):
    with pytest.raises(ValueError, match=r"ksize=.* is not supported; use 3 or 5"):
        median_blur(np.zeros((4, 4), np.uint8), ksize, device="cpu")


def test_median_bad_method():
    with pytest.raises(ValueError, match=r"method='sort' is not one of auto, network"):
        median_blur(np.zeros((4, 4), np.uint8), 5, method="sort", device="cpu")


@pytest.mark.parametrize(
    ("fn", "bad", "match"),
    [
        (median_blur, np.zeros((0, 4), np.uint8), r"image is empty"),
        (median_blur, np.zeros((4, 4), np.float32), r"image has dtype float32; pass uint8"),
        (median_blur, np.zeros((4, 4, 3, 1), np.uint8), r"image must have shape \(H, W\)"),
        (sobel_y, np.zeros((4, 4, 3), np.float32), r"grey must be a 2-D"),
        (sobel_y, np.zeros((0, 3), np.float32), r"grey is empty"),
        (sobel_y, np.zeros((3, 3), np.int64), r"grey has dtype int64"),
        (sobel_y, np.full((3, 3), np.inf, np.float32), r"grey has NaN or infinite"),
        (otsu_threshold, np.zeros(0, np.uint8), r"values_uint8 is empty"),
        (otsu_threshold, np.zeros(5, np.float64), r"values_uint8 has dtype float64"),
        (erode3x3, np.zeros((4, 4, 3), np.uint8), r"mask must be a single-channel"),
        (erode3x3, np.zeros((4, 0), np.uint8), r"mask is empty"),
        (erode3x3, np.zeros((4, 4), bool), r"mask has dtype bool; pass uint8"),
    ],
)
def test_bad_inputs_name_the_argument(fn, bad, match):
    with pytest.raises(ValueError, match=match):
        fn(bad, device="cpu")


def test_device_variants_reject_wrong_arrays():
    with pytest.raises(ValueError, match=r"image_dev must be a 2-D or 3-D uint8 warp array"):
        median_blur_device(np.zeros((4, 4), np.uint8))
    with pytest.raises(ValueError, match=r"grey_dev must be a 2-D warp array of float32"):
        sobel_y_device(wp.zeros((4, 4), dtype=wp.uint8, device="cpu"))
    with pytest.raises(ValueError, match=r"values_dev must be a 2-D warp array of uint8"):
        otsu_threshold_device(wp.zeros(4, dtype=wp.uint8, device="cpu"))
    with pytest.raises(ValueError, match=r"out must be a uint8 warp array of shape \(4, 4\)"):
        erode3x3_device(wp.zeros((4, 4), dtype=wp.uint8, device="cpu"),
                        out=wp.zeros((4, 5), dtype=wp.uint8, device="cpu"))  # fmt: skip


@pytest.mark.parametrize("chunk", [1, 3, 1000])
def test_results_do_not_depend_on_the_column_chunk(device, rng, monkeypatch, chunk):
    import exanav.kernels.filters as filters_module

    monkeypatch.setattr(filters_module, "CHUNK_CPU", chunk)
    monkeypatch.setattr(filters_module, "CHUNK_CUDA", chunk)
    grey = rng.random((13, 29), dtype=np.float32) * 255
    ref = cv2.Sobel(grey, cv2.CV_32F, 0, 1, ksize=3)
    assert np.abs(sobel_y(grey, device=device) - ref).max() <= TOL["sobel"]
    mask = np.where(rng.random((13, 29)) > 0.2, 255, 0).astype(np.uint8)
    np.testing.assert_array_equal(erode3x3(mask, device=device),
                                  cv2.erode(mask, np.ones((3, 3), np.uint8)))  # fmt: skip
    values = grey.astype(np.uint8)
    assert otsu_threshold(values, device=device) == _cv2_otsu(values)
    img = rng.integers(0, 256, (13, 29, 3), dtype=np.uint8)
    np.testing.assert_array_equal(median_blur(img, 3, method="network", device=device),
                                  cv2.medianBlur(img, 3))  # fmt: skip
