"""``exanav teach --map NAME``: teach a landmark route (thesis 5.3.3, Algorithm 4).

Plants: ``--sim WORLD`` (the simulator) or ``--camera INDEX`` / ``--video FILE`` /
``--images DIR`` with ``--robot URL`` (a real ExaBot). The operator drives from the
terminal: up arrow forward, left/right arrows turn, space (or down) stop and close the
segment, ``q`` save and quit; a status line shows the segment, distance and landmark
counts. With ``--sim WORLD --auto`` a scripted operator drives the world's route instead
(no terminal needed). Both run in the one loop, :func:`exanav.pipeline.runner.run`.

Saving: before the robot moves, the maps directory must be writable with room to spare,
and a map of the same name is replaced only with ``--overwrite`` (the old one is then
kept as ``NAME.bak``). Should the save fail anyway, the map is written to
``./exanav-unsaved-maps`` (or a temporary directory) and the error names it.
"""

from __future__ import annotations

import argparse
import contextlib
import logging
import math
import os
import select
import sys
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from typing import Any

from exanav.pipeline.cli._mapsave import add_overwrite_argument, check_target, save_map
from exanav.pipeline.cli._view import add_view_arguments, teleop_inputs, view_sinks
from exanav.pipeline.cli.common import (
    METHOD_HELP,
    UsageError,
    add_device_argument,
    int_in,
    output_file,
    print_json,
)
from exanav.pipeline.cli.maps import add_maps_dir_argument
from exanav.pipeline.cli.plants import add_plant_arguments, open_plant, rate_hz

__all__ = [
    "TEACH_ACTIONS",
    "KeyboardTeleop",
    "add_hybrid_arguments",
    "add_source_arguments",
    "apply_drive_key",
    "build_plant",
    "build_sinks",
    "close_plant",
    "make_extractor",
    "read_keys",
    "register",
    "report_interrupted",
    "run_teleop",
]

_log = logging.getLogger(__name__)


def add_source_arguments(parser: argparse.ArgumentParser) -> None:
    """Add the plant options (:func:`add_plant_arguments`), the features and the outputs."""
    add_plant_arguments(parser)
    add_view_arguments(parser)
    parser.add_argument(
        "--scheme",
        default="star-brief",
        help="feature scheme (star-brief, orb, sift, brisk, fast-brief)",
    )
    parser.add_argument("--features", type=int_in(1, 100000), default=600,
                        help="features per image (600)")
    parser.add_argument(
        "--upsample",
        type=int_in(1, 4),
        default=None,
        help="enlarge frames before detection (default: 2 in --sim, else 1)",
    )
    parser.add_argument(
        "--jsonl",
        type=output_file,
        default=None,
        metavar="FILE",
        help="write one JSON object per step (command, status, poses, timings) to FILE",
    )
    add_maps_dir_argument(parser)
    add_device_argument(parser)


def add_hybrid_arguments(parser: argparse.ArgumentParser) -> None:
    """Add ``--hybrid``, ``--edge-length NAME=METRES`` and ``--nodes A,B,...``."""
    parser.add_argument("--hybrid", action="store_true",
                        help="teach a hybrid route: landmarks in open areas, path following "
                             "on paths (thesis ch. 7)")
    parser.add_argument("--edge-length", action="append", default=[], metavar="NAME=METRES",
                        help="--hybrid: a path's length known in advance; it is not driven "
                             "(repeatable)")
    parser.add_argument("--nodes", default=None, metavar="A,B,...",
                        help="--hybrid with the keyboard: names of the open areas in the "
                             "order they are reached (default area-1, area-2, ...)")
    parser.add_argument("--method", choices=tuple(METHOD_HELP), default="robust",
                        help="--hybrid: path follower preset (robust)")


def build_plant(args: argparse.Namespace, **sim_options: Any):
    """Return the plant the arguments name (:func:`exanav.pipeline.cli.plants.open_plant`)."""
    return open_plant(args, **sim_options)


