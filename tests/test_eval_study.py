"""The feature study on a synthetic seasonal set: outcomes, executors, report, CLI."""

from __future__ import annotations

import json
import math
from dataclasses import replace

import cv2
import pytest

from exanav.pipeline.evaluation.datasets import load_dataset
from exanav.pipeline.evaluation.executor import run_tasks
from exanav.pipeline.evaluation.heading import Outcome
from exanav.pipeline.evaluation.study import PlaceResult, StudyConfig, evaluate_place, run_study
from tests.eval_synthetic import OFFSETS, PX_PER_DEGREE, write_5x12, write_grief

SCHEMES = ("star-brief", "orb", "sift", "brisk", "fast-brief")
CONFIG = StudyConfig(
    features=SCHEMES,
    counts=(300,),
    methods=("histogram", "epipolar"),
    px_per_degree=PX_PER_DEGREE,
)


@pytest.fixture(scope="module")
def sets(tmp_path_factory):
    root = tmp_path_factory.mktemp("eval_study")
    return {
        "5x12": write_5x12(root / "s5x12"),
        "grief": write_grief(root / "grief"),
        "near": write_5x12(root / "near", near=True),
        "flat": write_grief(root / "flat", flat_place=True),
    }


@pytest.fixture(scope="module")
def study(sets):
    return run_study(load_dataset(sets["5x12"]), CONFIG)


def _outcomes(result):
    """Everything but the measured times: what must not depend on the executor."""
    return [(p.scheme, p.n_features, p.place, p.n_keypoints, p.records) for p in result.places]


@pytest.mark.parametrize("scheme", SCHEMES)
def test_histogram_voting_recovers_every_known_shift(study, scheme):
    recs = [r for r in study.records if r.scheme == scheme and r.method == "histogram"]
    assert len(recs) == len(OFFSETS) * 6
    for r in recs:
        assert r.truth_px == OFFSETS[r.place][r.a] - OFFSETS[r.place][r.b]
        assert abs(r.shift_px - r.truth_px) < 12.0, r
        assert r.outcome(20.0) is Outcome.CORRECT


def test_both_layouts_give_identical_results(sets, study):
    grief = run_study(load_dataset(sets["grief"]), CONFIG)
    assert _outcomes(grief) == _outcomes(study)


def test_epipolar_recovers_the_known_shifts_with_parallax(sets):
    # With parallax the fundamental matrix is well posed, but when most matched shapes
    # show little vertical parallax RANSAC can prefer the degenerate model "sideways
    # translation, no rotation" (R = I, shift 0): the weakness thesis Table 6.1 shows on
    # the real set. So demand 80 % of the 60 pairs within 20 px, all schemes together
    # (this seed: 53), and never an exception; the exact geometry is tested on ideal
    # correspondences in test_eval_heading.py.
    cfg = replace(CONFIG, methods=("epipolar",))
    recs = run_study(load_dataset(sets["near"]), cfg).records
    assert len(recs) == len(SCHEMES) * 12
    correct = [r for r in recs if r.outcome(20.0) is Outcome.CORRECT]
    assert len(correct) >= 48, [(r.scheme, r.a, r.b, r.truth_px, r.shift_px) for r in recs]
    for scheme in SCHEMES:  # every scheme contributes
        assert sum(r.scheme == scheme for r in correct) >= 8, scheme


def test_a_pair_without_texture_is_a_failure_not_an_exception(sets):
    cfg = replace(CONFIG, features=("star-brief", "orb"))
    result = run_study(load_dataset(sets["flat"]), cfg)
    flat = [r for r in result.records if r.place == len(OFFSETS) - 1]
    assert flat and all(r.outcome(35.0) is Outcome.FAILURE for r in flat)
    assert all(math.isnan(r.shift_px) and r.failure for r in flat)
    textured = [r for r in result.records if r.place == 0 and r.method == "histogram"]
    assert all(r.outcome(35.0) is Outcome.CORRECT for r in textured)
    row = next(x for x in result.summary() if x["features"] == "star-brief")
    assert row["failure"] == pytest.approx(0.5)  # one place of two has no texture


def test_summary_fields_and_rates(study):
    rows = study.summary()
    assert len(rows) == len(SCHEMES) * 2
    for row in rows:
        assert row["pairs"] == 12
        assert row["correct"] + row["incorrect"] + row["failure"] == pytest.approx(1.0)
        assert row["error_rate_35px"] == pytest.approx(row["incorrect"] + row["failure"])
        assert row["error_rate_20px"] >= row["error_rate_35px"]
        assert row["extract_ms"] > 0 and row["mean_keypoints"] > 50
    hist = [r for r in rows if r["method"] == "histogram"]
    assert all(r["error_rate_35px"] == 0.0 for r in hist)
    json.dumps(study.to_json(), allow_nan=False)


def test_extraction_times_come_from_the_injected_clock(sets):
    ticks = iter(range(0, 10_000, 2))
    d = load_dataset(sets["5x12"])
    cfg = replace(CONFIG, features=("orb",), methods=("histogram",))
    from exanav.pipeline.evaluation.study import _PlaceTask

    task = _PlaceTask("orb", 300, 0, d.images[0], cfg)
    result = evaluate_place(task, clock=lambda: float(next(ticks)))
    assert isinstance(result, PlaceResult)
    assert result.extract_ms == (2000.0, 2000.0, 2000.0)


