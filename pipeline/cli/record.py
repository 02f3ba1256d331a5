"""``exanav record FILE.mcap``: log the raw sensors (frames and odometry) as MCAP.

The plant is any of the loop's: ``--camera INDEX`` / ``--video FILE`` / ``--images DIR``
with ``--robot URL`` (a real ExaBot: the odometry is its encoder counts), ``--sim WORLD``,
or ``--from-recording`` (which converts a rosbag2 folder into exanav's MCAP). Nothing
drives: every cycle commands a stop, so the robot stays where it is unless someone
pushes it or another controller drives it. Recording goes on until Ctrl-C (the file is
then closed properly) or ``--duration S`` seconds; a recorder killed outright keeps
every chunk but the last second (docs/RECORDING.md).
"""

from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path

from exanav.pipeline.cli._recording import recorder_sinks, until_recording_ends
from exanav.pipeline.cli.plants import add_plant_arguments, open_plant, rate_hz
from exanav.pipeline.navigator import NavigatorOutput
from exanav.robot.types import Command, Pose2D

__all__ = ["HoldStill", "register"]


class HoldStill:
    """A navigator that only stops: status ``"recording"`` every cycle."""

    def step(self, frame: object, odometry: Pose2D | None) -> NavigatorOutput:
        """Return a stop."""
        del frame, odometry  # raw logging decides nothing
        return NavigatorOutput(Command.stop(), "recording")


def register(sub: argparse._SubParsersAction) -> None:
    """Add the ``record`` subcommand."""
    parser = sub.add_parser(
        "record",
        help="log frames and odometry from a camera and robot (or the simulator) as MCAP",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    parser.add_argument("output", type=Path, metavar="FILE.mcap", help="the new recording")
    add_plant_arguments(parser, record=False)
    parser.add_argument(
        "--record-images", choices=("jpeg", "png"), default="jpeg",
        help="frame compression: jpeg (small) or png (lossless) (default jpeg)",
    )
    parser.add_argument(
        "--duration", type=float, default=None, metavar="S",
        help="stop after S seconds (default: until Ctrl-C; a video or image folder ends "
             "when its frames do)",
    )
    parser.set_defaults(func=_run)


def _run(args: argparse.Namespace) -> int:
    from exanav.pipeline.sinks import ProgressSink

    if args.duration is not None and not (math.isfinite(args.duration) and args.duration > 0):
        raise ValueError(f"--duration {args.duration} must be a positive number of seconds")
    if args.output.suffix.lower() != ".mcap":
        raise ValueError(f"FILE.mcap {args.output}: the file name must end in .mcap "
                         "(e.g. run.mcap)")
    if args.output.exists():
        raise ValueError(f"{args.output} exists; give a new file name or delete it first "
                         "(recordings are never overwritten)")
    args.record = args.output
    hz = rate_hz(args)
    plant = open_plant(args)
    try:
        from exanav.pipeline.runner import run

        sinks = recorder_sinks(args)
        recorder = sinks[0]
        print(f"recording to {args.output} at {hz:g} Hz; Ctrl-C stops", file=sys.stderr)
        log = run(HoldStill(), plant, rate_hz=hz,
                  max_time_s=args.duration if args.duration is not None else math.inf,
                  stop_when=until_recording_ends(plant), sinks=[*sinks, ProgressSink()],
                  meta={"mode": "record"})
    finally:
        close = getattr(plant, "close", None)
        if callable(close):
            close()
    frames = sum(1 for s in log.status if s == "recording")
    print(f"recorded {frames} frames ({recorder.messages} messages) in {frames / hz:.1f} s "
          f"to {args.output}; stopped: {log.stop_reason}")
    return 0 if frames else 1
