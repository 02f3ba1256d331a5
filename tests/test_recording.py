"""Recordings: CDR against the ROS 2 definitions, the MCAP recorder, the reader and the player.

The byte layout of every message is checked against an independent implementation of
the ROS 2 message definitions (the ``rosbags`` type store), in both directions.
"""

from __future__ import annotations

import json
import math
import os
import signal
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest
from mcap.reader import make_reader

from exanav.pipeline.navigator import NavigatorOutput
from exanav.pipeline.recording import (
    McapRecorder,
    RecordingError,
    RecordingPlant,
    Topics,
    read_recording,
)
from exanav.pipeline.recording.channels import STATUS_SCHEMA
from exanav.pipeline.recording.ros import (
    COMPRESSED_IMAGE,
    DEFINITIONS,
    IMAGE,
    ODOMETRY,
    TWIST,
    decode_compressed_image,
    decode_image,
    decode_odometry,
    decode_twist,
    encode_compressed_image,
    encode_odometry,
    encode_twist,
)
from exanav.pipeline.runner import StepRecord
from exanav.robot.types import Command, Pose2D

rosbags_typesys = pytest.importorskip("rosbags.typesys")

START_NS = 1_700_000_000_000_000_000


@pytest.fixture(scope="module")
def store():
    return rosbags_typesys.get_typestore(rosbags_typesys.Stores.ROS2_HUMBLE)


def _frame(k: int, shape=(24, 32, 3)) -> np.ndarray:
    rng = np.random.default_rng(k)
    return rng.integers(0, 256, shape, dtype=np.uint8)


def _record(k: int, *, dt: float = 0.25, stale: bool = False) -> StepRecord:
    pose = Pose2D(0.1 * k, -0.05 * k, math.remainder(0.4 * k, 2 * math.pi))
    out = NavigatorOutput(Command(0.3 - 0.01 * k, 0.1 * k - 0.2), "stale" if stale else "ok",
                          timings_ms={"total": 1.5}, info={"segment": k, "mask": np.zeros(500)})
    frame = np.zeros((0, 0, 3), np.uint8) if stale else _frame(k)
    return StepRecord(k, k * dt, frame, None if stale else pose, Pose2D(k, 0.0, 0.0), out)


def _write(path: Path, n: int = 8, **options) -> list[StepRecord]:
    records = [_record(k, stale=(k == 3)) for k in range(n)]
    with McapRecorder(path, start_ns=START_NS, **options) as rec:
        for r in records:
            rec.on_step(r)
    return records


# CDR byte layout -------------------------------------------------------------------------

