"""``exanav eval-features DATASET``: the chapter 6 feature study on a seasonal dataset.

``exanav eval-features DATASET [--features star-brief,orb,sift,brisk,fast-brief]
[--counts 100,200,400,800,1000,1600] [--method histogram|epipolar|both] [--workers N]
[--scheduler ADDRESS] [--px-per-degree 35] [--protocol grief|thesis] [--margin E]
[--star MAX,LP,LB,NMS] [--pairs ordered|unordered] [--grey decoder|bgr2gray]
[--voting weighted|matches|knn] [--knn K[,K...]] [--match-weight W[,W...]] [--cv]
[--json] [--report DIR]``

The defaults score the replayer's heading estimator
(:data:`exanav.pipeline.landmarks.matching.PRODUCT_VOTES`: GRIEF's mutual matches weighted 4
plus every feature's 4 nearest descriptors both ways); ``--protocol thesis --voting
matches`` is the thesis's rule. Several values of ``--knn`` / ``--match-weight`` form a
grid (``--cv``: the grid that chose the defaults): the candidate is chosen
leave-one-place-out and the JSON rows carry ``"lopo"`` beside the in-sample figures.

Also callable from Python as :func:`eval_features`, which returns the ``--json`` object.
"""

from __future__ import annotations

import argparse
import logging
import math
import os
from collections.abc import Sequence
from typing import Any

from exanav.pipeline.cli.common import (
    add_device_argument,
    add_seed_argument,
    float_in,
    input_dir,
    int_in,
    nonnegative_int,
    output_dir,
    positive_float,
    print_json,
    progress,
)

__all__ = ["eval_features", "register", "run_eval"]

_log = logging.getLogger(__name__)

DEFAULT_FEATURES = ("star-brief", "orb", "sift", "brisk", "fast-brief")
DEFAULT_COUNTS = (100, 200, 400, 800, 1000, 1600)
_METHODS = {
    "histogram": ("histogram",),
    "epipolar": ("epipolar",),
    "both": ("histogram", "epipolar"),
}


def eval_features(dataset: str | os.PathLike[str], **options: Any) -> dict[str, Any]:
    """Run the feature study and return the ``--json`` object.

    ``options`` are those of :func:`run_eval` (features, counts, method, workers,
    scheduler, px_per_degree, report, protocol, margin, hfov_deg, star, pairs, grey,
    voting, knn, match_weight, device, seed, show_progress).
    """
    return run_eval(dataset, **options)[1]


