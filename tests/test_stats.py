import numpy as np
import pytest
import warp as wp

from exanav.kernels.stats import (
    SegmentStats,
    segment_stats,
    segment_stats_device,
    segment_stats_launch,
)
from tests.kernel_refs import TOL, hsv_reference, natural_images, wrap_deg


def _reference(rgb, labels, roi, n_labels):
    """Per-label statistics in float64 NumPy from the definitions (thesis eq. 4.2)."""
    r0, c0, r1, c1 = roi
    pix_hsv = hsv_reference(rgb)
    inside = np.zeros(labels.shape, bool)
    inside[r0:r1, c0:c1] = True
    out = {k: [] for k in ("count", "rgb_mean", "hsv_mean", "hsv_cov", "roi_count")}
    for k in range(n_labels):
        m = labels == k
        n = int(m.sum())
        out["count"].append(n)
        out["roi_count"].append(int((m & inside).sum()))
        if n == 0:
            out["rgb_mean"].append(np.zeros(3))
            out["hsv_mean"].append(np.zeros(3))
            out["hsv_cov"].append(np.zeros((3, 3)))
            continue
        mu = rgb[m].astype(np.float64).mean(axis=0)
        mu_hsv = hsv_reference(mu)
        d = pix_hsv[m] - mu_hsv
        d[:, 0] = wrap_deg(d[:, 0])
        cov = d.T @ d / (n - 1) if n > 1 else np.zeros((3, 3))
        out["rgb_mean"].append(mu)
        out["hsv_mean"].append(mu_hsv)
        out["hsv_cov"].append(cov)
    return {k: np.array(v) for k, v in out.items()}


def _assert_matches(stats: SegmentStats, ref: dict) -> None:
    np.testing.assert_array_equal(stats.count, ref["count"])
    np.testing.assert_array_equal(stats.roi_count, ref["roi_count"])
    frac = np.divide(ref["roi_count"], ref["count"], out=np.zeros(len(ref["count"])),
                     where=ref["count"] > 0)  # fmt: skip
    np.testing.assert_allclose(stats.roi_fraction, frac, rtol=1e-15)
    rel = TOL["stats_rel"]
    np.testing.assert_allclose(stats.rgb_mean, ref["rgb_mean"], rtol=rel, atol=1e-9)
    np.testing.assert_allclose(stats.hsv_mean, ref["hsv_mean"], rtol=rel, atol=1e-9)
    scale = np.abs(ref["hsv_cov"]).max()
    np.testing.assert_allclose(stats.hsv_cov, ref["hsv_cov"], rtol=rel, atol=rel * scale)


