"""The path class kernels (exanav.kernels.classify) and the follower's device frame, against the
NumPy references of tests/path_refs.py, on every device of ``--device``."""

from __future__ import annotations

import numpy as np
import pytest
import warp as wp

from exanav.kernels import _classify_kernels as _ck
from exanav.kernels import quickshift_device, quickshift_launch, stats
from exanav.kernels.classify import ClassifyBuffers, ShadowParams, merge_models
from exanav.kernels.device import init
from exanav.pipeline.path_following import PathFollower
from exanav.pipeline.path_following import frame as frame_module
from exanav.pipeline.path_following.config import method_config
from exanav.pipeline.path_following.frame import DeviceFrame
from exanav.pipeline.path_following.model import SegmentModels
from exanav.pipeline.path_following.scheduler import Scheduler
from tests.path_refs import (
    ChromaModels,
    blanket_models,
    merge_roi_segments,
    not_a_shadow,
    pairwise_mahalanobis_sq,
    same_surface,
    shadow_match,
)
from tests.scenes import make_scene


def _random_models(rng: np.random.Generator, n: int, zero_frac: float = 0.3):
    mean = np.column_stack([rng.uniform(0, 360, n), rng.uniform(0, 1, n), rng.uniform(0, 1, n)])
    a = rng.normal(size=(n, 3, 3)) * np.array([10.0, 0.05, 0.05])[:, None]
    a *= rng.uniform(0, 3, (n, 1, 1))
    cov = a @ np.swapaxes(a, 1, 2)
    cov[rng.random(n) < zero_frac] = 0.0  # one-pixel segments: repeated eigenvalues
    return mean, cov



def test_merging_kernel_matches_the_numpy_rounds(rng):
    """The closed-form distance and the rounds of exanav.kernels.classify.merge_models."""
    for _ in range(40):
        n = int(rng.integers(1, 40))
        mean, cov = _random_models(rng, n)
        mean[:, 0] = rng.normal(30, 15, n) % 360  # similar hues: several merging rounds
        seg = SegmentModels(rng.integers(1, 500, n).astype(float), mean, cov,
                            rng.integers(0, 50, n).astype(float))  # fmt: skip
        kw = dict(threshold=1.0, min_saturation_for_hue=0.1)
        ref, ref_groups = merge_roi_segments(seg, (100.0, 0.01, 0.01), **kw)
        count, got_mean, got_cov, roi, groups = merge_models(
            seg.mean, seg.cov, seg.count, seg.roi_count, (100.0, 0.01, 0.01), **kw)
        assert [g.tolist() for g in groups] == [g.tolist() for g in ref_groups]
        for got, want in ((count, ref.count), (got_mean, ref.mean), (got_cov, ref.cov),
                          (roi, ref.roi_count)):  # fmt: skip
            np.testing.assert_allclose(got, want, rtol=1e-9, atol=1e-9)
    assert merge_models(mean[:0], cov[:0], np.zeros(0), np.zeros(0), (1.0, 1.0, 1.0))[4] == []
    with pytest.raises(ValueError, match="floor="):
        merge_models(mean, cov, seg.count, seg.roi_count, (1.0, -1.0, 1.0))
    with pytest.raises(ValueError, match=r"must be \(K, 3\)"):
        merge_models(mean[:2], cov, seg.count, seg.roi_count, (1.0, 1.0, 1.0))


@wp.kernel
def _distances_within(packed: wp.array2d[wp.float64], r: wp.vec3d, min_sat: wp.float64,
                      threshold: wp.float64, out: wp.array2d[wp.float64]):  # fmt: skip
    i, j = wp.tid()
    out[i, j] = _ck.packed_distance_within(packed, i, j, r, min_sat, threshold)


@pytest.mark.parametrize("threshold", [0.25, 1.0, 4.0])
def test_the_merging_bound_skips_only_pairs_beyond_the_threshold(device, rng, threshold):
    """A pair the cheap bound skips (INF) is farther than the threshold; others are exact."""
    n, floor = 60, np.array([100.0, 0.01, 0.01])
    mean, cov = _random_models(rng, n)
    mean[:, 0] = rng.normal(30, 40, n) % 360
    packed = np.concatenate([mean, cov.reshape(n, 9)], axis=1)
    out = wp.zeros((n, n), dtype=wp.float64, device=device)
    wp.launch(_distances_within, dim=(n, n),
              inputs=[wp.array(packed, dtype=wp.float64, device=device),
                      wp.vec3d(*np.sqrt(floor)), 0.1, threshold, out], device=device)  # fmt: skip
    got = out.numpy()
    ref = pairwise_mahalanobis_sq(mean, cov, mean, cov, floor, min_saturation_for_hue=0.1)
    skipped = got >= 1e299
    assert skipped.any() and (~skipped).any()
    assert (ref[skipped] > threshold).all()
    np.testing.assert_allclose(got[~skipped], ref[~skipped], rtol=1e-9, atol=1e-12)


