"""Renderer geometry against an analytic pinhole, on every device of ``--device``."""

from __future__ import annotations

import math

import numpy as np
import pytest

from exanav.kernels.render import (
    RECT_FIELDS,
    GroundMaps,
    Illumination,
    PinholeModel,
    Renderer,
    SceneArrays,
    bin_rectangles,
    rectangle_distance,
)

W, H = 160, 120
HFOV = 60.0
TILT = math.radians(10.0)
CAM_Z = 0.4
RES = 0.05  # [m] ground texel
MAP_ORIGIN = (-2.0, -5.0)


def _camera_matrices(tilt: float = TILT) -> tuple[np.ndarray, np.ndarray]:
    """World-from-camera rotation for a camera at (0, 0, CAM_Z) looking along +x."""
    x_cam = [0.0, -1.0, 0.0]
    y_cam = [-math.sin(tilt), 0.0, -math.cos(tilt)]
    z_cam = [math.cos(tilt), 0.0, -math.sin(tilt)]
    return np.array([x_cam, y_cam, z_cam]).T, np.array([0.0, 0.0, CAM_Z])


def _analytic_pixel(p: np.ndarray, tilt: float = TILT) -> tuple[float, float]:
    """(row, col) of world point ``p`` from first principles (independent of the module)."""
    f = (W / 2) / math.tan(math.radians(HFOV) / 2)
    d = p - np.array([0.0, 0.0, CAM_Z])
    forward = np.array([math.cos(tilt), 0.0, -math.sin(tilt)])
    right = np.array([0.0, -1.0, 0.0])
    down = np.cross(forward, right)
    z = d @ forward
    col = f * (d @ right) / z + W / 2 - 0.5
    row = f * (d @ down) / z + H / 2 - 0.5
    return row, col


def _scene(patch_rc: tuple[int, int]) -> SceneArrays:
    rows, cols = 200, 200
    color = np.full((rows, cols, 3), 100, np.uint8)
    trav = np.zeros((rows, cols), np.uint8)
    trav[patch_rc] = 255
    mat = np.zeros((rows, cols), np.uint8)
    atlas = np.zeros((40, 200, 4), np.uint8)
    atlas[0:32, 0:128] = (80, 120, 220, 255)  # sky
    atlas[0:16, 130:146] = (255, 255, 255, 255)  # opaque white
    atlas[0:16, 150:166] = (128, 128, 128, 255)  # neutral detail
    materials = np.array([[150, 0, 16, 16, 0.01, 0.0, 128, 128, 128]], np.float32)
    ground = GroundMaps(color, trav, mat, MAP_ORIGIN, RES)
    return SceneArrays(ground, atlas, materials, (0, 0, 128, 32), fog_m=0.0)


def _white_rect(p0, u, width, height) -> np.ndarray:
    r = np.zeros((1, RECT_FIELDS), np.float32)
    r[0, 0:3] = p0
    r[0, 3:5] = u
    r[0, 5:7] = (width, height)
    r[0, 7:11] = (130, 0, 16, 16)
    r[0, 11:13] = 1.0
    r[0, 13:16] = 1.0
    return r


def test_ground_point_projects_to_analytic_pixel(device: str) -> None:
    # a single traversable texel: the mask shows exactly where its square lands
    patch = (110, 70)  # (row, col) of the map; texel centre below
    centre = np.array([MAP_ORIGIN[0] + (patch[1] + 0.5) * RES,
                       MAP_ORIGIN[1] + (patch[0] + 0.5) * RES, 0.0])
    model = PinholeModel.from_fov(W, H, HFOV)
    renderer = Renderer(_scene(patch), model, device=device)
    rot, origin = _camera_matrices()
    _, mask = renderer.render(rot, origin, np.zeros((0, RECT_FIELDS), np.float32))
    rows, cols = np.nonzero(mask)
    assert rows.size > 0, "the patch is not visible"
    row, col = _analytic_pixel(centre)
    assert abs(rows.mean() - row) < 0.75
    assert abs(cols.mean() - col) < 0.75
    # and the module's own projection agrees with the analytic one
    cam = (centre - origin) @ rot
    mr, mc = model.project(cam[None])[0]
    assert mr == pytest.approx(row, abs=1e-6)
    assert mc == pytest.approx(col, abs=1e-6)


