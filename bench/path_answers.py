"""Record and compare the path follower's answers (masks and commands) on fixed frames.

A refactor of the follower must not change what it decides. This script runs both
presets (``thesis``, ``robust``) with both segmenters (graph, Quick shift) on the CPU over
every photograph of ``shared/data/paths-dev`` (labelled and unlabelled), the synthetic
scenes of ``tests/scenes.py`` and frames rendered along the ``campus`` course of the
closed-loop experiment, and writes every mask, command, status and horizon row to one
``.npz`` file. ``--compare OLD.npz`` prints, per preset and segmenter, the mean and the
smallest IoU between the two files' masks, the number of pixels that differ, and the
largest command difference.

Run::

    .venv/bin/python bench/path_answers.py /tmp/answers-before.npz
    .venv/bin/python bench/path_answers.py /tmp/answers-after.npz --compare /tmp/answers-before.npz
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import cv2
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from exanav.pipeline.path_following import PathFollower
from exanav.pipeline.path_following.config import method_config
from exanav.pipeline.path_following.evaluate import find_frames
from tests.scenes import KINDS, make_scene

DATASET = Path(__file__).resolve().parents[2] / "shared" / "data" / "paths-dev"
PRESETS = ("thesis", "robust")
SEGMENTERS = ("graph", "quickshift")


def _frames(dataset: Path, course: int) -> list[tuple[str, np.ndarray]]:
    out = []
    for name, path, _ in find_frames(dataset):
        bgr = cv2.imdecode(np.fromfile(path, np.uint8), cv2.IMREAD_COLOR)
        out.append((f"dev/{name}", cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB)))
    for kind in KINDS:
        out.append((f"scene/{kind}", make_scene(kind, seed=0).image))
    if course > 0:
        from exanav.pipeline.experiments.follow import FollowSettings, course_frames

        for k, rgb in enumerate(course_frames(FollowSettings(), "cpu", n=course)):
            out.append((f"course/{k}", rgb))
    return out


def record(path: Path, dataset: Path, course: int) -> None:
    """Run every preset and segmenter on every frame; save the answers to ``path``."""
    cv2.setNumThreads(1)
    frames = _frames(dataset, course)
    arrays: dict[str, np.ndarray] = {}
    for preset in PRESETS:
        for segmenter in SEGMENTERS:
            follower = PathFollower(method_config(preset, segmenter=segmenter), device="cpu")
            for name, rgb in frames:
                follower.reset()
                r = follower.step(rgb)
                key = f"{preset}|{segmenter}|{name}"
                arrays[f"mask|{key}"] = np.packbits(r.mask.astype(bool))
                arrays[f"shape|{key}"] = np.asarray(r.mask.shape)
                arrays[f"cmd|{key}"] = np.asarray([r.v, r.w, r.horizon_row], np.float64)
                arrays[f"status|{key}"] = np.asarray(r.status)
            print(f"{preset} {segmenter}: {len(frames)} frames", flush=True)
    np.savez_compressed(path, **arrays)


def _mask(data: np.lib.npyio.NpzFile, key: str) -> np.ndarray:
    shape = tuple(data[f"shape|{key}"])
    n = int(np.prod(shape))
    return np.unpackbits(data[f"mask|{key}"])[:n].reshape(shape).astype(bool)


def compare(new: Path, old: Path) -> str:
    """Return a Markdown table of the differences between two answer files."""
    a, b = np.load(new), np.load(old)
    keys = sorted(k[len("cmd|"):] for k in a.files if k.startswith("cmd|"))
    rows = ["| preset | segmenter | frames | mean IoU | min IoU | frames differing | "
            "max pixels differing | max abs dv [m/s] | max abs dw [rad/s] | statuses differing |",
            "|---|---|---|---|---|---|---|---|---|---|"]
    for preset in PRESETS:
        for segmenter in SEGMENTERS:
            mine = [k for k in keys if k.startswith(f"{preset}|{segmenter}|")]
            ious, diff_px, dv, dw, n_diff, n_status = [], [], [], [], 0, 0
            for key in mine:
                ma, mb = _mask(a, key), _mask(b, key)
                union = np.logical_or(ma, mb).sum()
                ious.append(1.0 if union == 0 else np.logical_and(ma, mb).sum() / union)
                px = int((ma != mb).sum())
                diff_px.append(px)
                n_diff += px > 0
                ca, cb = a[f"cmd|{key}"], b[f"cmd|{key}"]
                dv.append(abs(ca[0] - cb[0]))
                dw.append(abs(ca[1] - cb[1]))
                n_status += str(a[f"status|{key}"]) != str(b[f"status|{key}"]) or ca[2] != cb[2]
            rows.append(
                f"| {preset} | {segmenter} | {len(mine)} | {np.mean(ious):.6f} | "
                f"{np.min(ious):.6f} | {n_diff} | {max(diff_px)} | {max(dv):.2e} | "
                f"{max(dw):.2e} | {n_status} |"
            )
    return "\n".join(rows)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("out", type=Path, help="answers file to write (.npz)")
    parser.add_argument("--compare", type=Path, metavar="OLD", help="answers to compare with")
    parser.add_argument("--dataset", type=Path, default=DATASET)
    parser.add_argument("--course", type=int, default=6, help="rendered course frames")
    args = parser.parse_args(argv)
    record(args.out, args.dataset, args.course)
    if args.compare is not None:
        print(compare(args.out, args.compare))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
