"""The chapter 6 study: heading success per feature scheme, feature count and method.

For every scheme and feature count, every image of a place is described once, every
ordered pair of images of that place is matched once
(:func:`exanav.pipeline.landmarks.matching.match`), and each heading method judges the pair against
the ground truth. The unit of parallel work is one (scheme, count, place): :func:`evaluate_place` is
self-contained and deterministic, so :func:`run_study` gives the same outcomes on one worker, N
local processes or a Dask cluster (only the measured extraction times differ).

References
----------
De Cristóforis (2013), sections 6.9 to 6.11; Krajník et al., "Image features for visual
teach-and-repeat navigation in changing environments", RAS 2016 (the 35 px criterion).
"""

from __future__ import annotations

import logging
import math
import threading
import time
import zlib
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass, field
from typing import Any

import numpy as np

from exanav.pipeline.evaluation.cross_validation import CVResult, leave_one_group_out
from exanav.pipeline.evaluation.datasets import Dataset, ImageRef, read_image
from exanav.pipeline.evaluation.executor import ProgressFn, run_tasks
from exanav.pipeline.evaluation.heading import (
    HeadingEstimate,
    Outcome,
    camera_matrix,
    epipolar_heading,
    histogram_voting,
    judge,
)
from exanav.pipeline.evaluation.voting import DEFAULT_KNN, DEFAULT_MATCH_WEIGHT, VOTINGS
from exanav.pipeline.landmarks.matching import PROTOCOLS as VOTE_PROTOCOLS
from exanav.pipeline.landmarks.matching import VoteConfig, nearest_neighbours, select_votes

__all__ = [
    "GREY_MODES",
    "METHODS",
    "PAIRS",
    "PROTOCOLS",
    "VOTINGS",
    "PairRecord",
    "PlaceResult",
    "StudyConfig",
    "StudyResult",
    "evaluate_place",
    "run_study",
]

_log = logging.getLogger(__name__)

METHODS: tuple[str, ...] = ("histogram", "epipolar")
#: Which image pairs of a place are compared: every ordered pair (660 on
#: the 5x12 set), or each unordered pair once (a < b, as GRIEF ``match_all.cpp``: 330).
PAIRS: tuple[str, ...] = ("ordered", "unordered")
#: How images become grey: the file decoder's own conversion (``IMREAD_GRAYSCALE``;
#: libpng's for PNG), or OpenCV's ``cvtColor`` BGR->grey (what OpenCV's BMP/PPM
#: decoders compute, i.e. what the GRIEF tools saw on their ``.bmp``/``.ppm`` files).
GREY_MODES: tuple[str, ...] = ("decoder", "bgr2gray")

#: Matching presets: the thesis (6.10.1: one-way ratio test 0.8) and the GRIEF
#: evaluation (gestom/GRIEF tools/match_all.cpp: mutual nearest neighbours with a
#: strict ratio of 1.0, and votes only from matches less than 100 rows apart). The
#: default is GRIEF's, the matches of exanav's estimator (PRODUCT_VOTES).
PROTOCOLS: dict[str, dict[str, Any]] = {
    name: {"ratio": v.ratio, "cross_check": v.cross_check, "vertical_limit_px": v.vertical_limit_px}
    for name, v in VOTE_PROTOCOLS.items()
}
TOLERANCES_PX: tuple[float, ...] = (20.0, 35.0)
_EXTRACT_LOCK = threading.Lock()


