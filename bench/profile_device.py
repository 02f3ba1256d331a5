"""The device side of a CUDA path-follower frame: each recorded piece, and its kernels.

Run: ``python bench/profile_device.py [--device cuda:0] [--size 320x240]`` on a CUDA
machine. Steps the default follower over the photos of ``$EXANAV_PHOTOS`` (or
``../shared/data/paths-dev/images``), then prints:

1. each recorded piece of the last frame (horizon, crop, classification) replayed alone:
   its GPU time between CUDA events, and the host's wall time for launch plus wait;
2. with the scheduler's graphs off (eager launches), Warp's activity timing of every
   kernel, copy and memset, summed per name over the frames and divided by the frames.

Writes nothing. Complements :mod:`bench.profile_calls` (the host's side of the frame).
"""

from __future__ import annotations

import argparse
import sys
import time
from collections import defaultdict
from pathlib import Path

import cv2
import numpy as np
import warp as wp

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # run as a script

from bench.profile_calls import _photos
from exanav.kernels.device import resolve_device
from exanav.pipeline.path_following import PathFollower
from exanav.pipeline.path_following.config import method_config

REPLAYS = 200


def _replay(graph: object, device: str) -> tuple[float, float]:
    """Return (GPU us, host launch-and-wait us) per replay of one recorded graph."""
    stream = wp.get_stream(device)
    start, stop = wp.Event(device, enable_timing=True), wp.Event(device, enable_timing=True)
    wp.synchronize_device(device)
    stream.record_event(start)
    for _ in range(REPLAYS):
        wp.capture_launch(graph, stream=stream)
    stream.record_event(stop)
    wp.synchronize_device(device)
    gpu = 1e3 * wp.get_event_elapsed_time(start, stop) / REPLAYS
    walls = []
    for _ in range(REPLAYS):
        t0 = time.perf_counter()
        wp.capture_launch(graph, stream=stream)
        wp.synchronize_stream(stream)
        walls.append(1e6 * (time.perf_counter() - t0))
    return gpu, float(np.median(walls))


def pieces(device: str, method: str, frames: list[np.ndarray]) -> None:
    """Print the GPU time of each recorded piece of the last frame."""
    follower = PathFollower(method_config(method), device=device)
    for _ in range(2):
        for frame in frames:
            follower.step(frame)
    dframe = follower._frame
    size, crop = dframe._size, dframe._crop
    print(f"\n== {method}, {device}, {frames[0].shape[1]}x{frames[0].shape[0]}: recorded "
          f"pieces of the last frame, {REPLAYS} replays each")  # fmt: skip
    for name, rec in (("horizon", size.horizon), ("crop", crop.segment),
                      ("classify", crop.classify)):  # fmt: skip
        if rec.graph is None:
            print(f"   {name:9s} not recorded")
            continue
        gpu, wall = _replay(rec.graph, device)
        print(f"   {name:9s} GPU {gpu:7.1f} us   launch + wait {wall:7.1f} us")


def kernels(device: str, method: str, frames: list[np.ndarray], n: int) -> None:
    """Print every kernel's, copy's and memset's mean GPU time per frame (eager launches)."""
    follower = PathFollower(method_config(method), device=device)
    follower._frame.scheduler.graphs = False
    for frame in frames:
        follower.step(frame)
    wp.timing_begin(cuda_filter=wp.TIMING_KERNEL | wp.TIMING_MEMCPY | wp.TIMING_MEMSET)
    for i in range(n):
        follower.step(frames[i % len(frames)])
    results = wp.timing_end()
    total: dict[str, float] = defaultdict(float)
    calls: dict[str, int] = defaultdict(int)
    for r in results:
        total[r.name] += r.elapsed
        calls[r.name] += 1
    print(f"\n== {method}, {device}: eager launches, GPU time per frame over {n} frames "
          f"(sum {1e3 * sum(total.values()) / n:.1f} us)")  # fmt: skip
    for name in sorted(total, key=total.get, reverse=True):
        print(f"   {1e3 * total[name] / n:8.1f} us  {calls[name] / n:4.1f} calls  {name}")


def main() -> None:
    """Command-line entry point."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--device", default="cuda:0", help="a CUDA device (default cuda:0)")
    parser.add_argument("--method", default="robust", help="preset (default robust)")
    parser.add_argument("--size", default="320x240", help="frame size WxH")
    parser.add_argument("--frames", type=int, default=90, help="timed frames (eager pass)")
    args = parser.parse_args()
    device = resolve_device(args.device)
    if not wp.get_device(device).is_cuda:
        raise SystemExit(f"--device {device}: this profile needs a CUDA device")
    cv2.setNumThreads(1)
    w, h = (int(v) for v in args.size.lower().split("x"))
    frames = _photos(w, h)
    pieces(device, args.method, frames)
    kernels(device, args.method, frames, args.frames)


if __name__ == "__main__":
    main()
