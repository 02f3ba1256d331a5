"""Tests of the robust preset's additions to the path follower.

Centre-weighted ROI coverage, temporal consistency across the frames
of a rendered campus sequence (:class:`exanav.robot.sim.Simulation`), and the follower against
the simulator's own path mask.
"""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from exanav.pipeline.path_following import PathFollower
from exanav.pipeline.path_following.config import method_config
from exanav.pipeline.path_following.follower import centre_weighted_roi_count
from exanav.pipeline.path_following.model import PathModel, SegmentModels, build_path_model
from tests.path_refs import blanket_models, classify_segments, match_segments
from tests.scenes import iou

#: Frame sizes per segmenter: Quick shift at 160x120 keeps the CPU suite fast.
SIZES = {"graph": (320, 240), "quickshift": (160, 120)}


# -- centre-weighted ROI coverage -----------------------------------------------------------
def test_centre_weighting_is_a_triangle_with_mean_one():
    labels = np.zeros((6, 10), np.int32)
    labels[:, :2] = 1  # the two outermost left columns
    labels[:, 4:6] = 2  # the two centre columns
    counts = centre_weighted_roi_count(labels, (1, 0, 5, 10), 4)
    # Column weights 0.1, 0.3, ..., 0.9, 0.9, ..., 0.1 scaled to a mean of 1 (x2).
    assert counts.sum() == pytest.approx(4 * 10)
    assert counts[1] == pytest.approx(4 * (0.2 + 0.6))
    assert counts[2] == pytest.approx(4 * (1.8 + 1.8))
    assert counts[3] == 0.0
    with pytest.raises(ValueError, match="selects no pixels"):
        centre_weighted_roi_count(labels, (3, 3, 3, 8), 4)


def test_centre_weighting_drops_verge_at_the_roi_side_below_coverage():
    # A verge segment filling the ROI's left 15 %: 0.15 of the ROI uniformly (kept with
    # c = 0.1), but only ~0.045 of it centre-weighted (dropped).
    labels = np.zeros((10, 100), np.int32)
    labels[:, :15] = 1
    uniform = np.bincount(labels.reshape(-1), minlength=2).astype(float)
    weighted = centre_weighted_roi_count(labels, (0, 0, 10, 100), 2)
    models = SegmentModels(
        uniform,
        np.array([[30.0, 0.4, 0.6], [100.0, 0.5, 0.3]]),
        np.array([np.diag([4.0, 1e-3, 1e-3])] * 2),
        uniform,
    )
    floor = (4.0, 1e-4, 1e-4)
    path_u = build_path_model(models, 1000, merge_floor=floor, coverage=0.1)
    assert path_u.kept.sum() == 2
    weighted_models = SegmentModels(models.count, models.mean, models.cov, weighted)
    path_w = build_path_model(weighted_models, 1000, merge_floor=floor, coverage=0.1)
    assert path_w.kept.sum() == 1
    assert path_w.models.mean[0, 0] == 30.0


@pytest.mark.parametrize(
    ("field", "value", "match"),
    [
        ("roi_weighting", "gauss", "roi_weighting='gauss'"),
        ("classify_floor_gain", 0.0, "classify.floor_gain=0.0 must be > 0, or None"),
        ("horizon_prior_frac", -1.0, r"horizon.prior_frac=-1.0 must be in \[0, 1\), or None"),
        ("temporal_alpha", 1.5, "temporal_alpha=1.5"),
    ],
)
def test_new_config_fields_are_validated(field, value, match):
    with pytest.raises(ValueError, match=match):
        method_config("thesis", **{field: value})


# -- rendered campus frames -------------------------------------------------------------------
@pytest.fixture(scope="module")
def campus():
    """Rendered campus frames along the start of the ``short`` route, per size.

    Returns ``{(W, H): [(rgb, mask), ...]}``: 8 frames 0.3 m apart on the centre line of
    the route's second leg, the robot looking along it.
    """
    from exanav.robot.sim import CameraConfig, Simulation
    from exanav.robot.types import Pose2D

    out = {}
    for size in sorted(set(SIZES.values())):
        sim = Simulation("campus", seed=0, device="cpu", camera=CameraConfig(*size))
        a, b = sim.route("short").waypoints[1:3]
        d = (b - a) / np.linalg.norm(b - a)
        theta = float(np.arctan2(d[1], d[0]))
        frames = []
        for s in 0.5 + 0.3 * np.arange(8):
            x, y = a + s * d
            frames.append(sim.render(Pose2D(float(x), float(y), theta)))
        out[size] = frames
    return out


