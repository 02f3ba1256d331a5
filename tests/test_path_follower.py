"""End-to-end tests of the chapter 4 path follower on synthetic scenes (tests/scenes.py)."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from exanav.pipeline.navigator import Navigator, NavigatorOutput
from exanav.pipeline.path_following import PathFollower, PathResult
from exanav.pipeline.path_following.config import THESIS
from exanav.pipeline.path_following.follower import STAGES, resolve_blur
from exanav.pipeline.path_following.segmentation import graph_segment, resolve_segmenter
from exanav.robot.types import Pose2D
from tests.scenes import KINDS, iou, make_scene

# The graph segmenter needs the contrib OpenCV (installed by pyproject; the GPU machine's
# OpenCV lacks it, so these cases are skipped there and run everywhere else).
requires_graph = pytest.mark.skipif(
    not hasattr(cv2, "ximgproc"), reason="cv2.ximgproc (contrib OpenCV) missing"
)

# Quick shift runs at 160x120 to keep the CPU suite fast; graph at the thesis's 320x240.
SIZES = {"graph": (320, 240), "quickshift": (160, 120)}
SCENES = [k for k in KINDS if k != "black"]


def _follower(segmenter: str, device: str) -> PathFollower:
    # Cheap: kernels compile once per process (Warp's module cache), not per follower.
    return PathFollower(THESIS.override(segmenter=segmenter), device=device)


def _sign(x: float) -> int:
    return int(np.sign(x))


@pytest.mark.parametrize("segmenter", ["graph", "quickshift"])
@pytest.mark.parametrize("kind", SCENES)
def test_scene_mask_and_steering(kind, segmenter, device):
    w, h = SIZES[segmenter]
    scene = make_scene(kind, w, h, seed=1)
    result = _follower(segmenter, device).step(scene.image)
    assert result.status == "ok", result.info
    assert result.mask.shape == (h, w)
    assert set(np.unique(result.mask)) <= {0, 1}
    assert result.mask[: result.horizon_row].sum() == 0
    score = iou(result.mask, scene.mask)
    if kind != "obstacle":
        assert score >= 0.9, f"{kind}/{segmenter}: IoU {score:.3f}"
    if scene.expected_sign:
        assert _sign(result.w) == scene.expected_sign, f"{kind}: w={result.w}"
    assert result.v >= 0.0
    assert result.n_midpoints > 0.5 * (h - result.horizon_row)


@pytest.mark.parametrize("segmenter", ["graph", "quickshift"])
def test_obstacle_on_the_left_steers_right(segmenter, device):
    w, h = SIZES[segmenter]
    follower = _follower(segmenter, device)
    straight = make_scene("straight", w, h, seed=2)
    clear = follower.step(straight.image)
    scene = make_scene("obstacle", w, h, seed=2)
    blocked = follower.step(scene.image)
    # alpha is per pixel of summed offset: the law's output scales with (w / 320)^2.
    assert blocked.w < 0 and blocked.w < clear.w - 0.05 * (w / 320) ** 2
    # The part of the path the obstacle stands on is cut out of the path region.
    box = (straight.mask == 1) & (scene.mask == 0)
    assert box.sum() > 100
    assert blocked.mask[box].mean() < 0.1


@pytest.mark.parametrize("segmenter", ["graph", "quickshift"])
def test_mirrored_frame_mirrors_the_steering(segmenter, device):
    w, h = SIZES[segmenter]
    follower = _follower(segmenter, device)
    scene = make_scene("offset_left", w, h, seed=3)
    a = follower.step(scene.image)
    b = follower.step(np.ascontiguousarray(scene.image[:, ::-1]))
    assert _sign(a.w) == -_sign(b.w) != 0
    assert abs(a.w + b.w) <= 0.15 * abs(a.w)
    assert iou(a.mask[:, ::-1], b.mask) > 0.95


@requires_graph
def test_larger_frames_work(device):
    scene = make_scene("curved_right", 640, 480, seed=4)
    result = _follower("graph", device).step(scene.image)
    assert result.status == "ok"
    assert iou(result.mask, scene.mask) >= 0.9
    assert result.w < 0


@requires_graph
def test_all_black_frame_is_no_path(device):
    for segmenter in ("graph", "quickshift"):
        result = _follower(segmenter, device).step(make_scene("black", 160, 120).image)
        assert result.status == "no_path"
        assert result.v == 0.0 and result.w == 0.0
        assert result.mask.sum() == 0 and result.n_midpoints == 0


@pytest.mark.parametrize(
    ("frame", "match"),
    [
        (np.zeros((120, 160, 3), np.float32), "dtype float32; pass uint8"),
        (np.zeros((120, 160), np.uint8), "a grey frame"),
        (np.zeros((120, 160, 1), np.uint8), "a grey frame"),
        (np.zeros((120, 160, 4), np.uint8), r"shape \(120, 160, 4\)"),
        (np.zeros((20, 160, 3), np.uint8), "160x20 px; the path follower needs at least 32x32"),
        ([[1, 2, 3]], "must be a numpy array"),
    ],
)
def test_bad_frames_are_rejected(frame, match, device):
    with pytest.raises(ValueError, match=match):
        _follower("graph", device).step(frame)


@requires_graph
def test_result_is_a_navigator_output_with_stage_timings(device):
    follower = _follower("graph", device)
    assert isinstance(follower, Navigator)
    out = follower.step(make_scene("straight", 160, 120).image, Pose2D(1.0, 2.0, 0.5))
    assert isinstance(out, NavigatorOutput) and isinstance(out, PathResult)
    assert tuple(out.timings_ms) == STAGES
    assert all(v >= 0.0 for v in out.timings_ms.values())
    rec = out.to_json("frame_0001.png")
    assert set(rec) == {"frame", "v", "w", "status", "horizon_row", "n_midpoints", "timings_ms"}
    assert tuple(rec["timings_ms"]) == STAGES
    img = out.overlay()
    assert img.shape == (120, 160, 3) and (img != out.frame).any()


@requires_graph
def test_injected_clock_gives_exact_timings(device):
    ticks = iter(np.arange(0, 100, 0.002))
    follower = PathFollower(
        THESIS.override(segmenter="graph"), device=device, clock=lambda: float(next(ticks))
    )
    out = follower.step(make_scene("straight", 160, 120).image)
    # The blur and the HSV of the crop run inside the segment stage's device work.
    fused = {"blur": 0.0, "rgb2hsv2": 0.0}
    assert out.timings_ms == pytest.approx({name: fused.get(name, 2.0) for name in STAGES})


@requires_graph
def test_steps_are_deterministic(device):
    scene = make_scene("tiles", 160, 120, seed=5)
    follower = _follower("graph", device)
    a, b = follower.step(scene.image), follower.step(scene.image)
    assert a.command == b.command and (a.mask == b.mask).all()


def test_auto_segmenter_follows_the_device():
    assert resolve_segmenter("auto", "cpu") == "graph"
    assert resolve_segmenter("auto", "cuda:0") == "quickshift"
    with pytest.raises(ValueError, match="segmenter='slic'"):
        resolve_segmenter("slic", "cpu")
    with pytest.raises(ValueError, match="config must be a PathFollowerConfig"):
        PathFollower({"segmenter": "graph"}, device="cpu")  # type: ignore[arg-type]


def test_graph_segmentation_of_four_noisy_quadrants(rng):
    img = np.zeros((80, 120, 3), np.float64)
    img[:40, :60] = (200, 40, 40)
    img[:40, 60:] = (40, 200, 40)
    img[40:, :60] = (40, 40, 200)
    img[40:, 60:] = (200, 200, 40)
    img = np.clip(img + rng.normal(0, 4, img.shape), 0, 255).astype(np.uint8)
    labels, k = graph_segment(img, 140.0, min_size=50)
    assert labels.dtype == np.int32 and labels.shape == (80, 120)
    assert np.unique(labels).tolist() == list(range(k))  # contiguous 0..K-1
    majority = []
    for block in (labels[:40, :60], labels[:40, 60:], labels[40:, :60], labels[40:, 60:]):
        counts = np.bincount(block.ravel(), minlength=k)
        assert counts.max() >= 0.6 * block.size
        majority.append(int(counts.argmax()))
    assert len(set(majority)) == 4
    with pytest.raises(ValueError, match="pass \\(H, W, 3\\) uint8 RGB"):
        graph_segment(img[..., 0])


def test_opencv_and_kernel_blur_give_identical_results():
    scene = make_scene("shadow", 160, 120, seed=6)
    a = PathFollower(THESIS.override(segmenter="graph", blur="kernels"), device="cpu")
    b = PathFollower(THESIS.override(segmenter="graph", blur="opencv"), device="cpu")
    assert (a.blur_backend, b.blur_backend) == ("kernels", "opencv")
    ra, rb = a.step(scene.image), b.step(scene.image)
    assert ra.command == rb.command and (ra.mask == rb.mask).all()
    assert resolve_blur("auto", "cpu", "graph") == "opencv"
    assert resolve_blur("auto", "cpu", "quickshift") == "kernels"
    assert resolve_blur("auto", "cuda:0", "graph") == "kernels"
    with pytest.raises(ValueError, match="blur='opencv' runs on the host"):
        resolve_blur("opencv", "cuda:0", "graph")
    with pytest.raises(ValueError, match=r"blur\.backend='median' is not known"):
        THESIS.override(blur="median")


@requires_graph
def test_low_confidence_when_few_midpoints_or_little_roi_explained(device):
    scene = make_scene("straight", 160, 120, seed=8)
    strict_rows = THESIS.override(segmenter="graph", min_midpoints_frac=0.99)
    r = PathFollower(strict_rows, device=device).step(scene.image)
    assert r.status == "low_confidence" and r.info["reason"] == "few middle points"
    assert r.v > 0  # the command is still the control law's
    # Kept models explaining 40 % of the ROI (below min_model_coverage = 0.5).
    from exanav.pipeline.path_following.model import PathModel, SegmentModels

    merged = SegmentModels(
        np.array([100.0, 50.0]), np.array([[30.0, 0.3, 0.6], [100.0, 0.6, 0.4]]),
        np.zeros((2, 3, 3)), np.array([40.0, 5.0]),
    )  # fmt: skip
    path = PathModel(merged, np.array([0.4, 0.05]), np.array([True, False]), [])
    follower = _follower("graph", device)
    assert follower._status(path, True, 100, 100) == (
        "low_confidence", "the kept models explain little of the ROI"
    )  # fmt: skip
    assert follower._status(path, False, 0, 100)[0] == "no_path"
    dark_model = SegmentModels(
        np.array([100.0]), np.array([[30.0, 0.3, 0.01]]), np.zeros((1, 3, 3)), np.array([90.0])
    )
    dark = PathModel(dark_model, np.array([0.9]), np.array([True]), [])
    assert follower._status(dark, True, 100, 100) == (
        "no_path", "the ROI is too dark to model the path"
    )  # fmt: skip