@dataclass(frozen=True)
class StudyConfig:
    """Knobs of the study; defaults follow the thesis unless noted.

    Attributes
    ----------
    features : tuple of str
        Schemes of :func:`exanav.pipeline.landmarks.features.create`.
    counts : tuple of int
        Feature counts (keypoints kept per image, strongest first).
    methods : tuple of str
        ``"histogram"`` and/or ``"epipolar"``.
    px_per_degree : float
        Pixels per degree of yaw: judges the 2-degree criterion and, unless
        ``hfov_deg`` is set, derives the focal length (35, as the GRIEF papers).
    hfov_deg : float or None
        Horizontal field of view for the derived intrinsics (None: from px_per_degree).
    ratio : float
        Ratio test of the matcher (1.0, GRIEF's; the thesis's 6.10.1 is 0.8).
    cross_check : bool
        Keep only mutual matches (a->b and b->a agree), as the GRIEF evaluation and the
        replayer's default estimator do (True).
    bin_width : int
        ``n`` of histogram voting (20 px, as section 5.3.5).
    margin : int or None
        ``e`` of histogram voting (2); None: no failure outcome (GRIEF).
    vertical_limit_px : float or None
        Histogram voting ignores matches whose rows differ by this much (100, GRIEF's;
        None: none, the thesis).
    ransac_threshold_px : float
        RANSAC inlier distance of the fundamental matrix [px].
    thresholds : tuple of (str, float)
        Detector thresholds per scheme passed to ``create(threshold=...)``; schemes not
        listed use the extractor's default. STAR's default response threshold (30) gives
        about 720 keypoints on these 1024x384 images, so the study lowers it to 1 (the
        lowest the extractor accepts; GRIEF used 0) and keeps the strongest N, as the
        GRIEF evaluation does, so that the feature counts can be reached.
    star : tuple of int
        STAR's ``(max_size, line_threshold_projected, line_threshold_binarized,
        suppress_nonmax_size)`` (see :class:`exanav.pipeline.landmarks.features.StarParams`);
        the default ``(45, 10, 8, 5)`` is OpenCV's and GRIEF's.
    pairs : str
        ``"ordered"`` (every ordered pair) or ``"unordered"`` (a < b only, as GRIEF).
    grey : str
        ``"decoder"`` or ``"bgr2gray"``, see :data:`GREY_MODES`.
    device : str or None
        Matching device (None: OpenCV's matcher; a Warp device: the popcount kernel).
        The ``"knn"`` votes always use OpenCV's matcher.
    voting : str
        Which correspondences histogram voting counts (:data:`VOTINGS`): ``"weighted"``
        (the default, the replayer's: the protocol's matches weighted ``match_weight``
        plus every feature's ``knn`` nearest descriptors, both directions, weighted 1),
        ``"matches"`` (the protocol's matches only, thesis and GRIEF) or ``"knn"`` (the
        candidates only). See :meth:`vote_config`. The epipolar method always uses the
        protocol's matches.
    knn : int
        ``k`` of ``"knn"`` and ``"weighted"`` voting (4).
    match_weight : float
        Weight of a match's vote in ``"weighted"`` voting (4).
    grid : tuple of (int, float)
        Candidate ``(knn, match_weight)`` settings to choose from leave-one-place-out
        (``"knn"`` / ``"weighted"`` voting); empty: evaluate ``(knn, match_weight)``
        only. Every candidate votes on the same neighbour search of each pair.
    seed : int
        Seeds RANSAC (per pair, from this seed and the pair's indices).
    """

    features: tuple[str, ...] = ("star-brief",)
    counts: tuple[int, ...] = (1000,)
    methods: tuple[str, ...] = ("histogram",)
    px_per_degree: float = 35.0
    hfov_deg: float | None = None
    ratio: float = 1.0
    cross_check: bool = True
    bin_width: int = 20
    margin: int | None = 2
    vertical_limit_px: float | None = 100.0
    ransac_threshold_px: float = 1.0
    thresholds: tuple[tuple[str, float], ...] = (("star-brief", 1.0),)
    star: tuple[int, int, int, int] = (45, 10, 8, 5)
    pairs: str = "ordered"
    grey: str = "decoder"
    device: str | None = None
    voting: str = "weighted"
    knn: int = DEFAULT_KNN
    match_weight: float = DEFAULT_MATCH_WEIGHT
    grid: tuple[tuple[int, float], ...] = ()
    seed: int = 0

    def __post_init__(self) -> None:
        from exanav.pipeline.landmarks.features import SCHEMES

        if self.voting not in VOTINGS:
            raise ValueError(f"voting={self.voting!r} is unknown; use {' or '.join(VOTINGS)}")
        if int(self.knn) != self.knn or self.knn < 1:
            raise ValueError(f"knn={self.knn} must be a positive integer (neighbours, e.g. 4)")
        if self.grid and self.voting == "matches":
            raise ValueError(
                f"grid={self.grid} needs voting='knn' or 'weighted'; the matches have no "
                "parameter to choose"
            )
        for knn, weight in ((self.knn, self.match_weight), *self.grid):
            self.vote_config(knn, weight)  # validates, naming the bad value
        if len(set(self.grid)) != len(self.grid):
            raise ValueError(f"grid={self.grid} repeats a candidate; list each once")
        self.candidates()

        if self.pairs not in PAIRS:
            raise ValueError(f"pairs={self.pairs!r} is unknown; use {' or '.join(PAIRS)}")
        if self.grey not in GREY_MODES:
            raise ValueError(f"grey={self.grey!r} is unknown; use {' or '.join(GREY_MODES)}")
        if len(self.star) != 4:
            raise ValueError(
                f"star={self.star} must be 4 integers (max_size, line_threshold_projected, "
                "line_threshold_binarized, suppress_nonmax_size), e.g. (45, 10, 8, 5)"
            )
        self.star_params()  # validates the values, naming the bad one

        if not self.features:
            raise ValueError("features=() is empty; pass at least one scheme, e.g. star-brief")
        for scheme in self.features:
            if scheme not in SCHEMES:
                raise ValueError(
                    f"features: {scheme!r} is unknown; choose from {', '.join(SCHEMES)} "
                    f"(SURF is not in the OpenCV pip wheels)"
                )
        if not self.counts or any(int(c) != c or c < 1 for c in self.counts):
            raise ValueError(f"counts={self.counts} must be positive integers, e.g. 1000,1600")
        for method in self.methods:
            if method not in METHODS:
                raise ValueError(f"methods: {method!r} is unknown; use histogram or epipolar")
        if not self.methods:
            raise ValueError("methods=() is empty; pass histogram, epipolar or both")
        if not self.px_per_degree > 0:
            raise ValueError(f"px_per_degree={self.px_per_degree} must be > 0, e.g. 35")
        if not 0 < self.ratio <= 1:
            raise ValueError(f"ratio={self.ratio} must be in (0, 1]; the thesis uses 0.8")

    @property
    def tolerances_px(self) -> dict[str, float]:
        """The judging tolerances by name: ``20px``, ``35px`` and ``2deg``."""
        out = {f"{t:.0f}px": t for t in TOLERANCES_PX}
        out["2deg"] = 2.0 * self.px_per_degree
        return out

    def vote_config(self, knn: int | None = None, match_weight: float | None = None) -> VoteConfig:
        """Return the votes of ``voting`` (by default with the config's ``knn``, ``match_weight``).

        ``"matches"``: the protocol's matches, unit votes (``knn = 0``); ``"knn"``: only
        the candidates (``match_weight = 0``); ``"weighted"``: both. The default
        StudyConfig gives :data:`exanav.pipeline.landmarks.matching.PRODUCT_VOTES`, the
        replayer's estimator.
        """
        k = self.knn if knn is None else knn
        w = self.match_weight if match_weight is None else match_weight
        if self.voting == "matches":
            k, w = 0, 1.0
        elif self.voting == "knn":
            w = 0.0
        return VoteConfig(
            ratio=self.ratio,
            cross_check=self.cross_check,
            knn=int(k),
            match_weight=float(w),
            vertical_limit_px=self.vertical_limit_px,
        )

    def candidates(self) -> dict[str, VoteConfig]:
        """Estimators evaluated, by label: the grid's (``"k=4,w=4"``) or the config's own ("")."""
        if not self.grid:
            return {"": self.vote_config()}
        out = {}
        for k, w in self.grid:
            label = f"k={k}" if self.voting == "knn" else f"k={k},w={w:g}"
            out[label] = self.vote_config(k, w)
        if len(out) != len(self.grid):
            raise ValueError(f"grid={self.grid} gives the same estimator twice for {self.voting}")
        return out

    def star_params(self) -> Any:
        """Return :attr:`star` as a :class:`exanav.pipeline.landmarks.features.StarParams`."""
        from exanav.pipeline.landmarks.features import StarParams

        return StarParams(*(int(v) for v in self.star))

    def threshold(self, scheme: str) -> float | None:
        """Return the detector threshold configured for ``scheme`` (None: the default)."""
        return dict(self.thresholds).get(scheme)


