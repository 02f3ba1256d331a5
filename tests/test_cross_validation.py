"""Leave-one-group-out selection: it rewards the setting that generalises."""

from __future__ import annotations

import math

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from exanav.pipeline.evaluation.cross_validation import CVResult, FoldResult, leave_one_group_out


def _memorisers_table(sizes: dict[str, int], steady: float = 0.6):
    """One memoriser per group (1.0 on that group's items, 0 elsewhere) and a steady one."""
    groups = {f"{g}{k}": g for g, n in sizes.items() for k in range(n)}
    scores = {f"memorise_{g}": {i: float(groups[i] == g) for i in groups} for g in sizes}
    scores["steady"] = dict.fromkeys(groups, steady)
    return scores, groups


def test_picks_the_steady_candidate_that_the_per_group_best_passes_over():
    scores, groups = _memorisers_table({"a": 2, "b": 2, "c": 2})
    # Choosing per group, on the group itself, prefers each group's memoriser: 1.0.
    per_group = {
        g: max(scores, key=lambda c, g=g: sum(v for i, v in scores[c].items() if groups[i] == g))
        for g in "abc"
    }
    assert per_group == {"a": "memorise_a", "b": "memorise_b", "c": "memorise_c"}
    result = leave_one_group_out(scores, groups)
    assert [f.chosen for f in result.folds] == ["steady"] * 3
    assert [f.held_out for f in result.folds] == ["a", "b", "c"]
    assert result.cv_score == pytest.approx(0.6)
    assert result.chosen_all == "steady"
    assert result.in_sample["memorise_a"] == pytest.approx(1 / 3)


def test_cv_score_exposes_a_memoriser_that_wins_in_sample():
    # Group a has most items: its memoriser wins on all items (4/6 > 0.6) ...
    scores, groups = _memorisers_table({"a": 4, "b": 1, "c": 1})
    result = leave_one_group_out(scores, groups)
    assert result.chosen_all == "memorise_a"
    best_in_sample = max(result.in_sample.values())
    assert best_in_sample == pytest.approx(4 / 6)
    # ... but without a it is worthless, and whenever a trains it is chosen and then
    # scores 0 on the held-out group: the pooled CV score is the steady one's on a only.
    folds = {f.held_out: f for f in result.folds}
    assert folds["a"].chosen == "steady" and folds["a"].held_out_score == pytest.approx(0.6)
    assert folds["b"].chosen == "memorise_a" and folds["b"].train_score == pytest.approx(0.8)
    assert folds["b"].held_out_score == 0.0 and folds["c"].held_out_score == 0.0
    assert result.cv_score == pytest.approx(4 * 0.6 / 6)
    assert result.cv_score < result.in_sample["steady"] < best_in_sample
    # Counting each group once, a's size no longer buys the memoriser anything.
    per_group = leave_one_group_out(scores, groups, aggregate="group_mean")
    assert per_group.in_sample["memorise_a"] == pytest.approx(1 / 3)
    assert [f.chosen for f in per_group.folds] == ["steady"] * 3
    assert per_group.chosen_all == "steady" and per_group.cv_score == pytest.approx(0.6)