def run_eval(
    dataset: str | os.PathLike[str],
    *,
    features: Sequence[str] = DEFAULT_FEATURES,
    counts: Sequence[int] = DEFAULT_COUNTS,
    method: str = "histogram",
    workers: int = 1,
    scheduler: Any = None,
    px_per_degree: float = 35.0,
    report: str | os.PathLike[str] | None = None,
    protocol: str = "grief",
    margin: int | None = 2,
    hfov_deg: float | None = None,
    star: Sequence[int] = (45, 10, 8, 5),
    pairs: str = "ordered",
    grey: str = "decoder",
    voting: str = "weighted",
    knn: int | Sequence[int] = 4,
    match_weight: float | Sequence[float] = 4.0,
    device: str | None = None,
    seed: int = 0,
    show_progress: bool = False,
) -> tuple[Any, dict[str, Any]]:
    """Run the feature study; return the StudyResult and the ``--json`` object.

    Parameters
    ----------
    dataset : path
        A 5x12 (``images/``, ``ground_truth/angles.txt``) or GRIEF (``season_XX/``)
        dataset directory.
    features : sequence of str
        Schemes to evaluate.
    counts : sequence of int
        Features per image.
    method : {"histogram", "epipolar", "both"}
    workers : int
        Local processes.
    scheduler : str or dask.distributed.Client or None
        A Dask scheduler address instead of local processes.
    px_per_degree : float
        Pixels per degree (2-degree criterion and derived focal length).
    report : path or None
        Write CSV, PNG and ``summary.md`` there.
    protocol : {"grief", "thesis"}
        Matching preset (see :data:`exanav.pipeline.evaluation.study.PROTOCOLS`); ``"grief"``
        (mutual matches, rows within 100 px) is the replayer's.
    margin : int or None
        ``e`` of histogram voting; None: no failure outcome (GRIEF).
    hfov_deg : float or None
        Horizontal field of view for the epipolar intrinsics (None: from px_per_degree).
    star : sequence of 4 int
        STAR ``max_size, line_threshold_projected, line_threshold_binarized,
        suppress_nonmax_size`` (45, 10, 8, 5: OpenCV's and GRIEF's).
    pairs : {"ordered", "unordered"}
        Every ordered pair (660 on the 5x12 set) or a < b only (GRIEF, 330).
    grey : {"decoder", "bgr2gray"}
        Grey from the image decoder, or OpenCV's BGR->grey of the colour image.
    voting : {"weighted", "matches", "knn"}
        Histogram votes (:mod:`exanav.pipeline.evaluation.voting`): the protocol's matches
        weighted ``match_weight`` plus every feature's ``knn`` nearest descriptors both
        ways (``"weighted"``, the replayer's), the matches only (thesis, GRIEF), or the
        candidates only.
    knn : int or sequence of int
        ``k`` of ``"knn"`` / ``"weighted"`` voting (4). Several: a grid.
    match_weight : float or sequence of float
        Weight of a match in ``"weighted"`` voting (4). Several: a grid.
    device : str or None
        Warp device for binary matching (None: OpenCV's matcher).
    seed : int
        RANSAC seed.
    show_progress : bool
        Draw a progress bar on stderr.

    Returns
    -------
    result : exanav.pipeline.evaluation.study.StudyResult
    json : dict
        ``{"dataset", "config", "results": [...], "wall_s"}`` plus ``"report"`` (the
        written files) when ``report`` is given. Each result has ``features``, ``method``,
        ``n_features``, ``pairs``, ``correct``, ``incorrect``, ``failure`` (fractions at
        35 px), ``error_rate_20px``, ``error_rate_35px``, ``extract_ms`` and more; with
        a grid also ``estimator`` (the candidate chosen on all places) and ``lopo``
        (:meth:`exanav.pipeline.evaluation.study.StudyResult.summary`).
    """
    from exanav.pipeline.evaluation.datasets import load_dataset
    from exanav.pipeline.evaluation.study import PROTOCOLS, StudyConfig, run_study

    if method not in _METHODS:
        raise ValueError(f"method={method!r} is unknown; use histogram, epipolar or both")
    if protocol not in PROTOCOLS:
        raise ValueError(f"protocol={protocol!r} is unknown; use {' or '.join(PROTOCOLS)}")
    ks = [int(k) for k in (knn if isinstance(knn, Sequence) else [knn])]
    weights = match_weight if isinstance(match_weight, Sequence) else [match_weight]
    ws = [float(w) for w in weights]
    if not ks or not ws:
        raise ValueError("knn and match_weight need at least one value each, e.g. 4")
    if voting == "knn":
        ws = ws[:1]
    grid = tuple((k, w) for k in ks for w in ws) if len(ks) * len(ws) > 1 else ()
    config = StudyConfig(
        features=tuple(features),
        counts=tuple(int(c) for c in counts),
        methods=_METHODS[method],
        px_per_degree=float(px_per_degree),
        hfov_deg=hfov_deg,
        margin=None if margin is None else int(margin),
        star=tuple(int(v) for v in star),  # type: ignore[arg-type]
        pairs=pairs,
        grey=grey,
        voting=voting,
        knn=ks[0],
        match_weight=ws[0],
        grid=grid,
        device=device,
        seed=int(seed),
        **PROTOCOLS[protocol],
    )
    data = load_dataset(dataset)
    _check_images(data)

    def bar(stream: Any, total: int) -> Any:
        return progress(stream, total=total, label="eval-features")

    result = run_study(
        data,
        config,
        workers=workers,
        scheduler=scheduler,
        progress=bar if show_progress else None,
    )
    out = result.to_json()
    out["config"]["protocol"] = protocol
    if report is not None:
        from exanav.pipeline.evaluation.report import write_report

        paths = write_report(result, report)
        out["report"] = {k: str(v) for k, v in paths.items()}
    return result, out


