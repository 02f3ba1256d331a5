"""The navigation loop: fixed rate, latency, logs and the dead-reckoning navigator."""

from __future__ import annotations

import io
import json
import math

import cv2
import numpy as np
import pytest

from exanav.pipeline.navigator import NavigatorOutput
from exanav.pipeline.runner import RouteOdometryNavigator, RunLog, run
from exanav.robot.sim import CameraConfig, OdometryErrorModel, Simulation
from exanav.robot.types import Command, Pose2D


class FakePlant:
    """Frames are numbered images; the pose integrates (v, w) exactly."""

    def __init__(self) -> None:
        self.frames = 0
        self.pose = Pose2D()
        self.steps: list[tuple[Command, float]] = []

    def camera(self) -> np.ndarray:
        self.frames += 1
        return np.full((4, 4, 3), self.frames % 256, np.uint8)

    @property
    def odometry_pose(self) -> Pose2D:
        return self.pose

    @property
    def true_pose(self) -> Pose2D:
        return self.pose

    def step(self, command: Command, dt: float) -> None:
        self.steps.append((command, dt))
        th = self.pose.theta + command.w * dt
        self.pose = Pose2D(self.pose.x + command.v * dt * math.cos(th),
                           self.pose.y + command.v * dt * math.sin(th), th)


class Recorder:
    """Records the frame numbers it sees; done after ``n`` frames."""

    def __init__(self, n: int) -> None:
        self.n = n
        self.seen: list[int] = []

    def step(self, frame: np.ndarray, odometry: Pose2D) -> NavigatorOutput:
        self.seen.append(int(frame[0, 0, 0]))
        status = "done" if len(self.seen) >= self.n else "ok"
        return NavigatorOutput(Command(0.5, 0.0), status, {"nav": 1.0})


def test_fixed_rate_and_done() -> None:
    plant, nav = FakePlant(), Recorder(10)
    ticks = iter(range(100))
    log = run(nav, plant, rate_hz=20.0, clock=lambda: float(next(ticks)))
    assert log.finished and len(log) == 10
    assert len(plant.steps) == 9  # no command is applied after "done"
    assert all(dt == pytest.approx(0.05) for _, dt in plant.steps)
    assert log.t == pytest.approx([k * 0.05 for k in range(10)])
    assert plant.pose.x == pytest.approx(0.5 * 0.05 * 9)
    assert log.wall_s == 1.0  # injected clock: two readings
    assert log.summary()["statuses"] == {"ok": 9, "done": 1}


def test_latency_delays_frames() -> None:
    plant, nav = FakePlant(), Recorder(6)
    run(nav, plant, latency_frames=2)
    assert nav.seen == [1, 1, 1, 2, 3, 4]


def test_time_limit_logs_final_pose() -> None:
    plant, nav = FakePlant(), Recorder(10**6)
    log = run(nav, plant, rate_hz=10.0, max_time_s=1.0)
    assert not log.finished
    assert len(log) == 11 and log.status[-1] == "end"
    assert log.true[-1].x == pytest.approx(0.5)


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [({"rate_hz": 0}, "rate_hz=0"), ({"latency_frames": -1}, "latency_frames=-1"),
     ({"max_time_s": 0}, "max_time_s=0")],
)
def test_run_validation(kwargs: dict, match: str) -> None:
    with pytest.raises(ValueError, match=match):
        run(Recorder(1), FakePlant(), **kwargs)


def test_logs_are_written(tmp_path) -> None:
    plant, nav = FakePlant(), Recorder(30)
    log = run(nav, plant, meta={"world": "fake"})
    paths = log.save(tmp_path / "run")
    rows = paths["csv"].read_text().splitlines()
    assert rows[0].startswith("t_s,true_x") and len(rows) == 31
    summary = json.loads(paths["summary"].read_text())
    assert summary["world"] == "fake" and summary["frames"] == 30
    assert summary["odometry_error_m"] == 0.0
    img = cv2.imread(str(paths["plot"]))
    assert img is not None and img.std() > 5
    assert not list((tmp_path / "run").glob(".*.tmp"))  # atomic writes leave no temp files


def test_plot_over_world_background() -> None:
    log = RunLog()
    for k in range(20):
        log.t.append(k / 15)
        log.true.append(Pose2D(0.2 * k, 0.0, 0.0))
        log.odometry.append(Pose2D(0.2 * k, 0.01 * k * k, 0.0))
        log.command.append(Command())
        log.status.append("ok")
    bg = np.full((100, 100, 3), 200, np.uint8)
    img = log.plot(bg, metres_per_px=0.1, origin_xy=(-1.0, -5.0))
    assert img.shape == bg.shape
    green = (img[..., 1] > 150) & (img[..., 0] < 60)
    red = (img[..., 0] > 180) & (img[..., 1] < 80)
    assert green.sum() > 20 and red.sum() > 20
    with pytest.raises(ValueError, match="metres_per_px"):
        log.plot(bg)


