"""Tests of shadow-tolerant matching (:mod:`exanav.pipeline.path_following.shadow`).

Unit tests of the chromaticity match on hand-made colours, and the follower on rendered
frames of the closed-loop course (``exanav experiment follow``) under its changed
appearance, where a low sun throws tree shadows across the asphalt.
"""

from __future__ import annotations

import numpy as np
import pytest

from exanav.pipeline.path_following import PathFollower
from exanav.pipeline.path_following.config import method_config
from tests.path_refs import (
    ChromaModels,
    chromaticity,
    not_a_shadow,
    same_surface,
    shadow_match,
)
from tests.scenes import iou

#: Mean colours measured on the rendered frame at s = 26 m of the follow course.
SUNLIT_PATH = (159.1, 124.2, 105.9)
SHADOWED_PATH = (27.7, 20.4, 21.0)
SHADOWED_GRASS = (73.8, 43.5, 16.8)

ROBUST_SHADOW = {"tolerance": 0.07, "max_ratio": 8.0, "min_sum": 30.0, "min_ratio": 1.5,
                 "min_blue_shift": 0.01}


def test_chromaticity_rows_sum_to_one_and_black_is_neutral():
    c = chromaticity(np.array([[10.0, 20.0, 30.0], [0.0, 0.0, 0.0], [255, 0, 0]]))
    np.testing.assert_allclose(c.sum(axis=1), 1.0)
    np.testing.assert_allclose(c[0], [1 / 6, 1 / 3, 1 / 2])
    np.testing.assert_allclose(c[1], [1 / 3] * 3)
    np.testing.assert_allclose(c[2], [1, 0, 0])
    with pytest.raises(ValueError, match="rgb_mean has shape"):
        chromaticity(np.zeros(3))


def test_chroma_models_pool_segments_by_pixel_count():
    rgb = np.array([[100.0, 0, 0], [0, 100.0, 0], [0, 0, 100.0]])
    models = ChromaModels.from_groups(rgb, np.array([1.0, 3.0, 5.0]), [np.array([0, 1]),
                                                                       np.array([2])])
    np.testing.assert_allclose(models.rgb_mean, [[25, 75, 0], [0, 0, 100]])
    assert len(models.concat(models)) == 4


def test_shadowed_path_matches_the_sunlit_model_and_the_reverse():
    sun = ChromaModels(np.array([SUNLIT_PATH]))
    shade = ChromaModels(np.array([SHADOWED_PATH]))
    segs = np.array([SHADOWED_PATH, SHADOWED_GRASS])
    np.testing.assert_array_equal(shadow_match(segs, sun, **ROBUST_SHADOW), [True, False])
    segs = np.array([SUNLIT_PATH, (231.4, 186.0, 70.5)])  # sunlit path, sunlit grass
    np.testing.assert_array_equal(shadow_match(segs, shade, **ROBUST_SHADOW), [True, False])


def test_the_direction_brightness_and_darkness_gates_reject():
    sun = ChromaModels(np.array([SUNLIT_PATH]))
    # Darker with the model's chromaticity but redder, not bluer (a brown bush).
    bush = np.array(SUNLIT_PATH) * 0.3 + np.array([4.0, 0.0, -4.0])
    # About the model's brightness (left to equation 4.3), and too dark to trust.
    near = np.array(SUNLIT_PATH) * 0.9
    dark = np.array(SHADOWED_PATH) * 0.3
    segs = np.array([bush, near, dark])
    np.testing.assert_array_equal(shadow_match(segs, sun, **ROBUST_SHADOW), [False] * 3)
    # Without the direction test the bush matches; without the ratio floor, the near one.
    loose = {**ROBUST_SHADOW, "min_blue_shift": None, "min_ratio": 1.0}
    np.testing.assert_array_equal(shadow_match(segs, sun, **loose), [True, True, False])
    assert shadow_match(segs, ChromaModels(np.zeros((0, 3))), **ROBUST_SHADOW).shape == (3,)


