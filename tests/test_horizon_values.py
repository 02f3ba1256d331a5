"""Exact horizon rows on constructed images and the host-side stripe rules (section 4.4).

A grey image whose rows are constant has ``|dy| = 4 * (g[i + 1] - g[i - 1])`` (the 3x3
Sobel's column weights 1 + 2 + 1), so a ramp of a few rows gives a band of strong
responses whose rows, after Otsu's threshold and the 3x3 erosion, are known by hand.
"""

from __future__ import annotations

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


def ramp_image(height: int, width: int, start: int, levels=(50, 100, 150, 200, 250)):
    """Rows ``< start`` black, then one row per level, then the last level to the bottom."""
    g = np.zeros(height, np.uint8)
    g[start : start + len(levels)] = levels
    g[start + len(levels) :] = levels[-1]
    return np.repeat(np.repeat(g[:, None, None], width, axis=1), 3, axis=2)


# ramp at rows 20..24 of a 40-row image: |dy| = 200 at rows 19 and 24, 255 at 20..23 (0
# elsewhere); Otsu's threshold keeps rows 19..24 and the erosion leaves rows 20..23
RAMP_ROWS = [20, 21, 22, 23]


def test_ramp_gives_known_rows_stripe_and_row(device):
    img = ramp_image(40, 70, 20)
    counts = horizon_row_counts_launch(wp.array(img, device=device)).numpy()
    expected = np.zeros(40, np.int32)
    expected[RAMP_ROWS] = 70  # every column: the erosion ignores pixels outside the image
    np.testing.assert_array_equal(counts, expected)
    result = detect_horizon(img, 10, device=device)
    # 10 stripes of 4 rows, candidate j covers rows 2j .. 2j + 3
    assert result.counts.tolist() == [0] * 9 + [140, 280, 140] + [0] * 7
    assert (result.stripe, result.row) == (10, 22)


def test_preallocated_counts_are_zeroed_first(device):
    img = ramp_image(40, 70, 20)
    out = wp.array(np.full(40, 1000, np.int32), device=device)
    counts = horizon_row_counts_launch(wp.array(img, device=device), out=out)
    assert counts.ptr == out.ptr
    assert counts.numpy()[RAMP_ROWS].tolist() == [70] * 4
    assert counts.numpy().sum() == 280


@pytest.mark.parametrize(("start", "stripe", "row"), [(4, 2, 6), (30, 15, 32), (52, 26, 54)])
def test_ramp_rows_move_the_winning_stripe(device, start, stripe, row):
    # 120 rows, 30 stripes of 4 rows: rows start .. start + 3 survive
    img = ramp_image(120, 33, start)
    result = detect_horizon(img, 30, device=device)
    assert (result.stripe, result.row) == (stripe, row)
    assert result.counts[stripe] == 4 * 33


def test_featureless_frame_has_no_horizon(device):
    result = detect_horizon(np.full((40, 30, 3), 90, np.uint8), 10, device=device)
    assert (result.row, result.stripe) == (0, -1)
    assert result.counts.tolist() == [0] * 19


def test_device_entry_point_gives_the_same_result(device):
    img = ramp_image(40, 70, 20)
    result = detect_horizon_device(wp.array(img, device=device), 10)
    assert (result.stripe, result.row) == (10, 22)
    assert result.counts.shape == (19,)


def test_default_is_ten_stripes(device):
    img = ramp_image(40, 70, 20)
    assert detect_horizon(img, device=device).counts.shape == (19,)
    assert detect_horizon_device(wp.array(img, device=device)).counts.shape == (19,)
    assert horizon_from_row_counts(np.ones(40, np.int32)).counts.shape == (19,)


# --------------------------------------------------------------- host-side stripe rules


