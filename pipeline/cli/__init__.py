"""The ``exanav`` command line.

Each subcommand lives in its own module in this package and exposes
``register(subparsers) -> None``, which adds its parser and sets ``func`` (a callable
taking the parsed ``argparse.Namespace`` and returning an exit code). Modules are found
automatically, so adding a command means adding a file (private helpers start with ``_``).

Errors: bad input of any kind (options, files, maps, the robot link) ends the command with
one line on stderr, ``exanav COMMAND: error: ...``, and exit status 2; a fault that is a
bug in exanav prints one line too (exit status 1), and ``-v`` adds its traceback.
"""

from __future__ import annotations

import argparse
import importlib
import logging
import pkgutil
import sys
from importlib import metadata

from exanav.pipeline.cli.common import ArgumentParser, UsageError

__all__ = ["build_parser", "main", "version"]

_log = logging.getLogger(__name__)


def version() -> str:
    """Return the installed exanav version (``"unknown"`` when not installed)."""
    try:
        return metadata.version("exanav")
    except metadata.PackageNotFoundError:
        return "unknown"


def _add_verbose(parser: argparse.ArgumentParser, default: object) -> None:
    parser.add_argument("-v", "--verbose", action="count", default=default,
                        help="more logging (-vv: debug; a fault's traceback)")
    parser.add_argument("-q", "--quiet", action="store_true", default=default,
                        help="no progress on stderr (a bar on a terminal, else a line "
                             "every 10 s or tenth of the work)")


def _subparsers(parser: argparse.ArgumentParser) -> list[argparse.ArgumentParser]:
    """Return every parser below ``parser`` (subcommands and their actions)."""
    found = []
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            for child in dict.fromkeys(action.choices.values()):
                found += [child, *_subparsers(child)]
    return found


def build_parser() -> argparse.ArgumentParser:
    """Build the top-level parser with every subcommand module's parser."""
    parser = ArgumentParser(
        prog="exanav",
        description="Vision-based navigation for a small robot with one camera and odometry.",
    )
    _add_verbose(parser, 0)
    parser.add_argument("--version", action="version", version=f"exanav {version()}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for info in sorted(pkgutil.iter_modules(__path__), key=lambda m: m.name):
        if info.name.startswith("_") or info.name == "common":
            continue
        module = importlib.import_module(f"{__name__}.{info.name}")
        register = getattr(module, "register", None)
        if register is not None:
            register(sub)
    for child in _subparsers(parser):
        # SUPPRESS: '-v' or '-q' after the subcommand adds to nothing given before it
        _add_verbose(child, argparse.SUPPRESS)
    return parser


def _link_message(exc: Exception, args: argparse.Namespace) -> str:
    """One line for an error of the robot link, naming the URL and what to check."""
    from exanav.robot.errors import NoResponseError, RobotReportedError

    url = getattr(args, "robot", None) or "the given URL"
    if isinstance(exc, RobotReportedError):
        return f"the robot at {url} refused a command: {exc}"
    if isinstance(exc, NoResponseError):
        return (f"no reply from the robot at {url} ({exc}): is it powered and is the URL "
                "right?")
    return f"the link to the robot at {url} failed ({exc}): check the cable or network and URL"


def _one_line(exc: BaseException) -> str:
    text = " ".join(str(exc).split())
    return text or type(exc).__name__


def _run(args: argparse.Namespace) -> int:
    """Run the parsed command; map every error to one line and an exit status."""
    from exanav.pipeline.progress import Reporter, reporting
    from exanav.robot.errors import ExaBotError

    where = f"exanav {args.command}"
    reporter = Reporter(sys.stderr, mode="off" if args.quiet else "auto")
    try:
        with reporting(reporter):
            return int(args.func(args) or 0)
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        return 130
    except ExaBotError as exc:
        print(f"{where}: error: {_link_message(exc, args)}", file=sys.stderr)
        return 2
    except (UsageError, ValueError, ImportError, OSError) as exc:
        # ValueError covers every layer's input errors (exanav.maps.io.MapFormatError, the
        # experiments' ConfigError, the library's argument checks)
        print(f"{where}: error: {_one_line(exc)}", file=sys.stderr)
        return 2
    except MemoryError:
        print(f"{where}: error: out of memory: the input is too large for this machine",
              file=sys.stderr)
        return 2
    except Exception as exc:  # a bug: one line, the traceback with -v
        if args.verbose:
            _log.error("the fault's traceback", exc_info=True)
        hint = "" if args.verbose else "; run again with -v for the traceback"
        print(f"{where}: internal error: {type(exc).__name__}: {_one_line(exc)} (a bug in "
              f"exanav{hint})", file=sys.stderr)
        return 1


def main(argv: list[str] | None = None) -> int:
    """Run the ``exanav`` command line and return its exit code.

    A command line argparse refuses returns 2 (its one-line message is on stderr);
    ``--help`` and ``--version`` exit with status 0 as argparse does.
    """
    parser = build_parser()
    try:
        args = parser.parse_args(argv)
    except SystemExit as exc:
        if not exc.code:
            raise
        return exc.code if isinstance(exc.code, int) else 2
    level = logging.WARNING - 10 * min(args.verbose, 2)
    logging.basicConfig(level=level, format="%(levelname)s %(name)s: %(message)s")
    if getattr(args, "func", None) is None:
        parser.print_help(sys.stderr)
        return 2
    return _run(args)


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