def test_dead_reckoning_drives_the_square_with_perfect_odometry() -> None:
    sim = Simulation("square", seed=0, device="cpu", camera=CameraConfig(width=32, height=24),
                     odometry_error=OdometryErrorModel.perfect())
    route = sim.route("square")
    nav = RouteOdometryNavigator(route.segments(sim.world.start.theta))
    log = run(nav, sim, max_time_s=200)
    assert log.finished
    assert math.hypot(sim.true_pose.x, sim.true_pose.y) < 0.05
    lateral = [abs(route.lateral_error(p.x, p.y)) for p in log.true]
    assert max(lateral) < 0.05
    assert len(log.timings_ms) == len(log)


# ------------------------------------------------------------- the one loop's timing
def test_latency_split_inside_the_period() -> None:
    plant, nav = FakePlant(), Recorder(4)
    nav_commands = iter([Command(0.1, 0.0), Command(0.2, 0.0), Command(0.3, 0.0),
                         Command(0.4, 0.0)])
    nav.step = lambda frame, odo: NavigatorOutput(next(nav_commands), "ok")  # type: ignore
    log = run(nav, plant, rate_hz=10.0, latency_s=0.03, max_time_s=0.3)
    assert log.latency_frames == 0 and log.latency_s == pytest.approx(0.03)
    got = [(c.v, round(dt, 9)) for c, dt in plant.steps]
    # the previous command drives the first 30 ms, the new one the other 70 ms
    assert got == [(0.0, 0.03), (0.1, 0.07), (0.1, 0.03), (0.2, 0.07), (0.2, 0.03), (0.3, 0.07)]


def test_latency_of_whole_and_part_frames() -> None:
    plant, nav = FakePlant(), Recorder(5)
    log = run(nav, plant, rate_hz=10.0, latency_s=0.25)
    assert nav.seen == [1, 1, 1, 2, 3]  # two whole frames late
    assert log.latency_frames == 2
    assert [round(dt, 9) for _, dt in plant.steps[:2]] == [0.05, 0.05]  # then the remainder


def test_latency_frames_alias_and_both_refused() -> None:
    plant, nav = FakePlant(), Recorder(4)
    log = run(nav, plant, rate_hz=10.0, latency_frames=1)
    assert nav.seen == [1, 1, 2, 3] and log.latency_s == pytest.approx(0.1)
    assert all(dt == pytest.approx(0.1) for _, dt in plant.steps)
    with pytest.raises(ValueError, match="give one"):
        run(Recorder(1), FakePlant(), latency_s=0.1, latency_frames=1)
    with pytest.raises(ValueError, match=r"latency_s=-0\.1"):
        run(Recorder(1), FakePlant(), latency_s=-0.1)


# ------------------------------------------------------------------- stale input
class GappyPlant(FakePlant):
    """A plant whose camera or telemetry goes missing on chosen cycles."""

    def __init__(self, no_frame=(), no_odometry=(), link_error=()) -> None:
        super().__init__()
        self.cycle = -1
        self.no_frame, self.no_odometry, self.link_error = set(no_frame), set(no_odometry), \
            set(link_error)
        self.halts = 0

    def camera(self):
        self.cycle += 1
        frame = super().camera()
        return None if self.cycle in self.no_frame else frame

    @property
    def odometry_pose(self):
        from exanav.robot.errors import NoResponseError

        if self.cycle in self.link_error:
            raise NoResponseError("TelemetryRequest seq=1: no reply")
        return None if self.cycle in self.no_odometry else self.pose

    def halt(self) -> None:
        self.halts += 1


class Driver:
    """Always drives forward; counts its steps."""

    def __init__(self, status_at: dict[int, str] | None = None, raise_at: int | None = None):
        self.calls = 0
        self.status_at = status_at or {}
        self.raise_at = raise_at

    def step(self, frame, odometry):
        self.calls += 1
        if self.calls == self.raise_at:
            raise RuntimeError("navigator broke")
        return NavigatorOutput(Command(0.5, 0.1), self.status_at.get(self.calls, "ok"),
                               info={"n": np.int64(self.calls)})


@pytest.mark.parametrize("kind", ["no_frame", "no_odometry", "link_error"])
def test_stale_input_stops_the_robot_and_resumes(kind: str) -> None:
    plant = GappyPlant(**{kind: {2, 3}})
    nav = Driver()
    log = run(nav, plant, rate_hz=10.0, max_time_s=0.6, stale_timeout_s=0.3)
    assert log.status[:6] == ["ok", "ok", "stale", "stale", "ok", "ok"]
    assert nav.calls == 4  # not stepped on stale cycles
    assert [c.v for c, _ in plant.steps] == [0.5, 0.5, 0.0, 0.0, 0.5, 0.5]
    assert log.stop_reason == "time" and plant.halts == 1


def test_stale_for_the_timeout_ends_the_run() -> None:
    plant = GappyPlant(no_odometry=set(range(3, 100)))
    log = run(Driver(), plant, rate_hz=10.0, stale_timeout_s=0.5)
    assert log.stop_reason == "stale" and not log.finished
    assert log.status.count("stale") == 5 and log.status[-1] == "end"
    assert log.odometry[3] is None and math.isnan(log.odometry_xy()[3, 0])
    assert plant.steps[-1][0] == Command.stop() and plant.halts == 1
    assert "stop_reason" in log.summary() and log.to_csv().count("\n") == len(log) + 1