def test_exact_fold_values_on_a_tiny_table():
    groups = {"x1": "x", "x2": "x", "y1": "y", "z1": "z"}
    scores = {
        "p": {"x1": 0.9, "x2": 0.7, "y1": 0.2, "z1": 0.4},
        "q": {"x1": 0.5, "x2": 0.5, "y1": 0.6, "z1": 0.3},
    }
    result = leave_one_group_out(scores, groups)
    assert result.folds == (
        # without x: p (0.2 + 0.4) / 2 = 0.3, q (0.6 + 0.3) / 2 = 0.45 -> q, 0.5 on x
        FoldResult("x", "q", pytest.approx(0.45), pytest.approx(0.5)),
        # without y: p 2.0 / 3, q 1.3 / 3 -> p, 0.2 on y
        FoldResult("y", "p", pytest.approx(2.0 / 3), pytest.approx(0.2)),
        # without z: p 1.8 / 3 = 0.6, q 1.6 / 3 -> p, 0.4 on z
        FoldResult("z", "p", pytest.approx(0.6), pytest.approx(0.4)),
    )
    # pooled: x1, x2 from q (0.5, 0.5), y1 from p (0.2), z1 from p (0.4)
    assert result.cv_score == pytest.approx((0.5 + 0.5 + 0.2 + 0.4) / 4)
    assert result.in_sample == {"p": pytest.approx(0.55), "q": pytest.approx(0.475)}
    assert result.chosen_all == "p"
    obj = result.to_json()
    assert obj["folds"][1] == {
        "held_out": "y", "chosen": "p", "train_score": pytest.approx(2.0 / 3),
        "held_out_score": pytest.approx(0.2),
    }  # fmt: skip
    assert obj["cv_score"] == result.cv_score and obj["chosen_all"] == "p"
    # weights: x2 weighs 3, so q on x is still 0.5 and p on x is (0.9 + 2.1) / 4 = 0.75
    weighted = leave_one_group_out(scores, groups, weights={"x2": 3.0})
    assert weighted.in_sample["p"] == pytest.approx((0.9 + 2.1 + 0.2 + 0.4) / 6)
    assert weighted.cv_score == pytest.approx((0.5 + 1.5 + 0.2 + 0.4) / 6)
    # group_mean: every group once; without z, p (0.8 + 0.2) / 2 loses to q (0.5 + 0.6) / 2
    # (pooled, x's two items made p win), and q scores 0.3 on z
    gm = leave_one_group_out(scores, groups, aggregate="group_mean")
    assert gm.in_sample["p"] == pytest.approx((0.8 + 0.2 + 0.4) / 3)
    assert [f.chosen for f in gm.folds] == ["q", "p", "q"]
    assert gm.folds[2].train_score == pytest.approx(0.55)
    assert gm.cv_score == pytest.approx((0.5 + 0.2 + 0.3) / 3)


def test_ties_go_to_the_earlier_candidate():
    groups = {"a": "A", "b": "B"}
    same = {"a": 0.5, "b": 0.5}
    first = leave_one_group_out({"one": same, "two": dict(same)}, groups)
    assert first.chosen_all == "one" and {f.chosen for f in first.folds} == {"one"}
    second = leave_one_group_out({"two": dict(same), "one": same}, groups)
    assert second.chosen_all == "two" and {f.chosen for f in second.folds} == {"two"}
    # a later candidate that is better by any amount wins
    better = leave_one_group_out({"one": same, "two": {"a": 0.5, "b": 0.5000001}}, groups)
    assert better.chosen_all == "two"


@pytest.mark.parametrize(
    ("scores", "groups", "kwargs", "match"),
    [
        ({"c": {"a": 1.0}}, {"a": "g", "b": "h"}, {}, r"candidate 'c' has no score for item 'b'"),
        ({"c": {"a": 1.0, "b": 1.0, "z": 0.0}}, {"a": "g", "b": "h"}, {},
         r"scores item 'z', which has no group"),
        ({"c": {"a": 1.0, "b": 2.0}}, {"a": "g", "b": "g"}, {}, r"at least 2 groups"),
        ({"c": {"a": math.nan, "b": 0.0}}, {"a": "g", "b": "h"}, {},
         r"scores\['c'\]\['a'\]=nan must be a finite number"),
        ({"c": {"a": "0.5", "b": 0.0}}, {"a": "g", "b": "h"}, {}, r"must be a finite number"),
        ({}, {"a": "g", "b": "h"}, {}, r"scores is empty"),
        ({"c": {}}, {}, {}, r"groups is empty"),
        ({"c": {"a": 1.0, "b": 0.0}}, {"a": "g", "b": "h"}, {"weights": {"a": 0.0}},
         r"weights\['a'\]=0.0 must be a finite number > 0"),
        ({"c": {"a": 1.0, "b": 0.0}}, {"a": "g", "b": "h"}, {"weights": {"q": 1.0}},
         r"weights names item 'q'"),
        ({"c": {"a": 1.0, "b": 0.0}}, {"a": "g", "b": "h"}, {"aggregate": "median"},
         r"aggregate='median' is not known"),
    ],
)  # fmt: skip
def test_bad_input_gives_one_line_errors(scores, groups, kwargs, match):
    with pytest.raises(ValueError, match=match) as info:
        leave_one_group_out(scores, groups, **kwargs)
    assert "\n" not in str(info.value)