@pytest.mark.parametrize("theta", [0.0, 1.0, -2.5, math.pi - 1e-9, -math.pi])
def test_odometry_decodes_with_the_ros2_definition(store, theta) -> None:
    data = encode_odometry(START_NS + 123, Pose2D(1.5, -2.25, theta), 0.3, -0.7)
    msg = store.deserialize_cdr(data, ODOMETRY)
    assert (msg.header.stamp.sec, msg.header.stamp.nanosec) == (START_NS // 10**9, 123)
    assert (msg.header.frame_id, msg.child_frame_id) == ("odom", "base_link")
    p, q = msg.pose.pose.position, msg.pose.pose.orientation
    assert (p.x, p.y, p.z) == (1.5, -2.25, 0.0)
    assert math.isclose(q.x**2 + q.y**2 + q.z**2 + q.w**2, 1.0)
    assert math.isclose(math.remainder(2 * math.atan2(q.z, q.w) - theta, 2 * math.pi), 0.0,
                        abs_tol=1e-12)
    assert (msg.twist.twist.linear.x, msg.twist.twist.angular.z) == (0.3, -0.7)
    assert msg.pose.covariance.shape == (36,)
    header, pose, velocity = decode_odometry(data)
    assert header.stamp_ns == START_NS + 123
    assert math.isclose(math.remainder(pose.theta - theta, 2 * math.pi), 0.0, abs_tol=1e-12)
    assert velocity == Command(0.3, -0.7)


def test_twist_and_compressed_image_decode_with_the_ros2_definitions(store) -> None:
    msg = store.deserialize_cdr(encode_twist(Command(0.25, -1.5)), TWIST)
    assert (msg.linear.x, msg.linear.y, msg.angular.z) == (0.25, 0.0, -1.5)
    blob = bytes(range(7))  # odd length: the next field's alignment matters
    msg = store.deserialize_cdr(encode_compressed_image(5 * 10**9 + 9, blob, "png"),
                                COMPRESSED_IMAGE)
    assert (msg.header.stamp.sec, msg.header.stamp.nanosec, msg.header.frame_id) == \
        (5, 9, "camera")
    assert msg.format == "png" and bytes(msg.data) == blob


@pytest.mark.parametrize("little_endian", [True, False])
def test_messages_serialised_by_rosbags_decode(store, little_endian) -> None:
    T = store.types
    header = T["std_msgs/msg/Header"](T["builtin_interfaces/msg/Time"](3, 400), "cam_link")
    twist = T[TWIST](T["geometry_msgs/msg/Vector3"](0.5, 0.0, 0.0),
                     T["geometry_msgs/msg/Vector3"](0.0, 0.0, -0.25))
    assert decode_twist(store.serialize_cdr(twist, TWIST, little_endian=little_endian)) == \
        Command(0.5, -0.25)
    q = T["geometry_msgs/msg/Quaternion"](0.0, 0.0, math.sin(0.6), math.cos(0.6))
    pose = T["geometry_msgs/msg/PoseWithCovariance"](
        T["geometry_msgs/msg/Pose"](T["geometry_msgs/msg/Point"](4.0, 5.0, 0.0), q),
        np.zeros(36))
    odom = T[ODOMETRY](header, "base", pose,
                       T["geometry_msgs/msg/TwistWithCovariance"](twist, np.zeros(36)))
    stamp, p, v = decode_odometry(store.serialize_cdr(odom, ODOMETRY,
                                                      little_endian=little_endian))
    assert stamp.stamp_ns == 3 * 10**9 + 400 and stamp.frame_id == "cam_link"
    assert (p.x, p.y) == (4.0, 5.0) and math.isclose(p.theta, 1.2)
    assert v == Command(0.5, -0.25)
    jpeg = T[COMPRESSED_IMAGE](header, "jpeg", np.arange(5, dtype=np.uint8))
    _, fmt, data = decode_compressed_image(store.serialize_cdr(jpeg, COMPRESSED_IMAGE,
                                                               little_endian=little_endian))
    assert (fmt, data) == ("jpeg", bytes(range(5)))


@pytest.mark.parametrize("encoding", ["rgb8", "bgr8", "mono8"])
def test_raw_images_decode_to_rgb(store, encoding) -> None:
    rgb = _frame(4, (3, 5, 3))
    channels = 1 if encoding == "mono8" else 3
    pixels = {"rgb8": rgb, "bgr8": rgb[:, :, ::-1], "mono8": rgb[:, :, :1]}[encoding]
    step = 5 * channels + 2  # padded rows
    rows = np.zeros((3, step), np.uint8)
    rows[:, : 5 * channels] = pixels.reshape(3, -1)
    T = store.types
    msg = T[IMAGE](T["std_msgs/msg/Header"](T["builtin_interfaces/msg/Time"](1, 2), "c"),
                   3, 5, encoding, 0, step, rows.reshape(-1))
    _, out = decode_image(store.serialize_cdr(msg, IMAGE))
    expected = np.repeat(rgb[:, :, :1], 3, axis=2) if encoding == "mono8" else rgb
    np.testing.assert_array_equal(out, expected)


def test_definitions_name_the_fields_of_the_ros2_types(store) -> None:
    # our schema text parses to the same fields, in order, as the ROS 2 definitions
    from rosbags.typesys import get_types_from_msg

    for name, text in DEFINITIONS.items():
        ours = get_types_from_msg(text, name)
        for type_name, (_consts, fields) in ours.items():
            _ref_consts, ref_fields = store.fielddefs[type_name]
            assert [f[0] for f in fields] == [f[0] for f in ref_fields], type_name


# The recorder ------------------------------------------------------------------------

def test_recording_opens_with_the_plain_mcap_reader(tmp_path, store) -> None:
    path = tmp_path / "run.mcap"
    records = _write(path)
    with path.open("rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        assert reader.get_header().profile == "ros2"
        channels = {c.topic: (c.message_encoding, summary.schemas[c.schema_id])
                    for c in summary.channels.values()}
        messages = list(reader.iter_messages(log_time_order=False))
    assert {t: (enc, s.name, s.encoding) for t, (enc, s) in channels.items()} == {
        "/camera/image/compressed": ("cdr", COMPRESSED_IMAGE, "ros2msg"),
        "/odom": ("cdr", ODOMETRY, "ros2msg"),
        "/cmd_vel": ("cdr", TWIST, "ros2msg"),
        "/exanav/status": ("json", "exanav/Status", "jsonschema"),
    }
    assert json.loads(channels["/exanav/status"][1].data) == STATUS_SCHEMA
    counts: dict[str, int] = {}
    times = []
    for schema, channel, message in messages:
        counts[channel.topic] = counts.get(channel.topic, 0) + 1
        times.append(message.log_time)
        if schema.encoding == "ros2msg":
            msg = store.deserialize_cdr(message.data, schema.name)
            stamp = msg.header.stamp if hasattr(msg, "header") else None
            if stamp is not None:
                assert stamp.sec * 10**9 + stamp.nanosec == message.log_time
        else:
            status = json.loads(message.data)
            assert set(STATUS_SCHEMA["required"]) <= set(status)
            assert "mask" not in status["info"]  # large arrays are dropped
    assert times == sorted(times)  # monotonic
    assert counts == {"/camera/image/compressed": 7, "/odom": 7, "/cmd_vel": 8,
                      "/exanav/status": 8}  # the stale cycle has no frame and no odometry
    assert times[0] == START_NS and times[-1] == START_NS + round(records[-1].t * 1e9)


def test_jpeg_and_png_frames(tmp_path) -> None:
    _write(tmp_path / "png.mcap", image_format="png")
    _write(tmp_path / "jpeg.mcap", image_format="jpeg", jpeg_quality=95)
    exact = read_recording(tmp_path / "png.mcap")
    lossy = read_recording(tmp_path / "jpeg.mcap")
    np.testing.assert_array_equal(exact.frames[0].decode(), _frame(0))
    assert lossy.frames[0].decode().shape == (24, 32, 3)
    smooth = np.zeros((48, 64, 3), np.uint8)
    smooth[..., 0] = np.linspace(0, 255, 64)[None, :]
    smooth[..., 1] = np.linspace(0, 255, 48)[:, None]
    with McapRecorder(tmp_path / "smooth.mcap", jpeg_quality=95) as rec:
        rec.write_frame(0.0, smooth)
        rec.write_odometry(0.0, Pose2D(0, 0, 0))
    diff = np.abs(read_recording(tmp_path / "smooth.mcap").frames[0].decode().astype(int)
                  - smooth)
    assert 0 < diff.mean() < 2  # lossy, but close on a natural (smooth) image


def test_recorder_refuses_bad_options_and_existing_files(tmp_path) -> None:
    path = tmp_path / "a.mcap"
    _write(path, n=1)
    with pytest.raises(ValueError, match="exists"):
        McapRecorder(path)
    with pytest.raises(ValueError, match="is a folder"):
        McapRecorder(tmp_path)
    with pytest.raises(ValueError, match="image_format='bmp'"):
        McapRecorder(tmp_path / "b.mcap", image_format="bmp")
    with pytest.raises(ValueError, match="chunk_size"):
        McapRecorder(tmp_path / "b.mcap", chunk_size=10)
    with pytest.raises(ValueError, match="different names"):
        Topics(odom="/x", cmd_vel="/x")
    with pytest.raises(ValueError, match="ROLE=NAME"):
        Topics().with_overrides(["camera=/c"])
    assert Topics().with_overrides(["odom=/wheel/odom"]).odom == "/wheel/odom"
    assert not (tmp_path / "b.mcap").exists()


_KILLED_WRITER = """
import sys
from exanav.pipeline.navigator import NavigatorOutput
from exanav.pipeline.recording import McapRecorder
from exanav.pipeline.runner import StepRecord
from exanav.robot.types import Command, Pose2D
import numpy as np

rec = McapRecorder(sys.argv[1], start_ns=0, image_format="png", chunk_size=1 << 20,
                   max_chunk_s=1.0)
rng = np.random.default_rng(0)
for k in range(int(sys.argv[2])):
    frame = rng.integers(0, 256, (16, 16, 3), dtype=np.uint8)
    rec.on_step(StepRecord(k, k * 0.25, frame, Pose2D(k, 0, 0), None,
                           NavigatorOutput(Command(0.1 * k, 0.0), "ok")))
print("written", flush=True)
sys.stdin.read()  # wait to be killed
"""


def test_a_recorder_killed_with_sigkill_leaves_its_closed_chunks(tmp_path) -> None:
    path = tmp_path / "killed.mcap"
    script = tmp_path / "writer.py"
    script.write_text(textwrap.dedent(_KILLED_WRITER))
    env = {**os.environ, "PYTHONPATH": str(Path(__file__).resolve().parents[1])}
    with subprocess.Popen([sys.executable, str(script), str(path), "22"],
                          stdin=subprocess.PIPE, stdout=subprocess.PIPE, env=env) as proc:
        try:
            assert proc.stdout.readline() == b"written\n"
        finally:
            os.kill(proc.pid, signal.SIGKILL)
            proc.wait(timeout=60)
    assert proc.returncode == -signal.SIGKILL
    with path.open("rb") as f, pytest.raises(Exception):  # noqa: B017 - no footer: any error
        make_reader(f).get_summary()
    recording = read_recording(path)
    assert recording.truncated
    # a chunk closes when a cycle a second after its first arrives (every 4 cycles here):
    # cycles 0..19 are in closed chunks, the open chunk (cycles 20, 21) is lost
    assert len(recording.frames) == 20
    assert [c.v for _, c in recording.commands] == pytest.approx([0.1 * k for k in range(20)])
    times = [f.t_ns for f in recording.frames]
    assert times == sorted(times)


# The reader's errors -----------------------------------------------------------------

def test_truncated_and_damaged_files_give_one_line_errors(tmp_path) -> None:
    path = tmp_path / "run.mcap"
    _write(path, n=30, chunk_size=2048)
    data = path.read_bytes()
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(data[: len(data) // 2])
    partial = read_recording(cut)
    assert partial.truncated and 0 < len(partial.frames) < 29
    tiny = tmp_path / "tiny.mcap"
    tiny.write_bytes(data[:40])
    with pytest.raises(RecordingError, match="ends before its first") as err:
        read_recording(tiny)
    assert "\n" not in str(err.value)
    text = tmp_path / "notes.mcap"
    text.write_text("hello\n")
    with pytest.raises(RecordingError, match="not an MCAP file or a rosbag2"):
        read_recording(text)
    flipped = bytearray(data)
    flipped[len(data) // 3] ^= 0xFF  # inside a compressed chunk
    bad = tmp_path / "bad.mcap"
    bad.write_bytes(bytes(flipped))
    with pytest.raises(RecordingError, match=r"damaged MCAP file|does not decode"):
        read_recording(bad)
    with pytest.raises(RecordingError, match="no such file"):
        read_recording(tmp_path / "missing.mcap")
    (tmp_path / "empty").mkdir()
    with pytest.raises(RecordingError, match=r"without \.mcap or \.db3"):
        read_recording(tmp_path / "empty")
    with pytest.raises(RecordingError, match=r"no frames on /cam.*--topic image="):
        read_recording(path, Topics(image="/cam"))


# The player --------------------------------------------------------------------------

def test_player_gives_recorded_frames_and_odometry_in_recorded_time(tmp_path) -> None:
    path = tmp_path / "run.mcap"
    records = _write(path, n=6, image_format="png")
    plant = RecordingPlant.open(path)
    seen = []
    for k in range(6):
        frame = plant.camera()
        assert plant.camera() is None  # once per frame
        seen.append((frame, plant.odometry_pose, plant.true_pose))
        plant.step(Command(1.0, float(k)), 0.25)
    assert plant.finished
    for k, (frame, odometry, true) in enumerate(seen):
        if k == 3:  # recorded stale: no frame; the odometry is the previous cycle's
            assert frame is None and odometry == records[2].odometry
            continue
        np.testing.assert_array_equal(frame, records[k].frame)
        assert odometry.x == records[k].odometry.x and odometry.y == records[k].odometry.y
        assert math.isclose(odometry.theta, records[k].odometry.theta, abs_tol=1e-12)
        assert true == records[k].true
    assert [c for _, c in plant.commands] == [Command(1.0, float(k)) for k in range(6)]
    assert plant.time_s == pytest.approx(1.5)


def test_player_skips_frames_when_the_loop_is_slower(tmp_path, caplog) -> None:
    path = tmp_path / "run.mcap"
    _write(path, n=8)
    plant = RecordingPlant.open(path)
    got = 0
    for _ in range(4):
        got += plant.camera() is not None
        plant.step(Command.stop(), 0.5)
    assert "run at 4.000 Hz" in caplog.text
    assert got == 4 and plant.skipped_frames == 2  # frames 1, 5 skipped; 3 was stale


def test_player_needs_odometry(tmp_path) -> None:
    path = tmp_path / "run.mcap"
    _write(path, n=2)
    with pytest.raises(RecordingError, match="--topic odom="):
        RecordingPlant.open(path, Topics(odom="/wheel"))


def test_player_reads_rosbag2_folders(tmp_path, store) -> None:
    from rosbags.rosbag2 import StoragePlugin, Writer

    T = store.types
    for plugin in (StoragePlugin.SQLITE3, StoragePlugin.MCAP):
        bag = tmp_path / f"bag-{plugin.name.lower()}"
        with Writer(bag, version=9, storage_plugin=plugin) as writer:
            image = writer.add_connection("/cam/raw", IMAGE, typestore=store)
            odom = writer.add_connection("/odom", ODOMETRY, typestore=store)
            for k in range(3):
                stamp = START_NS + k * 100_000_000
                header = T["std_msgs/msg/Header"](
                    T["builtin_interfaces/msg/Time"](stamp // 10**9, stamp % 10**9), "cam")
                rgb = _frame(k, (4, 6, 3))
                msg = T[IMAGE](header, 4, 6, "rgb8", 0, 18, rgb.reshape(-1))
                writer.write(image, stamp, store.serialize_cdr(msg, IMAGE))
                writer.write(odom, stamp, encode_odometry(stamp, Pose2D(k, 0.0, 0.0)))
        plant = RecordingPlant.open(bag, Topics(image="/cam/raw"))
        for k in range(3):
            np.testing.assert_array_equal(plant.camera(), _frame(k, (4, 6, 3)))
            assert plant.odometry_pose == Pose2D(k, 0.0, 0.0)
            plant.step(Command.stop(), 0.1)
        assert plant.finished
