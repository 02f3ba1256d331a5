"""Tests of ``exanav follow`` on a folder of synthetic frames and on a video."""

from __future__ import annotations

import json

import cv2
import numpy as np
import pytest

from exanav.pipeline.cli import main
from exanav.pipeline.path_following import STAGES
from exanav.robot.config import RobotConfig
from tests.scenes import iou, make_scene

W, H = 160, 120


def _write(path, rgb):
    assert cv2.imwrite(str(path), cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR))


@pytest.fixture
def folder(tmp_path):
    d = tmp_path / "frames"
    d.mkdir()
    for i, kind in enumerate(("straight", "offset_left", "black")):
        _write(d / f"{i:02d}_{kind}.png", make_scene(kind, W, H, seed=i).image)
    (d / "03_broken.jpg").write_bytes(b"this is not a JPEG")
    _write(d / "04_tiny.png", make_scene("straight", W, H).image[:20, :20])
    (d / "notes.txt").write_text("not a frame")
    return d


def test_follow_folder_json_masks_overlays(folder, tmp_path, capsys, device):
    masks, overlays = tmp_path / "masks", tmp_path / "overlays"
    rc = main(
        ["follow", "--images", str(folder), "--segmenter", "graph", "--device", device,
         "--json", "--mask-dir", str(masks), "--overlay-dir", str(overlays)]
    )  # fmt: skip
    out, err = capsys.readouterr()
    assert rc == 1  # two frames skipped, the rest processed
    records = [json.loads(line) for line in out.splitlines()]
    assert [r["frame"] for r in records] == [
        "00_straight.png",
        "01_offset_left.png",
        "02_black.png",
    ]
    for r in records:
        assert set(r) == {"frame", "v", "w", "status", "horizon_row", "n_midpoints", "timings_ms"}
        assert tuple(r["timings_ms"]) == STAGES
    assert records[0]["status"] == "ok" and records[1]["w"] < 0
    assert records[2] == {**records[2], "status": "no_path", "v": 0.0, "w": 0.0, "n_midpoints": 0}
    assert "skipped 03_broken.jpg" in err and "skipped 04_tiny.png" in err
    mask = cv2.imread(str(masks / "00_straight.png"), cv2.IMREAD_UNCHANGED)
    assert mask.shape == (H, W) and set(np.unique(mask)) <= {0, 255}
    assert mask[: records[0]["horizon_row"]].max() == 0
    assert iou(mask, make_scene("straight", W, H, seed=0).mask) >= 0.9
    assert sorted(p.name for p in overlays.iterdir()) == [
        "00_straight.png", "01_offset_left.png", "02_black.png"
    ]  # fmt: skip
    assert cv2.imread(str(overlays / "01_offset_left.png")).shape == (H, W, 3)


def test_follow_video_text_output(tmp_path, capsys, device):
    video = tmp_path / "clip.avi"
    writer = cv2.VideoWriter(str(video), cv2.VideoWriter_fourcc(*"MJPG"), 10, (W, H))
    assert writer.isOpened()
    for seed in range(3):
        writer.write(cv2.cvtColor(make_scene("offset_right", W, H, seed=seed).image,
                                  cv2.COLOR_RGB2BGR))  # fmt: skip
    writer.release()
    masks = tmp_path / "m"
    rc = main(["follow", "--video", str(video), "--segmenter", "graph", "--device", device,
               "--mask-dir", str(masks), "--max-frames", "2"])  # fmt: skip
    out, _ = capsys.readouterr()
    assert rc == 0
    lines = out.splitlines()
    assert len(lines) == 3 and lines[-1].startswith("2 frames")
    assert "w= +" in lines[0]  # robot right of the path: turn left
    assert sorted(p.name for p in masks.iterdir()) == ["000000.png", "000001.png"]


def test_follow_usage_errors(tmp_path, capsys):
    assert main(["follow", "--images", str(tmp_path / "missing"), "--device", "cpu"]) == 2
    assert "no such folder" in capsys.readouterr().err
    empty = tmp_path / "empty"
    empty.mkdir()
    assert main(["follow", "--images", str(empty), "--device", "cpu"]) == 2
    assert "no image files" in capsys.readouterr().err
    assert main(["follow", "--images", str(empty), "--video", "x.avi"]) == 2
    assert main(["follow", "--images", str(empty), "--segmenter", "slic"]) == 2


