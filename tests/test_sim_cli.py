"""``exanav sim view``: one frame to a PNG."""

from __future__ import annotations

import json

import cv2
import pytest

from exanav.pipeline.cli import main


def test_sim_view_writes_png(tmp_path, capsys) -> None:
    out = tmp_path / "frame.png"
    assert main(["sim", "view", "square", "--pose", "0", "0", "90", "--out", str(out),
                 "--device", "cpu"]) == 0
    img = cv2.imread(str(out))
    assert img.shape == (240, 320, 3) and img.std() > 10
    info = json.loads(capsys.readouterr().out)
    assert info["world"] == "square" and info["pose"]["theta_deg"] == pytest.approx(90)
    assert info["on_path"] is True


def test_sim_view_default_pose_and_large_size(tmp_path, capsys) -> None:
    out = tmp_path / "start.png"
    assert main(["sim", "view", "corridor", "--out", str(out), "--size", "640x480",
                 "--device", "cpu"]) == 0
    assert cv2.imread(str(out)).shape == (480, 640, 3)
    info = json.loads(capsys.readouterr().out)
    assert (info["pose"]["x"], info["pose"]["y"]) == (1.0, 0.0)


def test_sim_view_unknown_world(tmp_path, capsys) -> None:
    assert main(["sim", "view", "atlantis", "--out", str(tmp_path / "x.png")]) == 2
    assert "not bundled" in capsys.readouterr().err


def test_sim_drive_writes_logs(tmp_path, capsys) -> None:
    out = tmp_path / "run"
    assert main(["sim", "drive", "square", "--out", str(out), "--seed", "3",
                 "--device", "cpu"]) == 0
    summary = json.loads(capsys.readouterr().out)
    assert summary["finished"] and summary["route"] == "square"
    assert summary["distance_m"] == pytest.approx(20.0, rel=0.1)
    assert summary["end_error_m"] > 0.0
    on_disk = json.loads((out / "summary.json").read_text())
    assert on_disk["end_error_m"] == pytest.approx(summary["end_error_m"])
    assert (out / "trajectory.csv").read_text().count("\n") == summary["frames"] + 1
    assert cv2.imread(str(out / "trajectory.png")) is not None
