"""The real-robot plant driven by the run loop, against the firmware emulator over a pty.

The emulator's time moves only when the plant's injected ``sleep`` waits (so the
watchdog and the wheels follow the loop's periods exactly); frames come from a small
MJPG video written by the test. Nothing sleeps.
"""

from __future__ import annotations

import itertools
import os
import tty

import cv2
import numpy as np
import pytest
import serial

from exanav.maps.landmarks import Route, Segment
from exanav.maps.store import MapStore
from exanav.pipeline.cli import main
from exanav.pipeline.navigator import NavigatorOutput
from exanav.pipeline.runner import StepRecord, run
from exanav.robot.camera import CameraSource, ImageFolderSource, VideoSource, open_frames
from exanav.robot.config import RobotConfig
from exanav.robot.exabot import ExaBot
from exanav.robot.firmware import FirmwareEmulator, FirmwareServer, SensorReadings
from exanav.robot.link import FdTransport
from exanav.robot.odometry import velocity_to_pulse_rates
from exanav.robot.plant import RobotPlant
from exanav.robot.types import Command

CFG = RobotConfig()
SIZE = (32, 24)  # video frame (width, height)


def write_video(path, n: int) -> None:
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"MJPG"), 10.0, SIZE)
    assert writer.isOpened()
    for k in range(n):
        bgr = np.zeros((SIZE[1], SIZE[0], 3), np.uint8)
        bgr[:, :, 2] = 40 + 3 * k  # red grows frame by frame
        writer.write(bgr)
    writer.release()


class Rig:
    """Video + emulated board on a pty + driver + plant with a hand-moved clock."""

    def __init__(self, tmp_path, frames: int = 60) -> None:
        video = tmp_path / "drive.avi"
        write_video(video, frames)
        master, self._slave = os.openpty()
        tty.setraw(self._slave)
        self.fw = FirmwareEmulator(CFG)
        self.server = FirmwareServer(self.fw, FdTransport(master)).start()
        port = serial.serial_for_url(os.ttyname(self._slave), baudrate=115200, timeout=0.01)
        self.bot = ExaBot(port, config=CFG, heartbeat_s=None, timeout_s=0.05, retries=1)
        self.now = 100.0
        self.slept: list[float] = []
        self.plant = RobotPlant(VideoSource(video), self.bot, CFG, clock=lambda: self.now,
                                sleep=self.sleep)

    def sleep(self, seconds: float) -> None:
        self.slept.append(seconds)
        self.now += seconds
        self.fw.advance(seconds)

    def close(self) -> None:
        self.plant.close()
        self.server.stop()
        os.close(self._slave)


@pytest.fixture
def rig(tmp_path):
    r = Rig(tmp_path)
    yield r
    r.close()


class Forward:
    """Drive forward, ``done`` after ``n`` frames; keeps what it saw."""

    def __init__(self, n: int, raise_at: int | None = None) -> None:
        self.n, self.raise_at = n, raise_at
        self.frames: list[np.ndarray] = []

    def step(self, frame, odometry) -> NavigatorOutput:
        self.frames.append(frame)
        if len(self.frames) == self.raise_at:
            raise RuntimeError("navigator broke")
        status = "done" if len(self.frames) >= self.n else "ok"
        return NavigatorOutput(Command(0.2, 0.0), status)


class WheelProbe:
    """A sink that reads the emulated wheel setpoints at every step."""

    def __init__(self, fw: FirmwareEmulator, on_index=None) -> None:
        self.fw, self.on_index = fw, on_index or {}
        self.setpoints: list[tuple[float, float]] = []

    def on_step(self, record) -> None:
        self.setpoints.append(self.fw.drive.pulse_rates)
        action = self.on_index.get(record.index)
        if action is not None:
            action()

    def close(self) -> None:
        pass


def test_commands_reach_the_wheels_and_odometry_moves(rig) -> None:
    nav, probe = Forward(20), WheelProbe(rig.fw)
    log = run(nav, rig.plant, rate_hz=10.0, latency_s=0.0, sinks=[probe])
    assert log.stop_reason == "done" and log.finished and len(log) == 20
    want = velocity_to_pulse_rates(0.2, 0.0, CFG)
    assert probe.setpoints[0] == (0.0, 0.0)
    assert all(p == pytest.approx(want, abs=0.01) for p in probe.setpoints[1:])
    assert rig.slept == pytest.approx([0.1] * 19)  # paced to the period on the plant's clock
    x = [p.x for p in log.odometry]
    assert x[0] == 0.0 and all(b >= a for a, b in itertools.pairwise(x))
    assert 0.2 < x[-1] < 0.2 * 1.9 and abs(log.odometry[-1].y) < 0.01
    assert log.true == [None] * len(log)
    assert nav.frames[0].shape == (SIZE[1], SIZE[0], 3)  # RGB from the video
    assert nav.frames[0][0, 0, 0] > nav.frames[0][0, 0, 2]  # red came in as R
    # the loop's halt() stopped the motors: the last command was 0.2 m/s forward
    assert rig.fw.drive.pulse_rates == (0.0, 0.0)
    assert rig.fw.stats.speed_commands >= 19 and rig.plant.link_errors == 0


def test_halt_stops_the_motors_when_the_navigator_raises(rig) -> None:
    probe = WheelProbe(rig.fw)
    with pytest.raises(RuntimeError, match="navigator broke"):
        run(Forward(100, raise_at=6), rig.plant, rate_hz=10.0, sinks=[probe])
    assert probe.setpoints[-1] != (0.0, 0.0)
    assert rig.fw.drive.pulse_rates == (0.0, 0.0)