def test_follow_robust_method_with_temporal_smoothing(tmp_path, capsys, device):
    d = tmp_path / "seq"
    d.mkdir()
    for i in range(3):
        _write(d / f"{i:02d}.png", make_scene("offset_left", W, H, seed=20 + i).image)
    masks = tmp_path / "m"
    rc = main(["follow", "--images", str(d), "--segmenter", "graph", "--device", device,
               "--method", "robust", "--temporal", "0.4", "--json",
               "--mask-dir", str(masks)])  # fmt: skip
    out, _ = capsys.readouterr()
    assert rc == 0
    records = [json.loads(line) for line in out.splitlines()]
    assert [r["status"] for r in records] == ["ok"] * 3
    assert all(r["w"] < 0 for r in records)  # path on the right: turn right
    for i in range(3):
        mask = cv2.imread(str(masks / f"{i:02d}.png"), cv2.IMREAD_UNCHANGED)
        assert iou(mask, make_scene("offset_left", W, H, seed=20 + i).mask) >= 0.9
    assert main(["follow", "--images", str(d), "--device", "cpu", "--temporal", "1.5"]) == 2
    assert "--temporal: 1.5 must be in [0, 1]" in capsys.readouterr().err


# ------------------------------------------------------ the navigator in the CLI
def _bundled(tmp_path, mirrored: bool = False):
    from importlib import resources

    data = (resources.files("exanav.pipeline.data") / "demo_gravel_path.png").read_bytes()
    rgb = cv2.cvtColor(cv2.imdecode(np.frombuffer(data, np.uint8), cv2.IMREAD_COLOR),
                       cv2.COLOR_BGR2RGB)
    d = tmp_path / ("mirrored" if mirrored else "photo")
    d.mkdir()
    _write(d / "gravel.png", np.ascontiguousarray(rgb[:, ::-1]) if mirrored else rgb)
    return d


def _one_record(capsys, argv):
    assert main(argv) == 0
    (line,) = capsys.readouterr().out.splitlines()
    return json.loads(line)


def test_follow_runs_the_navigator_on_the_bundled_photo(tmp_path, capsys, device):
    """The gravel path bends left: the navigator turns left, the mirrored photo right.

    Its middle points in the look-ahead band (1.25-1.85 m for the ExaBot camera, rows
    140-164) lie about 75 px left of the image centre, so the law's |w| (about 1 rad/s)
    exceeds beta * n = 0.35 m/s: the thesis's printed formula would turn on the spot, the
    profile's inverse slowdown drives on slowly, v = (beta n)^2 / (beta n + |w|).
    """
    argv = ["follow", "--device", device, "--segmenter", "graph", "--method", "robust",
            "--json", "--images"]
    photo = _one_record(capsys, [*argv, str(_bundled(tmp_path))])
    mirrored = _one_record(capsys, [*argv, str(_bundled(tmp_path, mirrored=True))])
    assert photo["status"] == mirrored["status"] == "ok"
    assert photo["n_midpoints"] == 25  # the band's rows, not every row (79)
    assert photo["w"] > 0.5  # the path is on the left: turn left
    assert mirrored["w"] == pytest.approx(-photo["w"], abs=0.05)
    speed = 25 * RobotConfig().follow_beta
    for r in (photo, mirrored):
        assert r["v"] == pytest.approx(speed * speed / (speed + abs(r["w"])), rel=0.02)
        assert r["v"] > 0.05  # the path is in plain view: forward, slowly, while turning


def test_follow_drives_forward_where_the_path_is_ahead(tmp_path, capsys, device):
    d = tmp_path / "ahead"
    d.mkdir()
    _write(d / "straight.png", make_scene("straight", 320, 240, seed=0).image)
    r = _one_record(capsys, ["follow", "--images", str(d), "--device", device,
                             "--segmenter", "graph", "--json"])
    assert r["status"] == "ok" and r["v"] > 0.2 and abs(r["w"]) < 0.05
    assert r["n_midpoints"] == 25


