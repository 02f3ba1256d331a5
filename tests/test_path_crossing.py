"""Tests of the crossing hold (pipeline.path_following.crossing) and its use by PathNavigator.

Frames are painted by ground distance with the ExaBot camera's geometry: a dirt path
whose rows between two distances show another surface (a gravel band), a darker copy of
the dirt (a shadow), or nothing of the dirt beyond the band (the path's end). The hold
must start only for a band with the path beyond it, steer back to the heading the path
was followed at, last until the band is passed, and leave every other frame to the law.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from exanav.pipeline.path_following.acquisition import GroundCamera
from exanav.pipeline.path_following.crossing import (
    CrossingConfig,
    CrossingHold,
    ground_bins,
    surface_chroma,
)
from exanav.pipeline.path_following.follower import PathResult
from exanav.pipeline.path_following.navigator import PathNavigator
from exanav.robot.types import Command, Pose2D

W, H = 320, 240
DIRT = (150, 95, 60)
GRAVEL = (120, 116, 112)
GRASS = (70, 120, 40)
CAMERA = GroundCamera()


def _frame(band: tuple[float, float] | None = None, colour=GRAVEL, beyond=DIRT) -> np.ndarray:
    """A frame of dirt ahead, ``colour`` between ``band`` [m] and ``beyond`` past it."""
    edges, _ = CAMERA.rows(W, H)
    with np.errstate(invalid="ignore"):
        centre = 0.5 * (edges[:-1] + edges[1:])
    frame = np.zeros((H, W, 3), np.uint8)
    frame[:] = (180, 200, 230)  # sky, above the horizon
    for r in range(H):
        d = centre[r]
        if not np.isfinite(d):
            continue
        if band is None or d < band[0]:
            frame[r] = DIRT
        elif d < band[1]:
            frame[r] = colour
        else:
            frame[r] = beyond
    return frame


def _teach(hold: CrossingHold, frames: int = 12, theta: float = 0.0) -> Pose2D:
    """Follow plain dirt straight ahead along x for ``frames`` frames of 6 cm."""
    pose = Pose2D(0.0, 0.0, theta)
    for k in range(frames):
        pose = Pose2D(0.06 * k * math.cos(theta), 0.06 * k * math.sin(theta), theta)
        assert hold.step(_frame(), pose, Command(0.3, 0.0)) is None
    return pose


def test_the_bins_see_the_ground_along_the_axis_nearest_at_the_bottom():
    cfg = CrossingConfig()
    bins = ground_bins(CAMERA, W, H, cfg)
    assert len(bins) == round((cfg.far_m - cfg.near_m) / cfg.step_m)
    rows = [np.unique(b // W) for b in bins if b.size]
    assert all(r.size for r in rows)
    assert rows[0].min() > rows[-1].max()  # nearer ground lies lower in the image
    _, lateral = CAMERA.rows(W, H)
    every = np.concatenate(bins)
    assert np.all(np.abs(lateral.reshape(-1)[every]) < cfg.half_width_m)
    chroma = surface_chroma(_frame(), bins)
    total = sum(DIRT)
    np.testing.assert_allclose(chroma[np.isfinite(chroma[:, 0])],
                               [[DIRT[0] / total, DIRT[1] / total]] * len(rows), atol=1e-9)


def test_a_band_with_the_path_beyond_is_held_at_the_heading_followed():
    hold = CrossingHold(CAMERA)
    pose = _teach(hold)
    turned = Pose2D(pose.x, pose.y, 0.3)  # the law had started to turn onto the band
    command = hold.step(_frame((1.8, 3.3)), turned, Command(0.2, 0.8))
    assert command is not None
    assert command.w == pytest.approx(-0.3 * hold.config.heading_gain)
    assert command.v == pytest.approx(0.3)  # the speed the path was followed at
    assert hold.crossings == 1
    # held while driving over the band, whatever the law or the view says ...
    remaining = hold.remaining_m
    assert 3.3 <= remaining <= 3.3 + hold.config.step_m + hold.config.margin_m + 1e-9
    x = pose.x
    while x - pose.x < remaining - 0.2:
        x += 0.2
        assert hold.step(_frame((0.6, 2.0)), Pose2D(x, pose.y, 0.0), None) is not None
    # ... and given back to the law past it
    assert hold.step(_frame(), Pose2D(x + 0.5, pose.y, 0.0), Command(0.3, 0.0)) is None
    assert hold.remaining_m is None


@pytest.mark.parametrize("case", ["shadow", "path end", "too far", "too thin", "not on path"])
def test_no_hold_without_a_band_of_another_surface_and_the_path_beyond(case):
    hold = CrossingHold(CAMERA)
    pose = _teach(hold)
    frame = {
        "shadow": _frame((1.8, 3.3), colour=tuple(c // 2 for c in DIRT)),
        "path end": _frame((1.8, 6.5)),
        "too far": _frame((2.6, 4.0)),
        "too thin": _frame((1.8, 2.05)),
        "not on path": _frame((0.0, 3.0), colour=GRASS),
    }[case]
    assert hold.step(frame, pose, Command(0.3, 0.1)) is None
    assert hold.crossings == 0


def test_nothing_is_held_before_the_path_was_followed_nor_without_odometry():
    hold = CrossingHold(CAMERA)
    _teach(hold, frames=3)  # fewer frames than the memory
    assert hold.step(_frame((1.8, 3.3)), Pose2D(0.3, 0.0, 0.0), Command(0.3, 0.0)) is None
    _teach(hold)
    assert hold.step(_frame((1.8, 3.3)), None, Command(0.3, 0.0)) is None  # forgets
    assert hold.step(_frame((1.8, 3.3)), Pose2D(1.0, 0.0, 0.0), Command(0.3, 0.0)) is None


def test_the_hold_is_at_most_max_hold_m():
    hold = CrossingHold(CAMERA, CrossingConfig(max_hold_m=1.0))
    pose = _teach(hold)
    assert hold.step(_frame((1.8, 3.3)), pose, Command(0.3, 0.0)) is not None
    assert hold.remaining_m == pytest.approx(1.0)


@pytest.mark.parametrize("bad, match", [
    ({"max_chroma": 0.0}, "max_chroma"), ({"near_m": math.nan}, "near_m"),
    ({"margin_m": -1.0}, "margin_m"), ({"trigger_m": 7.0}, "trigger_m"),
    ({"memory_frames": 0}, "memory_frames"), ({"memory_frames": 2.5}, "memory_frames"),
])
def test_bad_settings_are_refused_naming_them(bad, match):
    with pytest.raises(ValueError, match=match):
        CrossingConfig(**bad)


class _SceneFollower:
    """Follows whatever frame it is given: a straight path region ahead, status ok."""

    def step(self, frame, odometry=None):
        h, w = frame.shape[:2]
        mask = np.zeros((h, w), np.uint8)
        mask[h // 2:, w // 3: 2 * w // 3] = 1
        rows = np.arange(h // 2, h, dtype=np.float64)
        mids = np.column_stack([rows, np.full(rows.size, w / 2.0 + 20.0)])  # steer right
        return PathResult(command=Command(0.9, 0.9), status="ok", mask=mask, midpoints=mids,
                          frame=frame)


def test_the_navigator_holds_across_a_band_and_says_so():
    nav = PathNavigator(_SceneFollower(), acquire=False)
    off = PathNavigator(_SceneFollower(), acquire=False, crossing=None)
    for k in range(12):
        pose = Pose2D(0.06 * k, 0.0, 0.0)
        law = nav.step(_frame(), pose)
        assert "crossing_m" not in law.info
        assert law.command == off.step(_frame(), pose).command
    out = nav.step(_frame((1.8, 3.3)), Pose2D(0.72, 0.0, 0.2))
    assert out.status == "ok" and out.info["crossing_m"] > 3.0
    assert out.command.w < 0 and out.command.v > 0  # back to the heading, not the law's
    assert nav.last_result.command == out.command
    assert off.step(_frame((1.8, 3.3)), Pose2D(0.72, 0.0, 0.2)).command.w == law.command.w
    nav.reset()
    assert nav.crossing.remaining_m is None
    with pytest.raises(ValueError, match="CrossingConfig"):
        PathNavigator(_SceneFollower(), crossing={"max_chroma": 0.1})


def test_the_overlay_says_when_the_hold_steers():
    from exanav.pipeline.cli._view import path_overlay

    nav = PathNavigator(_SceneFollower(), acquire=False)
    draw = path_overlay(nav)
    for k in range(12):
        nav.step(_frame(), Pose2D(0.06 * k, 0.0, 0.0))
    np.testing.assert_array_equal(draw(None), nav.last_result.overlay())  # no note
    nav.step(_frame((1.8, 3.3)), Pose2D(0.72, 0.0, 0.2))
    assert nav.crossing.remaining_m is not None
    assert not np.array_equal(draw(None), nav.last_result.overlay())  # the note is drawn


def test_no_hold_in_a_bend():
    """Past the grass inside a bend lies the path's far side: that is not a crossing."""
    hold = CrossingHold(CAMERA)
    theta = 0.0
    for k in range(12):  # turning left by 3 degrees a frame
        theta = math.radians(3.0 * k)
        hold.step(_frame(), Pose2D(0.06 * k, 0.0, theta), Command(0.3, 0.5))
    assert hold.step(_frame((1.8, 3.3), colour=GRASS), Pose2D(0.8, 0.0, theta),
                     Command(0.3, 0.5)) is None
    assert hold.crossings == 0
    straight = CrossingHold(CAMERA, CrossingConfig(max_turn_deg=30.0))  # a wider limit holds
    for k in range(12):
        straight.step(_frame(), Pose2D(0.06 * k, 0.0, math.radians(3.0 * k)), Command(0.3, 0.5))
    assert straight.step(_frame((1.8, 3.3), colour=GRASS), Pose2D(0.8, 0.0, 0.6),
                         Command(0.3, 0.5)) is not None
