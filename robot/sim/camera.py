"""The simulated robot camera: mounting, intrinsics and rendering through :mod:`kernels.render`.

The camera sits ``height_m`` above the ground and ``forward_m`` ahead of the robot's
centre, looks forward along the robot's x axis and is tilted down by ``tilt_deg``.
The image is 320x240 or 640x480 (any size works), optionally with two-term radial
distortion and Gaussian sensor noise.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np

from exanav.kernels.render import Illumination, PinholeModel, Renderer
from exanav.robot.config import RobotConfig
from exanav.robot.types import Pose2D

__all__ = ["SIZES", "Camera", "CameraConfig", "parse_size"]

#: The robot profile whose camera mounting gives :class:`CameraConfig`'s defaults, so the
#: simulated camera and the path follower's ground geometry share one source.
_ROBOT = RobotConfig()

SIZES = ("320x240", "640x480")
"""Image sizes of the thesis's camera (section 4.9.1)."""


def parse_size(size: str) -> tuple[int, int]:
    """Parse ``"WIDTHxHEIGHT"`` into (width, height).

    Raises
    ------
    ValueError
        If ``size`` is not of that form or not at least 16x16.
    """
    try:
        w_s, h_s = size.lower().split("x")
        w, h = int(w_s), int(h_s)
    except (ValueError, AttributeError):
        raise ValueError(f"size={size!r} must look like 320x240 or 640x480") from None
    if w < 16 or h < 16:
        raise ValueError(f"size={size!r} must be at least 16x16 pixels")
    return w, h


@dataclass(frozen=True)
class CameraConfig:
    """Camera mounting and optics.

    Attributes
    ----------
    width, height : int
        Image size [px].
    hfov_deg : float
        Horizontal field of view [deg]; the thesis's 3.5 mm lens on a 1/3" sensor gives
        about 66 degrees (default: :attr:`RobotConfig.camera_hfov_deg`).
    height_m : float
        Optical centre above the ground [m] (ExaBot 0.40, Pioneer 3-AT 0.70; default:
        :attr:`RobotConfig.camera_height_m`).
    tilt_deg : float
        Downward pitch of the optical axis [deg] (default: :attr:`RobotConfig.camera_tilt_deg`).
    forward_m : float
        Optical centre ahead of the robot's rotation centre [m] (default:
        :attr:`RobotConfig.camera_forward_m`).
    k1, k2 : float
        Radial distortion coefficients (0 = ideal pinhole).
    noise_sigma : float
        Sensor noise standard deviation [DN, 0-255 scale].
    contrast : float
        Slope of the camera's S-shaped tone curve at mid-grey (1 = linear response);
        consumer cameras apply a contrast-boosting curve, and 1.8 makes rendered
        frames' local contrast (and so feature counts) close to real ones.
    auto_exposure : float
        Strength in [0, 1] of the camera's automatic exposure: each frame's gain is
        multiplied by ``(exposure_target * 255 / mean scene luma) ** auto_exposure``
        (clipped to [0.5, 2]; metered on the frame itself, see
        :class:`exanav.kernels.render.Illumination`); 0 disables it. Partial strength leaves
        part of an illumination change visible, as real cameras do.
    exposure_target : float
        Mean luma the exposure aims for, as a fraction of full scale.
    motion_blur_samples : int
        1 (default) disables motion blur; n > 1 averages n renders spread over the
        exposure along the robot's recent true trajectory (:meth:`Simulation.camera`).
    exposure_s : float
        Exposure time for motion blur [s].
    """

    width: int = 320
    height: int = 240
    hfov_deg: float = _ROBOT.camera_hfov_deg
    height_m: float = _ROBOT.camera_height_m
    tilt_deg: float = _ROBOT.camera_tilt_deg
    forward_m: float = _ROBOT.camera_forward_m
    k1: float = 0.0
    k2: float = 0.0
    noise_sigma: float = 0.0
    contrast: float = 1.8
    auto_exposure: float = 0.5
    exposure_target: float = 0.5
    motion_blur_samples: int = 1
    exposure_s: float = 0.03

    def __post_init__(self) -> None:
        if not self.height_m > 0:
            raise ValueError(f"height_m={self.height_m} must be > 0 (camera above the ground)")
        if not -80.0 <= self.tilt_deg <= 80.0:
            raise ValueError(f"tilt_deg={self.tilt_deg} must be in [-80, 80] degrees")
        if not self.noise_sigma >= 0:
            raise ValueError(f"noise_sigma={self.noise_sigma} must be >= 0")
        if not 0.2 <= self.contrast <= 5.0:
            raise ValueError(f"contrast={self.contrast} must be in [0.2, 5] (1 = linear)")
        if not (isinstance(self.motion_blur_samples, int) and 1 <= self.motion_blur_samples <= 32):
            raise ValueError(
                f"motion_blur_samples={self.motion_blur_samples!r} must be an int in [1, 32] "
                "(1 disables motion blur)"
            )
        if not 0.0 <= self.auto_exposure <= 1.0:
            raise ValueError(f"auto_exposure={self.auto_exposure} must be in [0, 1] (0 = off)")
        if not 0.05 <= self.exposure_target <= 0.95:
            raise ValueError(f"exposure_target={self.exposure_target} must be in [0.05, 0.95]")
        if not 0.0 < self.exposure_s <= 0.5:
            raise ValueError(f"exposure_s={self.exposure_s} must be in (0, 0.5] seconds")
        self.model()  # validates size and field of view

    def with_size(self, size: str) -> CameraConfig:
        """Return a copy with the image size ``"WIDTHxHEIGHT"``."""
        w, h = parse_size(size)
        return replace(self, width=w, height=h)

    def model(self) -> PinholeModel:
        """Return the pinhole model of this camera."""
        return PinholeModel.from_fov(self.width, self.height, self.hfov_deg, k1=self.k1,
                                     k2=self.k2)

    def mount_rotation(self) -> np.ndarray:
        """Robot-from-camera rotation (robot x forward, y left, z up)."""
        a = math.radians(self.tilt_deg)
        x_cam = [0.0, -1.0, 0.0]  # camera x (right) in robot axes
        y_cam = [-math.sin(a), 0.0, -math.cos(a)]  # camera y (down)
        z_cam = [math.cos(a), 0.0, -math.sin(a)]  # optical axis, pitched down
        return np.array([x_cam, y_cam, z_cam]).T

    def pose_matrices(self, pose: Pose2D) -> tuple[np.ndarray, np.ndarray]:
        """World-from-camera rotation (3, 3) and optical centre (3,) for a robot pose.

        Raises
        ------
        ValueError
            If the pose has a NaN or infinite coordinate.
        """
        if not all(math.isfinite(v) for v in (pose.x, pose.y, pose.theta)):
            raise ValueError(
                f"pose=({pose.x}, {pose.y}, {pose.theta}) must be finite x, y [m] and "
                "theta [rad]"
            )
        c, s = math.cos(pose.theta), math.sin(pose.theta)
        yaw = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
        rot = yaw @ self.mount_rotation()
        origin = np.array([pose.x + c * self.forward_m, pose.y + s * self.forward_m,
                           self.height_m])
        return rot, origin


