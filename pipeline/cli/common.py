"""Helpers shared by the subcommands: common options, progress, JSON output."""

from __future__ import annotations

import argparse
import json
import sys
import time
from collections.abc import Iterable, Iterator
from typing import Any, TextIO, TypeVar

__all__ = [
    "add_device_argument",
    "add_follower_arguments",
    "add_seed_argument",
    "print_json",
    "progress",
]

T = TypeVar("T")


def add_device_argument(parser: argparse.ArgumentParser) -> None:
    """Add ``--device`` (cpu, cuda, cuda:N, auto; default: EXANAV_DEVICE or auto)."""
    parser.add_argument(
        "--device",
        default=None,
        help="cpu, cuda, cuda:N or auto (default: $EXANAV_DEVICE, else cuda:0 if present)",
    )


def add_follower_arguments(parser: argparse.ArgumentParser, default_method: str) -> None:
    """Add the path follower's ``--segmenter`` and ``--method`` options."""
    parser.add_argument(
        "--segmenter",
        choices=("quickshift", "graph"),
        default=None,
        help="segmentation: quickshift (default on CUDA) or graph (default on the CPU)",
    )
    other = "robust" if default_method == "thesis" else "thesis"
    text = {
        "thesis": "thesis: chapter 4 as written",
        "robust": "robust: chapter 4 with the changes that held up on real photos",
    }
    parser.add_argument(
        "--method",
        choices=("thesis", "robust"),
        default=default_method,
        help=f"{text[default_method]} (default); {text[other]}",
    )


def add_seed_argument(parser: argparse.ArgumentParser, default: int = 0) -> None:
    """Add ``--seed N`` for deterministic runs."""
    parser.add_argument("--seed", type=int, default=default, help=f"random seed ({default})")


def print_json(obj: Any, stream: TextIO | None = None) -> None:
    """Print ``obj`` as one line of JSON on stdout (or ``stream``)."""
    out = stream or sys.stdout
    out.write(json.dumps(obj, separators=(",", ":"), allow_nan=False) + "\n")
    out.flush()


def progress(
    items: Iterable[T], total: int | None = None, label: str = "", stream: TextIO | None = None
) -> Iterator[T]:
    """Yield ``items`` while drawing a progress bar on stderr (only on a terminal).

    On a non-interactive stderr it prints a line every 10 % instead, so logs stay short.
    """
    out = stream or sys.stderr
    tty = out.isatty()
    start = time.monotonic()
    last_decile = -1
    n = 0
    for n, item in enumerate(items, start=1):
        yield item
        elapsed = time.monotonic() - start
        if total:
            frac = min(n / total, 1.0)
            if tty:
                bar = "#" * int(30 * frac)
                out.write(f"\r{label} [{bar:<30}] {n}/{total} {elapsed:6.1f}s")
                out.flush()
            elif int(frac * 10) > last_decile:
                last_decile = int(frac * 10)
                out.write(f"{label} {n}/{total} ({100 * frac:.0f} %) {elapsed:.1f}s\n")
        elif tty:
            out.write(f"\r{label} {n} {elapsed:6.1f}s")
            out.flush()
    if tty and n:
        out.write("\n")
