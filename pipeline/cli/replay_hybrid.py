"""``exanav replay --map NAME`` on a hybrid map: the route replayed primitive by primitive.

:func:`exanav.pipeline.cli.replay` detects the map's kind and hands hybrid maps here: landmark
replay (Algorithm 5 with the visual distance correction) across the open areas, path
following along the paths for their recorded odometric lengths
(:class:`~exanav.pipeline.hybrid.navigator.HybridNavigator`). Hand-overs show in the status line,
the ``--jsonl`` lines (``info.handover``) and the ``--overlay`` images; a primitive that
fails stops the robot and the message names it.
"""

from __future__ import annotations

import argparse
import math
import sys
from typing import Any

__all__ = ["run_hybrid_replay"]


def _status(record: Any) -> str:
    out, info = record.output, record.output.info
    inner = info.get("inner", {})
    if info.get("primitive") == "edge":
        what = (f"edge {info.get('name')} {info.get('edge_distance_m', 0.0):6.2f}/"
                f"{info.get('edge_length_m', 0.0):.2f} m")
    else:
        what = (f"node {info.get('name')} seg {inner.get('segment', 0)} d "
                f"{inner.get('distance_m', 0.0):5.2f} m matches {inner.get('matches', 0):4d}")
    return f"{out.status:<9} loop {info.get('loop', 0) + 1}  {what}  w {out.command.w:+.2f}"


def run_hybrid_replay(args: argparse.Namespace) -> int:
    """Replay the hybrid map ``args.map``; return the exit status."""
    from exanav.maps.store import MapStore
    from exanav.pipeline.cli._view import view_sinks
    from exanav.pipeline.cli.common import UsageError, print_json
    from exanav.pipeline.cli.plants import rate_hz, run_and_close
    from exanav.pipeline.cli.replay import replay_votes
    from exanav.pipeline.cli.teach import build_plant, build_sinks, make_extractor
    from exanav.pipeline.hybrid.navigator import make_hybrid_navigator
    from exanav.pipeline.hybrid.overlay import draw_hybrid_overlay
    from exanav.pipeline.landmarks.replay import ReplayConfig
    from exanav.pipeline.path_following.navigator import make_path_navigator
    from exanav.pipeline.sinks import OverlaySink

    if args.no_correction:
        raise UsageError("--no-correction replays a landmark map by odometry alone; a hybrid "
                         f"map ({args.map!r}) always corrects (drop --no-correction)")
    tmap = MapStore(args.maps_dir).load_topological(args.map)
    if args.start_right and not args.sim:
        raise UsageError("--start-right moves the simulated robot; use it with --sim WORLD")
    hz = rate_hz(args)
    extractor = make_extractor(args)
    config = ReplayConfig(
        speed_m_s=args.speed, lost_speed_m_s=min(0.5 * args.speed, 0.15),
        lost_timeout_s=args.lost_timeout, visual_distance=True,
        hfov_rad=math.radians(66.0) if args.sim else ReplayConfig().hfov_rad,
        **replay_votes(args),
    )
    plant = build_plant(args, start_right_m=args.start_right) if args.sim else build_plant(args)

    def clock() -> float:
        return plant.time_s

    nav = make_hybrid_navigator(
        tmap, extractor, config,
        make_path_navigator(args.method, device=args.device, acquire="auto"),
        loops=args.loops, clock=clock, edge_end=args.edge_end,
    )
    sinks = build_sinks(args, _status)

    def draw(record: Any) -> Any:
        return draw_hybrid_overlay(record.frame, nav, record.output)

    if args.overlay is not None:
        sinks.append(OverlaySink(args.overlay, draw, every=max(args.overlay_every, 1),
                                 prefix="hybrid"))
    sinks.extend(view_sinks(args, draw=draw, plant=plant))
    log, final_true = run_and_close(nav, plant, rate_hz=hz, max_time_s=args.max_steps / hz,
                                    sinks=sinks, meta={"map": args.map})
    summary: dict[str, Any] = {
        "map": args.map,
        "kind": "hybrid",
        "status": nav.phase if nav.phase != "run" else log.stop_reason,
        "stop_reason": log.stop_reason,
        "loops": args.loops,
        "frames": len(log),
        "handovers": nav.handovers,
        "failure": nav.failure,
    }
    if final_true is not None:
        summary["final_true_pose"] = [final_true.x, final_true.y, final_true.theta]
    if args.json:
        print_json(summary)
    else:
        print(f"replay {args.map} (hybrid): {summary['status']} after {len(log)} frames, "
              f"{len(nav.handovers)} hand-overs")
        if nav.failure:
            print(f"failure: {nav.failure}")
        if final_true is not None:
            x, y, th = summary["final_true_pose"]
            print(f"final true pose x {x:.3f} m, y {y:.3f} m, theta {math.degrees(th):.1f} deg")
    if log.stop_reason == "interrupted":
        print(f"replay interrupted after {len(log)} frames", file=sys.stderr)
        return 130
    return 0 if summary["status"] == "done" else 1
