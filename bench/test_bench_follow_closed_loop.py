"""The closed-loop path navigator's frame latency and cycle cost on simulator frames.

Run: ``.venv/bin/pytest bench/test_bench_follow_closed_loop.py --device all``.

``exanav experiment follow`` applies the navigator's median step time on the device as
the frame-to-command latency in simulated time. This benchmark times what the experiment
and ``exanav follow --sim`` drive: the
:class:`~exanav.pipeline.path_following.navigator.PathNavigator` built by
:meth:`FollowSettings.make_navigator` (the segmentation follower behind the look-ahead
law, with the robot profile's band and gains, and the acquisition scan). It times the
navigator's step on 320x240 frames rendered along the campus south path, without the scan,
as the experiment's latency probe does; and a whole closed-loop cycle (render, navigator,
0.25 s of simulated drive) once the scan has handed over to following, so the CPU and
CUDA latencies the experiment uses can be compared in one table. Each case warms up
(compilation, caches, the scan) before the timed rounds; the output is checked after
timing.
"""

from __future__ import annotations

import numpy as np
import pytest

from exanav.pipeline.experiments.follow import FollowSettings, course_frames, path_line
from exanav.robot.types import Pose2D

# Cycles allowed for the acquisition scan before following: a full scan (90 degrees right,
# 180 left, back to the best view at 0.8 rad/s) takes about 32 cycles at 4 Hz.
_SCAN_CYCLES_MAX = 80


@pytest.fixture(scope="module")
def settings() -> FollowSettings:
    return FollowSettings()


def test_bench_follow_step(benchmark, device, settings):
    """Median step time of the experiment's navigator following: the latency it applies."""
    frames = course_frames(settings, device, n=8)
    nav = settings.make_navigator(device, acquire=False)  # the latency probe's navigator
    for frame in frames[:2]:  # compile and fill caches outside the timed region
        nav.step(frame, Pose2D())
    state = {"k": 0}

    def step():
        frame = frames[state["k"] % len(frames)]
        state["k"] += 1
        return nav.step(frame, Pose2D())

    result = benchmark.pedantic(step, rounds=24, iterations=1, warmup_rounds=0)
    benchmark.extra_info["device"] = device
    assert result.status == "ok"  # frames on the centre line: the look-ahead law steered
    again = nav.step(frames[(state["k"] - 1) % len(frames)], Pose2D())
    assert again.command == result.command  # the timed steps computed the real thing


def test_bench_closed_loop_cycle(benchmark, device, settings):
    """Render + navigator + 0.25 s of simulated drive: one 4 Hz cycle of the experiment."""
    from exanav.robot.sim import Simulation
    from exanav.robot.sim.world import build_world

    world = build_world(settings.world)
    line = path_line(world, settings.path)
    sim = Simulation(world, settings.robot_config(), seed=0, device=device,
                     start=line.pose_at(settings.start_s_m), camera=settings.camera_config())
    nav = settings.make_navigator(device)  # acquire=True: every run begins with the scan

    def cycle() -> str:
        out = nav.step(sim.camera(), sim.odometry_pose)
        sim.step(out.command, 1.0 / settings.rate_hz)
        return out.status

    for _ in range(_SCAN_CYCLES_MAX):  # warm up through the scan, outside the timed region
        if cycle() == "ok":
            break
    assert nav.phase == "follow", f"the scan did not hand over (phase {nav.phase!r})"
    start_s, _ = line.project(sim.true_pose.x, sim.true_pose.y)

    status = benchmark.pedantic(cycle, rounds=16, iterations=1, warmup_rounds=0)
    benchmark.extra_info["device"] = device
    assert status == "ok"
    s, lateral = line.project(sim.true_pose.x, sim.true_pose.y)
    assert s > start_s  # it drove forward along the path while timed
    assert abs(lateral) < line.half_width_m
    assert np.isfinite(sim.true_pose.theta)