def close_plant(plant: Any) -> None:
    """Release a plant that holds devices (a real robot); the simulator holds none."""
    close = getattr(plant, "close", None)
    if callable(close):
        close()


def build_sinks(args: argparse.Namespace, status: Callable | None = None, *,
                fraction: Callable | None = None) -> list:
    """Return the sinks the arguments ask for: the status line, and ``--jsonl FILE``.

    ``status`` formats the status line and ``fraction(record)`` gives the share of the
    run done, for a bar with ETA (:class:`exanav.pipeline.sinks.ProgressSink`: on stderr, a
    line rewritten on a terminal, a plain line every 10 s otherwise).
    """
    from exanav.pipeline.cli._recording import recorder_sinks
    from exanav.pipeline.sinks import JsonLinesSink, ProgressSink

    label = f"exanav {getattr(args, 'command', None) or 'run'}"
    sinks: list = [ProgressSink(status, fraction=fraction, label=label)]
    if getattr(args, "jsonl", None) is not None:
        sinks.append(JsonLinesSink.open(args.jsonl))
    sinks.extend(recorder_sinks(args))
    return sinks


def make_extractor(args: argparse.Namespace):
    """Return the feature extractor the arguments ask for."""
    from exanav.pipeline.landmarks.features import create

    upsample = args.upsample if args.upsample is not None else (2 if args.sim else 1)
    threshold = 10 if args.scheme == "star-brief" and args.sim else None
    return create(args.scheme, args.features, threshold=threshold, upsample=upsample)