def test_a_silent_link_ends_the_run_stale(rig) -> None:
    probe = WheelProbe(rig.fw, {4: lambda: rig.server.stop(close=False)})
    log = run(Forward(100), rig.plant, rate_hz=10.0, stale_timeout_s=0.3, sinks=[probe])
    assert log.stop_reason == "stale" and not log.finished
    assert log.status[:5] == ["ok"] * 5 and log.status[5:8] == ["stale"] * 3
    assert log.odometry[5] is None and rig.plant.link_errors >= 3
    # nothing reaches the board now; its watchdog stopped the wheels
    assert rig.fw.stats.watchdog_trips >= 1 and rig.fw.drive.pulse_rates == (0.0, 0.0)


def test_the_plant_keeps_the_boards_last_telemetry_for_the_view(rig) -> None:
    from exanav.pipeline.view import status_fields

    assert rig.plant.last_telemetry is None  # nothing asked yet
    probe = WheelProbe(rig.fw, {3: lambda: rig.fw.set_sensors(SensorReadings(
        battery_motor_v=6.25))})
    log = run(Forward(6), rig.plant, rate_hz=10.0, sinks=[probe])
    assert log.stop_reason == "done"
    tel = rig.plant.last_telemetry
    assert tel is not None and tel.battery_motor_v == pytest.approx(6.25)
    assert tel.left_count > 0  # the reply the odometry integrated, not a default
    record = StepRecord(0, 0.0, np.zeros((2, 2, 3), np.uint8), None, None,
                        NavigatorOutput(Command(0.0, 0.0), "ok"))
    fields = status_fields(record, rig.plant)
    assert fields["battery"] == "6.25 V" and fields["link"] == "ok"


class Frames:
    """A frame source handing out the given frames in order."""

    def __init__(self, frames: list[np.ndarray]) -> None:
        self.frames = list(frames)

    def read(self) -> np.ndarray | None:
        return self.frames.pop(0) if self.frames else None

    def close(self) -> None:
        pass


def test_half_the_view_suddenly_covered_is_reported_not_refused() -> None:
    rng = np.random.default_rng(3)
    scene = cv2.resize(rng.integers(0, 256, (12, 16, 3), dtype=np.uint8), (160, 120),
                       interpolation=cv2.INTER_LINEAR)
    drifting = [np.roll(scene, 2 * k, axis=1) for k in range(6)]  # a robot turning slowly
    covered = drifting[-1].copy()
    covered[:, :80] = (52, 46, 64)  # a dark coat over the left half
    brighter = np.clip(drifting[-1].astype(int) + 10, 0, 255).astype(np.uint8)
    plant = RobotPlant(Frames([*drifting, covered, covered, drifting[-1], brighter]),
                       bot=None, config=CFG)
    alerts = []
    for _ in range(10):
        frame = plant.camera()
        assert frame is not None  # reported, never withheld
        alerts.append("camera_occluded" in plant.take_alerts())
    # the coat's arrival and its leaving; not the drift, the steady coat or a small light change
    assert alerts == [False] * 6 + [True, False, True, False]


def test_the_end_of_the_video_is_stale_input(tmp_path) -> None:
    r = Rig(tmp_path, frames=4)
    try:
        nav = Forward(100)
        log = run(nav, r.plant, rate_hz=10.0, stale_timeout_s=0.2)
    finally:
        r.close()
    assert len(nav.frames) == 4 and log.stop_reason == "stale"
    assert log.status[4:6] == ["stale", "stale"]
    reds = [int(f[0, 0, 0]) for f in nav.frames]
    assert reds == sorted(reds) and reds[-1] - reds[0] > 5  # in order


# ------------------------------------------------------------------ frame sources
def test_frame_sources_are_validated_before_opencv(tmp_path) -> None:
    with pytest.raises(ValueError, match="index=-1 must be a camera index >= 0"):
        CameraSource(-1)
    with pytest.raises(ValueError, match="is not a video file"):
        VideoSource(tmp_path / "none.avi")
    (tmp_path / "junk.avi").write_bytes(b"not a video")
    with pytest.raises(ValueError, match="cannot decode"):
        VideoSource(tmp_path / "junk.avi")
    with pytest.raises(ValueError, match="holds no image files"):
        ImageFolderSource(tmp_path)
    with pytest.raises(ValueError, match="exactly one"):
        open_frames()
    with pytest.raises(ValueError, match="exactly one"):
        open_frames(camera=0, images=tmp_path)


def test_image_folder_gives_sorted_rgb_frames(tmp_path) -> None:
    for name, red in (("b.png", 20), ("a.PNG", 10), ("c.jpg", 200)):
        img = np.zeros((6, 8, 3), np.uint8)
        img[:, :, 2] = red
        assert cv2.imwrite(str(tmp_path / name), img)
    (tmp_path / "notes.txt").write_text("not an image")
    src = open_frames(images=tmp_path)
    reds = [int(src.read()[0, 0, 0]) for _ in range(3)]
    assert reds[:2] == [10, 20] and abs(reds[2] - 200) < 5
    assert src.read() is None


def test_cli_refuses_bad_frame_sources(tmp_path, capsys) -> None:
    MapStore(tmp_path).save("m", Route([Segment.empty(0.0, 1.0, 32)], scheme="star-brief"))
    base = ["replay", "--map", "m", "--maps-dir", str(tmp_path)]
    assert main([*base, "--camera", "-1", "--robot", "loop://"]) == 2
    assert "--camera: -1 must be an integer >= 0" in capsys.readouterr().err
    write_video(tmp_path / "v.avi", 2)
    assert main([*base, "--video", str(tmp_path / "v.avi")]) == 2
    assert "--video needs --robot URL" in capsys.readouterr().err
