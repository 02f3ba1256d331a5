"""Where the crossing hold would start, read offline from explore runs made without it.

Run: ``python -m bench.crossing_offline [--seed 0] [--chroma 0.05,0.06,0.08] [--json F]``.
For every path of ``exanav experiment explore`` (the same starts and seeds) the robot
explores with the hold off (``crossing=None``), and every frame's chromaticity profile
along the robot's axis is kept with the odometric heading; then, for each
``max_chroma``, the hold's own test
(:class:`~exanav.pipeline.path_following.crossing.CrossingHold`, the default settings
otherwise) is replayed over those frames, learning the path's colour and headings from the
frames followed as the navigator does, and the distances where it would start are printed.
docs/FOLLOW.md says how ``max_chroma`` was chosen from this (on the plaza world only).
"""

from __future__ import annotations

import argparse
import json
from dataclasses import replace
from typing import Any

import numpy as np

from exanav.pipeline.experiments.explore import CASES, explore_case
from exanav.pipeline.path_following.acquisition import GroundCamera
from exanav.pipeline.path_following.crossing import (
    CROSSING,
    CrossingHold,
    ground_bins,
    surface_chroma,
)


def profiles(case: Any, k: int, seed: int) -> tuple[list[tuple[float, float, np.ndarray]],
                                                   dict[str, Any]]:
    """Explore one case with the hold off; return (distance, heading, profile) per frame."""
    rows: list[tuple[float, float, np.ndarray]] = []
    bins: dict[tuple[int, int], list[np.ndarray]] = {}
    camera = GroundCamera()  # the ExaBot's, as the explorer's navigator has it

    class Keep:
        def on_step(self, record: Any) -> None:
            if record.output.status not in ("ok", "arriving") or not record.frame.size:
                return
            h, w = record.frame.shape[:2]
            if (w, h) not in bins:
                bins[(w, h)] = ground_bins(camera, w, h, CROSSING)
            rows.append((record.output.info["distance_m"], record.odometry.theta,
                         surface_chroma(record.frame, bins[(w, h)])))

        def close(self) -> None:
            pass

    entry = explore_case(case, k, seed=seed, crossing=None, sinks=(Keep(),))
    return rows, entry


def starts(rows: list[tuple[float, float, np.ndarray]], max_chroma: float) -> list[float]:
    """Distances [m] at which the hold would start over the recorded frames."""
    hold = CrossingHold(GroundCamera(), replace(CROSSING, max_chroma=max_chroma))
    fired = []
    for distance, heading, chroma in rows:
        if hold.crossing_ahead(chroma) is not None:
            fired.append(round(distance, 2))
        else:
            hold.learn(chroma, heading, 0.0)
    return fired


def main() -> None:
    """Command-line entry point."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--chroma", default="0.05,0.06,0.08", help="max_chroma values")
    parser.add_argument("--json", default=None, help="write the result here")
    args = parser.parse_args()
    values = [float(v) for v in args.chroma.split(",")]
    out: dict[str, Any] = {"seed": args.seed, "cases": []}
    for k, case in enumerate(CASES):
        rows, explored = profiles(case, k, args.seed)
        entry = {"world": case.world, "path": case.path, "frames": len(rows),
                 "explored_m": explored["length_m"],
                 "starts": {str(v): starts(rows, v) for v in values}}
        out["cases"].append(entry)
        for v in values:
            fired = entry["starts"][str(v)]
            print(f"{case.world}:{case.path:12s} max_chroma {v:.2f}: {len(fired):3d} frames"
                  + (f", from {fired[0]:.2f} m" if fired else ""), flush=True)
    if args.json:
        with open(args.json, "w") as f:
            json.dump(out, f, indent=1)


if __name__ == "__main__":
    main()