def register(sub: argparse._SubParsersAction) -> None:
    """Add the ``teach`` subcommand."""
    parser = sub.add_parser(
        "teach",
        help="teach a landmark route by driving turn-move (thesis ch. 5)",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    parser.add_argument("--map", required=True, metavar="NAME", help="name to save the map as")
    add_source_arguments(parser)
    parser.add_argument(
        "--auto",
        action="store_true",
        help="--sim only: a scripted operator drives the world's route",
    )
    parser.add_argument("--route", default=None, help="world route for --auto (default: first)")
    parser.add_argument(
        "--format", choices=("binary", "text"), default="binary", help="map file format (binary)"
    )
    parser.add_argument("--json", action="store_true", help="print a JSON summary")
    add_overwrite_argument(parser)
    add_hybrid_arguments(parser)
    parser.set_defaults(func=_run)


@contextmanager
def raw_terminal() -> Iterator[None]:
    """Put stdin in cbreak mode (keys without Enter) and restore it afterwards."""
    import termios
    import tty

    fd = sys.stdin.fileno()
    saved = termios.tcgetattr(fd)
    try:
        tty.setcbreak(fd)
        yield
    finally:
        termios.tcsetattr(fd, termios.TCSADRAIN, saved)


_KEYS = {
    "\x1b[A": "forward",
    "\x1b[B": "stop",
    "\x1b[C": "right",
    "\x1b[D": "left",
    " ": "stop",
    "q": "quit",
    "Q": "quit",
}

#: The operator actions of a landmark teach (the live view's teleop accepts these).
TEACH_ACTIONS = tuple(dict.fromkeys(_KEYS.values()))


def read_keys(fd: int, keys: dict[str, str] | None = None) -> list[str]:
    """Return the operator actions typed since the last call (non-blocking).

    ``keys`` maps key sequences to action names (default: the landmark teach's keys).
    """
    keys = _KEYS if keys is None else keys
    data = ""
    while select.select([fd], [], [], 0)[0]:
        chunk = os.read(fd, 64).decode(errors="ignore")
        if not chunk:
            break
        data += chunk
    actions = []
    i = 0
    while i < len(data):
        for key, action in keys.items():
            if data.startswith(key, i):
                actions.append(action)
                i += len(key)
                break
        else:
            i += 1
    return actions


class KeyboardTeleop:
    """Keyboard teleop as the loop's ``before_step``: keys become the teacher's commands.

    Each cycle reads the keys typed since the last one (:func:`read_keys`) and calls
    the :class:`~exanav.pipeline.landmarks.teach.Teacher`'s operator methods; ``q`` stops
    (the open segment closes at this frame) and asks the run to end
    (:meth:`stop_when`). With ``pace_s`` it also holds each cycle to that many real
    seconds (a person drives the simulator, which would otherwise run flat out).

    Parameters
    ----------
    teacher : Teacher
    fd : int or None
        File descriptor to read keys from (stdin in cbreak mode); None without a
        terminal (only ``extra`` gives actions).
    pace_s : float, optional
        Real seconds per cycle (None: no pacing, the plant keeps real time itself).
    clock, sleep : callable
        Real time for the pacing (injected in tests).
    keys : dict of str to str, optional
        Key sequences to action names (default: the landmark teach's keys).
    extra : callable, optional
        ``extra() -> list of action names``, another operator with the same actions,
        applied after the keys each cycle: the live view's page
        (:meth:`exanav.pipeline.view.LiveView.take_actions`).
    """

    def __init__(
        self,
        teacher: Any,
        fd: int | None,
        *,
        pace_s: float | None = None,
        clock: Callable[[], float] = time.monotonic,
        sleep: Callable[[float], None] = time.sleep,
        keys: dict[str, str] | None = None,
        extra: Callable[[], list[str]] | None = None,
    ) -> None:
        if pace_s is not None and not (math.isfinite(pace_s) and pace_s > 0):
            raise ValueError(f"pace_s={pace_s!r} must be a positive number of seconds or None")
        self.teacher = teacher
        self.fd = fd
        self.pace_s = pace_s
        self.clock = clock
        self.sleep = sleep
        self.keys = keys
        self.extra = extra
        self.quit = False
        self._next: float | None = None

    def __call__(self, log: Any) -> None:
        """Pace, then apply the keys typed since the last cycle and ``extra``'s actions."""
        del log  # the keys alone decide
        if self.pace_s is not None:
            now = self.clock()
            self._next = now if self._next is None else self._next + self.pace_s
            if self._next > now:
                self.sleep(self._next - now)
        actions = read_keys(self.fd, self.keys) if self.fd is not None else []
        if self.extra is not None:
            actions += self.extra()
        for action in actions:
            self.apply(action)

    def apply(self, action: str) -> None:
        """Apply one operator action: drive the teacher, or quit."""
        if action == "quit":
            self.teacher.stop()
            self.quit = True
        else:
            apply_drive_key(self.teacher, action)

    def stop_when(self, log: Any) -> bool:
        """Return True once ``q`` was pressed (after its cycle, whose frame closes the segment)."""
        del log
        return self.quit


def apply_drive_key(teacher: Any, action: str) -> bool:
    """Apply a driving action (forward, left, right, stop) to a chapter-5 teacher.

    Returns False when ``action`` is not a driving action (nothing done).
    """
    if action == "forward":
        teacher.forward()
    elif action in ("left", "right"):
        teacher.turn(1.0 if action == "left" else -1.0)
    elif action == "stop":
        teacher.stop()
    else:
        return False
    return True


def run_teleop(navigator: Any, plant: Any, hz: float, teleop: KeyboardTeleop, sinks: list,
               meta: dict) -> Any:
    """Run ``navigator`` in the loop with ``teleop`` (stdin in cbreak mode when it reads it)."""
    from exanav.pipeline.cli._recording import until_recording_ends
    from exanav.pipeline.runner import run

    with raw_terminal() if teleop.fd is not None else contextlib.nullcontext():
        return run(navigator, plant, rate_hz=hz, max_time_s=math.inf, before_step=teleop,
                   stop_when=until_recording_ends(plant, teleop.stop_when), sinks=sinks,
                   meta=meta)


def report_interrupted(log: Any, what: str) -> bool:
    """Say so on stderr when the run was interrupted (Ctrl-C); return whether it was."""
    if log.stop_reason != "interrupted":
        return False
    print(f"{what} interrupted after {len(log)} frames: not saved (press q to save and quit)",
          file=sys.stderr)
    return True


def _paced(args: argparse.Namespace) -> bool:
    """Whether keyboard teleop holds each cycle to ``--period`` of real time.

    The simulator and a recording would otherwise run as fast as the computer goes,
    too fast for a person at the keys.
    """
    return bool(args.sim) or getattr(args, "from_recording", None) is not None


def _teach_status(record: Any) -> str:
    info = record.output.info
    return (
        f"segment {info.get('segment', -1) + 1} {info.get('mode', ''):<8} d "
        f"{info.get('distance_m', 0.0):6.2f} m  tracked {info.get('tracked', 0):4d}  mapped "
        f"{info.get('mapped', 0):5d}  matches {info.get('matches', 0):4d}  "
        f"{record.output.timings_ms.get('total', 0.0):5.1f} ms"
    )


def _run(args: argparse.Namespace) -> int:
    if args.hybrid:
        from exanav.pipeline.cli.teach_hybrid import run_hybrid_teach

        return run_hybrid_teach(args)
    if args.edge_length or args.nodes:
        raise UsageError("--edge-length and --nodes describe a hybrid route; add --hybrid")
    from exanav.maps.store import MapStore
    from exanav.pipeline.landmarks.teach import TeachConfig, Teacher
    from exanav.pipeline.runner import run

    store = MapStore(args.maps_dir)
    store.check_name(args.map)
    if args.auto and not args.sim:
        raise UsageError("--auto drives a simulator route; use it with --sim WORLD")
    if not args.auto and args.view is None and not sys.stdin.isatty():
        raise UsageError(
            "keyboard teleop needs a terminal on stdin; with --sim pass --auto "
            "to let a scripted operator drive the world's route, or drive from the --view page"
        )
    check_target(store, args.map, overwrite=args.overwrite)
    hz = rate_hz(args)
    plant = build_plant(args)
    teacher = Teacher(make_extractor(args), TeachConfig(), name=args.map, device=None)
    try:
        if args.auto:
            from exanav.pipeline.landmarks.operator import ScriptedOperator

            route_obj = (
                plant.route(args.route) if args.route else next(iter(plant.world.routes.values()))
            )
            operator = ScriptedOperator(teacher, route_obj.waypoints, lambda: plant.true_pose)
            legs = len(operator.waypoints) - 1
            sinks = (build_sinks(args, _teach_status, fraction=lambda _r: operator.leg / legs)
                     + view_sinks(args, plant=plant))
            log = run(operator, plant, rate_hz=hz, max_time_s=math.inf, sinks=sinks,
                      meta={"map": args.map})
        else:
            print("teach: up=forward  left/right=turn  space=stop segment  q=save and quit",
                  file=sys.stderr)
            view, fd = teleop_inputs(args, plant, TEACH_ACTIONS)
            teleop = KeyboardTeleop(teacher, fd, pace_s=args.period if _paced(args) else None,
                                    extra=view.take_actions if view else None)
            sinks = build_sinks(args, _teach_status) + ([view] if view else [])
            log = run_teleop(teacher, plant, hz, teleop, sinks, {"map": args.map})
    finally:
        close_plant(plant)
    if report_interrupted(log, f"teach of map {args.map!r}"):
        return 130
    if log.stop_reason == "stale":
        print(f"teach: no frames or telemetry for a while; saving map {args.map!r} as taught "
              "so far", file=sys.stderr)
    route = teacher.finish()
    saved = save_map(store, args.map, lambda s, name: s.save(name, route, format=args.format),
                     what="map")
    info = store.info(args.map)
    if args.json:
        print_json({**info.as_dict(), "backup": saved.backup})
    else:
        print(
            f"saved map {args.map}: {info.segments} segments, {info.length_m:.2f} m, "
            f"{info.landmarks} landmarks, {info.bytes} bytes -> {saved.path}"
            + (f"; {saved.note}" if saved.note else "")
        )
    return 0
