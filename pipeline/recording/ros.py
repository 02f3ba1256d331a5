"""The ROS 2 message types of a recording, serialised by hand in CDR.

Four standard types: ``sensor_msgs/msg/CompressedImage`` (camera frames, JPEG or PNG),
``sensor_msgs/msg/Image`` (raw frames, read only: other robots' bags often hold them),
``nav_msgs/msg/Odometry`` and ``geometry_msgs/msg/Twist``. Each is written and read
field by field in the order of its ROS 2 definition (:data:`DEFINITIONS`, the text MCAP
files carry as the ``ros2msg`` schema, dependencies appended after ``=`` * 80 lines as
``MSG: package/Type``), so any ROS 2 tool decodes them with the standard definitions.

Notes
-----
Hand-written CDR for these fixed types is about a hundred lines and needs no
dependency; ``mcap-ros2-support`` would parse the definitions at run time to do the
same. The tests decode every message with an independent implementation (the
``rosbags`` type store) to check the byte layout.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from exanav.pipeline.recording.cdr import CdrReader, CdrWriter
from exanav.robot.types import Command, Pose2D

__all__ = [
    "COMPRESSED_IMAGE",
    "DEFINITIONS",
    "IMAGE",
    "ODOMETRY",
    "TWIST",
    "Stamped",
    "decode_compressed_image",
    "decode_image",
    "decode_odometry",
    "decode_twist",
    "encode_compressed_image",
    "encode_odometry",
    "encode_twist",
    "pose_from_quaternion",
]

COMPRESSED_IMAGE = "sensor_msgs/msg/CompressedImage"
IMAGE = "sensor_msgs/msg/Image"
ODOMETRY = "nav_msgs/msg/Odometry"
TWIST = "geometry_msgs/msg/Twist"

_SEPARATOR = "=" * 80

_HEADER = "builtin_interfaces/Time stamp\nstring frame_id\n"
_TIME = "int32 sec\nuint32 nanosec\n"
_VECTOR3 = "float64 x\nfloat64 y\nfloat64 z\n"


def _definition(root: str, *deps: tuple[str, str]) -> str:
    parts = [root]
    for name, text in deps:
        parts.append(f"{_SEPARATOR}\nMSG: {name}\n{text}")
    return "".join(parts)


#: The ``ros2msg`` schema text of each type (the root message, then its dependencies).
DEFINITIONS: dict[str, str] = {
    COMPRESSED_IMAGE: _definition(
        "std_msgs/Header header\nstring format\nuint8[] data\n",
        ("std_msgs/Header", _HEADER), ("builtin_interfaces/Time", _TIME),
    ),
    IMAGE: _definition(
        "std_msgs/Header header\nuint32 height\nuint32 width\nstring encoding\n"
        "uint8 is_bigendian\nuint32 step\nuint8[] data\n",
        ("std_msgs/Header", _HEADER), ("builtin_interfaces/Time", _TIME),
    ),
    ODOMETRY: _definition(
        "std_msgs/Header header\nstring child_frame_id\n"
        "geometry_msgs/PoseWithCovariance pose\ngeometry_msgs/TwistWithCovariance twist\n",
        ("std_msgs/Header", _HEADER), ("builtin_interfaces/Time", _TIME),
        ("geometry_msgs/PoseWithCovariance", "Pose pose\nfloat64[36] covariance\n"),
        ("geometry_msgs/Pose", "Point position\nQuaternion orientation\n"),
        ("geometry_msgs/Point", _VECTOR3),
        ("geometry_msgs/Quaternion", "float64 x 0\nfloat64 y 0\nfloat64 z 0\nfloat64 w 1\n"),
        ("geometry_msgs/TwistWithCovariance", "Twist twist\nfloat64[36] covariance\n"),
        ("geometry_msgs/Twist", "Vector3 linear\nVector3 angular\n"),
        ("geometry_msgs/Vector3", _VECTOR3),
    ),
    TWIST: _definition(
        "Vector3 linear\nVector3 angular\n", ("geometry_msgs/Vector3", _VECTOR3),
    ),
}

_NS = 1_000_000_000
_COVARIANCE_UNKNOWN = (0.0,) * 36  # REP-105 / nav_msgs: all zeros when not estimated


@dataclass(frozen=True)
class Stamped:
    """A decoded message's header: the stamp [ns since the epoch] and the frame id."""

    stamp_ns: int
    frame_id: str


def _write_header(w: CdrWriter, stamp_ns: int, frame_id: str) -> None:
    if stamp_ns < 0:
        raise ValueError(f"stamp_ns={stamp_ns} must be >= 0 (nanoseconds since the epoch)")
    sec, nanosec = divmod(int(stamp_ns), _NS)
    w.int32(sec)
    w.uint32(nanosec)
    w.string(frame_id)