@dataclass(frozen=True)
class PairRecord:
    """The outcome of one method on one ordered pair.

    Attributes
    ----------
    scheme, n_features, method : str, int, str
        What was evaluated.
    place, a, b : int
        The pair (place index, season indices).
    truth_px, shift_px : float
        Ground truth and estimate of ``x_a - x_b`` [px] (NaN: failure).
    failure : str or None
        The method's reason for declining.
    n_matches, support, second : int or float
        Correspondences (votes), and the method's support figures (see HeadingEstimate).
    estimator : str
        Label of the grid candidate that produced it ("" without a grid).
    """

    scheme: str
    n_features: int
    method: str
    place: int
    a: int
    b: int
    truth_px: float
    shift_px: float
    failure: str | None
    n_matches: int
    support: float
    second: float
    estimator: str = ""

    def outcome(self, tolerance_px: float) -> Outcome:
        """Judge this record at ``tolerance_px``."""
        return judge(self.shift_px, self.truth_px, tolerance_px)


@dataclass(frozen=True)
class PlaceResult:
    """Everything one task found: extraction stats and pair records of one place.

    Attributes
    ----------
    scheme, n_features, place : str, int, int
        The task.
    n_keypoints : tuple of int
        Keypoints per season image.
    extract_ms : tuple of float
        CPU time of each image's extraction [ms], one OpenCV thread (varies run to run).
    records : tuple of PairRecord
    """

    scheme: str
    n_features: int
    place: int
    n_keypoints: tuple[int, ...]
    extract_ms: tuple[float, ...]
    records: tuple[PairRecord, ...]


