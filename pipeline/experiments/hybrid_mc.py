"""Thesis 7.3 checked by Monte Carlo: how the position spread evolves side by side.

7.3 argues that on a route of conjoined sides, each side traversed by landmark replay
narrows the lateral spread of the robot's position (the heading correction) while the
odometry lengthens it, and each side traversed by path following narrows the lateral
spread faster (the follower brings the robot to the middle of the path), the longitudinal
spread being odometric on both. This experiment measures it: the plaza loop is taught
once; then ``runs`` replays of one loop start at random positions (a 2D Gaussian of
``sigma_m`` around the taught start, as 7.3 places the robot), each with its own
odometry error draw, and the true position at the end of every side is recorded. The
spread of those positions across runs, resolved along and across each side's direction,
is the uncertainty ellipse of figure 7.1. The replays are made twice: from the path's
start (path sides first, then the plaza's landmark sides) and from the plaza's start
(landmark sides first), so both primitives are seen narrowing the same initial spread.

``exanav experiment hybrid-mc [--seed N] [--set runs=8] [--set report_dir=DIR]`` prints
per side: the primitive, the number of runs, the lateral and longitudinal standard
deviations [m]; with ``report_dir`` it writes ``figure_7_1.png`` and ``hybrid_mc.json``.
"""

from __future__ import annotations

import itertools
import json
import math
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from exanav.maps.atomic import atomic_write_bytes, atomic_write_text
from exanav.maps.topological import Step, TopologicalMap
from exanav.pipeline.experiments import Experiment
from exanav.pipeline.experiments.hybrid import (
    HybridSettings,
    _side_points,
    first_straight,
    replay_hybrid,
    replay_progress,
    teach_hybrid,
    teach_progress,
)
from exanav.pipeline.experiments.landmarks import default_extractor, make_sim
from exanav.pipeline.experiments.params import parameters_of
from exanav.robot.types import Pose2D

__all__ = ["EXPERIMENTS", "MonteCarloSettings", "run_hybrid_mc", "spread"]

#: Direction of travel at the end of each side of the plaza loop [rad].
SIDE_HEADINGS = {"straight out": 0.0, "bend": math.pi, "straight back": math.pi,
                 "plaza 1": math.pi, "plaza 2": -math.pi / 2, "plaza 3": 0.0}
PATH_SIDES = ("straight out", "bend", "straight back")


@dataclass(frozen=True)
class MonteCarloSettings:
    """The Monte Carlo's setup.

    Attributes
    ----------
    runs : int
        Replays per start (>= 3).
    sigma_m : float
        Standard deviation of the start position, in both axes [m] (keeps the robot on
        the 2 m path: at most 0.3).
    orders : tuple of str
        ``"path-first"`` (from the path's start) and/or ``"plaza-first"``.
    report_dir : str or None
        Where to write the figure and the JSON.
    """

    runs: int = 8
    sigma_m: float = 0.2
    orders: tuple[str, ...] = ("path-first", "plaza-first")
    report_dir: str | None = None

    def __post_init__(self) -> None:
        """Validate; errors name the field, its value and the fix."""
        if int(self.runs) != self.runs or self.runs < 3:
            raise ValueError(f"runs={self.runs!r} must be an integer >= 3 (a spread needs runs)")
        if not (isinstance(self.sigma_m, int | float) and 0 < self.sigma_m <= 0.3):
            raise ValueError(f"sigma_m={self.sigma_m!r} must be in (0, 0.3] m")
        bad = sorted(set(self.orders) - {"path-first", "plaza-first"})
        if bad or not self.orders:
            raise ValueError(f"orders={self.orders!r}: use path-first and/or plaza-first")


def spread(points: np.ndarray, heading: float) -> tuple[float, float]:
    """Return the (lateral, longitudinal) standard deviations [m] of ``points`` (N, 2).

    Longitudinal is along ``heading``, lateral across it; sample deviations (ddof 1).
    """
    p = np.asarray(points, np.float64)
    if p.ndim != 2 or p.shape[1] != 2 or p.shape[0] < 2:
        raise ValueError(f"points has shape {p.shape}; pass (N >= 2, 2) positions")
    u = np.array([math.cos(heading), math.sin(heading)])
    n = np.array([-u[1], u[0]])
    d = p - p.mean(axis=0)
    return float(np.std(d @ n, ddof=1)), float(np.std(d @ u, ddof=1))


