import cv2
import numpy as np
import pytest

from exanav.kernels.hamming import knn2_hamming, pack_words


def _opencv_knn(a, b):
    pairs = cv2.BFMatcher(cv2.NORM_HAMMING).knnMatch(a, b, k=2)
    idx = np.array([[p[0].trainIdx, p[1].trainIdx] for p in pairs])
    dist = np.array([[p[0].distance, p[1].distance] for p in pairs])
    return idx, dist


@pytest.mark.parametrize("d", [32, 64, 20])
def test_matches_opencv_bfmatcher_with_ties(device, rng, d):
    a = rng.integers(0, 256, (300, d), dtype=np.uint8)
    b = rng.integers(0, 256, (401, d), dtype=np.uint8)
    b[10] = b[20] = b[30]  # exact ties: lower index must rank first
    a[:5] = b[20]
    a[5:40] = b[rng.integers(0, 401, 35)] ^ (rng.random((35, d)) < 0.05).astype(np.uint8)
    r = knn2_hamming(a, b, device=device)
    idx, dist = _opencv_knn(a, b)
    np.testing.assert_array_equal(r.idx1, idx[:, 0])
    np.testing.assert_array_equal(r.idx2, idx[:, 1])
    np.testing.assert_array_equal(r.dist1, dist[:, 0])
    np.testing.assert_array_equal(r.dist2, dist[:, 1])
    assert list(r.idx1[:5]) == [10] * 5 and list(r.idx2[:5]) == [20] * 5


def test_distance_is_bit_count(device, rng):
    a = rng.integers(0, 256, (7, 32), dtype=np.uint8)
    b = rng.integers(0, 256, (3, 32), dtype=np.uint8)
    r = knn2_hamming(a, b, device=device)
    full = np.unpackbits(a[:, None, :] ^ b[None, :, :], axis=2).sum(axis=2)
    np.testing.assert_array_equal(r.dist1, full.min(axis=1))


def test_small_train_sets(device, rng):
    a = rng.integers(0, 256, (4, 32), dtype=np.uint8)
    one = knn2_hamming(a, a[:1], device=device)
    assert np.all(one.idx1 == 0) and np.all(one.idx2 == -1)
    assert np.all(one.dist2 == np.iinfo(np.int32).max)
    none = knn2_hamming(a, a[:0], device=device)
    assert np.all(none.idx1 == -1)
    assert knn2_hamming(a[:0], a, device=device).idx1.shape == (0,)


def test_pack_words_pads_and_validates():
    w = pack_words(np.full((2, 9), 255, np.uint8))
    assert w.shape == (2, 2) and w.dtype == np.uint64
    assert int(w[0, 1]) == 255
    with pytest.raises(ValueError, match="query must be a 2-D uint8"):
        knn2_hamming(np.zeros((2, 32), np.float32), np.zeros((2, 32), np.uint8))
    with pytest.raises(ValueError, match="32-byte descriptors but train has 64"):
        knn2_hamming(np.zeros((2, 32), np.uint8), np.zeros((2, 64), np.uint8))


def test_index_keeps_the_map_on_the_device(device, rng):
    from exanav.kernels.hamming import HammingIndex

    train = rng.integers(0, 256, (500, 32), dtype=np.uint8)
    index = HammingIndex(train, device=device)
    for _ in range(2):  # queried twice without re-uploading the map
        query = rng.integers(0, 256, (60, 32), dtype=np.uint8)
        r = index.knn2(query)
        idx, dist = _opencv_knn(query, train)
        np.testing.assert_array_equal(r.idx1, idx[:, 0])
        np.testing.assert_array_equal(r.dist2, dist[:, 1])
    assert HammingIndex(train[:0], device=device).knn2(query).idx1.tolist() == [-1] * 60
