"""Feature evaluation on the real Stromovka 5 x 12 set (thesis 6.10, 6.11, figure 6.20).

Run: ``.venv/bin/pytest bench/test_bench_eval_features.py --device all``. Skipped when
``/work/shared/data/stromovka-5x12`` (or ``$EXANAV_STROMOVKA``) is not present. Cases:

- ``extract``: every scheme at 100 to 1600 features on one 1024x384 image (figure 6.20),
  one OpenCV thread;
- ``pair``: one image pair at 1000 STAR+BRIEF features: matching (OpenCV's BFMatcher,
  and the Warp popcount kernel on each device) plus histogram voting or the epipolar
  method; the estimate is checked against the ground truth after timing (a pair both
  methods get right in the full study);
- ``voting``: one image pair at 1600 STAR+BRIEF features, GRIEF protocol: mutual
  nearest-neighbour matches, or the 4 nearest neighbours of every feature both ways
  (``--voting knn``), each followed by histogram voting (matching included);
- ``place``: the whole study of location V (132 ordered pairs) at 1000 STAR+BRIEF
  features with histogram voting, one worker; its 2-degree success rate is checked
  against thesis Table 6.2 (96.9 %) after timing.

The full study is a CLI run (``exanav eval-features ... --workers 2``), see docs/FEATURES.md.
"""

from __future__ import annotations

import os
from pathlib import Path

import cv2
import pytest

from exanav.pipeline.evaluation.datasets import load_dataset, read_image
from exanav.pipeline.evaluation.heading import camera_matrix, epipolar_heading, histogram_voting
from exanav.pipeline.evaluation.study import StudyConfig, run_study
from exanav.pipeline.landmarks.features import SCHEMES, create
from exanav.pipeline.landmarks.matching import match

ROOT = Path(os.environ.get("EXANAV_STROMOVKA", "/work/shared/data/stromovka-5x12"))

pytestmark = pytest.mark.skipif(not ROOT.is_dir(), reason=f"{ROOT} not present")


@pytest.fixture(scope="module")
def dataset():
    return load_dataset(ROOT)


@pytest.fixture(scope="module", autouse=True)
def one_thread():
    threads = cv2.getNumThreads()
    cv2.setNumThreads(1)
    yield
    cv2.setNumThreads(threads)


@pytest.mark.parametrize("count", [100, 400, 1000, 1600])
@pytest.mark.parametrize("scheme", SCHEMES)
def test_extract(benchmark, dataset, scheme, count):
    grey = read_image(dataset.images[4][0], grey=True)
    ext = create(scheme, count, threshold=StudyConfig().threshold(scheme))
    ext.extract(grey)
    benchmark.group = f"extract 1024x384, {count} features"
    f = benchmark(ext.extract, grey)
    assert 0.7 * count <= len(f) <= count


@pytest.mark.parametrize("method", ["histogram", "epipolar"])
@pytest.mark.parametrize("matcher", ["opencv", "warp"])
def test_pair(benchmark, dataset, method, matcher, device):
    if matcher == "opencv" and device != "cpu":
        pytest.skip("OpenCV matching runs on the CPU only")
    ext = create("star-brief", 1000, threshold=1)
    a, b = dataset.images[4][0], dataset.images[4][1]  # location V, months 1 and 2
    fa, fb = (ext.extract(read_image(r, grey=True)) for r in (a, b))
    K = camera_matrix(1024, 384, px_per_degree=35.0)
    dev = None if matcher == "opencv" else device

    def run():
        m = match(fa.descriptors, fb.descriptors, 0.8, binary=True, device=dev)
        xa, xb = fa.xy[m.idx_a], fb.xy[m.idx_b]
        if method == "histogram":
            return histogram_voting(xa, xb)
        return epipolar_heading(xa, xb, K, seed=0)

    run()  # compile the Warp kernel / warm caches
    benchmark.group = f"pair 1000 star-brief {method}"
    benchmark.extra_info["device"] = device
    est = benchmark(run)
    assert abs(est.shift_px - (a.offset_px - b.offset_px)) <= 70.0  # 2 degrees


@pytest.mark.parametrize("voting", ["matches", "knn", "weighted"])
def test_voting(benchmark, dataset, voting):
    """One pair at 1600 features: neighbour search, votes and histogram voting."""
    from exanav.pipeline.landmarks.matching import heading_votes

    votes = StudyConfig(counts=(1600,), margin=None, voting=voting).vote_config()
    ext = create("star-brief", 1600, threshold=1)
    a, b = dataset.images[4][0], dataset.images[4][1]  # location V, months 1 and 2
    fa, fb = (ext.extract(read_image(r, grey=True)) for r in (a, b))

    def run():
        v = heading_votes(fa.xy, fa.descriptors, fb.xy, fb.descriptors, votes)
        return histogram_voting(fa.xy[v.idx_a], fb.xy[v.idx_b], 20, None, weights=v.weight)

    benchmark.group = "pair 1600 star-brief grief, histogram voting"
    est = benchmark(run)
    assert abs(est.shift_px - (a.offset_px - b.offset_px)) <= 35.0


def test_place(benchmark, dataset):
    cfg = StudyConfig(features=("star-brief",), counts=(1000,), methods=("histogram",))
    benchmark.group = "study location V"
    result = benchmark.pedantic(
        run_study, args=(dataset, cfg), kwargs={"places": [4]}, rounds=1, iterations=1
    )
    counts = result.outcome_counts("star-brief", 1000, "histogram", 70.0, place=4)
    assert sum(counts.values()) == 132
    assert counts["correct"] / 132 >= 0.9  # thesis Table 6.2, location V: 96.9 %
