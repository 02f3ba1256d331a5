"""Binary descriptor matching and feature extraction (thesis 5.3.1, 6.10.1).

Run: ``.venv/bin/pytest bench/test_bench_matching.py --device all``. Cases:

- ``knn2``: two nearest neighbours of N query BRIEF descriptors among M map descriptors,
  the Warp popcount kernel on each device against OpenCV's ``BFMatcher`` (one CPU thread)
  in the same run; sizes 1000 x 1000 (one frame against one frame) and 1000 x 20000 (a
  frame against a large map). The Warp result is checked against OpenCV after timing.
- ``extract``: STAR + BRIEF and ORB at 320x240 and 640x480 on a seeded synthetic scene.

The kernel is launched once before timing (compilation and first allocation), and every
timed call ends with a copy back to the host, which synchronises the device.
"""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from exanav.kernels.hamming import knn2_hamming
from exanav.pipeline.landmarks import features
from tests._landmarks_synth import panorama

SIZES = {"1000x1000": (1000, 1000), "1000x20000": (1000, 20000)}


@pytest.fixture(scope="module")
def descriptors() -> dict[str, tuple[np.ndarray, np.ndarray]]:
    rng = np.random.default_rng(2013)
    out = {}
    for name, (n, m) in SIZES.items():
        train = rng.integers(0, 256, (m, 32), dtype=np.uint8)
        query = train[rng.integers(0, m, n)] ^ (rng.random((n, 32)) < 0.06).astype(np.uint8)
        out[name] = (query, train)
    return out


@pytest.mark.parametrize("size", list(SIZES))
def test_knn2_warp(benchmark, device, descriptors, size):
    query, train = descriptors[size]
    knn2_hamming(query, train, device=device)  # compile + warm up
    benchmark.group = f"knn2 {size}"
    benchmark.extra_info["device"] = device
    r = benchmark(knn2_hamming, query, train, device=device)
    ref = cv2.BFMatcher(cv2.NORM_HAMMING).knnMatch(query, train, k=2)
    assert np.array_equal(r.idx1, [p[0].trainIdx for p in ref])
    assert np.array_equal(r.dist2, [int(p[1].distance) for p in ref])


@pytest.mark.parametrize("size", list(SIZES))
def test_knn2_opencv(benchmark, descriptors, size):
    query, train = descriptors[size]
    threads = cv2.getNumThreads()
    cv2.setNumThreads(1)
    try:
        matcher = cv2.BFMatcher(cv2.NORM_HAMMING)
        benchmark.group = f"knn2 {size}"
        ref = benchmark(matcher.knnMatch, query, train, k=2)
    finally:
        cv2.setNumThreads(threads)
    assert len(ref) == query.shape[0]


@pytest.mark.parametrize("scheme", ["star-brief", "orb"])
@pytest.mark.parametrize("shape", [(240, 320), (480, 640)])
def test_extract(benchmark, scheme, shape):
    h, w = shape
    image = cv2.resize(panorama(seed=1, width=1280), (w, h))
    ext = features.create(scheme, 1000)
    benchmark.group = f"extract {w}x{h}"
    f = benchmark(ext.extract, image)
    assert len(f) > 20


@pytest.mark.parametrize("voting", ["thesis", "product"])
def test_replay_votes(benchmark, voting):
    """One replay frame's votes: 500 map landmarks against 600 features (5 Hz: < 200 ms).

    ``thesis``: the one-way ratio test (two neighbours); ``product``: the default
    estimator (mutual matches weighted 4 plus 4 nearest candidates both ways), both
    followed by the weighted 5.3.5 histogram, on one OpenCV thread.
    """
    from exanav.pipeline.landmarks.histogram import vote
    from exanav.pipeline.landmarks.matching import PRODUCT_VOTES, THESIS_VOTES, heading_votes

    rng = np.random.default_rng(5)
    lm = rng.integers(0, 256, (500, 32), dtype=np.uint8)
    xy_lm = np.c_[rng.uniform(0, 320, 500), rng.uniform(0, 240, 500)]
    seen = rng.choice(500, 400, replace=False)
    feats = np.r_[lm[seen] ^ (rng.random((400, 32)) < 0.05).astype(np.uint8),
                  rng.integers(0, 256, (200, 32), dtype=np.uint8)]
    xy_f = np.r_[xy_lm[seen] - [12.0, 0.0], np.c_[rng.uniform(0, 320, 200),
                                                   rng.uniform(0, 240, 200)]]
    cfg = THESIS_VOTES if voting == "thesis" else PRODUCT_VOTES

    def frame():
        v = heading_votes(xy_lm, lm, xy_f, feats, cfg)
        return vote(v.dx, weights=v.weight, refine=v.is_match)

    threads = cv2.getNumThreads()
    cv2.setNumThreads(1)
    try:
        benchmark.group = "replay votes 500 landmarks x 600 features"
        h = benchmark(frame)
    finally:
        cv2.setNumThreads(threads)
    assert h.mode == pytest.approx(12.0, abs=0.5)