@pytest.mark.parametrize(
    ("kw", "match"),
    [({"tolerance": 0.0}, "tolerance=0.0"), ({"max_ratio": 0.5}, "max_ratio=0.5"),
     ({"min_sum": -1.0}, "min_sum=-1.0")],
)
def test_shadow_match_validates(kw, match):
    args = {**ROBUST_SHADOW, **kw}
    with pytest.raises(ValueError, match=match):
        shadow_match(np.zeros((1, 3)), ChromaModels(np.ones((1, 3))), **args)


@pytest.mark.parametrize(
    ("field", "value", "match"),
    [("shadow_tolerance", 1.5, r"shadow\.tolerance=1.5"),
     ("shadow_min_ratio", 0.5, r"shadow\.min_ratio=0.5"),
     ("shadow_max_ratio", 0.9, r"shadow\.max_ratio=0.9"),
     ("shadow_min_sum", 800.0, r"shadow\.min_sum=800.0"),
     ("shadow_min_blue_shift", 1.0, r"shadow\.min_blue_shift=1.0")],
)
def test_shadow_config_fields_are_validated(field, value, match):
    with pytest.raises(ValueError, match=match):
        method_config("robust", **{field: value})


def test_thesis_method_keeps_shadow_matching_off():
    assert method_config("thesis").classify.shadow is None
    assert method_config("robust").classify.shadow.tolerance > 0.0


# -- rendered frames of the follow course under the changed appearance -------------------------
@pytest.fixture(scope="module")
def autumn_frames():
    """Frames on the follow course's centre line at 26 m (ROI in a tree shadow, sunlit
    path ahead) and 29 m (a shadow band across the ROI), low autumn sun, 320x240."""
    from exanav.pipeline.experiments.follow import CHANGED_APPEARANCE, FollowSettings, path_line
    from exanav.robot.sim import Appearance, CameraConfig, Simulation
    from exanav.robot.sim.world import build_world

    settings = FollowSettings()
    world = build_world(settings.world, Appearance(**CHANGED_APPEARANCE))
    line = path_line(world, settings.path)
    sim = Simulation(world, seed=0, device="cpu", camera=CameraConfig(width=320, height=240))
    return [sim.render(line.pose_at(s)) for s in (26.0, 29.0)]


def test_robust_follower_rejoins_the_path_across_tree_shadows(autumn_frames, device):
    robust = PathFollower(method_config("robust", segmenter="graph"), device=device)
    off = PathFollower(method_config("robust", segmenter="graph", shadow_tolerance=None,
                                     shadow_veto_shift=None), device=device)  # fmt: skip
    for rgb, truth in autumn_frames:
        with_shadow = iou(robust.step(rgb).mask, truth)
        without = iou(off.step(rgb).mask, truth)
        assert with_shadow >= 0.9, f"IoU {with_shadow:.3f} with shadow matching"
        # The frames are hard for colour alone: the region stops at the shadow edge.
        assert without < 0.6, f"IoU {without:.3f} without shadow matching"


def test_temporal_memory_keeps_the_previous_models_colours(autumn_frames, device):
    follower = PathFollower(method_config("robust", segmenter="graph", temporal_alpha=0.4),
                            device=device)
    (rgb_a, _), (rgb_b, truth_b) = autumn_frames
    follower.step(rgb_a)
    memory = follower._memory
    assert memory is not None and len(memory.rgb) == len(memory.models) > 0
    # Later frames classify with both frames' models (their colours concatenated alike).
    follower.step(rgb_b)
    score = iou(follower.step(rgb_b).mask, truth_b)
    assert score >= 0.85, f"IoU {score:.3f} after three frames with temporal memory"


# -- the veto and the same-surface test (freiburg_nb2) --------------------------------
#: Mean colours of freiburg_nb2's kept ROI models (graph segments): the trail and the verge.
NB2_TRAIL = (43.9, 34.8, 25.3)
NB2_VERGE = (29.3, 25.2, 13.5)