@dataclass(frozen=True)
class _PlaceTask:
    scheme: str
    n_features: int
    place: int
    images: tuple[ImageRef, ...]
    config: StudyConfig


def _pair_seed(seed: int, scheme: str, n_features: int, place: int, a: int, b: int) -> int:
    key = f"{seed}:{scheme}:{n_features}:{place}:{a}:{b}".encode()
    return zlib.crc32(key) & 0x7FFFFFFF


def _correspondences(
    fa: Any, fb: Any, config: StudyConfig, binary: bool
) -> tuple[np.ndarray, np.ndarray]:
    """Tentative correspondences ``(xy_a, xy_b)``, each (M, 2), between two feature sets."""
    from exanav.pipeline.landmarks.matching import match

    if len(fa) < 2 or len(fb) < 2:
        return np.zeros((0, 2)), np.zeros((0, 2))
    ab = match(fa.descriptors, fb.descriptors, config.ratio, binary=binary, device=config.device)
    ia, ib = ab.idx_a, ab.idx_b
    if config.cross_check:
        ba = match(
            fb.descriptors, fa.descriptors, config.ratio, binary=binary, device=config.device
        )
        back = np.full(len(fb), -1, np.int64)
        back[ba.idx_a] = ba.idx_b
        keep = back[ib] == ia
        ia, ib = ia[keep], ib[keep]
    return fa.xy[ia].astype(np.float64), fb.xy[ib].astype(np.float64)


def _epipolar(
    xy_a: np.ndarray, xy_b: np.ndarray, K: np.ndarray, config: StudyConfig, seed: int
) -> HeadingEstimate:
    return epipolar_heading(
        xy_a, xy_b, K, ransac_threshold_px=config.ransac_threshold_px, seed=seed
    )


