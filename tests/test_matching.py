import cv2
import numpy as np
import pytest

from exanav.pipeline.landmarks import features
from exanav.pipeline.landmarks.matching import knn2, match
from tests._landmarks_synth import panorama, view


def _opencv_ratio(a, b, ratio, norm):
    out = []
    for p in cv2.BFMatcher(norm).knnMatch(a, b, k=2):
        if len(p) == 2 and p[0].distance < ratio * p[1].distance:
            out.append((p[0].queryIdx, p[0].trainIdx))
    return out


@pytest.fixture(scope="module")
def brief_pair():
    scene = panorama(seed=5)
    ext = features.create("star-brief", 400)
    return ext.extract(view(scene, 200)), ext.extract(view(scene, 230))


def test_opencv_and_warp_paths_agree_with_bfmatcher(device, brief_pair):
    a, b = brief_pair
    ref = _opencv_ratio(a.descriptors, b.descriptors, 0.8, cv2.NORM_HAMMING)
    for dev in (None, device):
        m = match(a.descriptors, b.descriptors, binary=True, device=dev)
        assert list(zip(m.idx_a.tolist(), m.idx_b.tolist(), strict=True)) == ref
    assert len(ref) > 20


def test_matches_recover_the_image_shift(brief_pair):
    a, b = brief_pair
    m = match(a.descriptors, b.descriptors)
    dx = a.xy[m.idx_a, 0] - b.xy[m.idx_b, 0]
    assert np.mean(np.abs(dx - 30.0) < 1.0) > 0.9


def test_sift_uses_l2():
    scene = panorama(seed=6)
    ext = features.create("sift", 300)
    a, b = ext.extract(view(scene, 0)), ext.extract(view(scene, 25))
    m = match(a.descriptors, b.descriptors, binary=False)
    assert m.idx_a.tolist() == [
        q for q, _ in _opencv_ratio(a.descriptors, b.descriptors, 0.8, cv2.NORM_L2)
    ]
    dx = a.xy[m.idx_a, 0] - b.xy[m.idx_b, 0]
    assert np.mean(np.abs(dx - 25.0) < 1.0) > 0.9


def test_ratio_rejects_ambiguous_and_needs_two_candidates(device, rng):
    b = rng.integers(0, 256, (3, 32), dtype=np.uint8)
    b[1] = b[0]
    a = b[[0, 2]]
    m = match(a, b, device=device)
    assert m.idx_a.tolist() == [1] and m.idx_b.tolist() == [2]  # row 0 is ambiguous
    assert len(match(a, b[:1], device=device)) == 0
    assert len(match(a[:0], b)) == 0
    assert knn2(a, b[:0])[0].tolist() == [-1, -1]


def test_bad_arguments_are_named(rng):
    d = rng.integers(0, 256, (3, 32), dtype=np.uint8)
    with pytest.raises(ValueError, match=r"ratio=1\.5"):
        match(d, d, 1.5)
    with pytest.raises(ValueError, match="desc_a dtype=float32 must be uint8"):
        match(d.astype(np.float32), d)
    with pytest.raises(ValueError, match="desc_b has D=16"):
        match(d, d[:, :16])
    with pytest.raises(ValueError, match="desc_b dtype=uint8 must be floating"):
        match(d.astype(np.float32), d, binary=False)