def test_a_darker_redder_match_is_not_a_shadow():
    trail = ChromaModels(np.array([NB2_TRAIL]))
    flags = not_a_shadow(
        np.array([NB2_VERGE, NB2_TRAIL, np.array(NB2_TRAIL) * 0.9]),
        trail, min_ratio=1.5, min_sum=30.0, min_red_shift=0.02,
    )
    # The verge: 1.53x darker and less blue by 0.044; the trail itself and a pair at about
    # the same brightness are never flagged.
    np.testing.assert_array_equal(flags[:, 0], [True, False, False])
    # A real shadow (darker and bluer) is not flagged, either way round.
    sun, shade = np.array([SUNLIT_PATH]), np.array([SHADOWED_PATH])
    assert not not_a_shadow(shade, ChromaModels(sun), min_ratio=1.5, min_sum=30.0,
                            min_red_shift=0.02).any()
    assert not not_a_shadow(sun, ChromaModels(shade), min_ratio=1.5, min_sum=30.0,
                            min_red_shift=0.02).any()
    # Too dark to trust the chromaticity: no flag.
    assert not not_a_shadow(np.array(NB2_VERGE)[None] * 0.3, trail, min_ratio=1.5,
                            min_sum=30.0, min_red_shift=0.02).any()
    assert not_a_shadow(np.zeros((0, 3)), trail, min_ratio=1.5, min_sum=30.0,
                        min_red_shift=0.02).shape == (0, 1)


@pytest.mark.parametrize(
    ("kw", "match"),
    [({"min_ratio": 0.5}, "min_ratio=0.5"), ({"min_red_shift": -0.1}, "min_red_shift=-0.1"),
     ({"min_sum": -1.0}, "min_sum=-1.0")],
)
def test_not_a_shadow_validates(kw, match):
    args = {"min_ratio": 1.5, "min_sum": 30.0, "min_red_shift": 0.02, **kw}
    with pytest.raises(ValueError, match=match):
        not_a_shadow(np.ones((1, 3)), ChromaModels(np.ones((1, 3))), **args)


def test_same_surface_in_one_light_or_in_sun_and_shade_but_not_another_material():
    kw = {"tolerance": 0.07, "max_ratio": 8.0, "min_sum": 30.0, "min_red_shift": 0.02}
    asphalt = np.array([[80.0, 83.0, 92.0]])
    same = same_surface(
        np.vstack([asphalt * 1.3, [SHADOWED_PATH], [NB2_VERGE], [[200.0, 40.0, 40.0]]]),
        np.vstack([asphalt, [SUNLIT_PATH], [NB2_TRAIL]]), **kw,
    )
    assert same[0, 0]  # one surface, brighter: a paved square in one light
    assert same[1, 1]  # the shadowed path and the sunlit path
    assert not same[2].any()  # the verge is no light of the trail (nor of the others)
    assert not same[3].any()  # red is nothing here
    with pytest.raises(ValueError, match="tolerance=0"):
        same_surface(asphalt, asphalt, **{**kw, "tolerance": 0.0})
    assert same_surface(np.zeros((0, 3)), asphalt, **kw).shape == (0, 1)


@pytest.mark.parametrize(
    ("field", "value", "match"),
    [("shadow_veto_shift", -0.01, r"shadow\.veto_shift=-0.01"),
     ("blanket_rows", 1.0, r"classify\.blanket_rows=1.0")],
)
def test_veto_and_blanket_fields_are_validated(field, value, match):
    with pytest.raises(ValueError, match=match):
        method_config("robust", **{field: value})


def test_thesis_method_keeps_the_veto_and_the_blanket_test_off():
    thesis = method_config("thesis")
    assert thesis.classify.shadow is None and thesis.classify.blanket_rows is None
    robust = method_config("robust")
    assert robust.classify.shadow.veto_shift is not None
    assert robust.classify.blanket_rows is not None
    # The veto is part of the shadow test: it cannot be set while the test is off.
    with pytest.raises(ValueError, match=r"shadow_veto_shift=0\.02 needs shadow matching"):
        method_config("thesis", shadow_veto_shift=0.02)
