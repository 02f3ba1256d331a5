"""Path follower frame time on real photos, cycled: what users run (default settings).

Run: ``.venv/bin/pytest bench/test_bench_follow_photos.py --device all``. Every round
steps the follower on the next of several different real photographs (the labelled
``paths-dev`` images, resized to the case's frame size), so the time includes what a
new scene costs: a different horizon, crop and segment count every frame, not one
photo's caches. The photos come from ``$EXANAV_PHOTOS`` or ``../shared/data/paths-dev/
images``; without them the benchmark skips and says which folder it looked in.

Settings are the defaults (``--method robust``, ``segmenter="auto"``: Quick shift on
CUDA, graph on the CPU), the whole frame, and the same with the online per-segment
classifier (``--method adaptive``), so one run gives the classifier's cost as a ratio.
The median per frame and the per-photo medians go into pytest-benchmark's
``extra_info`` (``--benchmark-json``).
"""

from __future__ import annotations

import os
import platform
import time
from pathlib import Path

import cv2
import numpy as np
import pytest
import warp as wp

from bench._info import git_commit
from exanav.pipeline.path_following import PathFollower
from exanav.pipeline.path_following.config import method_config

SIZES = {"320x240": (320, 240), "640x480": (640, 480)}
CYCLES = 4


def _photo_dir() -> Path:
    env = os.environ.get("EXANAV_PHOTOS")
    if env:
        return Path(env)
    return Path(__file__).resolve().parents[2] / "shared" / "data" / "paths-dev" / "images"


@pytest.fixture(scope="module")
def photos() -> dict[str, np.ndarray]:
    folder = _photo_dir()
    files = sorted(p for p in folder.glob("*") if p.suffix.lower() in (".png", ".jpg", ".jpeg"))
    if len(files) < 3:
        pytest.skip(f"needs 3 or more real photos in {folder} (set EXANAV_PHOTOS); found "
                    f"{len(files)}")
    out = {}
    for p in files:
        bgr = cv2.imread(str(p), cv2.IMREAD_COLOR)
        if bgr is not None:
            out[p.stem] = cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB)
    return out


@pytest.mark.parametrize("method", ["robust", "adaptive"])
@pytest.mark.parametrize("size", list(SIZES))
def test_follow_frame_cycling_real_photos(benchmark, photos, size, method, device):
    cv2.setNumThreads(1)
    frames = [(name, cv2.resize(img, SIZES[size], interpolation=cv2.INTER_AREA))
              for name, img in photos.items()]
    follower = PathFollower(method_config(method), device=device)
    for _, frame in frames:  # compile, fill caches, capture graphs for every shape seen
        follower.step(frame)
    order = [frames[k % len(frames)] for k in range(CYCLES * len(frames))]
    per_photo: dict[str, list[float]] = {name: [] for name, _ in frames}
    it = iter(order)

    def step():
        name, frame = next(it)
        t0 = time.perf_counter()
        result = follower.step(frame)
        per_photo[name].append(1e3 * (time.perf_counter() - t0))
        return result

    result = benchmark.pedantic(step, rounds=len(order), iterations=1, warmup_rounds=0)
    assert result.mask.shape == frames[-1][1].shape[:2]
    name = wp.get_device(device).name if device.startswith("cuda") else (
        f"CPU {platform.processor() or platform.machine()} (1 core)")
    benchmark.extra_info.update(
        device=name, warp=wp.__version__, commit=git_commit(), method=method,
        segmenter=follower.config.segment.algorithm, photos=len(frames), cycles=CYCLES,
        frame_median_ms=round(1e3 * benchmark.stats.stats.median, 4),
        per_photo_median_ms={k: round(float(np.median(v)), 3) for k, v in per_photo.items()},
    )
