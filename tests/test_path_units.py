"""Unit tests of the path follower's host-side pieces: config, models, contour, control."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from exanav.pipeline.path_following.config import THESIS
from exanav.pipeline.path_following.contour import (
    extract_path_contour,
    middle_points,
    middle_points_of_contour,
)
from exanav.pipeline.path_following.control import control_law
from exanav.pipeline.path_following.model import SegmentModels, build_path_model
from exanav.pipeline.path_following.overlay import BLUE, GREEN, YELLOW, draw_overlay
from tests.path_refs import (
    classify_segments,
    floor_covariance,
    hsv_difference,
    mahalanobis_sq,
    merge_roi_segments,
)

FLOOR = (4.0, 1e-4, 1e-4)


def _models(means, variances, counts, roi=None) -> SegmentModels:
    means = np.asarray(means, float)
    cov = np.array([np.diag(v) for v in np.asarray(variances, float)])
    counts = np.asarray(counts, float)
    return SegmentModels(counts, means, cov, counts if roi is None else np.asarray(roi, float))


# -- config ------------------------------------------------------------------------------
def test_config_defaults_follow_the_thesis():
    cfg = THESIS
    assert cfg.horizon.stripes == 10
    assert cfg.segment.graph_k == 140.0
    assert (cfg.segment.quickshift_sigma, cfg.segment.quickshift_tau) == (2.0, 8.0)
    assert cfg.path_model.mahalanobis_threshold == 1.0


@pytest.mark.parametrize(
    ("field", "value", "match"),
    [
        ("blur_ksize", 4, "blur.ksize=4 must be 3 or 5"),
        ("segmenter", "slic", "segment.algorithm='slic' is not known"),
        ("coverage", 1.5, r"coverage=1.5 must be in \[0, 1\)"),
        ("roi_width_frac", 0.0, r"roi_width_frac=0.0 must be in \(0, 1\]"),
        ("merge_floor", (1.0, -1.0, 0.0), "merge_floor="),
        ("classify_floor", (1.0, 0.0, 1.0), r"must be 3 HSV variances > 0"),
        ("alpha", 0.0, "alpha=0.0 must be > 0"),
        ("graph_k", -1.0, "graph_k=-1.0 must be > 0"),
    ],
)
def test_config_rejects_bad_values(field, value, match):
    with pytest.raises(ValueError, match=match):
        THESIS.override(**{field: value})


# -- models ------------------------------------------------------------------------------
def test_hue_difference_wraps_around_the_circle():
    d = hsv_difference(np.array([355.0, 0.5, 0.5]), np.array([5.0, 0.5, 0.5]))
    assert d[0] == pytest.approx(-10.0)
    d = hsv_difference(np.array([5.0, 0.5, 0.5]), np.array([355.0, 0.5, 0.5]))
    assert d[0] == pytest.approx(10.0)


def test_hue_difference_of_grey_segments_is_scaled_down():
    grey = np.array([200.0, 0.0, 0.5])
    colour = np.array([20.0, 0.6, 0.5])
    assert hsv_difference(grey, colour, 0.15)[0] == 0.0
    half = np.array([200.0, 0.075, 0.5])
    assert abs(hsv_difference(half, colour, 0.15)[0]) == pytest.approx(0.5 * 180.0)


def test_floor_raises_small_eigenvalues_to_channel_minimums(rng):
    small = np.diag([1.0, 1e-6, 0.5])
    out = floor_covariance(small, (9.0, 1e-4, 1e-4))
    np.testing.assert_allclose(out, np.diag([9.0, 1e-4, 0.5]), atol=1e-12)
    # Already above the floor: unchanged.
    a = rng.normal(size=(3, 3))
    big = a @ a.T + 20.0 * np.eye(3)
    np.testing.assert_allclose(floor_covariance(big, (1.0, 1.0, 1.0)), big, atol=1e-10)
    # Equal floors: the result is isotropic-floored whatever the rotation.
    q, _ = np.linalg.qr(rng.normal(size=(3, 3)))
    rot = q @ np.diag([5.0, 0.1, 0.2]) @ q.T
    ev = np.linalg.eigvalsh(floor_covariance(rot, (1.0, 1.0, 1.0)))
    np.testing.assert_allclose(np.sort(ev), [1.0, 1.0, 5.0], atol=1e-10)


def test_mahalanobis_matches_the_explicit_formula(rng):
    mu1, mu2 = np.array([30.0, 0.4, 0.6]), np.array([40.0, 0.5, 0.55])
    a, b = rng.normal(size=(3, 3)), rng.normal(size=(3, 3))
    s1, s2 = a @ a.T + np.eye(3), b @ b.T + np.eye(3)
    d = mu1 - mu2
    expected = d @ np.linalg.inv(s1 + s2) @ d
    got = mahalanobis_sq(mu1, s1, mu2, s2, (1e-12, 1e-12, 1e-12))
    assert got == pytest.approx(expected, rel=1e-10)


def test_merging_joins_similar_segments_and_keeps_distinct_ones():
    models = _models(
        [[30.0, 0.4, 0.6], [31.0, 0.41, 0.61], [120.0, 0.6, 0.4]],
        [[4.0, 1e-3, 1e-3]] * 3,
        [100, 300, 50],
    )
    merged, groups = merge_roi_segments(models, FLOOR, labels=np.array([7, 8, 9]))
    assert len(merged) == 2
    got = {tuple(sorted(g.tolist())) for g in groups}
    assert got == {(7, 8), (9,)}
    i = [sorted(g.tolist()) for g in groups].index([7, 8])
    assert merged.count[i] == 400
    np.testing.assert_allclose(merged.mean[i], [30.75, 0.4075, 0.6075])


def test_merging_averages_hue_on_the_circle():
    models = _models([[358.0, 0.5, 0.5], [4.0, 0.5, 0.5]], [[25.0, 1e-3, 1e-3]] * 2, [1, 1])
    merged, _ = merge_roi_segments(models, FLOOR)
    assert len(merged) == 1
    assert merged.mean[0, 0] == pytest.approx(1.0)


def test_merging_stops_when_nothing_is_similar():
    models = _models(
        [[0.0, 0.5, 0.1], [0.0, 0.5, 0.5], [0.0, 0.5, 0.9]], [[1.0, 1e-4, 1e-4]] * 3, [1, 1, 1]
    )
    merged, groups = merge_roi_segments(models, FLOOR)
    assert len(merged) == 3 and len(groups) == 3


def test_coverage_threshold_drops_small_roi_outliers():
    # A grey path (two halves, as with tiles) and a small grass outlier in the ROI.
    segments = _models(
        [[30.0, 0.3, 0.6], [30.0, 0.3, 0.1], [100.0, 0.7, 0.4], [100.0, 0.7, 0.41]],
        [[9.0, 1e-3, 1e-3]] * 4,
        [500, 500, 40, 200],
        roi=[450, 470, 30, 0],
    )
    path = build_path_model(segments, 1000, merge_floor=FLOOR, coverage=0.1)
    assert path.kept.sum() == 2  # dark and light halves; the outlier (3 %) dropped
    assert path.kept_coverage == pytest.approx(0.92)
    is_path = classify_segments(segments, path, classify_floor=FLOOR)
    assert is_path.tolist() == [True, True, False, False]


def test_classification_floor_is_separate_from_merging():
    segments = _models(
        [[30.0, 0.3, 0.6], [30.0, 0.3, 0.75]], [[9.0, 1e-3, 1e-3]] * 2, [500, 500], roi=[500, 0]
    )
    path = build_path_model(segments, 500, merge_floor=FLOOR, coverage=0.1)
    tight = classify_segments(segments, path, classify_floor=FLOOR)
    loose = classify_segments(segments, path, classify_floor=(4.0, 1e-3, 0.03))
    assert tight.tolist() == [True, False]
    assert loose.tolist() == [True, True]


def test_segment_models_reject_mismatched_shapes():
    with pytest.raises(ValueError, match="count"):
        SegmentModels(np.ones(3), np.ones((2, 3)), np.ones((3, 3, 3)), np.ones(3))
    with pytest.raises(ValueError, match="roi_area=0"):
        build_path_model(_models([[0, 0, 0]], [[1, 1, 1]], [1]), 0, merge_floor=FLOOR, coverage=0.1)


# -- contour -----------------------------------------------------------------------------
def test_largest_contour_wins_and_holes_are_filled():
    mask = np.zeros((60, 80), np.uint8)
    mask[20:60, 20:60] = 1  # the path
    mask[30:35, 35:40] = 0  # a hole (grass tuft)
    mask[2:8, 2:8] = 1  # a small far patch
    res = extract_path_contour(mask, opening_ksize=3)
    assert res.found
    assert res.mask[2:8, 2:8].sum() == 0
    assert res.mask[30:35, 35:40].all()
    assert res.mask.sum() == 40 * 40


def test_opening_cuts_off_a_thin_peninsula():
    mask = np.zeros((60, 80), np.uint8)
    mask[30:60, 20:60] = 1
    mask[5:30, 38:41] = 1  # 3-px-wide peninsula
    res = extract_path_contour(mask, opening_ksize=5)
    assert res.mask[5:25].sum() == 0
    assert res.mask[35:60, 20:60].all()


def _roi_choice_reference(mask, roi):
    """The ROI-overlap choice as a plain loop: every contour whose box meets the ROI drawn."""
    contours, _ = cv2.findContours(mask, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_NONE)
    r0, c0, r1, c1 = roi
    overlaps = []
    for c in contours:
        x, y, bw, bh = cv2.boundingRect(c)
        canvas = np.zeros((max(r1 - r0, 0), max(c1 - c0, 0)), np.uint8)
        if canvas.size and x < c1 and y < r1 and x + bw > c0 and y + bh > r0:
            cv2.drawContours(canvas, [c], -1, 1, thickness=cv2.FILLED, offset=(-c0, -r0))
        overlaps.append(int(canvas.sum()))
    best = max(overlaps)
    pool = [i for i, o in enumerate(overlaps) if o == best] if best > 0 else range(len(contours))
    perimeters = [cv2.arcLength(contours[i], True) for i in pool]
    return contours[list(pool)[int(np.argmax(perimeters))]]


def test_roi_overlap_choice_matches_the_plain_loop():
    """The one-candidate shortcut (no fill drawn) chooses as drawing every candidate does."""
    from exanav.pipeline.path_following.contour import _largest_contour

    rng = np.random.default_rng(5)
    kinds = {"one box meets the ROI": 0, "several": 0, "ROI in a hole": 0}
    for _ in range(600):
        h, w = (int(v) for v in rng.integers(6, 50, 2))
        mask = (rng.random((h, w)) < rng.uniform(0.05, 0.6)).astype(np.uint8)
        if rng.random() < 0.5:
            mask = cv2.morphologyEx(mask, cv2.MORPH_CLOSE, np.ones((3, 3), np.uint8))
        r0, c0 = int(rng.integers(-2, h)), int(rng.integers(-2, w))
        roi = (r0, c0, int(rng.integers(r0, h + 3)), int(rng.integers(c0, w + 3)))
        contours, _ = cv2.findContours(mask, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_NONE)
        if len(contours) < 2:
            continue
        boxes = [cv2.boundingRect(c) for c in contours]
        n_meet = sum(x < roi[3] and y < roi[2] and x + bw > roi[1] and y + bh > roi[0]
                     for x, y, bw, bh in boxes)  # fmt: skip
        kinds["one box meets the ROI" if n_meet == 1 else "several"] += n_meet > 0
        np.testing.assert_array_equal(_largest_contour(mask, roi), _roi_choice_reference(mask, roi))
    # A ring around the ROI: no foreground inside the ROI, but the filled ring covers it.
    ring = np.zeros((40, 40), np.uint8)
    ring[5:35, 5:35] = 1
    ring[10:30, 10:30] = 0
    ring[0:2, 38:40] = 1  # a second, far contour
    roi = (15, 15, 25, 25)
    kinds["ROI in a hole"] += 1
    np.testing.assert_array_equal(_largest_contour(ring, roi), _roi_choice_reference(ring, roi))
    assert cv2.contourArea(_largest_contour(ring, roi)) > 500
    assert all(n > 0 for n in kinds.values()), kinds


def test_empty_mask_gives_no_contour():
    res = extract_path_contour(np.zeros((40, 40), np.uint8))
    assert not res.found and res.mask.sum() == 0 and res.contour.shape == (0, 2)
    with pytest.raises(ValueError, match="mask has shape"):
        extract_path_contour(np.zeros((4, 4, 3), np.uint8))


def test_middle_points_are_row_centres():
    region = np.zeros((10, 20), np.uint8)
    region[2:5, 4:11] = 1
    region[7, 15] = 1
    mids = middle_points(region)
    np.testing.assert_allclose(mids, [[2, 7.0], [3, 7.0], [4, 7.0], [7, 15.0]])
    assert middle_points(np.zeros((5, 5))).shape == (0, 2)
    assert middle_points(np.zeros((0, 5), np.uint8)).shape == (0, 2)


def test_middle_points_of_the_contour_equal_those_of_its_fill():
    # The follower reads the middle points from the final contour's points: on every
    # region extract_path_contour gives (blobs, one-pixel spurs and lines, frame edges,
    # U shapes with two runs per row) they must equal the scan of the filled mask.
    rng = np.random.default_rng(11)
    checked = 0
    for trial in range(400):
        h, w = int(rng.integers(1, 50)), int(rng.integers(1, 50))
        m = rng.random((h, w)) < rng.uniform(0.1, 0.9)
        if trial % 3:
            m = cv2.GaussianBlur(255 * m.astype(np.uint8), (0, 0), rng.uniform(0.3, 2.5)) > 127
        roi = (h // 2, w // 4, h, w - w // 4) if trial % 4 == 1 else None
        widen = 2.0 if trial % 5 == 2 else None
        res = extract_path_contour(m.astype(np.uint8), int(rng.choice([0, 3, 7])),
                                   roi=roi, widen=widen)  # fmt: skip
        got = middle_points_of_contour(res.contour)
        np.testing.assert_array_equal(got, middle_points(res.mask))
        checked += res.found
    assert checked > 200
    u = np.zeros((12, 15), np.uint8)
    u[2:11, 2:5] = u[2:11, 10:13] = u[8:11, 2:13] = 1  # two runs per row above the bend
    res = extract_path_contour(u, 0)
    np.testing.assert_array_equal(middle_points_of_contour(res.contour), middle_points(u))
    assert middle_points_of_contour(np.zeros((0, 2), np.int32)).shape == (0, 2)


@pytest.mark.parametrize("kind", ["01", "bool", "255", "float"])
def test_row_scans_agree_with_a_per_row_reference_for_every_mask_type(kind):
    # middle_points and cut_where_widening read 0/1 uint8 regions on a faster path:
    # every mask type must give what a plain per-row loop gives.
    from exanav.pipeline.path_following.contour import cut_where_widening

    rng = np.random.default_rng(3)
    for _ in range(20):
        m = (rng.random((30, 25)) < rng.uniform(0.05, 0.6)) & (rng.random((30, 1)) < 0.8)
        region = {"01": m.astype(np.uint8), "bool": m, "255": 255 * m.astype(np.uint8),
                  "float": 0.5 * m}[kind]  # fmt: skip
        ref = [(r, 0.5 * (np.flatnonzero(row)[0] + np.flatnonzero(row)[-1]))
               for r, row in enumerate(m) if row.any()]  # fmt: skip
        np.testing.assert_array_equal(middle_points(region), np.reshape(ref, (-1, 2)))
        # cut_where_widening: the first kept row from a direct scan up from the bottom.
        up = m.sum(axis=1)[::-1]
        expect, seen, narrowest = 0, 0, np.inf
        for i, width in enumerate(up):
            if width == 0:
                if seen:
                    break
                continue
            if seen >= 3 and width > 3.0 * narrowest:
                expect = len(up) - i
                break
            seen, narrowest = seen + 1, min(narrowest, width)
        assert cut_where_widening(region, 3.0) == expect


# -- control -----------------------------------------------------------------------------
KW = {"alpha": 0.01, "beta": 0.1, "max_v": 10.0, "max_w": 10.0}


def test_control_law_signs_follow_rep103():
    centred = control_law(np.full(10, 49.5), 100, **KW)
    assert centred.w == 0.0 and centred.v == pytest.approx(1.0)
    right = control_law(np.full(10, 59.5), 100, **KW)  # path right of centre
    assert right.w == pytest.approx(-1.0)  # turn right (clockwise)
    assert right.v == pytest.approx(1.0 - 1.0)
    left = control_law(np.full(10, 39.5), 100, **KW)
    assert left.w == pytest.approx(1.0)


def test_control_law_mirrors_and_clips():
    x = np.array([10.0, 20.0, 70.0])
    a = control_law(x, 100, **KW)
    b = control_law(99.0 - x, 100, **KW)
    assert a.w == -b.w and a.v == b.v
    c = control_law(np.full(100, 99.0), 100, alpha=1.0, beta=1.0, max_v=0.5, max_w=1.5)
    assert c.w == -1.5 and c.v == 0.0
    assert control_law(np.zeros(0), 100, **KW) == control_law(np.zeros(0), 10, **KW)
    assert control_law(np.zeros(0), 100, **KW).v == 0.0
    with pytest.raises(ValueError, match="width=0"):
        control_law(x, 0, **KW)
    with pytest.raises(ValueError, match="beta=-1"):
        control_law(x, 100, alpha=1.0, beta=-1, max_v=1.0, max_w=1.0)


# -- overlay -----------------------------------------------------------------------------
def test_overlay_draws_figure_4_5_elements():
    frame = np.full((120, 160, 3), 128, np.uint8)
    contour = np.array([[40, 100], [120, 100], [100, 60], [60, 60]], np.int32)
    out = draw_overlay(
        frame,
        roi=(100, 56, 120, 104),
        horizon_row=50,
        contour=contour,
        midpoints=np.array([[70.0, 80.0]]),
        v_frac=0.5,
        w_frac=-0.5,
    )
    assert frame.max() == 128  # the input is not modified
    assert tuple(out[50, 150]) == YELLOW
    assert tuple(out[110, 56]) == GREEN
    assert (out == np.array(BLUE, np.uint8)).all(axis=2).sum() > 50
    assert tuple(out[70, 80]) == YELLOW
    # Speed bars: the v bar is half full; a right turn (w < 0) fills right of centre.
    bar_row = 3 + 1
    assert (out[bar_row, 3 : 3 + 20] == 255).all()
    assert (out[bar_row, 3 + 25 : 3 + 40] == 40).all()
    w_row = 3 + 4 + 3 + 1
    assert (out[w_row, 3 + 21 : 3 + 28] == 255).all()
    assert (out[w_row, 3 + 5 : 3 + 18] == 40).all()
    with pytest.raises(ValueError, match="frame has shape"):
        draw_overlay(
            frame[..., 0],
            roi=None,
            horizon_row=None,
            contour=contour,
            midpoints=np.zeros((0, 2)),
            v_frac=0,
            w_frac=0,
        )
    assert cv2 is not None


# -- Warp distance back end ----------------------------------------------------------------
def _random_models(rng, n):
    mean = np.column_stack([rng.uniform(0, 360, n), rng.uniform(0, 1, n), rng.uniform(0, 1, n)])
    a = rng.normal(size=(n, 3, 3)) * np.array([10.0, 0.05, 0.05])[:, None]
    cov = a @ np.swapaxes(a, 1, 2)
    cov[: n // 4] = 0.0  # single-pixel segments: the floor alone
    return mean, cov


def test_roi_spread_is_the_coverage_weighted_mixture_variance():
    from exanav.pipeline.path_following.model import PathModel, roi_spread

    merged = _models(
        [[350.0, 0.2, 0.4], [10.0, 0.4, 0.8], [100.0, 0.9, 0.9]],
        [[4.0, 1e-3, 2e-3], [16.0, 3e-3, 4e-3], [1.0, 1.0, 1.0]],
        [10, 10, 10],
    )
    path = PathModel(merged, np.array([0.5, 0.5, 0.05]), np.array([True, True, False]), [])
    # Hues 350 and 10 are 20 deg apart on the circle: mean deviation +-10 deg.
    np.testing.assert_allclose(roi_spread(path), [10.0 + 100.0, 2e-3 + 0.01, 3e-3 + 0.04])
    none = PathModel(merged, np.zeros(3), np.zeros(3, bool), [])
    assert roi_spread(none).tolist() == [0.0, 0.0, 0.0]


def test_graph_segmenter_without_contrib_says_what_to_install(monkeypatch):
    import cv2

    from exanav.pipeline.path_following.segmentation import graph_segment

    monkeypatch.delattr(cv2, "ximgproc")
    image = np.zeros((32, 32, 3), np.uint8)
    with pytest.raises(ImportError, match="opencv-contrib-python-headless"):
        graph_segment(image)


def test_perspective_cut_removes_what_widens_above_a_neck():
    from exanav.pipeline.path_following.contour import cut_where_widening

    region = np.zeros((60, 80), np.uint8)
    for r in range(30, 60):  # a path narrowing upwards, 40 px at the bottom to 12 px
        half = 6 + (r - 30) * 14 // 30
        region[r, 40 - half : 40 + half] = 1
    assert cut_where_widening(region, 3.0) == 0  # a plain path keeps every row
    region[28:30, 38:42] = 1  # a 4 px neck...
    region[5:28, 0:80] = 1  # ...under a tree band as wide as the frame
    assert cut_where_widening(region, 3.0) == 28
    res = extract_path_contour(region, 0, widen=3.0)
    assert res.mask[:28].sum() == 0 and res.mask[30:].sum() == region[30:].sum()
    assert extract_path_contour(region, 0).mask[:28].sum() > 0  # the thesis keeps it
    with pytest.raises(ValueError, match=r"widen=1\.0"):
        cut_where_widening(region, 1.0)
    with pytest.raises(ValueError, match=r"widen=0\.5"):
        THESIS.override(widen=0.5)


def test_the_inverse_slowdown_slows_for_a_turn_but_never_stops():
    """v = (beta n)^2 / (beta n + |w|): the thesis's speed and first-order slope at w = 0,
    a positive speed however sharp the turn, and the same w as the printed formula."""
    kw = dict(alpha=1e-3, beta=0.02, max_v=5.0, max_w=50.0)
    n = 20
    speed = kw["beta"] * n
    for offset in (0.0, 0.5, 5.0, 40.0, 400.0):
        x = np.full(n, 49.5 - offset)
        inv = control_law(x, 100, slowdown="inverse", **kw)
        sub = control_law(x, 100, slowdown="subtract", **kw)
        assert inv.w == sub.w
        assert inv.v == pytest.approx(speed * speed / (speed + abs(inv.w)))
        assert inv.v > 0 and inv.v >= sub.v
    tiny = control_law(np.full(n, 49.0), 100, slowdown="inverse", **kw)
    assert speed - tiny.v == pytest.approx(abs(tiny.w), rel=0.05)  # dv/d|w| = -1 near 0
    with pytest.raises(ValueError, match="slowdown"):
        control_law(np.full(n, 49.5), 100, slowdown="brake", **kw)
