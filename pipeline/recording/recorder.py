"""The MCAP recorder: a sink of :func:`exanav.pipeline.runner.run` that ROS 2 tools can open.

Every cycle becomes up to four messages stamped with the cycle's time: the frame the
navigator was given (``sensor_msgs/msg/CompressedImage``, JPEG or PNG), the odometry
(``nav_msgs/msg/Odometry``), the command (``geometry_msgs/msg/Twist``) and the
navigator's status (JSON, :data:`exanav.pipeline.recording.channels.STATUS_SCHEMA`). A stale
cycle has no frame and, without telemetry, no odometry; its stop and status are kept.

The file is written in compressed chunks straight to the operating system (no buffer
in this process), and a chunk is closed once it holds ``chunk_size`` bytes or
``max_chunk_s`` seconds of messages: a recorder killed with ``kill -9`` leaves every
closed chunk readable (:func:`exanav.pipeline.recording.reader.read_recording` reads a file
without its summary), so at most the last ``max_chunk_s`` is lost.
"""

from __future__ import annotations

import json
import logging
import math
import os
import time
from pathlib import Path

import cv2
import numpy as np
from mcap.well_known import MessageEncoding, Profile, SchemaEncoding
from mcap.writer import CompressionType, Writer

from exanav.pipeline.recording.channels import STATUS_SCHEMA_NAME, Topics, status_schema_bytes
from exanav.pipeline.recording.ros import (
    COMPRESSED_IMAGE,
    DEFINITIONS,
    ODOMETRY,
    TWIST,
    encode_compressed_image,
    encode_odometry,
    encode_twist,
)
from exanav.pipeline.runner import StepRecord
from exanav.pipeline.sinks import JsonLinesSink
from exanav.robot.types import Command, Pose2D

__all__ = ["IMAGE_FORMATS", "McapRecorder"]

_log = logging.getLogger(__name__)

#: Compressed frame formats the recorder writes (``CompressedImage.format``).
IMAGE_FORMATS = ("jpeg", "png")

_NS = 1_000_000_000


class _Unbuffered:
    """A file the MCAP writer writes through without a buffer in this process.

    The writer's own records go to the operating system as soon as it writes them, so
    a killed process loses only the chunk still being filled in memory.
    """

    def __init__(self, path: Path) -> None:
        # exclusive create: an existing recording is never overwritten
        self._fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o666)
        self._pos = 0

    def write(self, data: bytes) -> int:
        view = memoryview(data)
        while view:
            n = os.write(self._fd, view)
            view = view[n:]
        self._pos += len(data)
        return len(data)

    def tell(self) -> int:
        return self._pos

    def flush(self) -> None:
        """Nothing is buffered here; the operating system holds what was written."""

    def close(self) -> None:
        os.close(self._fd)


