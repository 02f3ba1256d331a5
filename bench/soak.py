"""Soak: a long simulated replay, sampled for memory, per-frame latency and open files.

The 5 m ``square`` route (20 m, closed) is taught once, then one landmark replayer
(:class:`~exanav.pipeline.landmarks.replay.Replayer`) drives it loop after loop for ``--minutes``
of simulated time, in the one run loop, as fast as the CPU allows. The loop runs in
segments of ``--sample-s`` simulated seconds on the same navigator and simulator; after
each segment (its :class:`~exanav.pipeline.runner.RunLog` dropped: a run's log keeps a row per
frame by design, and its size per frame is reported on its own) it samples:

* Python heap in use (``tracemalloc``) and the process's resident memory (VmRSS);
* the median and 95th percentile wall time of a cycle (render, replayer, plant step),
  and its median CPU time (this process's, all threads);
* open file descriptors and threads.

The verdict compares the last sample with the first one after a warm-up segment: the
heap may grow by at most ``HEAP_GROWTH_MB``, resident memory by ``RSS_GROWTH_MB``, file
descriptors and threads not at all; and the median CPU time of a cycle over the last
quarter of the samples may be at most ``LATENCY_DRIFT`` times that over the first
quarter (CPU time, not wall time: on a shared machine the wall time of a cycle follows
the other processes' load, and single segments swing with it).

    .venv/bin/python -m bench.soak --minutes 60 --out bench/runs/faults/soak_60min.json
"""

from __future__ import annotations

import argparse
import gc
import json
import math
import os
import sys
import threading
import time
import tracemalloc
from pathlib import Path
from typing import Any

import numpy as np

from bench._info import git_commit

__all__ = ["HEAP_GROWTH_MB", "LATENCY_DRIFT", "RSS_GROWTH_MB", "main", "soak"]

HEAP_GROWTH_MB = 8.0
RSS_GROWTH_MB = 64.0
LATENCY_DRIFT = 1.5
RATE_HZ = 5.0


class _CycleTimes:
    """A sink that keeps the wall and CPU time between consecutive cycles [s]."""

    def __init__(self) -> None:
        self.wall: list[float] = []
        self.cpu: list[float] = []
        self._last: tuple[float, float] | None = None

    def on_step(self, record: Any) -> None:
        now = (time.perf_counter(), time.process_time())
        if self._last is not None:
            self.wall.append(now[0] - self._last[0])
            self.cpu.append(now[1] - self._last[1])
        self._last = now

    def close(self) -> None:
        """Nothing to release."""


def _rss_mb() -> float:
    """Resident memory of this process [MB] (Linux ``/proc``; NaN elsewhere)."""
    try:
        for line in Path("/proc/self/status").read_text().splitlines():
            if line.startswith("VmRSS:"):
                return int(line.split()[1]) / 1024.0
    except OSError:
        pass
    return math.nan


def _open_fds() -> int:
    try:
        return len(os.listdir("/proc/self/fd"))
    except OSError:
        return -1


def _teach(seed: int, device: str | None) -> tuple[Any, Any]:
    from exanav.pipeline.experiments.landmarks import (
        TEACH_SPEED_M_S,
        default_extractor,
        make_sim,
        teach_route,
    )
    from exanav.pipeline.landmarks.teach import TeachConfig, Teacher

    extractor = default_extractor()
    sim = make_sim("square", 1000 * seed + 1, device)
    teacher = Teacher(extractor, TeachConfig(forward_speed_m_s=TEACH_SPEED_M_S), name="soak",
                      device=device)
    return teach_route(sim, sim.route("square").waypoints, teacher), extractor