def _vote_estimates(
    fa: Any, fb: Any, config: StudyConfig, binary: bool
) -> dict[str, HeadingEstimate]:
    """Histogram voting of every candidate estimator over one shared neighbour search."""
    estimators = config.candidates()
    k = max(v.neighbours for v in estimators.values())
    device = config.device if k == 2 else None
    nb = nearest_neighbours(fa.descriptors, fb.descriptors, k, binary=binary, device=device)
    out = {}
    for label, votes in estimators.items():
        cast = select_votes(nb, fa.xy, fb.xy, votes)  # applies the row limit
        out[label] = histogram_voting(
            fa.xy[cast.idx_a], fb.xy[cast.idx_b], config.bin_width, config.margin,
            weights=cast.weight,
        )
    return out


def evaluate_place(task: _PlaceTask, clock: Callable[[], float] = time.thread_time) -> PlaceResult:
    """Evaluate one (scheme, count, place): extract, match every ordered pair, judge.

    Parameters
    ----------
    task : _PlaceTask
        Built by :func:`run_study`.
    clock : callable
        Seconds, for the extraction times (injectable for tests). The default is the CPU
        time of this thread, with OpenCV held to one thread meanwhile, so that the times
        measure the extractor, not the other load on a shared machine.

    Returns
    -------
    PlaceResult
    """
    import cv2

    from exanav.kernels.device import init
    from exanav.pipeline.landmarks.features import create, to_grey

    init()
    cfg = task.config
    extractor = create(
        task.scheme,
        task.n_features,
        threshold=cfg.threshold(task.scheme),
        star=cfg.star_params() if task.scheme == "star-brief" else None,
    )
    feats, times = [], []
    shape: tuple[int, ...] | None = None
    # OpenCV's thread count is process-global: hold the lock so that tasks sharing a
    # process (Dask threads) neither race on it nor time each other's extractions
    with _EXTRACT_LOCK:
        threads = cv2.getNumThreads()
        cv2.setNumThreads(1)
        try:
            for ref in task.images:
                if cfg.grey == "decoder":
                    grey = read_image(ref, grey=True)
                else:
                    grey = to_grey(read_image(ref))
                shape = shape or grey.shape
                start = clock()
                feats.append(extractor.extract(grey))
                times.append(1000.0 * (clock() - start))
        finally:
            cv2.setNumThreads(threads)
    assert shape is not None
    height, width = shape[:2]
    K = camera_matrix(width, height, hfov_deg=cfg.hfov_deg, px_per_degree=cfg.px_per_degree)
    records: list[PairRecord] = []
    n = len(task.images)
    for a in range(n):
        for b in range(n):
            if a == b or (cfg.pairs == "unordered" and b < a):
                continue
            if "epipolar" in cfg.methods:
                xy_a, xy_b = _correspondences(feats[a], feats[b], cfg, extractor.binary)
            truth = task.images[a].offset_px - task.images[b].offset_px
            seed = _pair_seed(cfg.seed, task.scheme, task.n_features, task.place, a, b)
            for method in cfg.methods:
                if method == "histogram":
                    ests = _vote_estimates(feats[a], feats[b], cfg, extractor.binary)
                else:
                    ests = {"": _epipolar(xy_a, xy_b, K, cfg, seed)}
                for label, est in ests.items():
                    records.append(
                        PairRecord(
                            task.scheme,
                            task.n_features,
                            method,
                            task.place,
                            a,
                            b,
                            float(truth),
                            float(est.shift_px),
                            est.failure,
                            est.n_matches,
                            est.support,
                            est.second,
                            label,
                        )
                    )
    return PlaceResult(
        task.scheme,
        task.n_features,
        task.place,
        tuple(len(f) for f in feats),
        tuple(times),
        tuple(records),
    )