class McapRecorder:
    """Record a run as MCAP with standard ROS 2 message types (a :class:`~pipeline.runner.Sink`).

    Parameters
    ----------
    path : str or Path
        The new ``.mcap`` file; its folder is created. An existing file is refused.
    topics : Topics, optional
        Channel names (default :class:`~exanav.pipeline.recording.channels.Topics`).
    image_format : {"jpeg", "png"}
        Frame compression: JPEG (small, lossy) or PNG (lossless: an offline replay then
        sees exactly the frames the navigator saw).
    jpeg_quality : int
        JPEG quality in [1, 100].
    chunk_size : int
        Close a chunk once it holds this many bytes (>= 1024).
    max_chunk_s : float
        ... or once it spans this many seconds of recorded time (> 0).
    start_ns : int, optional
        Time of the run's start [ns since the Unix epoch]; a cycle at ``t`` seconds is
        stamped ``start_ns + t * 1e9``. Default: the wall clock when the recorder opens.

    Attributes
    ----------
    messages : int
        Messages written so far.
    """

    def __init__(
        self,
        path: str | Path,
        *,
        topics: Topics | None = None,
        image_format: str = "jpeg",
        jpeg_quality: int = 90,
        chunk_size: int = 256 * 1024,
        max_chunk_s: float = 1.0,
        start_ns: int | None = None,
    ) -> None:
        _check_options(image_format, jpeg_quality, chunk_size, max_chunk_s, start_ns)
        self.path = Path(path)
        if self.path.is_dir():
            raise ValueError(f"{self.path} is a folder; give a new file name such as run.mcap")
        if self.path.exists():
            raise ValueError(f"{self.path} exists; give a new file name or delete it first "
                             "(recordings are never overwritten)")
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self.topics = topics or Topics()
        self.image_format = image_format
        self.jpeg_quality = int(jpeg_quality)
        self.max_chunk_ns = round(max_chunk_s * _NS)
        self.start_ns = time.time_ns() if start_ns is None else int(start_ns)
        self.messages = 0
        self._stream = _Unbuffered(self.path)
        self._writer = Writer(self._stream, chunk_size=chunk_size,
                              compression=CompressionType.ZSTD)
        self._writer.start(profile=Profile.ROS2, library="exanav")
        self._channels = self._register()
        self._sequence = dict.fromkeys(self._channels.values(), 0)
        self._chunk_start_ns: int | None = None
        self._last_odometry: tuple[int, Pose2D] | None = None
        self._closed = False

    def _register(self) -> dict[str, int]:
        w = self._writer
        ids = {}
        for role, type_name in (("image", COMPRESSED_IMAGE), ("odom", ODOMETRY),
                                ("cmd_vel", TWIST)):
            schema = w.register_schema(type_name, SchemaEncoding.ROS2,
                                       DEFINITIONS[type_name].encode("utf-8"))
            ids[role] = w.register_channel(getattr(self.topics, role), MessageEncoding.CDR,
                                           schema)
        schema = w.register_schema(STATUS_SCHEMA_NAME, SchemaEncoding.JSONSchema,
                                   status_schema_bytes())
        ids["status"] = w.register_channel(self.topics.status, MessageEncoding.JSON, schema)
        return ids

    def stamp_ns(self, t: float) -> int:
        """Return the stamp [ns since the epoch] of plant time ``t`` [s]."""
        return self.start_ns + round(t * _NS)

    def _add(self, role: str, stamp_ns: int, data: bytes) -> None:
        start = self._chunk_start_ns
        if start is not None and stamp_ns - start >= self.max_chunk_ns:
            # closing the chunk before this message bounds what a kill loses, and keeps
            # the messages of one cycle (one stamp) together
            self._writer.flush()
            self._chunk_start_ns = None
        if self._chunk_start_ns is None:
            self._chunk_start_ns = stamp_ns
        channel = self._channels[role]
        self._writer.add_message(channel, log_time=stamp_ns, data=data, publish_time=stamp_ns,
                                 sequence=self._sequence[channel])
        self._sequence[channel] += 1
        self.messages += 1

    def write_frame(self, t: float, frame: np.ndarray) -> None:
        """Write an RGB frame (H, W, 3) uint8 taken at plant time ``t`` [s]."""
        frame = np.asarray(frame)
        if frame.ndim != 3 or frame.shape[2] != 3 or frame.dtype != np.uint8 or not frame.size:
            raise ValueError(f"frame of shape {frame.shape} and dtype {frame.dtype} must be "
                             "(H, W, 3) uint8 RGB")
        bgr = cv2.cvtColor(frame, cv2.COLOR_RGB2BGR)
        if self.image_format == "jpeg":
            ok, buf = cv2.imencode(".jpg", bgr, [cv2.IMWRITE_JPEG_QUALITY, self.jpeg_quality])
        else:
            ok, buf = cv2.imencode(".png", bgr)
        if not ok:
            raise ValueError(f"could not encode a {frame.shape} frame as {self.image_format}")
        stamp = self.stamp_ns(t)
        self._add("image", stamp, encode_compressed_image(stamp, buf.tobytes(), self.image_format))

    def write_odometry(self, t: float, pose: Pose2D) -> None:
        """Write the odometric pose at plant time ``t`` [s] (velocity from the previous one)."""
        stamp = self.stamp_ns(t)
        v = w = 0.0
        if self._last_odometry is not None and stamp > self._last_odometry[0]:
            before_ns, before = self._last_odometry
            dt = (stamp - before_ns) / _NS
            dx, dy = pose.x - before.x, pose.y - before.y
            v = (math.cos(before.theta) * dx + math.sin(before.theta) * dy) / dt
            w = math.remainder(pose.theta - before.theta, 2.0 * math.pi) / dt
        self._last_odometry = (stamp, pose)
        self._add("odom", stamp, encode_odometry(stamp, pose, v, w))

    def write_command(self, t: float, command: Command) -> None:
        """Write the command decided at plant time ``t`` [s]."""
        self._add("cmd_vel", self.stamp_ns(t), encode_twist(command))

    def write_status(self, t: float, status: dict) -> None:
        """Write a status object (JSON-safe: see :func:`exanav.pipeline.sinks.json_safe`)."""
        data = json.dumps(status, allow_nan=False, separators=(",", ":")).encode("utf-8")
        self._add("status", self.stamp_ns(t), data)

    def on_step(self, record: StepRecord) -> None:
        """Record one cycle: frame, odometry (when known), command and status."""
        if self._closed:
            raise ValueError(f"recorder of {self.path} is closed; open a new one")
        if record.frame.size:
            self.write_frame(record.t, record.frame)
        if record.odometry is not None:
            self.write_odometry(record.t, record.odometry)
        self.write_command(record.t, record.output.command)
        self.write_status(record.t, JsonLinesSink.line(record))

    def close(self) -> None:
        """Write the last chunk, the summary and the footer, and close the file (once)."""
        if self._closed:
            return
        self._closed = True
        try:
            self._writer.finish()
        finally:
            self._stream.close()
        _log.info("recorded %d messages to %s", self.messages, self.path)

    def __enter__(self) -> McapRecorder:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def _check_options(image_format: str, jpeg_quality: int, chunk_size: int, max_chunk_s: float,
                   start_ns: int | None) -> None:
    if image_format not in IMAGE_FORMATS:
        raise ValueError(f"image_format={image_format!r} must be one of {', '.join(IMAGE_FORMATS)}")
    if isinstance(jpeg_quality, bool) or not 1 <= jpeg_quality <= 100:
        raise ValueError(f"jpeg_quality={jpeg_quality!r} must be an integer in [1, 100] (90)")
    if isinstance(chunk_size, bool) or not isinstance(chunk_size, int) or chunk_size < 1024:
        raise ValueError(f"chunk_size={chunk_size!r} must be an integer >= 1024 bytes")
    if not (math.isfinite(max_chunk_s) and max_chunk_s > 0):
        raise ValueError(f"max_chunk_s={max_chunk_s!r} must be a positive number of seconds")
    if start_ns is not None and start_ns < 0:
        raise ValueError(f"start_ns={start_ns!r} must be >= 0 nanoseconds since the epoch")
