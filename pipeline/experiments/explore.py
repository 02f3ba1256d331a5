"""Exploration measured (thesis chapter 8, future work): explored edge lengths vs the world's.

For each path of a set of worlds, the robot is put down on the path's centre line just
outside the open area it leaves, facing along it, and :class:`~exanav.pipeline.hybrid.Explorer`
follows the path by itself until it sees the path open into the next open area. The
explored length (odometric, plus the distance to where the area begins) is compared with
the world's: the centre line's arc length from the start to where it enters an area
surface (a plaza). Each run has its own odometry error draw.

``exanav experiment explore [--seed N] [--json]`` prints::

    {"experiment": "explore", "edges": [{"world": W, "path": P, "world_length_m": L,
      "length_m": l, "error_percent": e, "status": s}, ...], "max_abs_error_percent": m}
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import cv2
import numpy as np

from exanav.pipeline.experiments import Experiment
from exanav.pipeline.experiments.follow import path_line
from exanav.pipeline.experiments.params import Parameter, parser_for
from exanav.pipeline.path_following.crossing import CROSSING, CrossingConfig

__all__ = ["CASES", "ExploreCase", "area_entry_m", "explore_case", "run_explore"]


@dataclass(frozen=True)
class ExploreCase:
    """One path to explore: the world and the path surface, driven in its points' order."""

    world: str
    path: str


#: The paths between open areas of the bundled worlds.
CASES = (
    ExploreCase("plaza", "loop path"),
    ExploreCase("campus", "main path"),
    ExploreCase("campus", "south path"),
    ExploreCase("campus", "north path"),
)


def _inside_area(world: Any, x: float, y: float) -> bool:
    for s in world.spec.surfaces:
        if s.kind == "area":
            poly = np.asarray(s.points, np.float32).reshape(-1, 1, 2)
            if cv2.pointPolygonTest(poly, (float(x), float(y)), False) >= 0:
                return True
    return False


def area_entry_m(world: Any, line: Any, step_m: float = 0.02) -> tuple[float, float]:
    """Return where the centre line leaves its first open area and next enters one.

    Returns
    -------
    (float, float)
        ``(s_start, s_end)`` [m] along the line; ``s_end`` is the line's end when it
        enters no area.
    """
    s_values = np.arange(0.0, line.length_m, step_m)
    poses = [line.pose_at(float(s)) for s in s_values]
    inside = np.array([_inside_area(world, p.x, p.y) for p in poses])
    k = int(np.argmax(~inside)) if inside[0] else 0
    rest = np.flatnonzero(inside[k:])
    end = float(s_values[k + rest[0]]) if rest.size else line.length_m
    return float(s_values[k]), end


def run_explore(seed: int = 0, device: str | None = None, **options: Any) -> dict[str, Any]:
    """Explore every case's path and compare the lengths (``exanav experiment explore``).

    Options: ``start_margin_m`` (start this far past the area's edge, default 0.5),
    ``rate_hz`` (5), ``cases`` (comma-separated ``world:path`` names).
    """
    from exanav.pipeline.progress import task

    margin = float(options.pop("start_margin_m", 0.5))
    rate = float(options.pop("rate_hz", 5.0))
    names = options.pop("cases", None)
    if options:
        raise ValueError(f"unknown option(s) {sorted(options)}; use start_margin_m, rate_hz, "
                         "cases")
    if not (math.isfinite(margin) and margin >= 0) or not (math.isfinite(rate) and rate > 0):
        raise ValueError(f"start_margin_m={margin} must be >= 0 and rate_hz={rate} > 0")
    cases = list(CASES)
    if names:
        wanted = [n for n in str(names).split(",") if n]
        known = {f"{c.world}:{c.path}": c for c in CASES}
        missing = [n for n in wanted if n not in known]
        if missing:
            raise ValueError(f"cases={missing} unknown; choose from {', '.join(known)}")
        cases = [known[n] for n in wanted]
    edges = []
    with task("experiment explore", total=len(cases), unit="paths"):  # a run per path
        for case in cases:
            # the case's index in CASES picks its run's seed, so that a run of some cases
            # gives the same edges as the full run
            edges.append(explore_case(case, CASES.index(case), seed=seed, margin=margin,
                                      rate=rate, device=device))
    errors = [abs(e["error_percent"]) for e in edges if e["error_percent"] is not None]
    return {"experiment": "explore", "seed": seed, "edges": edges,
            "max_abs_error_percent": max(errors) if errors else None}


def explore_case(case: ExploreCase, k: int, *, seed: int, margin: float = 0.5,
                 rate: float = 5.0, device: str | None = None,
                 crossing: CrossingConfig | None = CROSSING,
                 sinks: tuple = ()) -> dict[str, Any]:
    """Explore one case's path from ``margin`` past the area's edge; return its entry.

    ``k`` is the case's index in :data:`CASES` (it picks the run's seed);
    ``crossing`` is the path navigator's crossing hold (None: none); ``sinks`` are run
    beside the progress line.
    """
    from exanav.pipeline.hybrid.explore import Explorer
    from exanav.pipeline.path_following.navigator import make_path_navigator
    from exanav.pipeline.runner import run
    from exanav.pipeline.sinks import ProgressSink
    from exanav.robot.sim import Simulation
    from exanav.robot.sim.world import build_world

    world = build_world(case.world)
    line = path_line(world, case.path)
    s0, s1 = area_entry_m(world, line)
    start = line.pose_at(min(s0 + margin, s1))
    sim = Simulation(world, seed=1000 * seed + 10 + k, device=device, start=start)
    explorer = Explorer(make_path_navigator("robust", device=device, crossing=crossing),
                        edge=case.path)
    progress = ProgressSink(lambda _r: f"{case.world}:{case.path} {explorer.phase}",
                            label=f"{case.world}:{case.path}")
    log = run(explorer, sim, rate_hz=rate, max_time_s=4.0 * (s1 - s0) / 0.2 + 60.0,
              sinks=[progress, *sinks])
    truth = s1 - (s0 + margin)
    length = explorer.length_m
    return {
        "world": case.world, "path": case.path, "world_length_m": round(truth, 3),
        "length_m": None if length is None else round(length, 3),
        "error_percent": None if length is None else round(100 * (length - truth) / truth, 2),
        "status": explorer.phase, "stop_reason": log.stop_reason,
        "failure": explorer.failure,
    }


def _table(result: dict[str, Any]) -> str:
    lines = [f"explore: seed {result['seed']}",
             f"  {'world':<8} {'path':<12} {'world m':>8} {'explored m':>10} {'error %':>8}"
             "  status"]
    for e in result["edges"]:
        got = "-" if e["length_m"] is None else f"{e['length_m']:.2f}"
        err = "-" if e["error_percent"] is None else f"{e['error_percent']:+.2f}"
        lines.append(f"  {e['world']:<8} {e['path']:<12} {e['world_length_m']:>8.2f} "
                     f"{got:>10} {err:>8}  {e['status']}")
    return "\n".join(lines)


EXPERIMENTS = {
    "explore": Experiment(
        "explore", "explore each path to the next open area; lengths vs the world's (ch. 8)",
        run_explore, _table,
        (Parameter("start_margin_m", *parser_for(float)), Parameter("rate_hz", *parser_for(float)),
         Parameter("cases", *parser_for(str))),
    ),
}
