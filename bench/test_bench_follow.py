"""Path follower latency per stage and per frame (thesis figures 4.9 and 4.10).

Run: ``.venv/bin/pytest bench/test_bench_follow.py --device all``. The frame is the
bundled 320x240 gravel-path photograph (``pipeline/data/demo_gravel_path.png``), area-
resized for 640x480. Each case warms up (compilation, caches, CUDA graph capture in the
kernels) before the timed rounds; the follower synchronises the device at every stage
boundary, so stage times add up to the frame time. OpenCV runs on one thread, and Quick
shift's CPU backend on ``EXANAV_CPU_THREADS`` (default 1): "one core" as the goals say.

The run writes a figure-4.10 style table (mean and standard deviation of each stage over
the rounds, N = 66 as in the thesis where that fits in a few seconds) into the
``path follower`` section of ``bench/RESULTS.md``, replacing only that section, with
device name, Warp version and commit. Cases not run this time keep their old rows.
"""

from __future__ import annotations

import platform
import re
import time
from importlib import resources
from pathlib import Path

import cv2
import numpy as np
import pytest
import warp as wp

from bench._info import git_commit as _commit
from exanav.maps.atomic import atomic_write_text
from exanav.pipeline.path_following import STAGES, PathFollower
from exanav.pipeline.path_following.config import method_config

SIZES = {"320x240": (320, 240), "640x480": (640, 480)}
RESULTS = Path(__file__).parent / "RESULTS.md"
BEGIN, END = "<!-- path-follower:begin -->", "<!-- path-follower:end -->"
_rows: dict[tuple[str, str, str], str] = {}
#: Table label of each method: the thesis's rows keep their old label.
_LABEL = {"thesis": "{}", "robust": "{}, robust"}




@pytest.fixture(scope="module")
def frames() -> dict[str, np.ndarray]:
    data = (resources.files("exanav.pipeline.data") / "demo_gravel_path.png").read_bytes()
    rgb = cv2.cvtColor(cv2.imdecode(np.frombuffer(data, np.uint8), cv2.IMREAD_COLOR),
                       cv2.COLOR_BGR2RGB)  # fmt: skip
    return {name: cv2.resize(rgb, size, interpolation=cv2.INTER_AREA)
            for name, size in SIZES.items()}  # fmt: skip


def _device_name(device: str) -> str:
    if device.startswith("cuda"):
        return wp.get_device(device).name
    return f"CPU {platform.processor() or platform.machine()} (1 core)"


