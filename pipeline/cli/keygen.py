"""``exanav keygen FILE``: create the pre-shared key of a signed robot link.

The file holds 32 random bytes as 64 hex digits (``robot/PROTOCOL.md``, section 2.1). Give
the same file to both ends: ``exanav firmware-sim --key FILE`` (or the board's firmware)
and the driver (``--robot URL --robot-key FILE``, ``ExaBot.open(url, key=load_key(FILE))``).
"""

from __future__ import annotations

import argparse
from pathlib import Path

from exanav.pipeline.cli.common import print_json

__all__ = ["register"]


def register(sub: argparse._SubParsersAction) -> None:
    """Add the ``keygen`` subcommand."""
    parser = sub.add_parser(
        "keygen",
        help="create a key file for a signed robot link",
        description=(
            "Write a new random 32-byte link key to FILE (64 hex digits, readable by its "
            "owner only). Pass the same file to the robot (firmware-sim --key FILE) and to "
            "the driver (--robot-key FILE). An existing FILE is kept unless --force."
        ),
    )
    parser.add_argument("file", type=Path, metavar="FILE", help="where to write the key")
    parser.add_argument(
        "--force", action="store_true", help="replace FILE if it exists (its old key is lost)"
    )
    parser.set_defaults(func=_run)


def _run(args: argparse.Namespace) -> int:
    from exanav.robot.signing import new_key, write_key

    path = write_key(args.file, new_key(), overwrite=args.force)
    print_json({"key_file": str(path), "bytes": 32})
    return 0