def test_rectangle_corners_project_to_analytic_pixels(device: str) -> None:
    model = PinholeModel.from_fov(W, H, HFOV)
    renderer = Renderer(_scene((0, 0)), model, device=device)
    rot, origin = _camera_matrices()
    # facing the camera: u = -y so the rectangle spans y in [-0.3, 0.5], x = 4 m
    p0 = np.array([4.0, 0.5, 0.15])
    rect = _white_rect(p0, (0.0, -1.0), 0.8, 0.6)
    rgb, mask = renderer.render(rot, origin, rect)
    white = (rgb == 255).all(axis=2)
    rows, cols = np.nonzero(white)
    assert rows.size > 50
    top_left = _analytic_pixel(p0 + np.array([0.0, 0.0, 0.6]))  # y = +0.5 is image left
    bottom_right = _analytic_pixel(p0 + np.array([0.0, -0.8, 0.0]))
    # pixel centres inside the projected rectangle are the white ones
    assert abs(rows.min() - math.ceil(top_left[0])) <= 1
    assert abs(cols.min() - math.ceil(top_left[1])) <= 1
    assert abs(rows.max() - math.floor(bottom_right[0])) <= 1
    assert abs(cols.max() - math.floor(bottom_right[1])) <= 1
    assert not mask[white].any()  # a rectangle is never path


