"""Scoring on labelled photos: labelled-row IoU, implied sign, ``exanav eval-paths``."""

from __future__ import annotations

import json

import cv2
import numpy as np
import pytest

from pipeline.cli import main
from pipeline.path_following import PathFollower
from pipeline.path_following.config import ROBUST, method_config
from pipeline.path_following.evaluate import (
    evaluate_dataset,
    find_frames,
    implied_steering_sign,
    labelled_iou,
)
from tests.scenes import iou, make_scene


def test_labelled_iou_ignores_rows_above_the_first_labelled_row():
    truth = np.zeros((10, 10), np.uint8)
    truth[4:, 2:8] = 255
    pred = np.zeros((10, 10), np.uint8)
    pred[4:, 2:8] = 1
    pred[0:3, :] = 1  # above the labelled rows: not scored
    assert labelled_iou(pred, truth) == 1.0
    pred[4:, 2:5] = 0
    assert labelled_iou(pred, truth) == pytest.approx(0.5)
    assert labelled_iou(np.zeros((4, 4)), np.zeros((4, 4))) == 1.0
    with pytest.raises(ValueError, match="same shape"):
        labelled_iou(np.zeros((4, 4)), np.zeros((4, 5)))


def test_implied_sign_follows_the_dataset_readme():
    truth = np.zeros((20, 100), np.uint8)
    truth[5:, 60:90] = 255  # path right of centre: turn right, w < 0
    assert implied_steering_sign(truth) == -1
    assert implied_steering_sign(truth[:, ::-1]) == 1
    centred = np.zeros((20, 100), np.uint8)
    centred[5:, 38:66] = 255  # offset 2 px < 5 % of the width
    assert implied_steering_sign(centred) == 0
    assert implied_steering_sign(np.zeros((5, 5))) == 0


@pytest.fixture
def dataset(tmp_path):
    root = tmp_path / "paths"
    for sub in ("images", "masks", "unlabelled"):
        (root / sub).mkdir(parents=True)
    for i, kind in enumerate(("offset_left", "curved_right", "straight")):
        scene = make_scene(kind, 160, 120, seed=10 + i)
        cv2.imwrite(
            str(root / "images" / f"{kind}.png"), cv2.cvtColor(scene.image, cv2.COLOR_RGB2BGR)
        )
        cv2.imwrite(str(root / "masks" / f"{kind}.png"), scene.mask * 255)
    extra = make_scene("tiles", 160, 120, seed=3).image
    cv2.imwrite(str(root / "unlabelled" / "tiles.jpg"), cv2.cvtColor(extra, cv2.COLOR_RGB2BGR))
    return root


def test_find_frames_pairs_images_with_masks(dataset):
    frames = find_frames(dataset)
    assert [(n, m is not None) for n, _, m in frames] == [
        ("curved_right.png", True), ("offset_left.png", True), ("straight.png", True),
        ("tiles.jpg", False),
    ]  # fmt: skip
    with pytest.raises(FileNotFoundError, match="no images/ or unlabelled/ images"):
        find_frames(dataset / "masks")


@pytest.mark.parametrize("method", ["thesis", "robust"])
def test_evaluate_scores_synthetic_dataset(dataset, tmp_path, method, device):
    follower = PathFollower(method_config(method, segmenter="graph"), device=device)
    report = evaluate_dataset(follower, dataset, report_dir=tmp_path / "rep", method=method)
    assert report.mean_iou >= 0.9
    assert report.sign_accuracy == 1.0
    by_name = {f.frame: f for f in report.frames}
    assert by_name["offset_left.png"].expected_sign == -1 and by_name["offset_left.png"].sign_ok
    assert by_name["straight.png"].expected_sign == 0 and by_name["straight.png"].sign_ok is None
    assert by_name["tiles.jpg"].iou is None and not by_name["tiles.jpg"].labelled
    written = sorted(p.name for p in (tmp_path / "rep").iterdir())
    assert written == [
        "curved_right.png", "offset_left.png", "report.json", "report.md", "straight.png",
        "tiles.png",
    ]  # fmt: skip
    saved = json.loads((tmp_path / "rep" / "report.json").read_text())
    assert saved["mean_iou"] == pytest.approx(report.mean_iou, abs=1e-6)


def test_eval_paths_cli_json(dataset, capsys, device):
    rc = main(["eval-paths", str(dataset), "--segmenter", "graph", "--device", device, "--json"])
    assert rc == 0
    obj = json.loads(capsys.readouterr().out)
    assert obj["method"] == "robust" and obj["mean_iou"] >= 0.9
    assert [f["frame"] for f in obj["frames"]][-1] == "tiles.jpg"
    assert main(["eval-paths", str(dataset / "nope"), "--device", device]) == 2


def test_robust_method_keeps_the_synthetic_scenes(device):
    follower = PathFollower(method_config("robust", segmenter="graph"), device=device)
    for kind in ("tiles", "shadow", "grass_patch", "pointing_away"):
        scene = make_scene(kind, 320, 240, seed=7)
        result = follower.step(scene.image)
        assert iou(result.mask, scene.mask) >= 0.9, kind
    assert method_config("robust") == ROBUST != method_config("thesis")
    assert method_config("robust", segmenter="graph") == ROBUST.override(segmenter="graph")
    with pytest.raises(ValueError, match="method='magic'"):
        method_config("magic")
