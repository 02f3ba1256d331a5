"""``exanav replay --map NAME``: replay a taught route (thesis 5.3.4, Algorithm 5).

The map's kind decides the navigator: a landmark map is replayed by Algorithm 5, a hybrid
map (``exanav teach --hybrid``) by the hybrid navigator of chapter 7
(:mod:`exanav.pipeline.cli.replay_hybrid`).

Plants as in ``exanav teach``: ``--sim WORLD``, or ``--camera INDEX`` / ``--video FILE``
/ ``--images DIR`` with ``--robot URL``. A status line shows the segment, distance,
matches, histogram mode and lock; ``--overlay DIR`` writes the figure 5.2 view of every
``--overlay-every`` th frame as PNG. The replayer runs in the one loop,
:func:`exanav.pipeline.runner.run`.
"""

from __future__ import annotations

import argparse
import math
import sys
from typing import Any

from exanav.pipeline.cli._view import view_sinks
from exanav.pipeline.cli.common import (
    METHOD_HELP,
    UsageError,
    finite_float,
    int_in,
    output_dir,
    positive_float,
    positive_int,
    print_json,
)
from exanav.pipeline.cli.plants import rate_hz, run_and_close
from exanav.pipeline.cli.teach import (
    add_source_arguments,
    build_plant,
    build_sinks,
    make_extractor,
)

__all__ = ["register"]


