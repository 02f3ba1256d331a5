"""Leave-one-group-out cross-validation of a choice among precomputed candidates.

A setting (a threshold, a preset, a ``k``) chosen because it scored best on some data
says little about data it has not seen: its score on the data that chose it is biased
upwards. :func:`leave_one_group_out` measures the *choice procedure* instead. For every
group (a place, a source of photographs) it chooses the best candidate on the other
groups and scores that choice on the held-out group; the held-out scores, pooled, are the
cross-validated score. Items of one group are correlated (frames of one trail), so
whole groups are held out, never single items.

Scores are computed once per candidate and item beforehand (running a path follower is
the expensive part); this module only selects and averages, so it is exact, fast and
deterministic.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass

__all__ = ["AGGREGATES", "CVResult", "FoldResult", "leave_one_group_out"]

#: Ways of combining item scores (see :func:`leave_one_group_out`, Notes).
AGGREGATES = ("mean", "group_mean")


@dataclass(frozen=True)
class FoldResult:
    """One fold: the candidate chosen without a group, and how it did on that group.

    Attributes
    ----------
    held_out : str
        The group left out.
    chosen : str
        Candidate chosen on the other groups.
    train_score : float
        The chosen candidate's score on the other groups.
    held_out_score : float
        Its score on the held-out group.
    """

    held_out: str
    chosen: str
    train_score: float
    held_out_score: float


@dataclass(frozen=True)
class CVResult:
    """The result of :func:`leave_one_group_out`.

    Attributes
    ----------
    folds : tuple of FoldResult
        One per group, in sorted group order.
    cv_score : float
        The cross-validated score: with ``aggregate="mean"`` the weighted mean over all
        items of their fold's chosen candidate's score (pooled over held-out items).
    in_sample : dict of str to float
        Every candidate's score on all items, in candidate order.
    chosen_all : str
        The candidate chosen on all items: what a product should ship; ``cv_score``
        estimates how well choosing this way does on a group not yet seen.
    """

    folds: tuple[FoldResult, ...]
    cv_score: float
    in_sample: dict[str, float]
    chosen_all: str

    def to_json(self) -> dict:
        """Return a JSON-ready dict: ``folds``, ``cv_score``, ``in_sample``, ``chosen_all``."""
        return {
            "folds": [
                {
                    "held_out": f.held_out,
                    "chosen": f.chosen,
                    "train_score": f.train_score,
                    "held_out_score": f.held_out_score,
                }
                for f in self.folds
            ],
            "cv_score": self.cv_score,
            "in_sample": dict(self.in_sample),
            "chosen_all": self.chosen_all,
        }


def _weighted_mean(values: list[float], weights: list[float]) -> float:
    """Weighted mean with correctly rounded sums (``math.fsum``): order-independent."""
    return math.fsum(v * w for v, w in zip(values, weights, strict=True)) / math.fsum(weights)


def _check(
    scores: Mapping[str, Mapping[str, float]],
    groups: Mapping[str, str],
    weights: Mapping[str, float] | None,
    aggregate: str,
) -> dict[str, float]:
    """Validate the inputs (one-line ValueErrors); return every item's weight."""
    if aggregate not in AGGREGATES:
        raise ValueError(
            f"aggregate={aggregate!r} is not known; use one of {', '.join(AGGREGATES)}"
        )
    if not scores:
        raise ValueError("scores is empty; give at least one candidate -> {item: score}")
    if not groups:
        raise ValueError("groups is empty; give every item's group (item -> group)")
    distinct = sorted(set(groups.values()))
    if len(distinct) < 2:
        raise ValueError(
            f"groups has {len(distinct)} group ({', '.join(map(repr, distinct))}); leaving one "
            "out needs at least 2 groups"
        )
    items = set(groups)
    for candidate, table in scores.items():
        missing = sorted(items - set(table))
        if missing:
            raise ValueError(
                f"candidate {candidate!r} has no score for item {missing[0]!r} "
                f"({len(missing)} missing); score every item of groups"
            )
        extra = sorted(set(table) - items)
        if extra:
            raise ValueError(
                f"candidate {candidate!r} scores item {extra[0]!r}, which has no group; "
                "add it to groups or drop its score"
            )
        for item, value in table.items():
            if not isinstance(value, int | float) or not math.isfinite(value):
                raise ValueError(
                    f"scores[{candidate!r}][{item!r}]={value!r} must be a finite number "
                    "(score a failed run as its worst value, not NaN)"
                )
    out = dict.fromkeys(groups, 1.0)
    if weights is not None:
        unknown = sorted(set(weights) - items)
        if unknown:
            raise ValueError(f"weights names item {unknown[0]!r}, which has no group")
        for item, value in weights.items():
            if not isinstance(value, int | float) or not (math.isfinite(value) and value > 0):
                raise ValueError(f"weights[{item!r}]={value!r} must be a finite number > 0")
            out[item] = float(value)
    return out