def _check_images(data: Any) -> None:
    """Refuse, before the study allocates anything, images outside the size limits."""
    from exanav.pipeline.cli._imagefiles import check_image_file

    for place in data.images:
        for ref in place:
            check_image_file(ref.path, f"image {ref.path}")


def _csv_list(text: str) -> list[str]:
    items = [t.strip() for t in text.split(",") if t.strip()]
    if not items:
        raise argparse.ArgumentTypeError(f"{text!r} is empty; give a comma-separated list")
    return items


def _ints(text: str, high: int, example: str) -> list[int]:
    """Comma-separated integers, each 1..``high``."""
    one = int_in(1, high)
    try:
        return [one(t) for t in _csv_list(text)]
    except argparse.ArgumentTypeError:
        raise argparse.ArgumentTypeError(
            f"{text!r} must be comma-separated integers from 1 to {high}, e.g. {example}"
        ) from None


def _int_list(text: str) -> list[int]:
    """Comma-separated integers, each 1..100000."""
    return _ints(text, 100000, "1000,1600")


def _star(text: str) -> list[int]:
    """STAR's four integers MAX,LP,LB,NMS."""
    values = _int_list(text)
    if len(values) != 4:
        raise argparse.ArgumentTypeError(f"{text!r} must be 4 integers MAX,LP,LB,NMS "
                                         "(e.g. 45,10,8,5)")
    return values


def _knn_list(text: str) -> list[int]:
    """Comma-separated neighbour counts, each 1..1000."""
    values = _ints(text, 1000, "4 or 2,4,6")
    if len(set(values)) != len(values):
        raise argparse.ArgumentTypeError(f"{text!r} repeats a value; list each k once")
    return values


def _weight_list(text: str) -> list[float]:
    """Comma-separated match weights, each a finite number >= 0."""
    values = []
    for t in _csv_list(text):
        try:
            v = float(t)
        except ValueError:
            v = math.nan
        if not (math.isfinite(v) and v >= 0):
            raise argparse.ArgumentTypeError(
                f"{text!r} must be comma-separated numbers >= 0, e.g. 4 or 0,2,4,8"
            )
        values.append(v)
    if len(set(values)) != len(values):
        raise argparse.ArgumentTypeError(f"{text!r} repeats a value; list each weight once")
    return values


def _margin(text: str) -> int | None:
    if text.strip().lower() == "none":
        return None
    try:
        return nonnegative_int(text)
    except argparse.ArgumentTypeError:
        raise argparse.ArgumentTypeError(
            f"{text!r} must be an integer e >= 0 (e.g. 2) or 'none'"
        ) from None