def soak(minutes: float, *, seed: int = 0, device: str | None = None,
         sample_s: float = 60.0, progress: bool = False) -> dict[str, Any]:
    """Replay the square for ``minutes`` of simulated time; return samples and a verdict.

    Parameters
    ----------
    minutes : float
        Simulated time [min] (> 0).
    seed : int
        Seeds the teach and the replay simulations.
    device : str, optional
        Warp device.
    sample_s : float
        Simulated seconds per segment, one sample after each (> 0).
    progress : bool
        Print a line per sample on stderr.

    Returns
    -------
    dict
        ``samples`` (per segment: ``t_s``, ``wall_s``, ``frames``, ``loop``, ``heap_mb``,
        ``rss_mb``, ``cycle_ms_median``, ``cycle_ms_p95``, ``cycle_cpu_ms_median``,
        ``fds``, ``threads``),
        ``growth`` (last sample minus the first after warm-up; cycle times as the ratio of
        the last quarter's median to the first quarter's), ``verdict`` and the run's setup.
    """
    from exanav.pipeline.experiments.landmarks import make_sim, replay_config
    from exanav.pipeline.landmarks.replay import Replayer
    from exanav.pipeline.runner import run

    if not (math.isfinite(minutes) and minutes > 0):
        raise ValueError(f"minutes={minutes!r} must be a simulated duration > 0")
    if not (math.isfinite(sample_s) and sample_s > 0):
        raise ValueError(f"sample_s={sample_s!r} must be a duration > 0 [s]")
    route, extractor = _teach(seed, device)
    sim = make_sim("square", 1000 * seed + 2, device)
    total_s = minutes * 60.0
    loops = math.ceil(total_s / (route.length_m / replay_config().speed_m_s)) + 1
    nav = Replayer(route, extractor, replay_config(), device=device,
                   clock=lambda: sim.time_s, loops=loops)
    tracemalloc.start()
    samples: list[dict[str, Any]] = []
    log_bytes_per_frame = None
    start_wall, frames, status = time.perf_counter(), 0, "time"
    while sim.time_s < total_s - 1e-6 and status == "time":
        times = _CycleTimes()
        log = run(nav, sim, rate_hz=RATE_HZ, max_time_s=min(sample_s, total_s - sim.time_s),
                  sinks=[times])
        status = log.stop_reason
        frames += sum(s != "end" for s in log.status)
        if log_bytes_per_frame is None:
            with_log = tracemalloc.get_traced_memory()[0]
            rows = len(log)
            del log
            gc.collect()
            log_bytes_per_frame = (with_log - tracemalloc.get_traced_memory()[0]) / rows
        else:
            del log
            gc.collect()
        cycle = np.asarray(times.wall or [math.nan]) * 1e3
        cpu = np.asarray(times.cpu or [math.nan]) * 1e3
        samples.append({
            "t_s": round(sim.time_s, 3), "wall_s": round(time.perf_counter() - start_wall, 2),
            "frames": frames, "loop": nav.loop,
            "heap_mb": round(tracemalloc.get_traced_memory()[0] / 2**20, 3),
            "rss_mb": round(_rss_mb(), 1),
            "cycle_ms_median": round(float(np.median(cycle)), 2),
            "cycle_ms_p95": round(float(np.percentile(cycle, 95)), 2),
            "cycle_cpu_ms_median": round(float(np.median(cpu)), 2),
            "fds": _open_fds(), "threads": threading.active_count(),
        })
        if progress:
            print(json.dumps(samples[-1]), file=sys.stderr, flush=True)
    tracemalloc.stop()
    return _result(minutes, seed, device, sample_s, samples, status, log_bytes_per_frame,
                   route)


def _drift(samples: list[dict[str, Any]], key: str) -> float:
    """Return the median of ``key`` over the last quarter of samples over the first's."""
    n = max(1, len(samples) // 4)
    first = float(np.median([s[key] for s in samples[:n]]))
    last = float(np.median([s[key] for s in samples[-n:]]))
    return round(last / first, 3)


def _result(minutes: float, seed: int, device: str | None, sample_s: float,
            samples: list[dict[str, Any]], status: str, log_bytes_per_frame: float | None,
            route: Any) -> dict[str, Any]:
    """Return the growth over the run after its warm-up segment, and the verdict."""
    warm = samples[1:] if len(samples) > 2 else samples
    first, last = warm[0], warm[-1]
    growth = {
        "heap_mb": round(last["heap_mb"] - first["heap_mb"], 3),
        "rss_mb": round(last["rss_mb"] - first["rss_mb"], 1),
        "fds": last["fds"] - first["fds"],
        "threads": last["threads"] - first["threads"],
        "cycle_median_ratio": _drift(warm, "cycle_ms_median"),
        "cycle_cpu_median_ratio": _drift(warm, "cycle_cpu_ms_median"),
    }
    verdict = {
        "heap": growth["heap_mb"] <= HEAP_GROWTH_MB,
        "rss": not growth["rss_mb"] > RSS_GROWTH_MB,  # NaN (no /proc) passes
        "fds": growth["fds"] == 0 and growth["threads"] == 0,
        "latency": growth["cycle_cpu_median_ratio"] <= LATENCY_DRIFT,
        "ran_to_the_end": status == "time",
    }
    return {
        "benchmark": "soak", "minutes": minutes, "seed": seed, "device": device or "default",
        "world": "square", "route_length_m": route.length_m, "rate_hz": RATE_HZ,
        "sample_s": sample_s, "stop_reason": status, "commit": git_commit(),
        "log_bytes_per_frame": None if log_bytes_per_frame is None
        else round(log_bytes_per_frame),
        "limits": {"heap_growth_mb": HEAP_GROWTH_MB, "rss_growth_mb": RSS_GROWTH_MB,
                   "latency_drift": LATENCY_DRIFT},
        "growth": growth, "verdict": verdict, "ok": all(verdict.values()), "samples": samples,
    }


def main(argv: list[str] | None = None) -> int:
    """Run the soak from the command line; exit 0 when every check passes."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--minutes", type=float, default=60.0, help="simulated minutes")
    parser.add_argument("--sample-s", type=float, default=60.0,
                        help="simulated seconds between samples")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--device", default=None)
    parser.add_argument("--out", type=Path, default=None, help="write the JSON result here")
    args = parser.parse_args(argv)
    try:
        result = soak(args.minutes, seed=args.seed, device=args.device,
                      sample_s=args.sample_s, progress=True)
    except ValueError as exc:
        parser.error(str(exc))
    text = json.dumps(result, indent=1) + "\n"
    if args.out is not None:
        from exanav.maps.atomic import atomic_write_text

        atomic_write_text(args.out, text)
    print(text, end="")
    return 0 if result["ok"] else 1


if __name__ == "__main__":
    sys.exit(main())
