"""Time the horizon kernels one by one, and a run-length variant of the Sobel histogram.

Run: ``python bench/profile_horizon.py [--device cuda:0]``. For several row chunks it
prints the time per launch [us] of each of the three horizon kernels
(:mod:`kernels._horizon_kernels`) on the bundled photo at 320x240, and of a variant of
the first that adds each run of equal ``|dy|`` values to the histogram with one atomic
instead of one per pixel (fewer global atomics on a few hot bins). The variant's
histogram and ``|dy|`` image are checked against the kernel's (``same``). CUDA times come
from events around 500 launches; CPU times from the wall clock. Writes nothing.
"""

from __future__ import annotations

import argparse
import time
from collections.abc import Callable

import numpy as np
import warp as wp
from profile_follower import _frame

from kernels import _horizon_kernels as _k
from kernels import horizon
from kernels._color_kernels import grey_milli_at
from kernels._filters_kernels import reflect101_index
from kernels.device import resolve_device

wp.set_module_options({"enable_backward": False})


@wp.kernel
def abs_sobel_y_histogram_runs(
    image: wp.array3d[wp.uint8],
    chunk: int,
    absdy: wp.array2d[wp.uint8],
    hist: wp.array[wp.int32],
):
    """As ``_horizon_kernels.abs_sobel_y_histogram``, one atomic per run of equal values."""
    i, k = wp.tid()
    h = image.shape[0]
    w = image.shape[1]
    up = reflect101_index(i - 1, h)
    down = reflect101_index(i + 1, h)
    start = k * chunk
    stop = wp.min(start + chunk, w)
    left = reflect101_index(start - 1, w)
    up_l = grey_milli_at(image, up, left)
    down_l = grey_milli_at(image, down, left)
    up_c = grey_milli_at(image, up, start)
    down_c = grey_milli_at(image, down, start)
    run_v = int(-1)  # noqa: UP018, RUF046 - Warp: a mutable loop variable
    run_n = int(0)  # noqa: UP018, RUF046 - Warp: a mutable loop variable
    for j in range(start, stop):
        right = reflect101_index(j + 1, w)
        up_r = grey_milli_at(image, up, right)
        down_r = grey_milli_at(image, down, right)
        dy = down_l + 2 * down_c + down_r - up_l - 2 * up_c - up_r
        v = wp.min((wp.abs(dy) + 500) // 1000, 255)
        absdy[i, j] = wp.uint8(v)
        if v == run_v:
            run_n += 1
        else:
            if run_n > 0:
                wp.atomic_add(hist, run_v, run_n)
            run_v = v
            run_n = 1
        up_l = up_c
        up_c = up_r
        down_l = down_c
        down_c = down_r
    if run_n > 0:
        wp.atomic_add(hist, run_v, run_n)


def per_launch_us(fn: Callable[[], object], n: int = 500) -> float:
    """Mean time of ``fn`` [us] over ``n`` calls (CPU: ``n // 10``) after a warm-up."""
    for _ in range(20):
        fn()
    wp.synchronize()
    if not wp.get_device().is_cuda:
        t0 = time.perf_counter()
        for _ in range(n // 10):
            fn()
        return 1e6 * (time.perf_counter() - t0) / (n // 10)
    e0 = wp.Event(enable_timing=True)
    e1 = wp.Event(enable_timing=True)
    wp.record_event(e0)
    for _ in range(n):
        fn()
    wp.record_event(e1)
    wp.synchronize()
    return 1e3 * wp.get_event_elapsed_time(e0, e1) / n


def main() -> None:
    """Command-line entry point."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--device", default=None, help="Warp device (default: auto)")
    args = parser.parse_args()
    frame = _frame(320, 240)
    h, w = frame.shape[:2]
    with wp.ScopedDevice(resolve_device(args.device)):
        image = wp.array(frame, dtype=wp.uint8)
        counts = wp.zeros(h, dtype=wp.int32)
        for chunk in (4, 8, 16, 32):
            dim = (h, -(-w // chunk))
            absdy, absdy2 = (wp.empty((h, w), dtype=wp.uint8) for _ in range(2))
            hist, hist2 = (wp.zeros(256, dtype=wp.int32) for _ in range(2))
            thr = wp.zeros(1, dtype=wp.int32)

            def kernel(image=image, chunk=chunk, dim=dim, absdy=absdy, hist=hist) -> None:
                wp.launch(_k.abs_sobel_y_histogram, dim=dim, inputs=[image, chunk],
                          outputs=[absdy, hist])  # fmt: skip

            def runs(image=image, chunk=chunk, dim=dim, absdy=absdy2, hist=hist2) -> None:
                wp.launch(abs_sobel_y_histogram_runs, dim=dim, inputs=[image, chunk],
                          outputs=[absdy, hist])  # fmt: skip

            kernel()
            runs()
            same = np.array_equal(hist.numpy(), hist2.numpy()) and np.array_equal(
                absdy.numpy(), absdy2.numpy()
            )
            t_kernel, t_runs = per_launch_us(kernel), per_launch_us(runs)
            t_otsu = per_launch_us(
                lambda hist=hist, thr=thr: wp.launch(
                    _k.otsu_threshold, dim=1, inputs=[hist], outputs=[thr]
                )
            )
            t_count = per_launch_us(
                lambda dim=dim, absdy=absdy, thr=thr, chunk=chunk: wp.launch(
                    _k.count_eroded_rows, dim=dim, inputs=[absdy, thr, chunk], outputs=[counts]
                )
            )
            print(f"chunk {chunk:2d}: sobel+hist {t_kernel:6.1f} us, runs {t_runs:6.1f} us "
                  f"(same {same}), otsu {t_otsu:6.1f} us, "
                  f"erode+count {t_count:6.1f} us")  # fmt: skip
        t = per_launch_us(lambda: horizon.horizon_row_counts_launch(image, out=counts), n=200)
        print(f"horizon_row_counts_launch (eager, with its allocations): {t:6.1f} us")


if __name__ == "__main__":
    main()
