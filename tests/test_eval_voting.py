"""The heading estimator's votes (exanav.pipeline.landmarks.matching.heading_votes), shared by
the feature study and the replayer, and the study's leave-one-place-out report."""

from __future__ import annotations

import json
import math
from dataclasses import replace

import numpy as np
import pytest

from exanav.pipeline.evaluation.datasets import load_dataset
from exanav.pipeline.evaluation.heading import Outcome, histogram_voting
from exanav.pipeline.evaluation.study import (
    PairRecord,
    PlaceResult,
    StudyConfig,
    StudyResult,
    run_study,
)
from exanav.pipeline.landmarks.matching import (
    PRODUCT_VOTES,
    THESIS_VOTES,
    VoteConfig,
    heading_votes,
    knn2,
    match,
    nearest_neighbours,
    select_votes,
)
from tests.eval_synthetic import OFFSETS, PX_PER_DEGREE, write_5x12, write_grief

CONFIG = StudyConfig(
    features=("star-brief", "orb", "sift"),
    counts=(300,),
    methods=("histogram",),
    px_per_degree=PX_PER_DEGREE,
)


def _flip(desc: np.ndarray, n_bits: int, rng: np.random.Generator) -> np.ndarray:
    """Copy packed descriptors with ``n_bits`` distinct random bits flipped in every row."""
    bits = np.unpackbits(desc, axis=1)
    for row in bits:
        row[rng.choice(row.size, n_bits, replace=False)] ^= 1
    return np.packbits(bits, axis=1)


def _desc(*ones: int) -> np.ndarray:
    """One 8-byte descriptor per count: its first ``n`` bits set."""
    rows = np.zeros((len(ones), 64), np.uint8)
    for i, n in enumerate(ones):
        rows[i, :n] = 1
    return np.packbits(rows, axis=1)


@pytest.fixture(scope="module")
def sets(tmp_path_factory):
    root = tmp_path_factory.mktemp("eval_voting")
    return {
        "5x12": write_5x12(root / "s5x12"),
        "grief": write_grief(root / "grief"),
        "flat": write_grief(root / "flat", flat_place=True),
    }


def test_votes_of_a_hand_built_set_are_exact():
    # a: 0, 10, 40 bits set; b: 1, 12, 30 bits set. Hamming distances |n_a - n_b|:
    #   a0: b0 1, b1 12, b2 30     a1: b0 9, b1 2, b2 20     a2: b0 39, b1 28, b2 10
    # mutual nearest neighbours (unique both ways): a0-b0, a1-b1, a2-b2
    a, b = _desc(0, 10, 40), _desc(1, 12, 30)
    xy_a = np.array([[100.0, 50.0], [200.0, 60.0], [300.0, 70.0]])
    xy_b = np.array([[90.0, 50.0], [150.0, 200.0], [280.0, 75.0]])
    cfg = VoteConfig(ratio=1.0, cross_check=True, knn=2, match_weight=4.0, vertical_limit_px=100)
    v = heading_votes(xy_a, a, xy_b, b, cfg)
    # matches (a order), then a -> b candidates (query order, nearest first), then b -> a;
    # a1-b1 lies 140 rows apart: the row limit drops each of its votes
    pairs = list(zip(v.idx_a.tolist(), v.idx_b.tolist(), v.weight.tolist(), strict=True))
    assert pairs == [
        (0, 0, 4.0), (2, 2, 4.0),  # matches
        (0, 0, 1.0), (1, 0, 1.0), (2, 2, 1.0),  # a0: b0 b1; a1: b1 b0; a2: b2 b1
        (0, 0, 1.0), (1, 0, 1.0), (2, 2, 1.0), (1, 2, 1.0),  # b0: a0 a1; b2: a2 a1
    ]
    assert v.is_match.tolist() == [True, True] + [False] * 7
    np.testing.assert_array_equal(v.dx, xy_a[v.idx_a, 0] - xy_b[v.idx_b, 0])
    # without the row limit a1-b1 votes as a match and as a candidate both ways; b1's
    # second neighbour a0 (12 bits) and a2's second b1 (28) join the candidates
    free = heading_votes(xy_a, a, xy_b, b, replace(cfg, vertical_limit_px=None))
    assert list(zip(free.idx_a.tolist(), free.idx_b.tolist(), strict=True)) == [
        (0, 0), (1, 1), (2, 2),
        (0, 0), (0, 1), (1, 1), (1, 0), (2, 2), (2, 1),
        (0, 0), (1, 0), (1, 1), (0, 1), (2, 2), (1, 2),
    ]
    assert free.weight.tolist() == [4.0] * 3 + [1.0] * 12
    # the thesis's rule: one-way ratio 0.8 (a0: 1 < 0.8 * 12, a1: 2 < 0.8 * 9, a2: 10 < 22.4)
    thesis = heading_votes(xy_a, a, xy_b, b, THESIS_VOTES)
    assert list(zip(thesis.idx_a.tolist(), thesis.idx_b.tolist(), strict=True)) == [
        (0, 0), (1, 1), (2, 2)
    ]
    assert thesis.weight.tolist() == [1.0] * 3 and thesis.is_match.all()


