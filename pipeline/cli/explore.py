"""``exanav explore --map NAME``: measure a path by following it (thesis chapter 8, future work).

The path follower drives the naturally delimited path ahead by itself and stops where
it opens into an open area (the path region, seen on the ground, gets wider than 1.6
times the path's own width: :mod:`exanav.pipeline.hybrid.explore`). The edge and its odometric
length are written as a topological map whose open areas are not taught yet; teach them
with ``exanav teach --hybrid --map NAME`` (the edges' lengths are kept, so the operator
teaches only the open areas).

One map holds every path explored: ``--add`` extends the explored map ``NAME`` with the
path the robot is put down on, which must leave the open area where the map's walk ends
(``--from`` defaults to it, ``--edge`` to ``path-N``). The route then crosses that area
and follows the new edge; ``--json``'s ``edges`` lists them all.

Saving works as in ``exanav teach``: the maps directory is checked before the robot
moves, a map of the same name is replaced only with ``--overwrite`` (the old one kept as
``NAME.bak``), and a map whose save fails is written to ``./exanav-unsaved-maps`` (or a
temporary directory) instead.

Sources as in ``exanav teach``: ``--sim WORLD`` or a frame source with ``--robot URL``.
"""

from __future__ import annotations

import argparse
import math
import sys
from typing import Any

from exanav.pipeline.cli._mapsave import add_overwrite_argument, check_target, save_map
from exanav.pipeline.cli._view import add_view_arguments, path_overlay, view_sinks
from exanav.pipeline.cli.common import (
    METHOD_HELP,
    UsageError,
    add_device_argument,
    finite_float,
    positive_float,
    print_json,
)
from exanav.pipeline.cli.maps import add_maps_dir_argument
from exanav.pipeline.cli.plants import add_plant_arguments, open_plant, rate_hz, run_and_close

__all__ = ["register"]


def register(sub: argparse._SubParsersAction) -> None:
    """Add the ``explore`` subcommand."""
    parser = sub.add_parser(
        "explore",
        help="follow a path to the next open area and record it as a map edge (thesis ch. 8)",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    parser.add_argument("--map", required=True, metavar="NAME", help="name to save the map as")
    add_plant_arguments(parser)
    add_view_arguments(parser)
    parser.add_argument("--from", dest="source", default=None, metavar="NODE",
                        help="name of the open area the path leaves (start; with --add, "
                             "where the map's walk ends)")
    parser.add_argument("--to", dest="target", default="end", metavar="NODE",
                        help="name of the open area it reaches (end; the --from name for a "
                             "loop back to the same area)")
    parser.add_argument("--edge", default=None, metavar="NAME",
                        help="the edge's name (path-1; with --add, path-N for the map's Nth)")
    parser.add_argument("--add", action="store_true",
                        help="add the path to the explored map NAME instead of starting one: "
                             "put the robot on a path leaving the open area where the map's "
                             "walk ends, and the map gains that edge")
    parser.add_argument("--pose", nargs=3, type=finite_float, default=None,
                        metavar=("X", "Y", "THETA_DEG"),
                        help="--sim only: start here [m, m, deg] instead of the world's start "
                             "(on the path, facing along it)")
    parser.add_argument("--method", choices=tuple(METHOD_HELP), default="robust",
                        help="path follower preset (robust)")
    parser.add_argument("--max-time", type=positive_float, default=1200.0, metavar="S",
                        help="give up after this long [s] (1200)")
    add_overwrite_argument(parser, "--force")
    add_maps_dir_argument(parser)
    add_device_argument(parser)
    parser.add_argument("--json", action="store_true", help="print a JSON summary")
    parser.set_defaults(func=_run)


def _start(args: argparse.Namespace) -> dict:
    """Return ``open_plant``'s start option for ``--pose`` (checked), or nothing."""
    if args.pose is None:
        return {}
    if not args.sim:
        raise UsageError("--pose puts the simulated robot down; use it with --sim WORLD")
    x, y, theta = args.pose
    from exanav.robot.types import Pose2D

    return {"start": Pose2D(x, y, math.radians(theta))}


def _base_map(store: Any, args: argparse.Namespace) -> Any:
    """With ``--add``, load the explored map to extend and fill in ``--from``/``--edge``.

    Without it, the defaults are ``start`` and ``path-1``. Raises UsageError when the
    map to extend is missing, is not a hybrid map, or cannot take the edge.
    """
    if not args.add:
        args.source = args.source or "start"
        args.edge = args.edge or "path-1"
        return None
    if args.map not in store.names() or store.kind(args.map) != "hybrid":
        raise UsageError(f"--add: no explored map {args.map!r} in {store.root}; explore its "
                         "first path without --add")
    base = store.load_topological(args.map)
    args.source = args.source or base.end
    args.edge = args.edge or f"path-{len(base.edges) + 1}"
    if args.source != base.end:
        raise UsageError(f"--from {args.source}: map {args.map!r}'s walk ends at open area "
                         f"{base.end!r}; put the robot on a path leaving it and pass --from "
                         f"{base.end} (or drop --from)")
    if args.edge in base.edges:
        raise UsageError(f"--edge {args.edge}: map {args.map!r} already has that edge; "
                         "name the new path otherwise")
    return base


def _run(args: argparse.Namespace) -> int:
    from exanav.maps.names import check_name
    from exanav.maps.store import MapStore
    from exanav.pipeline.cli._recording import recorder_sinks
    from exanav.pipeline.hybrid.explore import Explorer
    from exanav.pipeline.path_following.navigator import make_path_navigator
    from exanav.pipeline.sinks import ProgressSink

    store = MapStore(args.maps_dir)
    base = _base_map(store, args)
    check_target(store, args.map, overwrite=args.overwrite, completing=base is not None)
    for flag, name in (("--from", args.source), ("--to", args.target), ("--edge", args.edge)):
        check_name(name, f"{flag} name")
    rate = rate_hz(args)
    plant = open_plant(args, **_start(args))
    nav = make_path_navigator(args.method, device=args.device, acquire="auto")
    explorer = Explorer(nav, source=args.source, target=args.target, edge=args.edge)
    sinks = [ProgressSink(), *recorder_sinks(args),
             *view_sinks(args, draw=path_overlay(nav), plant=plant)]
    log, _ = run_and_close(explorer, plant, rate_hz=rate, max_time_s=args.max_time, sinks=sinks)
    if explorer.length_m is None or explorer.phase != "done":
        why = explorer.failure or f"no open area reached ({log.stop_reason})"
        print(f"exanav explore: nothing saved: {why}", file=sys.stderr)
        return 1
    tmap = explorer.result(args.map, base.scheme if base else "star-brief", base=base)
    saved = save_map(store, args.map, lambda s, name: s.save_topological(name, tmap),
                     what="hybrid map")
    path = saved.path
    summary = {
        "map": args.map,
        "edges": [{"from": e.source, "to": e.target, "length_m": round(e.length_m, 3)}
                  for e in tmap.edges.values()],
        "distance_m": round(explorer.distance_m, 3),
        "path": str(path),
        "backup": saved.backup,
        "untaught": sorted(n for n, node in tmap.nodes.items() if node.landmarks is None),
    }
    if args.json:
        print_json(summary)
    else:
        for e in summary["edges"]:
            print(f"explored {args.edge}: {e['from']} -> {e['to']}, {e['length_m']:.2f} m")
        if saved.note:
            print(f"explore: {saved.note}")
        print(f"saved map {args.map} -> {path}; teach its open areas with "
              f"'exanav teach --hybrid --map {args.map}'")
    return 0