def _read_header(r: CdrReader) -> Stamped:
    sec = r.int32()
    nanosec = r.uint32()
    return Stamped(sec * _NS + nanosec, r.string())


def encode_compressed_image(stamp_ns: int, data: bytes, fmt: str,
                            frame_id: str = "camera") -> bytes:
    """Serialise a ``sensor_msgs/msg/CompressedImage`` (``fmt`` "jpeg" or "png")."""
    w = CdrWriter()
    _write_header(w, stamp_ns, frame_id)
    w.string(fmt)
    w.uint8_sequence(data)
    return w.data()


def decode_compressed_image(payload: bytes) -> tuple[Stamped, str, bytes]:
    """Return (header, format, compressed bytes) of a ``CompressedImage``."""
    r = CdrReader(payload)
    header = _read_header(r)
    fmt = r.string()
    return header, fmt, r.uint8_sequence()


_RAW_ENCODINGS = {"rgb8": 3, "bgr8": 3, "mono8": 1}


def decode_image(payload: bytes) -> tuple[Stamped, np.ndarray]:
    """Return (header, RGB frame (H, W, 3) uint8) of a raw ``sensor_msgs/msg/Image``.

    Encodings ``rgb8``, ``bgr8`` and ``mono8`` are read; others raise ValueError.
    """
    r = CdrReader(payload)
    header = _read_header(r)
    height, width = r.uint32(), r.uint32()
    encoding = r.string()
    r.uint8()  # is_bigendian: one-byte channels have no byte order
    step = r.uint32()
    data = r.uint8_sequence()
    channels = _RAW_ENCODINGS.get(encoding)
    if channels is None:
        raise ValueError(f"Image encoding {encoding!r} is not read; record rgb8, bgr8 or mono8 "
                         "(or CompressedImage)")
    if step < width * channels or len(data) < step * height:
        raise ValueError(f"Image of {width}x{height} {encoding} has step {step} and "
                         f"{len(data)} bytes: too few")
    rows = np.frombuffer(data, np.uint8, count=step * height).reshape(height, step)
    pixels = rows[:, : width * channels].reshape(height, width, channels)
    if encoding == "mono8":
        pixels = np.repeat(pixels, 3, axis=2)
    elif encoding == "bgr8":
        pixels = pixels[:, :, ::-1]
    return header, np.ascontiguousarray(pixels)


def encode_odometry(
    stamp_ns: int,
    pose: Pose2D,
    v: float = 0.0,
    w: float = 0.0,
    *,
    frame_id: str = "odom",
    child_frame_id: str = "base_link",
) -> bytes:
    """Serialise a ``nav_msgs/msg/Odometry``: a planar pose and body-frame velocity.

    The pose is ``(x, y, 0)`` with the yaw ``theta`` as a quaternion about z; the twist is
    ``v`` [m/s] along the body's x and ``w`` [rad/s] about z (REP-103). Covariances are
    all zeros (not estimated).
    """
    out = CdrWriter()
    _write_header(out, stamp_ns, frame_id)
    out.string(child_frame_id)
    half = 0.5 * pose.theta
    out.float64_array((pose.x, pose.y, 0.0, 0.0, 0.0, math.sin(half), math.cos(half)))
    out.float64_array(_COVARIANCE_UNKNOWN)
    out.float64_array((v, 0.0, 0.0, 0.0, 0.0, w))
    out.float64_array(_COVARIANCE_UNKNOWN)
    return out.data()


def pose_from_quaternion(x: float, y: float, qx: float, qy: float, qz: float,
                         qw: float) -> Pose2D:
    """Return the planar pose of a position and an orientation (its yaw, ZYX convention)."""
    yaw = math.atan2(2.0 * (qw * qz + qx * qy), 1.0 - 2.0 * (qy * qy + qz * qz))
    return Pose2D(x, y, yaw)


def decode_odometry(payload: bytes) -> tuple[Stamped, Pose2D, Command]:
    """Return (header, planar pose, body velocity as a Command) of an ``Odometry``."""
    r = CdrReader(payload)
    header = _read_header(r)
    r.string()  # child_frame_id
    x, y, _z, qx, qy, qz, qw = r.float64_array(7)
    r.float64_array(36)
    vx, _vy, _vz, _wx, _wy, wz = r.float64_array(6)
    return header, pose_from_quaternion(x, y, qx, qy, qz, qw), Command(vx, wz)


def encode_twist(command: Command) -> bytes:
    """Serialise a ``geometry_msgs/msg/Twist``: ``v`` along x, ``w`` about z."""
    w = CdrWriter()
    w.float64_array((command.v, 0.0, 0.0, 0.0, 0.0, command.w))
    return w.data()


def decode_twist(payload: bytes) -> Command:
    """Return the planar command (linear.x, angular.z) of a ``Twist``."""
    vx, _vy, _vz, _wx, _wy, wz = CdrReader(payload).float64_array(6)
    return Command(vx, wz)
