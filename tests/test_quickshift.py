"""Quick shift (exanav.kernels.quickshift) against a NumPy oracle, scikit-image and known answers.

Tolerances:
- vs the NumPy reference of the same discretisation (tests/quickshift_reference.py):
  identical labels, not merely the same partition; the kernels are deterministic and
  use no order-dependent floating-point sums, so there are no float ties to allow for.
- vs the float64 textbook algorithm (reference with exact=True): partition agreement
  >= 99.5 % (measured >= 99.9 %; they differ only where two densities are within ~1e-5
  of a full-weight term, the size of scikit-image's own tie-breaking noise).
- vs scikit-image quickshift(convert2lab=False, sigma=0) where the two algorithms coincide
  (tau <= ceil(3 sigma), so both search every pixel within tau): segment count within
  10 % and partition agreement >= 98 % (measured: identical on these images; residual
  differences can only come from scikit-image's 1e-5 tie-breaking noise).
- With the defaults (sigma 2, tau 8) the link windows differ (scikit-image 13x13, here
  the tau disc), so only the direction is asserted: no more segments than scikit-image.
- CPU and CUDA: identical labels.
"""

from __future__ import annotations

import logging

import numpy as np
import pytest
import warp as wp
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from exanav.kernels import quickshift, quickshift_device
from exanav.kernels._quickshift import build_tables
from exanav.kernels.device import init
from tests.quickshift_reference import partition_agreement, quickshift_reference


@pytest.fixture(autouse=True)
def _warp_ready() -> None:
    init()  # quiet, project cache; tests below also create Warp arrays directly


PARAMS = [(2.0, 8.0, 1 / 255), (1.5, 5.0, 1 / 255), (3.0, 8.0, 3 / 255), (2.0, 10.0, 1.0)]


def _smooth_random(rng: np.random.Generator, h: int, w: int) -> np.ndarray:
    """Random colour blobs: noise box-blurred in NumPy, so segments have structure."""
    noise = rng.integers(0, 256, (h + 4, w + 4, 3)).astype(np.float64)
    acc = np.zeros((h, w, 3))
    for dy in range(5):
        for dx in range(5):
            acc += noise[dy : dy + h, dx : dx + w]
    return (acc / 25).astype(np.uint8)


@pytest.fixture(scope="module")
def natural() -> np.ndarray:
    """A natural 64x64 RGB crop (scikit-image's astronaut, area-downsampled 8x)."""
    from skimage import data

    img = data.astronaut().astype(np.float64)  # 512 x 512
    small = img.reshape(64, 8, 64, 8, 3).mean(axis=(1, 3))
    return np.round(small).astype(np.uint8)


def _quadrants(rng: np.random.Generator, side: int = 16) -> np.ndarray:
    img = np.zeros((2 * side, 2 * side, 3))
    img[:side, :side] = (200, 40, 40)
    img[:side, side:] = (40, 200, 40)
    img[side:, :side] = (40, 40, 200)
    img[side:, side:] = (200, 200, 40)
    return np.clip(img + rng.normal(0.0, 4.0, img.shape), 0, 255).astype(np.uint8)


# --- against the NumPy reference -------------------------------------------------------


@pytest.mark.parametrize(("sigma", "tau", "ratio"), PARAMS)
def test_matches_reference_random(device, rng, sigma, tau, ratio):
    img = _smooth_random(rng, 40, 48)
    got = quickshift(img, sigma, tau, ratio=ratio, device=device)
    want = quickshift_reference(img, sigma, tau, ratio)
    assert got.dtype == np.int32 and got.shape == (40, 48)
    np.testing.assert_array_equal(got, want)


@pytest.mark.parametrize(("sigma", "tau", "ratio"), PARAMS)
def test_matches_reference_natural(device, natural, sigma, tau, ratio):
    got = quickshift(natural, sigma, tau, ratio=ratio, device=device)
    np.testing.assert_array_equal(got, quickshift_reference(natural, sigma, tau, ratio))


@settings(
    max_examples=25, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture]
)
@given(
    h=st.integers(1, 12),
    w=st.integers(1, 12),
    seed=st.integers(0, 2**31),
    sigma=st.sampled_from([0.5, 1.0, 2.0]),
    tau=st.sampled_from([0.5, 1.0, 2.5, 4.0]),
    ratio=st.sampled_from([1 / 255, 0.05, 1.0]),
    levels=st.sampled_from([2, 256]),
)
def test_matches_reference_tiny(device, h, w, seed, sigma, tau, ratio, levels):
    # tiny images, thin strips and single pixels; 2 grey levels force many density ties
    img = np.random.default_rng(seed).integers(0, levels, (h, w, 3)).astype(np.uint8)
    if levels == 2:
        img *= 255
    got = quickshift(img, sigma, tau, ratio=ratio, device=device)
    np.testing.assert_array_equal(got, quickshift_reference(img, sigma, tau, ratio))


