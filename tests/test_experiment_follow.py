"""Tests of the closed-loop path following experiment.

The pieces (centre line geometry, the sampling plant, the latency measurement, the
settings and the navigator they build) are tested against fakes; the navigator itself
(look-ahead law, scan, statuses) in tests/test_path_navigator.py; short closed loops (10 m of
the campus south path from 0.5 m right of the centre line, at 160x120, and others)
check that the follower, behind its acquisition scan, really drives the simulated
robot along the path. The scan itself is tested in tests/test_acquisition.py.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field

import numpy as np
import pytest

from exanav.pipeline.experiments import registry
from exanav.pipeline.experiments.follow import (
    CentreLine,
    FollowSettings,
    SampledPlant,
    format_beta_table,
    format_table,
    latency_frames,
    measure_latency,
    run_beta_sweep,
    run_follow,
    standard_starts,
)
from exanav.pipeline.path_following.follower import PathResult
from exanav.pipeline.path_following.navigator import PathNavigator
from exanav.robot.sim.world import Route
from exanav.robot.types import Command, Pose2D

RUN_KEYS = {"start", "completed", "distance_m", "lateral_rms_m", "lateral_max_m",
            "time_off_path_s"}


# ------------------------------------------------------------------ centre line
def _line() -> CentreLine:
    return CentreLine(np.array([[0.0, 0.0], [4.0, 0.0], [4.0, 3.0], [10.0, 3.0]]), 1.0)


def test_centre_line_round_trip_and_sign_match_route():
    line = _line()
    route = Route("r", line.points)
    assert line.length_m == pytest.approx(13.0)
    for s, lat in [(1.0, 0.3), (2.0, -0.4), (5.5, 0.2), (8.0, -0.7), (12.0, 0.0)]:
        p = line.pose_at(s, lat)
        got_s, got_lat = line.project(p.x, p.y)
        assert got_s == pytest.approx(s, abs=1e-9)
        assert got_lat == pytest.approx(lat, abs=1e-9)
        assert got_lat == pytest.approx(route.lateral_error(p.x, p.y), abs=1e-9)


def test_centre_line_headings():
    line = _line()
    assert line.pose_at(1.0).theta == pytest.approx(0.0)
    assert line.pose_at(5.0).theta == pytest.approx(math.pi / 2)
    turned = line.pose_at(1.0, 0.0, math.radians(30))
    assert turned.theta == pytest.approx(math.radians(30))


def test_centre_line_rejects_bad_input():
    with pytest.raises(ValueError, match="points has shape"):
        CentreLine(np.zeros((1, 2)), 1.0)
    with pytest.raises(ValueError, match="repeated"):
        CentreLine(np.array([[0.0, 0.0], [0.0, 0.0], [1.0, 0.0]]), 1.0)
    with pytest.raises(ValueError, match="half_width_m"):
        CentreLine(np.array([[0.0, 0.0], [1.0, 0.0]]), 0.0)
    with pytest.raises(ValueError, match="s=20"):
        _line().pose_at(20.0)


def test_standard_starts_are_centre_offsets_edges_and_a_changed_appearance():
    starts = {s.name: s for s in standard_starts(1.0, 0.1)}
    assert starts["centre"].lateral_m == 0.0
    assert starts["left_0.5m"].lateral_m == 0.5
    assert starts["right_0.5m"].lateral_m == -0.5
    for side, sign in (("left", 1), ("right", -1)):
        for angle in (30, 45):
            s = starts[f"edge_{side}_{angle}deg"]
            assert s.heading_deg == pytest.approx(sign * angle)  # turned away from the path
            assert s.lateral_m == pytest.approx(sign * 0.9)  # literally at the edge
    changed = starts["appearance_autumn_low_sun"].appearance
    assert changed["season"] != "summer" and changed["sun_elevation_deg"] < 42
    assert changed["shadow_strength"] > 0.45
    with pytest.raises(ValueError, match="margin_m"):
        standard_starts(1.0, -0.1)
    with pytest.raises(ValueError, match="margin_m"):
        standard_starts(1.0, 1.0)


class FixedFollower:
    """A follower whose every result is the same (no segmentation)."""

    def __init__(self, midpoints: np.ndarray, status: str = "ok") -> None:
        self.midpoints = midpoints
        self.status = status

    def step(self, frame, odometry=None):
        return PathResult(command=Command(0.123, 0.456), status=self.status,
                          midpoints=self.midpoints)


def test_every_run_starts_with_the_acquisition_scan_unless_switched_off():
    follower = FixedFollower(np.zeros((0, 2)))
    nav = FollowSettings(acquisition={"scan_deg": 60}).make_navigator(follower=follower,
                                                                      frame_delay=2)
    assert isinstance(nav, PathNavigator) and nav.follower is follower
    assert nav.acquire is True and nav.frame_delay == 2
    assert math.degrees(nav.scan.scan_rad) == pytest.approx(60.0)
    assert nav.ground.height_m == 0.40 and nav.ground.tilt_deg == 8.0
    assert FollowSettings(acquire=False).make_navigator(follower=follower).acquire is False
    assert nav.lookahead(320, 240) == (140, 165)


def test_settings_gains_override_the_robot_profile():
    nav = FollowSettings(beta=0.03, robot={"no_load_rpm": 400}).make_navigator(
        follower=FixedFollower(np.zeros((0, 2))))
    assert nav.robot.follow_beta == 0.03 and nav.robot.no_load_rpm == 400
    assert nav.robot.follow_alpha == 6e-4  # the profile's
    assert nav.gains(160, 120) == pytest.approx((4 * 6e-4, 2 * 0.03))
    with pytest.raises(ValueError, match="lookahead_near_m"):
        FollowSettings(robot={"lookahead_near_m": 3.0, "lookahead_far_m": 2.0})


def test_latency_frames_are_the_runners_whole_periods():
    assert latency_frames(0.04, 4.0) == 0
    assert latency_frames(0.3, 4.0) == 1
    assert latency_frames(0.5, 4.0) == 2  # exactly two periods


# ---------------------------------------------------------------- sampling plant
@dataclass
class FakeSim:
    """Records the commands and durations it is driven with; moves at v along x."""

    pose: Pose2D = field(default_factory=Pose2D)
    time_s: float = 0.0
    calls: list[tuple[Command, float]] = field(default_factory=list)
    off_path_x: float = 1e9

    @property
    def true_pose(self) -> Pose2D:
        return self.pose

    @property
    def odometry_pose(self) -> Pose2D:
        return self.pose

    def step(self, command: Command, dt: float) -> Pose2D:
        self.calls.append((command, dt))
        self.pose = Pose2D(self.pose.x + command.v * dt, self.pose.y, 0.0)
        self.time_s += dt
        return self.pose

    def on_path(self, pose: Pose2D) -> bool:
        return pose.x < self.off_path_x

    def camera(self) -> np.ndarray:
        return np.zeros((4, 4, 3), np.uint8)


def test_sampled_plant_records_the_true_pose_every_sample_period():
    sim = FakeSim(off_path_x=0.05)
    line = CentreLine(np.array([[0.0, 0.0], [100.0, 0.0]]), 1.0)
    plant = SampledPlant(sim, line, sample_dt_s=0.05)
    plant.step(Command(0.2, 0.0), 0.02)  # a latency's remainder: one short piece
    plant.step(Command(0.4, 0.0), 0.23)  # the rest of the period: 4 x 0.05 + 0.03
    assert [dt for _, dt in sim.calls] == pytest.approx([0.02, 0.05, 0.05, 0.05, 0.05, 0.03])
    assert len(plant.samples) == 7  # the start and one per piece
    assert plant.samples[-1].t == pytest.approx(0.25)
    assert plant.samples[-1].s_m == pytest.approx(0.2 * 0.02 + 0.4 * 0.23)
    assert plant.best_s_m == pytest.approx(plant.samples[-1].s_m)
    assert plant.samples[-1].travel_m == pytest.approx(plant.samples[-1].s_m)
    assert plant.samples[1].on_path and not plant.samples[-1].on_path
    with pytest.raises(ValueError, match="sample_dt_s"):
        SampledPlant(FakeSim(), line, sample_dt_s=0.0)
    with pytest.raises(ValueError, match="dt=-1"):
        plant.step(Command.stop(), -1.0)


def test_the_runner_applies_the_latency_to_the_sampled_plant():
    from exanav.pipeline.runner import run

    class Constant:
        def __init__(self):
            self.k = 0

        def step(self, frame, odometry):
            from exanav.pipeline.navigator import NavigatorOutput

            self.k += 1
            return NavigatorOutput(Command(0.1 * self.k, 0.0))

    sim = FakeSim()
    plant = SampledPlant(sim, CentreLine(np.array([[0.0, 0.0], [100.0, 0.0]]), 1.0))
    run(Constant(), plant, rate_hz=4.0, latency_s=0.04, max_time_s=0.5)
    first, second = Command(0.1, 0.0), Command(0.2, 0.0)
    assert sum(dt for c, dt in sim.calls if c == Command.stop()) == pytest.approx(0.04)
    assert sum(dt for c, dt in sim.calls if c == first) == pytest.approx(0.25)
    assert sum(dt for c, dt in sim.calls if c == second) == pytest.approx(0.21)


# --------------------------------------------------------------------- latency
class TimedFollower:
    """Takes a scripted time per frame on an injected clock."""

    def __init__(self, durations: list[float]) -> None:
        self.durations = iter(durations)
        self.now = 0.0
        self.frames = 0

    def clock(self) -> float:
        return self.now

    def step(self, frame, odometry=None):
        self.frames += 1
        self.now += next(self.durations)


def test_measure_latency_is_the_median_after_warmup():
    follower = TimedFollower([5.0, 3.0, 0.010, 0.030, 0.020, 0.500, 0.020])
    frames = [np.zeros((4, 4, 3), np.uint8)] * 7
    got = measure_latency(follower, frames, warmup=2, clock=follower.clock)
    assert follower.frames == 7
    assert got == pytest.approx(0.020)
    with pytest.raises(ValueError, match="warmup=2"):
        measure_latency(follower, frames[:2], warmup=2)


# -------------------------------------------------------------------- settings
def test_settings_pick_the_followers_method():
    from exanav.pipeline.path_following.config import ROBUST

    cfg = FollowSettings(method="robust", follower={"opening_ksize": 5}).follower_config()
    assert cfg == ROBUST.override(opening_ksize=5) and ROBUST.region.opening_ksize != 5
    assert cfg.region.opening_ksize == 5


def test_settings_robot_overrides():
    assert FollowSettings(robot={"no_load_rpm": 400}).robot_config().no_load_rpm == 400
    assert FollowSettings().robot_config().no_load_rpm == 160


def test_settings_mount_the_simulated_camera_as_the_robot_profile_says():
    cam = FollowSettings(size=(160, 120), robot={"camera_tilt_deg": 10.0}).camera_config()
    assert (cam.width, cam.height, cam.tilt_deg, cam.height_m) == (160, 120, 10.0, 0.40)


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"start_s_m": 10.0, "end_s_m": 5.0}, "start_s_m"),
        ({"size": (16, 16)}, "size"),
        ({"rate_hz": 0.0}, "rate_hz"),
        ({"latency_s": -0.1}, "latency_s"),
        ({"beta": 0.0}, "beta"),
        ({"acquire": "auto"}, "acquire"),
        ({"settle_m": -1.0}, "settle_m"),
        ({"method": "magic"}, "method"),
        ({"robot": {"warp_drive": True}}, "warp_drive"),
        ({"acquisition": {"scan_rate": 1.0}}, "scan_rate"),
    ],
)
def test_settings_reject_bad_values(kwargs, match):
    with pytest.raises(ValueError, match=match):
        FollowSettings(**kwargs)


def test_unknown_options_are_named():
    with pytest.raises(ValueError, match="no_such_option"):
        run_follow(no_such_option=1)
    with pytest.raises(ValueError, match="nowhere"):
        run_follow(starts="nowhere", latency_s=0.0, end_s_m=2.0)


def test_tables_show_every_run():
    result = {"experiment": "follow", "course_m": 47.0, "size": "320x240", "rate_hz": 4.0,
              "latency_ms": 41.0, "device": "cpu", "alpha": 1e-4, "beta": 2e-3,
              "runs": [{"start": "centre", "completed": True, "distance_m": 47.0,
                        "lateral_rms_m": 0.1, "lateral_max_m": 0.3, "time_off_path_s": 0.0},
                       {"start": "edge_left_45deg", "completed": False, "distance_m": 2.0,
                        "lateral_rms_m": 2.0, "lateral_max_m": 3.0,
                        "time_off_path_s": 1.5}]}
    text = format_table(result)
    assert "centre" in text and "edge_left_45deg" in text and "1/2 completed" in text
    sweep = {"experiment": "follow-beta", "size": "320x240", "rate_hz": 4.0,
             "latency_ms": 41.0, "device": "cpu", "max_v": 0.53, "max_beta": 0.004,
             "sweep": [{"beta": 0.004, "all_completed": True, "mean_speed_m_s": 0.3,
                        "runs": result["runs"][:1]},
                       {"beta": 0.005, "all_completed": False, "mean_speed_m_s": 0.2,
                        "runs": result["runs"]}]}
    text = format_beta_table(sweep)
    assert "0.004" in text and "1/2" in text and "largest beta" in text


def test_follow_is_registered():
    exps = registry()
    assert exps["follow"].run is run_follow
    assert "follow-beta" in exps


# ---------------------------------------------------------------- closed loop
def test_short_closed_loop_from_the_right(tmp_path):
    """10 m of the straight leg after the bend, from 0.5 m right, at 160x120 and 4 Hz."""
    result = run_follow(seed=3, device="cpu", starts=["right_0.5m"], start_s_m=11.0,
                        end_s_m=21.0, size=(160, 120), latency_s=0.04,
                        report_dir=str(tmp_path))
    json.dumps(result, allow_nan=False)
    assert result["experiment"] == "follow"
    (run,) = result["runs"]
    assert set(run) == RUN_KEYS
    assert run["start"] == "right_0.5m"
    assert run["completed"] is True
    assert run["distance_m"] >= 10.0
    assert run["lateral_rms_m"] <= 0.15
    assert run["lateral_max_m"] <= 0.5
    assert run["time_off_path_s"] == 0.0
    assert (tmp_path / "right_0.5m" / "trajectory.png").stat().st_size > 1000
    assert (tmp_path / "follow.json").exists() and (tmp_path / "follow.txt").exists()
    summary = json.loads((tmp_path / "right_0.5m" / "summary.json").read_text())
    assert summary["stop_reason"] == "end"


def test_cli_runs_a_short_follow_and_prints_one_json_object(capsys):
    from exanav.pipeline.cli import main

    code = main(["experiment", "follow", "--device", "cpu", "--json", "--seed", "1",
                 "--set", "starts=centre", "--set", "start_s_m=11", "--set", "end_s_m=14",
                 "--set", "size=160x120", "--set", "latency_s=0.04"])
    assert code == 0
    out = json.loads(capsys.readouterr().out)
    assert out["experiment"] == "follow" and out["latency_ms"] == 40.0
    assert [set(r) for r in out["runs"]] == [RUN_KEYS]
    assert out["runs"][0]["completed"] is True


def test_cli_rejects_malformed_options(capsys):
    from exanav.pipeline.cli import main

    assert main(["experiment", "follow", "--set", "beta"]) == 2
    assert "KEY=VALUE" in capsys.readouterr().err


def test_short_beta_sweep_reports_the_largest_completing_beta(tmp_path):
    result = run_beta_sweep(seed=2, device="cpu", betas=0.014, starts="centre",
                            start_s_m=11.0, end_s_m=14.0, size=(160, 120), latency_s=0.04,
                            report_dir=str(tmp_path))
    assert result["experiment"] == "follow-beta"
    assert result["max_v"] == pytest.approx(0.532, abs=1e-3)  # the ExaBot's top speed
    (row,) = result["sweep"]
    assert row["beta"] == 0.014 and row["all_completed"] is True
    assert [set(r) for r in row["runs"]] == [RUN_KEYS]
    assert 0.1 < row["mean_speed_m_s"] <= 0.54
    assert result["max_beta"] == 0.014
    assert (tmp_path / "follow-beta.txt").exists()
    assert (tmp_path / "beta_0.014" / "centre" / "trajectory.png").exists()


def test_short_closed_loop_through_the_tree_shadows_of_the_changed_appearance():
    """6 m of the low-sun run across the tree shadow at ~26 m (lost before shadow matching).

    With the robust method's shadow matching off, the same run leaves the path within
    4.3 m (measured: lateral max 3.05 m); bench/results/follow-history.md.
    """
    result = run_follow(seed=0, device="cpu", starts=["appearance_autumn_low_sun"],
                        start_s_m=23.0, end_s_m=29.0, size=(160, 120), latency_s=0.04)
    (run,) = result["runs"]
    assert run["completed"] is True, run
    assert run["lateral_rms_m"] <= 0.15
    assert run["time_off_path_s"] == 0.0


def test_device_rate_is_back_to_back_frames_capped_by_the_camera():
    from exanav.pipeline.experiments.follow import device_rate_hz

    assert device_rate_hz(0.179) == pytest.approx(1 / 0.179)
    assert device_rate_hz(0.179) * 0.179 < 1.0  # the command lands inside its own period
    assert device_rate_hz(0.002) == 30.0 and device_rate_hz(0.002, 60.0) == 60.0
    assert device_rate_hz(0.0) == 30.0


def test_beta_sweep_at_the_devices_rate_runs_slow_perception_at_fewer_frames():
    result = run_beta_sweep(seed=2, device="cpu", betas=0.014, starts="centre",
                            start_s_m=11.0, end_s_m=12.5, size=(160, 120), latency_s=0.125,
                            rate_hz="device")  # fmt: skip
    assert result["rate_hz"] == pytest.approx(8.0, rel=1e-6)
    assert result["sweep"][0]["runs"][0]["distance_m"] > 0.5
    with pytest.raises(ValueError, match="camera_hz"):
        run_beta_sweep(device="cpu", betas=0.014, rate_hz="device", camera_hz=0)