@pytest.mark.parametrize("segmenter", ["graph", "quickshift"])
def test_follower_matches_the_simulators_path_mask(campus, segmenter, device):
    rgb, truth = campus[SIZES[segmenter]][0]
    follower = PathFollower(method_config("robust", segmenter=segmenter), device=device)
    result = follower.step(rgb)
    assert result.status == "ok", result.info
    score = iou(result.mask, truth)
    assert score >= 0.85, f"campus/{segmenter}: IoU {score:.3f}"


def _occlude_roi_with_grass(rgb: np.ndarray, truth: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Tile the verge's grass over the bottom centre (a transient: a leaf on the lens)."""
    h, w = truth.shape
    grass = rgb[int(0.42 * h) : int(0.5 * h), : int(0.12 * w)]
    ph, pw = int(0.25 * h), int(0.3 * w)
    patch = np.tile(grass, (ph // grass.shape[0] + 1, pw // grass.shape[1] + 1, 1))[:ph, :pw]
    out, mask = rgb.copy(), truth.copy()
    c0 = w // 2 - pw // 2
    out[h - ph :, c0 : c0 + pw] = patch
    mask[h - ph :, c0 : c0 + pw] = 0
    return out, mask


def test_temporal_smoothing_rides_out_a_corrupted_frame(campus, device):
    frames = list(campus[SIZES["quickshift"]])
    frames[4] = _occlude_roi_with_grass(*frames[4])
    scores = {}
    for alpha in (0.0, 0.4):
        cfg = method_config("robust", segmenter="graph", temporal_alpha=alpha)
        follower = PathFollower(cfg, device=device)
        scores[alpha] = [iou(follower.step(rgb).mask, truth) for rgb, truth in frames]
    # Frame by frame, the grass in the ROI becomes the path model and the path is lost;
    # with smoothing the path of the frames before it holds.
    assert scores[0.0][4] < 0.3, scores
    assert scores[0.4][4] > 0.5, scores
    assert np.mean(scores[0.4]) > np.mean(scores[0.0])
    assert min(scores[0.4][5:]) >= 0.85, scores


def test_reset_forgets_the_sequence_and_a_still_frame_is_a_fixed_point(campus, device):
    frames = campus[SIZES["quickshift"]]
    cfg = method_config("robust", segmenter="graph", temporal_alpha=0.4)
    smooth = PathFollower(cfg, device=device)
    single = PathFollower(method_config("robust", segmenter="graph"), device=device)
    for rgb, _ in frames[:3]:
        smooth.step(rgb)
    smooth.reset()
    still = frames[6][0]
    first = smooth.step(still)
    alone = single.step(still)
    np.testing.assert_array_equal(first.mask, alone.mask)
    assert first.horizon_row == alone.horizon_row
    again = smooth.step(still)  # the same frame again: the smoothed mask does not move
    np.testing.assert_array_equal(again.mask, alone.mask)
    # A new frame size starts a new sequence by itself.
    big = cv2.resize(still, (320, 240), interpolation=cv2.INTER_LINEAR)
    assert smooth.step(big).mask.shape == (240, 320)


# -- the veto and blanket models (freiburg_nb2) ------------------------------------------------
def _two_segments() -> tuple[SegmentModels, PathModel]:
    cov = np.zeros((2, 3, 3))
    segs = SegmentModels(
        np.array([100.0, 100.0]), np.array([[30.0, 0.4, 0.5], [32.0, 0.42, 0.52]]), cov,
        np.array([50.0, 0.0]),
    )
    path = build_path_model(segs, 50, merge_floor=(1.0, 1e-4, 1e-4), coverage=0.1)
    return segs, path


def test_match_segments_is_the_classification_per_model_and_honours_a_veto():
    segs, path = _two_segments()
    kw = {"classify_floor": (400.0, 0.01, 0.01)}
    match = match_segments(segs, path, **kw)
    assert match.shape == (2, 1) and match.all()
    np.testing.assert_array_equal(classify_segments(segs, path, **kw), match.any(axis=1))
    veto = np.array([[False], [True]])
    np.testing.assert_array_equal(match_segments(segs, path, veto=veto, **kw)[:, 0],
                                  [True, False])
    with pytest.raises(ValueError, match="veto has shape"):
        match_segments(segs, path, veto=np.zeros((2, 2), bool), **kw)


def test_blanket_models_flags_a_model_covering_the_width_on_most_rows():
    labels = np.zeros((10, 20), np.int32)
    for r in range(10):  # segment 1: a path widening from 2 px at the top to 20 at the bottom
        half = 1 + r
        labels[r, 10 - half : 10 + half] = 1
    match = np.array([[True, False, True], [True, True, False]])  # verge+path, path, verge
    blanket = blanket_models(match, labels, 0.5)
    np.testing.assert_array_equal(blanket, [True, False, False])
    # The path alone spans the width only on its last row; the verge alone never does.
    np.testing.assert_array_equal(blanket_models(match, labels, 0.0), [True, True, False])
    with pytest.raises(ValueError, match=r"max_rows=1\.5"):
        blanket_models(match, labels, 1.5)
    with pytest.raises(ValueError, match="labels must lie in"):
        blanket_models(match[:1], labels, 0.5)


def _verge_scene(seed: int = 0, w: int = 160, h: int = 120) -> tuple[np.ndarray, np.ndarray]:
    """freiburg_nb2 in miniature: the robot at a trail's left edge, on a dark evening.

    HSV colours near the photo's: the trail (29.5 deg, 0.44, 0.174), a darker, redder verge
    on the left (40 deg, 0.52, 0.11) and greener grass on the right (56 deg, 0.54, 0.127),
    a smooth sky above; the ROI holds trail and verge. Returns (rgb, trail mask).
    """

    def rgb(hue: float, s: float, v: float) -> np.ndarray:
        px = np.uint8([[[round(hue / 2), round(s * 255), round(v * 255)]]])
        return cv2.cvtColor(px, cv2.COLOR_HSV2RGB)[0, 0].astype(np.float64)

    rng = np.random.default_rng(seed)
    img = np.empty((h, w, 3))
    hor = int(0.3 * h)
    img[:hor] = (185.0, 190.0, 205.0)
    yy, xx = np.mgrid[0:h, 0:w]
    t = (yy - hor) / (h - 1 - hor)
    left, right = (0.6 - 0.13 * t) * w, (0.64 + 0.1 * t) * w
    ground = yy >= hor
    trail = ground & (xx >= left) & (xx <= right)
    img[trail] = rgb(29.5, 0.44, 0.174)
    img[ground & (xx < left)] = rgb(40.0, 0.52, 0.11)
    img[ground & (xx > right)] = rgb(56.0, 0.54, 0.127)
    img += rng.normal(0.0, 2.0, img.shape)
    return np.clip(img, 0, 255).astype(np.uint8), trail.astype(np.uint8)


@pytest.mark.parametrize("segmenter", ["graph", "quickshift"])
def test_the_verge_blanket_is_dropped_and_the_trail_steers_right(segmenter, device):
    rgb, truth = _verge_scene()
    robust = PathFollower(method_config("robust", segmenter=segmenter), device=device)
    result = robust.step(rgb)
    assert iou(result.mask, truth) >= 0.9 and result.w < 0, (iou(result.mask, truth), result.w)
    # Without both changes the verge model (which matches the trail too) blankets the
    # ground: w = 0. The blanket test alone drops it, but the trail model still matches the
    # verge (1.6x darker, less blue: the veto's case) and the left side pulls w > 0.
    off = {"shadow_veto_shift": None, "blanket_rows": None}
    before = PathFollower(method_config("robust", segmenter=segmenter, **off), device=device)
    assert iou(before.step(rgb).mask, truth) < 0.3
    half = PathFollower(
        method_config("robust", segmenter=segmenter, shadow_veto_shift=None), device=device
    )
    assert half.step(rgb).w > 0
