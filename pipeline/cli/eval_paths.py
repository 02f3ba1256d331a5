"""``exanav eval-paths``: score the path follower on photographs with path masks.

DATASET holds ``images/NAME.*`` and ``masks/NAME.png`` (255 = path), and optionally
``unlabelled/`` images that get overlays only (``shared/data/paths-dev/`` is one). Prints
per-image IoU over the labelled rows, the steering sign against the sign the mask
implies, and the mean IoU; ``--json`` prints one object with ``mean_iou`` and ``frames``;
``--report DIR`` writes overlays (true path outline in red), ``report.md`` and
``report.json``.

``--cv`` cross-validates choosing a setting instead: every candidate of a grid (default:
the two presets and the robust preset with one knob moved one step each way, 18 in all;
or ``--candidates FILE`` / repeated ``--candidate NAME=JSON``) runs once over the labelled
photos, and for each source (the file-name prefix before the first ``_``, or
``--groups FILE`` lines ``NAME SOURCE``) the candidate with the best mean IoU on the
other sources is scored on it. Prints each fold's chosen candidate with its held-out
mean IoU and steering sign, the pooled cross-validated mean IoU, and the in-sample mean
IoU of the first candidate (the default) and of the one chosen on all photos;
``--json`` prints one object (``cv_mean_iou``, ``in_sample_mean_iou``, ``folds``,
``candidates``, ``chosen``...).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from exanav.pipeline.cli.common import (
    add_device_argument,
    add_follower_arguments,
    input_dir,
    input_file,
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
    parser.add_argument(
        "--report", type=output_dir, metavar="DIR", help="write overlays and tables"
    )
    cv = parser.add_argument_group("cross-validation (--cv)")
    cv.add_argument(
        "--cv",
        action="store_true",
        help="leave-one-source-out cross-validation of a grid of settings",
    )
    grid = cv.add_mutually_exclusive_group()
    grid.add_argument(
        "--candidates",
        type=input_file,
        metavar="FILE",
        help='JSON object {"NAME": {"method": "robust", "stage.field": value}, '
        "...} (default: the built-in grid)",
    )
    grid.add_argument(
        "--candidate",
        action="append",
        metavar="NAME=JSON",
        default=None,
        help="one candidate, e.g. wide='{\"path_model.roi_width_frac\": 0.3}' "
        '(repeat; --method is the preset unless it sets "method")',
    )
    cv.add_argument(
        "--groups",
        type=input_file,
        metavar="FILE",
        help="lines 'NAME SOURCE' for photos whose source is not the file-name "
        "prefix before the first _",
    )
    parser.set_defaults(func=_main)


def _check_images(dataset: Path) -> None:
    """Refuse, before the follower allocates anything, images outside the size limits."""
    from exanav.pipeline.cli._imagefiles import check_image_file

    for sub in ("images", "masks", "unlabelled"):
        folder = dataset / sub
        if folder.is_dir():
            for path in sorted(folder.iterdir()):
                if path.is_file():
                    check_image_file(path, f"image {path}")


def _main(args: argparse.Namespace) -> int:
    from exanav.pipeline.path_following import PathFollower
    from exanav.pipeline.path_following.config import method_config
    from exanav.pipeline.path_following.evaluate import evaluate_dataset

    if not args.dataset.is_dir():
        raise FileNotFoundError(f"DATASET {args.dataset}: no such folder")
    _check_images(args.dataset)
    if args.cv:
        return _main_cv(args)
    for name in ("candidates", "candidate", "groups"):
        if getattr(args, name) is not None:
            raise ValueError(f"--{name} is an option of --cv; add --cv")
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


def _parse_candidate(text: str, method: str):
    """Parse ``--candidate NAME=JSON`` (one-line ValueError naming the option)."""
    import json

    from exanav.pipeline.path_following.evaluate import Candidate

    where = f"--candidate {text!r}"
    name, sep, body = text.partition("=")
    if not sep or not name.strip():
        raise ValueError(f"{where} must be NAME=JSON, e.g. wide='{{\"path_model.coverage\": 0.2}}'")
    try:
        obj = json.loads(body)
    except json.JSONDecodeError as exc:
        raise ValueError(f"{where}: the settings are not JSON ({exc.msg})") from None
    return Candidate.from_json(name.strip(), obj, default_method=method, where=where)


def _main_cv(args: argparse.Namespace) -> int:
    from exanav.pipeline.path_following.evaluate import (
        cross_validate_paths,
        default_candidates,
        read_candidates,
        read_groups,
    )

    if args.report is not None:
        raise ValueError("--report writes one method's overlays; run it without --cv")
    if args.candidates is not None:
        candidates = read_candidates(args.candidates, default_method=args.method)
    elif args.candidate:
        candidates = [_parse_candidate(text, args.method) for text in args.candidate]
    else:
        candidates = default_candidates(args.method)
    groups = read_groups(args.groups) if args.groups is not None else None
    report = cross_validate_paths(
        candidates, args.dataset, groups=groups, segmenter=args.segmenter, device=args.device
    )
    if args.json:
        print_json(report.to_json())
    else:
        sys.stdout.write(report.table() + "\n")
    return 0