def test_sky_above_horizon_and_ground_below(device: str) -> None:
    model = PinholeModel.from_fov(W, H, HFOV)
    renderer = Renderer(_scene((0, 0)), model, device=device)
    rot, origin = _camera_matrices(tilt=0.0)
    rgb, _ = renderer.render(rot, origin, np.zeros((0, RECT_FIELDS), np.float32))
    assert tuple(rgb[5, W // 2]) == (80, 120, 220)
    assert tuple(rgb[H - 5, W // 2]) == (100, 100, 100)


def test_illumination_gain_and_gamma(device: str) -> None:
    model = PinholeModel.from_fov(W, H, HFOV)
    renderer = Renderer(_scene((0, 0)), model, device=device)
    rot, origin = _camera_matrices()
    empty = np.zeros((0, RECT_FIELDS), np.float32)
    ill = Illumination(gain=(2.0, 1.0, 0.5), gamma=0.5)
    rgb, _ = renderer.render(rot, origin, empty, ill)
    expect = [round(255 * min(1.0, 100 * g / 255) ** 0.5) for g in (2.0, 1.0, 0.5)]
    assert np.abs(rgb[H - 5, W // 2].astype(int) - expect).max() <= 1


def test_sensor_noise_is_seeded(device: str) -> None:
    model = PinholeModel.from_fov(W, H, HFOV)
    renderer = Renderer(_scene((0, 0)), model, device=device)
    rot, origin = _camera_matrices()
    empty = np.zeros((0, RECT_FIELDS), np.float32)
    ill = Illumination(noise_sigma=4.0)
    a, _ = renderer.render(rot, origin, empty, ill, seed=1)
    b, _ = renderer.render(rot, origin, empty, ill, seed=1)
    c, _ = renderer.render(rot, origin, empty, ill, seed=2)
    np.testing.assert_array_equal(a, b)
    assert (a != c).mean() > 0.5
    ground = a[H // 2 + 10:].astype(float)
    assert 3.0 < ground.std() < 5.0


def test_distortion_ray_table_inverts_projection() -> None:
    model = PinholeModel.from_fov(320, 240, 66.0, k1=-0.2, k2=0.05)
    rays = model.ray_table()
    rc = model.project(rays.reshape(-1, 3)).reshape(240, 320, 2)
    rows, cols = np.mgrid[0:240, 0:320]
    assert np.abs(rc[..., 0] - rows).max() < 1e-3
    assert np.abs(rc[..., 1] - cols).max() < 1e-3


def test_binning_culls_behind_and_sorts_by_distance() -> None:
    model = PinholeModel.from_fov(W, H, HFOV)
    rot, origin = _camera_matrices()
    near = _white_rect((3.0, 0.5, 0.0), (0.0, -1.0), 1.0, 1.0)
    far = _white_rect((8.0, 0.5, 0.0), (0.0, -1.0), 1.0, 1.0)
    behind = _white_rect((-3.0, 0.5, 0.0), (0.0, -1.0), 1.0, 1.0)
    rects = np.concatenate([far, behind, near])
    counts, items, visible, dist = bin_rectangles(rects, rot, origin, model)
    assert visible == 2
    assert dist == pytest.approx(rectangle_distance(rects, origin))
    both = np.nonzero(counts == 2)
    assert both[0].size > 0
    assert (items[both][:, 0] == 2).all() and (items[both][:, 1] == 0).all()
    listed = [int(k) for t in zip(*np.nonzero(counts), strict=True)
              for k in items[t][: counts[t]]]
    assert 1 not in listed  # the rectangle behind the camera is in no tile


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [({"hfov_deg": 0.5}, "hfov_deg"), ({"hfov_deg": 60, "width": 8}, "at least 16x16")],
)
def test_pinhole_validation(kwargs: dict, match: str) -> None:
    args = {"width": 64, "height": 48, **kwargs}
    with pytest.raises(ValueError, match=match):
        PinholeModel.from_fov(args["width"], args["height"], args["hfov_deg"])


def test_render_validation() -> None:
    model = PinholeModel.from_fov(W, H, HFOV)
    renderer = Renderer(_scene((0, 0)), model, device="cpu")
    rot, origin = _camera_matrices()
    with pytest.raises(ValueError, match="z > 0"):
        renderer.render(rot, np.array([0.0, 0.0, -1.0]), np.zeros((0, RECT_FIELDS)))
    with pytest.raises(ValueError, match="rects has shape"):
        renderer.render(rot, origin, np.zeros((2, 5)))
    with pytest.raises(ValueError, match="rotation"):
        renderer.render(rot * 2, origin, np.zeros((0, RECT_FIELDS)))


def test_tone_curve_adds_contrast_around_mid_grey() -> None:
    table = Illumination(contrast=1.8).tone_table()
    assert table.shape == (3, 256)
    assert table[0, 0] == 0.0 and table[0, 255] == pytest.approx(255.0)
    assert table[0, 128] == pytest.approx(128.0, abs=1.0)
    assert table[0, 64] < 64 < 192 < table[0, 192]  # darker darks, brighter lights
    assert (np.diff(table[0]) >= 0).all()
    np.testing.assert_allclose(Illumination().tone_table()[1], np.arange(256), atol=1e-3)
    with pytest.raises(ValueError, match="contrast=9"):
        Illumination(contrast=9).tone_table()


def test_auto_exposure_meters_the_frame(device: str) -> None:
    model = PinholeModel.from_fov(W, H, HFOV)
    renderer = Renderer(_scene((0, 0)), model, device=device)
    rot, origin = _camera_matrices()
    empty = np.zeros((0, RECT_FIELDS), np.float32)
    fixed, _ = renderer.render(rot, origin, empty, Illumination())
    assert renderer.last_exposure_gain == 1.0
    luma = fixed[::4, ::4].astype(float) @ np.array([0.299, 0.587, 0.114])
    expect = float(np.clip(0.6 * 255 / luma.mean(), 0.5, 2.0))
    auto, _ = renderer.render(rot, origin, empty,
                              Illumination(auto_exposure=1.0, exposure_target=0.6))
    assert renderer.last_exposure_gain == pytest.approx(expect, rel=0.01)
    np.testing.assert_allclose(auto.astype(float), np.clip(fixed * expect, 0, 255), atol=1.5)
    with pytest.raises(ValueError, match="auto_exposure=2"):
        Illumination(auto_exposure=2).tone_table()
