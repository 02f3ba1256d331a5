"""The path follower's configuration: stage configs, presets and overrides by name."""

from __future__ import annotations

import dataclasses

import pytest

from exanav.pipeline.path_following.config import (
    FLAT_KEYS,
    PRESETS,
    ROBUST,
    STAGE_CONFIGS,
    THESIS,
    ClassifyConfig,
    HorizonConfig,
    OnlineConfig,
    PathFollowerConfig,
    RegionConfig,
    SegmentConfig,
    ShadowConfig,
    method_config,
)


def _get(config: PathFollowerConfig, dotted: str) -> object:
    obj: object = config
    for name in dotted.split("."):
        obj = None if obj is None else getattr(obj, name)
    return obj


def _flat(config: PathFollowerConfig) -> dict[str, object]:
    """The config as flat settings (shadow and online fields only while they are on)."""
    out = {key: _get(config, path) for key, path in FLAT_KEYS.items()}
    if config.classify.shadow is None:
        out = {k: v for k, v in out.items() if not FLAT_KEYS[k].startswith("classify.shadow.")}
        out["shadow_tolerance"] = None
    if config.classify.online is None:
        out = {k: v for k, v in out.items() if not FLAT_KEYS[k].startswith("classify.online.")}
    return out


def test_every_stage_field_has_one_flat_name():
    targets = sorted(FLAT_KEYS.values())
    assert len(targets) == len(set(targets))
    expected = {"temporal_alpha"}
    for stage, cls in STAGE_CONFIGS.items():
        for f in dataclasses.fields(cls):
            if cls is ClassifyConfig and f.name == "shadow":
                expected |= {f"classify.shadow.{g.name}" for g in dataclasses.fields(ShadowConfig)}
            elif cls is ClassifyConfig and f.name == "online":
                expected |= {"classify.online"}
                expected |= {f"classify.online.{g.name}" for g in dataclasses.fields(OnlineConfig)}
            else:
                expected.add(f"{stage}.{f.name}")
    assert set(targets) == expected


@pytest.mark.parametrize("method", sorted(PRESETS))
def test_presets_round_trip_through_flat_settings(method):
    preset = PRESETS[method]
    other = THESIS if preset is ROBUST else ROBUST
    assert other.override(**_flat(preset)) == preset
    assert method_config(method) is preset
    assert ROBUST != THESIS


def test_a_flat_name_and_its_dotted_key_set_the_same_field():
    for key, path, value in (("segmenter", "segment.algorithm", "graph"),
                             ("opening_ksize", "region.opening_ksize", 5),
                             ("blur", "blur.backend", "kernels"),
                             ("region", "region.select", "roi_overlap"),
                             ("shadow_min_sum", "classify.shadow.min_sum", 40.0),
                             ("alpha", "control.alpha", 2e-4)):  # fmt: skip
        flat = ROBUST.override(**{key: value})
        assert flat == ROBUST.override(**{path: value})
        assert _get(flat, path) == value
        # Nothing else changed.
        assert {k: v for k, v in _flat(flat).items() if k != key} == {
            k: v for k, v in _flat(ROBUST).items() if k != key}


def test_unknown_or_whole_stage_keys_are_refused_by_name():
    for key in ("segmentor", "segment", "segment.k", "classify.floor.x", "horizon.stripes.n"):
        with pytest.raises(ValueError, match=rf"'{key}' is not a path-follower setting"):
            THESIS.override(**{key: 1})


def test_whole_stages_are_replaced_and_checked_by_type():
    cfg = THESIS.replace(segment=SegmentConfig(algorithm="graph"))
    assert cfg.segment.algorithm == "graph" and cfg.horizon == THESIS.horizon
    with pytest.raises(ValueError, match=r"segment=\{'algorithm': 'graph'\} must be a Segm"):
        THESIS.replace(segment={"algorithm": "graph"})
    with pytest.raises(ValueError, match=r"classify\.shadow=0\.07 must be a ShadowConfig"):
        ClassifyConfig(shadow=0.07)  # type: ignore[arg-type]


def test_stage_configs_validate_themselves():
    with pytest.raises(ValueError, match=r"horizon\.stripes=1 must be >= 2"):
        HorizonConfig(stripes=1)
    with pytest.raises(ValueError, match=r"region.select='largest' is not known"):
        RegionConfig(select="largest")
    with pytest.raises(ValueError, match=r"classify.shadow.min_ratio=0.5"):
        ShadowConfig(tolerance=0.07, min_ratio=0.5)
    with pytest.raises(dataclasses.FrozenInstanceError):
        THESIS.segment.algorithm = "graph"  # type: ignore[misc]


def test_shadow_matching_is_switched_by_its_tolerance():
    off = method_config("robust", shadow_tolerance=None)
    assert off.classify.shadow is None and off.classify.blanket_rows == 0.5
    # Options of a feature that is off may be set to None (the follow experiment's
    # "everything off" sets), never to a value.
    assert method_config("robust", shadow_tolerance=None, shadow_veto_shift=None) == off
    with pytest.raises(ValueError, match=r"shadow_min_ratio=1\.5 needs shadow matching"):
        method_config("thesis", shadow_min_ratio=1.5)
    on = method_config("thesis", shadow_tolerance=0.05)
    assert on.classify.shadow == ShadowConfig(tolerance=0.05)
    # All of a stage's settings apply at once: min 10 > the default max 8 is fine with max 12.
    both = method_config("thesis", shadow_tolerance=0.05, shadow_min_ratio=10.0,
                         shadow_max_ratio=12.0)  # fmt: skip
    assert (both.classify.shadow.min_ratio, both.classify.shadow.max_ratio) == (10.0, 12.0)
    assert method_config("robust", **{"classify.shadow": None}) == off


def test_the_follow_experiment_checks_its_follower_settings_up_front():
    from exanav.pipeline.experiments.follow import FollowSettings

    with pytest.raises(ValueError, match="'openig_ksize' is not a path-follower setting"):
        FollowSettings(follower={"openig_ksize": 5})