def test_below_the_floor_the_distance_is_the_squared_difference(device, rng):
    """Every eigenvalue under 1 (floor units): nothing is floored up, d = |y|^2 exactly."""
    n, floor = 40, np.array([100.0, 0.01, 0.01])
    mean, cov = _random_models(rng, n)
    cov *= 0.005
    packed = np.concatenate([mean, cov.reshape(n, 9)], axis=1)
    out = wp.zeros((n, n), dtype=wp.float64, device=device)
    a = wp.array(packed, dtype=wp.float64, device=device)
    wp.launch(_ck.pairwise_distances, dim=(n, n),
              inputs=[a, a, wp.vec3d(*floor), 0.0, out], device=device)  # fmt: skip
    ref = pairwise_mahalanobis_sq(mean, cov, mean, cov, floor)
    dh = (mean[:, None, 0] - mean[None, :, 0] + 180.0) % 360.0 - 180.0
    y2 = dh**2 / floor[0] + ((mean[:, None, 1:] - mean[None, :, 1:]) ** 2 / floor[1:]).sum(-1)
    r = 1.0 / np.sqrt(floor)
    scaled = (cov[:, None] + cov[None]) * r[:, None] * r[None, :]
    below = np.linalg.eigvalsh(0.5 * (scaled + np.swapaxes(scaled, -1, -2)))[..., -1] < 0.999
    assert below.mean() > 0.5
    np.testing.assert_allclose(out.numpy()[below], y2[below], rtol=1e-12, atol=1e-15)
    np.testing.assert_allclose(out.numpy(), ref, rtol=1e-9, atol=1e-12)


@pytest.mark.parametrize("scale", [0.0, 0.5, 1.0, 1.0 + 1e-12, 1.0 - 1e-12, 2.0])
def test_closed_form_handles_repeated_eigenvalues_at_the_clamp(rng, scale):
    """Equal variances at and around the clamp (one-pixel segments): no merge, one merge."""
    mean = np.array([[10.0, 0.5, 0.5], [10.0, 0.5, 0.5 + 0.5 * np.sqrt(2 * max(scale, 1.0))]])
    cov = np.tile(np.eye(3), (2, 1, 1)) * scale
    ref = pairwise_mahalanobis_sq(mean, cov, mean, cov, (1.0, 1.0, 1.0))
    for threshold in (0.9 * ref[0, 1], 1.1 * ref[0, 1]):
        got = merge_models(mean, cov, np.ones(2), np.ones(2), (1.0, 1.0, 1.0),
                           threshold=threshold)[4]  # fmt: skip
        assert len(got) == (1 if threshold > ref[0, 1] else 2)


def test_counted_statistics_match_the_sized_launch_and_leave_buffers_zero(device):
    init()
    scene = make_scene("curved_left", 96, 72, seed=3)
    rgb = wp.array(scene.image, dtype=wp.uint8, device=device)
    labels, k = quickshift_device(rgb)
    roi = (50, 30, 72, 66)
    ref = stats.segment_stats_device(rgb, labels, k, roi)
    labels_l, n_dev, _keep = quickshift_launch(rgb)
    buffers = stats.StatsBuffers.allocate(96 * 72, device)
    for _ in range(2):  # the second frame reuses the buffers the first one cleared
        table = stats.segment_stats_counted_launch(rgb, labels_l, n_dev, roi, buffers)
        assert int(n_dev.numpy()[0]) == k
        got = stats.SegmentStats.from_table(table.numpy()[:k])
        for name in ("count", "rgb_mean", "hsv_mean", "roi_count"):
            np.testing.assert_array_equal(getattr(got, name), getattr(ref, name))
        np.testing.assert_allclose(got.hsv_cov, ref.hsv_cov, rtol=1e-12, atol=1e-12)
        assert not buffers.sums.numpy().any() and not buffers.moments.numpy().any()
    with pytest.raises(ValueError, match="allocate"):
        stats.segment_stats_counted_launch(
            rgb, labels_l, n_dev, roi, stats.StatsBuffers.allocate(10, device)
        )
    with pytest.raises(ValueError, match="capacity"):
        stats.StatsBuffers.allocate(0, device)


