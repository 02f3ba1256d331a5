"""k-nearest-neighbour histogram voting (pipeline.evaluation.voting)."""

from __future__ import annotations

import json
import math
from dataclasses import replace

import numpy as np
import pytest

from pipeline.evaluation.datasets import load_dataset
from pipeline.evaluation.heading import Outcome, histogram_voting
from pipeline.evaluation.study import StudyConfig, run_study
from pipeline.evaluation.voting import knn_correspondences, knn_histogram_voting
from pipeline.landmarks.matching import knn2
from tests.eval_synthetic import OFFSETS, PX_PER_DEGREE, write_5x12, write_grief

CONFIG = StudyConfig(
    features=("star-brief", "orb", "sift"),
    counts=(300,),
    methods=("histogram",),
    px_per_degree=PX_PER_DEGREE,
    voting="knn",
)


def _flip(desc: np.ndarray, n_bits: int, rng: np.random.Generator) -> np.ndarray:
    """Copy packed descriptors with ``n_bits`` distinct random bits flipped in every row."""
    bits = np.unpackbits(desc, axis=1)
    for row in bits:
        row[rng.choice(row.size, n_bits, replace=False)] ^= 1
    return np.packbits(bits, axis=1)


@pytest.fixture(scope="module")
def sets(tmp_path_factory):
    root = tmp_path_factory.mktemp("eval_voting")
    return {
        "5x12": write_5x12(root / "s5x12"),
        "grief": write_grief(root / "grief"),
        "flat": write_grief(root / "flat", flat_place=True),
    }


def test_one_neighbour_one_way_is_the_shared_nearest_neighbour(rng):
    a = rng.integers(0, 256, (60, 32), dtype=np.uint8)
    b = rng.integers(0, 256, (80, 32), dtype=np.uint8)
    idx_a, idx_b = knn_correspondences(a, b, 1, both=False)
    idx1, dist1, _, dist2 = knn2(a, b)
    unique = dist1 < dist2  # rows whose nearest neighbour is not tied
    assert np.array_equal(idx_a, np.arange(60))
    assert np.array_equal(idx_b[unique], idx1[unique]) and unique.sum() > 40


def test_k_neighbours_both_ways_give_every_candidate(rng):
    a = rng.integers(0, 256, (30, 32), dtype=np.uint8)
    b = rng.integers(0, 256, (20, 32), dtype=np.uint8)
    idx_a, idx_b = knn_correspondences(a, b, 3)
    assert idx_a.shape == idx_b.shape == (30 * 3 + 20 * 3,)
    # the b -> a half: every row of b with 3 distinct rows of a, nearest first
    tail_b = idx_b[90:].reshape(20, 3)
    assert np.array_equal(tail_b, np.repeat(np.arange(20), 3).reshape(20, 3))
    d = np.unpackbits(a[idx_a[90:]] ^ b[idx_b[90:]], axis=1).sum(1).reshape(20, 3)
    assert np.all(np.diff(d, axis=1) >= 0)
    assert all(len(set(r)) == 3 for r in idx_a[90:].reshape(20, 3))
    # fewer rows than k on the other side: every row is a neighbour
    few_a, few_b = knn_correspondences(a, b[:2], 5, both=False)
    assert few_a.size == 30 * 2 and set(few_b) == {0, 1}


def test_knn_votes_recover_a_shift_that_nearest_neighbours_miss(rng):
    # 200 landmarks at a known shift of 57 px; each also has a distractor in b, at a
    # random place, that is closer to it in descriptor space than its true partner. The
    # nearest neighbour is then always the distractor; the true partner is second.
    n, shift = 200, 57.0
    desc = rng.integers(0, 256, (n, 32), dtype=np.uint8)
    xy_a = np.c_[rng.uniform(100, 900, n), rng.uniform(0, 384, n)]
    true_b = _flip(desc, 30, rng)
    decoy_b = _flip(desc, 10, rng)
    xy_b = np.r_[xy_a - [shift, 0.0], np.c_[rng.uniform(0, 1024, n), rng.uniform(0, 384, n)]]
    desc_b = np.r_[true_b, decoy_b]
    nn = knn_histogram_voting(xy_a, desc, xy_b, desc_b, 1, both=False, margin=None)
    assert not abs(nn.shift_px - shift) <= 35.0  # the decoys win with one neighbour
    est = knn_histogram_voting(xy_a, desc, xy_b, desc_b, 2, both=False, margin=2)
    # a few random decoys also fall into the winning bin: the mean moves by < 2 px
    assert est.ok and abs(est.shift_px - shift) < 2.0
    assert est.support >= n and est.n_matches == 2 * n
    both = knn_histogram_voting(xy_a, desc, xy_b, desc_b, 2, margin=2)
    assert both.ok and abs(both.shift_px - shift) < 2.0
    assert both.n_matches == 2 * n + 2 * (2 * n)


