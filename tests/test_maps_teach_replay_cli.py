import os

import numpy as np
import pytest

from exanav.maps.landmarks import Route, Segment
from exanav.maps.store import MapStore
from exanav.pipeline.cli import main
from exanav.pipeline.cli.teach import read_keys


def test_teach_needs_a_terminal_or_auto(tmp_path, capsys, monkeypatch):
    monkeypatch.setattr("sys.stdin.isatty", lambda: False, raising=False)
    assert main(["teach", "--map", "m", "--sim", "square", "--maps-dir", str(tmp_path)]) == 2
    assert "pass --auto" in capsys.readouterr().err


def test_teach_auto_needs_sim_and_valid_name(tmp_path, capsys):
    args = ["--camera", "0", "--robot", "loop://", "--maps-dir", str(tmp_path)]
    assert main(["teach", "--map", "m", "--auto", *args]) == 2
    assert "--auto drives a simulator route" in capsys.readouterr().err
    assert (
        main(["teach", "--map", "../m", "--sim", "square", "--auto", "--maps-dir", str(tmp_path)])
        == 2
    )
    assert "map name '../m'" in capsys.readouterr().err


def test_replay_refuses_a_missing_map_or_another_scheme(tmp_path, capsys):
    assert main(["replay", "--map", "none", "--sim", "square", "--maps-dir", str(tmp_path)]) == 2
    assert "no map named 'none'" in capsys.readouterr().err
    seg = Segment.empty(0.0, 1.0, 32)
    MapStore(tmp_path).save("orbmap", Route([seg], scheme="orb"))
    assert main(["replay", "--map", "orbmap", "--sim", "square", "--maps-dir", str(tmp_path)]) == 2
    assert "taught with --scheme orb" in capsys.readouterr().err


def test_keys_are_decoded_from_a_pipe():
    r, w = os.pipe()
    try:
        os.write(w, b"\x1b[A\x1b[Dx \x1b[Cq")
        assert read_keys(r) == ["forward", "left", "stop", "right", "quit"]
        assert read_keys(r) == []
    finally:
        os.close(r)
        os.close(w)


def test_replay_short_map_in_the_simulator(tmp_path, capsys):
    pytest.importorskip("exanav.robot.sim.simulation")
    from exanav.pipeline.experiments.landmarks import teach_route
    from exanav.pipeline.landmarks.features import create
    from exanav.pipeline.landmarks.teach import Teacher
    from exanav.robot.sim import Simulation

    sim = Simulation("square", seed=1, device="cpu")
    ext = create("star-brief", 600, threshold=10, upsample=2)
    route = teach_route(sim, np.array([[0.0, 0.0], [2.0, 0.0]]), Teacher(ext))
    MapStore(tmp_path).save("short", route, format="text")
    assert (
        main(
            [
                "replay",
                "--map",
                "short",
                "--sim",
                "square",
                "--seed",
                "2",
                "--json",
                "--maps-dir",
                str(tmp_path),
                "--overlay",
                str(tmp_path / "ov"),
                "--device",
                "cpu",
            ]
        )
        == 0
    )
    import json

    out = json.loads(capsys.readouterr().out)
    assert out["status"] == "done" and out["statuses"]["ok"] > 10
    assert out["visual_distance"] is True  # the experiments' replay, by default
    x, y, _ = out["final_true_pose"]
    assert abs(x - sim.true_pose.x) < 0.15 and abs(y - sim.true_pose.y) < 0.15
    assert len(list((tmp_path / "ov").glob("replay_*.png"))) >= 3


def test_replay_runs_algorithm_5_alone_only_when_asked():
    from exanav.pipeline.cli import build_parser

    parser = build_parser()
    base = ["replay", "--map", "m", "--sim", "square"]
    assert parser.parse_args(base).visual_distance is True
    assert parser.parse_args([*base, "--visual-distance"]).visual_distance is True
    assert parser.parse_args([*base, "--no-visual-distance"]).visual_distance is False


class FakeTeacher:
    """Records the operator calls; drives forward while told to."""

    def __init__(self):
        self.calls = []
        self.v = 0.0

    def forward(self, w=0.0):
        self.calls.append("forward")
        self.v = 0.3

    def turn(self, direction=1.0, rate_rad_s=None):
        self.calls.append(f"turn{direction:+.0f}")
        self.v = 0.0

    def stop(self):
        self.calls.append("stop")
        self.v = 0.0

    def step(self, frame, odometry):
        from exanav.pipeline.navigator import NavigatorOutput
        from exanav.robot.types import Command

        return NavigatorOutput(Command(self.v, 0.0), "teaching")


class StillPlant:
    def __init__(self):
        from exanav.robot.types import Pose2D

        self.pose = Pose2D()
        self.commands = []

    def camera(self):
        return np.zeros((2, 2, 3), np.uint8)

    @property
    def odometry_pose(self):
        return self.pose

    @property
    def true_pose(self):
        return None

    def step(self, command, dt):
        self.commands.append(command.v)


def test_keyboard_teleop_drives_the_teacher_in_the_loop():
    from exanav.pipeline.cli.teach import KeyboardTeleop
    from exanav.pipeline.runner import run

    r, w = os.pipe()
    try:
        now = [0.0]
        slept = []
        teacher = FakeTeacher()

        def sleep(s):
            slept.append(s)
            now[0] += s

        teleop = KeyboardTeleop(teacher, r, pace_s=0.2, clock=lambda: now[0], sleep=sleep)
        keys = {0: b"\x1b[A", 2: b"\x1b[D", 3: b"q"}

        def before(log):
            os.write(w, keys.get(len(log), b""))
            teleop(log)

        log = run(teacher, StillPlant(), rate_hz=5.0, before_step=before,
                  stop_when=teleop.stop_when)
    finally:
        os.close(r)
        os.close(w)
    assert teacher.calls == ["forward", "turn+1", "stop"]
    assert log.stop_reason == "stop_when" and len([s for s in log.status if s != "end"]) == 4
    assert [c.v for c in log.command[:4]] == [0.3, 0.3, 0.0, 0.0]
    assert slept == pytest.approx([0.2, 0.2, 0.2])  # the simulator held to real time
    with pytest.raises(ValueError, match="pace_s=0"):
        KeyboardTeleop(teacher, 0, pace_s=0)


def test_open_plant_builds_the_simulator_at_an_offset():
    import argparse

    from exanav.pipeline.cli.plants import add_plant_arguments, open_plant
    from exanav.robot.sim import pose_right_of

    parser = argparse.ArgumentParser()
    add_plant_arguments(parser)
    args = parser.parse_args(["--sim", "square", "--seed", "3"])
    args.device = "cpu"
    base = open_plant(args)
    moved = open_plant(args, start_right_m=0.5)
    want = pose_right_of(base.world.start, 0.5)
    assert moved.true_pose == want and moved.odometry_pose == want and moved.seed == 3
    assert base.true_pose == base.world.start
    with pytest.raises(ValueError, match="sim_options"):
        open_plant(args, speed=1.0)
    args = parser.parse_args(["--images", "somewhere"])
    with pytest.raises(ValueError, match="--images needs --robot URL"):
        open_plant(args)
