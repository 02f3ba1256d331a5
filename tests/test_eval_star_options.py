"""STAR parameters, pair selection and grey conversion of the feature study."""

from __future__ import annotations

import json

import cv2
import numpy as np
import pytest

from exanav.pipeline.evaluation.datasets import load_dataset
from exanav.pipeline.evaluation.study import StudyConfig, run_study
from exanav.pipeline.landmarks import features
from tests.eval_synthetic import OFFSETS, PX_PER_DEGREE, write_5x12


def _edges_and_blobs() -> np.ndarray:
    """A grey image with long straight bars (line-like) and isolated blobs."""
    rng = np.random.default_rng(5)
    img = np.full((240, 320), 60, np.uint8)
    for k in range(6):
        cv2.line(img, (20, 30 + 35 * k), (300, 40 + 35 * k), 200, 3)
    for _ in range(40):
        x, y = (int(v) for v in rng.integers(30, (290, 210)))
        cv2.circle(img, (x, y), int(rng.integers(2, 6)), int(rng.integers(120, 255)), -1)
    return cv2.GaussianBlur(img, (3, 3), 0)


def _keypoints(**star) -> set[tuple[float, float]]:
    ext = features.create(
        "star-brief", 100000, threshold=0, star=features.StarParams(**star) if star else None
    )
    f = ext.extract(_edges_and_blobs())
    return {(float(x), float(y)) for x, y in f.xy}


def test_default_star_params_are_opencvs_and_grief_detector():
    img = _edges_and_blobs()
    ext = features.create("star-brief", 100000, threshold=0)
    ours = {(float(x), float(y)) for x, y in ext.extract(img).xy}
    star = cv2.xfeatures2d.StarDetector_create(45, 0, 10, 8, 5)  # GRIEF match_all.cpp
    kps, _ = cv2.xfeatures2d.BriefDescriptorExtractor_create(32).compute(
        img, list(star.detect(img, None))
    )
    assert ours == {k.pt for k in kps} and len(ours) > 20


def test_line_suppression_thresholds_only_remove_edge_keypoints():
    default = _keypoints()
    relaxed = _keypoints(line_threshold_projected=1000, line_threshold_binarized=1000)
    # turning the edge test off keeps every keypoint and adds the ones on the bars
    assert default < relaxed
    assert len(relaxed) >= len(default) + 10


def test_smaller_nonmax_window_gives_more_keypoints():
    assert len(_keypoints(suppress_nonmax_size=3)) > len(_keypoints())


def test_threshold_zero_keeps_weak_responses():
    img = _edges_and_blobs()
    zero = features.create("star-brief", 100000, threshold=0).extract(img)
    default = features.create("star-brief", 100000).extract(img)
    assert len(zero) > len(default) and float(zero.response.min()) < 30.0


def test_bad_star_options_are_named():
    with pytest.raises(ValueError, match=r"max_size=40 is not supported.*45"):
        features.StarParams(max_size=40)
    with pytest.raises(ValueError, match="line_threshold_projected=-1 must be an integer >= 0"):
        features.StarParams(line_threshold_projected=-1)
    with pytest.raises(ValueError, match=r"line_threshold_binarized=2\.5"):
        features.StarParams(line_threshold_binarized=2.5)
    with pytest.raises(ValueError, match=r"suppress_nonmax_size=0 must be an integer in 1\.\.45"):
        features.StarParams(suppress_nonmax_size=0)
    with pytest.raises(ValueError, match="applies to scheme='star-brief' only, not 'orb'"):
        features.create("orb", 100, star=features.StarParams())
    with pytest.raises(ValueError, match="threshold=-1 must be >= 0"):
        features.create("star-brief", 100, threshold=-1)
    ext = features.create("star-brief", 10, star=features.StarParams(max_size=64))
    assert "max_size=64" in repr(ext)


@pytest.fixture(scope="module")
def dataset(tmp_path_factory):
    return load_dataset(write_5x12(tmp_path_factory.mktemp("star_opts") / "s"))