def test_matches_are_the_matchers_ratio_test_and_mutual_check(rng):
    a = rng.integers(0, 256, (70, 32), dtype=np.uint8)
    b = rng.integers(0, 256, (90, 32), dtype=np.uint8)
    xy_a, xy_b = rng.uniform(0, 300, (70, 2)), rng.uniform(0, 300, (90, 2))
    one_way = heading_votes(xy_a, a, xy_b, b, THESIS_VOTES)
    ref = match(a, b, 0.8)
    assert np.array_equal(one_way.idx_a, ref.idx_a) and np.array_equal(one_way.idx_b, ref.idx_b)
    mutual = heading_votes(xy_a, a, xy_b, b, replace(THESIS_VOTES, ratio=1.0, cross_check=True))
    back = match(b, a, 1.0)
    fwd = match(a, b, 1.0)
    partner = dict(zip(back.idx_a.tolist(), back.idx_b.tolist(), strict=True))
    expected = [(i, j) for i, j in zip(fwd.idx_a.tolist(), fwd.idx_b.tolist(), strict=True)
                if partner.get(j) == i]
    assert list(zip(mutual.idx_a.tolist(), mutual.idx_b.tolist(), strict=True)) == expected
    assert 0 < len(expected) < 70


def test_one_neighbour_one_way_is_the_shared_nearest_neighbour(rng):
    a = rng.integers(0, 256, (60, 32), dtype=np.uint8)
    b = rng.integers(0, 256, (80, 32), dtype=np.uint8)
    nb = nearest_neighbours(a, b, 2)
    idx1, dist1, _, dist2 = knn2(a, b)
    unique = dist1 < dist2  # rows whose nearest neighbour is not tied
    assert np.array_equal(nb.ab_idx[:, 0][unique], idx1[unique]) and unique.sum() > 40
    v = select_votes(nb, np.zeros((60, 2)), np.zeros((80, 2)), replace(PRODUCT_VOTES, knn=1,
                                                                       match_weight=0.0))
    assert np.array_equal(v.idx_a[:60], np.arange(60)) and len(v) == 60 + 80
    with pytest.raises(ValueError, match="k=2 but config needs 4"):
        select_votes(nb, np.zeros((60, 2)), np.zeros((80, 2)), PRODUCT_VOTES)


def test_candidates_recover_a_shift_that_nearest_neighbours_miss(rng):
    # 200 landmarks at a known shift of 57 px; each also has a distractor in b, at a
    # random place, closer to it in descriptor space than its true partner: the nearest
    # neighbour is always the distractor, the true partner second
    n, shift = 200, 57.0
    desc = rng.integers(0, 256, (n, 32), dtype=np.uint8)
    xy_a = np.c_[rng.uniform(100, 900, n), rng.uniform(0, 384, n)]
    desc_b = np.r_[_flip(desc, 30, rng), _flip(desc, 10, rng)]
    xy_b = np.r_[xy_a - [shift, 0.0], np.c_[rng.uniform(0, 1024, n), rng.uniform(0, 384, n)]]

    def estimate(cfg: VoteConfig):
        v = heading_votes(xy_a, desc, xy_b, desc_b, cfg)
        return histogram_voting(xy_a[v.idx_a], xy_b[v.idx_b], 20, None, weights=v.weight)

    free = replace(PRODUCT_VOTES, vertical_limit_px=None)
    assert not abs(estimate(replace(free, knn=0, match_weight=1.0)).shift_px - shift) <= 35
    est = estimate(free)  # weighted: matches (all decoys) weigh 4, candidates 1
    assert est.ok and abs(est.shift_px - shift) < 2.0