def _rotated(tmap: TopologicalMap) -> TopologicalMap:
    """Return the same closed walk started at its first node step (the plaza)."""
    k = next(i for i, s in enumerate(tmap.route) if s.kind == "node")
    return replace(tmap, route=[Step(s.kind, s.name) for s in tmap.route[k:] + tmap.route[:k]])


def _options(options: dict[str, Any]) -> tuple[MonteCarloSettings, HybridSettings]:
    mc_keys = set(MonteCarloSettings.__dataclass_fields__)
    known = mc_keys | set(HybridSettings.__dataclass_fields__)
    bad = sorted(set(options) - known)
    if bad:
        raise ValueError(f"unknown option(s) {bad}; use {', '.join(sorted(known))}")
    mc = {k: v for k, v in options.items() if k in mc_keys}
    if isinstance(mc.get("orders"), str):
        mc["orders"] = tuple(o for o in mc["orders"].split(",") if o)
    hyb = {k: v for k, v in options.items() if k not in mc_keys}
    hyb.setdefault("loops", 1)
    hyb.setdefault("world", "plaza")  # SIDE_HEADINGS are the plaza loop's
    hyb["landmark_only"] = False
    return MonteCarloSettings(**mc), HybridSettings(**hyb)


def run_hybrid_mc(seed: int = 0, device: str | None = None, **options: Any) -> dict[str, Any]:
    """Teach once, replay ``runs`` times per start order from random starts; see the notes."""
    from exanav.pipeline.progress import task

    mc, settings = _options(dict(options))
    # one unit for the teach and one per replay, each unit a run's own progress
    with task("experiment hybrid-mc", total=1 + len(mc.orders) * mc.runs, unit="runs"):
        return _run_hybrid_mc(mc, settings, seed, device)


def _run_hybrid_mc(mc: MonteCarloSettings, settings: HybridSettings, seed: int,
                   device: str | None) -> dict[str, Any]:
    from exanav.pipeline.hybrid.teach import edge_end_pose

    extractor = default_extractor()
    teach_sim = make_sim(settings.world, 1000 * seed + 1, device)
    primitives = len(teach_sim.route(settings.route).primitives)
    tmap = teach_hybrid(teach_sim, settings, "hybrid", device=device, extractor=extractor,
                        sinks=[teach_progress(primitives)])
    edge_prim = next(p for p in teach_sim.route(settings.route).primitives if p.kind == "edge")
    bend_x = first_straight(teach_sim, settings.route)[2]
    starts = {"path-first": (teach_sim.world.start, tmap),
              "plaza-first": (edge_end_pose(teach_sim.world, edge_prim), _rotated(tmap))}
    rng = np.random.default_rng([seed, 0x7A3])
    result: dict[str, Any] = {"experiment": "hybrid-mc", "seed": seed, "runs": mc.runs,
                              "sigma_m": mc.sigma_m, "orders": {}}
    for order in mc.orders:
        start, walk = starts[order]
        sides: dict[str, list[list[float]]] = {"start": []}
        names: list[str] = ["start"]
        for k in range(mc.runs):
            dx, dy = rng.normal(0.0, mc.sigma_m, 2)
            pose = Pose2D(start.x + dx, start.y + dy, start.theta)
            sim = make_sim(settings.world, 1000 * seed + 100 + k, device, start=pose)
            progress = replay_progress(walk, settings.loops, label=f"{order} run {k + 1}")
            _, trace = replay_hybrid(sim, walk, settings, device=device, extractor=extractor,
                                     sinks=[progress])
            sides["start"].append([pose.x, pose.y])
            for s in _side_points(trace, bend_x):
                sides.setdefault(s["side"], []).append([s["x"], s["y"]])
                if s["side"] not in names:
                    names.append(s["side"])
        rows = []
        for name in names:
            pts = np.array(sides[name])
            heading = start.theta if name == "start" else SIDE_HEADINGS[name]
            lat, lon = spread(pts, heading) if len(pts) >= 2 else (None, None)
            rows.append({"side": name, "primitive": ("start" if name == "start" else
                                                      "path" if name in PATH_SIDES else
                                                      "landmarks"),
                         "n": len(pts), "lateral_sd_m": lat, "longitudinal_sd_m": lon,
                         "mean": pts.mean(axis=0).tolist(), "points": pts.tolist()})
        result["orders"][order] = rows
    if mc.report_dir:
        _report(Path(mc.report_dir), result, teach_sim.world)
    return result


