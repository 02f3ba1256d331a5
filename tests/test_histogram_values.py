"""Exact votes of the histogram of horizontal differences (thesis section 5.3.5).

Every case gives differences whose bins, peak, rival, support and mode are known by
hand: bin ``i`` covers ``[-310 + 20 i, -290 + 20 i)`` px, its centre is ``-300 + 20 i``.
"""

from __future__ import annotations

import numpy as np
import pytest

from exanav.pipeline.landmarks.histogram import (
    BIN_WIDTH_PX,
    MODE_RADIUS_PX,
    N_BINS,
    HistogramVote,
    vote,
)


def counts_of(pairs: dict[int, int], n_bins: int = 31) -> list[int]:
    out = [0] * n_bins
    for b, c in pairs.items():
        out[b] = c
    return out


def test_thesis_constants():
    assert (N_BINS, BIN_WIDTH_PX, MODE_RADIUS_PX) == (31, 20.0, 30.0)


def test_bins_and_centres_cover_minus_310_to_310():
    v = vote(np.array([0.0]))
    assert v.counts.dtype == np.float64 and v.counts.shape == (31,)  # sums of weights
    assert v.centres.dtype == np.float64
    np.testing.assert_array_equal(v.centres, np.arange(-300.0, 301.0, 20.0))


@pytest.mark.parametrize(
    ("d", "bin_index"),
    [
        (-310.0, 0),  # the lower edge is inside
        (-290.0001, 0),
        (-290.0, 1),  # each bin is closed below, open above
        (-10.0, 15),
        (0.0, 15),
        (9.999, 15),
        (10.0, 16),
        (290.0, 30),
        (309.9, 30),
        (float(np.nextafter(310.0, 0.0)), 30),  # rounds to bin 31 before the clip
    ],
)
def test_each_difference_lands_in_its_bin(d, bin_index):
    v = vote(np.array([d]))
    assert v.counts.tolist() == counts_of({bin_index: 1})
    assert (v.n, v.peak_bin, v.peak) == (1, bin_index, 1)


@pytest.mark.parametrize("d", [310.0, 311.0, -310.0001, -1e6, 1e6])
def test_differences_outside_the_range_do_not_vote(d):
    v = vote(np.array([d, 5.0, 6.0]))
    assert v.n == 2
    assert v.counts.tolist() == counts_of({15: 2})
    assert v.mode == pytest.approx(5.5)


def test_no_votes():
    v = vote(np.array([400.0, -500.0]))
    assert v.counts.tolist() == [0] * 31
    assert (v.n, v.peak_bin, v.peak, v.second, v.support, v.mode) == (0, -1, 0, 0, 0, None)
    np.testing.assert_array_equal(v.centres, np.arange(-300.0, 301.0, 20.0))
    assert v.confidence == 0.0
    assert not v.locked()
    assert vote(np.zeros(0)).n == 0


def test_peak_second_support_and_mode():
    # 6 votes near +40 (bin 17), 2 in its neighbour bin 18, 3 far away at -200 (bin 5)
    d = np.array([35.0, 38.0, 40.0, 42.0, 44.0, 45.0, 52.0, 55.0, -200.0, -201.0, -199.0])
    v = vote(d)
    assert v.counts.tolist() == counts_of({17: 6, 18: 2, 5: 3})
    assert (v.n, v.peak_bin, v.peak, v.second) == (11, 17, 6, 3)
    # within 30 px of the centre 40 (strictly): every vote near +40 but not -200
    assert v.support == 8
    assert v.mode == pytest.approx(np.mean(d[:8]), rel=1e-12)
    assert v.confidence == pytest.approx(0.5)


def test_neighbours_of_the_peak_are_not_rivals():
    # peak bin 15 (4 votes), its neighbours 14 and 16 with 3 each, bin 13 with 2
    d = np.array([0.0, 1.0, 2.0, 3.0, -15.0, -16.0, -17.0, 15.0, 16.0, 17.0, -40.0, -41.0])
    v = vote(d)
    assert v.counts.tolist() == counts_of({15: 4, 14: 3, 16: 3, 13: 2})
    assert (v.peak_bin, v.peak, v.second) == (15, 4, 2)


def test_rival_mask_at_the_first_bin():
    # peak in bin 0, its neighbour bin 1; a rival of 1 vote in bin 2
    d = np.array([-305.0, -306.0, -307.0, -285.0, -284.0, -260.0])
    v = vote(d)
    assert v.counts.tolist() == counts_of({0: 3, 1: 2, 2: 1})
    assert (v.peak_bin, v.peak, v.second) == (0, 3, 1)


