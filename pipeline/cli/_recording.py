"""Command-line options for recordings: ``--record FILE``, ``--from-recording``, ``--topic``.

:mod:`exanav.pipeline.cli.plants` adds these to every mode that drives a plant, and builds the
recorder sink (:func:`recorder_sinks`) and the player (:func:`open_recording_plant`)
from them; ``exanav record`` (:mod:`exanav.pipeline.cli.record`) uses the same pieces. The
formats are described in docs/RECORDING.md.
"""

from __future__ import annotations

import argparse
from collections.abc import Callable
from pathlib import Path
from typing import Any

__all__ = [
    "add_from_recording_argument",
    "add_record_arguments",
    "add_topic_argument",
    "open_recording_plant",
    "recorder_sinks",
    "topics",
    "until_recording_ends",
]


def add_record_arguments(parser: argparse.ArgumentParser) -> None:
    """Add ``--record FILE.mcap`` and ``--record-images jpeg|png``."""
    parser.add_argument(
        "--record", type=Path, default=None, metavar="FILE.mcap",
        help="record frames, odometry, commands and status as MCAP with ROS 2 message "
             "types (Foxglove, ros2 bag); a new file",
    )
    parser.add_argument(
        "--record-images", choices=("jpeg", "png"), default="jpeg",
        help="frame compression of --record: jpeg (small) or png (lossless, so an offline "
             "replay sees exactly the frames the navigator saw) (default jpeg)",
    )


def add_topic_argument(parser: argparse.ArgumentParser) -> None:
    """Add ``--topic ROLE=NAME`` (repeatable)."""
    parser.add_argument(
        "--topic", action="append", default=[], metavar="ROLE=NAME",
        help="topic names of --record and --from-recording: image, odom, cmd_vel, status "
             "(defaults /camera/image/compressed, /odom, /cmd_vel, /exanav/status); "
             "repeatable",
    )


def add_from_recording_argument(group: Any) -> None:
    """Add ``--from-recording FILE`` to a parser or a group of exclusive sources."""
    group.add_argument(
        "--from-recording", type=Path, default=None, metavar="FILE",
        help="play an MCAP file or a rosbag2 folder instead of driving: frames and odometry "
             "in recorded time, open loop (commands move nothing)",
    )


def topics(args: argparse.Namespace) -> Any:
    """Return the :class:`~exanav.pipeline.recording.Topics` of ``--topic`` (checked)."""
    from exanav.pipeline.recording import Topics

    return Topics().with_overrides(list(getattr(args, "topic", None) or []))


def recorder_sinks(args: argparse.Namespace) -> list:
    """Return ``[McapRecorder]`` for ``--record FILE``, or ``[]`` without it."""
    path = getattr(args, "record", None)
    if path is None:
        return []
    from exanav.pipeline.recording import McapRecorder

    if path.suffix.lower() != ".mcap":
        raise ValueError(f"--record {path}: the file name must end in .mcap (e.g. run.mcap)")
    return [McapRecorder(path, topics=topics(args),
                         image_format=getattr(args, "record_images", "jpeg"))]


def open_recording_plant(args: argparse.Namespace) -> Any:
    """Return the :class:`~exanav.pipeline.recording.RecordingPlant` of ``--from-recording``."""
    from exanav.pipeline.recording import RecordingPlant

    if getattr(args, "robot", None) is not None:
        raise ValueError("--from-recording plays a recording open loop and drives no robot; "
                         "drop --robot")
    return RecordingPlant.open(args.from_recording, topics(args))


def until_recording_ends(
    plant: Any, stop_when: Callable[[Any], bool] | None = None
) -> Callable[[Any], bool] | None:
    """Return ``stop_when`` that also ends the run once a recording has been played.

    For any other plant ``stop_when`` is returned as it is.
    """
    from exanav.pipeline.recording import RecordingPlant

    if not isinstance(plant, RecordingPlant):
        return stop_when

    def ended(log: Any) -> bool:
        return plant.finished or (stop_when is not None and bool(stop_when(log)))

    return ended