# A table: 2-4 groups of 1-3 items each, 1-4 candidates, scores in [0, 1] and weights.
@st.composite
def tables(draw, max_candidates: int = 4):
    sizes = draw(st.lists(st.integers(1, 3), min_size=2, max_size=4))
    groups = {f"g{g}i{k}": f"g{g}" for g, n in enumerate(sizes) for k in range(n)}
    value = st.floats(0.0, 1.0, allow_nan=False)
    n = draw(st.integers(1, max_candidates))
    scores = {f"c{c}": {i: draw(value) for i in groups} for c in range(n)}
    weights = {i: draw(st.floats(0.1, 10.0)) for i in groups}
    return scores, groups, weights


@settings(max_examples=200, deadline=None)
@given(tables(max_candidates=1), st.sampled_from(["mean", "group_mean"]))
def test_one_candidate_cv_equals_in_sample(table, aggregate):
    scores, groups, weights = table
    result = leave_one_group_out(scores, groups, weights=weights, aggregate=aggregate)
    assert result.cv_score == result.in_sample["c0"]


@settings(max_examples=200, deadline=None)
@given(tables())
def test_pooled_cv_is_the_group_weighted_mean_of_the_folds(table):
    scores, groups, weights = table
    result = leave_one_group_out(scores, groups, weights=weights)
    total = {g: sum(weights[i] for i in groups if groups[i] == g) for g in set(groups.values())}
    expected = sum(total[f.held_out] * f.held_out_score for f in result.folds) / sum(total.values())
    assert result.cv_score == pytest.approx(expected, rel=1e-9, abs=1e-12)
    lo = min(min(t.values()) for t in scores.values())
    hi = max(max(t.values()) for t in scores.values())
    assert lo - 1e-12 <= result.cv_score <= hi + 1e-12
    # every fold's choice is the best on its training groups, and the first such
    for f in result.folds:
        train = [i for i in groups if groups[i] != f.held_out]
        means = {
            c: math.fsum(scores[c][i] * weights[i] for i in train)
            / math.fsum(weights[i] for i in train)
            for c in scores
        }
        best = max(means.values())
        assert f.chosen == next(c for c in scores if means[c] == best)
        assert f.train_score == best


@settings(max_examples=200, deadline=None)
@given(tables(), st.sampled_from(["mean", "group_mean"]))
def test_a_candidate_best_on_every_item_is_chosen_everywhere(table, aggregate):
    scores, groups, weights = table
    scores = dict(scores)
    scores["top"] = {i: 1.5 for i in groups}  # above every other score on every item
    result = leave_one_group_out(scores, groups, weights=weights, aggregate=aggregate)
    assert result.chosen_all == "top"
    assert all(f.chosen == "top" for f in result.folds)
    assert result.cv_score == pytest.approx(1.5) == max(result.in_sample.values())


@settings(max_examples=100, deadline=None)
@given(tables(), st.sampled_from(["mean", "group_mean"]))
def test_renaming_groups_and_scaling_weights_change_nothing(table, aggregate):
    scores, groups, weights = table
    base = leave_one_group_out(scores, groups, weights=weights, aggregate=aggregate)
    renamed = {i: f"place-{g}" for i, g in groups.items()}
    doubled = {i: 2.0 * w for i, w in weights.items()}
    other = leave_one_group_out(scores, renamed, weights=doubled, aggregate=aggregate)
    assert [f.chosen for f in other.folds] == [f.chosen for f in base.folds]
    assert other.cv_score == pytest.approx(base.cv_score, rel=1e-9, abs=1e-12)
    assert isinstance(base, CVResult) and other.chosen_all == base.chosen_all