def test_lookup_paints_each_label_value(device, rng):
    init()
    labels = rng.integers(-1, 9, (17, 23)).astype(np.int32)
    values = rng.integers(0, 2, 6).astype(np.uint8)  # labels 6..8 and -1 are outside
    out = stats.lookup_labels_launch(
        wp.array(labels, device=device), wp.array(values, dtype=wp.uint8, device=device)
    ).numpy()
    expected = np.where((labels >= 0) & (labels < 6), values[np.clip(labels, 0, 5)], 0)
    np.testing.assert_array_equal(out, expected)
    with pytest.raises(ValueError, match="values_dev"):
        stats.lookup_labels_launch(wp.array(labels, device=device), wp.zeros(3, device=device))


def _robust_reference(seg, rgb_seg, labels, models_mean, models_cov, models_rgb, p):
    """The classification by the NumPy references (what the kernels must give)."""
    d2 = pairwise_mahalanobis_sq(seg.mean, seg.cov, models_mean, models_cov, p["floor"],
                                 p["min_sat"])  # fmt: skip
    match = d2 <= p["threshold"]
    chroma = ChromaModels(models_rgb)
    veto = np.zeros_like(match)
    if p["veto_shift"] is not None:
        veto = not_a_shadow(rgb_seg, chroma, min_ratio=p["shadow_min_ratio"],
                            min_sum=p["shadow_min_sum"], min_red_shift=p["veto_shift"])  # fmt: skip
    drop = np.zeros(match.shape[1], dtype=bool)
    if p["blanket_rows"] is not None and match.shape[1] > 1:
        blanket = blanket_models(match, labels, p["blanket_rows"])
        if blanket.any() and not blanket.all():
            if p["shadow_tolerance"] is not None and p["veto_shift"] is not None:
                same = same_surface(models_rgb[blanket], models_rgb[~blanket],
                                    tolerance=p["shadow_tolerance"],
                                    max_ratio=p["shadow_max_ratio"],
                                    min_sum=p["shadow_min_sum"],
                                    min_red_shift=p["veto_shift"]).any(axis=1)  # fmt: skip
                blanket[np.flatnonzero(blanket)[same]] = False
            drop = blanket
    is_path = (match & ~veto)[:, ~drop].any(axis=1)
    shadow = np.zeros(len(seg), dtype=bool)
    if p["shadow_tolerance"] is not None:
        shadow = shadow_match(rgb_seg, ChromaModels(models_rgb[~drop]),
                              tolerance=p["shadow_tolerance"], max_ratio=p["shadow_max_ratio"],
                              min_sum=p["shadow_min_sum"], min_ratio=p["shadow_min_ratio"],
                              min_blue_shift=p["shadow_min_blue_shift"])  # fmt: skip
    return is_path | shadow, drop, {"veto": veto[:, ~drop] & match[:, ~drop], "shadow": shadow}


@pytest.mark.parametrize(
    ("veto_shift", "blanket_rows", "tolerance", "blue"),
    [(0.02, 0.5, 0.07, 0.01), (None, 0.5, 0.07, None), (0.0, None, 0.07, -0.01),
     (None, 0.3, None, None), (None, None, None, None)],
)  # fmt: skip
def test_classification_kernels_match_the_references(device, rng, veto_shift, blanket_rows,
                                                      tolerance, blue):  # fmt: skip
    """Equation 4.3, the veto, blankets with their same-surface exception, shadow matches."""
    init()
    frame = make_scene("shadow", 160, 120, seed=3).image
    dev = DeviceFrame(Scheduler(device), blur_ksize=5, quickshift=(2.0, 6.0, 0.5))
    dev.horizon_counts(frame)
    crop = dev.segment(30, (66, 64, 90, 96))
    labels = dev.labels()
    seg = SegmentModels.from_stats(crop.stats)
    rgb_seg = crop.stats.rgb_mean
    k = crop.n_labels
    assert k > 20
    pick = rng.choice(k, 4, replace=False)
    models_mean = seg.mean[pick].copy()
    models_cov = seg.cov[pick] * 4.0
    models_cov[0] = np.diag([1e6, 10.0, 10.0])  # matches everything: a blanket
    # A model twice as bright as segments, less blue (their shadows) or bluer (a veto).
    models_rgb = np.stack([
        [40.0, 170.0, 30.0], rgb_seg[pick[1]] * 2.0 * np.array([1.04, 1.0, 0.9]),
        rgb_seg[pick[2]] * 2.0 * np.array([0.9, 1.0, 1.12]), rgb_seg[pick[3]],
    ])  # fmt: skip
    shadow = None if tolerance is None else ShadowParams(
        tolerance=tolerance, min_ratio=1.5, max_ratio=8.0, min_sum=30.0, min_blue_shift=blue,
        veto_shift=veto_shift)  # fmt: skip
    for case in ("all", "same_surface"):
        if case == "same_surface":  # the blanket has the colour of a model that is none
            models_rgb[0] = models_rgb[3]
        p = dict(floor=(400.0, 0.01, 0.01), min_sat=0.1, threshold=1.0,
                 shadow_tolerance=tolerance, shadow_max_ratio=8.0, shadow_min_ratio=1.5,
                 shadow_min_sum=30.0, shadow_min_blue_shift=blue,
                 veto_shift=None if tolerance is None else veto_shift,
                 blanket_rows=blanket_rows)  # fmt: skip
        is_path, drop, seen = _robust_reference(seg, rgb_seg, labels, models_mean, models_cov,
                                                models_rgb, p)  # fmt: skip
        mask, got_drop = dev.classify(
            models_mean, models_cov, models_rgb, floor=np.array(p["floor"]), threshold=1.0,
            min_saturation_for_hue=0.1, shadow=shadow, blanket_rows=blanket_rows,
        )  # fmt: skip
        np.testing.assert_array_equal(got_drop, drop)
        np.testing.assert_array_equal(mask, is_path.astype(np.uint8)[labels])
        if blanket_rows is not None:  # the test decides something
            assert drop[0] == (case == "all" or tolerance is None or veto_shift is None)
        if p["veto_shift"] is not None and case == "all":
            assert seen["veto"].any()
        if tolerance is not None:
            assert seen["shadow"].any()


