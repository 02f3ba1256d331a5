"""``exanav follow``: follow a path (thesis chapter 4) in frames, the simulator or on a robot.

Every mode runs the path-following navigator
(:class:`~exanav.pipeline.path_following.navigator.PathNavigator`, ``acquire="auto"``): the
segmentation follower, the control law of 4.8 on the look-ahead band with the robot
profile's gains, and the acquisition scan when no path band is in view. For every
frame it prints the command (v, w), the navigator's status (ok, acquiring, no_path,
failed) and the per-stage timings (one JSON object per frame with ``--json``), and
optionally writes the figure 4.5 overlay and the full-size path mask (255 = path, 0 = not
path, rows above the horizon 0) as ``<frame stem>.png``.

``--images``, ``--video`` or ``--camera`` alone process frames without a robot (no
odometry: a frame without a path band is ``no_path``, no scan). A frame that cannot be
read or processed is reported on stderr and skipped; the run goes on. Exit status: 0
when every frame was processed, 1 when some were skipped, 2 when nothing could be read.

``--sim WORLD`` (campus, corridor, plaza, square) drives the simulated ExaBot in closed loop
through :func:`exanav.pipeline.runner.run` at ``--rate`` Hz for ``--max-time`` seconds of
simulated time from the world's start pose; with ``--robot URL`` any frame source drives
a real ExaBot the same way, in real time. ``--out DIR`` writes the run's
``trajectory.csv``, ``trajectory.png`` and ``summary.json``. Exit status 0, or 1 when the
navigator failed (no path found) or the input went stale.

``--from-recording FILE`` (an MCAP file or a rosbag2 folder) runs the same loop on
recorded frames and odometry, open loop: the commands are printed and recorded but move
nothing. ``--record FILE.mcap`` records a loop run for Foxglove, ``ros2 bag`` or a
later ``--from-recording`` (docs/RECORDING.md).
"""

from __future__ import annotations

import argparse
import logging
import math
import sys
from collections.abc import Iterator
from pathlib import Path
from typing import TYPE_CHECKING, Any

import cv2
import numpy as np

from exanav.maps.atomic import atomic_write_bytes
from exanav.pipeline.cli._imagefiles import check_image_file
from exanav.pipeline.cli._recording import (
    add_from_recording_argument,
    add_record_arguments,
    add_topic_argument,
)
from exanav.pipeline.cli._view import add_view_arguments, path_overlay, view_sinks
from exanav.pipeline.cli.common import (
    add_device_argument,
    add_follower_arguments,
    add_seed_argument,
    float_in,
    input_dir,
    input_file,
    name_text,
    nonnegative_int,
    output_dir,
    positive_float,
    positive_int,
    print_json,
    progress,
)
from exanav.pipeline.cli.plants import ROBOT_URL_HELP, add_robot_key_arguments

if TYPE_CHECKING:
    from exanav.pipeline.navigator import NavigatorOutput
    from exanav.pipeline.path_following import PathNavigator
    from exanav.pipeline.runner import StepRecord

__all__ = ["IMAGE_SUFFIXES", "iter_frames", "register"]

#: Loop rate of ``--sim`` and ``--robot`` runs [Hz]: the thesis's 4 Hz for stable control.
DEFAULT_RATE_HZ = 4.0
#: Simulated time of a ``--sim`` run [s].
DEFAULT_SIM_TIME_S = 60.0

_log = logging.getLogger(__name__)

#: File name endings read from an ``--images`` folder (case-insensitive).
IMAGE_SUFFIXES = (".png", ".jpg", ".jpeg", ".bmp", ".ppm", ".pgm", ".tif", ".tiff", ".webp")


