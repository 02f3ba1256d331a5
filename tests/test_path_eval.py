"""Scoring on labelled photos: labelled-row IoU, implied sign, ``exanav eval-paths``."""

from __future__ import annotations

import json
import re

import cv2
import numpy as np
import pytest

from exanav.pipeline.cli import main
from exanav.pipeline.path_following import PathFollower
from exanav.pipeline.path_following.config import ROBUST, method_config
from exanav.pipeline.path_following.evaluate import (
    default_candidates,
    evaluate_dataset,
    find_frames,
    implied_steering_sign,
    labelled_iou,
    photo_source,
    read_groups,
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


# Leave-one-source-out cross-validation (``eval-paths --cv``).

_TWO_SOURCES = {
    "alpha_offset_left": ("offset_left", 20),
    "alpha_straight": ("straight", 21),
    "beta_curved_right": ("curved_right", 22),
    "beta_offset_right": ("offset_right", 23),
}
# A candidate that can only fail: no segment is ever within this distance of a model.
_BLIND = '{"path_model.mahalanobis_threshold": 1e-9}'


@pytest.fixture
def two_sources(tmp_path):
    root = tmp_path / "two"
    for sub in ("images", "masks"):
        (root / sub).mkdir(parents=True)
    for name, (kind, seed) in _TWO_SOURCES.items():
        scene = make_scene(kind, 160, 120, seed=seed)
        bgr = cv2.cvtColor(scene.image, cv2.COLOR_RGB2BGR)
        cv2.imwrite(str(root / "images" / f"{name}.png"), bgr)
        cv2.imwrite(str(root / "masks" / f"{name}.png"), scene.mask * 255)
    return root


def test_photo_source_is_the_prefix_before_the_first_underscore():
    assert photo_source("freiburg_nb3.png") == "freiburg"
    assert photo_source("umd_corridor_A00001.png") == "umd"
    assert photo_source("dtu_gravel_path.jpg") == "dtu"
    assert photo_source("single.png") == "single"


def test_read_groups(tmp_path):
    path = tmp_path / "groups.txt"
    path.write_text("# photo source\nalpha_straight.png  gamma\n\nbeta_offset_right delta # c\n")
    assert read_groups(path) == {"alpha_straight.png": "gamma", "beta_offset_right": "delta"}
    path.write_text("a b c\n")
    with pytest.raises(ValueError, match=r"line 1: 'a b c' must be 'NAME SOURCE'"):
        read_groups(path)
    path.write_text("a x\na y\n")
    with pytest.raises(ValueError, match=r"line 2: 'a' is given twice"):
        read_groups(path)


def test_default_grid_is_small_valid_and_starts_with_the_default():
    grid = default_candidates()
    names = [c.name for c in grid]
    assert len(grid) == 18 <= 24 and len(set(names)) == len(names)
    assert names[:2] == ["robust", "thesis"] and grid[0].config() == ROBUST
    assert default_candidates("thesis")[0].config() == method_config("thesis")
    configs = [c.config("graph") for c in grid]  # every step is a valid setting ...
    assert all(c.segment.algorithm == "graph" for c in configs)
    assert len({repr(c) for c in configs}) == len(grid)  # ... and a different one
    with pytest.raises(ValueError, match="method='magic'"):
        default_candidates("magic")


def test_cv_json_chooses_on_the_other_source_and_pools_the_held_out_photos(
    two_sources, capsys, device
):
    rc = main([
        "eval-paths", str(two_sources), "--cv", "--json", "--segmenter", "graph",
        "--device", device, "--candidate", f"blind={_BLIND}", "--candidate", "robust={}",
        "--candidate", 'thesis={"method": "thesis"}',
    ])  # fmt: skip
    assert rc == 0
    obj = json.loads(capsys.readouterr().out)
    assert {"cv_mean_iou", "in_sample_mean_iou", "folds", "candidates", "chosen"} <= set(obj)
    assert obj["groups"] == {f"{n}.png": n.split("_")[0] for n in _TWO_SOURCES}
    cands = {c["name"]: c for c in obj["candidates"]}
    assert list(cands) == ["blind", "robust", "thesis"]
    assert cands["thesis"]["method"] == "thesis" and cands["robust"]["segmenter"] == "graph"
    assert cands["blind"]["in_sample_mean_iou"] < 0.2 < 0.9 <= cands["robust"]["in_sample_mean_iou"]
    # the first candidate is the in-sample baseline; the chosen one is the best on all
    assert obj["default"] == "blind"
    assert obj["in_sample_mean_iou"] == cands["blind"]["in_sample_mean_iou"]
    best = max(cands.values(), key=lambda c: c["in_sample_mean_iou"])
    assert obj["chosen"] == best["name"] != "blind"
    folds = {f["held_out"]: f for f in obj["folds"]}
    assert sorted(folds) == ["alpha", "beta"]
    pooled = []
    for held_out, fold in folds.items():
        other = "beta" if held_out == "alpha" else "alpha"
        train = [n for n, g in obj["groups"].items() if g == other]
        means = {n: np.mean([c["iou"][p] for p in train]) for n, c in cands.items()}
        assert fold["chosen"] == max(means, key=means.get) != "blind"
        assert fold["train_mean_iou"] == pytest.approx(means[fold["chosen"]], abs=1e-6)
        held = [cands[fold["chosen"]]["iou"][p] for p in fold["photos"]]
        assert fold["held_out_mean_iou"] == pytest.approx(np.mean(held), abs=1e-6)
        pooled += held
    assert obj["cv_mean_iou"] == pytest.approx(np.mean(pooled), abs=1e-6)
    # offset_left, curved_right and offset_right are clearly off-centre; straight is not
    assert folds["alpha"]["held_out_signs_clear"] == 1
    assert folds["beta"]["held_out_signs_clear"] == 2
    assert folds["beta"]["held_out_sign_accuracy"] == 1.0


def test_cv_text_and_groups_file(two_sources, tmp_path, capsys, device):
    groups = tmp_path / "groups.txt"
    groups.write_text("alpha_offset_left.png north\nalpha_straight north\n"
                      "beta_curved_right south\nbeta_offset_right.png south\n")  # fmt: skip
    rc = main([
        "eval-paths", str(two_sources), "--cv", "--segmenter", "graph", "--device", device,
        "--candidate", "robust={}", "--candidate", f"blind={_BLIND}", "--groups", str(groups),
    ])  # fmt: skip
    assert rc == 0
    out = capsys.readouterr().out
    assert "| north | 2 | robust |" in out and "| south | 2 | robust |" in out
    assert "cross-validated mean IoU (pooled over the 4 held-out photos)" in out
    assert "in-sample mean IoU: default robust" in out


@pytest.mark.parametrize(
    ("content", "message"),
    [
        ("{not json", r"candidates file .*bad\.json: not JSON \(Expecting property name"),
        ('["robust"]', r"must be a non-empty JSON object of candidates"),
        ("{}", r"must be a non-empty JSON object of candidates"),
        ('{"a": {"no_such_knob": 1}}', r"candidate 'a': 'no_such_knob' is not a path-follower"),
        ('{"a": {"path_model.coverage": 2.0}}', r"candidate 'a': path_model.coverage=2.0 must"),
        ('{"a": {"method": "magic"}}', r"candidate 'a': method='magic' is not known"),
        ('{"a": 0.5}', r"candidate 'a' must be a JSON object of settings"),
        ('{"a": {}, "a": {}}', r"'a' is given twice"),
    ],
)
def test_bad_candidates_file_gives_one_line_error(two_sources, tmp_path, capsys, content, message):
    bad = tmp_path / "bad.json"
    bad.write_text(content)
    rc = main(["eval-paths", str(two_sources), "--cv", "--device", "cpu", "--candidates", str(bad)])
    assert rc == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("exanav eval-paths: error: ") and "\n" not in err
    assert re.search(message, err), err


@pytest.mark.parametrize(
    ("extra", "message"),
    [
        (["--candidate", "robust"], r"--candidate 'robust' must be NAME=JSON"),
        (["--candidate", "x={1"], r"--candidate 'x=\{1': the settings are not JSON"),
        (["--candidate", "a={}", "--candidate", "a={}"], r"candidate name 'a' is given twice"),
        (["--report", "{tmp}/rep"], r"--report writes one method's overlays"),
        (["--groups", "{tmp}/g.txt"], r"groups names 'nope', which is no labelled photograph"),
        (["--groups", "{tmp}/one.txt"], r"every labelled photograph is from source 'x'"),
    ],
)
def test_bad_cv_options_give_one_line_errors(two_sources, tmp_path, capsys, extra, message):
    (tmp_path / "g.txt").write_text("nope x\n")
    (tmp_path / "one.txt").write_text("".join(f"{n} x\n" for n in _TWO_SOURCES))
    extra = [a.replace("{tmp}", str(tmp_path)) for a in extra]
    rc = main(["eval-paths", str(two_sources), "--cv", "--device", "cpu", *extra])
    assert rc == 2
    err = capsys.readouterr().err.strip()
    assert "\n" not in err and re.search(message, err), err


def test_cv_options_need_cv(two_sources, capsys):
    rc = main(["eval-paths", str(two_sources), "--device", "cpu", "--candidate", "a={}"])
    assert rc == 2
    assert "--candidate is an option of --cv; add --cv" in capsys.readouterr().err