@dataclass
class StudyResult:
    """All records of a study and their summaries.

    Attributes
    ----------
    dataset : str
        Dataset directory.
    config : StudyConfig
    places : list of PlaceResult
        In task order (scheme, count, place).
    wall_s : float
        Wall time of the whole study [s].
    """

    dataset: str
    config: StudyConfig
    places: list[PlaceResult] = field(default_factory=list)
    wall_s: float = 0.0
    _lopo: dict[tuple[str, int, str, float], CVResult | None] = field(
        default_factory=dict, repr=False, compare=False
    )

    @property
    def records(self) -> list[PairRecord]:
        """Every pair record, in task order."""
        return [r for p in self.places for r in p.records]

    def lopo(
        self, scheme: str, n_features: int, method: str, tolerance_px: float = 35.0
    ) -> CVResult | None:
        """Choose the grid's estimator leave-one-place-out (None without a grid).

        Each pair scores 1 when correct at ``tolerance_px`` and 0 otherwise (incorrect
        or failure), so a score is 1 - error rate; the candidates are tried in grid
        order (an exact tie goes to the earlier one) by
        :func:`exanav.pipeline.evaluation.cross_validation.leave_one_group_out`, every place
        left out in turn. Epipolar records have no grid.
        """
        if not self.config.grid or method != "histogram":
            return None
        key = (scheme, n_features, method, float(tolerance_px))
        if key in self._lopo:
            return self._lopo[key]
        scores: dict[str, dict[str, float]] = {c: {} for c in self.config.candidates()}
        groups: dict[str, str] = {}
        for p in self.places:
            if (p.scheme, p.n_features) != (scheme, n_features):
                continue
            for r in p.records:
                if r.method != method:
                    continue
                item = f"{r.place}:{r.a}:{r.b}"
                groups[item] = f"place {r.place}"
                correct = r.outcome(tolerance_px) is Outcome.CORRECT
                scores[r.estimator][item] = 1.0 if correct else 0.0
        places = set(groups.values())
        result = leave_one_group_out(scores, groups) if len(places) >= 2 else None
        self._lopo[key] = result
        return result

    def reported_estimator(self, scheme: str, n_features: int, method: str) -> str:
        """Label of the estimator whose records the summary reports.

        Without a grid (or for the epipolar method) the config's own (""); with one, the
        candidate chosen on all places (``lopo(...).chosen_all``), judged at 35 px, or the
        first candidate when there is a single place.
        """
        if not self.config.grid or method != "histogram":
            return ""
        cv = self.lopo(scheme, n_features, method, 35.0)
        return cv.chosen_all if cv is not None else next(iter(self.config.candidates()))

    def outcome_counts(
        self,
        scheme: str,
        n_features: int,
        method: str,
        tolerance_px: float,
        place: int | None = None,
        estimator: str | None = None,
    ) -> dict[str, int]:
        """Count correct / incorrect / failure for one selection of records.

        ``estimator``: a grid label (None: :meth:`reported_estimator`).
        """
        if estimator is None:
            estimator = self.reported_estimator(scheme, n_features, method)
        counts = {o.value: 0 for o in Outcome}
        for p in self.places:
            if p.scheme != scheme or p.n_features != n_features:
                continue
            if place is not None and p.place != place:
                continue
            for r in p.records:
                if r.method == method and r.estimator == estimator:
                    counts[r.outcome(tolerance_px).value] += 1
        return counts

    def extraction(self, scheme: str, n_features: int) -> tuple[float, float]:
        """Mean extraction time [ms] and mean keypoints per image of one (scheme, count)."""
        times = [
            t
            for p in self.places
            if (p.scheme, p.n_features) == (scheme, n_features)
            for t in p.extract_ms
        ]
        kps = [
            k
            for p in self.places
            if (p.scheme, p.n_features) == (scheme, n_features)
            for k in p.n_keypoints
        ]
        if not times:
            return math.nan, math.nan
        return float(np.mean(times)), float(np.mean(kps))

    def summary(self) -> list[dict[str, Any]]:
        """One dict per (scheme, method, count): the ``results`` of ``--json``.

        Fractions ``correct``, ``incorrect``, ``failure`` are judged at 35 px;
        ``error_rate_20px`` / ``error_rate_35px`` are incorrect + failure at 20 / 35 px;
        ``correct_2deg`` / ``incorrect_2deg`` at 2 degrees (``2 * px_per_degree``).
        With a grid they are the in-sample figures of the candidate chosen on all places
        (``"estimator"``), and ``"lopo"`` holds the leave-one-place-out choice beside
        them: ``error_rate_35px`` (pooled held-out error), ``folds`` (each held-out
        place, the candidate chosen without it, its training and held-out error),
        ``in_sample`` (every candidate's error on all places) and ``chosen_all``.
        """
        cfg = self.config
        tol = cfg.tolerances_px
        out = []
        for scheme in cfg.features:
            for method in cfg.methods:
                for n in cfg.counts:
                    c35 = self.outcome_counts(scheme, n, method, tol["35px"])
                    c20 = self.outcome_counts(scheme, n, method, tol["20px"])
                    c2d = self.outcome_counts(scheme, n, method, tol["2deg"])
                    pairs = sum(c35.values())
                    if pairs == 0:
                        continue
                    ms, kps = self.extraction(scheme, n)
                    row: dict[str, Any] = {}
                    cv = self.lopo(scheme, n, method, tol["35px"])
                    if cv is not None:
                        row["estimator"] = self.reported_estimator(scheme, n, method)
                        row["lopo"] = _lopo_json(cv)
                    out.append(
                        {
                            "features": scheme,
                            "method": method,
                            "n_features": int(n),
                            "pairs": pairs,
                            "correct": c35["correct"] / pairs,
                            "incorrect": c35["incorrect"] / pairs,
                            "failure": c35["failure"] / pairs,
                            "error_rate_20px": 1.0 - c20["correct"] / pairs,
                            "error_rate_35px": 1.0 - c35["correct"] / pairs,
                            "correct_2deg": c2d["correct"] / pairs,
                            "incorrect_2deg": c2d["incorrect"] / pairs,
                            "extract_ms": ms,
                            "mean_keypoints": kps,
                            **row,
                        }
                    )
        return out

    def to_json(self) -> dict[str, Any]:
        """Return the ``--json`` object: dataset, settings, ``results`` and wall time."""
        cfg = asdict(self.config)
        cfg["thresholds"] = dict(self.config.thresholds)
        return {
            "dataset": self.dataset,
            "config": cfg,
            "results": self.summary(),
            "wall_s": self.wall_s,
        }


