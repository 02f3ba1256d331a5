"""Where a path-follower frame's wall time goes, call by call, cycling over real photos.

Run: ``python bench/profile_calls.py [--device cuda:0] [--method robust] [--size 320x240]``.
Every frame steps the follower on the next photo of ``$EXANAV_PHOTOS`` (or
``../shared/data/paths-dev/images``), default settings. The host functions of the frame
and the scheduler's waits are wrapped with a wall-clock timer (a few hundred
nanoseconds each, unlike :mod:`cProfile`), and the script prints, per call, the median
microseconds per frame and the share of the median frame. Waits are the device's time
that the host does not hide; the rest is host work. Writes nothing.
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from collections import defaultdict
from collections.abc import Callable
from pathlib import Path
from typing import Any

import cv2
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # run as a script

from bench.ab_follow import PHOTOS, load_photos
from exanav.kernels import classify as kclassify
from exanav.kernels import stats as kstats
from exanav.kernels.device import resolve_device
from exanav.pipeline.path_following import PathFollower
from exanav.pipeline.path_following import contour as pcontour
from exanav.pipeline.path_following import follower as pfollower
from exanav.pipeline.path_following import frame as pframe
from exanav.pipeline.path_following import model as pmodel
from exanav.pipeline.path_following import scheduler as pscheduler
from exanav.pipeline.path_following.config import method_config

#: (owner, attribute, label): what is timed. Owners are modules (functions imported by
#: name into the follower) or classes (methods).
TIMED: tuple[tuple[Any, str, str], ...] = (
    (pfollower, "check_frame", "check_frame"),
    (pframe.DeviceFrame, "horizon_counts", "horizon_counts (upload, 3 kernels, wait)"),
    (pfollower.horizon, "horizon_from_row_counts", "horizon_from_row_counts (host)"),
    (pframe.DeviceFrame, "_segment_device", "segment (blur, Quick shift, stats, wait)"),
    (kstats.SegmentStats, "from_table", "SegmentStats.from_table"),
    (pmodel.SegmentModels, "from_stats", "SegmentModels.from_stats"),
    (pfollower, "centre_weighted_roi_count", "centre_weighted_roi_count"),
    (pfollower, "build_path_model", "build_path_model"),
    (pmodel, "merge_models", "merge_models (host Warp)"),
    (pfollower, "pool_colours", "pool_colours"),
    (pfollower, "roi_spread", "roi_spread"),
    (kclassify.ClassifyBuffers, "stage", "ClassifyBuffers.stage"),
    (pframe.DeviceFrame, "classify", "DeviceFrame.classify (stage, graph, wait)"),
    (pfollower, "extract_path_contour", "extract_path_contour"),
    (pcontour, "cut_where_widening", "cut_where_widening"),
    (pfollower, "middle_points_of_contour", "middle_points_of_contour"),
    (pfollower, "control_law", "control_law"),
    (pfollower.PathFollower, "_status", "_status"),
    (pfollower.PathFollower, "_horizon", "PathFollower._horizon (all of it)"),
    (pfollower.PathFollower, "_segment_table", "PathFollower._segment_table (all of it)"),
    (pfollower.PathFollower, "_classify", "PathFollower._classify (all of it)"),
    (pfollower.PathFollower, "_control", "PathFollower._control (all of it)"),
    (pscheduler.Scheduler, "wait", "Scheduler.wait (all waits)"),
    (pscheduler.Scheduler, "run", "Scheduler.run (all pieces)"),
)


def _photos(width: int, height: int) -> list[np.ndarray]:
    folder = Path(os.environ.get("EXANAV_PHOTOS", PHOTOS))
    photos = load_photos(folder, (width, height))
    if not photos:
        raise SystemExit(f"no photos in {folder} (set EXANAV_PHOTOS)")
    return [img for _, img in photos]


def _wrap(fn: Callable[..., Any], label: str, acc: dict[str, float]) -> Callable[..., Any]:
    clock = time.perf_counter

    def timed(*args: Any, **kwargs: Any) -> Any:
        t0 = clock()
        try:
            return fn(*args, **kwargs)
        finally:
            acc[label] += clock() - t0

    return timed


def profile(device: str, method: str, frames: list[np.ndarray], n: int) -> None:
    """Print the per-call medians of ``n`` frames of one configuration."""
    acc: dict[str, float] = defaultdict(float)
    saved = [(owner, name, getattr(owner, name)) for owner, name, _ in TIMED]
    for owner, name, label in TIMED:
        setattr(owner, name, _wrap(getattr(owner, name), label, acc))
    try:
        follower = PathFollower(method_config(method), device=device)
        for frame in frames:  # compile, allocate, record every photo's graphs
            follower.step(frame)
        per_call: dict[str, list[float]] = defaultdict(list)
        totals = []
        for i in range(n):
            acc.clear()
            t0 = time.perf_counter()
            follower.step(frames[i % len(frames)])
            totals.append(1e6 * (time.perf_counter() - t0))
            for _, _, label in TIMED:
                per_call[label].append(1e6 * acc.get(label, 0.0))
    finally:
        for owner, name, fn in saved:
            setattr(owner, name, fn)
    frame_us = float(np.median(totals))
    print(f"\n== {method}, {follower.segmenter}, {device}, {frames[0].shape[1]}x"
          f"{frames[0].shape[0]}, {len(frames)} photos cycled: frame median {frame_us:.0f} us "
          f"(min {np.min(totals):.0f})")  # fmt: skip
    for _, _, label in TIMED:
        med = float(np.median(per_call[label]))
        print(f"   {med:8.1f} us  {100 * med / frame_us:5.1f} %  {label}")


def main() -> None:
    """Command-line entry point."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--device", default=None, help="Warp device (default: auto)")
    parser.add_argument("--method", default="robust", help="preset (default robust)")
    parser.add_argument("--frames", type=int, default=180, help="timed frames")
    parser.add_argument("--size", default="320x240", help="frame size WxH")
    args = parser.parse_args()
    cv2.setNumThreads(1)
    w, h = (int(v) for v in args.size.lower().split("x"))
    profile(resolve_device(args.device), args.method, _photos(w, h), args.frames)


if __name__ == "__main__":
    main()