def test_rival_mask_at_the_last_bin():
    d = np.array([305.0, 306.0, 307.0, 285.0, 284.0, 260.0])
    v = vote(d)
    assert v.counts.tolist() == counts_of({30: 3, 29: 2, 28: 1})
    assert (v.peak_bin, v.peak, v.second) == (30, 3, 1)


def test_rival_just_outside_the_mask():
    # peak bin 20; bins 18 and 22 are rivals, 19 and 21 are not
    d = np.array([100.0] * 5 + [80.0] * 4 + [120.0] * 4 + [60.0] * 2 + [140.0] * 3)
    v = vote(d)
    assert (v.peak_bin, v.peak, v.second) == (20, 5, 3)


def test_ties_go_to_the_bin_closest_to_zero():
    # bins 12 (-60) and 17 (+40) have 3 votes each: +40 is closer to 0 px
    v = vote(np.array([-60.0, -61.0, -59.0, 40.0, 41.0, 39.0]))
    assert (v.peak_bin, v.peak, v.second) == (17, 3, 3)
    assert v.mode == pytest.approx(40.0)


def test_equal_distance_ties_go_to_the_lower_index():
    # bins 14 (-20) and 16 (+20), 2 votes each
    v = vote(np.array([-20.0, -21.0, 20.0, 21.0]))
    assert v.peak_bin == 14
    assert v.mode == pytest.approx(-20.5)
    # a third bin at -100 with 2 votes does not win over +-20
    v = vote(np.array([20.0, 21.0, -100.0, -101.0]))
    assert v.peak_bin == 16


def test_support_radius_is_strict():
    # centre 0: -30 and +30 are not within 30 px; -29.9 and 29.9 are
    v = vote(np.array([0.0, 0.0, 0.0, 30.0, -30.0, 29.9, -29.9]))
    assert v.peak_bin == 15
    assert v.support == 5
    assert v.mode == pytest.approx(0.0, abs=1e-12)


def test_mode_is_the_mean_of_the_supporting_votes():
    v = vote(np.array([2.0, 4.0, 9.0, 25.0, -70.0]))
    assert v.support == 4
    assert v.mode == pytest.approx(10.0)


def test_custom_bins_width_and_radius():
    # 5 bins of 10 px over [-25, 25): centres -20 -10 0 10 20
    v = vote(np.array([-24.0, 1.0, 2.0, 3.0, 12.0, 24.9, 25.0]), n_bins=5, bin_width=10.0,
             radius=5.0)
    np.testing.assert_array_equal(v.centres, [-20.0, -10.0, 0.0, 10.0, 20.0])
    assert v.counts.tolist() == [1, 0, 3, 1, 1]
    assert (v.n, v.peak_bin, v.peak, v.second, v.support) == (6, 2, 3, 1, 3)
    assert v.mode == pytest.approx(2.0)
    # one bin: everything in [-10, 10) votes, no rival
    v = vote(np.array([-10.0, 9.0, 10.0]), n_bins=1, bin_width=20.0, radius=100.0)
    assert (v.counts.tolist(), v.peak_bin, v.second, v.support) == ([2], 0, 0, 2)


@pytest.mark.parametrize(
    ("peak", "second", "expected"), [(10, 0, 1.0), (10, 4, 0.6), (4, 4, 0.0), (0, 0, 0.0)]
)
def test_confidence(peak, second, expected):
    v = HistogramVote(np.zeros(31, np.int64), np.zeros(31), peak, 0, peak, second, peak,
                      0.0 if peak else None)
    assert v.confidence == pytest.approx(expected)
    assert isinstance(v.confidence, float)


@pytest.mark.parametrize(
    ("peak", "second", "support", "kwargs", "locked"),
    [
        (8, 5, 5, {}, True),  # peak = second + 3, support = 5: both just enough
        (7, 5, 5, {}, False),  # peak = second + margin: not more than the margin
        (8, 5, 4, {}, False),  # support below 5
        (8, 5, 4, {"min_support": 4}, True),
        (6, 5, 5, {"margin": 0}, True),
        (6, 5, 5, {"margin": 1}, False),
    ],
)
def test_locked_thresholds(peak, second, support, kwargs, locked):
    v = HistogramVote(np.zeros(31, np.int64), np.zeros(31), peak, 0, peak, second, support,
                      1.5)
    assert v.locked(**kwargs) is locked


