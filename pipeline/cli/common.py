"""Helpers shared by the subcommands: common options, checked option types, progress, JSON.

The option types (:func:`positive_float`, :func:`int_in`, ...) are argparse ``type=``
callables: a bad value is refused while the command line is parsed, before any device,
camera, link or file is opened, with one line naming the option, the value and the rule
(:class:`ArgumentParser` prints it without the usage block).
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from collections.abc import Callable, Iterable, Iterator
from pathlib import Path
from typing import Any, NoReturn, TextIO, TypeVar

__all__ = [
    "ArgumentParser",
    "UsageError",
    "add_device_argument",
    "add_follower_arguments",
    "add_seed_argument",
    "finite_float",
    "float_in",
    "input_dir",
    "input_file",
    "int_in",
    "maps_dir",
    "name_text",
    "nonnegative_float",
    "nonnegative_int",
    "output_dir",
    "output_file",
    "port",
    "positive_float",
    "positive_int",
    "print_json",
    "progress",
]

T = TypeVar("T")

#: The largest integer an option accepts unless it says otherwise: bigger counts are typos,
#: and they would overflow the C integers of OpenCV and Warp.
MAX_INT = 2**31 - 1


class UsageError(ValueError):
    """The command line asks for something that cannot be done; the message says the fix.

    ``exanav``'s ``main`` prints it as one line and exits with status 2.
    """


class ArgumentParser(argparse.ArgumentParser):
    """An argparse parser whose errors are one line: ``exanav CMD: error: ... (see --help)``.

    argparse's usage block before the message runs to many lines for the big subcommands;
    ``--help`` still prints it in full.
    """

    def error(self, message: str) -> NoReturn:
        """Print ``message`` as one line on stderr and exit with status 2."""
        text = " ".join(message.split())
        self.exit(2, f"{self.prog}: error: {text} (see '{self.prog} --help')\n")


def _number(text: str, kind: type, what: str) -> Any:
    try:
        value = kind(text)
    except (TypeError, ValueError):
        raise argparse.ArgumentTypeError(f"{text!r} is not {what}") from None
    if kind is float and not math.isfinite(value):
        raise argparse.ArgumentTypeError(f"{text!r} must be a finite number")
    if kind is int and abs(value) > MAX_INT:
        raise argparse.ArgumentTypeError(f"{text!r} is too large (at most {MAX_INT})")
    return value


def finite_float(text: str) -> float:
    """Parse a finite number (no nan, no inf)."""
    return _number(text, float, "a number")


def positive_float(text: str) -> float:
    """Parse a finite number > 0."""
    value = _number(text, float, "a number")
    if not value > 0:
        raise argparse.ArgumentTypeError(f"{text} must be > 0")
    return value


def nonnegative_float(text: str) -> float:
    """Parse a finite number >= 0."""
    value = _number(text, float, "a number")
    if value < 0:
        raise argparse.ArgumentTypeError(f"{text} must be >= 0")
    return value


def positive_int(text: str) -> int:
    """Parse an integer >= 1."""
    value = _number(text, int, "an integer")
    if value < 1:
        raise argparse.ArgumentTypeError(f"{text} must be an integer >= 1")
    return value


def nonnegative_int(text: str) -> int:
    """Parse an integer >= 0."""
    value = _number(text, int, "an integer")
    if value < 0:
        raise argparse.ArgumentTypeError(f"{text} must be an integer >= 0")
    return value


def float_in(low: float, high: float, unit: str = "") -> Callable[[str], float]:
    """Return a parser of finite numbers in ``[low, high]`` (``unit`` for the message)."""
    suffix = f" {unit}" if unit else ""

    def parse(text: str) -> float:
        value = _number(text, float, "a number")
        if not low <= value <= high:
            raise argparse.ArgumentTypeError(f"{text} must be in [{low:g}, {high:g}]{suffix}")
        return value

    parse.__name__ = f"number in [{low:g}, {high:g}]"
    return parse


def int_in(low: int, high: int, unit: str = "") -> Callable[[str], int]:
    """Return a parser of integers in ``low..high`` (``unit`` for the message)."""
    suffix = f" {unit}" if unit else ""

    def parse(text: str) -> int:
        value = _number(text, int, "an integer")
        if not low <= value <= high:
            raise argparse.ArgumentTypeError(f"{text} must be an integer in {low}..{high}{suffix}")
        return value

    parse.__name__ = f"integer in {low}..{high}"
    return parse


def _path(text: str) -> Path:
    if not text.strip():
        raise argparse.ArgumentTypeError("is empty; give a file or folder name")
    return Path(text)


def name_text(text: str) -> str:
    """Parse a non-empty name (a world, a route, a URL)."""
    if not text.strip():
        raise argparse.ArgumentTypeError("is empty; give a name")
    return text


def maps_dir(text: str) -> Path:
    """Parse a maps directory: a folder, or a path where one can be created."""
    path = _path(text)
    if path.exists() and not path.is_dir():
        raise argparse.ArgumentTypeError(f"{text} is not a folder; give a maps directory")
    return path


def output_file(text: str) -> Path:
    """Parse a file to write: a new file, or an existing regular file (never a device)."""
    path = _path(text)
    if path.is_dir():
        raise argparse.ArgumentTypeError(f"{text} is a folder; give a file name")
    if path.exists() and not path.is_file():
        # the file is replaced by renaming over it: a device or pipe would be destroyed
        raise argparse.ArgumentTypeError(f"{text} is not a regular file; give a file name")
    return path


def output_dir(text: str) -> Path:
    """Parse a folder to write into: a new folder, or an existing one."""
    path = _path(text)
    if path.exists() and not path.is_dir():
        raise argparse.ArgumentTypeError(f"{text} exists and is not a folder; give a folder")
    return path


def input_file(text: str) -> Path:
    """Parse a file to read: it must exist and be a regular file."""
    path = _path(text)
    if path.is_dir():
        raise argparse.ArgumentTypeError(f"{text} is a folder; give a file")
    if not path.is_file():
        raise argparse.ArgumentTypeError(f"{text}: no such file")
    return path


def input_dir(text: str) -> Path:
    """Parse a folder to read: it must exist."""
    path = _path(text)
    if not path.is_dir():
        what = "is a file; give a folder" if path.exists() else "no such folder"
        raise argparse.ArgumentTypeError(f"{text}: {what}")
    return path


def port(text: str) -> int:
    """Parse a TCP/UDP port: 0 (any free port) to 65535."""
    value = _number(text, int, "a port number")
    if not 0 <= value <= 65535:
        raise argparse.ArgumentTypeError(f"{text} must be a port in 0..65535 (0: any free port)")
    return value


def add_device_argument(parser: argparse.ArgumentParser) -> None:
    """Add ``--device`` (cpu, cuda, cuda:N, auto; default: EXANAV_DEVICE or auto)."""
    parser.add_argument(
        "--device",
        default=None,
        help="cpu, cuda, cuda:N or auto (default: $EXANAV_DEVICE, else cuda:0 if present)",
    )


#: ``--method`` choices and their help: the presets of
#: :data:`exanav.pipeline.path_following.config.METHODS` (a test keeps the two equal; importing the
#: follower here would load Warp for every ``--help``).
METHOD_HELP = {
    "thesis": "thesis: chapter 4 as written",
    "robust": "robust: chapter 4 with the changes that held up on real photos",
    "adaptive": "adaptive: robust plus a per-segment classifier trained on every frame",
}


def add_follower_arguments(parser: argparse.ArgumentParser, default_method: str) -> None:
    """Add the path follower's ``--segmenter`` and ``--method`` options."""
    parser.add_argument(
        "--segmenter",
        choices=("quickshift", "graph"),
        default=None,
        help="segmentation: quickshift (default on CUDA) or graph (default on the CPU)",
    )
    methods = tuple(METHOD_HELP)
    others = "; ".join(METHOD_HELP[m] for m in methods if m != default_method)
    parser.add_argument(
        "--method",
        choices=methods,
        default=default_method,
        help=f"{METHOD_HELP[default_method]} (default); {others}",
    )


def add_seed_argument(parser: argparse.ArgumentParser, default: int = 0) -> None:
    """Add ``--seed N`` for deterministic runs."""
    parser.add_argument(
        "--seed", type=int_in(0, 2**32 - 1), default=default, help=f"random seed ({default})"
    )


def print_json(obj: Any, stream: TextIO | None = None) -> None:
    """Print ``obj`` as one line of JSON on stdout (or ``stream``)."""
    out = stream or sys.stdout
    out.write(json.dumps(obj, separators=(",", ":"), allow_nan=False) + "\n")
    out.flush()


def progress(
    items: Iterable[T], total: int | None = None, label: str = "", stream: TextIO | None = None
) -> Iterator[T]:
    """Yield ``items`` while showing how many are done (:mod:`exanav.pipeline.progress`).

    A bar with ETA on a terminal, a plain line every 10 % or 10 s otherwise; on the
    command line's reporter (stderr; ``-q``: nothing) unless ``stream`` is given.
    """
    from exanav.pipeline.progress import Reporter, task

    unit = "items" if total else ""
    work = (Reporter(stream).open(label, total or None, unit) if stream is not None
            else task(label, total or None, unit))
    with work:
        for item in items:
            yield item
            work.advance()