def test_follow_sim_drives_the_simulated_robot_in_closed_loop(tmp_path, capsys):
    out, overlays = tmp_path / "run", tmp_path / "ov"
    rc = main(["follow", "--sim", "square", "--device", "cpu", "--segmenter", "graph",
               "--seed", "1", "--rate", "4", "--max-time", "2", "--json",
               "--out", str(out), "--overlay-dir", str(overlays)])
    assert rc == 0
    records = [json.loads(line) for line in capsys.readouterr().out.splitlines()]
    assert [r["frame"] for r in records] == list(range(8))  # 2 s at 4 Hz
    assert {r["status"] for r in records} <= {"ok", "acquiring", "no_path"}
    assert all(set(r) == {"frame", "v", "w", "status", "horizon_row", "n_midpoints",
                          "timings_ms"} for r in records)
    summary = json.loads((out / "summary.json").read_text())
    assert summary["world"] == "square" and summary["seed"] == 1
    assert summary["frames"] == 9 and summary["stop_reason"] == "time"  # 8 + the end row
    assert (out / "trajectory.csv").read_text().count("\n") == 10  # header + 9 rows
    assert (out / "trajectory.png").stat().st_size > 1000
    assert len(list(overlays.iterdir())) == 8
    moved = [r for r in records if r["v"] != 0.0 or r["w"] != 0.0]
    assert moved  # the loop drove the robot (turning to scan, or forward)


def test_follow_refuses_a_negative_camera_index_in_one_line(capsys):
    assert main(["follow", "--camera", "-1", "--device", "cpu"]) == 2
    err = capsys.readouterr().err.strip()
    assert "\n" not in err and "--camera: -1 must be an integer >= 0" in err


def test_follow_closed_loop_options_need_a_loop(tmp_path, capsys):
    assert main(["follow", "--images", str(tmp_path), "--out", str(tmp_path / "o")]) == 2
    assert "--out needs a closed loop" in capsys.readouterr().err
    assert main(["follow", "--sim", "square", "--rate", "0", "--device", "cpu"]) == 2
    assert "--rate: 0 must be in [0.1, 100] Hz" in capsys.readouterr().err
    assert main(["follow", "--sim", "square", "--robot", "loop://"]) == 2
    assert "give one" in capsys.readouterr().err


def test_follow_robot_drives_the_emulated_exabot_with_any_frame_source(tmp_path, capsys,
                                                                       monkeypatch):
    """``--images DIR --robot URL``: the firmware emulator on a pty, time moved by hand."""
    import os
    import tty

    from exanav.robot.config import RobotConfig
    from exanav.robot.firmware import FirmwareEmulator, FirmwareServer
    from exanav.robot.link import FdTransport
    from exanav.robot.plant import RobotPlant

    d = tmp_path / "frames"
    d.mkdir()
    for i in range(4):
        _write(d / f"{i:02d}.png", make_scene("straight", W, H, seed=i).image)
    master, slave = os.openpty()
    tty.setraw(slave)
    fw = FirmwareEmulator(RobotConfig())
    server = FirmwareServer(fw, FdTransport(master)).start()
    clock = {"now": 100.0}

    def sleep(seconds: float) -> None:  # the emulated board's time follows the plant's
        clock["now"] += seconds
        fw.advance(seconds)

    opened = RobotPlant.open.__func__

    def open_on_hand_clock(cls, url, frames, config=None, **_):
        return opened(cls, url, frames, config, clock=lambda: clock["now"], sleep=sleep,
                      heartbeat_s=None, timeout_s=0.05, retries=1)

    monkeypatch.setattr(RobotPlant, "open", classmethod(open_on_hand_clock))
    out, url = tmp_path / "run", os.ttyname(slave)
    try:
        rc = main(["follow", "--images", str(d), "--robot", url, "--device",
                   "cpu", "--segmenter", "graph", "--json", "--out", str(out)])
    finally:
        server.stop()
        os.close(slave)
    records = [json.loads(line) for line in capsys.readouterr().out.splitlines()]
    assert rc == 1  # the four frames were driven, then the folder ran dry: stale input
    assert [r["status"] for r in records[:4]] == ["ok"] * 4
    assert all(r["v"] > 0.2 for r in records[:4])  # the path is ahead: forward
    summary = json.loads((out / "summary.json").read_text())
    assert summary["stop_reason"] == "stale" and summary["robot"] == url
    assert summary["final_odometry"]["x"] > 0.1  # the encoders saw the wheels turn
    assert fw.stats.speed_commands >= 4 and fw.drive.pulse_rates == (0.0, 0.0)  # halted
