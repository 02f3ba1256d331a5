"""The fused follower frame (pipeline.path_following.fused) and its kernels.

The fused frame must give exactly the unfused follower's answers: on the CPU its launches
run eagerly (CI), on CUDA as recorded graphs (``--device all`` on the GPU machine).
"""

from __future__ import annotations

import numpy as np
import pytest
import warp as wp

from kernels import stats
from kernels.device import init
from kernels import quickshift_device, quickshift_launch
from pipeline.path_following import PathFollower
from pipeline.path_following.config import method_config
from pipeline.path_following.distance import (
    pairwise_closed_form,
    pairwise_host,
    pairwise_numpy,
)
from tests.scenes import make_scene


def _random_models(rng: np.random.Generator, n: int, zero_frac: float = 0.3):
    mean = np.column_stack([rng.uniform(0, 360, n), rng.uniform(0, 1, n), rng.uniform(0, 1, n)])
    a = rng.normal(size=(n, 3, 3)) * np.array([10.0, 0.05, 0.05])[:, None]
    a *= rng.uniform(0, 3, (n, 1, 1))
    cov = a @ np.swapaxes(a, 1, 2)
    cov[rng.random(n) < zero_frac] = 0.0  # one-pixel segments: repeated eigenvalues
    return mean, cov


@pytest.mark.parametrize("floor", [(400.0, 0.01, 0.01), (1.0, 1e-4, 1e-4), (1e4, 1.0, 1.0)])
def test_closed_form_distances_match_the_eigh_reference(rng, floor):
    ma, ca = _random_models(rng, 41)
    mb, cb = _random_models(rng, 7)
    ref = pairwise_numpy(ma, ca, mb, cb, floor, 0.1)
    got = pairwise_closed_form(ma, ca, mb, cb, floor, 0.1)
    np.testing.assert_allclose(got, ref, rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(pairwise_host(ma, ca, mb, cb, floor, 0.1), ref, rtol=1e-9)
    small = pairwise_host(ma[:2], ca[:2], mb[:3], cb[:3], floor, 0.1)  # the reference path
    np.testing.assert_array_equal(small, ref[:2, :3])


@pytest.mark.parametrize("scale", [0.0, 0.5, 1.0, 1.0 + 1e-12, 1.0 - 1e-12, 2.0])
def test_closed_form_handles_repeated_eigenvalues_at_the_clamp(rng, scale):
    mean = rng.uniform(0, 1, (6, 3))
    cov = np.tile(np.eye(3), (6, 1, 1)) * scale
    ref = pairwise_numpy(mean, cov, mean[::-1], cov, (1.0, 1.0, 1.0))
    got = pairwise_closed_form(mean, cov, mean[::-1], cov, (1.0, 1.0, 1.0))
    np.testing.assert_allclose(got, ref, rtol=1e-12, atol=1e-15)
    # Two equal eigenvalues straddling nothing, one far: a rank-one covariance.
    v = rng.normal(size=3)
    one = np.outer(v, v)[None].repeat(6, axis=0)
    np.testing.assert_allclose(
        pairwise_closed_form(mean, one, mean[::-1], one, (0.5, 0.5, 0.5)),
        pairwise_numpy(mean, one, mean[::-1], one, (0.5, 0.5, 0.5)),
        rtol=1e-9,
        atol=1e-12,
    )


def test_closed_form_rejects_bad_input(rng):
    m, c = _random_models(rng, 3)
    with pytest.raises(ValueError, match="floor="):
        pairwise_closed_form(m, c, m, c, (1.0, 0.0, 1.0))
    with pytest.raises(ValueError, match=r"must be \(N, 3\) and \(N, 3, 3\)"):
        pairwise_closed_form(m, c[:2], m, c, (1.0, 1.0, 1.0))
    assert pairwise_closed_form(m[:0], c[:0], m, c, (1.0, 1.0, 1.0)).shape == (0, 3)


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


@pytest.mark.parametrize("method", ["thesis", "robust"])
def test_fused_frames_give_the_unfused_answers(method, device):
    """A sequence whose horizon rows change: each row's graph is recorded and replayed."""
    cfg = method_config(method, segmenter="quickshift")
    plain = PathFollower(cfg, device=device, fused=False)
    fused = PathFollower(cfg, device=device, fused=True)
    frames = [make_scene(k, 160, 120, seed=s).image
              for k, s in (("straight", 1), ("curved_right", 2), ("shadow", 3))]  # fmt: skip
    # The same view tilted: sky rows pushed in at the top move the horizon down.
    lowered = np.concatenate([np.repeat(frames[0][:1], 14, axis=0), frames[0][:-14]])
    frames += [lowered, frames[1][:, ::-1].copy(), frames[0], lowered, frames[2]]
    rows = set()
    for frame in frames:
        a, b = plain.step(frame), fused.step(frame)
        rows.add(a.horizon_row)
        assert a.horizon_row == b.horizon_row
        assert a.info == b.info
        np.testing.assert_array_equal(a.mask, b.mask)
        np.testing.assert_array_equal(a.contour, b.contour)
        assert a.command == b.command and a.status == b.status
    assert b.timings_ms["blur"] == 0.0 and b.timings_ms["segment"] > 0.0  # blur is fused
    if method == "thesis":
        assert len(rows) > 1  # the sequence exercises more than one crop graph


def test_fused_needs_quickshift(device):
    with pytest.raises(ValueError, match="fused=True needs the quickshift segmenter"):
        PathFollower(method_config("thesis", segmenter="graph"), device=device, fused=True)


def test_fused_all_black_frame_is_no_path(device):
    follower = PathFollower(method_config("thesis", segmenter="quickshift"), device=device,
                            fused=True)  # fmt: skip
    out = follower.step(np.zeros((120, 160, 3), np.uint8))
    assert out.status == "no_path" and out.v == 0.0 and out.w == 0.0
    assert not out.mask.any()


def test_fused_tables_larger_than_the_speculative_copy(device, monkeypatch):
    """K above TABLE_PREFIX_ROWS takes the second copy; the answers do not change."""
    from pipeline.path_following import fused as fused_module

    monkeypatch.setattr(fused_module, "TABLE_PREFIX_ROWS", 8)
    cfg = method_config("robust", segmenter="quickshift")
    frame = make_scene("tiles", 160, 120, seed=4).image
    a = PathFollower(cfg, device=device, fused=False).step(frame)
    b = PathFollower(cfg, device=device, fused=True).step(frame)
    assert b.info["n_segments"] > 8
    np.testing.assert_array_equal(a.mask, b.mask)
    assert a.command == b.command


def test_native_merging_matches_the_numpy_rounds(rng):
    from pipeline.path_following.merging import merge_roi_segments_native
    from pipeline.path_following.model import SegmentModels, merge_roi_segments

    for _ in range(40):
        n = int(rng.integers(1, 40))
        mean, cov = _random_models(rng, n)
        mean[:, 0] = rng.normal(30, 15, n) % 360  # similar hues: several merging rounds
        seg = SegmentModels(rng.integers(1, 500, n).astype(float), mean, cov,
                            rng.integers(0, 50, n).astype(float))  # fmt: skip
        kw = dict(threshold=1.0, min_saturation_for_hue=0.1, labels=np.arange(n) + 3)
        ref, ref_groups = merge_roi_segments(seg, (100.0, 0.01, 0.01), pairwise=pairwise_host,
                                             **kw)  # fmt: skip
        got, groups = merge_roi_segments_native(seg, (100.0, 0.01, 0.01), **kw)
        assert [g.tolist() for g in groups] == [g.tolist() for g in ref_groups]
        for name in ("count", "mean", "cov", "roi_count"):
            np.testing.assert_allclose(getattr(got, name), getattr(ref, name), rtol=1e-9,
                                       atol=1e-9)  # fmt: skip
    empty, none = merge_roi_segments_native(seg.take(np.zeros(0, int)), (1.0, 1.0, 1.0))
    assert len(empty) == 0 and none == []
    with pytest.raises(ValueError, match="floor="):
        merge_roi_segments_native(seg, (1.0, -1.0, 1.0))


@pytest.mark.parametrize("seed", [0, 1])
def test_fused_robust_with_the_verge_blanket_gives_the_unfused_answers(seed, device):
    """The veto, blanket test and shadow match run on the device, as on the host."""
    from tests.test_path_robust import _verge_scene

    frame, _ = _verge_scene(seed)
    cfg = method_config("robust", segmenter="quickshift")
    a = PathFollower(cfg, device=device, fused=False).step(frame)
    fused = PathFollower(cfg, device=device, fused=True)
    calls = []
    run = fused._fused.classify_robust

    def spy(*args, **kwargs):
        calls.append(1)
        return run(*args, **kwargs)

    fused._fused.classify_robust = spy
    b = fused.step(frame)
    assert calls == [1]  # the device classified
    assert a.info == b.info
    np.testing.assert_array_equal(a.mask, b.mask)
    assert a.command == b.command


def _plain_and_fused(method: str, device: str, **options: bool):
    """An unfused follower and a fused one whose FusedFrames take ``options``."""
    from pipeline.path_following.fused import FusedFrames

    cfg = method_config(method, segmenter="quickshift")
    fused = PathFollower(cfg, device=device, fused=True)
    fused._fused = FusedFrames(device, blur_ksize=cfg.blur_ksize, sigma=cfg.quickshift_sigma,
                               tau=cfg.quickshift_tau, ratio=cfg.quickshift_ratio,
                               **options)  # fmt: skip
    return PathFollower(cfg, device=device, fused=False), fused


@pytest.mark.parametrize("method", ["thesis", "robust"])
def test_staged_classification_gives_the_same_masks(method, device):
    """The graph-ready classification (per-frame values read from device memory)."""
    plain, staged = _plain_and_fused(method, device, staged=True)
    for kind, seed in (("straight", 1), ("shadow", 3), ("curved_left", 2)):
        frame = make_scene(kind, 160, 120, seed=seed).image
        a, b = plain.step(frame), staged.step(frame)
        np.testing.assert_array_equal(a.mask, b.mask)
        assert a.command == b.command and a.info == b.info


@pytest.mark.parametrize("method", ["thesis", "robust"])
def test_speculative_crops_never_change_the_answers(method, device):
    """The last crop launched before the row is known: kept on a hit, redone on a miss."""
    plain, spec = _plain_and_fused(method, device, speculate=True)
    launches = []
    launch = spec._fused._launch_crop

    def spy(size, entry, key):
        launches.append(key)
        return launch(size, entry, key)

    spec._fused._launch_crop = spy
    first = make_scene("straight", 160, 120, seed=1).image
    other = make_scene("curved_right", 160, 120, seed=2).image
    lowered = np.concatenate([np.repeat(first[:1], 14, axis=0), first[:-14]])
    frames = [first, first, other, lowered, lowered, first, other, other]
    misses = 0
    for frame in frames:
        before = len(launches)
        a, b = plain.step(frame), spec.step(frame)
        misses += len(launches) - before == 2  # the speculative crop was of another row
        assert a.horizon_row == b.horizon_row and a.info == b.info
        np.testing.assert_array_equal(a.mask, b.mask)
        np.testing.assert_array_equal(a.contour, b.contour)
        assert a.command == b.command and a.status == b.status
    # One launch per frame, plus one for each frame whose row or ROI changed.
    assert len(launches) == len(frames) + misses
    assert 0 < misses < len(frames) - 1


def test_row_flag_counts_match_the_blanket_coverage(device, rng):
    from pipeline.path_following.model import blanket_models, blankets_from_coverage

    init()
    labels = np.sort(rng.integers(0, 30, (23, 41)), axis=1).astype(np.int32)
    match = rng.random((30, 3)) < 0.5
    got = stats.row_flag_counts_launch(
        wp.array(labels, device=device), wp.array(match.astype(np.uint8), device=device)
    ).numpy()
    expected = np.stack([np.take(match[:, m], labels).sum(axis=1) for m in range(3)], axis=1)
    np.testing.assert_array_equal(got, expected)
    for rows in (0.0, 0.3, 0.7):
        np.testing.assert_array_equal(blankets_from_coverage(got, 41, rows),
                                      blanket_models(match, labels, rows))  # fmt: skip
    with pytest.raises(ValueError, match="flags_dev"):
        stats.row_flag_counts_launch(wp.array(labels, device=device), wp.zeros(3, device=device))


def _robust_reference(seg, rgb_seg, labels, models_mean, models_cov, models_rgb, p):
    """The robust classification from the host's NumPy functions (the kernels' reference)."""
    from pipeline.path_following.model import blanket_models
    from pipeline.path_following.shadow import (
        ChromaModels,
        not_a_shadow,
        same_surface,
        shadow_match,
    )

    d2 = pairwise_numpy(seg.mean, seg.cov, models_mean, models_cov, p["floor"], p["min_sat"])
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
            if p["shadow_tolerance"] > 0 and p["veto_shift"] is not None:
                same = same_surface(models_rgb[blanket], models_rgb[~blanket],
                                    tolerance=p["shadow_tolerance"],
                                    max_ratio=p["shadow_max_ratio"],
                                    min_sum=p["shadow_min_sum"],
                                    min_red_shift=p["veto_shift"]).any(axis=1)  # fmt: skip
                blanket[np.flatnonzero(blanket)[same]] = False
            drop = blanket
    is_path = (match & ~veto)[:, ~drop].any(axis=1)
    shadow = np.zeros(len(seg), dtype=bool)
    if p["shadow_tolerance"] > 0:
        shadow = shadow_match(rgb_seg, ChromaModels(models_rgb[~drop]),
                              tolerance=p["shadow_tolerance"], max_ratio=p["shadow_max_ratio"],
                              min_sum=p["shadow_min_sum"], min_ratio=p["shadow_min_ratio"],
                              min_blue_shift=p["shadow_min_blue_shift"])  # fmt: skip
    return is_path | shadow, drop, {"veto": veto[:, ~drop] & match[:, ~drop], "shadow": shadow}


@pytest.mark.parametrize(
    ("veto_shift", "blanket_rows", "tolerance", "blue"),
    [(0.02, 0.5, 0.07, 0.01), (None, 0.5, 0.07, None), (0.0, None, 0.07, -0.01),
     (0.02, 0.3, 0.0, 0.01), (None, None, 0.0, None)],
)  # fmt: skip
def test_robust_device_classification_matches_the_host_functions(
    device, rng, veto_shift, blanket_rows, tolerance, blue
):
    """Equation 4.3, veto, blankets with their same-surface exception and shadow matches."""
    from pipeline.path_following.fused import FusedFrames
    from pipeline.path_following.model import SegmentModels

    init()
    frame = make_scene("shadow", 160, 120, seed=3).image
    fused = FusedFrames(device, blur_ksize=5, sigma=2.0, tau=6.0, ratio=0.5)
    fused.horizon_counts(frame)
    crop = fused.segment(30, (66, 64, 90, 96))
    labels = fused.labels()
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
    for case in ("all", "same_surface"):
        if case == "same_surface":  # the blanket has a non-blanket model's colour
            models_rgb[0] = models_rgb[3]
        p = dict(floor=(400.0, 0.01, 0.01), min_sat=0.1, threshold=1.0,
                 shadow_tolerance=tolerance, shadow_max_ratio=8.0, shadow_min_ratio=1.5,
                 shadow_min_sum=30.0, shadow_min_blue_shift=blue, veto_shift=veto_shift,
                 blanket_rows=blanket_rows)  # fmt: skip
        is_path, drop, seen = _robust_reference(seg, rgb_seg, labels, models_mean, models_cov,
                                                models_rgb, p)  # fmt: skip
        mask, got_drop = fused.classify_robust(
            models_mean, models_cov, models_rgb, floor=p["floor"], threshold=p["threshold"],
            min_saturation_for_hue=p["min_sat"], shadow_tolerance=tolerance,
            shadow_max_ratio=8.0, shadow_min_ratio=1.5, shadow_min_sum=30.0,
            shadow_min_blue_shift=blue, veto_shift=veto_shift, blanket_rows=blanket_rows,
        )  # fmt: skip
        np.testing.assert_array_equal(got_drop, drop)
        np.testing.assert_array_equal(mask, is_path.astype(np.uint8)[labels])
        if blanket_rows is not None:  # the test decides something
            assert drop[0] == (case == "all" or tolerance == 0 or veto_shift is None)
        if veto_shift is not None and case == "all":
            assert seen["veto"].any()
        if tolerance > 0:
            assert seen["shadow"].any()
    with pytest.raises(ValueError, match="models_rgb has shape"):
        fused.classify_robust(models_mean, models_cov, models_rgb[:2], floor=p["floor"],
                              threshold=1.0, min_saturation_for_hue=0.1, shadow_tolerance=0.0,
                              shadow_max_ratio=8.0, shadow_min_ratio=1.5, shadow_min_sum=30.0,
                              shadow_min_blue_shift=None, veto_shift=None,
                              blanket_rows=None)  # fmt: skip