def register(sub: argparse._SubParsersAction) -> None:
    """Add the ``replay`` subcommand."""
    parser = sub.add_parser(
        "replay",
        help="replay a taught landmark route (thesis ch. 5)",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    parser.add_argument("--map", required=True, metavar="NAME", help="map to replay")
    add_source_arguments(parser)
    parser.add_argument("--loops", type=int_in(1, 10000), default=1,
                        help="traverse the route N times")
    parser.add_argument(
        "--start-right",
        type=finite_float,
        default=0.0,
        metavar="M",
        help="--sim only: start this far right of the world's start [m]",
    )
    parser.add_argument(
        "--no-correction",
        action="store_true",
        help="odometry only: turn and drive, no heading correction",
    )
    parser.add_argument(
        "--visual-distance",
        action=argparse.BooleanOptionalAction,
        default=True,
        help="correct the distance counter from landmark rows, as the experiments' replay "
             "does (default); --no-visual-distance runs Algorithm 5 alone (the thesis)",
    )
    parser.add_argument("--speed", type=positive_float, default=0.3,
                        help="forward speed [m/s] (0.3)")
    parser.add_argument(
        "--lost-timeout",
        type=positive_float,
        default=10.0,
        help="stop after this long without lock [s] (10)",
    )
    parser.add_argument(
        "--overlay",
        type=output_dir,
        default=None,
        metavar="DIR",
        help="write figure 5.2 overlays as PNG into DIR",
    )
    parser.add_argument("--overlay-every", type=positive_int, default=5, metavar="N",
                        help="write every N-th frame's overlay (5)")
    parser.add_argument("--max-steps", type=positive_int, default=100000,
                        help="safety limit on frames (100000)")
    parser.add_argument("--method", choices=tuple(METHOD_HELP), default="robust",
                        help="hybrid maps: the path follower's preset on the edges (robust)")
    parser.add_argument("--edge-end", choices=("open-area", "odometry"), default="open-area",
                        help="hybrid maps: end an edge at the open area seen near its recorded "
                             "length (open-area), or by odometry alone as the thesis does")
    parser.add_argument(
        "--protocol", choices=("grief", "thesis"), default="grief",
        help="heading estimator's matches: grief (mutual nearest neighbours, rows within "
             "100 px; default) or thesis (one-way ratio 0.8), as exanav eval-features",
    )
    parser.add_argument(
        "--voting", choices=("weighted", "matches", "knn"), default="weighted",
        help="which correspondences vote, as exanav eval-features: the matches weighted "
             "--match-weight plus every feature's --knn nearest descriptors both ways "
             "(weighted, default), the matches only (the thesis's rule with --protocol "
             "thesis) or the candidates only",
    )
    parser.add_argument("--knn", type=int_in(1, 1000), default=4, metavar="K",
                        help="candidates per feature and direction (4)")
    parser.add_argument("--match-weight", type=positive_float, default=4.0, metavar="W",
                        help="weight of a match's vote, a candidate's is 1 (4)")
    parser.add_argument("--json", action="store_true", help="print a JSON summary")
    parser.set_defaults(func=_run)


def replay_votes(args: argparse.Namespace) -> dict[str, Any]:
    """``ReplayConfig`` fields of the estimator options: ``votes`` and ``min_confidence``.

    With the matches alone voting (the thesis's rule) the thesis's lock test applies
    unchanged (``min_confidence = 0``).
    """
    from exanav.pipeline.landmarks.matching import vote_config
    from exanav.pipeline.landmarks.replay import ReplayConfig

    votes = vote_config(args.protocol, args.voting, args.knn, args.match_weight)
    floor = 0.0 if args.voting == "matches" else ReplayConfig().min_confidence
    return {"votes": votes, "min_confidence": floor}


def _replay_status(record: Any) -> str:
    out, info = record.output, record.output.info
    mode = info.get("mode_px")
    return (
        f"{out.status:<8} loop {info.get('loop', 0)} seg {info.get('segment', 0)} "
        f"d {info.get('distance_m', 0.0):6.2f}/{info.get('segment_length_m', 0.0):.2f}"
        f" m  matches {info.get('matches', 0):4d}  mode "
        f"{'   -  ' if mode is None else f'{mode:+6.1f}'} px  w {out.command.w:+.2f}"
    )


def _run(args: argparse.Namespace) -> int:
    from exanav.maps.store import MapStore
    from exanav.pipeline.landmarks.overlay import draw_overlay
    from exanav.pipeline.landmarks.replay import ReplayConfig, Replayer
    from exanav.pipeline.sinks import OverlaySink

    store = MapStore(args.maps_dir)
    if store.kind(args.map) == "hybrid":
        from exanav.pipeline.cli.replay_hybrid import run_hybrid_replay

        return run_hybrid_replay(args)
    route = store.load(args.map)
    if args.start_right and not args.sim:
        raise UsageError("--start-right moves the simulated robot; use it with --sim WORLD")
    extractor = make_extractor(args)
    if extractor.scheme != route.scheme:
        raise UsageError(
            f"map {args.map!r} was taught with --scheme {route.scheme}; replay with the same scheme"
        )
    config = ReplayConfig(
        speed_m_s=args.speed,
        lost_speed_m_s=min(0.5 * args.speed, 0.15),
        lost_timeout_s=args.lost_timeout,
        correct=not args.no_correction,
        visual_distance=args.visual_distance and not args.no_correction,
        hfov_rad=math.radians(66.0) if args.sim else ReplayConfig().hfov_rad,
        **replay_votes(args),
    )
    hz = rate_hz(args)
    sinks = build_sinks(args, _replay_status)
    plant = build_plant(args, start_right_m=args.start_right) if args.sim else build_plant(args)
    rep = Replayer(route, extractor, config, clock=lambda: plant.time_s, loops=args.loops)

    def draw(record: Any):
        status = f"{record.output.status} seg {record.output.info.get('segment', 0)}"
        return draw_overlay(record.frame, rep.last_correction, rep.last_features,
                            status=status)

    if args.overlay is not None:
        sinks.append(OverlaySink(args.overlay, draw, every=max(args.overlay_every, 1),
                                 prefix="replay"))
    sinks.extend(view_sinks(args, draw=draw, plant=plant))
    log, final_true = run_and_close(rep, plant, rate_hz=hz, max_time_s=args.max_steps / hz,
                                    sinks=sinks, meta={"map": args.map})
    statuses: dict[str, int] = {}
    for status in log.status[: len(log) - (log.status[-1:] == ["end"])]:
        statuses[status] = statuses.get(status, 0) + 1
    last = [s for s in log.status if s != "end"]
    summary = {
        "map": args.map,
        "status": last[-1] if last else "none",
        "statuses": statuses,
        "loops": args.loops,
        "correction": not args.no_correction,
        "visual_distance": args.visual_distance and not args.no_correction,
        "votes": {"protocol": args.protocol, "voting": args.voting, "knn": args.knn,
                  "match_weight": args.match_weight},
        "stop_reason": log.stop_reason,
    }
    if final_true is not None:
        summary["final_true_pose"] = [final_true.x, final_true.y, final_true.theta]
    if log.stop_reason == "interrupted":
        print(f"replay interrupted after {sum(statuses.values())} frames", file=sys.stderr)
    if args.json:
        print_json(summary)
    else:
        print(
            f"replay {args.map}: {summary['status']} after "
            f"{sum(statuses.values())} frames ({statuses})"
        )
        if "final_true_pose" in summary:
            x, y, th = summary["final_true_pose"]
            print(f"final true pose x {x:.3f} m, y {y:.3f} m, theta {math.degrees(th):.1f} deg")
    if log.stop_reason == "interrupted":
        return 130
    return 0 if summary["status"] == "done" else 1
