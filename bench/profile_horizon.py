"""Time the horizon kernels one by one: where the horizon stage's device time goes.

Run: ``python bench/profile_horizon.py [--device cuda:0]``. For several row chunks it
prints the time per launch [us] of each of the three horizon kernels
(:mod:`exanav.kernels._horizon_kernels`: Sobel + histogram, Otsu, erosion + row counts) on the
bundled photo at 320x240, Otsu also as it ran before 2026-12-20 (one bin per load, the
baseline of the eight-bin reads), then the whole eager launch. CUDA times come from events around
500 launches; CPU times from the wall clock. Writes nothing.
"""

from __future__ import annotations

import argparse
import time
from collections.abc import Callable

import warp as wp
from profile_follower import _frame

from exanav.kernels import _horizon_kernels as _k
from exanav.kernels import horizon
from exanav.kernels.device import resolve_device


@wp.kernel
def _otsu_one_bin_per_load(hist: wp.array[wp.int32], threshold: wp.array[wp.int32]):
    """Otsu's threshold as it ran before 2026-12-20 (one bin per load): the baseline."""
    n = wp.float64(0.0)
    total = wp.float64(0.0)
    for b in range(256):
        n += wp.float64(hist[b])
        total += wp.float64(b) * wp.float64(hist[b])
    c1 = wp.float64(0.0)
    m1 = wp.float64(0.0)
    best = wp.float64(0.0)
    t = wp.int32(0)
    for b in range(256):
        c1 += wp.float64(hist[b])
        m1 += wp.float64(b) * wp.float64(hist[b])
        if c1 > wp.float64(0.0) and c1 < n:
            d = n * m1 - total * c1
            sigma = d * d / (c1 * (n - c1))
            if sigma > best:
                best = sigma
                t = b
    threshold[0] = t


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
            absdy = wp.empty((h, w), dtype=wp.uint8)
            hist = wp.zeros(256, dtype=wp.int32)
            thr = wp.zeros(1, dtype=wp.int32)
            t_sobel = per_launch_us(
                lambda dim=dim, chunk=chunk, absdy=absdy, hist=hist: wp.launch(
                    _k.abs_sobel_y_histogram, dim=dim, inputs=[image, chunk],
                    outputs=[absdy, hist],
                )
            )  # fmt: skip
            t_otsu = per_launch_us(
                lambda hist=hist, thr=thr: wp.launch(
                    _k.otsu_threshold, dim=1, inputs=[hist], outputs=[thr]
                )
            )
            t_otsu_old = per_launch_us(
                lambda hist=hist, thr=thr: wp.launch(
                    _otsu_one_bin_per_load, dim=1, inputs=[hist], outputs=[thr]
                )
            )
            t_count = per_launch_us(
                lambda dim=dim, absdy=absdy, thr=thr, chunk=chunk: wp.launch(
                    _k.count_eroded_rows, dim=dim, inputs=[absdy, thr, chunk], outputs=[counts]
                )
            )
            print(f"chunk {chunk:2d}: sobel+hist {t_sobel:6.1f} us, otsu {t_otsu:6.1f} us "
                  f"(one bin per load: {t_otsu_old:6.1f} us), "
                  f"erode+count {t_count:6.1f} us")  # fmt: skip
        t = per_launch_us(lambda: horizon.horizon_row_counts_launch(image, out=counts), n=200)
        print(f"horizon_row_counts_launch (eager, with its allocations): {t:6.1f} us")


if __name__ == "__main__":
    main()