def test_quantised_density_agrees_with_float64(natural, rng):
    # checks the discretisation itself (NumPy only): integer density vs float64 exp
    for img in (natural, _smooth_random(rng, 48, 48)):
        for sigma, tau, ratio in PARAMS:
            a = quickshift_reference(img, sigma, tau, ratio)
            b = quickshift_reference(img, sigma, tau, ratio, exact=True)
            assert partition_agreement(a, b) >= 0.995


def test_partition_agreement_helper():
    a = np.array([0, 0, 1, 1, 2, 2])
    assert partition_agreement(a, 5 - a) == 1.0  # renumbered: identical partition
    assert partition_agreement(a, np.zeros(6, int)) == pytest.approx(2 / 6)


# --- against scikit-image ------------------------------------------------------------


@pytest.mark.parametrize(("sigma", "tau", "ratio_sk"), [(3.0, 8.0, 1.0), (2.0, 6.0, 1.0),
                                                        (3.0, 9.0, 2.0)])
def test_matches_skimage_where_windows_coincide(device, natural, sigma, tau, ratio_sk):
    from skimage.segmentation import quickshift as sk_quickshift

    assert tau <= np.ceil(3 * sigma)  # both then search every pixel within tau
    got = quickshift(natural, sigma, tau, ratio=ratio_sk / 255, device=device)
    want = sk_quickshift(natural, ratio=ratio_sk, kernel_size=sigma, max_dist=tau,
                         sigma=0, convert2lab=False)
    k_got, k_want = int(got.max()) + 1, int(want.max()) + 1
    assert abs(k_got - k_want) <= 0.1 * k_want
    assert partition_agreement(got, want) >= 0.98


def test_default_window_gives_no_more_segments_than_skimage(device, natural):
    from skimage.segmentation import quickshift as sk_quickshift

    got = quickshift(natural, device=device)
    want = sk_quickshift(natural, ratio=1.0, kernel_size=2.0, max_dist=8.0, sigma=0,
                         convert2lab=False)
    # the tau disc (radius 8) contains scikit-image's 13x13 link window
    assert 0.5 * (want.max() + 1) <= got.max() + 1 <= want.max() + 1


# --- known answers and invariants ----------------------------------------------------


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_four_noisy_quadrants_give_four_segments(device, seed):
    img = _quadrants(np.random.default_rng(seed))
    labels = quickshift(img, 4.0, 10.0, ratio=0.25, device=device)
    assert labels.max() + 1 == 4
    for quadrant in (labels[:16, :16], labels[:16, 16:], labels[16:, :16], labels[16:, 16:]):
        assert np.unique(quadrant).size == 1
    assert np.unique(labels[::16, ::16]).size == 4


def test_uniform_image_is_one_segment(device):
    img = np.full((20, 30, 3), 77, np.uint8)
    labels = quickshift(img, 2.0, 8.0, device=device)
    assert np.all(labels == 0)


def test_tau_below_one_pixel_makes_every_pixel_a_segment(device, rng):
    img = _smooth_random(rng, 10, 12)
    labels = quickshift(img, 1.0, 0.99, device=device)
    np.testing.assert_array_equal(labels, np.arange(120, dtype=np.int32).reshape(10, 12))


@pytest.mark.parametrize(("sigma", "tau", "ratio"), PARAMS)
def test_labels_contiguous_from_zero(device, rng, sigma, tau, ratio):
    img = rng.integers(0, 256, (33, 47, 3), dtype=np.uint8)
    labels = quickshift(img, sigma, tau, ratio=ratio, device=device)
    k = int(labels.max()) + 1
    np.testing.assert_array_equal(np.unique(labels), np.arange(k))


def test_deterministic_and_caches_do_not_leak_between_shapes(device, rng, natural):
    small = _smooth_random(rng, 24, 20)
    a1 = quickshift(natural, device=device)
    b1 = quickshift(small, 1.5, 5.0, device=device)
    a2 = quickshift(natural, device=device)
    b2 = quickshift(small, 1.5, 5.0, device=device)
    c = quickshift(natural, 3.0, 8.0, ratio=3 / 255, device=device)
    a3 = quickshift(natural, device=device)
    np.testing.assert_array_equal(a1, a2)
    np.testing.assert_array_equal(a1, a3)
    np.testing.assert_array_equal(b1, b2)
    assert not np.array_equal(a1, c)


def test_non_contiguous_input(device, natural):
    flipped = natural[:, ::-1]
    np.testing.assert_array_equal(
        quickshift(flipped, device=device), quickshift(np.ascontiguousarray(flipped), device=device)
    )


# --- device-array variant ------------------------------------------------------------