@pytest.mark.parametrize("method", ["thesis", "robust"])
@pytest.mark.parametrize("size", list(SIZES))
@pytest.mark.parametrize("segmenter", ["graph", "quickshift"])
def test_follow_frame(benchmark, frames, size, segmenter, method, device):
    cv2.setNumThreads(1)
    follower = PathFollower(method_config(method, segmenter=segmenter), device=device)
    frame = frames[size]
    for _ in range(2):  # compile, fill caches, capture graphs
        warm = follower.step(frame)
    t0 = time.perf_counter()
    follower.step(frame)
    per_frame = time.perf_counter() - t0
    rounds = int(np.clip(4.0 / max(per_frame, 1e-6), 5, 66))
    timings: list[dict[str, float]] = []

    def step():
        result = follower.step(frame)
        timings.append(result.timings_ms)
        return result

    result = benchmark.pedantic(step, rounds=rounds, iterations=1, warmup_rounds=0)
    assert result.status == warm.status and result.mask.shape == frame.shape[:2]
    assert result.n_midpoints > 0
    # Peer in the same run (absolute times drift here): OpenCV's graph segmentation of
    # the whole frame, t = 140, the segmentation step alone of the thesis's laptop path.
    # Without the contrib OpenCV (the GPU machine) there is no peer: "n/a" in the table.
    peer_ms = [float("nan")]
    if hasattr(cv2, "ximgproc"):
        peer = cv2.ximgproc.segmentation.createGraphSegmentation(sigma=0.5, k=140.0,
                                                                 min_size=50)  # fmt: skip
        peer.processImage(frame)
        peer_ms = []
        for _ in range(min(rounds, 20)):
            t0 = time.perf_counter()
            peer.processImage(frame)
            peer_ms.append(1000.0 * (time.perf_counter() - t0))
    benchmark.extra_info["frame_median_ms"] = round(1e3 * benchmark.stats.stats.median, 4)
    table = np.array([[t[k] for k in STAGES] for t in timings])
    mean, std = table.mean(axis=0), table.std(axis=0)
    total = table.sum(axis=1)
    benchmark.extra_info.update(
        device=_device_name(device), warp=wp.__version__, commit=_commit(),
        segmenter=segmenter, method=method, n=len(timings),
        stages_ms={k: round(float(m), 4) for k, m in zip(STAGES, mean, strict=True)},
        segments=result.info["n_segments"],
        peer_graph_ms=None if np.isnan(peer_ms[0]) else round(float(np.median(peer_ms)), 3),
    )  # fmt: skip
    cells = " | ".join(f"{m:.2f} ± {s:.2f}" for m, s in zip(mean, std, strict=True))
    label = _LABEL[method].format(segmenter)
    peer_med = float(np.median(peer_ms))
    peer_cells = ("n/a | n/a" if np.isnan(peer_med)
                  else f"{peer_med:.2f} | {np.median(total) / peer_med:.2f}")  # fmt: skip
    _rows[(device, label, size)] = (
        f"| {_device_name(device)} | {label} | {size} | {cells} | "
        f"**{total.mean():.2f} ± {total.std():.2f}** | {np.median(total):.2f} | "
        f"{peer_cells} | {len(timings)} |"
    )


@pytest.fixture(scope="module", autouse=True)
def _write_results():
    yield
    if not _rows:
        return
    old = RESULTS.read_text() if RESULTS.exists() else "# Benchmark results\n"
    kept: dict[str, str] = {}
    if BEGIN in old and END in old:
        body = old[old.index(BEGIN) : old.index(END)]
        for line in body.splitlines():
            m = re.match(r"\| (.+?) \| ((?:graph|quickshift)(?:, robust)?) \| (\d+x\d+) \|", line)
            if m:
                kept[f"{m[1]}|{m[2]}|{m[3]}"] = line
    for (device, label, size), line in _rows.items():
        kept[f"{_device_name(device)}|{label}|{size}"] = line
    head = " | ".join(STAGES)
    section = "\n".join([
        BEGIN,
        "## Path follower, per stage (thesis figure 4.10)",
        "",
        f"`pytest bench/test_bench_follow.py`; Warp {wp.__version__}, commit {_commit()}; "
        "bundled gravel-path photo; mean ± std [ms] over N frames. The thesis: 59.98 ms "
        "(Core i5 laptop, graph) and 179.1 ms (ION GPU, Quick shift) per frame. "
        "`rgb2hsv` is the frame upload; `rgb2hsv2` is done inside `detect_segments`. "
        "`peer`: OpenCV graph segmentation (t = 140) of the whole frame, median [ms], "
        "same run; `ratio` = median frame / peer (drifts less than absolute times). "
        "`, robust`: `--method robust`, the shadow- and clutter-tolerant method (docs/PATHS.md).",
        "",
        f"| device | segmenter | size | {head} | total | median | peer | ratio | N |",
        "|" + "---|" * (len(STAGES) + 8),
        *[kept[k] for k in sorted(kept)],
        END,
    ])  # fmt: skip
    if BEGIN in old and END in old:
        new = old[: old.index(BEGIN)] + section + old[old.index(END) + len(END) :]
    else:
        new = old.rstrip("\n") + "\n\n" + section + "\n"
    atomic_write_text(RESULTS, new)
