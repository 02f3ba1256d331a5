"""Where a path-follower frame spends its time: stage medians and the host's hot functions.

Run: ``python bench/profile_follower.py [--device cuda:0] [--frames 200]``. For each
preset and segmenter it prints the median of every stage over the frames, the median
frame time, and the ten functions with the most own time under :mod:`cProfile` (a
second pass: profiling slows the host, so its times are only for ranking). Complements
``bench/test_bench_follow.py``, which writes the results table; this script writes
nothing.
"""

from __future__ import annotations

import argparse
import cProfile
import io
import pstats
import time
from importlib import resources

import cv2
import numpy as np

from exanav.kernels.device import resolve_device
from exanav.pipeline.path_following import STAGES, PathFollower
from exanav.pipeline.path_following.config import method_config


def _frame(width: int, height: int) -> np.ndarray:
    data = (resources.files("exanav.pipeline.data") / "demo_gravel_path.png").read_bytes()
    bgr = cv2.imdecode(np.frombuffer(data, np.uint8), cv2.IMREAD_COLOR)
    rgb = cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB)
    return np.ascontiguousarray(cv2.resize(rgb, (width, height), interpolation=cv2.INTER_AREA))


def profile(device: str, method: str, segmenter: str, frame: np.ndarray, n: int) -> None:
    """Print the stage medians and the host profile of one configuration."""
    follower = PathFollower(method_config(method, segmenter=segmenter), device=device)
    for _ in range(5):  # compile, allocate, record graphs
        follower.step(frame)
    stages: dict[str, list[float]] = {name: [] for name in STAGES}
    totals = []
    for _ in range(n):
        t0 = time.perf_counter()
        out = follower.step(frame)
        totals.append(1e3 * (time.perf_counter() - t0))
        for name in STAGES:
            stages[name].append(out.timings_ms[name])
    med = {name: float(np.median(v)) for name, v in stages.items()}
    print(f"\n== {method}, {segmenter}, {device}, {frame.shape[1]}x{frame.shape[0]}: "
          f"frame median {np.median(totals):.3f} ms (min {np.min(totals):.3f}), "
          f"status {out.status}, K {out.info['n_segments']}")  # fmt: skip
    print("   " + "  ".join(f"{k} {v:.3f}" for k, v in med.items()))
    prof = cProfile.Profile()
    prof.enable()
    for _ in range(n):
        follower.step(frame)
    prof.disable()
    buf = io.StringIO()
    pstats.Stats(prof, stream=buf).sort_stats("tottime").print_stats(10)
    lines = [ln for ln in buf.getvalue().splitlines() if ln.strip()]
    print("\n".join("   " + ln for ln in lines[-11:]))


def main() -> None:
    """Command-line entry point."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--device", default=None, help="Warp device (default: auto)")
    parser.add_argument("--frames", type=int, default=200, help="timed frames per case")
    parser.add_argument("--size", default="320x240", help="frame size WxH")
    args = parser.parse_args()
    device = resolve_device(args.device)
    w, h = (int(v) for v in args.size.lower().split("x"))
    frame = _frame(w, h)
    for method in ("thesis", "robust"):
        for segmenter in ("quickshift", "graph"):
            profile(device, method, segmenter, frame, args.frames)


if __name__ == "__main__":
    main()