def test_device_variant_matches_numpy_wrapper(device, natural, rng):
    other = _smooth_random(rng, 64, 64)
    with wp.ScopedDevice(device):
        img_a = wp.array(natural, dtype=wp.uint8)
        img_b = wp.array(other, dtype=wp.uint8)
    for img_dev, img in [(img_a, natural), (img_b, other), (img_a, natural)]:
        labels_dev, k = quickshift_device(img_dev, 2.0, 8.0, ratio=1 / 255)
        assert isinstance(labels_dev, wp.array)
        assert labels_dev.dtype == wp.int32 and labels_dev.shape == (64, 64)
        assert str(labels_dev.device) == str(img_dev.device)
        got = labels_dev.numpy()
        np.testing.assert_array_equal(got, quickshift(img, device=device))
        assert k == int(got.max()) + 1
    # the same buffer with new contents (the graph on CUDA must read the new pixels)
    img_a.assign(other)
    labels_dev, k = quickshift_device(img_a, 2.0, 8.0, ratio=1 / 255)
    np.testing.assert_array_equal(labels_dev.numpy(), quickshift(other, device=device))


def test_graph_replay_path(monkeypatch, natural, rng):
    # The CUDA path (eager first frame, capture, replay keyed by input buffer, LRU of
    # graphs) run on Warp's CPU graph capture, so it is exercised without a GPU.
    import exanav.kernels._quickshift as qs

    images = [natural] + [_smooth_random(rng, 64, 64) for _ in range(qs._CACHE_GRAPHS + 1)]
    want = [quickshift(img, device="cpu") for img in images]
    monkeypatch.setattr(qs, "_use_graph", lambda device: True)
    with wp.ScopedDevice("cpu"):
        buffers = [wp.array(img, dtype=wp.uint8) for img in images]
    for _ in range(2):  # second pass: evicted graphs are captured again
        for buf, expected in zip(buffers, want, strict=True):
            labels_dev, k = quickshift_device(buf)
            np.testing.assert_array_equal(labels_dev.numpy(), expected)
            assert k == expected.max() + 1
    buffers[0].assign(images[1])  # same buffer, new pixels: the replay reads them
    np.testing.assert_array_equal(quickshift_device(buffers[0])[0].numpy(), want[1])
    np.testing.assert_array_equal(quickshift(images[2], device="cpu"), want[2])  # upload path
    scratch = qs._get_scratch(wp.get_device("cpu"), 64, 64)
    assert 0 < len(scratch.graphs) <= qs._CACHE_GRAPHS
    # every graph captured, with the copy of K to the host inside it
    assert all(graph is not None and copies for graph, _, copies in scratch.graphs.values())


def test_graph_capture_failure_falls_back_to_launches(monkeypatch, rng, caplog):
    import exanav.kernels._quickshift as qs

    img = _smooth_random(rng, 30, 31)  # a shape no other test uses: no cached graph
    want = quickshift(img, device="cpu")

    class FailingCapture:
        def __init__(self, *args, **kwargs):
            pass

        def __enter__(self):
            raise RuntimeError("capture not supported here")

        def __exit__(self, *exc):
            return False

    monkeypatch.setattr(qs, "_use_graph", lambda device: True)
    monkeypatch.setattr(qs.wp, "ScopedCapture", FailingCapture)
    with caplog.at_level(logging.WARNING, logger="exanav.kernels._quickshift"):
        for _ in range(3):
            np.testing.assert_array_equal(quickshift(img, device="cpu"), want)
            with wp.ScopedDevice("cpu"):
                labels_dev, k = quickshift_device(wp.array(img, dtype=wp.uint8))
            np.testing.assert_array_equal(labels_dev.numpy(), want)
            assert k == want.max() + 1
    assert "graph capture failed" in caplog.text


def test_cpu_and_cuda_give_identical_labels(cuda_device, rng, natural):
    photo_like = np.repeat(np.repeat(natural, 2, axis=0), 2, axis=1)  # 128 x 128
    for img in (photo_like, _smooth_random(rng, 120, 160), rng.integers(0, 256, (50, 70, 3),
                                                                        dtype=np.uint8)):
        for sigma, tau, ratio in PARAMS:
            cpu = quickshift(img, sigma, tau, ratio=ratio, device="cpu")
            gpu = quickshift(img, sigma, tau, ratio=ratio, device=cuda_device)
            np.testing.assert_array_equal(cpu, gpu)


def test_cpu_threads_give_identical_labels(monkeypatch, natural, rng):
    img = np.tile(natural, (2, 3, 1))  # 128 x 192
    one = quickshift(img, device="cpu")
    monkeypatch.setenv("EXANAV_CPU_THREADS", "2")
    from exanav.kernels._quickshift import cpu_threads

    if cpu_threads() < 2:
        pytest.skip("one CPU core: threads are capped at the core count")
    np.testing.assert_array_equal(quickshift(img, device="cpu"), one)
    small = _smooth_random(rng, 20, 24)  # bands narrower than the window
    for sigma, tau, ratio in PARAMS:
        np.testing.assert_array_equal(quickshift(small, sigma, tau, ratio=ratio, device="cpu"),
                                      quickshift_reference(small, sigma, tau, ratio))