# ----------------------------------------------------------------------------------- figure
_COLOURS = {"start": (90, 90, 90), "path": (30, 110, 220), "landmarks": (230, 120, 20)}


def _plot(result: dict[str, Any], world: Any, magnify: float = 10.0) -> np.ndarray:
    """Draw figure 7.1: the loop from above with each side's 2-sigma ellipse, magnified."""
    top, mpp = world.top_view(max_size=1000)
    x0, y0 = world.spec.extent[0], world.spec.extent[1]
    h = top.shape[0]
    lo, hi = np.array([-4.0, -3.0]), np.array([36.0, 8.0])
    c0, c1 = int((lo[0] - x0) / mpp), int((hi[0] - x0) / mpp)
    r0, r1 = h - int((hi[1] - y0) / mpp), h - int((lo[1] - y0) / mpp)
    panels = []
    for order, rows in result["orders"].items():
        img = np.ascontiguousarray((top[r0:r1, c0:c1] * 0.55 + 110).astype(np.uint8))

        def px(x: float, y: float) -> tuple[int, int]:
            return round((x - x0) / mpp) - c0, round(h - (y - y0) / mpp) - r0

        for row in rows:
            pts = np.asarray(row["points"])
            if len(pts) < 2:
                continue
            cov = np.cov(pts.T) * magnify**2
            vals, vecs = np.linalg.eigh(cov)
            axes = tuple(max(1, int(2 * math.sqrt(max(v, 0.0)) / mpp)) for v in vals[::-1])
            angle = -math.degrees(math.atan2(vecs[1, 1], vecs[0, 1]))
            cv2.ellipse(img, px(*pts.mean(axis=0)), axes, angle, 0, 360,
                        _COLOURS[row["primitive"]], 2, cv2.LINE_AA)
            cv2.circle(img, px(*pts.mean(axis=0)), 3, (0, 0, 0), -1, cv2.LINE_AA)
        cv2.putText(img, f"{order}: 2-sigma ellipses x{magnify:g}", (8, 20),
                    cv2.FONT_HERSHEY_SIMPLEX, 0.55, (0, 0, 0), 1, cv2.LINE_AA)
        panels.append(img)
        panels.append(_chart(rows, img.shape[1]))
    legend = np.full((28, panels[0].shape[1], 3), 255, np.uint8)
    for k, (name, col) in enumerate(_COLOURS.items()):
        x = 10 + 190 * k
        cv2.line(legend, (x, 14), (x + 26, 14), col, 3, cv2.LINE_AA)
        cv2.putText(legend, {"start": "start", "path": "path following side",
                             "landmarks": "landmark side"}[name], (x + 32, 19),
                    cv2.FONT_HERSHEY_SIMPLEX, 0.45, (0, 0, 0), 1, cv2.LINE_AA)
    return np.vstack([legend, *panels])