def test_weighted_matches_outvote_a_repeated_structure(rng):
    # 60 distinctive landmarks at the true shift 40 px, and a "fence": 40 features in a
    # with 4 near-identical copies each in b, one period away (a shift of -100 px). Every
    # copy is a near candidate, so the k-NN votes pile up on the fence's bin, while each
    # fence feature has at most one match
    shift, n = 40.0, 60
    desc = rng.integers(0, 256, (n, 32), dtype=np.uint8)
    xy_a = np.c_[rng.uniform(200, 800, n), rng.uniform(0, 300, n)]
    true_b = _flip(desc, 25, rng)  # across seasons: far from their partners
    fence = rng.integers(0, 256, (40, 32), dtype=np.uint8)
    fa = np.c_[rng.uniform(300, 700, 40), rng.uniform(0, 300, 40)]
    copies = [_flip(fence, 3, rng) for _ in range(4)]
    fb = [fa + np.array([100.0, 0.0])] * 4
    xy_all_a = np.r_[xy_a, fa]
    desc_a = np.r_[desc, fence]
    xy_b = np.r_[xy_a - [shift, 0.0], *fb]
    desc_b = np.r_[true_b, *copies]

    def estimate(cfg: VoteConfig) -> float:
        v = heading_votes(xy_all_a, desc_a, xy_b, desc_b, cfg)
        sel = histogram_voting(xy_all_a[v.idx_a], xy_b[v.idx_b], 20, None, weights=v.weight)
        return sel.shift_px

    knn = replace(PRODUCT_VOTES, match_weight=0.0)
    assert abs(estimate(knn) + 100.0) < 2.0  # the fence wins the plain k-NN vote
    assert abs(estimate(PRODUCT_VOTES) - shift) < 2.0  # the matches keep the lead


def test_bad_vote_configs_are_named():
    with pytest.raises(ValueError, match="knn=-1"):
        VoteConfig(knn=-1)
    with pytest.raises(ValueError, match="knn=0 with match_weight=0"):
        VoteConfig(knn=0, match_weight=0.0)
    with pytest.raises(ValueError, match="match_weight=nan"):
        VoteConfig(match_weight=math.nan)
    with pytest.raises(ValueError, match="ratio=0"):
        VoteConfig(ratio=0.0)
    with pytest.raises(ValueError, match="'vote' is unknown"):
        StudyConfig(voting="vote")
    with pytest.raises(ValueError, match="knn=0"):
        StudyConfig(knn=0)
    with pytest.raises(ValueError, match="needs voting='knn' or 'weighted'"):
        StudyConfig(voting="matches", grid=((2, 1.0), (4, 1.0)))
    with pytest.raises(ValueError, match="same estimator twice"):
        StudyConfig(voting="knn", grid=((4, 1.0), (4, 2.0)))
    with pytest.raises(ValueError, match="weights shape"):
        histogram_voting(np.zeros((3, 2)), np.zeros((3, 2)), weights=np.array([1.0, 0.0, 1.0]))


def test_eval_features_default_is_the_replayers_estimator():
    from exanav.pipeline.cli.eval_features import run_eval
    from exanav.pipeline.landmarks.replay import ReplayConfig

    assert StudyConfig().vote_config() == PRODUCT_VOTES == ReplayConfig().votes
    # and the CLI's defaults build that StudyConfig
    defaults = run_eval.__kwdefaults__
    cfg = StudyConfig(
        voting=defaults["voting"],
        knn=defaults["knn"],
        match_weight=defaults["match_weight"],
        **__import__("exanav.pipeline.evaluation.study", fromlist=["PROTOCOLS"]).PROTOCOLS[
            defaults["protocol"]
        ],
    )
    assert cfg.vote_config() == PRODUCT_VOTES
    thesis = StudyConfig(voting="matches", ratio=0.8, cross_check=False, vertical_limit_px=None)
    assert thesis.vote_config() == THESIS_VOTES


@pytest.mark.parametrize("layout", ["5x12", "grief"])
def test_weighted_voting_recovers_every_known_shift(sets, layout):
    result = run_study(load_dataset(sets[layout]), CONFIG)
    recs = result.records
    assert len(recs) == len(CONFIG.features) * len(OFFSETS) * 6
    for r in recs:
        assert r.truth_px == OFFSETS[r.place][r.a] - OFFSETS[r.place][r.b]
        assert abs(r.shift_px - r.truth_px) < 12.0, r
        assert r.outcome(20.0) is Outcome.CORRECT
        assert r.n_matches > 2 * 4 * 50  # k = 4 candidates from every feature, both ways