def _grid_labels(shape, cell):
    rows = np.arange(shape[0])[:, None] // cell
    cols = np.arange(shape[1])[None, :] // cell
    return (rows * (-(-shape[1] // cell)) + cols).astype(np.int32)


def test_random_image_and_random_labels(device, rng):
    rgb = rng.integers(0, 256, (45, 70, 3), dtype=np.uint8)
    labels = rng.integers(0, 9, (45, 70)).astype(np.int32)  # short runs: many flushes
    roi = (30, 10, 45, 60)
    stats = segment_stats(rgb, labels, roi, device=device)
    _assert_matches(stats, _reference(rgb, labels, roi, 9))


def test_natural_images_with_segment_like_labels(device):
    from skimage.segmentation import slic

    for img in natural_images().values():
        labels = slic(img, n_segments=150, start_label=0).astype(np.int32)
        h, w = labels.shape
        roi = (h - h // 4, w // 4, h, 3 * w // 4)
        k = int(labels.max()) + 1
        _assert_matches(segment_stats(img, labels, roi, device=device),
                        _reference(img, labels, roi, k))  # fmt: skip


def test_hue_wraps_around_red(device, rng):
    # hues 350 and 10 degrees: mean near 0, spread 10 degrees, not 170
    rgb = np.zeros((4, 10, 3), np.uint8)
    rgb[:, :5] = (255, 0, 43)  # H = 360 - 60 * 43 / 255 = 349.9
    rgb[:, 5:] = (255, 43, 0)  # H = 10.1
    labels = np.zeros((4, 10), np.int32)
    stats = segment_stats(rgb, labels, device=device)
    assert stats.hsv_mean[0, 0] == pytest.approx(0.0, abs=1e-9)
    expect_var = 10.117647 ** 2 * 40 / 39
    assert stats.hsv_cov[0, 0, 0] == pytest.approx(expect_var, rel=1e-6)
    _assert_matches(stats, _reference(rgb, labels, (0, 0, 4, 10), 1))


def test_covariance_is_symmetric_positive_semidefinite(device, rng):
    img = natural_images()["coffee"]
    labels = _grid_labels(img.shape[:2], 16)
    stats = segment_stats(img, labels, device=device)
    np.testing.assert_array_equal(stats.hsv_cov, np.swapaxes(stats.hsv_cov, 1, 2))
    eig = np.linalg.eigvalsh(stats.hsv_cov)
    assert eig.min() >= -1e-9 * np.abs(eig).max()


def test_empty_labels_single_pixels_and_roi_fractions(device):
    rgb = np.zeros((4, 4, 3), np.uint8)
    rgb[0, 0] = (10, 200, 30)
    labels = np.zeros((4, 4), np.int32)
    labels[0, 0] = 2  # a one-pixel segment; label 1 is unused
    stats = segment_stats(rgb, labels, (0, 0, 2, 2), n_labels=4, device=device)
    np.testing.assert_array_equal(stats.count, [15, 0, 1, 0])
    np.testing.assert_array_equal(stats.roi_count, [3, 0, 1, 0])
    np.testing.assert_allclose(stats.roi_fraction, [0.2, 0, 1, 0])
    np.testing.assert_array_equal(stats.hsv_cov[1:], 0)
    np.testing.assert_array_equal(stats.rgb_mean[2], (10, 200, 30))
    assert stats.n_labels == 4
    whole = segment_stats(rgb, labels, device=device)
    np.testing.assert_array_equal(whole.roi_fraction, [1, 0, 1])


def test_device_variant_and_out_of_range_labels_ignored(device, rng):
    rgb = rng.integers(0, 256, (20, 40, 3), dtype=np.uint8)
    labels = _grid_labels((20, 40), 8)
    k = int(labels.max()) + 1
    rgb_dev = wp.array(rgb, device=device)
    got = segment_stats_device(rgb_dev, wp.array(labels, device=device), k, (10, 0, 20, 40))
    _assert_matches(got, _reference(rgb, labels, (10, 0, 20, 40), k))
    # the device variant cannot raise on values: labels >= n_labels or < 0 are skipped
    bad = labels.copy()
    bad[0, :8] = k + 5
    bad[1, :8] = -1
    skipped = segment_stats_device(rgb_dev, wp.array(bad, device=device), k)
    assert skipped.count[0] == got.count[0] - 16
    assert skipped.count.sum() == 20 * 40 - 16


@pytest.mark.parametrize("chunk", [1, 3, 8, 1000])
def test_results_do_not_depend_on_the_row_chunk(device, rng, monkeypatch, chunk):
    import exanav.kernels.stats as stats_module

    rgb = rng.integers(0, 256, (23, 41, 3), dtype=np.uint8)
    labels = (_grid_labels((23, 41), 5) + rng.integers(0, 2, (23, 41))).astype(np.int32)
    k = int(labels.max()) + 1
    monkeypatch.setattr(stats_module, "RUN_CHUNK_CPU", chunk)
    monkeypatch.setattr(stats_module, "RUN_CHUNK_CUDA", chunk)
    _assert_matches(segment_stats(rgb, labels, (5, 5, 20, 30), device=device),
                    _reference(rgb, labels, (5, 5, 20, 30), k))  # fmt: skip


def test_launch_part_replays_under_graph_capture(device, rng):
    img = natural_images()["chelsea"][:120, :160]
    labels = _grid_labels(img.shape[:2], 10)
    k = int(labels.max()) + 1
    rgb_dev = wp.array(np.ascontiguousarray(img), device=device)
    lab_dev = wp.array(labels, device=device)
    table = wp.zeros((k, 18), dtype=wp.float64, device=device)
    segment_stats_launch(rgb_dev, lab_dev, k, (60, 0, 120, 160), out=table)  # load modules
    with wp.ScopedCapture(device=device) as capture:
        segment_stats_launch(rgb_dev, lab_dev, k, (60, 0, 120, 160), out=table)
    for frame in (img, img[::-1]):
        rgb_dev.assign(np.ascontiguousarray(frame))
        wp.capture_launch(capture.graph)
        got = SegmentStats.from_table(table.numpy())
        _assert_matches(got, _reference(np.ascontiguousarray(frame), labels, (60, 0, 120, 160), k))
    with pytest.raises(ValueError, match=r"table must have shape \(K, 18\)"):
        SegmentStats.from_table(np.zeros((3, 17)))


def test_cpu_and_cuda_agree(cuda_device):
    img = natural_images()["astronaut"]
    labels = _grid_labels(img.shape[:2], 12)
    cpu = segment_stats(img, labels, (200, 50, 256, 200), device="cpu")
    gpu = segment_stats(img, labels, (200, 50, 256, 200), device=cuda_device)
    np.testing.assert_array_equal(cpu.count, gpu.count)
    np.testing.assert_array_equal(cpu.rgb_mean, gpu.rgb_mean)
    np.testing.assert_array_equal(cpu.roi_count, gpu.roi_count)
    np.testing.assert_allclose(cpu.hsv_mean, gpu.hsv_mean, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(cpu.hsv_cov, gpu.hsv_cov, rtol=1e-10, atol=1e-12)


RGB = np.zeros((10, 12, 3), np.uint8)
LAB = np.zeros((10, 12), np.int32)


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"roi": (0, 0, 11, 12)}, r"roi=\(0, 0, 11, 12\) is outside the 10x12 image"),
        ({"roi": (-1, 0, 5, 5)}, r"roi=\(-1, 0, 5, 5\) is outside"),
        ({"roi": (5, 5, 5, 8)}, r"roi=\(5, 5, 5, 8\) is outside the 10x12 image or empty"),
        ({"roi": (0, 0, 5)}, r"roi=\(0, 0, 5\) must be 4 ints"),
        ({"roi": (0, 0, 5.0, 5)}, r"must be 4 ints"),
        ({"roi": 3}, r"roi=3 must be 4 ints"),
        ({"n_labels": 0}, r"n_labels=0 must be an int >= 1"),
        ({"n_labels": 2**31}, r"n_labels=2147483648 is more than 16777216; relabel"),
        ({"labels": LAB + 3, "n_labels": 2}, r"labels has value 3 but n_labels=2"),
        ({"labels": LAB - 1}, r"labels has a negative value \(-1\)"),
        ({"labels": LAB[:, :5]}, r"labels must have the image's shape \(10, 12\)"),
        ({"labels": LAB.astype(float)}, r"labels has dtype float64; pass an integer"),
        ({"rgb": RGB / 255.0}, r"rgb has dtype float64; pass uint8"),
        ({"rgb": RGB[:0]}, r"rgb is empty"),
        ({"rgb": RGB[..., 0]}, r"rgb must be an RGB image of shape \(H, W, 3\)"),
    ],
)
def test_bad_input_names_the_argument(kwargs, match):
    args = {"rgb": RGB, "labels": LAB, **kwargs}
    with pytest.raises(ValueError, match=match):
        segment_stats(args.pop("rgb"), args.pop("labels"), device="cpu", **args)


def test_device_variant_rejects_mismatched_arrays():
    rgb = wp.zeros((10, 12, 3), dtype=wp.uint8, device="cpu")
    with pytest.raises(ValueError, match=r"labels_dev has shape \(10, 11\) but rgb_dev is"):
        segment_stats_device(rgb, wp.zeros((10, 11), dtype=wp.int32, device="cpu"), 3)
    with pytest.raises(ValueError, match=r"labels_dev must be a 2-D warp array of int32"):
        segment_stats_device(rgb, wp.zeros((10, 12), dtype=wp.int64, device="cpu"), 3)
