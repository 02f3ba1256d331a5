"""Score a variant of the path follower on every measure of docs/PATHS.md (dev tool).

Usage::

    .venv/bin/python bench/path_variants.py '{"classify_floor": [144, 0.02, 0.03]}' \
        [--method robust] [--dataset ../shared/data/paths-dev] [--quick]

The JSON object holds settings on top of ``--method``: ``"stage.field"`` keys or the flat
names of :data:`exanav.pipeline.path_following.config.FLAT_KEYS`.
For each segmenter it prints the mean IoU on the labelled photographs with the per-image
IoU (``+`` / ``X``: steering sign right / wrong where the mask is clearly off-centre),
and, unless ``--quick``: the minimum IoU over the synthetic scenes (graph 320x240, Quick
shift 160x120, ``obstacle`` and ``black`` left out as in the tests), the 8 campus frames of
``tests/test_path_robust.py`` (the test's size per segmenter), the 12-frame ``route``
sample and the 48 ``autumn`` frames of docs/PATHS.md (320x240). CPU only.
"""

from __future__ import annotations

import argparse
import json
import logging
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from exanav.pipeline.path_following import PathFollower  # noqa: E402
from exanav.pipeline.path_following.config import method_config  # noqa: E402
from exanav.pipeline.path_following.evaluate import evaluate_dataset  # noqa: E402
from tests.scenes import KINDS, iou, make_scene  # noqa: E402

SIZES = {"graph": (320, 240), "quickshift": (160, 120)}


def render_sets() -> dict[str, list[tuple[np.ndarray, np.ndarray]]]:
    """Render the campus, route and autumn frames of docs/PATHS.md (seeded)."""
    from exanav.pipeline.experiments.follow import CHANGED_APPEARANCE, FollowSettings, path_line
    from exanav.robot.sim import Appearance, CameraConfig, Simulation
    from exanav.robot.sim.world import build_world
    from exanav.robot.types import Pose2D

    out: dict[str, list[tuple[np.ndarray, np.ndarray]]] = {}
    for w, h in sorted(set(SIZES.values())):
        sim = Simulation("campus", seed=0, device="cpu", camera=CameraConfig(w, h))
        a, b = sim.route("short").waypoints[1:3]
        d = (b - a) / np.linalg.norm(b - a)
        theta = float(np.arctan2(d[1], d[0]))
        out[f"campus{w}"] = [
            sim.render(Pose2D(float((a + s * d)[0]), float((a + s * d)[1]), theta))
            for s in 0.5 + 0.3 * np.arange(8)
        ]
    sim = Simulation("campus", seed=0, device="cpu", camera=CameraConfig(320, 240))
    pts = sim.route("short").waypoints
    seg = np.linalg.norm(np.diff(pts, axis=0), axis=1)
    cum = np.concatenate([[0.0], np.cumsum(seg)])
    route = []
    for s in np.linspace(0.5, cum[-1] - 1.0, 12):
        k = min(int(np.searchsorted(cum, s, side="right")) - 1, len(seg) - 1)
        d = (pts[k + 1] - pts[k]) / seg[k]
        p = pts[k] + (s - cum[k]) * d
        route.append(sim.render(Pose2D(float(p[0]), float(p[1]), float(np.arctan2(d[1], d[0])))))
    out["route"] = route
    settings = FollowSettings()
    world = build_world(settings.world, Appearance(**CHANGED_APPEARANCE))
    line = path_line(world, settings.path)
    sim = Simulation(world, seed=0, device="cpu", camera=CameraConfig(320, 240))
    out["autumn"] = [
        sim.render(line.pose_at(float(s), lat))
        for s in np.arange(18, 34)
        for lat in (-0.3, 0.0, 0.3)
    ]
    return out


def main(argv: list[str] | None = None) -> int:
    """Print the scores of one variant (module docstring)."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("overrides", nargs="?", default="{}", help="JSON object of config fields")
    ap.add_argument("--method", default="robust", choices=("thesis", "robust"))
    ap.add_argument("--dataset", default=str(ROOT.parent / "shared" / "data" / "paths-dev"))
    ap.add_argument("--quick", action="store_true", help="the photographs only")
    args = ap.parse_args(argv)
    overrides = json.loads(args.overrides)
    if not isinstance(overrides, dict):
        raise ValueError(f"overrides={args.overrides!r} must be a JSON object of config fields")
    logging.disable(logging.WARNING)
    renders = None if args.quick else render_sets()
    for segmenter in ("graph", "quickshift"):
        follower = PathFollower(
            method_config(args.method, segmenter=segmenter, **overrides), device="cpu"
        )
        report = evaluate_dataset(follower, args.dataset)
        frames = [f for f in report.frames if f.labelled]
        marks = {None: "", True: "+", False: "X"}
        per = " ".join(f"{Path(f.frame).stem}={f.iou:.3f}{marks[f.sign_ok]}" for f in frames)
        signs = sum(1 for f in frames if f.sign_ok)
        clear = sum(1 for f in frames if f.sign_ok is not None)
        print(f"{segmenter}: dev mean {report.mean_iou:.3f}, signs {signs}/{clear} | {per}")
        if renders is None:
            continue
        w, h = SIZES[segmenter]
        synth = []
        for kind in KINDS:
            if kind in ("black", "obstacle"):
                continue
            scene = make_scene(kind, w, h, seed=1)
            synth.append(iou(follower.step(scene.image).mask, scene.mask))
        scores = {
            name: [iou(follower.step(rgb).mask, truth) for rgb, truth in frames_]
            for name, frames_ in (
                ("campus", renders[f"campus{w}"]),
                ("route", renders["route"]),
                ("autumn", renders["autumn"]),
            )
        }
        route = np.array(scores["route"])
        print(
            f"    synthetic min {min(synth):.3f} | campus frame 0 {scores['campus'][0]:.3f}, "
            f"mean {np.mean(scores['campus']):.3f} | route mean {route.mean():.3f} "
            f"(< 0.6: {int((route < 0.6).sum())}) | autumn mean {np.mean(scores['autumn']):.3f}"
            f" / min {min(scores['autumn']):.3f}"
        )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
