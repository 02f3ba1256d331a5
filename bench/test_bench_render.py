"""Frames per second of the simulator's camera (goal: >= 60 fps at 320x240, one core).

Run: ``.venv/bin/pytest bench/test_bench_render.py --device all``. The ``campus`` world is
baked and the kernel compiled (one warm-up frame) before timing. Each timed call renders
the next of 24 poses along the campus ``short`` route: ``frame`` is the whole
:meth:`exanav.robot.sim.Simulation.render` (host culling and tile binning of the rectangles,
the kernel, synchronisation, copy back to NumPy); ``kernel`` is only the device part.
The peer, in the same session, is OpenCV ``warpPerspective`` of the ground map to the
image through the ground-plane homography (a ground-only renderer without objects, sky,
mip-mapping or detail textures). Outputs are checked after timing; ``extra_info``
records device, Warp and OpenCV versions, the commit and fps. On a shared machine add
``--benchmark-timer time.thread_time`` to time the CPU the render thread used (Warp's CPU
launches run in the calling thread) instead of wall time.
"""

from __future__ import annotations

import itertools
import math

import cv2
import numpy as np
import pytest
import warp as wp

from bench._info import git_commit as _commit
from exanav.robot.sim import CameraConfig, Simulation
from exanav.robot.types import Pose2D

SIZES = ("320x240", "640x480")
ROUNDS = 60




def _poses(sim: Simulation, n: int = 24) -> list[Pose2D]:
    wp_ = sim.route("short").waypoints
    seg = np.linalg.norm(np.diff(wp_, axis=0), axis=1)
    cum = np.concatenate([[0.0], np.cumsum(seg)])
    out = []
    for s in np.linspace(0.0, cum[-1] - 0.1, n):
        k = int(np.searchsorted(cum, s, side="right") - 1)
        d = wp_[k + 1] - wp_[k]
        p = wp_[k] + d * (s - cum[k]) / seg[k]
        out.append(Pose2D(float(p[0]), float(p[1]), math.atan2(d[1], d[0])))
    return out


@pytest.fixture(scope="module", autouse=True)
def one_thread():
    threads = cv2.getNumThreads()
    cv2.setNumThreads(1)
    yield
    cv2.setNumThreads(threads)


def _info(benchmark, device: str, size: str) -> None:
    benchmark.extra_info.update({
        "device": wp.get_device(device).name if device != "cpu" else "cpu (1 core)",
        "warp": wp.__version__, "opencv": cv2.__version__, "commit": _commit(),
        "world": "campus", "size": size,
    })


@pytest.mark.parametrize("size", SIZES)
def test_frame(benchmark, device, size):
    sim = Simulation("campus", seed=0, device=device, camera=CameraConfig().with_size(size))
    poses = itertools.cycle(_poses(sim))
    sim.render(next(poses))  # compile + warm caches
    benchmark.group = f"render campus {size}"
    _info(benchmark, device, size)
    rgb, mask = benchmark.pedantic(lambda: sim.render(next(poses)), rounds=ROUNDS,
                                   warmup_rounds=2)
    benchmark.extra_info["fps_median"] = 1.0 / benchmark.stats.stats.median
    h, w = rgb.shape[:2]
    assert (w, h) == tuple(int(v) for v in size.split("x"))
    assert rgb.std() > 20 and 0.0 < mask.mean() < 1.0


@pytest.mark.parametrize("size", SIZES)
def test_kernel(benchmark, device, size):
    sim = Simulation("campus", seed=0, device=device, camera=CameraConfig().with_size(size))
    renderer = sim._camera.renderer
    cases = []
    for p in _poses(sim):
        rot, origin = sim.camera_config.pose_matrices(p)
        cases.append((rot, origin))
    rects = sim.world.rects
    it = itertools.cycle(cases)

    def kernel():
        rot, origin = next(it)
        out = renderer.render_device(rot, origin, rects, sim._illumination)
        wp.synchronize_device(renderer.device)
        return out

    kernel()
    benchmark.group = f"render campus {size}"
    _info(benchmark, device, size)
    rgb_dev, _ = benchmark.pedantic(kernel, rounds=ROUNDS, warmup_rounds=2)
    benchmark.extra_info["fps_median"] = 1.0 / benchmark.stats.stats.median
    assert rgb_dev.numpy().std() > 20


@pytest.mark.parametrize("size", SIZES)
def test_peer_opencv_ground_warp(benchmark, size):
    sim = Simulation("campus", seed=0, device="cpu", camera=CameraConfig().with_size(size))
    g = sim.world.scene.ground
    model = sim._camera.model
    k = np.array([[model.fx, 0, model.cx - 0.5], [0, model.fy, model.cy - 0.5], [0, 0, 1]])
    # map pixel (c, r) -> world (x0 + c res, y0 + r res, 0) -> image
    to_world = np.array([[g.res_m, 0, g.origin_xy[0]], [0, g.res_m, g.origin_xy[1]], [0, 0, 1]])
    homographies = []
    for p in _poses(sim):
        rot, origin = sim.camera_config.pose_matrices(p)
        r_cw = rot.T
        t_cw = -r_cw @ origin
        h_ground = k @ np.column_stack([r_cw[:, 0], r_cw[:, 1], t_cw])  # z = 0 plane
        homographies.append(h_ground @ to_world)
    it = itertools.cycle(homographies)
    dsize = (model.width, model.height)

    def warp():
        return cv2.warpPerspective(g.color, next(it), dsize, flags=cv2.INTER_LINEAR)

    warp()
    benchmark.group = f"render campus {size}"
    benchmark.extra_info.update({"peer": "cv2.warpPerspective ground only", "size": size,
                                 "opencv": cv2.__version__, "commit": _commit()})
    out = benchmark.pedantic(warp, rounds=ROUNDS, warmup_rounds=2)
    benchmark.extra_info["fps_median"] = 1.0 / benchmark.stats.stats.median
    assert out.shape == (model.height, model.width, 3) and out.std() > 5
