"""Dataset loaders for the 5 x 12 and GRIEF layouts, pairs and ground truth."""

from __future__ import annotations

import numpy as np
import pytest

from exanav.pipeline.evaluation.datasets import ImageReadError, load_dataset, read_image
from tests.eval_synthetic import OFFSETS, write_5x12, write_grief


@pytest.fixture(scope="module")
def both(tmp_path_factory):
    root = tmp_path_factory.mktemp("eval_ds")
    return write_5x12(root / "s5x12"), write_grief(root / "grief")


def test_both_layouts_load_the_same_offsets_and_images(both):
    d5, dg = (load_dataset(p) for p in both)
    assert (d5.layout, dg.layout) == ("5x12", "grief")
    for d in (d5, dg):
        assert (d.n_places, d.n_seasons) == (len(OFFSETS), len(OFFSETS[0]))
        for p, row in enumerate(OFFSETS):
            assert [ref.offset_px for ref in d.images[p]] == [float(o) for o in row]
    assert d5.images[1][2].path.name == "0302.png"
    assert dg.images[1][2].path.relative_to(dg.root).as_posix() == "season_02/000000001.png"
    np.testing.assert_array_equal(read_image(d5.images[1][2]), read_image(dg.images[1][2]))


def test_every_ordered_pair_once_with_truth_oa_minus_ob(both):
    d = load_dataset(both[0])
    pairs = d.pairs()
    assert len(pairs) == len(OFFSETS) * 3 * 2
    assert len({(p.place, p.a, p.b) for p in pairs}) == len(pairs)
    for p in pairs:
        assert p.truth_px == OFFSETS[p.place][p.a] - OFFSETS[p.place][p.b]
    assert len(d.pairs(place=1)) == 6


def test_real_stromovka_layout_has_660_pairs():
    from tests.data_sets import require_data

    root = require_data("stromovka-5x12", pattern="ground_truth/location_1.txt")
    d = load_dataset(root)
    assert (d.n_places, d.n_seasons, len(d.pairs())) == (5, 12, 660)
    # location_1.txt: M[i][j] = A[j] - A[i]; our truth for (a, b) is A[a] - A[b]
    m = np.loadtxt(root / "ground_truth" / "location_1.txt")
    for p in d.pairs(place=0):
        assert p.truth_px == m[p.b, p.a]


def test_missing_image_is_named(tmp_path):
    root = write_5x12(tmp_path / "d")
    (root / "images" / "0201.png").unlink()
    with pytest.raises(FileNotFoundError, match=r"0201\.\*"):
        load_dataset(root)


def test_unreadable_image_is_named(tmp_path):
    root = write_grief(tmp_path / "g")
    bad = root / "season_01" / "000000000.png"
    bad.write_bytes(b"not a png at all")
    d = load_dataset(root)  # exists, so the dataset opens ...
    with pytest.raises(ImageReadError, match=r"season_01/000000000\.png"):
        read_image(d.images[0][1])  # ... and reading names the file


def test_malformed_ground_truth_is_named(tmp_path):
    root = write_5x12(tmp_path / "d")
    (root / "ground_truth" / "angles.txt").write_text("0 1 2\n0 x 2\n")
    with pytest.raises(ValueError, match=r"angles.txt:2: '0 x 2'"):
        load_dataset(root)
    (root / "ground_truth" / "angles.txt").write_text("0 1 2\n0 1\n")
    with pytest.raises(ValueError, match="row 2 has 2 offsets"):
        load_dataset(root)
    g = write_grief(tmp_path / "g")
    (g / "season_02" / "displacements.txt").write_text("1 0\n")
    with pytest.raises(ValueError, match="has 1 places"):
        load_dataset(g)


def test_unknown_layouts_are_explained(tmp_path):
    with pytest.raises(FileNotFoundError, match="does not exist"):
        load_dataset(tmp_path / "nope")
    with pytest.raises(FileNotFoundError, match="neither a 5x12 dataset"):
        load_dataset(tmp_path)
    with pytest.raises(ValueError, match="layout='kitti'"):
        load_dataset(write_5x12(tmp_path / "d"), layout="kitti")
