"""Leave-one-source-out cross-validation of the online path classifier's knobs.

Run: ``nice .venv/bin/python -m bench.path_online_cv [DATASET] [--out FILE]``. Scores
every candidate of :data:`GRID` (and the ``robust`` preset, which has no knob here) on
every labelled photo of ``paths-dev`` with both segmenters on the CPU, keeps the per-photo
IoUs and steering signs in a JSON file, and cross-validates the choice among the online
candidates with :func:`exanav.pipeline.evaluation.cross_validation.leave_one_group_out`, the
groups being the photos' sources (the part of the name before the first ``_``).
"""

from __future__ import annotations

import argparse
import itertools
import json
import logging
import time
from pathlib import Path

from exanav.pipeline.evaluation.cross_validation import leave_one_group_out
from exanav.pipeline.path_following import PathFollower
from exanav.pipeline.path_following.config import method_config
from exanav.pipeline.path_following.evaluate import evaluate_dataset

DEFAULT_DATASET = Path(__file__).resolve().parents[2] / "shared" / "data" / "paths-dev"

#: The online classifier's knobs and the values tried (every combination).
GRID = {
    "online_ridge": (0.1, 1.0),
    "online_features": ("appearance", "all"),
    "online_negative_rows": (0.5, 1.0),
    "online_exclude_matched": (False, True),
}
SEGMENTERS = ("graph", "quickshift")


def candidates() -> dict[str, dict[str, object]]:
    """Return candidate name -> overrides of the robust preset, in a fixed order."""
    keys = list(GRID)
    out = {}
    for values in itertools.product(*(GRID[k] for k in keys)):
        pairs = zip(keys, values, strict=True)
        name = ",".join(f"{k.removeprefix('online_')}={v}" for k, v in pairs)
        out[name] = dict(zip(keys, values, strict=True))
    return out


def group_of(frame: str) -> str:
    """Source of a paths-dev photo: the part of its name before the first underscore."""
    return Path(frame).stem.split("_")[0]


def score(
    dataset: Path, segmenter: str, overrides: dict[str, object], device: str = "cpu"
) -> dict[str, dict]:
    """Return frame -> {iou, sign_ok} for the robust preset with ``overrides``."""
    config = method_config("robust", segmenter=segmenter, **overrides)
    follower = PathFollower(config, device=device)
    report = evaluate_dataset(follower, dataset)
    return {f.frame: {"iou": f.iou, "sign_ok": f.sign_ok} for f in report.frames if f.labelled}


def summarise(runs: dict[str, dict[str, dict[str, dict]]]) -> dict[str, dict]:
    """Cross-validate the online candidates per segmenter; the robust preset beside them."""
    out = {}
    for segmenter, table in runs.items():
        robust = table["robust"]
        groups = {item: group_of(item) for item in robust}
        online = {name: {i: s["iou"] for i, s in rows.items()}
                  for name, rows in table.items() if name != "robust"}  # fmt: skip
        cv = leave_one_group_out(online, groups)
        signs = []
        for fold in cv.folds:
            rows = table[fold.chosen]
            signs += [rows[i]["sign_ok"] for i in groups
                      if groups[i] == fold.held_out and rows[i]["sign_ok"] is not None]  # fmt: skip
        robust_iou = sum(s["iou"] for s in robust.values()) / len(robust)
        robust_signs = [s["sign_ok"] for s in robust.values() if s["sign_ok"] is not None]
        chosen = table[cv.chosen_all]
        chosen_signs = [s["sign_ok"] for s in chosen.values() if s["sign_ok"] is not None]
        out[segmenter] = {
            "robust_mean_iou": robust_iou,
            "robust_sign_accuracy": sum(robust_signs) / len(robust_signs),
            "online_cv_mean_iou": cv.cv_score,
            "online_cv_sign_accuracy": sum(signs) / len(signs) if signs else None,
            "online_chosen_all": cv.chosen_all,
            "online_chosen_all_in_sample_iou": cv.in_sample[cv.chosen_all],
            "online_chosen_all_sign_accuracy": sum(chosen_signs) / len(chosen_signs),
            "folds": cv.to_json()["folds"],
            "in_sample": cv.in_sample,
        }
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("dataset", nargs="?", type=Path, default=DEFAULT_DATASET)
    parser.add_argument("--out", type=Path, default=Path("bench/results/paths-online-cv.json"))
    parser.add_argument("--segmenters", nargs="+", default=list(SEGMENTERS), choices=SEGMENTERS)
    parser.add_argument("--device", default="cpu", help="Warp device of the follower (cpu)")
    args = parser.parse_args()
    logging.basicConfig(level=logging.WARNING)
    runs: dict[str, dict[str, dict[str, dict]]] = {}
    for segmenter in args.segmenters:
        runs[segmenter] = {"robust": score(args.dataset, segmenter, {}, args.device)}
        for name, overrides in candidates().items():
            t0 = time.perf_counter()
            runs[segmenter][name] = score(args.dataset, segmenter, overrides, args.device)
            rows = runs[segmenter][name]
            mean = sum(s["iou"] for s in rows.values()) / len(rows)
            print(f"{segmenter} {name}: {mean:.3f} ({time.perf_counter() - t0:.0f} s)", flush=True)
    summary = summarise(runs)
    meta = {"device": args.device, "dataset": str(args.dataset)}
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps({"meta": meta, "runs": runs, "summary": summary}, indent=1)
                        + "\n")  # fmt: skip
    for segmenter, s in summary.items():
        print(f"{segmenter}: robust {s['robust_mean_iou']:.3f} (signs "
              f"{s['robust_sign_accuracy']:.2f}); online CV {s['online_cv_mean_iou']:.3f} (signs "
              f"{s['online_cv_sign_accuracy']}), chosen on all: {s['online_chosen_all']} "
              f"in-sample {s['online_chosen_all_in_sample_iou']:.3f}")  # fmt: skip


if __name__ == "__main__":
    main()
