"""``--record`` and ``--from-recording`` end to end: a simulator run recorded and replayed."""

from __future__ import annotations

import numpy as np
import pytest

from exanav.pipeline.cli import main
from exanav.pipeline.recording import read_recording


def _commands(path) -> tuple[np.ndarray, list[str]]:
    rec = read_recording(path)
    return (np.array([[c.v, c.w] for _, c in rec.commands]),
            [s["status"] for _, s in rec.statuses])


@pytest.fixture(scope="module")
def recorded(tmp_path_factory):
    """A 12 s follow run in the plaza, recorded with PNG and with JPEG frames, and replayed."""
    root = tmp_path_factory.mktemp("rec")
    for fmt in ("png", "jpeg"):
        assert main(["follow", "--sim", "plaza", "--method", "robust", "--max-time", "12",
                     "--record", str(root / f"{fmt}.mcap"), "--record-images", fmt]) == 0
        assert main(["follow", "--from-recording", str(root / f"{fmt}.mcap"), "--method",
                     "robust", "--record", str(root / f"{fmt}-replay.mcap"),
                     "--record-images", "png"]) == 0
    return root


def test_replaying_a_png_recording_gives_the_same_commands(recorded, capsys) -> None:
    drove, drove_status = _commands(recorded / "png.mcap")
    replayed, replayed_status = _commands(recorded / "png-replay.mcap")
    assert len(drove) == 48 and np.abs(drove[:, 0]).max() > 0.1  # it drove
    np.testing.assert_array_equal(replayed, drove)  # lossless frames: exactly
    assert replayed_status == drove_status


def test_replaying_a_jpeg_recording_stays_close(recorded) -> None:
    # JPEG changes pixels, so segments and the path's middle points move a little: the
    # statuses agree, the commands within the measured spread of this run
    drove, drove_status = _commands(recorded / "jpeg.mcap")
    replayed, replayed_status = _commands(recorded / "jpeg-replay.mcap")
    assert replayed_status == drove_status
    diff = np.abs(replayed - drove)
    assert diff[:, 0].mean() < 0.04 and diff[:, 1].mean() < 0.06  # [m/s], [rad/s]
    assert diff[:, 0].max() < 0.15 and diff[:, 1].max() < 0.25


def test_the_replay_keeps_recorded_time_and_ground_truth(recorded) -> None:
    drove = read_recording(recorded / "png.mcap")
    replayed = read_recording(recorded / "png-replay.mcap")
    rel = [f.t_ns - drove.start_ns for f in drove.frames]
    assert [f.t_ns - replayed.start_ns for f in replayed.frames] == rel
    assert rel == [round(k * 0.25e9) for k in range(48)]  # 4 Hz, monotonic
    assert [s["true"] for _, s in replayed.statuses] == [s["true"] for _, s in drove.statuses]


def test_record_logs_frames_and_odometry_and_only_stops(tmp_path, capsys) -> None:
    out = tmp_path / "raw.mcap"
    assert main(["record", str(out), "--sim", "square", "--duration", "1",
                 "--topic", "odom=/wheel/odom"]) == 0
    assert "recorded 5 frames" in capsys.readouterr().out
    from exanav.pipeline.recording import Topics

    rec = read_recording(out, Topics(odom="/wheel/odom"))
    assert len(rec.frames) == 5 and len(rec.odometry) == 5
    assert all(c.v == 0.0 and c.w == 0.0 for _, c in rec.commands)
    assert {s["status"] for _, s in rec.statuses} == {"recording"}


@pytest.mark.parametrize(("argv", "message"), [
    (["follow", "--from-recording", "{tmp}/missing.mcap"], "no such file or folder"),
    (["follow", "--from-recording", "{tmp}/notes.txt"], "not an MCAP file"),
    (["follow", "--from-recording", "{tmp}/raw.mcap", "--robot", "loop://"], "drop --robot"),
    (["follow", "--from-recording", "{tmp}/raw.mcap", "--topic", "camera=/c"], "ROLE=NAME"),
    (["follow", "--sim", "square", "--record", "{tmp}/raw.mcap"], "exists"),
    (["follow", "--sim", "square", "--record", "{tmp}/run.bag"], "must end in .mcap"),
    (["record", "{tmp}/raw.mcap", "--sim", "square"], "exists"),
])
def test_bad_recordings_and_options_give_one_line_errors(tmp_path, capsys, argv,
                                                         message) -> None:
    (tmp_path / "notes.txt").write_text("not a recording\n")
    assert main(["record", str(tmp_path / "raw.mcap"), "--sim", "square",
                 "--duration", "0.4"]) == 0
    capsys.readouterr()
    assert main([a.format(tmp=tmp_path) for a in argv]) == 2
    err = capsys.readouterr().err.strip()
    assert message in err and "\n" not in err and "Traceback" not in err
