import itertools

import numpy as np
import pytest
import warp as wp

from exanav.kernels.horizon import (
    HorizonResult,
    detect_horizon,
    detect_horizon_device,
    horizon_from_row_counts,
    horizon_row_counts_launch,
    stripe_bounds,
)
from tests.horizon_scenes import scene
from tests.kernel_refs import horizon_reference_rows

ROWS = [37, 60, 103, 150, 191]


def _reference_counts(rgb: np.ndarray, stripes: int) -> np.ndarray:
    rows = horizon_reference_rows(rgb)
    h = rgb.shape[0]
    return np.array([rows[(j * h) // (2 * stripes):((j + 2) * h) // (2 * stripes)].sum()
                     for j in range(2 * stripes - 1)])  # fmt: skip


def _assert_stripe_contains(result: HorizonResult, height: int, stripes: int, row: float):
    start, stop = stripe_bounds(height, stripes, result.stripe)
    assert start <= row < stop, (result, row)
    assert start <= result.row < stop
    assert result.row == start + (stop - start) // 2


@pytest.mark.parametrize("horizon_row", ROWS)
@pytest.mark.parametrize(
    ("tilt_deg", "trees"), [(0.0, 0), (3.0, 0), (-4.0, 0), (0.0, 5), (2.5, 6)],
    ids=["flat", "tilt+3", "tilt-4", "trees", "tilt+trees"],
)
def test_winning_stripe_contains_the_true_horizon(device, horizon_row, tilt_deg, trees):
    rng = np.random.default_rng(horizon_row * 10 + trees)
    img, line = scene(rng, horizon_row, tilt_deg=tilt_deg, trees=trees)
    result = detect_horizon(img, device=device)
    _assert_stripe_contains(result, img.shape[0], 10, line[img.shape[1] // 2])


def test_counts_equal_the_opencv_pipeline(device, photos):
    rng = np.random.default_rng(7)
    images = [scene(rng, 80, tilt_deg=2.0, trees=4)[0], *photos.values()]
    for img in images:
        for stripes in (10, 7):
            result = detect_horizon(img, stripes, device=device)
            assert result.counts.shape == (2 * stripes - 1,)
            np.testing.assert_array_equal(result.counts, _reference_counts(img, stripes))
            assert result.stripe == int(np.argmax(result.counts))


@pytest.mark.parametrize("chunk", [1, 5, 8, 1000])
def test_counts_do_not_depend_on_the_row_chunk(device, monkeypatch, chunk):
    import exanav.kernels.horizon as horizon_module

    img, _ = scene(np.random.default_rng(8), 70, height=90, width=131, trees=2)
    expect = _reference_counts(img, 10)
    monkeypatch.setattr(horizon_module, "ROW_CHUNK_CPU", chunk)
    monkeypatch.setattr(horizon_module, "ROW_CHUNK_CUDA", chunk)
    np.testing.assert_array_equal(detect_horizon(img, device=device).counts, expect)


def test_stripe_layout_covers_the_image_with_half_stripe_offsets():
    for height, stripes in [(240, 10), (175, 10), (7, 3), (2, 1)]:
        bounds = [stripe_bounds(height, stripes, j) for j in range(2 * stripes - 1)]
        assert bounds[0][0] == 0 and bounds[-1][1] == height
        first_pass = bounds[::2]
        assert all(a[1] == b[0] for a, b in itertools.pairwise(first_pass))
        # each offset stripe starts in the middle of a first-pass stripe
        for j in range(1, 2 * stripes - 1, 2):
            assert bounds[j - 1][0] < bounds[j][0] < bounds[j - 1][1]
    assert stripe_bounds(240, 10, 3) == (36, 60)


def test_featureless_frame_keeps_everything(device):
    result = detect_horizon(np.full((60, 80, 3), 128, np.uint8), device=device)
    assert result.stripe == -1 and result.row == 0
    np.testing.assert_array_equal(result.counts, 0)


def test_one_stripe_and_odd_heights(device):
    rng = np.random.default_rng(3)
    img, line = scene(rng, 70, height=175, width=250)
    _assert_stripe_contains(detect_horizon(img, device=device), 175, 10, line[125])
    whole = detect_horizon(img, 1, device=device)
    assert whole.stripe == 0 and whole.row == 87 and whole.counts.shape == (1,)


def test_device_variant_matches(device):
    rng = np.random.default_rng(4)
    img, _ = scene(rng, 120, trees=3)
    result = detect_horizon_device(wp.array(img, device=device))
    expect = detect_horizon(img, device=device)
    assert (result.row, result.stripe) == (expect.row, expect.stripe)
    np.testing.assert_array_equal(result.counts, expect.counts)


def test_launch_part_replays_under_graph_capture(device):
    # the device half has no host sync, so a graph (CUDA, or Warp's CPU replay) captures it
    rng = np.random.default_rng(5)
    first, _ = scene(rng, 90, trees=2)
    second, _ = scene(rng, 150, tilt_deg=2.0)
    frame = wp.array(first, device=device)
    counts = wp.zeros(first.shape[0], dtype=wp.int32, device=device)
    horizon_row_counts_launch(frame, out=counts)  # load the module before capturing
    with wp.ScopedCapture(device=device) as capture:
        horizon_row_counts_launch(frame, out=counts)
    for img in (first, second):
        frame.assign(img)
        wp.capture_launch(capture.graph)
        result = horizon_from_row_counts(counts.numpy())
        expect = detect_horizon(img, device=device)
        assert (result.row, result.stripe) == (expect.row, expect.stripe)
        np.testing.assert_array_equal(result.counts, expect.counts)
    with pytest.raises(ValueError, match=r"row_counts must be a non-empty 1-D array"):
        horizon_from_row_counts(np.zeros((2, 3)))


def test_cpu_and_cuda_agree(cuda_device, photos):
    for img in photos.values():
        cpu = detect_horizon(img, device="cpu")
        gpu = detect_horizon(img, device=cuda_device)
        assert (cpu.row, cpu.stripe) == (gpu.row, gpu.stripe)
        np.testing.assert_array_equal(cpu.counts, gpu.counts)


@pytest.mark.parametrize(
    ("image", "stripes", "match"),
    [
        (np.zeros((0, 10, 3), np.uint8), 10, r"image is empty"),
        (np.zeros((40, 40), np.uint8), 10, r"image must be an RGB image of shape \(H, W, 3\)"),
        (np.zeros((40, 40, 3), np.float32), 10, r"image has dtype float32; pass uint8"),
        (np.zeros((40, 40, 3), np.uint8), 0, r"stripes=0 must be >= 1"),
        (np.zeros((40, 40, 3), np.uint8), -3, r"stripes=-3 must be >= 1"),
        (np.zeros((40, 40, 3), np.uint8), 2.5, r"stripes=2.5 must be an int"),
        (np.zeros((40, 40, 3), np.uint8), True, r"stripes=True must be an int"),
        (np.zeros((40, 40, 3), np.uint8), 21, r"stripes=21 is too many .* use stripes <= 20"),
    ],
)
def test_bad_input_names_the_argument(image, stripes, match):
    with pytest.raises(ValueError, match=match):
        detect_horizon(image, stripes, device="cpu")


def test_bad_stripe_index_and_device_array():
    with pytest.raises(ValueError, match=r"index=19 must be in \[0, 18\]"):
        stripe_bounds(240, 10, 19)
    with pytest.raises(ValueError, match=r"frame_dev must be a warp array"):
        detect_horizon_device(np.zeros((10, 10, 3), np.uint8))