@pytest.mark.parametrize("threads", ["1", "2"])
def test_gather_density_kernel_matches_reference(monkeypatch, natural, rng, threads):
    # CUDA's gather density kernel, run on the CPU (the CPU normally uses the scatter one)
    import exanav.kernels._quickshift as qs

    monkeypatch.setattr(qs, "_scatter_density", lambda device: False)
    monkeypatch.setenv("EXANAV_CPU_THREADS", threads)
    img = _smooth_random(rng, 40, 48)
    for sigma, tau, ratio in PARAMS:
        for image in (natural, img):
            got = quickshift(image, sigma, tau, ratio=ratio, device="cpu")
            np.testing.assert_array_equal(got, quickshift_reference(image, sigma, tau, ratio))


def test_cpu_threads_env_validated(monkeypatch):
    from exanav.kernels._quickshift import cpu_threads

    monkeypatch.setenv("EXANAV_CPU_THREADS", "two")
    with pytest.raises(ValueError, match="EXANAV_CPU_THREADS"):
        cpu_threads()
    monkeypatch.setenv("EXANAV_CPU_THREADS", "0")
    with pytest.raises(ValueError, match="EXANAV_CPU_THREADS"):
        cpu_threads()


# --- tables ----------------------------------------------------------------------------


def test_tables_cover_exactly_the_tau_disc():
    t = build_tables(2.0, 8.0, 1 / 255)
    assert t.radius == 6
    off = t.link_offsets
    assert np.all(off[:, 2] == off[:, 0] ** 2 + off[:, 1] ** 2)
    assert np.all(np.diff(off[:, 2]) >= 0)  # sorted by spatial distance
    disc = [(r, c) for r in range(-9, 10) for c in range(-9, 10) if 0 < r * r + c * c <= 64]
    assert sorted(map(tuple, off[:, :2].tolist())) == sorted(disc)
    assert t.bound > t.tau_sq == 64.0
    assert t.scale == 2.0**23  # 169 * 2**23 < 2**31 <= 169 * 2**24


# --- bad input ---------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("image", "match"),
    [
        (np.zeros((8, 8), np.uint8), "image.*grey"),
        (np.zeros((8, 8, 4), np.uint8), "image.*shape"),
        (np.zeros((8, 8, 3), np.float32), "image.*dtype float32"),
        (np.zeros((8, 8, 3), np.uint16), "image.*dtype uint16"),
        (np.zeros((0, 8, 3), np.uint8), "image is empty"),
        (np.zeros((8, 0, 3), np.uint8), "image is empty"),
        ([[[0, 0, 0]]], "image must be a numpy array"),
    ],
)
def test_bad_image(image, match):
    with pytest.raises(ValueError, match=match):
        quickshift(image, device="cpu")


@pytest.mark.parametrize("name", ["sigma", "tau", "ratio"])
@pytest.mark.parametrize("value", [0.0, -1.0, float("nan"), float("inf"), True, "2"])
def test_bad_parameters(name, value):
    kwargs = {"sigma": 2.0, "tau": 8.0, "ratio": 1 / 255, name: value}
    with pytest.raises(ValueError, match=f"{name}="):
        quickshift(np.zeros((4, 4, 3), np.uint8), device="cpu", **kwargs)


def test_sigma_and_tau_too_large():
    with pytest.raises(ValueError, match="sigma=500"):
        quickshift(np.zeros((4, 4, 3), np.uint8), 500, device="cpu")
    with pytest.raises(ValueError, match="tau=300"):
        quickshift(np.zeros((4, 4, 3), np.uint8), 2, 300, device="cpu")


def test_device_variant_bad_input():
    img = np.zeros((8, 8, 3), np.uint8)
    with pytest.raises(ValueError, match=r"image_dev must be a wp\.array"):
        quickshift_device(img)
    with pytest.raises(ValueError, match="image_dev has shape"):
        quickshift_device(wp.zeros((8, 8), dtype=wp.uint8, device="cpu"))
    with pytest.raises(ValueError, match="image_dev has shape"):
        quickshift_device(wp.zeros((8, 8, 3), dtype=wp.float32, device="cpu"))
    with pytest.raises(ValueError, match="image_dev is empty"):
        quickshift_device(wp.zeros((0, 8, 3), dtype=wp.uint8, device="cpu"))
    with pytest.raises(ValueError, match="tau="):
        quickshift_device(wp.zeros((8, 8, 3), dtype=wp.uint8, device="cpu"), 2.0, -1.0)
