"""No float reaches a render kernel index unchecked: bad poses, rectangles and regions are
refused by the wrappers with a one-line ValueError, and the CLI turns them into exit 2."""

from __future__ import annotations

import math

import numpy as np
import pytest

from exanav.kernels.render import (
    MAX_OUTSIDE_M,
    RECT_FIELDS,
    PinholeModel,
    Renderer,
    SceneArrays,
    ground_bounds,
)
from exanav.pipeline.cli import main
from exanav.robot.sim import Simulation
from exanav.robot.types import Pose2D
from tests.test_render import HFOV, H, W, _camera_matrices, _scene, _white_rect

BAD = [math.nan, math.inf, -math.inf]


@pytest.fixture(scope="module")
def renderer() -> Renderer:
    return Renderer(_scene((0, 0)), PinholeModel.from_fov(W, H, HFOV), device="cpu")


@pytest.mark.parametrize("axis", [0, 1, 2])
@pytest.mark.parametrize("value", BAD)
def test_non_finite_origin_is_refused(renderer, axis, value) -> None:
    rot, origin = _camera_matrices()
    origin = origin.copy()
    origin[axis] = value
    with pytest.raises(ValueError, match="must be 3 finite numbers"):
        renderer.render(rot, origin, np.zeros((0, RECT_FIELDS), np.float32))


def test_origin_far_outside_the_world_is_refused(renderer) -> None:
    rot, origin = _camera_matrices()
    x_min, _, x_max, _ = ground_bounds(renderer.scene.ground)
    assert x_max - x_min == pytest.approx(200 * 0.05 + 2 * MAX_OUTSIDE_M)
    for x in (x_max + 1.0, x_min - 1.0, 1e30):
        with pytest.raises(ValueError, match="outside the world"):
            renderer.render(rot, np.array([x, 0.0, origin[2]]), np.zeros((0, RECT_FIELDS)))
    # just inside the margin renders (the ground sample is clamped there)
    rgb, _ = renderer.render(rot, np.array([x_max - 1.0, 0.0, origin[2]]),
                             np.zeros((0, RECT_FIELDS)))
    assert rgb.shape == (H, W, 3)


def test_nan_rotation_is_refused(renderer) -> None:
    rot, origin = _camera_matrices()
    rot = rot.copy()
    rot[0, 0] = math.nan
    with pytest.raises(ValueError, match="rotation matrix"):
        renderer.render(rot, origin, np.zeros((0, RECT_FIELDS)))


def _rect() -> np.ndarray:
    return _white_rect((3.0, -0.5, 0.0), (0.0, 1.0), 1.0, 1.0)


@pytest.mark.parametrize(
    ("field", "value", "match"),
    [
        (0, math.nan, "NaN or infinite"),
        (5, 0.0, "must be > 0"),
        (6, -1.0, "must be > 0"),
        (7, -1.0, "inside the"),  # texture col0
        (8, 39.0, "inside the"),  # row0 + h beyond the 40-row atlas
        (9, 0.0, "inside the"),  # texture width 0 would divide by zero
        (10, 1.5, "whole texels"),
        (11, math.inf, "NaN or infinite"),
    ],
)
def test_bad_rectangle_records_are_refused(renderer, field, value, match) -> None:
    rot, origin = _camera_matrices()
    rects = np.concatenate([_rect(), _rect()])
    rects[1, field] = value
    with pytest.raises(ValueError, match=match):
        renderer.render(rot, origin, rects)
    renderer.render(rot, origin, rects[:1])  # the good record alone renders


def test_scene_regions_outside_the_atlas_are_refused() -> None:
    good = _scene((0, 0))
    with pytest.raises(ValueError, match="sky_region"):
        SceneArrays(good.ground, good.atlas, good.materials, (0, 0, 300, 32))
    mats = good.materials.copy()
    mats[0, 2] = 0.0
    with pytest.raises(ValueError, match=r"materials\[0, 0:4\]"):
        SceneArrays(good.ground, good.atlas, mats, good.sky_region)
    with pytest.raises(ValueError, match="ceiling_texel_m"):
        SceneArrays(good.ground, good.atlas, good.materials, good.sky_region, ceiling_z=3.0,
                    ceiling_texel_m=0.0)


@pytest.fixture(scope="module")
def square() -> Simulation:
    return Simulation("square", device="cpu")


@pytest.mark.parametrize("value", BAD)
def test_simulation_refuses_non_finite_poses(square, value) -> None:
    with pytest.raises(ValueError, match="must be finite"):
        square.render(Pose2D(value, 0.0, 0.0))
    with pytest.raises(ValueError, match="must be finite"):
        square.render(Pose2D(0.0, 0.0, value))
    with pytest.raises(ValueError, match=r"start=.*must be finite"):
        Simulation(square.world, start=Pose2D(0.0, value, 0.0), device="cpu")
    with pytest.raises(ValueError, match=r"right_m=.*finite"):
        Simulation.at_offset(square.world, value, device="cpu")


def test_simulation_refuses_a_start_outside_the_world(square) -> None:
    with pytest.raises(ValueError, match=r"start=.*outside world 'square'"):
        Simulation(square.world, start=Pose2D(5000.0, 0.0, 0.0), device="cpu")
    with pytest.raises(ValueError, match=r"right_m=5000 .*outside world"):
        Simulation.at_offset(square.world, 5000.0, device="cpu")
    assert square.world.traversable_at(math.nan, 0.0) == 0.0
    assert square.on_path(Pose2D(math.inf, 0.0, 0.0)) is False


@pytest.mark.parametrize("pose", [["nan", "0", "0"], ["0", "inf", "0"], ["0", "0", "nan"],
                                  ["1e999", "0", "0"], ["1e9", "0", "0"]])
def test_sim_view_bad_pose_is_a_one_line_error(tmp_path, capsys, pose) -> None:
    out = tmp_path / "x.png"
    try:
        status = main(["sim", "view", "square", "--pose", *pose, "--out", str(out),
                       "--device", "cpu"])
    except SystemExit as exc:  # refused while parsing the command line
        status = exc.code
    assert status == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "--pose" in err
    assert not out.exists()