def test_topmost_stripe_wins_ties():
    # 20 rows, 5 stripes of 4: candidates 2 (rows 4..7) and 6 (rows 12..15) tie at 8
    row_counts = np.zeros(20, np.int64)
    row_counts[[4, 5, 6, 7]] = 2
    row_counts[[12, 13, 14, 15]] = 2
    result = horizon_from_row_counts(row_counts, 5)
    assert result.counts.tolist() == [0, 4, 8, 4, 0, 4, 8, 4, 0]
    assert (result.stripe, result.row) == (2, 6)
    # the lower band one pixel stronger wins instead
    row_counts[15] = 3
    assert horizon_from_row_counts(row_counts, 5).stripe == 6


def test_offset_pass_can_win():
    # counts on rows 6..9 fall wholly inside the offset candidate 3 (rows 6..9)
    row_counts = np.zeros(20, np.int64)
    row_counts[6:10] = 1
    result = horizon_from_row_counts(row_counts, 5)
    assert result.counts.tolist() == [0, 0, 2, 4, 2, 0, 0, 0, 0]
    assert (result.stripe, result.row) == (3, 8)


def test_uneven_stripes_follow_the_floor_rule():
    # 25 rows, 2 stripes: edges floor(k * 25 / 4) = 0, 6, 12, 18, 25
    assert [stripe_bounds(25, 2, j) for j in range(3)] == [(0, 12), (6, 18), (12, 25)]
    row_counts = np.zeros(25, np.int64)
    row_counts[20] = 1
    result = horizon_from_row_counts(row_counts, 2)
    assert result.counts.tolist() == [0, 0, 1]
    assert (result.stripe, result.row) == (2, 12 + 13 // 2)
    row_counts[:] = 0
    row_counts[11] = 5  # in candidates 0 and 1: the topmost
    result = horizon_from_row_counts(row_counts, 2)
    assert result.counts.tolist() == [5, 5, 0]
    assert (result.stripe, result.row) == (0, 6)


def test_one_stripe_is_the_whole_image():
    result = horizon_from_row_counts(np.array([0, 0, 3, 0, 1]), 1)
    assert result.counts.tolist() == [4]
    assert (result.stripe, result.row) == (0, 2)
    assert stripe_bounds(5, 1, 0) == (0, 5)


def test_all_zero_counts_mean_no_horizon():
    result = horizon_from_row_counts(np.zeros(8, np.int32), 2)
    assert result == HorizonResult(row=0, stripe=-1, counts=result.counts)
    assert result.counts.tolist() == [0, 0, 0]


def test_counts_are_summed_in_int64():
    row_counts = np.full(4, 2**31 - 1, np.int32)
    assert horizon_from_row_counts(row_counts, 1).counts.tolist() == [4 * (2**31 - 1)]


@pytest.mark.parametrize("dtype", [np.uint8, np.uint32, np.int16, np.uint64])
def test_counts_are_int64_whatever_the_integer_type_of_the_rows(dtype):
    # unsigned rows would otherwise sum in uint64, and [0] + uint64 concatenates to float64
    row_counts = np.zeros(20, dtype)
    row_counts[[4, 5, 6, 7]] = 3
    result = horizon_from_row_counts(row_counts, 5)
    assert result.counts.dtype == np.int64
    assert result.counts.tolist() == [0, 6, 12, 6, 0, 0, 0, 0, 0]
    assert (result.stripe, result.row) == (2, 6)


def test_stripe_bounds_at_the_ends():
    assert stripe_bounds(240, 10, 0) == (0, 24)
    assert stripe_bounds(240, 10, 1) == (12, 36)
    assert stripe_bounds(240, 10, 18) == (216, 240)
    with pytest.raises(ValueError, match=r"^index=19 must be in \[0, 18\] for stripes=10$"):
        stripe_bounds(240, 10, 19)
    with pytest.raises(ValueError, match=r"^index=-1 must be in \[0, 18\] for stripes=10$"):
        stripe_bounds(240, 10, -1)


def test_stripes_up_to_half_the_height_are_accepted():
    assert stripe_bounds(20, 10, 18) == (18, 20)
    assert horizon_from_row_counts(np.ones(20), 10).counts.shape == (19,)
    assert horizon_from_row_counts(np.ones(21), np.int64(10)).counts.shape == (19,)


@pytest.mark.parametrize("stripes", [1.0, "10", None, True])
def test_non_integer_stripes_are_refused(stripes):
    with pytest.raises(
        ValueError, match=rf"^stripes={stripes!r} must be an int >= 1 \(the thesis uses 10\)$"
    ):
        horizon_from_row_counts(np.ones(40), stripes)


@pytest.mark.parametrize("stripes", [0, -3])
def test_stripes_below_one_are_refused(stripes):
    with pytest.raises(
        ValueError, match=rf"^stripes={stripes} must be >= 1 \(the thesis uses 10\)$"
    ):
        stripe_bounds(40, stripes, 0)


def test_too_many_stripes_are_refused_with_the_largest_allowed():
    with pytest.raises(
        ValueError,
        match=r"^stripes=11 is too many for an image of 21 rows: half a stripe must be at "
        r"least one row; use stripes <= 10$",
    ):
        horizon_from_row_counts(np.ones(21), 11)
    with pytest.raises(
        ValueError,
        match=r"^stripes=1 is too many for an image of 1 rows: .*use stripes <= 1 "
        r"\(or a taller image\)$",
    ):
        horizon_from_row_counts(np.ones(1), 1)


def test_stripes_are_checked_before_the_kernels_run(device):
    img = ramp_image(10, 8, 2)
    with pytest.raises(ValueError, match=r"^stripes=6 is too many for an image of 10 rows"):
        detect_horizon(img, 6, device=device)
    with pytest.raises(ValueError, match=r"^stripes=6 is too many for an image of 10 rows"):
        detect_horizon_device(wp.array(img, device=device), 6)


@pytest.mark.parametrize("shape", [(0,), (3, 4), ()])
def test_row_counts_must_be_a_non_empty_vector(shape):
    with pytest.raises(
        ValueError, match=r"^row_counts must be a non-empty 1-D array; got shape \("
    ):
        horizon_from_row_counts(np.zeros(shape), 1)


def test_two_rows_get_no_taller_image_hint():
    with pytest.raises(ValueError, match=r"^stripes=2 is too many for an image of 2 rows: .*"
                       r"use stripes <= 1$"):
        horizon_from_row_counts(np.ones(2), 2)


def test_bad_device_frames_are_named_frame_dev(device):
    four = wp.array(np.zeros((10, 8, 4), np.uint8), device=device)
    for call in (horizon_row_counts_launch, detect_horizon_device):
        with pytest.raises(ValueError, match=r"^frame_dev must have 3 channels; got shape "
                           r"\(10, 8, 4\)$"):
            call(four)
    # the frame is checked before the stripes
    with pytest.raises(ValueError, match=r"^frame_dev must have 3 channels"):
        detect_horizon_device(four, 6)
    with pytest.raises(ValueError, match=r"^frame_dev must be a 3-D warp array of uint8"):
        horizon_row_counts_launch(wp.array(np.zeros((10, 8), np.uint8), device=device))


def test_an_explicit_device_wins_over_exanav_device(device, monkeypatch):
    monkeypatch.setenv("EXANAV_DEVICE", "cuda:99")
    img = ramp_image(40, 70, 20)
    result = detect_horizon(img, 10, device=device)
    assert (result.stripe, result.row) == (10, 22)
    # without a device the environment is read, and cuda:99 is on no machine
    with pytest.raises(ValueError, match=r"^EXANAV_DEVICE='cuda:99': this machine has "):
        detect_horizon(img, 10)


def test_float_images_are_refused(device):
    with pytest.raises(ValueError, match=r"^image "):
        detect_horizon(np.zeros((10, 8, 3), np.float32), 2, device=device)