def test_locked_needs_a_mode():
    v = HistogramVote(np.zeros(31, np.int64), np.zeros(31), 0, -1, 9, 0, 9, None)
    assert v.locked() is False


def test_as_dict_fields():
    d = np.array([35.0, 38.0, 40.0, 42.0, -200.0])
    out = vote(d).as_dict()
    assert out == {
        "counts": counts_of({17: 4, 5: 1}),
        "n": 5,
        "peak_bin": 17,
        "peak": 4,
        "second": 1,
        "support": 4,
        "mode_px": pytest.approx(38.75),
        "confidence": pytest.approx(0.75),
    }
    assert isinstance(out["counts"], list)


def test_bad_inputs_name_the_problem():
    with pytest.raises(ValueError, match=r"^differences shape=\(2, 2\) must be 1-D \(M,\)$"):
        vote(np.zeros((2, 2)))
    with pytest.raises(ValueError, match=r"^differences contain NaN or inf; drop unmatched"):
        vote(np.array([1.0, np.inf]))
    with pytest.raises(ValueError, match=r"^differences contain NaN or inf"):
        vote(np.array([np.nan]))
    for n_bins in (0, -1, 30):
        with pytest.raises(ValueError, match=rf"^n_bins={n_bins} must be a positive odd number"):
            vote(np.zeros(1), n_bins=n_bins)
    with pytest.raises(ValueError, match=r"^bin_width=0.0 and radius=30.0 must be > 0$"):
        vote(np.zeros(1), bin_width=0.0)
    with pytest.raises(ValueError, match=r"^bin_width=20.0 and radius=0.0 must be > 0$"):
        vote(np.zeros(1), radius=0.0)
    with pytest.raises(ValueError, match=r"radius=nan"):
        vote(np.zeros(1), radius=float("nan"))


def test_integer_differences_are_accepted():
    v = vote(np.array([1, 2, 3], dtype=np.int32))
    assert (v.peak_bin, v.support) == (15, 3)
    assert v.mode == pytest.approx(2.0)


def test_differences_are_taken_in_float64():
    d = np.array([0.1, 0.2, 0.4], dtype=np.float32)
    v = vote(d)
    assert v.mode == (float(d[0]) + float(d[1]) + float(d[2])) / 3.0
    assert vote([1.0, 2.0]).mode == pytest.approx(1.5)


def test_small_but_positive_widths_and_odd_counts_divisible_by_three():
    v = vote(np.array([0.1, 0.2, 0.0]), n_bins=3, bin_width=0.5, radius=0.5)
    assert v.counts.tolist() == [0, 3, 0]
    assert v.mode == pytest.approx(0.1)
    assert vote(np.zeros(2), n_bins=9).counts.shape == (9,)


def test_weighted_votes_sum_per_bin_and_matches_refine_the_mode():
    from exanav.pipeline.landmarks.histogram import vote

    d = np.array([-4.0, 2.0, 6.0, 25.0, 100.0, 105.0])
    w = np.array([4.0, 1.0, 1.0, 1.0, 1.0, 2.0])
    h = vote(d, weights=w)
    assert h.counts[15] == 6.0 and h.counts[16] == 1.0 and h.counts[20] == 3.0
    assert (h.peak, h.second, h.support, h.n) == (6.0, 3.0, 7.0, 6)
    assert h.mode == pytest.approx((-16.0 + 2.0 + 6.0 + 25.0) / 7.0)
    # the matches alone give the mode's value when they lie in the window
    refined = vote(d, weights=w, refine=np.array([True, False, True, False, True, False]))
    assert refined.peak_bin == h.peak_bin and refined.mode == pytest.approx(1.0)
    # no match in the window: the weighted mean of every vote there
    none = vote(d, weights=w, refine=np.array([False] * 4 + [True, True]))
    assert none.mode == h.mode
    assert h.locked(5, 2) and not h.locked(5, 2, min_confidence=0.6)  # 1 - 3/6 = 0.5
    with pytest.raises(ValueError, match="weights shape"):
        vote(d, weights=w[:3])
    with pytest.raises(ValueError, match="weights shape"):
        vote(d, weights=-w)
    with pytest.raises(ValueError, match="refine shape"):
        vote(d, refine=np.array([True]))