def _config(**kw) -> StudyConfig:
    return StudyConfig(counts=(300,), px_per_degree=PX_PER_DEGREE, **kw)


def test_unordered_pairs_are_each_pair_once(dataset):
    ordered = run_study(dataset, _config())
    unordered = run_study(dataset, _config(pairs="unordered"))
    n_seasons = len(OFFSETS[0])
    assert len(ordered.records) == len(OFFSETS) * n_seasons * (n_seasons - 1)
    assert len(unordered.records) == len(ordered.records) // 2
    assert all(r.a < r.b for r in unordered.records)
    # with the ordered set, the a < b records are exactly the unordered ones
    assert [r for r in ordered.records if r.a < r.b] == list(unordered.records)


def test_star_params_and_grey_mode_reach_the_extractor(dataset):
    base = run_study(dataset, _config())
    relaxed = run_study(dataset, _config(star=(45, 1000, 1000, 5)))
    kp_base = [k for p in base.places for k in p.n_keypoints]
    kp_relaxed = [k for p in relaxed.places for k in p.n_keypoints]
    assert all(r >= b for r, b in zip(kp_relaxed, kp_base, strict=True))
    assert kp_relaxed != kp_base
    bgr = run_study(dataset, _config(grey="bgr2gray"))
    assert all(r.outcome(35.0).value == "correct" for r in bgr.records)


def test_study_config_names_bad_options():
    with pytest.raises(ValueError, match="pairs='both' is unknown; use ordered or unordered"):
        _config(pairs="both")
    with pytest.raises(ValueError, match="grey='rgb' is unknown; use decoder or bgr2gray"):
        _config(grey="rgb")
    with pytest.raises(ValueError, match=r"star=\(45, 10, 8\) must be 4 integers"):
        _config(star=(45, 10, 8))
    with pytest.raises(ValueError, match="max_size=40 is not supported"):
        _config(star=(40, 10, 8, 5))


def test_cli_passes_star_pairs_and_grey(dataset, capsys):
    from exanav.pipeline.cli import main

    code = main(
        [
            "eval-features",
            str(dataset.root),
            "--features",
            "star-brief",
            "--counts",
            "300",
            "--px-per-degree",
            str(PX_PER_DEGREE),
            "--star",
            "45,20,16,5",
            "--pairs",
            "unordered",
            "--grey",
            "bgr2gray",
            "--json",
        ]
    )
    assert code == 0
    out = json.loads(capsys.readouterr().out)
    cfg = out["config"]
    assert cfg["star"] == [45, 20, 16, 5]
    assert cfg["pairs"] == "unordered" and cfg["grey"] == "bgr2gray"
    n_seasons = len(OFFSETS[0])
    assert out["results"][0]["pairs"] == len(OFFSETS) * n_seasons * (n_seasons - 1) // 2


def test_margin_none_never_fails_on_a_tie_like_grief():
    from exanav.pipeline.evaluation.heading import histogram_voting

    # two displacement clusters of equal size: a tie
    xy_b = np.zeros((8, 2))
    xy_a = np.c_[np.r_[np.full(4, 100.0), np.full(4, -60.0)], np.zeros(8)]
    assert histogram_voting(xy_a, xy_b, 20, 0).failure is not None
    est = histogram_voting(xy_a, xy_b, 20, None)
    assert est.failure is None and est.shift_px == -60.0  # the lowest tied bin
    assert histogram_voting(np.zeros((0, 2)), np.zeros((0, 2)), 20, None).failure
    with pytest.raises(ValueError, match=r"margin=-1 must be a number >= 0.*or None"):
        histogram_voting(xy_a, xy_b, 20, -1)


def test_cli_margin_none(dataset, capsys):
    from exanav.pipeline.cli import main

    args = ["eval-features", str(dataset.root), "--features", "orb", "--counts", "200"]
    assert main([*args, "--margin", "none", "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["config"]["margin"] is None
    assert main([*args, "--margin", "two"]) == 2
    assert "'two' must be an integer e >= 0 (e.g. 2) or 'none'" in capsys.readouterr().err
