import cv2
import numpy as np
import pytest
import warp as wp

from exanav.kernels.color import rgb_to_grey, rgb_to_grey_device, rgb_to_hsv, rgb_to_hsv_device
from tests.kernel_refs import TOL, hsv_reference, hue_distance


def _assert_hsv_close(hsv: np.ndarray, ref: np.ndarray, exact: bool = False) -> None:
    """``exact``: against the float64 definition, else against OpenCV (epsilon guards)."""
    suffix = "_exact" if exact else ""
    assert hsv.dtype == np.float32
    assert hsv.shape == ref.shape
    assert np.all(hsv[..., 0] >= 0) and np.all(hsv[..., 0] < 360)
    assert hue_distance(hsv[..., 0], ref[..., 0]).max() <= TOL["hue_deg" + suffix]
    assert np.abs(hsv[..., 1] - ref[..., 1]).max() <= TOL["sat" + suffix]
    assert np.abs(hsv[..., 2] - ref[..., 2]).max() <= TOL["val"]


def _cv2_hsv(rgb_u8: np.ndarray) -> np.ndarray:
    return cv2.cvtColor(rgb_u8.astype(np.float32) / 255.0, cv2.COLOR_RGB2HSV)


@pytest.mark.parametrize("shape", [(240, 320, 3), (37, 53, 3), (1, 1, 3)])
def test_hsv_matches_opencv_on_random_images(device, rng, shape):
    img = rng.integers(0, 256, shape, dtype=np.uint8)
    _assert_hsv_close(rgb_to_hsv(img, device=device), _cv2_hsv(img))


def test_hsv_matches_opencv_and_numpy_on_photos(device, photos):
    for img in photos.values():
        hsv = rgb_to_hsv(img, device=device)
        _assert_hsv_close(hsv, _cv2_hsv(img))
        _assert_hsv_close(hsv, hsv_reference(img), exact=True)


def test_hsv_known_colours(device):
    colours = np.array(
        [[[255, 0, 0], [0, 255, 0], [0, 0, 255], [255, 255, 0], [0, 255, 255],
          [255, 0, 255], [0, 0, 0], [128, 128, 128], [255, 255, 255], [255, 0, 1]]],
        dtype=np.uint8,
    )  # fmt: skip
    hsv = rgb_to_hsv(colours, device=device)[0]
    expect_h = [0, 120, 240, 60, 180, 300, 0, 0, 0, 360 - 60 / 255]
    expect_s = [1, 1, 1, 1, 1, 1, 0, 0, 0, 1]
    expect_v = [1, 1, 1, 1, 1, 1, 0, 128 / 255, 1, 1]
    np.testing.assert_allclose(hsv[:, 0], expect_h, atol=1e-4)
    np.testing.assert_allclose(hsv[:, 1], expect_s, atol=1e-6)
    np.testing.assert_allclose(hsv[:, 2], expect_v, atol=1e-6)


def test_float_input_equals_uint8_input(device, rng):
    img = rng.integers(0, 256, (31, 17, 3), dtype=np.uint8)
    as_float = img.astype(np.float64) / 255.0
    np.testing.assert_allclose(
        rgb_to_hsv(as_float, device=device), rgb_to_hsv(img, device=device), atol=1e-4
    )
    np.testing.assert_allclose(
        rgb_to_grey(as_float, device=device), rgb_to_grey(img, device=device), atol=1e-3
    )


def test_grey_matches_opencv(device, rng, photos):
    images = [rng.integers(0, 256, (45, 67, 3), dtype=np.uint8), *photos.values()]
    for img in images:
        grey = rgb_to_grey(img, device=device)
        ref = cv2.cvtColor(img.astype(np.float32), cv2.COLOR_RGB2GRAY)
        assert grey.dtype == np.float32 and grey.shape == img.shape[:2]
        assert np.abs(grey - ref).max() <= TOL["grey"]
        # OpenCV's uint8 path rounds to integers with fixed-point weights (off by < 0.01)
        assert np.abs(grey - cv2.cvtColor(img, cv2.COLOR_RGB2GRAY)).max() <= 0.51


def test_device_variants_stay_on_device_and_reuse_out(device, rng):
    img = rng.integers(0, 256, (20, 30, 3), dtype=np.uint8)
    frame = wp.array(img, device=device)
    hsv_dev = rgb_to_hsv_device(frame)
    assert isinstance(hsv_dev, wp.array) and hsv_dev.device == frame.device
    assert hsv_dev.shape == (20, 30, 3) and hsv_dev.dtype == wp.float32
    np.testing.assert_array_equal(hsv_dev.numpy(), rgb_to_hsv(img, device=device))
    out = wp.zeros((20, 30), dtype=wp.float32, device=device)
    grey_dev = rgb_to_grey_device(frame, out=out)
    assert grey_dev is out
    np.testing.assert_array_equal(out.numpy(), rgb_to_grey(img, device=device))


@pytest.mark.parametrize(
    ("bad", "match"),
    [
        (np.zeros((0, 4, 3), np.uint8), r"image is empty"),
        (np.zeros((4, 0, 3), np.uint8), r"image is empty"),
        (np.zeros((4, 4), np.uint8), r"image must be an RGB image of shape \(H, W, 3\)"),
        (np.zeros((4, 4, 4), np.uint8), r"image must be an RGB image"),
        (np.zeros((4, 4, 3), np.int16), r"image has dtype int16; pass uint8 or float"),
        (np.full((4, 4, 3), 1.5), r"image is floating point with values in \[1.5, 1.5\]"),
        (np.full((4, 4, 3), -0.1, np.float32), r"must lie in \[0, 1\]"),
        (np.full((4, 4, 3), np.nan), r"image has NaN"),
    ],
)
@pytest.mark.parametrize("fn", [rgb_to_hsv, rgb_to_grey])
def test_bad_images_raise_naming_the_argument(fn, bad, match):
    with pytest.raises(ValueError, match=match):
        fn(bad, device="cpu")


def test_device_variant_rejects_host_arrays_and_bad_out(device):
    with pytest.raises(ValueError, match=r"image_dev must be a warp array"):
        rgb_to_hsv_device(np.zeros((4, 4, 3), np.uint8))
    frame = wp.zeros((4, 4, 3), dtype=wp.uint8, device=device)
    with pytest.raises(ValueError, match=r"image_dev must be a 3-D warp array of uint8"):
        rgb_to_hsv_device(wp.zeros((4, 4, 3), dtype=wp.int32, device=device))
    with pytest.raises(ValueError, match=r"out must be a float32 warp array of shape \(4, 4, 3\)"):
        rgb_to_hsv_device(frame, out=wp.zeros((4, 4), dtype=wp.float32, device=device))


@pytest.mark.parametrize("chunk", [1, 3, 1000])
def test_results_do_not_depend_on_the_column_chunk(device, rng, monkeypatch, chunk):
    import exanav.kernels.color as color_module

    img = rng.integers(0, 256, (11, 37, 3), dtype=np.uint8)
    expect_hsv = rgb_to_hsv(img, device=device)
    expect_grey = rgb_to_grey(img, device=device)
    monkeypatch.setattr(color_module, "CHUNK_CPU", chunk)
    monkeypatch.setattr(color_module, "CHUNK_CUDA", chunk)
    np.testing.assert_array_equal(rgb_to_hsv(img, device=device), expect_hsv)
    np.testing.assert_array_equal(rgb_to_grey(img, device=device), expect_grey)
