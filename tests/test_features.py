import numpy as np
import pytest

from exanav.pipeline.landmarks import features
from tests._landmarks_synth import panorama, view


@pytest.fixture(scope="module")
def scene() -> np.ndarray:
    return panorama(seed=3)


@pytest.mark.parametrize("scheme", features.SCHEMES)
def test_every_scheme_extracts_capped_sorted_upright_features(scheme, scene):
    ext = features.create(scheme, n_features=150)
    f = ext.extract(view(scene, 100))
    assert 30 <= len(f) <= 150
    assert f.xy.shape == (len(f), 2) and f.xy.dtype == np.float32
    assert f.response.shape == (len(f),) and f.response.dtype == np.float32
    assert np.all(np.diff(f.response) <= 0), "not sorted by decreasing response"
    assert f.descriptors.shape == (len(f), ext.descriptor_size)
    assert f.binary == ext.binary == (scheme != "sift")
    assert f.descriptors.dtype == (np.float32 if scheme == "sift" else np.uint8)
    assert np.all((f.xy[:, 0] >= 0) & (f.xy[:, 0] < 320) & (f.xy[:, 1] >= 0) & (f.xy[:, 1] < 240))


@pytest.mark.parametrize("scheme", features.SCHEMES)
def test_shifted_view_moves_features_by_the_shift(scheme, scene):
    """Upright and translation-covariant: a 40 px pan moves matched features by 40 px."""
    from exanav.pipeline.landmarks.matching import match

    ext = features.create(scheme, n_features=300)
    a = ext.extract(view(scene, 100))
    b = ext.extract(view(scene, 140))
    m = match(a.descriptors, b.descriptors, binary=ext.binary)
    assert len(m) >= 20
    dx = a.xy[m.idx_a, 0] - b.xy[m.idx_b, 0]
    dy = a.xy[m.idx_a, 1] - b.xy[m.idx_b, 1]
    good = (np.abs(dx - 40.0) < 2.0) & (np.abs(dy) < 2.0)
    assert good.mean() > 0.85


def test_rgb_and_grey_inputs_agree(scene):
    import cv2

    ext = features.create("star-brief", 200)
    rgb = view(scene, 0)
    grey = cv2.cvtColor(rgb, cv2.COLOR_RGB2GRAY)
    a, b = ext.extract(rgb), ext.extract(grey)
    assert np.array_equal(a.xy, b.xy) and np.array_equal(a.descriptors, b.descriptors)


def test_deterministic(scene):
    ext = features.create("orb", 100)
    a, b = ext.extract(view(scene, 50)), ext.extract(view(scene, 50))
    assert np.array_equal(a.xy, b.xy) and np.array_equal(a.descriptors, b.descriptors)


def test_flat_image_gives_empty_features():
    f = features.create("star-brief").extract(np.full((240, 320, 3), 90, np.uint8))
    assert len(f) == 0 and f.descriptors.shape == (0, 32) and f.xy.shape == (0, 2)


def test_bad_arguments_are_named():
    with pytest.raises(ValueError, match="scheme='surf'"):
        features.create("surf")
    with pytest.raises(ValueError, match="n_features=0"):
        features.create("orb", 0)
    with pytest.raises(ValueError, match="dtype=float64"):
        features.create("orb").extract(np.zeros((10, 10)))
    with pytest.raises(ValueError, match=r"shape=\(10, 10, 4\)"):
        features.create("orb").extract(np.zeros((10, 10, 4), np.uint8))


def test_missing_contrib_module_is_explained(monkeypatch):
    monkeypatch.delattr(features.cv2, "xfeatures2d")
    with pytest.raises(ImportError, match="opencv-contrib-python-headless"):
        features.create("star-brief")
    features.create("orb")  # main-module schemes still work


def test_upsample_reports_input_pixel_positions(scene):
    small = view(scene, 100)
    ext1 = features.create("fast-brief", 300)
    ext2 = features.create("fast-brief", 300, upsample=2)
    a, b = ext1.extract(small), ext2.extract(small)
    assert len(b) > 0 and b.xy[:, 0].max() < 320 and b.xy[:, 1].max() < 240
    # corners of the enlarged image sit where the original's are (input pixel frame)
    dist = np.linalg.norm(b.xy[:, None, :] - a.xy[None, :, :], axis=2).min(axis=1)
    assert np.mean(dist < 2.5) > 0.5  # unmapped positions would be off by up to 320 px
    with pytest.raises(ValueError, match="upsample=5"):
        features.create("orb", upsample=5)