class Camera:
    """A camera rendering one baked world on one device.

    Parameters
    ----------
    scene : exanav.kernels.render.SceneArrays
        The world's static scene (``World.scene``).
    config : CameraConfig
    device : str, optional
        Warp device; None resolves as in :func:`exanav.kernels.device.resolve_device`.
    """

    def __init__(self, scene, config: CameraConfig, *, device: str | None = None) -> None:
        self.config = config
        self.model = config.model()
        self.renderer = Renderer(scene, self.model, device=device)
        self.device = self.renderer.device

    @property
    def last_exposure_gain(self) -> float:
        """Auto-exposure gain of the last frame (1 when auto exposure is off)."""
        return self.renderer.last_exposure_gain

    def illumination(self, **overrides) -> Illumination:
        """Return this camera's photometric model (tone curve, noise, auto exposure)."""
        base = Illumination(contrast=self.config.contrast, noise_sigma=self.config.noise_sigma,
                            auto_exposure=self.config.auto_exposure,
                            exposure_target=self.config.exposure_target)
        return replace(base, **overrides)

    def project(self, pose: Pose2D, points_world: np.ndarray) -> np.ndarray:
        """Pixel (row, col) of world points seen from ``pose``; NaN behind the camera.

        Parameters
        ----------
        pose : Pose2D
        points_world : ndarray of shape (N, 3)
            World points [m].

        Returns
        -------
        ndarray of shape (N, 2)
            Continuous (row, col); the pixel containing the point is ``floor`` of it
            plus 0.5 (pixel centres are at integers).
        """
        rot, origin = self.config.pose_matrices(pose)
        pts = np.asarray(points_world, np.float64).reshape(-1, 3)
        cam = (pts - origin) @ rot
        out = np.full((len(pts), 2), np.nan)
        front = cam[:, 2] > 1e-6
        if front.any():
            out[front] = self.model.project(cam[front])
        return out

    def render(
        self,
        pose: Pose2D,
        rects: np.ndarray,
        illumination: Illumination | None = None,
        *,
        seed: int = 0,
    ) -> tuple[np.ndarray, np.ndarray]:
        """Render (rgb (H, W, 3) uint8, traversable mask (H, W) uint8) from ``pose``."""
        rot, origin = self.config.pose_matrices(pose)
        ill = illumination or self.illumination()
        return self.renderer.render(rot, origin, rects, ill, seed=seed)