def register(sub: argparse._SubParsersAction) -> None:
    """Add the ``eval-features`` subcommand."""
    parser = sub.add_parser(
        "eval-features",
        help="heading success of feature schemes on a seasonal dataset (thesis ch. 6)",
        description=(
            "Evaluate feature schemes for long-term navigation: every ordered image pair "
            "of each place gets a heading by histogram voting and/or epipolar geometry, "
            "judged Correct/Incorrect/Failure at 20 px, 35 px and 2 degrees."
        ),
    )
    parser.add_argument("dataset", type=input_dir,
                        help="dataset directory (5x12 or GRIEF season_XX layout)")
    parser.add_argument(
        "--features",
        type=_csv_list,
        default=list(DEFAULT_FEATURES),
        help=f"schemes, comma-separated ({','.join(DEFAULT_FEATURES)}); SURF is not in the "
        f"OpenCV pip wheels",
    )
    parser.add_argument(
        "--counts",
        type=_int_list,
        default=list(DEFAULT_COUNTS),
        help=f"features per image, comma-separated ({','.join(map(str, DEFAULT_COUNTS))})",
    )
    parser.add_argument(
        "--method", choices=sorted(_METHODS), default="histogram",
        help="heading from the matches: histogram (voting, 6.10.3; default), epipolar "
        "(RANSAC essential matrix, 6.10.2) or both",
    )
    parser.add_argument("--workers", type=int_in(1, 1024), default=1, help="local processes (1)")
    parser.add_argument(
        "--scheduler", default=None, metavar="ADDRESS", help="Dask scheduler address"
    )
    parser.add_argument(
        "--px-per-degree", type=positive_float, default=35.0,
        help="pixels per degree of yaw (35)"
    )
    parser.add_argument(
        "--protocol",
        choices=("grief", "thesis"),
        default="grief",
        help="matching: grief (mutual nearest neighbours, rows within 100 px; the "
        "replayer's, default) or thesis (one-way ratio 0.8)",
    )
    parser.add_argument(
        "--margin",
        type=_margin,
        default=2,
        help="histogram voting e (2); 'none': no failure outcome, as GRIEF",
    )
    parser.add_argument(
        "--hfov-deg",
        type=float_in(1.0, 179.0, "degrees"),
        default=None,
        help="horizontal FOV for the derived epipolar intrinsics (default: from px/deg)",
    )
    parser.add_argument(
        "--star",
        type=_star,
        default=[45, 10, 8, 5],
        metavar="MAX,LP,LB,NMS",
        help="STAR max size, line thresholds (projected, binarized), non-max size "
        "(45,10,8,5: OpenCV's and GRIEF's)",
    )
    parser.add_argument(
        "--pairs",
        choices=("ordered", "unordered"),
        default="ordered",
        help="every ordered pair, or a<b only as GRIEF (ordered)",
    )
    parser.add_argument(
        "--grey",
        choices=("decoder", "bgr2gray"),
        default="decoder",
        help="grey image from the file decoder or OpenCV's BGR->grey (decoder)",
    )
    parser.add_argument(
        "--voting",
        choices=("weighted", "matches", "knn"),
        default="weighted",
        help="histogram votes: the protocol's matches weighted --match-weight plus every "
        "feature's --knn nearest descriptors both ways (weighted: the replayer's, "
        "default), the matches only (thesis, GRIEF) or the candidates only (knn)",
    )
    parser.add_argument(
        "--knn",
        type=_knn_list,
        default=[4],
        metavar="K[,K...]",
        help="neighbours per feature for --voting weighted/knn (4); several: chosen "
        "leave-one-place-out, reported as 'lopo'",
    )
    parser.add_argument(
        "--cv",
        action="store_true",
        help="choose k and the match weight leave-one-place-out from the grid that chose "
        "the defaults (k 1,2,4,6,8 x weight 0,1,2,4,8,16; --knn/--match-weight lists "
        "with several values replace their part), reported as 'lopo'",
    )
    parser.add_argument(
        "--match-weight",
        type=_weight_list,
        default=[4.0],
        metavar="W[,W...]",
        help="weight of a match's vote for --voting weighted (4; a candidate's is 1); "
        "several: chosen leave-one-place-out",
    )
    add_device_argument(parser)
    add_seed_argument(parser)
    parser.add_argument("--json", action="store_true", help="print one JSON object")
    parser.add_argument("--report", type=output_dir, default=None, metavar="DIR",
                        help="write CSV/PNG/Markdown")
    parser.set_defaults(func=_run)


def _run(args: argparse.Namespace) -> int:
    from exanav.pipeline.evaluation.voting import CV_KNN, CV_MATCH_WEIGHTS

    result, out = run_eval(
        args.dataset,
        features=args.features,
        counts=args.counts,
        method=args.method,
        workers=args.workers,
        scheduler=args.scheduler,
        px_per_degree=args.px_per_degree,
        report=args.report,
        protocol=args.protocol,
        margin=args.margin,
        hfov_deg=args.hfov_deg,
        star=args.star,
        pairs=args.pairs,
        grey=args.grey,
        voting=args.voting,
        knn=args.knn if not args.cv or len(args.knn) > 1 else list(CV_KNN),
        match_weight=(
            args.match_weight
            if not args.cv or len(args.match_weight) > 1
            else list(CV_MATCH_WEIGHTS)
        ),
        device=args.device,
        seed=args.seed,
        show_progress=True,
    )
    if args.json:
        print_json(out)
        return 0
    from exanav.pipeline.evaluation.report import SURF_NOTE, format_summary_table

    print(format_summary_table(result))
    print(SURF_NOTE)
    if args.report:
        print(f"report: {out['report']['summary_md']}")
    return 0
