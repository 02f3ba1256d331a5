"""Long commands show progress on stderr; stdout's JSON is the same with and without it."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import cv2
import numpy as np

from exanav.pipeline.cli import main
from exanav.pipeline.experiments.follow import format_beta_table

DEMO_PHOTO = Path(__file__).resolve().parents[1] / "pipeline" / "data" / "demo_gravel_path.png"

SHORT_FOLLOW = ["experiment", "follow", "--device", "cpu", "--json", "--seed", "1",
                "--set", "starts=centre", "--set", "start_s_m=11", "--set", "end_s_m=13",
                "--set", "size=160x120", "--set", "latency_s=0.04"]


def _dataset(root: Path) -> Path:
    """Two labelled copies of the bundled photo, the path a trapezoid in the lower half."""
    (root / "images").mkdir(parents=True)
    (root / "masks").mkdir()
    image = cv2.imread(str(DEMO_PHOTO))
    h, w = image.shape[:2]
    mask = np.zeros((h, w), np.uint8)
    poly = np.array([[w // 4, h // 2], [w // 2, h // 2], [w * 3 // 4, h - 1], [0, h - 1]])
    cv2.fillPoly(mask, [poly.astype(np.int32)], 255)
    for name in ("a.png", "b.png"):
        shutil.copy(DEMO_PHOTO, root / "images" / name)
        cv2.imwrite(str(root / "masks" / name), mask)
    return root


def test_experiment_follow_shows_progress_on_stderr_only(capsys) -> None:
    assert main(SHORT_FOLLOW) == 0
    captured = capsys.readouterr()
    result = json.loads(captured.out)  # stdout is exactly one JSON object
    assert result["experiment"] == "follow" and result["runs"][0]["completed"]
    lines = captured.err.splitlines()
    assert lines, "no progress on stderr"
    assert all(line.startswith("experiment follow") for line in lines)
    assert "1/1 runs" in lines[-1] and "finished" in lines[-1]
    assert any("ETA" in line and "centre" in line for line in lines)


def test_quiet_after_the_subcommand_turns_progress_off(capsys) -> None:
    assert main([*SHORT_FOLLOW, "-q"]) == 0
    captured = capsys.readouterr()
    assert json.loads(captured.out)["experiment"] == "follow"
    assert captured.err == ""


def test_eval_paths_json_is_unchanged_by_progress(tmp_path, capsys) -> None:
    data = _dataset(tmp_path / "ds")
    args = ["eval-paths", str(data), "--device", "cpu", "--segmenter", "graph", "--json",
            "--report", str(tmp_path / "report")]
    assert main(args) == 0
    loud = capsys.readouterr()
    assert main(["-q", *args]) == 0
    quiet = capsys.readouterr()
    assert loud.out == quiet.out and quiet.err == ""
    assert json.loads(loud.out)["frames"][1]["frame"] == "b.png"
    lines = loud.err.splitlines()
    assert lines[0].startswith("eval-paths  50%  1/2 images") and lines[0].endswith("a.png")
    assert lines[-1].startswith("eval-paths: finished, 2/2 images in ")


def test_eval_paths_overlay_shows_status_command_and_iou(tmp_path, capsys) -> None:
    data = _dataset(tmp_path / "ds")
    assert main(["-q", "eval-paths", str(data), "--device", "cpu", "--segmenter", "graph",
                 "--report", str(tmp_path / "report")]) == 0
    capsys.readouterr()
    overlay = cv2.imread(str(tmp_path / "report" / "a.png"))
    plain = cv2.imread(str(DEMO_PHOTO))
    h, w = plain.shape[:2]
    # the text block top-left: the bars and their labels, the status, the IoU line
    block = np.abs(overlay[: h // 4, : w // 2].astype(int) - plain[: h // 4, : w // 2]).sum(2)
    rows = np.flatnonzero(block.max(axis=1) > 60)
    assert rows.size and rows.max() > 30  # lines under the two bars (each 6 px tall)


def test_follow_beta_says_when_its_answer_is_the_top_of_the_grid() -> None:
    run = {"start": "centre", "completed": True, "distance_m": 3.0, "lateral_rms_m": 0.1,
           "lateral_max_m": 0.2, "time_off_path_s": 0.0}
    base = {"experiment": "follow-beta", "size": "160x120", "rate_hz": 4.0,
            "latency_ms": 40.0, "device": "cpu", "max_v": 0.53}
    top = {**base, "max_beta": 0.02, "max_beta_is_grid_top": True,
           "sweep": [{"beta": 0.02, "all_completed": True, "mean_speed_m_s": 0.3,
                      "runs": [run]}]}
    assert "largest beta of the grid, so the limit may be higher" in format_beta_table(top)
    failed = {**run, "completed": False}
    below = {**base, "max_beta": None, "max_beta_is_grid_top": False,
             "sweep": [{"beta": b, "all_completed": False, "mean_speed_m_s": 0.3,
                        "runs": [failed]} for b in (0.02, 0.01)]}
    assert "the limit is below 0.01" in format_beta_table(below)
    inside = {**top, "max_beta": 0.01, "max_beta_is_grid_top": False,
              "sweep": [below["sweep"][0], {**top["sweep"][0], "beta": 0.01}]}
    text = format_beta_table(inside)
    assert "may be higher" not in text and "below" not in text


def test_follow_beta_flags_a_first_beta_that_completes(capsys) -> None:
    assert main(["-q", "experiment", "follow-beta", "--device", "cpu", "--json", "--seed", "2",
                 "--set", "betas=0.014", "--set", "starts=centre", "--set", "start_s_m=11",
                 "--set", "end_s_m=13", "--set", "size=160x120",
                 "--set", "latency_s=0.04"]) == 0
    result = json.loads(capsys.readouterr().out)
    assert result["max_beta"] == 0.014 and result["max_beta_is_grid_top"] is True


SPUR = ["--device", "cpu", "--json", "--set", "route=spur", "--set", "loops=1"]


def _progress_lines(captured, label: str, unit_count: str) -> list[str]:
    """Check that stderr holds only ``label``'s progress, ending with ``unit_count``."""
    lines = captured.err.splitlines()
    assert lines, "no progress on stderr"
    assert all(line.startswith(f"experiment {label}") for line in lines), lines
    assert lines[-1].startswith(f"experiment {label}: finished, {unit_count} in "), lines
    return lines