def leave_one_group_out(
    scores: Mapping[str, Mapping[str, float]],
    groups: Mapping[str, str],
    *,
    weights: Mapping[str, float] | None = None,
    aggregate: str = "mean",
) -> CVResult:
    """Cross-validate choosing the best candidate, leaving out one group at a time.

    Parameters
    ----------
    scores : mapping of str to (mapping of str to float)
        ``candidate -> item -> score``, higher is better; every candidate scores every
        item of ``groups``. The mapping's order is the candidates' order (ties).
    groups : mapping of str to str
        ``item -> group``; at least two groups.
    weights : mapping of str to float, optional
        Item weights > 0; items not named weigh 1 (default: all 1).
    aggregate : {"mean", "group_mean"}
        How item scores combine into a score of a set of items (Notes).

    Returns
    -------
    CVResult

    Raises
    ------
    ValueError
        For fewer than two groups, a candidate missing an item's score (or scoring an
        item without a group), a non-finite score, a weight <= 0, or an unknown
        ``aggregate``; the message names the candidate, item or value.

    Notes
    -----
    A candidate's score on a set of items is, with ``aggregate="mean"``, the weighted
    mean of its item scores over that set; with ``"group_mean"``, the unweighted mean
    over the set's groups of each group's weighted mean, so a group with many items
    counts as much as one with few.

    Selection on the training groups takes the highest score; an exact tie goes to the
    candidate that comes first in ``scores``. ``chosen_all`` is chosen the same way on
    all items.

    ``cv_score`` with ``"mean"`` pools the held-out items: the weighted mean, over all
    items, of the score of the candidate chosen in the item's fold. It equals the mean of
    the folds' ``held_out_score`` weighted by each group's total item weight, so a large
    group counts more. With ``"group_mean"`` it is the plain mean of the folds'
    ``held_out_score`` (each held-out group counts once). The two agree when every group
    has the same total weight.

    With a single candidate there is nothing to choose and ``cv_score`` equals its
    in-sample score; with several, ``cv_score`` may be below the best in-sample score
    (the price of choosing on the data) or, rarely, above it.

    Examples
    --------
    >>> scores = {"a": {"x1": 1.0, "x2": 0.0, "y1": 0.0}, "b": {"x1": 0.6, "x2": 0.6, "y1": 0.6}}
    >>> result = leave_one_group_out(scores, {"x1": "x", "x2": "x", "y1": "y"})
    >>> [(f.held_out, f.chosen) for f in result.folds], result.cv_score
    ([('x', 'b'), ('y', 'b')], 0.6)
    """
    weight = _check(scores, groups, weights, aggregate)
    candidates = list(scores)
    by_group: dict[str, list[str]] = {}
    for item, group in groups.items():
        by_group.setdefault(group, []).append(item)
    names = sorted(by_group)

    def group_score(candidate: str, group: str) -> float:
        items = by_group[group]
        return _weighted_mean([scores[candidate][i] for i in items], [weight[i] for i in items])

    def score_on(candidate: str, chosen_groups: list[str]) -> float:
        if aggregate == "group_mean":
            return math.fsum(group_score(candidate, g) for g in chosen_groups) / len(chosen_groups)
        items = [i for g in chosen_groups for i in by_group[g]]
        return _weighted_mean([scores[candidate][i] for i in items], [weight[i] for i in items])

    def choose(chosen_groups: list[str]) -> tuple[str, float]:
        best, best_score = candidates[0], score_on(candidates[0], chosen_groups)
        for candidate in candidates[1:]:
            value = score_on(candidate, chosen_groups)
            if value > best_score:  # strictly: an exact tie keeps the earlier candidate
                best, best_score = candidate, value
        return best, best_score

    folds = []
    for held_out in names:
        chosen, train = choose([g for g in names if g != held_out])
        folds.append(FoldResult(held_out, chosen, train, group_score(chosen, held_out)))
    if aggregate == "group_mean":
        cv = math.fsum(f.held_out_score for f in folds) / len(folds)
    else:
        fold_of = {f.held_out: f.chosen for f in folds}
        items = list(groups)
        cv = _weighted_mean(
            [scores[fold_of[groups[i]]][i] for i in items], [weight[i] for i in items]
        )
    in_sample = {c: score_on(c, names) for c in candidates}
    chosen_all, _ = choose(names)
    return CVResult(tuple(folds), cv, in_sample, chosen_all)