def test_classify_buffers_validate(device):
    buffers = ClassifyBuffers(device, segments=8, models=2)
    m, c, rgb = np.zeros((2, 3)), np.zeros((2, 3, 3)), np.zeros((2, 3))
    with pytest.raises(ValueError, match="must be"):
        buffers.stage(m, c, rgb[:1], floor=(1.0, 1.0, 1.0), threshold=1.0,
                      min_saturation_for_hue=0.0)  # fmt: skip
    with pytest.raises(ValueError, match="do not fit"):
        buffers.stage(np.zeros((3, 3)), np.zeros((3, 3, 3)), np.zeros((3, 3)),
                      floor=(1.0, 1.0, 1.0), threshold=1.0, min_saturation_for_hue=0.0)
    with pytest.raises(ValueError, match="floor="):
        buffers.stage(m, c, rgb, floor=(1.0, 0.0, 1.0), threshold=1.0,
                      min_saturation_for_hue=0.0)  # fmt: skip


def test_more_models_than_the_buffers_hold_grow_them(device, monkeypatch):
    monkeypatch.setattr(frame_module, "MODEL_CAPACITY", 1)
    cfg = method_config("thesis", segmenter="quickshift")
    frame = make_scene("tiles", 160, 120, seed=2).image
    small = PathFollower(cfg, device=device).step(frame)
    monkeypatch.undo()
    big = PathFollower(cfg, device=device).step(frame)
    assert small.info["n_models"] == big.info["n_models"] > 1
    np.testing.assert_array_equal(small.mask, big.mask)


@pytest.mark.parametrize("method", ["thesis", "robust"])
def test_tables_larger_than_the_first_copy(method, device, monkeypatch):
    cfg = method_config(method, segmenter="quickshift")
    frame = make_scene("straight", 160, 120, seed=4).image
    a = PathFollower(cfg, device=device).step(frame)
    monkeypatch.setattr(frame_module, "TABLE_PREFIX_ROWS", 8)
    b = PathFollower(cfg, device=device).step(frame)
    assert a.info["n_segments"] > 8
    np.testing.assert_array_equal(a.mask, b.mask)
    assert a.command == b.command


@pytest.mark.parametrize("segmenter", ["graph", "quickshift"])
@pytest.mark.parametrize("method", ["thesis", "robust"])
def test_cpu_and_cuda_schedules_give_identical_answers(cuda_device, method, segmenter):
    """Eager launches on the CPU, recorded graphs replayed on CUDA: the same masks."""
    cfg = method_config(method, segmenter=segmenter, blur="kernels")
    cpu, gpu = PathFollower(cfg, device="cpu"), PathFollower(cfg, device=cuda_device)
    for kind, seed in (("straight", 1), ("curved_right", 2), ("shadow", 3), ("straight", 1)):
        frame = make_scene(kind, 160, 120, seed=seed).image
        a, b = cpu.step(frame), gpu.step(frame)
        np.testing.assert_array_equal(a.mask, b.mask)
        assert a.command == b.command and a.status == b.status


def test_scheduler_graphs_need_cuda():
    with pytest.raises(ValueError, match="needs a CUDA device"):
        Scheduler("cpu", graphs=True)