def test_experiment_hybrid_shows_its_phases_on_stderr_only(capsys) -> None:
    assert main(["experiment", "hybrid", *SPUR, "--set", "landmark_only=false"]) == 0
    captured = capsys.readouterr()
    result = json.loads(captured.out)  # stdout is exactly one JSON object
    assert result["experiment"] == "hybrid" and result["status"] == "done"
    lines = _progress_lines(captured, "hybrid", "2/2 phases")
    assert any("teach step" in line for line in lines[:-1])
    assert any("replay loop 1/1 step 2/2 node lawn" in line for line in lines[:-1])


def test_experiment_hybrid_mc_counts_the_teach_and_every_replay(capsys) -> None:
    assert main(["experiment", "hybrid-mc", *SPUR, "--set", "runs=3",
                 "--set", "orders=path-first"]) == 0
    captured = capsys.readouterr()
    assert json.loads(captured.out)["experiment"] == "hybrid-mc"
    lines = _progress_lines(captured, "hybrid-mc", "4/4 runs")
    for run in (1, 2, 3):
        assert any(f"path-first run {run} loop 1/1" in line for line in lines), lines


def test_experiment_explore_counts_its_paths(capsys, monkeypatch) -> None:
    import functools

    import exanav.pipeline.progress
    from exanav.pipeline.experiments.explore import area_entry_m
    from exanav.pipeline.experiments.follow import path_line
    from exanav.robot.sim.world import build_world

    # a line every 10 s would leave a run this short without one: write them at once
    monkeypatch.setattr(exanav.pipeline.progress, "Reporter",
                        functools.partial(exanav.pipeline.progress.Reporter, interval_s=1e-3))

    world = build_world("plaza")
    s0, s1 = area_entry_m(world, path_line(world, "loop path"))
    margin = s1 - s0 - 1.5  # start 1.5 m before the open area: a short run
    assert main(["experiment", "explore", "--device", "cpu", "--json", "--set",
                 "cases=plaza:loop path", "--set", f"start_margin_m={margin:.3f}"]) == 0
    captured = capsys.readouterr()
    (edge,) = json.loads(captured.out)["edges"]
    assert edge["path"] == "loop path"
    lines = _progress_lines(captured, "explore", "1/1 paths")
    assert any("plaza:loop path" in line for line in lines[:-1]), lines