def _chart(rows: list[dict[str, Any]], width: int, height: int = 220) -> np.ndarray:
    """Lateral (solid) and longitudinal (dashed) spread per side, in cm, with axes."""
    img = np.full((height, width, 3), 255, np.uint8)
    left, right, top, bottom = 70, 30, 34, 50
    vals = [v for r in rows for v in (r["lateral_sd_m"], r["longitudinal_sd_m"])
            if v is not None]
    vmax = max(0.05, 1.15 * max(vals)) * 100.0
    n = len(rows)

    def xy(i: int, v_cm: float) -> tuple[int, int]:
        x = left + (width - left - right) * (i / max(n - 1, 1))
        y = height - bottom - (height - top - bottom) * (v_cm / vmax)
        return int(x), int(y)

    cv2.line(img, (left, top), (left, height - bottom), (0, 0, 0), 1)
    cv2.line(img, (left, height - bottom), (width - right, height - bottom), (0, 0, 0), 1)
    for t in np.linspace(0.0, vmax, 5):
        y = xy(0, t)[1]
        cv2.line(img, (left - 4, y), (left, y), (0, 0, 0), 1)
        cv2.putText(img, f"{t:.0f}", (left - 34, y + 4), cv2.FONT_HERSHEY_SIMPLEX, 0.4,
                    (0, 0, 0), 1, cv2.LINE_AA)
    cv2.putText(img, "sd [cm]", (4, top - 18), cv2.FONT_HERSHEY_SIMPLEX, 0.4, (0, 0, 0), 1,
                cv2.LINE_AA)
    for i, row in enumerate(rows):
        x, _ = xy(i, 0.0)
        label_at = (min(x - 30, width - 100), height - bottom + 18 + 14 * (i % 2))
        cv2.putText(img, row["side"], label_at,
                    cv2.FONT_HERSHEY_SIMPLEX, 0.38, _COLOURS[row["primitive"]], 1, cv2.LINE_AA)
    for key, dashed in (("lateral_sd_m", False), ("longitudinal_sd_m", True)):
        pts = [xy(i, 100.0 * r[key]) for i, r in enumerate(rows) if r[key] is not None]
        for a, b in itertools.pairwise(pts):
            if dashed:
                for f in np.linspace(0, 1, 12)[::2]:
                    p = (int(a[0] + (b[0] - a[0]) * f), int(a[1] + (b[1] - a[1]) * f))
                    q = (int(a[0] + (b[0] - a[0]) * (f + 1 / 11)),
                         int(a[1] + (b[1] - a[1]) * (f + 1 / 11)))
                    cv2.line(img, p, q, (60, 60, 60), 2, cv2.LINE_AA)
            else:
                cv2.line(img, a, b, (0, 0, 0), 2, cv2.LINE_AA)
        for (x, y), r in zip(pts, rows, strict=False):
            cv2.circle(img, (x, y), 4, _COLOURS[r["primitive"]], -1, cv2.LINE_AA)
    cv2.putText(img, "solid: lateral sd   dashed: longitudinal sd", (width - 330, top - 18),
                cv2.FONT_HERSHEY_SIMPLEX, 0.42, (0, 0, 0), 1, cv2.LINE_AA)
    return img


def _report(folder: Path, result: dict[str, Any], world: Any) -> None:
    img = _plot(result, world)
    ok, png = cv2.imencode(".png", np.ascontiguousarray(img[:, :, ::-1]))
    if not ok:
        raise ValueError("could not encode figure_7_1.png")
    atomic_write_bytes(folder / "figure_7_1.png", png.tobytes())
    atomic_write_text(folder / "hybrid_mc.json", json.dumps(result, indent=1) + "\n")


def _table(result: dict[str, Any]) -> str:
    lines = [f"hybrid-mc: {result['runs']} runs per order, start sd {result['sigma_m']} m, "
             f"seed {result['seed']}"]
    for order, rows in result["orders"].items():
        lines.append(f"{order}:")
        lines.append(f"  {'side':<14} {'primitive':<10} {'n':>3} {'lateral sd m':>13} "
                     f"{'longit. sd m':>13}")
        for r in rows:
            if r["lateral_sd_m"] is None:
                continue
            lines.append(f"  {r['side']:<14} {r['primitive']:<10} {r['n']:>3} "
                         f"{r['lateral_sd_m']:>13.3f} {r['longitudinal_sd_m']:>13.3f}")
    return "\n".join(lines)


EXPERIMENTS = {
    "hybrid-mc": Experiment(
        "hybrid-mc",
        "position spread side by side over random starts (thesis 7.3, figure 7.1)",
        run_hybrid_mc, _table,
        # landmark_only is off here: the Monte Carlo replays only the hybrid map
        (*parameters_of(MonteCarloSettings),
         *parameters_of(HybridSettings, exclude=("landmark_only",))),
    ),
}
