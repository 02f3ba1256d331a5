"""Read a recording: an MCAP file or a rosbag2 folder, into time-ordered samples.

:func:`read_recording` takes an ``.mcap`` file (exanav's own, or any ROS 2 one), a
rosbag2 folder (``metadata.yaml`` beside ``.mcap`` or ``.db3`` storage files) or a
single ``.db3`` file, and returns a :class:`Recording`: frames (still compressed),
odometry poses, commands and status objects, each with its log time. MCAP files are
read record by record without their summary, so a file whose writer was killed is read
up to its last whole chunk (:attr:`Recording.truncated`). The ``.db3`` storage is the
standard SQLite schema of rosbag2 (tables ``topics`` and ``messages``), read with the
standard library. Payloads are decoded by :mod:`exanav.pipeline.recording.ros`.
"""

from __future__ import annotations

import json
import logging
import sqlite3
import struct
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path

import cv2
import numpy as np
import zstandard
from mcap.exceptions import EndOfFile, McapError
from mcap.records import Channel, Message, Schema
from mcap.stream_reader import StreamReader

from exanav.pipeline.recording.cdr import CdrError
from exanav.pipeline.recording.channels import Topics
from exanav.pipeline.recording.ros import (
    COMPRESSED_IMAGE,
    IMAGE,
    ODOMETRY,
    TWIST,
    decode_compressed_image,
    decode_image,
    decode_odometry,
    decode_twist,
)
from exanav.robot.types import Command, Pose2D

__all__ = ["Frame", "Recording", "RecordingError", "read_recording"]

_log = logging.getLogger(__name__)

_NS = 1_000_000_000
_MCAP_MAGIC = b"\x89MCAP0\r\n"


class RecordingError(ValueError):
    """A recording that cannot be read: not MCAP or rosbag2, damaged, or without frames."""


@dataclass(frozen=True)
class Frame:
    """A camera frame as stored: compressed bytes or a raw ``Image`` payload."""

    t_ns: int
    type_name: str  # COMPRESSED_IMAGE or IMAGE
    payload: bytes

    def decode(self) -> np.ndarray:
        """Return the frame as RGB (H, W, 3) uint8 (ValueError when it cannot be decoded)."""
        if self.type_name == IMAGE:
            return decode_image(self.payload)[1]
        _, fmt, data = decode_compressed_image(self.payload)
        bgr = cv2.imdecode(np.frombuffer(data, np.uint8), cv2.IMREAD_COLOR) if data else None
        if bgr is None:
            raise ValueError(f"a {fmt or 'compressed'} frame of {len(data)} bytes at "
                             f"{self.t_ns} ns could not be decoded")
        return cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB)


@dataclass
class Recording:
    """What a recording holds, each list in log-time order (times in ns since the epoch).

    Attributes
    ----------
    path : Path
    frames : list of Frame
    odometry : list of (int, Pose2D)
    commands : list of (int, Command)
    statuses : list of (int, dict)
    truncated : bool
        The MCAP file ended inside a record (its writer was killed): what is here is
        every message before it.
    topics_found : dict of str to str
        Every topic in the file and its type (for error messages and ``--topic``).
    """

    path: Path
    frames: list[Frame] = field(default_factory=list)
    odometry: list[tuple[int, Pose2D]] = field(default_factory=list)
    commands: list[tuple[int, Command]] = field(default_factory=list)
    statuses: list[tuple[int, dict]] = field(default_factory=list)
    truncated: bool = False
    topics_found: dict[str, str] = field(default_factory=dict)

    @property
    def start_ns(self) -> int:
        """Log time of the first frame [ns]."""
        return self.frames[0].t_ns

    @property
    def end_ns(self) -> int:
        """Log time of the last frame [ns]."""
        return self.frames[-1].t_ns

    def frame_period_s(self) -> float | None:
        """Median time between frames [s] (None with fewer than two frames)."""
        if len(self.frames) < 2:
            return None
        gaps = np.diff([f.t_ns for f in self.frames])
        return float(np.median(gaps)) / _NS


def read_recording(path: str | Path, topics: Topics | None = None) -> Recording:
    """Read an MCAP file or a rosbag2 folder.

    Parameters
    ----------
    path : str or Path
        An ``.mcap`` file, a ``.db3`` file or a rosbag2 folder.
    topics : Topics, optional
        Which topics are the camera, the odometry, the commands and the status.

    Returns
    -------
    Recording

    Raises
    ------
    RecordingError
        One line naming the file and the fault: missing, not MCAP or rosbag2, damaged
        (a bad chunk checksum, a payload that does not decode), no frames on the image
        topic (the topics found are listed).
    """
    path = Path(path)
    topics = topics or Topics()
    if not path.exists():
        raise RecordingError(f"{path}: no such file or folder (an .mcap file or a rosbag2 "
                             "folder expected)")
    recording = Recording(path)
    for topic, type_name, t_ns, payload in _messages(path, recording):
        try:
            _add(recording, topics, topic, type_name, t_ns, payload)
        except (CdrError, ValueError, UnicodeDecodeError) as exc:
            raise RecordingError(f"{path}: a {type_name} message on {topic} at {t_ns} ns "
                                 f"does not decode: {exc}") from exc
    for samples in (recording.frames, recording.odometry, recording.commands,
                    recording.statuses):
        samples.sort(key=lambda s: s.t_ns if isinstance(s, Frame) else s[0])
    if not recording.frames and recording.truncated:
        raise RecordingError(f"{path}: ends before its first complete chunk (its recorder "
                             "stopped within about a second of starting): nothing to play")
    if not recording.frames:
        found = ", ".join(f"{t} ({k})" for t, k in sorted(recording.topics_found.items()))
        raise RecordingError(f"{path}: no frames on {topics.image} (topics: {found or 'none'}); "
                             "name the camera topic with --topic image=NAME")
    return recording