def register(sub: argparse._SubParsersAction) -> None:
    """Add the ``follow`` subcommand."""
    parser = sub.add_parser(
        "follow",
        help="follow a path in images, a video or a camera (thesis chapter 4)",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    src = parser.add_mutually_exclusive_group(required=True)
    src.add_argument("--images", type=input_dir, metavar="DIR", help="folder of RGB images")
    src.add_argument("--video", type=input_file, metavar="FILE", help="video file")
    src.add_argument("--camera", type=nonnegative_int, metavar="INDEX",
                     help="camera index (0, 1, ...)")
    src.add_argument("--sim", type=name_text, metavar="WORLD",
                     help="drive the simulated robot in closed loop (campus, corridor, plaza, "
                          "square)")
    add_from_recording_argument(src)
    parser.add_argument(
        "--robot", metavar="URL",
        help="drive the robot at URL with the frames of --camera, --video or --images: "
        f"{ROBOT_URL_HELP}",
    )
    add_robot_key_arguments(parser)
    parser.add_argument("--rate", type=float_in(0.1, 100.0, "Hz"), default=DEFAULT_RATE_HZ,
                        metavar="HZ",
                        help=f"loop rate of --sim and --robot [Hz] (default {DEFAULT_RATE_HZ:g})")
    parser.add_argument(
        "--max-time", type=positive_float, default=None, metavar="S",
        help=f"end a --sim or --robot run after S seconds (default: {DEFAULT_SIM_TIME_S:g} "
        "simulated, no limit on a robot)",
    )
    parser.add_argument("--out", type=output_dir, metavar="DIR",
                        help="--sim/--robot: write trajectory.csv/png and summary.json here")
    add_record_arguments(parser)
    add_topic_argument(parser)
    add_view_arguments(parser)
    add_seed_argument(parser)
    add_follower_arguments(parser, default_method="robust")
    parser.add_argument(
        "--temporal",
        type=float_in(0.0, 1.0),
        default=0.0,
        metavar="ALPHA",
        help="smooth the horizon and the mask over frames with this weight of the "
        "current frame, in (0, 1] (default 0: every frame on its own; 0.4 suggested)",
    )
    add_device_argument(parser)
    parser.add_argument("--overlay-dir", type=output_dir, metavar="DIR",
                        help="write overlays here")
    parser.add_argument("--mask-dir", type=output_dir, metavar="DIR", help="write path masks here")
    parser.add_argument("--json", action="store_true", help="one JSON object per frame")
    parser.add_argument(
        "--max-frames", type=positive_int, default=None, metavar="N", help="stop after N frames"
    )
    parser.set_defaults(func=_main)


def _read_image(path: Path) -> np.ndarray:
    check_image_file(path, "the image")
    data = np.fromfile(path, np.uint8)
    bgr = cv2.imdecode(data, cv2.IMREAD_COLOR) if data.size else None
    if bgr is None:
        raise ValueError("not a readable image (PNG, JPEG, ... expected)")
    return cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB)


def iter_frames(
    args: argparse.Namespace,
) -> tuple[Iterator[tuple[str | int, str, np.ndarray | Exception]], int | None]:
    """Return an iterator of ``(frame_name, stem, frame_or_error)`` and the frame count.

    Images yield their file name and stem; video and camera frames their index and a
    zero-padded stem. A frame that cannot be read yields the exception instead of pixels.
    """
    limit = args.max_frames
    if limit is not None and limit < 1:
        raise ValueError(f"--max-frames {limit} must be >= 1")
    _check_camera(args.camera)
    if args.images is not None:
        folder: Path = args.images
        if not folder.is_dir():
            raise FileNotFoundError(f"--images {folder}: no such folder")
        files = sorted(
            p for p in folder.iterdir() if p.is_file() and p.suffix.lower() in IMAGE_SUFFIXES
        )
        if not files:
            raise FileNotFoundError(
                f"--images {folder}: no image files ({', '.join(IMAGE_SUFFIXES)})"
            )
        files = files[:limit] if limit else files

        def images() -> Iterator[tuple[str | int, str, np.ndarray | Exception]]:
            for path in files:
                try:
                    yield path.name, path.stem, _read_image(path)
                except (ValueError, OSError) as exc:
                    yield path.name, path.stem, exc

        return images(), len(files)
    if args.video is not None:
        if not args.video.is_file():
            raise FileNotFoundError(f"--video {args.video}: no such file")
        cap = cv2.VideoCapture(str(args.video))
        what = f"--video {args.video}"
    else:
        cap = cv2.VideoCapture(int(args.camera))
        what = f"--camera {args.camera}"
    if not cap.isOpened():
        raise ValueError(f"{what}: cannot be opened")
    count = cap.get(cv2.CAP_PROP_FRAME_COUNT) if args.video is not None else 0.0
    # some containers (and a still image read as a video) report a negative count
    total = int(count) if math.isfinite(count) and count > 0 else 0
    total = min(total, limit) if (total > 0 and limit) else (total or limit)

    def stream() -> Iterator[tuple[str | int, str, np.ndarray | Exception]]:
        index = 0
        try:
            while limit is None or index < limit:
                ok, bgr = cap.read()
                if not ok or bgr is None:
                    break
                if bgr.ndim == 2:
                    bgr = cv2.cvtColor(bgr, cv2.COLOR_GRAY2BGR)
                yield index, f"{index:06d}", cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB)
                index += 1
        finally:
            cap.release()

    return stream(), total or None


