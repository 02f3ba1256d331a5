"""Quick shift latency: Warp (per device) against scikit-image, same image and parameters.

Run: ``.venv/bin/pytest bench/test_bench_quickshift.py --device all``. Compilation and
(on CUDA) graph capture happen before the timed region; every timed call ends with
``wp.synchronize_device``. Parameters are the thesis defaults (sigma 2, tau 8, colour in
[0, 1]); scikit-image runs with ``kernel_size=2, max_dist=8, ratio=1, sigma=0,
convert2lab=False`` on the same uint8 image. Groups ``quickshift WxH`` put both in one
table; ``extra_info`` records device, Warp version, commit and segment count.
"""

from __future__ import annotations

import numpy as np
import pytest
import warp as wp

from bench._info import git_commit as _commit
from exanav.kernels import _quickshift as qs
from exanav.kernels import _quickshift_kernels as _k
from exanav.kernels.device import init

SIZES = {"320x240": (240, 320), "640x480": (480, 640)}
SIGMA, TAU, RATIO = 2.0, 8.0, 1.0 / 255.0




@pytest.fixture(scope="module")
def photos() -> dict[str, np.ndarray]:
    """scikit-image's coffee photo, area-resized with OpenCV to each benchmark size."""
    import cv2
    from skimage import data

    src = data.coffee()
    return {name: cv2.resize(src, (w, h), interpolation=cv2.INTER_AREA)
            for name, (h, w) in SIZES.items()}


def _info(benchmark, device: str, k: int) -> None:
    init()
    benchmark.extra_info.update(device=wp.get_device(device).name, device_alias=device,
                                warp=wp.__version__, commit=_commit(), segments=k)


@pytest.mark.parametrize("size", SIZES)
def test_quickshift_warp(benchmark, device, photos, size):
    """Device-array path (density + link + roots + scan + relabel + reading K back)."""
    init()
    img = photos[size]
    with wp.ScopedDevice(device):
        img_dev = wp.array(img, dtype=wp.uint8)
    qs.quickshift_device(img_dev, SIGMA, TAU, ratio=RATIO)  # compile; capture on CUDA
    qs.quickshift_device(img_dev, SIGMA, TAU, ratio=RATIO)

    def run() -> int:
        _, k = qs.quickshift_device(img_dev, SIGMA, TAU, ratio=RATIO)
        wp.synchronize_device(device)
        return k

    benchmark.group = f"quickshift {size}"
    k = benchmark(run)
    labels = qs.quickshift_device(img_dev, SIGMA, TAU, ratio=RATIO)[0].numpy()
    assert k == labels.max() + 1 and 50 < k < 5000
    _info(benchmark, device, k)


@pytest.mark.parametrize("size", SIZES)
def test_quickshift_warp_numpy_roundtrip(benchmark, device, photos, size):
    """Numpy wrapper: upload, the same kernels, download of the labels."""
    img = photos[size]
    qs.quickshift(img, SIGMA, TAU, ratio=RATIO, device=device)

    benchmark.group = f"quickshift {size}"
    labels = benchmark(qs.quickshift, img, SIGMA, TAU, ratio=RATIO, device=device)
    assert labels.shape == img.shape[:2]
    _info(benchmark, device, int(labels.max()) + 1)


@pytest.mark.parametrize("size", SIZES)
def test_quickshift_warp_cpu_two_threads(benchmark, device, photos, size, monkeypatch):
    """CPU backend with density and link rows split over two Python threads."""
    if device != "cpu":
        pytest.skip("row-band threads are a CPU-backend option")
    monkeypatch.setenv("EXANAV_CPU_THREADS", "2")
    if qs.cpu_threads() < 2:
        pytest.skip("one CPU core")
    img = photos[size]
    want = qs.quickshift(img, SIGMA, TAU, ratio=RATIO, device="cpu")
    benchmark.group = f"quickshift {size}"
    labels = benchmark(qs.quickshift, img, SIGMA, TAU, ratio=RATIO, device="cpu")
    np.testing.assert_array_equal(labels, want)
    _info(benchmark, device, int(labels.max()) + 1)


@pytest.mark.parametrize("stage", ["density", "link", "labels"])
def test_quickshift_stage_320x240(benchmark, device, photos, stage):
    """One stage alone at 320x240 (eager launches, no graph, one thread)."""
    init()
    img = photos["320x240"]
    dev = wp.get_device(device)
    h, w = img.shape[:2]
    with wp.ScopedDevice(dev):
        img_dev = wp.array(img, dtype=wp.uint8)
        qs.quickshift_device(img_dev, SIGMA, TAU, ratio=RATIO)
        s = qs._get_scratch(dev, h, w)
        t = qs._get_tables(dev, SIGMA, TAU, RATIO)

    def density() -> None:  # the scatter kernel on CPU, the gather one on CUDA
        qs._launch_density(img_dev, s, t, dev, 1)

    def link() -> None:
        wp.launch(_k.link, dim=(h, w), inputs=[img_dev, s.dens, t.colour_sq, t.link_offsets,
                                               t.host.bound, 0, s.parent, s.root], device=dev)

    def labels() -> None:
        link()  # find_roots needs the root[] reset that link does
        wp.launch(_k.find_roots, dim=h * w, inputs=[s.parent, s.root, s.is_root], device=dev)
        wp.utils.array_scan(s.is_root, s.offsets, inclusive=False)
        wp.launch(_k.relabel, dim=(h, w),
                  inputs=[s.root, s.is_root, s.offsets, s.labels, s.n_labels], device=dev)

    fn = {"density": density, "link": link, "labels": labels}[stage]
    fn()
    wp.synchronize_device(dev)

    def run() -> None:
        fn()
        wp.synchronize_device(dev)

    benchmark.group = "quickshift stages 320x240 (labels includes link)"
    benchmark(run)
    _info(benchmark, device, int(s.n_labels.numpy()[0]))


@pytest.mark.parametrize("size", SIZES)
def test_quickshift_skimage(benchmark, photos, size):
    """The peer: scikit-image quickshift on the CPU, same image and parameters."""
    from skimage.segmentation import quickshift as sk_quickshift

    img = photos[size]
    benchmark.group = f"quickshift {size}"
    labels = benchmark.pedantic(
        sk_quickshift, args=(img,),
        kwargs={"ratio": 1.0, "kernel_size": SIGMA, "max_dist": TAU, "sigma": 0,
                "convert2lab": False},
        rounds=5, iterations=1, warmup_rounds=1,
    )
    benchmark.extra_info.update(device="cpu (scikit-image)", segments=int(labels.max()) + 1,
                                commit=_commit())