def test_local_processes_give_the_same_results_as_one_worker(sets):
    d = load_dataset(sets["5x12"])
    cfg = replace(CONFIG, features=("star-brief", "orb"))
    one = run_study(d, cfg, workers=1)
    seen = []

    def progress(stream, total):
        for item in stream:
            seen.append(total)
            yield item

    two = run_study(d, cfg, workers=2, progress=progress)
    assert _outcomes(two) == _outcomes(one)
    assert seen == [4, 4, 4, 4]


def test_dask_cluster_gives_the_same_results(sets):
    distributed = pytest.importorskip("dask.distributed")
    d = load_dataset(sets["5x12"])
    cfg = replace(CONFIG, features=("fast-brief",))
    one = run_study(d, cfg)
    with (
        distributed.LocalCluster(
            processes=False, n_workers=1, threads_per_worker=2, dashboard_address=None
        ) as cluster,
    ):
        by_address = run_study(d, cfg, scheduler=cluster.scheduler_address)
        with distributed.Client(cluster) as client:
            by_client = run_study(d, cfg, scheduler=client)
    assert _outcomes(by_address) == _outcomes(one)
    assert _outcomes(by_client) == _outcomes(one)


def _square(x: int) -> int:
    return x * x


def test_run_tasks_keeps_task_order_and_validates():
    assert run_tasks(_square, [3, 1, 2], workers=2) == [9, 1, 4]
    assert run_tasks(_square, []) == []
    with pytest.raises(ValueError, match="workers=0"):
        run_tasks(_square, [1], workers=0)


def test_study_config_names_bad_values():
    with pytest.raises(ValueError, match=r"'surf' is unknown.*SURF is not in the OpenCV"):
        StudyConfig(features=("surf",))
    with pytest.raises(ValueError, match="counts="):
        StudyConfig(counts=(0,))
    with pytest.raises(ValueError, match="'ransac' is unknown"):
        StudyConfig(methods=("ransac",))
    with pytest.raises(ValueError, match=r"ratio=1\.5"):
        StudyConfig(ratio=1.5)


def test_report_writes_tables_csv_and_plots(study, tmp_path):
    from exanav.pipeline.evaluation.report import format_location_table, write_report

    paths = write_report(study, tmp_path / "rep")
    for key in ("summary_csv", "pairs_csv", "locations_csv", "extraction_csv", "summary_md"):
        assert paths[key].is_file() and paths[key].stat().st_size > 0
    pairs = paths["pairs_csv"].read_text().splitlines()
    assert len(pairs) == 1 + len(study.records)
    for key in ("success_png", "extract_png"):
        img = cv2.imread(str(paths[key]))
        assert img is not None and img.shape[1] == 800 and img.std() > 5
    md = paths["summary_md"].read_text()
    assert "SURF: n/a" in md and "| Σ | Correct |" in md and "derived, not calibrated" in md
    table = format_location_table(study, "histogram", 300, "35px")
    assert "| I | Correct | 100.0 | 100.0 | 100.0 | 100.0 | 100.0 | n/a |" in table
    with pytest.raises(ValueError, match="n_features=999 was not evaluated"):
        format_location_table(study, "histogram", 999)


def test_cli_json_and_errors(sets, capsys):
    from exanav.pipeline.cli import main

    code = main(
        [
            "eval-features",
            str(sets["grief"]),
            "--features",
            "star-brief,orb",
            "--counts",
            "200,300",
            "--method",
            "both",
            "--px-per-degree",
            str(PX_PER_DEGREE),
            "--json",
        ]
    )
    assert code == 0
    out = json.loads(capsys.readouterr().out)
    assert len(out["results"]) == 2 * 2 * 2
    keys = {
        "features",
        "method",
        "n_features",
        "pairs",
        "correct",
        "incorrect",
        "failure",
        "error_rate_20px",
        "error_rate_35px",
        "extract_ms",
    }
    for row in out["results"]:
        assert keys <= set(row)
    assert {(r["features"], r["method"], r["n_features"]) for r in out["results"]} == {
        (s, m, n)
        for s in ("star-brief", "orb")
        for m in ("histogram", "epipolar")
        for n in (200, 300)
    }
    bad = sets["grief"].parent / "broken"
    write_grief(bad)
    (bad / "season_01" / "000000001.png").write_bytes(b"\x89PNG broken")
    assert main(["eval-features", str(bad), "--features", "orb", "--counts", "100"]) == 2
    assert "season_01/000000001.png cannot be read" in capsys.readouterr().err
    assert main(["eval-features", str(bad), "--method", "ransac"]) == 2
    assert "invalid choice: 'ransac'" in capsys.readouterr().err


def test_python_api_writes_a_report(sets, tmp_path):
    from exanav.pipeline.cli.eval_features import eval_features

    out = eval_features(
        sets["5x12"],
        features=["fast-brief"],
        counts=[300],
        px_per_degree=PX_PER_DEGREE,
        report=tmp_path / "r",
    )
    assert out["results"][0]["error_rate_35px"] == 0.0
    assert (tmp_path / "r" / "summary.md").is_file()
    assert out["config"]["protocol"] == "grief" and out["config"]["voting"] == "weighted"


def test_warp_matcher_gives_the_same_outcomes_as_opencv(sets, study, device):
    # binary schemes match through the Warp popcount kernel on ``device``
    cfg = replace(CONFIG, features=("star-brief", "orb", "brisk"), device=device)
    warp = run_study(load_dataset(sets["5x12"]), cfg)
    opencv = [p for p in _outcomes(study) if p[0] in cfg.features]
    assert _outcomes(warp) == opencv