def _write_png(folder: Path, stem: str, image: np.ndarray) -> None:
    data = image if image.ndim == 2 else cv2.cvtColor(image, cv2.COLOR_RGB2BGR)
    ok, buf = cv2.imencode(".png", data)
    if not ok:
        raise OSError(f"could not encode {stem}.png")
    atomic_write_bytes(folder / f"{stem}.png", buf.tobytes())


def _record(name: str | int, out: NavigatorOutput) -> dict[str, Any]:
    """Return a frame's JSON record: the navigator's command and status, the follower's rest."""
    from exanav.pipeline.path_following import STAGES

    return {
        "frame": name,
        "v": round(out.command.v, 6),
        "w": round(out.command.w, 6),
        "status": out.status,
        "horizon_row": out.info.get("horizon_row"),
        "n_midpoints": out.info.get("n_midpoints", 0),
        "timings_ms": {k: round(float(out.timings_ms.get(k, 0.0)), 4) for k in STAGES},
    }


def _line(name: str | int, out: NavigatorOutput) -> str:
    total_ms = sum(out.timings_ms.values())
    horizon = out.info.get("horizon_row", "-")
    return (f"{name!s:<28} v={out.command.v:6.3f} m/s  w={out.command.w:+7.3f} rad/s  "
            f"{out.status:<14} horizon={horizon!s:<4} "
            f"midpoints={out.info.get('n_midpoints', 0):<4} {total_ms:7.1f} ms\n")


class _Frames:
    """Writes what a run's frames show: JSON lines or text, overlays and masks (a Sink)."""

    def __init__(self, navigator: PathNavigator, args: argparse.Namespace) -> None:
        self.navigator = navigator
        self.json = args.json
        self.overlay_dir = args.overlay_dir
        self.mask_dir = args.mask_dir

    def on_step(self, record: StepRecord) -> None:
        """Report one cycle of the loop."""
        out = record.output
        self.show(record.index, f"{record.index:06d}", out)

    def show(self, name: str | int, stem: str, out: NavigatorOutput) -> None:
        """Print the frame's record and write its images (when the follower ran on it)."""
        result = self.navigator.last_result if "horizon_row" in out.info else None
        if result is not None and self.mask_dir is not None:
            _write_png(self.mask_dir, stem, (result.mask * 255).astype(np.uint8))
        if result is not None and self.overlay_dir is not None and result.frame is not None:
            _write_png(self.overlay_dir, stem, result.overlay())
        if self.json:
            print_json(_record(name, out))
        else:
            sys.stdout.write(_line(name, out))

    def close(self) -> None:
        """Flush what was printed."""
        sys.stdout.flush()


def _check_camera(index: int | None) -> None:
    if index is not None and index < 0:
        # OpenCV crashes on some negative indices instead of failing: refuse them here
        raise ValueError(f"--camera {index} must be a camera index >= 0 (0 is the first camera)")


def _is_loop(args: argparse.Namespace) -> bool:
    """Whether the navigator runs in the loop: the simulator, a robot or a recording."""
    return args.sim is not None or args.robot is not None or args.from_recording is not None


def _check_args(args: argparse.Namespace) -> None:
    """Refuse bad arguments before any device, camera or link is opened."""
    _check_camera(args.camera)
    if not 0.0 <= args.temporal <= 1.0:
        raise ValueError(f"--temporal {args.temporal} must be in [0, 1] (0 = off)")
    if args.robot is not None and args.sim is not None:
        raise ValueError("--robot drives a real robot and --sim a simulated one; give one")
    if not _is_loop(args):
        for flag, value in (("--out", args.out), ("--max-time", args.max_time),
                            ("--record", args.record), ("--view", args.view),
                            ("--view-host", args.view_host)):
            if value is not None:
                raise ValueError(f"{flag} needs a closed loop: add --sim WORLD or --robot URL")
    if not (math.isfinite(args.rate) and args.rate > 0):
        raise ValueError(f"--rate {args.rate} must be a positive loop rate in Hz (e.g. 4)")
    if args.max_time is not None and not args.max_time > 0:
        raise ValueError(f"--max-time {args.max_time} must be > 0 seconds")
    if args.max_frames is not None and args.max_frames < 1:
        raise ValueError(f"--max-frames {args.max_frames} must be >= 1")


