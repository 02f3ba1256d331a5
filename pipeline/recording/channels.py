"""The channels of an exanav recording: topic names and the navigator status schema."""

from __future__ import annotations

import json
from dataclasses import dataclass, fields, replace

__all__ = ["STATUS_SCHEMA", "STATUS_SCHEMA_NAME", "TOPIC_ROLES", "Topics", "status_schema_bytes"]


@dataclass(frozen=True)
class Topics:
    """Topic names of the four channels, for the recorder and the player.

    Attributes
    ----------
    image : str
        Camera frames (``sensor_msgs/msg/CompressedImage``; the player also reads
        ``sensor_msgs/msg/Image``).
    odom : str
        Odometry (``nav_msgs/msg/Odometry``).
    cmd_vel : str
        Commands (``geometry_msgs/msg/Twist``).
    status : str
        Navigator status (JSON, :data:`STATUS_SCHEMA`).
    """

    image: str = "/camera/image/compressed"
    odom: str = "/odom"
    cmd_vel: str = "/cmd_vel"
    status: str = "/exanav/status"

    def __post_init__(self) -> None:
        names = [getattr(self, f.name) for f in fields(self)]
        for f, name in zip(fields(self), names, strict=True):
            if not isinstance(name, str) or not name.strip() or any(c.isspace() for c in name):
                raise ValueError(f"topic {f.name}={name!r} must be a non-empty name without "
                                 "spaces (e.g. /odom)")
        if len(set(names)) != len(names):
            raise ValueError(f"topics {names} must be four different names")

    def with_overrides(self, items: list[str]) -> Topics:
        """Return these topics with ``ROLE=NAME`` overrides (``--topic odom=/wheel/odom``).

        Raises ValueError naming the item and the roles when one is malformed.
        """
        changes: dict[str, str] = {}
        for item in items:
            role, sep, name = item.partition("=")
            if not sep or role not in TOPIC_ROLES:
                raise ValueError(f"--topic {item!r} must be ROLE=NAME with ROLE one of "
                                 f"{', '.join(TOPIC_ROLES)} (e.g. odom=/wheel/odom)")
            changes[role] = name
        return replace(self, **changes)


#: The roles :meth:`Topics.with_overrides` accepts.
TOPIC_ROLES = tuple(f.name for f in fields(Topics))

#: Schema name of the status channel.
STATUS_SCHEMA_NAME = "exanav/Status"

_POSE = {
    "type": ["object", "null"],
    "properties": {"x": {"type": ["number", "null"]}, "y": {"type": ["number", "null"]},
                   "theta": {"type": ["number", "null"]}},
    "description": "planar pose: x, y [m], theta [rad] (REP-103); null when unknown",
}

#: JSON Schema (draft 2020-12) of a status message: one per control cycle.
STATUS_SCHEMA: dict = {
    "$schema": "https://json-schema.org/draft/2020-12/schema",
    "title": STATUS_SCHEMA_NAME,
    "description": "One control cycle of the exanav navigator loop.",
    "type": "object",
    "required": ["index", "t", "v", "w", "status"],
    "properties": {
        "index": {"type": "integer", "description": "cycle number from 0"},
        "t": {"type": "number", "description": "time since the run's start [s]"},
        "v": {"type": ["number", "null"], "description": "commanded forward speed [m/s]"},
        "w": {"type": ["number", "null"], "description": "commanded turn rate [rad/s], "
                                                          "counter-clockwise > 0"},
        "status": {"type": "string", "description": "the navigator's status (ok, turning, "
                                                     "stale, done, failed, ...)"},
        "odometry": _POSE,
        "true": {**_POSE, "description": "ground truth (the simulator); null elsewhere"},
        "timings_ms": {"type": "object", "additionalProperties": {"type": ["number", "null"]},
                       "description": "per-stage time of the step [ms]"},
        "info": {"type": "object", "description": "the navigator's own details (segment, "
                                                   "matches, histogram mode, primitive, ...)"},
    },
}


def status_schema_bytes() -> bytes:
    """Return :data:`STATUS_SCHEMA` as the UTF-8 JSON an MCAP schema record holds."""
    return json.dumps(STATUS_SCHEMA, sort_keys=True).encode("utf-8")
