"""``exanav eval-paths``: score the path follower on photographs with path masks.

DATASET holds ``images/NAME.*`` and ``masks/NAME.png`` (255 = path), and optionally
``unlabelled/`` images that get overlays only (``shared/data/paths-dev/`` is one). Prints
per-image IoU over the labelled rows, the steering sign against the sign the mask
implies, and the mean IoU; ``--json`` prints one object with ``mean_iou`` and ``frames``;
``--report DIR`` writes overlays (true path outline in red), ``report.md`` and
``report.json``.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from pipeline.cli.common import (
    add_device_argument,
    add_follower_arguments,
    input_dir,
    output_dir,
    print_json,
)

__all__ = ["register"]


def register(sub: argparse._SubParsersAction) -> None:
    """Add the ``eval-paths`` subcommand."""
    parser = sub.add_parser(
        "eval-paths",
        help="score path detection on photographs with masks (IoU, steering sign)",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    parser.add_argument("dataset", type=input_dir, metavar="DATASET", help="dataset folder")
    add_follower_arguments(parser, default_method="robust")
    add_device_argument(parser)
    parser.add_argument("--json", action="store_true", help="print one JSON object")
    parser.add_argument("--report", type=output_dir, metavar="DIR",
                        help="write overlays and tables")
    parser.set_defaults(func=_main)


def _check_images(dataset: Path) -> None:
    """Refuse, before the follower allocates anything, images outside the size limits."""
    from pipeline.cli._imagefiles import check_image_file

    for sub in ("images", "masks", "unlabelled"):
        folder = dataset / sub
        if folder.is_dir():
            for path in sorted(folder.iterdir()):
                if path.is_file():
                    check_image_file(path, f"image {path}")


def _main(args: argparse.Namespace) -> int:
    from pipeline.path_following import PathFollower
    from pipeline.path_following.config import method_config
    from pipeline.path_following.evaluate import evaluate_dataset

    if not args.dataset.is_dir():
        raise FileNotFoundError(f"DATASET {args.dataset}: no such folder")
    _check_images(args.dataset)
    config = method_config(args.method, segmenter=args.segmenter or "auto")
    follower = PathFollower(config, device=args.device)
    report = evaluate_dataset(follower, args.dataset, report_dir=args.report, method=args.method)
    if args.json:
        print_json(report.to_json())
    else:
        sys.stdout.write(
            f"{args.method} method, {follower.segmenter} on {follower.device}\n{report.table()}\n"
        )
    return 0