def _main(args: argparse.Namespace) -> int:
    from exanav.pipeline.path_following import make_path_navigator

    _check_args(args)
    navigator = make_path_navigator(
        args.method, args.segmenter or "auto", device=args.device, acquire="auto",
        temporal_alpha=args.temporal,
    )
    if _is_loop(args):
        return _closed_loop(args, navigator)
    return _frames(args, navigator)


def _closed_loop(args: argparse.Namespace, navigator: PathNavigator) -> int:
    """Drive the simulator or a robot through the runner, the navigator in the loop."""
    from exanav.pipeline.cli._recording import recorder_sinks, until_recording_ends
    from exanav.pipeline.cli.plants import open_plant
    from exanav.pipeline.runner import run

    plant = open_plant(args)
    sinks = [_Frames(navigator, args), *recorder_sinks(args),
             *view_sinks(args, draw=path_overlay(navigator), plant=plant)]
    limit = args.max_time
    if limit is None:
        limit = DEFAULT_SIM_TIME_S if args.sim is not None else math.inf
    stop_when = None
    if args.max_frames is not None:
        def stop_when(log: Any) -> bool:
            return len(log) >= args.max_frames
    meta = {"mode": "follow", "method": args.method, "seed": args.seed,
            "world": args.sim, "robot": args.robot}
    try:
        log = run(navigator, plant, rate_hz=args.rate, max_time_s=limit,
                  stop_when=until_recording_ends(plant, stop_when), meta=meta, sinks=sinks)
    finally:
        close = getattr(plant, "close", None)
        if callable(close):
            close()
    if args.out is not None:
        log.save(args.out)
    summary = log.summary()
    if not args.json:
        sys.stdout.write(
            f"{summary['frames']} frames in {summary['duration_s']:.2f} s "
            f"({', '.join(f'{k}: {v}' for k, v in sorted(summary['statuses'].items()))}); "
            f"stopped: {log.stop_reason}; {summary['distance_m']:.2f} m driven\n"
        )
    if navigator.failure:
        print(f"exanav follow: {navigator.failure}", file=sys.stderr)
    return 1 if log.stop_reason in ("failed", "stale") else 0


def _frames(args: argparse.Namespace, navigator: PathNavigator) -> int:
    """Process frames without a robot (no odometry), one navigator step each."""
    from exanav.pipeline.path_following import STAGES

    frames, total = iter_frames(args)
    n_ok = n_bad = 0
    sums = dict.fromkeys(STAGES, 0.0)
    statuses: dict[str, int] = {}
    show = args.images is not None or args.video is not None
    items = progress(frames, total=total, label="follow") if show else frames
    sink = _Frames(navigator, args)
    for name, stem, frame in items:
        if isinstance(frame, Exception):
            n_bad += 1
            print(f"exanav follow: skipped {name}: {frame}", file=sys.stderr)
            continue
        try:
            out = navigator.step(frame, None)
        except ValueError as exc:
            n_bad += 1
            print(f"exanav follow: skipped {name}: {exc}", file=sys.stderr)
            continue
        n_ok += 1
        statuses[out.status] = statuses.get(out.status, 0) + 1
        for key in STAGES:
            sums[key] += out.timings_ms.get(key, 0.0)
        sink.show(name, stem, out)
    if not args.json and n_ok:
        per = "  ".join(f"{k}={sums[k] / n_ok:.2f}" for k in STAGES)
        counts = ", ".join(f"{k}: {v}" for k, v in sorted(statuses.items()))
        follower = navigator.follower
        sys.stdout.write(
            f"{n_ok} frames ({counts}), {follower.segmenter} on {follower.device}; "
            f"mean ms per stage: {per}\n"
        )
    if n_bad:
        print(f"exanav follow: {n_bad} frame(s) skipped, {n_ok} processed", file=sys.stderr)
    if n_ok == 0:
        return 2
    return 1 if n_bad else 0