# -------------------------------------------------------- sinks, halt, final states
class ListSink:
    def __init__(self) -> None:
        self.records = []
        self.closed = 0

    def on_step(self, record) -> None:
        self.records.append(record)

    def close(self) -> None:
        self.closed += 1


def test_sinks_see_every_cycle_and_are_closed() -> None:
    plant, sink = GappyPlant(no_frame={1}), ListSink()
    seen_before = []
    log = run(Driver({4: "done"}), plant, rate_hz=10.0, sinks=[sink],
              before_step=lambda lg: seen_before.append(len(lg)))
    assert log.finished and log.stop_reason == "done"
    assert [r.index for r in sink.records] == [0, 1, 2, 3, 4]
    assert [r.output.status for r in sink.records] == ["ok", "stale", "ok", "ok", "done"]
    assert sink.records[1].frame.shape == (0, 0, 3) and sink.records[2].frame.shape == (4, 4, 3)
    assert sink.records[3].t == pytest.approx(0.3) and sink.closed == 1
    assert seen_before == [0, 1, 2, 3, 4]  # before each cycle, with the log so far


def test_sinks_closed_and_plant_halted_when_the_navigator_raises() -> None:
    plant, sink = GappyPlant(), ListSink()
    with pytest.raises(RuntimeError, match="navigator broke"):
        run(Driver(raise_at=3), plant, sinks=[sink])
    assert sink.closed == 1 and plant.halts == 1 and len(sink.records) == 2


@pytest.mark.parametrize(
    ("kwargs", "reason", "cycles"),
    [
        ({"nav": Driver({3: "done"})}, "done", 3),
        ({"nav": Driver({3: "failed"})}, "failed", 3),
        ({"nav": Driver({2: "stopped"})}, "stopped", 2),
        ({"stop_when": lambda log: len(log) == 4}, "stop_when", 4),
        ({"max_time_s": 0.5}, "time", 5),
    ],
)
def test_final_statuses_end_the_run(kwargs: dict, reason: str, cycles: int) -> None:
    plant = GappyPlant()
    nav = kwargs.pop("nav", Driver())
    log = run(nav, plant, rate_hz=10.0, **kwargs)
    assert log.stop_reason == reason and log.finished == (reason == "done")
    assert len([s for s in log.status if s != "end"]) == cycles
    driven = reason in ("stop_when", "time")
    assert len(plant.steps) == (cycles if driven else cycles - 1)
    assert (log.status[-1] == "end") == driven and plant.halts == 1


def test_keyboard_interrupt_halts_closes_and_returns_the_log() -> None:
    plant, sink = GappyPlant(), ListSink()

    def before(log):
        if len(log) == 3:
            raise KeyboardInterrupt

    log = run(Driver(), plant, sinks=[sink], before_step=before)
    assert log.stop_reason == "interrupted" and len(sink.records) == 3
    assert plant.halts == 1 and sink.closed == 1 and log.status[-1] == "end"


def test_run_refuses_bad_sinks_and_timeouts() -> None:
    with pytest.raises(ValueError, match="is not a Sink"):
        run(Recorder(1), FakePlant(), sinks=[object()])
    with pytest.raises(ValueError, match="stale_timeout_s=0"):
        run(Recorder(1), FakePlant(), stale_timeout_s=0)


def test_json_lines_sink_writes_json_safe_steps(tmp_path) -> None:
    from exanav.pipeline.sinks import JsonLinesSink, OverlaySink, ProgressSink

    class Info(Driver):
        def step(self, frame, odometry):
            out = super().step(frame, odometry)
            out.info.update(nan=float("nan"), small=np.arange(3, dtype=np.float32),
                            big=np.zeros((64, 64)), flag=np.bool_(True))
            return out

    path = tmp_path / "steps.jsonl"
    sink = JsonLinesSink.open(path)
    overlay = OverlaySink(tmp_path / "ov", lambda r: np.zeros((8, 8, 3), np.uint8), every=2,
                          prefix="t")
    progress = ProgressSink(stream=io.StringIO())  # not a tty: writes nothing
    run(Info({3: "done"}), GappyPlant(no_odometry={1}), rate_hz=10.0,
        sinks=[sink, overlay, progress])
    lines = [json.loads(line) for line in path.read_text().splitlines()]
    assert [line["status"] for line in lines] == ["ok", "stale", "ok", "done"]
    assert lines[0]["info"] == {"n": 1, "nan": None, "small": [0.0, 1.0, 2.0], "flag": True}
    assert lines[1]["odometry"] is None and lines[0]["odometry"] == {"x": 0.0, "y": 0.0,
                                                                     "theta": 0.0}
    assert lines[2]["v"] == 0.5 and lines[2]["t"] == pytest.approx(0.2)
    assert sorted(p.name for p in (tmp_path / "ov").iterdir()) == ["t_000000.png", "t_000002.png"]
    assert progress.stream.getvalue() == ""
    with pytest.raises(ValueError, match="every=0"):
        OverlaySink(tmp_path, lambda r: None, every=0)