def _add(rec: Recording, topics: Topics, topic: str, type_name: str, t_ns: int,
         payload: bytes) -> None:
    if topic == topics.image and type_name in (COMPRESSED_IMAGE, IMAGE):
        rec.frames.append(Frame(t_ns, type_name, payload))
    elif topic == topics.odom and type_name == ODOMETRY:
        rec.odometry.append((t_ns, decode_odometry(payload)[1]))
    elif topic == topics.cmd_vel and type_name == TWIST:
        rec.commands.append((t_ns, decode_twist(payload)))
    elif topic == topics.status:
        status = json.loads(payload)
        if isinstance(status, dict):
            rec.statuses.append((t_ns, status))


def _messages(path: Path, rec: Recording) -> Iterator[tuple[str, str, int, bytes]]:
    """Yield (topic, type name, log time [ns], payload) of every message."""
    if path.is_dir():
        storage = sorted(path.glob("*.mcap")) or sorted(path.glob("*.db3"))
        if not storage:
            raise RecordingError(f"{path}: a folder without .mcap or .db3 files is not a "
                                 "rosbag2 recording")
        for file in storage:
            yield from _file_messages(file, rec)
    else:
        yield from _file_messages(path, rec)


def _file_messages(path: Path, rec: Recording) -> Iterator[tuple[str, str, int, bytes]]:
    with path.open("rb") as f:
        magic = f.read(16)
    if magic.startswith(b"\x89MCAP"):
        yield from _mcap_messages(path, rec)
    elif magic.startswith(b"SQLite format 3\x00"):
        yield from _sqlite_messages(path, rec)
    else:
        raise RecordingError(f"{path}: not an MCAP file or a rosbag2 .db3 database "
                             f"(starts with {magic[:8]!r})")


def _mcap_messages(path: Path, rec: Recording) -> Iterator[tuple[str, str, int, bytes]]:
    schemas: dict[int, Schema] = {}
    channels: dict[int, Channel] = {}
    with path.open("rb") as f:
        f.seek(-min(len(_MCAP_MAGIC), path.stat().st_size), 2)
        closed = f.read() == _MCAP_MAGIC  # a file its writer closed ends with the magic
        f.seek(0)
        reader = StreamReader(f, validate_crcs=True)
        try:
            for record in reader.records:
                if isinstance(record, Schema):
                    schemas[record.id] = record
                elif isinstance(record, Channel):
                    channels[record.id] = record
                    schema = schemas.get(record.schema_id)
                    rec.topics_found[record.topic] = schema.name if schema else ""
                elif isinstance(record, Message) and record.channel_id in channels:
                    channel = channels[record.channel_id]
                    yield channel.topic, rec.topics_found[channel.topic], record.log_time, \
                        bytes(record.data)
        except (EndOfFile, struct.error) as exc:  # a record cut short: the file ends in it
            if closed:  # then a damaged length, not a kill, ran past the end
                raise RecordingError(f"{path}: damaged MCAP file: a record runs past the "
                                     "end of the file") from exc
            rec.truncated = True
            _log.warning("%s ends inside a record (its recorder was stopped without closing "
                         "it); reading the messages before that", path)
        except (McapError, ValueError, RuntimeError, zstandard.ZstdError) as exc:
            # a bad record, a chunk's checksum or its compression (lz4 raises RuntimeError)
            raise RecordingError(f"{path}: damaged MCAP file: {exc}") from exc


def _sqlite_messages(path: Path, rec: Recording) -> Iterator[tuple[str, str, int, bytes]]:
    try:
        db = sqlite3.connect(f"file:{path}?mode=ro", uri=True)
    except sqlite3.Error as exc:
        raise RecordingError(f"{path}: cannot open the rosbag2 database: {exc}") from exc
    try:
        topics = {i: (name, kind) for i, name, kind in
                  db.execute("SELECT id, name, type FROM topics")}
        rec.topics_found.update(dict(topics.values()))
        rows = db.execute("SELECT topic_id, timestamp, data FROM messages ORDER BY timestamp")
        for topic_id, t_ns, data in rows:
            if topic_id in topics:
                name, kind = topics[topic_id]
                yield name, kind, int(t_ns), bytes(data)
    except sqlite3.Error as exc:
        raise RecordingError(f"{path}: not a rosbag2 database (tables topics and messages "
                             f"expected): {exc}") from exc
    finally:
        db.close()
