"""Write the thesis-vs-robust overlay images of docs/PATHS.md into docs/img/ (dev tool).

Usage::

    .venv/bin/python bench/make_path_overlays.py [DATASET] [--out docs/img]

Each image is the figure 4.5 overlay of the thesis method (left) and of the robust
method (right), graph segmenter on the CPU, with the hand-drawn path outline in red for
labelled photographs; panels are scaled to 320 px wide and saved as 128-colour PNGs
(< 200 KB each). Campus frames come from the simulator (``exanav.robot.sim``), outlined with
its own path mask.
"""

from __future__ import annotations

import argparse
import io
import sys
from pathlib import Path

import cv2
import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from exanav.maps.atomic import atomic_write_bytes  # noqa: E402
from exanav.pipeline.path_following import PathFollower  # noqa: E402
from exanav.pipeline.path_following.config import method_config  # noqa: E402
from exanav.pipeline.path_following.evaluate import labelled_iou  # noqa: E402

#: Photographs shown, (folder, stem).
PHOTOS = (
    ("images", "freiburg_nb3"),
    ("images", "umd_corridor_A00002"),
    ("images", "dtu_gravel_path"),
    ("images", "freiburg_nb2"),
    ("unlabelled", "ra_forest_road"),
)
PANEL_W = 320


def _panel(rgb: np.ndarray, truth: np.ndarray | None, method: str, label: str) -> np.ndarray:
    follower = PathFollower(method_config(method, segmenter="graph"), device="cpu")
    result = follower.step(rgb)
    over = result.overlay()
    text = f"{method}"
    if truth is not None:
        contours, _ = cv2.findContours(
            (truth > 0).astype(np.uint8), cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_SIMPLE
        )
        cv2.drawContours(over, contours, -1, (255, 0, 0), max(1, rgb.shape[1] // 320))
        text += f" IoU {labelled_iou(result.mask, truth):.2f}"
    text += f" w {result.w:+.2f}"
    scale = PANEL_W / rgb.shape[1]
    small = cv2.resize(over, (PANEL_W, round(rgb.shape[0] * scale)), interpolation=cv2.INTER_AREA)
    cv2.putText(small, text, (4, small.shape[0] - 6), cv2.FONT_HERSHEY_SIMPLEX, 0.42,
                (255, 255, 255), 1, cv2.LINE_AA)  # fmt: skip
    return small


def _save(path: Path, rgb: np.ndarray) -> int:
    from PIL import Image  # dev-only dependency (scikit-image brings it)

    buf = io.BytesIO()
    Image.fromarray(rgb).quantize(128).save(buf, format="PNG", optimize=True)
    atomic_write_bytes(path, buf.getvalue())
    return len(buf.getvalue())


def main() -> int:
    """Write the overlays; print each file's size."""
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("dataset", nargs="?", default=str(ROOT.parent / "shared/data/paths-dev"))
    parser.add_argument("--out", default=str(ROOT / "docs/img"))
    args = parser.parse_args()
    out = Path(args.out)
    items = []
    for folder, stem in PHOTOS:
        path = next((Path(args.dataset) / folder).glob(f"{stem}.*"))
        rgb = cv2.cvtColor(cv2.imread(str(path)), cv2.COLOR_BGR2RGB)
        mask_path = Path(args.dataset) / "masks" / f"{stem}.png"
        truth = cv2.imread(str(mask_path), cv2.IMREAD_GRAYSCALE) if folder == "images" else None
        items.append(
            (stem, rgb, None if truth is None else np.where(truth > 127, 255, 0).astype(np.uint8))
        )
    from exanav.robot.sim import CameraConfig, Simulation
    from exanav.robot.types import Pose2D

    sim = Simulation("campus", seed=0, device="cpu", camera=CameraConfig(320, 240))
    a, b = sim.route("short").waypoints[1:3]
    d = (b - a) / np.linalg.norm(b - a)
    x, y = a + 1.4 * d
    rgb, mask = sim.render(Pose2D(float(x), float(y), float(np.arctan2(d[1], d[0]))))
    items.append(("campus_render", rgb, (mask * 255).astype(np.uint8)))
    for stem, rgb, truth in items:
        pair = np.hstack([_panel(rgb, truth, m, stem) for m in ("thesis", "robust")])
        size = _save(out / f"paths_{stem}.png", pair)
        print(f"{out / f'paths_{stem}.png'}: {size / 1024:.0f} KB")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