def _lopo_json(cv: CVResult) -> dict[str, Any]:
    """Return the ``"lopo"`` object of a result row, in error rates (1 - score)."""
    return {
        "error_rate_35px": 1.0 - cv.cv_score,
        "folds": [
            {
                "held_out": f.held_out,
                "chosen": f.chosen,
                "train_error": 1.0 - f.train_score,
                "held_out_error": 1.0 - f.held_out_score,
            }
            for f in cv.folds
        ],
        "in_sample": {c: 1.0 - v for c, v in cv.in_sample.items()},
        "chosen_all": cv.chosen_all,
    }


def run_study(
    dataset: Dataset,
    config: StudyConfig,
    *,
    workers: int = 1,
    scheduler: Any = None,
    progress: ProgressFn | None = None,
    places: Sequence[int] | None = None,
) -> StudyResult:
    """Run the study over every scheme, count and place of ``dataset``.

    Parameters
    ----------
    dataset : Dataset
        From :func:`exanav.pipeline.evaluation.datasets.load_dataset`.
    config : StudyConfig
    workers : int
        Local processes (1: in this process).
    scheduler : str or dask.distributed.Client or None
        Run the tasks on this Dask cluster instead.
    progress : callable or None
        See :func:`exanav.pipeline.evaluation.executor.run_tasks`.
    places : sequence of int or None
        Evaluate only these places (None: all).

    Returns
    -------
    StudyResult
    """
    chosen = list(range(dataset.n_places)) if places is None else list(places)
    for p in chosen:
        if not 0 <= p < dataset.n_places:
            raise ValueError(f"places: {p} is out of range; the dataset has {dataset.n_places}")
    tasks = [
        _PlaceTask(scheme, int(n), p, dataset.images[p], config)
        for scheme in config.features
        for n in config.counts
        for p in chosen
    ]
    start = time.perf_counter()
    results = run_tasks(
        evaluate_place, tasks, workers=workers, scheduler=scheduler, progress=progress
    )
    wall = time.perf_counter() - start
    _log.info("study of %d tasks took %.1f s", len(tasks), wall)
    return StudyResult(str(dataset.root), config, list(results), wall)