def test_knn_voting_is_histogram_voting_over_the_candidates(rng):
    a = rng.integers(0, 256, (50, 32), dtype=np.uint8)
    b = rng.integers(0, 256, (40, 32), dtype=np.uint8)
    xy_a = rng.uniform(0, 384, (50, 2))
    xy_b = rng.uniform(0, 384, (40, 2))
    ia, ib = knn_correspondences(a, b, 3)
    ref = histogram_voting(xy_a[ia], xy_b[ib], 20, 0, vertical_limit_px=100.0)
    est = knn_histogram_voting(xy_a, a, xy_b, b, 3, margin=0, vertical_limit_px=100.0)
    assert est == ref


def test_no_features_is_a_failure_and_bad_arguments_are_named(rng):
    empty = np.zeros((0, 32), np.uint8)
    some = rng.integers(0, 256, (5, 32), dtype=np.uint8)
    est = knn_histogram_voting(np.zeros((0, 2)), empty, np.zeros((5, 2)), some)
    assert not est.ok and math.isnan(est.shift_px) and est.failure == "no correspondences"
    with pytest.raises(ValueError, match="k=0"):
        knn_correspondences(some, some, 0)
    with pytest.raises(ValueError, match="dtype=float32"):
        knn_correspondences(some.astype(np.float32), some)
    with pytest.raises(ValueError, match="one position per descriptor"):
        knn_histogram_voting(np.zeros((4, 2)), some, np.zeros((5, 2)), some)
    with pytest.raises(ValueError, match="'vote' is unknown"):
        StudyConfig(voting="vote")
    with pytest.raises(ValueError, match="knn=0"):
        StudyConfig(knn=0)


@pytest.mark.parametrize("layout", ["5x12", "grief"])
def test_knn_voting_recovers_every_known_shift(sets, layout):
    result = run_study(load_dataset(sets[layout]), CONFIG)
    recs = result.records
    assert len(recs) == len(CONFIG.features) * len(OFFSETS) * 6
    for r in recs:
        assert r.truth_px == OFFSETS[r.place][r.a] - OFFSETS[r.place][r.b]
        assert abs(r.shift_px - r.truth_px) < 12.0, r
        assert r.outcome(20.0) is Outcome.CORRECT
        assert r.n_matches > 2 * 4 * 50  # k = 4 votes from every feature, both ways


def test_a_pair_without_texture_is_a_failure_with_knn_votes(sets):
    cfg = replace(CONFIG, features=("star-brief",), margin=2)
    result = run_study(load_dataset(sets["flat"]), cfg)
    flat = [r for r in result.records if r.place == len(OFFSETS) - 1]
    assert flat and all(r.outcome(35.0) is Outcome.FAILURE for r in flat)
    assert all(math.isnan(r.shift_px) and r.failure for r in flat)
    textured = [r for r in result.records if r.place == 0]
    assert textured and all(r.outcome(35.0) is Outcome.CORRECT for r in textured)


def test_cli_voting_options(sets, capsys):
    from pipeline.cli import main

    args = ["eval-features", str(sets["5x12"]), "--features", "orb", "--counts", "300"]
    args += ["--px-per-degree", str(PX_PER_DEGREE), "--protocol", "grief", "--json"]
    assert main([*args, "--voting", "knn", "--knn", "3"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["config"]["voting"] == "knn" and out["config"]["knn"] == 3
    assert out["config"]["protocol"] == "grief" and out["config"]["ratio"] == 1.0
    (row,) = out["results"]
    assert row["error_rate_35px"] == 0.0 and row["pairs"] == 12
    assert main(args) == 0  # the default is the protocol's matches
    assert json.loads(capsys.readouterr().out)["config"]["voting"] == "matches"
    assert main([*args, "--voting", "knn", "--knn", "0"]) == 2
    assert "--knn: 0 must be an integer in 1..1000" in capsys.readouterr().err
