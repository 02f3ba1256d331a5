"""Plants from command-line arguments: ``--sim WORLD`` or a frame source with ``--robot URL``.

Modes that drive a robot (``exanav teach``, ``exanav replay``) add these options with
:func:`add_plant_arguments` and get a :class:`exanav.pipeline.runner.Plant` from
:func:`open_plant`: the simulator (:class:`exanav.robot.sim.Simulation`) or a real robot
(:class:`exanav.robot.plant.RobotPlant`: ``--camera INDEX``, ``--video FILE`` or ``--images
DIR`` for the frames, ``--robot URL`` for the ExaBot link), or a recording played open
loop (``--from-recording FILE``: :class:`exanav.pipeline.recording.RecordingPlant`). ``--record
FILE.mcap`` adds the MCAP recorder to a run's sinks (:mod:`exanav.pipeline.cli._recording`).
"""

from __future__ import annotations

import argparse
import math
from pathlib import Path
from typing import Any

from exanav.pipeline.cli._recording import (
    add_from_recording_argument,
    add_record_arguments,
    add_topic_argument,
    open_recording_plant,
    until_recording_ends,
)
from exanav.pipeline.cli.common import (
    UsageError,
    add_seed_argument,
    float_in,
    name_text,
    nonnegative_int,
)
from exanav.pipeline.runner import Plant

__all__ = [
    "ROBOT_URL_HELP",
    "add_plant_arguments",
    "add_robot_key_arguments",
    "open_plant",
    "rate_hz",
    "run_and_close",
]


def add_plant_arguments(parser: argparse.ArgumentParser, *, record: bool = True) -> None:
    """Add the plant's source, ``--robot``, ``--period``, ``--seed`` and the recording options.

    Sources: ``--sim | --camera | --video | --images | --from-recording``; recording
    options: ``--topic`` and, with ``record``, ``--record FILE.mcap``.
    """
    src = parser.add_mutually_exclusive_group(required=True)
    src.add_argument("--sim", type=name_text, metavar="WORLD",
                     help="simulator world (campus, corridor, plaza, square)")
    src.add_argument("--camera", type=nonnegative_int, metavar="INDEX",
                     help="camera index (with --robot)")
    src.add_argument(
        "--video", type=Path, metavar="FILE", help="frames from a video file (with --robot)"
    )
    src.add_argument(
        "--images", type=Path, metavar="DIR", help="frames from sorted image files (with --robot)"
    )
    add_from_recording_argument(src)
    parser.add_argument(
        "--robot",
        metavar="URL",
        help=f"the robot's link (robot/PROTOCOL.md): {ROBOT_URL_HELP}",
    )
    add_robot_key_arguments(parser)
    # a shorter period only makes a simulated run crawl (100 steps per simulated second)
    parser.add_argument("--period", type=float_in(0.01, 5.0, "s"), default=0.2,
                        help="control period [s], 0.01 to 5 (0.2 = 5 Hz)")
    add_seed_argument(parser)
    if record:
        add_record_arguments(parser)
    add_topic_argument(parser)


#: The link URLs :meth:`exanav.robot.exabot.ExaBot.open` takes
#(:func:`exanav.robot.link.open_transport`).
ROBOT_URL_HELP = (
    "a serial device (/dev/ttyUSB0, /dev/ttyACM0, COM3, the pty firmware-sim --pty prints), "
    "udp://HOST:PORT (signed: needs --robot-key FILE, or --robot-insecure), "
    "socket://HOST:PORT (TCP), rfc2217://HOST:PORT (serial over the network), loop:// "
    "(a loopback for tests) or any other pyserial URL"
)


def add_robot_key_arguments(parser: argparse.ArgumentParser) -> None:
    """Add ``--robot-key FILE`` and ``--robot-insecure`` (signing of the ``--robot`` link)."""
    key = parser.add_mutually_exclusive_group()
    key.add_argument(
        "--robot-key", type=Path, metavar="FILE",
        help="sign the --robot link with this key file (create it with `exanav keygen FILE`; "
        "the robot gets the same file); needed for udp:// URLs",
    )
    key.add_argument(
        "--robot-insecure", action="store_true",
        help="drive a udp:// --robot without a key: anyone on its network could drive it too",
    )


def rate_hz(args: argparse.Namespace) -> float:
    """Return the loop rate [Hz] of ``--period``, checked."""
    if not (math.isfinite(args.period) and args.period > 0):
        raise ValueError(f"--period={args.period} must be a positive number of seconds (0.2)")
    return 1.0 / args.period


def open_plant(args: argparse.Namespace, **sim_options: Any) -> Plant:
    """Open the plant the arguments name.

    Parameters
    ----------
    args : argparse.Namespace
        From a parser with :func:`add_plant_arguments` (and ``--device``).
    **sim_options
        ``--sim`` only: ``start_right_m`` (start this far right of the world's start
        [m]), ``start`` (a :class:`exanav.robot.types.Pose2D` instead of the world's start) and
        ``appearance`` (keyword arguments of :class:`exanav.robot.sim.Appearance`).

    Returns
    -------
    Plant
        A :class:`exanav.robot.sim.Simulation`, a :class:`exanav.robot.plant.RobotPlant` (close
        it when done) or a :class:`exanav.pipeline.recording.RecordingPlant`.
    """
    if getattr(args, "from_recording", None) is not None:
        return open_recording_plant(args)
    if args.sim and getattr(args, "robot", None):
        raise UsageError("--robot drives a real robot and --sim a simulated one; give one")
    if args.sim:
        from exanav.robot.sim import Appearance, Simulation

        unknown = set(sim_options) - {"start_right_m", "appearance", "start"}
        if unknown:
            raise ValueError(f"sim_options {sorted(unknown)} are not start_right_m, appearance, "
                             "start")
        appearance = sim_options.get("appearance")
        return Simulation.at_offset(
            args.sim,
            sim_options.get("start_right_m", 0.0),
            appearance=Appearance(**appearance) if appearance else None,
            start=sim_options.get("start"),
            seed=args.seed,
            device=getattr(args, "device", None),
        )
    flag = next(f"--{name}" for name in ("camera", "video", "images")
                if getattr(args, name, None) is not None)
    if args.robot is None:
        raise ValueError(f"{flag} needs --robot URL (e.g. --robot /dev/ttyUSB0) to drive the robot")
    from exanav.robot.camera import open_frames
    from exanav.robot.exabot import check_link_security
    from exanav.robot.plant import RobotPlant
    from exanav.robot.signing import load_key

    key_file = getattr(args, "robot_key", None)
    insecure = getattr(args, "robot_insecure", False)
    key = None if key_file is None else load_key(key_file)
    check_link_security(args.robot, key, insecure)  # before the camera is opened
    frames = open_frames(camera=args.camera, video=args.video, images=args.images)
    return RobotPlant.open(args.robot, frames, key=key, insecure=insecure)


def run_and_close(navigator: Any, plant: Plant, **run_options: Any) -> tuple[Any, Any]:
    """Drive ``navigator`` on ``plant`` with :func:`pipeline.runner.run`, then release the plant.

    Returns the run log and the plant's true pose at the end (None on a real robot). A
    real robot's devices are released however the run ends; a recording's run ends
    when it has been played.
    """
    from exanav.pipeline.runner import run

    run_options["stop_when"] = until_recording_ends(plant, run_options.get("stop_when"))
    try:
        log = run(navigator, plant, **run_options)
        return log, plant.true_pose
    finally:
        close = getattr(plant, "close", None)
        if callable(close):
            close()
