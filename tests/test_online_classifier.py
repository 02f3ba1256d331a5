"""The online per-segment classifier: features, training and decisions against NumPy, the
devices against each other, and its place in the follower."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from exanav.kernels.segment_features import FEATURE_NAMES, OnlineBuffers, online_classify
from exanav.pipeline.path_following import PathFollower
from exanav.pipeline.path_following.config import (
    ROBUST,
    ClassifyConfig,
    OnlineConfig,
    method_config,
)
from exanav.pipeline.path_following.segmentation import graph_segment
from tests import path_refs
from tests.kernel_refs import natural_images
from tests.scenes import iou, make_scene

ALL = (True,) * 10
APPEARANCE = tuple(i < 5 for i in range(10))


# The CPU/CUDA parity tests also run where OpenCV lacks contrib (the GPU machines): there
# the follower segments by Quick shift, and the kernel tests take colour-quantised
# connected regions as their segments (the features and the training take any labelling).
HAS_GRAPH = hasattr(cv2, "ximgproc")
SEGMENTER = "graph" if HAS_GRAPH else "quickshift"
requires_graph = pytest.mark.skipif(not HAS_GRAPH, reason="cv2.ximgproc (contrib OpenCV) missing")


def _segmented(img: np.ndarray, k: float = 140.0) -> np.ndarray:
    blurred = cv2.medianBlur(img, 5)
    if HAS_GRAPH:
        labels, _ = graph_segment(blurred, k, sigma=0.0, min_size=50)
        return labels.astype(np.int32)
    q = (blurred // 64).astype(np.int32)
    code = q[..., 0] * 16 + q[..., 1] * 4 + q[..., 2]
    labels, start = np.zeros(code.shape, np.int32), 0
    for c in np.unique(code):
        n, parts = cv2.connectedComponents((code == c).astype(np.uint8), connectivity=4)
        inside = parts > 0
        labels[inside] = parts[inside] - 1 + start
        start += n - 1
    return labels


def _case(name: str = "coffee") -> tuple[np.ndarray, np.ndarray, np.ndarray, float]:
    """A natural image, its graph segments, the segments of a bottom-centre ROI as positives."""
    img = np.ascontiguousarray(natural_images()[name][::2, ::2])
    labels = _segmented(img)
    h, w = labels.shape
    roi = labels[int(0.8 * h):, int(0.4 * w): int(0.6 * w)]
    return img, labels, np.unique(roi), 0.5 * (int(0.4 * w) + int(0.6 * w) - 1)


@pytest.mark.parametrize("name", ["coffee", "astronaut", "chelsea"])
def test_features_match_the_numpy_reference(device, name):
    img, labels, pos, col = _case(name)
    got = online_classify(img, labels, pos, roi_col=col, device=device)
    ref = path_refs.online_features(img, labels, col)
    assert got.table.shape == (labels.max() + 1, 13)
    np.testing.assert_array_equal(got.table[:, 10:], ref[:, 10:])  # counts and flags: exact
    np.testing.assert_allclose(got.table, ref, rtol=1e-12, atol=1e-12)


def test_features_of_known_segments():
    """Two flat halves and a textured block: every feature by hand."""
    img = np.zeros((40, 60, 3), np.uint8)
    img[:, :30] = (200, 100, 100)
    img[:, 30:] = (50, 50, 150)
    checker = (np.add.outer(np.arange(10) // 2, np.arange(20) // 2) % 2).astype(np.uint8) * 100
    img[30:, 20:40] = checker[..., None]
    labels = np.zeros((40, 60), np.int32)
    labels[:, 30:] = 1
    labels[30:, 20:40] = 2
    t = online_classify(img, labels, np.array([2]), roi_col=29.5, device="cpu").table
    np.testing.assert_allclose(t[0, :3], [0.5, 0.25, 400 / 765])
    np.testing.assert_allclose(t[1, :4], [0.2, 0.2, 250 / 765, 2 / 3])
    assert t[0, 4] < 0.05 and t[2, 4] > 1.0  # flat but for its borders; a checkerboard
    assert t[0, 10] == 30 * 40 - 10 * 10 and t[2, 10] == 200
    np.testing.assert_allclose(t[2, 5], 34.5 / 39)  # rows 30..39
    np.testing.assert_allclose(t[2, 6], 0.0)  # centred on the ROI column
    np.testing.assert_allclose(t[2, [7, 8, 9]], [200 / 2400, np.log(2.0), 1.0])
    assert (t[0, 11], t[1, 11], t[2, 11]) == (1.0, 1.0, 0.0)  # side borders
    assert (t[0, 12], t[2, 12]) == (1.0, 0.0)  # the crop's top row


@pytest.mark.parametrize("ridge, use, pixels", [(1.0, ALL, False), (0.1, APPEARANCE, True),
                                                (10.0, ALL, True)])  # fmt: skip
def test_training_and_decisions_match_the_numpy_reference(device, ridge, use, pixels):
    img, labels, pos, col = _case("astronaut")
    got = online_classify(img, labels, pos, roi_col=col, ridge=ridge, use=use,
                          pixel_weights=pixels, negative_rows=0.8, device=device)  # fmt: skip
    target = path_refs.online_targets(got.table, pos, 0.8)
    np.testing.assert_array_equal(got.target, target)
    assert got.counts == (int((target == 1).sum()), int((target == 0).sum()))
    assert min(got.counts) > 0
    model = path_refs.train_online(got.table, target, ridge=ridge, iterations=8, use=use,
                                   pixel_weights=pixels)  # fmt: skip
    np.testing.assert_allclose(got.model, model, rtol=1e-7, atol=1e-9)
    prob, decided = path_refs.decide_online(got.table, target, model, threshold=0.5, use=use)
    np.testing.assert_allclose(got.prob, prob, atol=1e-9)
    sure = np.abs(prob - 0.5) > 1e-6
    np.testing.assert_array_equal(got.decided[sure], decided[sure])
    np.testing.assert_array_equal(got.mask, got.decided[labels])


def test_unused_features_get_no_weight_and_a_larger_ridge_shrinks_the_rest():
    img, labels, pos, col = _case("chelsea")
    weak = online_classify(img, labels, pos, roi_col=col, ridge=0.1, use=APPEARANCE, device="cpu")
    strong = online_classify(img, labels, pos, roi_col=col, ridge=10.0, use=APPEARANCE,
                             device="cpu")  # fmt: skip
    assert np.all(weak.model[6:11] == 0.0) and np.all(strong.model[6:11] == 0.0)
    assert np.linalg.norm(strong.model[1:6]) < np.linalg.norm(weak.model[1:6])


def test_the_classifier_separates_a_path_from_its_verge():
    """A grey path widening to the bottom between textured green verges: trained on the
    ROI's segment and the verge at the borders, it calls the unseen path segments path."""
    rng = np.random.default_rng(3)
    h, w = 120, 160
    img = np.zeros((h, w, 3), np.uint8)
    green = rng.integers(0, 90, (h, w))
    img[..., 0], img[..., 1], img[..., 2] = 30 + green // 3, 90 + green, 20 + green // 4
    labels = np.zeros((h, w), np.int32)
    labels[:, w // 2:] = 1  # two verge halves
    lab = 2
    for band in range(4):  # the path in four bands, narrowing upwards
        r0, r1 = band * h // 4, (band + 1) * h // 4
        half = 10 + 12 * band
        tone = 130 + 10 * band  # a little brighter near the robot
        img[r0:r1, w // 2 - half: w // 2 + half] = (tone, tone - 5, tone - 15)
        labels[r0:r1, w // 2 - half: w // 2 + half] = lab
        lab += 1
    res = online_classify(img, labels, np.array([5]), roi_col=(w - 1) / 2, negative_rows=1.0,
                          device="cpu")  # fmt: skip
    assert res.counts == (1, 2)
    np.testing.assert_array_equal(res.decided, [0, 0, 1, 1, 1, 1])


def test_without_negatives_only_the_positives_are_path():
    img, labels, pos, col = _case("coffee")
    res = online_classify(img, labels, pos, roi_col=col, negative_rows=1e-6, device="cpu")
    assert res.counts[1] == 0
    np.testing.assert_array_equal(np.flatnonzero(res.decided), np.unique(pos))
    assert np.all(res.model[:21] == 0.0)


def test_excluded_segments_are_never_negatives():
    img, labels, pos, col = _case("coffee")
    base = online_classify(img, labels, pos, roi_col=col, negative_rows=1.0, device="cpu")
    negatives = np.flatnonzero(base.target == 0)
    exclude = np.zeros(labels.max() + 1, bool)
    exclude[negatives[::2]] = True
    res = online_classify(img, labels, pos, roi_col=col, negative_rows=1.0, exclude=exclude,
                          device="cpu")  # fmt: skip
    np.testing.assert_array_equal(np.flatnonzero(res.target == 0), negatives[1::2])


def test_same_inputs_same_answers():
    img, labels, pos, col = _case("astronaut")
    a = online_classify(img, labels, pos, roi_col=col, device="cpu")
    b = online_classify(img, labels, pos, roi_col=col, device="cpu")
    for x, y in ((a.table, b.table), (a.model, b.model), (a.prob, b.prob), (a.mask, b.mask)):
        np.testing.assert_array_equal(x, y)


def test_cpu_and_cuda_agree(cuda_device):
    for name in ("coffee", "astronaut"):
        img, labels, pos, col = _case(name)
        cpu = online_classify(img, labels, pos, roi_col=col, negative_rows=0.8, device="cpu")
        gpu = online_classify(img, labels, pos, roi_col=col, negative_rows=0.8,
                              device=cuda_device)  # fmt: skip
        np.testing.assert_array_equal(cpu.table[:, 10:], gpu.table[:, 10:])
        np.testing.assert_allclose(cpu.table, gpu.table, rtol=1e-14, atol=1e-15)
        np.testing.assert_array_equal(cpu.target, gpu.target)
        np.testing.assert_allclose(cpu.model, gpu.model, rtol=1e-11, atol=1e-12)
        np.testing.assert_array_equal(cpu.decided, gpu.decided)
        np.testing.assert_array_equal(cpu.mask, gpu.mask)


def test_cuda_follower_matches_the_cpu_with_the_classifier_on(cuda_device):
    config = method_config("robust", segmenter=SEGMENTER, online_exclude_matched=True)
    frames = [make_scene(kind, seed=1).image for kind in ("straight", "curved_left", "shadow")]
    cpu, gpu = PathFollower(config, device="cpu"), PathFollower(config, device=cuda_device)
    for frame in frames + frames:  # the second round replays recorded graphs on CUDA
        a, b = cpu.step(frame), gpu.step(frame)
        np.testing.assert_array_equal(a.mask, b.mask)
        assert a.command == b.command


@pytest.mark.parametrize("kwargs, match", [
    ({"ridge": 0.0}, r"ridge=0\.0 must be > 0"),
    ({"iterations": 0}, r"iterations=0 must be an int in 1\.\.50"),
    ({"negative_rows": 1.5}, r"negative_rows=1\.5 must be a fraction"),
    ({"threshold": 1.0}, r"threshold=1\.0 must be a probability"),
    ({"use": (False,) * 10}, r"use=.* must be 10 feature flags"),
    ({"positives": np.array([999])}, r"positives must be labels in 0\.\."),
    ({"exclude": np.zeros(3, bool)}, r"exclude must hold one flag per label"),
])  # fmt: skip
def test_bad_inputs_name_the_argument(kwargs, match):
    img, labels, pos, col = _case("coffee")
    args = {"positives": pos, **kwargs}
    with pytest.raises(ValueError, match=match):
        online_classify(img, labels, roi_col=col, device="cpu", **args)


def test_bad_images_are_refused():
    img, labels, pos, col = _case("coffee")
    with pytest.raises(ValueError, match=r"rgb must be \(H, W, 3\) uint8"):
        online_classify(img.astype(np.float32), labels, pos, roi_col=col, device="cpu")
    with pytest.raises(ValueError, match=r"labels must be \(H, W\) integers"):
        online_classify(img, labels[:-1], pos, roi_col=col, device="cpu")
    with pytest.raises(ValueError, match=r"segments=0 must be an int"):
        OnlineBuffers("cpu", segments=0)


# -- configuration -----------------------------------------------------------------------
def test_online_settings_by_name_switch_the_classifier_on():
    assert ROBUST.classify.online is None
    on = method_config("robust", online_ridge=0.1)
    assert on.classify.online == OnlineConfig(ridge=0.1)
    assert method_config("robust", **{"classify.online.ridge": 0.1}) == on
    both = method_config("robust", online_ridge=0.1, online_features="appearance")
    assert both.classify.online == OnlineConfig(ridge=0.1, features="appearance")
    assert both.override(**{"classify.online": None}).classify.online is None
    assert on.override(online_combine="and").classify.online.ridge == 0.1
    assert OnlineConfig(features="appearance").use == APPEARANCE
    assert len(FEATURE_NAMES) == len(OnlineConfig().use)


@pytest.mark.parametrize("kwargs, match", [
    ({"ridge": -1.0}, r"classify\.online\.ridge=-1\.0 must be > 0"),
    ({"iterations": 2.5}, r"classify\.online\.iterations=2\.5 must be an int"),
    ({"negative_rows": 0.0}, r"classify\.online\.negative_rows=0\.0"),
    ({"threshold": 0.0}, r"classify\.online\.threshold=0\.0"),
    ({"features": "colour"}, r"classify\.online\.features='colour' is not known; use one of all"),
    ({"combine": "or"}, r"classify\.online\.combine='or' is not known; use one of replace"),
])  # fmt: skip
def test_online_config_errors_name_the_field(kwargs, match):
    with pytest.raises(ValueError, match=match):
        OnlineConfig(**kwargs)
    with pytest.raises(ValueError, match=r"classify\.online=0\.1 must be an OnlineConfig"):
        ClassifyConfig(online=0.1)  # type: ignore[arg-type]


# -- in the follower -----------------------------------------------------------------------
@requires_graph
@pytest.mark.parametrize("kind", ["straight", "curved_left", "curved_right", "shadow"])
def test_follower_with_the_classifier_finds_the_synthetic_paths(kind):
    scene = make_scene(kind, seed=0)
    config = method_config("robust", segmenter="graph", online_exclude_matched=True,
                           online_features="appearance", online_negative_rows=1.0)  # fmt: skip
    result = PathFollower(config, device="cpu").step(scene.image)
    assert result.status in ("ok", "low_confidence")
    assert iou(result.mask, scene.mask) > 0.7
    if scene.expected_sign:
        assert np.sign(result.w) == scene.expected_sign


@requires_graph
def test_follower_falls_back_to_equation_4_3_without_negatives():
    """With negatives only above the crop, the classifier has none: eq. 4.3 decides."""
    frame = make_scene("straight", seed=2).image
    plain = PathFollower(method_config("robust", segmenter="graph"), device="cpu").step(frame)
    config = method_config("robust", segmenter="graph", online_negative_rows=1e-6)
    online = PathFollower(config, device="cpu").step(frame)
    np.testing.assert_array_equal(online.mask, plain.mask)
    assert online.command == plain.command


@requires_graph
def test_and_keeps_only_what_both_classifiers_call_path(monkeypatch):
    from exanav.pipeline.path_following import follower as follower_module

    seen = []
    real = follower_module.extract_path_contour

    def spy(crop_mask, *args, **kwargs):
        seen.append(crop_mask.copy())
        return real(crop_mask, *args, **kwargs)

    monkeypatch.setattr(follower_module, "extract_path_contour", spy)
    frame = make_scene("curved_left", seed=4).image
    cfg = {"segmenter": "graph", "online_negative_rows": 1.0}
    for config in (method_config("robust", segmenter="graph"), method_config("robust", **cfg),
                   method_config("robust", online_combine="and", **cfg)):  # fmt: skip
        PathFollower(config, device="cpu").step(frame)
    plain, alone, both = seen
    np.testing.assert_array_equal(both, plain & alone)
    assert both.sum() < plain.sum() or both.sum() < alone.sum() or np.array_equal(plain, alone)


def test_the_adaptive_preset_is_robust_with_the_classifier_on():
    adaptive = method_config("adaptive")
    assert adaptive.classify.online == OnlineConfig()
    assert adaptive.replace(classify=ROBUST.classify) == ROBUST
    assert method_config("adaptive", **{"classify.online": None}) == ROBUST