def test_a_pair_without_texture_is_a_failure_with_weighted_votes(sets):
    cfg = replace(CONFIG, features=("star-brief",), margin=2)
    result = run_study(load_dataset(sets["flat"]), cfg)
    flat = [r for r in result.records if r.place == len(OFFSETS) - 1]
    assert flat and all(r.outcome(35.0) is Outcome.FAILURE for r in flat)
    assert all(math.isnan(r.shift_px) and r.failure for r in flat)
    textured = [r for r in result.records if r.place == 0]
    assert textured and all(r.outcome(35.0) is Outcome.CORRECT for r in textured)


def _record(place: int, a: int, estimator: str, correct: bool) -> PairRecord:
    return PairRecord("orb", 100, "histogram", place, a, a + 1, 0.0,
                      0.0 if correct else 500.0, None, 10, 5, 1, estimator)


def test_lopo_report_prices_a_choice_made_on_the_data():
    # k=1 is perfect on place 0 and poor elsewhere (it memorises one place); k=4 is
    # steady. In-sample k=4 wins (9 of 18 against 8), but leaving out place 1 or 2
    # the training places favour k=1, which then fails on the held-out place
    correct = {"k=1": ([1] * 6, [1] + [0] * 5, [1] + [0] * 5),
               "k=4": ([1] * 3 + [0] * 3,) * 3}
    places = []
    for p in range(3):
        recs = [_record(p, i, label, bool(correct[label][p][i]))
                for label in ("k=1", "k=4") for i in range(6)]
        places.append(PlaceResult("orb", 100, p, (0,), (0.0,), tuple(recs)))
    cfg = StudyConfig(features=("orb",), counts=(100,), voting="knn", grid=((1, 0.0), (4, 0.0)))
    result = StudyResult("synthetic", cfg, places)
    (row,) = result.summary()
    assert row["estimator"] == "k=4" and row["error_rate_35px"] == pytest.approx(0.5)
    lopo = row["lopo"]
    assert [f["chosen"] for f in lopo["folds"]] == ["k=4", "k=1", "k=1"]
    assert [f["held_out_error"] for f in lopo["folds"]] == pytest.approx([0.5, 5 / 6, 5 / 6])
    assert lopo["error_rate_35px"] == pytest.approx(13 / 18)
    assert lopo["in_sample"] == pytest.approx({"k=1": 10 / 18, "k=4": 0.5})
    assert lopo["chosen_all"] == "k=4"


def test_cli_grid_reports_lopo_beside_in_sample(sets, capsys):
    from exanav.pipeline.cli import main

    args = ["eval-features", str(sets["grief"]), "--features", "orb", "--counts", "300"]
    args += ["--px-per-degree", str(PX_PER_DEGREE), "--json"]
    assert main([*args, "--knn", "1,4", "--match-weight", "0,4"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["config"]["grid"] == [[1, 0.0], [1, 4.0], [4, 0.0], [4, 4.0]]
    (row,) = out["results"]
    lopo = row["lopo"]
    assert set(lopo["in_sample"]) == {"k=1,w=0", "k=1,w=4", "k=4,w=0", "k=4,w=4"}
    assert len(lopo["folds"]) == len(OFFSETS)
    assert row["estimator"] == lopo["chosen_all"]
    assert row["error_rate_35px"] == pytest.approx(lopo["in_sample"][row["estimator"]])
    assert 0.0 <= lopo["error_rate_35px"] <= 1.0
    assert main(args) == 0  # the default: the replayer's estimator, no grid, no lopo
    out = json.loads(capsys.readouterr().out)
    assert out["config"]["voting"] == "weighted" and out["config"]["protocol"] == "grief"
    assert "lopo" not in out["results"][0] and out["results"][0]["error_rate_35px"] == 0.0
    assert main([*args, "--cv", "--match-weight", "0,4"]) == 0  # the k grid, these weights
    out = json.loads(capsys.readouterr().out)
    assert len(out["config"]["grid"]) == 5 * 2 and "lopo" in out["results"][0]
    assert main([*args, "--voting", "knn", "--knn", "0"]) == 2
    assert "must be comma-separated integers from 1 to 1000" in capsys.readouterr().err
    assert main([*args, "--match-weight", "-1"]) == 2
    assert "must be comma-separated numbers >= 0" in capsys.readouterr().err
