"""Ray-cast rendering of a flat textured world with vertical rectangles (the simulator's camera).

The scene is a ground plane ``z = 0`` carrying a big texture map (with mip levels and a
per-texel traversable weight and material id), vertical textured rectangles (walls,
trunks, crowns, posters, pedestrians; alpha-tested), an optional ceiling plane and a sky
panorama. One Warp kernel renders a frame on CPU or CUDA from one source
(:mod:`exanav.kernels._render_kernels`).

This module knows nothing about robots: it takes a pinhole camera model, a camera pose
(world-from-camera rotation and optical centre) and arrays. Rectangles are culled and
binned to 16 x 16 pixel screen tiles on the host (NumPy) so each pixel tests only the
few rectangles that can cover it.

Coordinates: world x, y on the ground, z up [m]; camera frame x right, y down, z forward;
image (row, col) with pixel centres at integer + 0.5 in the pinhole equations
``col + 0.5 = fx * X / Z + cx``.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass, field

import cv2
import numpy as np
import warp as wp

from exanav.kernels.device import init, resolve_device

__all__ = [
    "RECT_FIELDS",
    "GroundMaps",
    "Illumination",
    "PinholeModel",
    "Renderer",
    "SceneArrays",
    "bin_rectangles",
    "build_mip_pyramid",
    "rectangle_distance",
]

_log = logging.getLogger(__name__)

RECT_FIELDS = 16
"""Floats per rectangle record: px, py, pz, ux, uy, width, height, tex col0, row0, w, h,
repeat_u, repeat_v, tint r, g, b (see :mod:`exanav.kernels._render_kernels`)."""

_NEAR_M = 0.02  # [m] near clipping plane for binning


@dataclass(frozen=True)
class PinholeModel:
    """A pinhole camera with optional two-term radial distortion.

    Attributes
    ----------
    width, height : int
        Image size [px].
    fx, fy : float
        Focal lengths [px].
    cx, cy : float
        Principal point [px], measured from the image's top-left corner (not from the
        first pixel's centre): pixel (row, col) has its centre at (row + 0.5, col + 0.5).
    k1, k2 : float
        Radial distortion: ``x_d = x (1 + k1 r^2 + k2 r^4)`` in normalised coordinates.
    """

    width: int
    height: int
    fx: float
    fy: float
    cx: float
    cy: float
    k1: float = 0.0
    k2: float = 0.0

    @classmethod
    def from_fov(
        cls, width: int, height: int, hfov_deg: float, *, k1: float = 0.0, k2: float = 0.0
    ) -> PinholeModel:
        """Square pixels, centred principal point, horizontal field of view ``hfov_deg``."""
        if not (1.0 <= hfov_deg <= 170.0):
            raise ValueError(f"hfov_deg={hfov_deg} must be in [1, 170] degrees")
        if width < 16 or height < 16:
            raise ValueError(f"image size {width}x{height} must be at least 16x16 pixels")
        f = 0.5 * width / np.tan(np.radians(hfov_deg) / 2.0)
        return cls(width, height, float(f), float(f), width / 2.0, height / 2.0, k1, k2)

    @property
    def pixel_angle(self) -> float:
        """Angle subtended by one pixel at the centre [rad]."""
        return 1.0 / self.fx

    def _r_max(self) -> float:
        """Largest undistorted radius the model is monotonic (and used) up to."""
        corner = np.hypot(self.width / self.fx, self.height / self.fy)  # beyond the corners
        r = float(corner) * 1.5
        if self.k1 < 0 or self.k2 < 0:
            # d/dr [r (1 + k1 r^2 + k2 r^4)] = 1 + 3 k1 r^2 + 5 k2 r^4 must stay > 0
            rr = np.linspace(0, r, 512)
            bad = np.nonzero(1 + 3 * self.k1 * rr**2 + 5 * self.k2 * rr**4 <= 0.05)[0]
            if bad.size:
                r = float(rr[max(bad[0] - 1, 1)])
        return r

    def distort(self, xn: np.ndarray, yn: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Apply radial distortion to normalised coordinates (monotonic beyond the image)."""
        if self.k1 == 0.0 and self.k2 == 0.0:
            return xn, yn
        r2 = np.minimum(xn * xn + yn * yn, self._r_max() ** 2)
        f = 1.0 + self.k1 * r2 + self.k2 * r2 * r2
        return xn * f, yn * f

    def project(self, points_cam: np.ndarray) -> np.ndarray:
        """Project camera-frame points to image coordinates.

        Parameters
        ----------
        points_cam : ndarray of shape (N, 3)
            Points in the camera frame (x right, y down, z forward) [m], z > 0.

        Returns
        -------
        ndarray of shape (N, 2), float64
            (row, col) continuous pixel coordinates; a point on the optical axis lands at
            (cy - 0.5, cx - 0.5), the centre of the pixel grid.
        """
        p = np.asarray(points_cam, np.float64).reshape(-1, 3)
        z = p[:, 2]
        xd, yd = self.distort(p[:, 0] / z, p[:, 1] / z)
        return np.stack([self.fy * yd + self.cy - 0.5, self.fx * xd + self.cx - 0.5], axis=1)

    def ray_table(self) -> np.ndarray:
        """Return the unit camera-frame ray through each pixel centre (undistorted).

        Returns
        -------
        ndarray of shape (height, width, 3), float32
        """
        cols, rows = np.meshgrid(
            np.arange(self.width, dtype=np.float64) + 0.5,
            np.arange(self.height, dtype=np.float64) + 0.5,
        )
        xd = (cols - self.cx) / self.fx
        yd = (rows - self.cy) / self.fy
        if self.k1 != 0.0 or self.k2 != 0.0:
            # invert r_d = r (1 + k1 r^2 + k2 r^4) per pixel by Newton's method
            rd = np.hypot(xd, yd)
            r = rd.copy()
            for _ in range(30):
                r2 = r * r
                f = r * (1 + self.k1 * r2 + self.k2 * r2 * r2) - rd
                df = 1 + 3 * self.k1 * r2 + 5 * self.k2 * r2 * r2
                r = np.clip(r - f / df, 0.0, self._r_max())
            scale = np.where(rd > 0, r / np.maximum(rd, 1e-300), 1.0)
            xd, yd = xd * scale, yd * scale
        rays = np.stack([xd, yd, np.ones_like(xd)], axis=-1)
        rays /= np.linalg.norm(rays, axis=-1, keepdims=True)
        return rays.astype(np.float32)


def build_mip_pyramid(image: np.ndarray, n_levels: int | None = None) -> list[np.ndarray]:
    """Mip levels of an (H, W, 3) uint8 map: level k is ``ceil(W / 2**k)`` wide (area average).

    Levels stop at ``n_levels`` or when the smaller side would drop below 8 texels.
    """
    if image.ndim != 3 or image.shape[2] != 3 or image.dtype != np.uint8:
        raise ValueError(
            f"image has shape {image.shape} dtype {image.dtype}; the ground map must be "
            "(H, W, 3) uint8"
        )
    levels = [np.ascontiguousarray(image)]
    limit = 12 if n_levels is None else n_levels
    while len(levels) < limit and min(levels[-1].shape[:2]) >= 16:
        prev = levels[-1]
        h, w = -(-prev.shape[0] // 2), -(-prev.shape[1] // 2)
        padded = np.pad(prev, ((0, 2 * h - prev.shape[0]), (0, 2 * w - prev.shape[1]), (0, 0)),
                        mode="edge")
        levels.append(cv2.resize(padded, (w, h), interpolation=cv2.INTER_AREA))
    return levels


@dataclass(frozen=True)
class GroundMaps:
    """The ground texture map and its companion per-texel data (host arrays).

    Attributes
    ----------
    color : ndarray of shape (H, W, 3), uint8
        Ground colour; texel (row r, col c) covers x in ``origin_x + c * res_m``..,
        y in ``origin_y + r * res_m``.. (row index grows with y).
    traversable : ndarray of shape (H, W), uint8
        Path / plaza weight 0-255 (soft edges); >= 128 counts as path in the mask.
    material : ndarray of shape (H, W), uint8
        Index into the material table (detail texture per texel).
    origin_xy : tuple of float
        World (x, y) of the map's corner [m].
    res_m : float
        Texel size [m].
    """

    color: np.ndarray
    traversable: np.ndarray
    material: np.ndarray
    origin_xy: tuple[float, float]
    res_m: float

    def __post_init__(self) -> None:
        h, w = self.color.shape[:2]
        if self.color.shape != (h, w, 3) or self.color.dtype != np.uint8:
            raise ValueError(f"color has shape {self.color.shape}; it must be (H, W, 3) uint8")
        for name in ("traversable", "material"):
            arr = getattr(self, name)
            if arr.shape != (h, w) or arr.dtype != np.uint8:
                raise ValueError(
                    f"{name} has shape {arr.shape} dtype {arr.dtype}; it must be ({h}, {w}) uint8"
                )
        if not (self.res_m > 0 and np.isfinite(self.res_m)):
            raise ValueError(f"res_m={self.res_m} must be a finite number > 0")
        if not np.all(np.isfinite(np.asarray(self.origin_xy, np.float64))):
            raise ValueError(f"origin_xy={self.origin_xy} must be finite (x, y) [m]")


@dataclass
class SceneArrays:
    """Everything static the kernel samples, as host arrays (see :class:`Renderer`).

    Attributes
    ----------
    ground : GroundMaps
    atlas : ndarray of shape (Ha, Wa, 4), uint8
        Texture atlas (RGBA).
    materials : ndarray of shape (M, 9), float32
        Per ground material: atlas col0, row0, width, height of its detail texture,
        detail texel size [m], detail contrast, and the detail's mean R, G, B (the
        detail multiplies the map colour by ``texel / mean``, so it never shifts it).
    sky_region : tuple of int
        Atlas (col0, row0, width, height) of the sky panorama: columns by azimuth
        (diamond angle), rows by the ray's vertical component from 1 (top) to 0.
    haze : tuple of float
        Fog colour (RGB 0-255), usually the sky's horizon colour.
    fog_m : float
        Fog distance [m]: a surface at distance t is blended with ``haze`` by
        ``t / (t + fog_m)`` (0 disables fog).
    ceiling_z : float
        Ceiling height [m]; 0 for an open sky.
    ceiling_region : tuple of int
        Atlas region of the ceiling texture (ignored without a ceiling).
    ceiling_texel_m : float
        Ceiling texel size [m].
    """

    ground: GroundMaps
    atlas: np.ndarray
    materials: np.ndarray
    sky_region: tuple[int, int, int, int]
    haze: tuple[float, float, float] = (190.0, 205.0, 220.0)
    fog_m: float = 80.0
    ceiling_z: float = 0.0
    ceiling_region: tuple[int, int, int, int] = (0, 0, 1, 1)
    ceiling_texel_m: float = 0.01
    _ceiling_mean: tuple[float, float, float] = field(default=(0.0, 0.0, 0.0), repr=False)

    def __post_init__(self) -> None:
        if self.atlas.ndim != 3 or self.atlas.shape[2] != 4 or self.atlas.dtype != np.uint8:
            raise ValueError(f"atlas has shape {self.atlas.shape}; it must be (H, W, 4) uint8")
        mats = np.asarray(self.materials, np.float32)
        if mats.ndim != 2 or mats.shape[1] != 9 or mats.shape[0] < 1:
            raise ValueError(f"materials has shape {mats.shape}; it must be (M >= 1, 9)")
        if int(self.ground.material.max()) >= mats.shape[0]:
            raise ValueError(
                f"ground.material refers to material {int(self.ground.material.max())} but "
                f"the table has {mats.shape[0]} rows"
            )
        if np.any(mats[:, 4] <= 0):
            raise ValueError("materials[:, 4] (detail texel size) must be > 0")
        if np.any(mats[:, 6:9] <= 0):
            raise ValueError("materials[:, 6:9] (detail mean colour) must be > 0")
        self.materials = mats
        _check_region(self.sky_region, self.atlas.shape, "sky_region")
        if self.ceiling_z > 0:
            _check_region(self.ceiling_region, self.atlas.shape, "ceiling_region")
            if not self.ceiling_texel_m > 0:
                raise ValueError(f"ceiling_texel_m={self.ceiling_texel_m} must be > 0")
        for i, region in enumerate(mats[:, 0:4]):
            _check_region(tuple(region), self.atlas.shape, f"materials[{i}, 0:4]")
        if not all(np.isfinite(v) for v in (self.fog_m, self.ceiling_z, self.ceiling_texel_m)):
            raise ValueError(
                f"fog_m={self.fog_m}, ceiling_z={self.ceiling_z}, ceiling_texel_m="
                f"{self.ceiling_texel_m} must be finite"
            )
        if not np.all(np.isfinite(mats)):
            raise ValueError("materials has a NaN or infinite entry; every entry must be finite")
        if self.ceiling_z > 0:
            c0, r0, w, h = self.ceiling_region
            tex = self.atlas[r0:r0 + h, c0:c0 + w, :3].reshape(-1, 3)
            self._ceiling_mean = tuple(float(v) for v in tex.mean(axis=0))


def bin_rectangles(
    rects: np.ndarray,
    rot: np.ndarray,
    origin: np.ndarray,
    model: PinholeModel,
    tile: int = 16,
    capacity: int = 48,
    max_distance_m: float = 200.0,
) -> tuple[np.ndarray, np.ndarray, int]:
    """Assign each rectangle to the screen tiles its projection may cover.

    Parameters
    ----------
    rects : ndarray of shape (N, 16), float32
        Rectangle records (:data:`RECT_FIELDS`).
    rot : ndarray of shape (3, 3)
        World-from-camera rotation.
    origin : ndarray of shape (3,)
        Optical centre in the world [m].
    model : PinholeModel
    tile : int
        Tile edge [px].
    capacity : int
        Most rectangles per tile; beyond it the farthest are dropped (and logged).
    max_distance_m : float
        Rectangles whose nearest corner is farther are culled.

    Returns
    -------
    counts : ndarray of shape (TY, TX), int32
    items : ndarray of shape (TY, TX, capacity), int32
        Rectangle indices per tile, nearest first.
    n_visible : int
        Rectangles that reached at least one tile.
    distance : ndarray of shape (N,), float32
        Distance from ``origin`` to each rectangle [m] (:func:`rectangle_distance`); the
        kernel stops scanning a tile once it exceeds the nearest hit so far.

    Notes
    -----
    Each rectangle is clipped against a near plane, its clipped outline is sampled along
    the edges (8 points per edge, so radial distortion's curved edges are covered) and
    projected; the tiles under the bounding box, grown by one pixel, receive it.
    """
    ty_n = -(-model.height // tile)
    tx_n = -(-model.width // tile)
    counts = np.zeros((ty_n, tx_n), np.int32)
    items = np.zeros((ty_n, tx_n, capacity), np.int32)
    n = rects.shape[0]
    if n == 0:
        return counts, items, 0, np.zeros(0, np.float32)
    p0 = rects[:, 0:3].astype(np.float64)
    u = np.zeros((n, 3))
    u[:, :2] = rects[:, 3:5]
    w = rects[:, 5:6].astype(np.float64)
    h = rects[:, 6:7].astype(np.float64)
    z = np.array([0.0, 0.0, 1.0])
    corners = np.stack([p0, p0 + u * w, p0 + u * w + z * h, p0 + z * h], axis=1)  # (N, 4, 3)
    cam = (corners - origin[None, None, :]) @ rot  # rows: rot.T @ (p - o)
    dist = rectangle_distance(rects, origin)
    zc = cam[:, :, 2]
    in_front = (zc >= _NEAR_M).all(axis=1)
    partly = (zc >= _NEAR_M).any(axis=1) & ~in_front
    keep = (in_front | partly) & (dist <= max_distance_m)
    order = np.argsort(dist, kind="stable")
    t = np.linspace(0.0, 1.0, 8, endpoint=False)[None, :, None]
    boxes = np.full((n, 4), np.nan)  # row0, col0, row1, col1
    full = np.nonzero(in_front & keep)[0]
    if full.size:
        poly = cam[full]
        nxt = np.roll(poly, -1, axis=1)
        samples = (poly[:, :, None, :] + t[None] * (nxt - poly)[:, :, None, :]).reshape(-1, 3)
        rc = model.project(samples).reshape(full.size, -1, 2)
        boxes[full] = np.concatenate([rc.min(axis=1), rc.max(axis=1)], axis=1)
    for k in np.nonzero(partly & keep)[0]:
        clipped = _clip_near(cam[k])
        if len(clipped) < 3:
            continue
        poly = np.asarray(clipped)
        nxt = np.roll(poly, -1, axis=0)
        samples = (poly[:, None, :] + t[0] * (nxt - poly)[:, None, :]).reshape(-1, 3)
        rc = model.project(samples)
        boxes[k] = np.concatenate([rc.min(axis=0), rc.max(axis=0)])
    # rectangles nearest first; each covers a block of tiles: expand to (tile, rect) pairs
    ok = keep & ~np.isnan(boxes[:, 0])
    ok &= (boxes[:, 2] + 1 >= 0) & (boxes[:, 3] + 1 >= 0)
    ok &= (boxes[:, 0] - 1 < model.height) & (boxes[:, 1] - 1 < model.width)
    vis = order[ok[order]]
    n_visible = int(vis.size)
    if n_visible == 0:
        return counts, items, 0, dist.astype(np.float32)
    b = boxes[vis]
    ty0 = (np.maximum(b[:, 0] - 1, 0) // tile).astype(np.int64)
    tx0 = (np.maximum(b[:, 1] - 1, 0) // tile).astype(np.int64)
    ty1 = (np.minimum(b[:, 2] + 1, model.height - 1) // tile).astype(np.int64)
    tx1 = (np.minimum(b[:, 3] + 1, model.width - 1) // tile).astype(np.int64)
    ny, nx = ty1 - ty0 + 1, tx1 - tx0 + 1
    sizes = ny * nx
    owner = np.repeat(np.arange(n_visible), sizes)  # rank in distance order
    local = np.arange(owner.size) - np.repeat(np.cumsum(sizes) - sizes, sizes)
    ty = ty0[owner] + local // nx[owner]
    tx = tx0[owner] + local % nx[owner]
    flat = ty * tx_n + tx
    sort = np.lexsort((owner, flat))  # by tile, then by distance rank
    flat, owner = flat[sort], owner[sort]
    first = np.searchsorted(flat, flat, side="left")
    slot = np.arange(flat.size) - first
    fits = slot < capacity
    dropped = int((~fits).sum())
    items.reshape(-1, capacity)[flat[fits], slot[fits]] = vis[owner[fits]]
    np.add.at(counts.reshape(-1), flat[fits], 1)
    if dropped:
        _log.debug("bin_rectangles: %d tile entries over capacity %d dropped", dropped, capacity)
    return counts, items, n_visible, dist.astype(np.float32)


MAX_OUTSIDE_M = 1000.0
"""How far outside the ground map [m] the camera may stand: the kernel turns world
coordinates into float32 texel indices, and beyond this they lose the precision that keeps
them in range."""


def ground_bounds(ground: GroundMaps, margin_m: float = MAX_OUTSIDE_M) -> tuple[float, ...]:
    """Return (x_min, y_min, x_max, y_max) [m]: the ground map grown by ``margin_m``."""
    h, w = ground.color.shape[:2]
    x0, y0 = (float(v) for v in ground.origin_xy)
    return (x0 - margin_m, y0 - margin_m, x0 + w * ground.res_m + margin_m,
            y0 + h * ground.res_m + margin_m)


def _check_origin(origin: np.ndarray, ground: GroundMaps) -> None:
    """Refuse a camera centre the kernel cannot index from (NaN, inf, far outside)."""
    if origin.shape != (3,) or not np.all(np.isfinite(origin)) or not origin[2] > 0:
        raise ValueError(
            f"origin={origin} must be 3 finite numbers (x, y, z) [m] with z > 0 "
            "(above the ground)"
        )
    x_min, y_min, x_max, y_max = ground_bounds(ground)
    if not (x_min <= origin[0] <= x_max and y_min <= origin[1] <= y_max):
        raise ValueError(
            f"origin=({origin[0]:g}, {origin[1]:g}) [m] is outside the world: the camera "
            f"must stand within x in [{x_min:g}, {x_max:g}], y in [{y_min:g}, {y_max:g}] "
            f"(the ground map and {MAX_OUTSIDE_M:g} m around it)"
        )
    if not origin[2] <= MAX_OUTSIDE_M:
        raise ValueError(f"origin z={origin[2]:g} [m] must be at most {MAX_OUTSIDE_M:g}")


def _check_rects(rects: np.ndarray, atlas_shape: tuple[int, ...]) -> None:
    """Refuse rectangle records whose numbers the kernel would index the atlas from."""
    if rects.ndim != 2 or rects.shape[1] != RECT_FIELDS:
        raise ValueError(f"rects has shape {rects.shape}; it must be (N, {RECT_FIELDS})")
    if rects.shape[0] == 0:
        return
    if not np.all(np.isfinite(rects)):
        bad = int(np.nonzero(~np.isfinite(rects).all(axis=1))[0][0])
        raise ValueError(f"rects[{bad}] has a NaN or infinite field; every field must be finite")
    size = rects[:, 5:7]
    col0, row0, tex_w, tex_h = (rects[:, 7 + k] for k in range(4))
    inside = (
        (size > 0).all(axis=1)
        & (col0 >= 0) & (row0 >= 0) & (tex_w >= 1) & (tex_h >= 1)
        & (col0 + tex_w <= atlas_shape[1]) & (row0 + tex_h <= atlas_shape[0])
        & (col0 == np.floor(col0)) & (row0 == np.floor(row0))
        & (tex_w == np.floor(tex_w)) & (tex_h == np.floor(tex_h))
    )
    if not inside.all():
        bad = int(np.nonzero(~inside)[0][0])
        raise ValueError(
            f"rects[{bad}]: width/height {size[bad].tolist()} must be > 0 and the texture "
            f"region (col0, row0, w, h)={rects[bad, 7:11].tolist()} must be whole texels "
            f"inside the {atlas_shape[1]}x{atlas_shape[0]} atlas"
        )


def _check_region(region: tuple, atlas_shape: tuple[int, ...], name: str) -> None:
    c0, r0, w, h = (float(v) for v in region)
    if not (
        all(v == int(v) for v in (c0, r0, w, h))
        and c0 >= 0 and r0 >= 0 and w >= 1 and h >= 1
        and c0 + w <= atlas_shape[1] and r0 + h <= atlas_shape[0]
    ):
        raise ValueError(
            f"{name}={tuple(region)} must be whole texels (col0, row0, w, h) inside the "
            f"{atlas_shape[1]}x{atlas_shape[0]} atlas"
        )


def rectangle_distance(rects: np.ndarray, point: np.ndarray) -> np.ndarray:
    """Distance from ``point`` (3,) to each rectangle's nearest point [m], shape (N,)."""
    p0 = rects[:, 0:3].astype(np.float64)
    u = rects[:, 3:5].astype(np.float64)
    v = np.asarray(point, np.float64)[None, :] - p0
    s = np.clip((v[:, :2] * u).sum(axis=1), 0.0, rects[:, 5])
    z = np.clip(v[:, 2], 0.0, rects[:, 6])
    dx = v[:, 0] - u[:, 0] * s
    dy = v[:, 1] - u[:, 1] * s
    dz = v[:, 2] - z
    return np.sqrt(dx * dx + dy * dy + dz * dz)


def _clip_near(poly: np.ndarray) -> list[np.ndarray]:
    """Sutherland-Hodgman clip of a camera-frame polygon to z >= near."""
    out: list[np.ndarray] = []
    m = len(poly)
    for a in range(m):
        p, q = poly[a], poly[(a + 1) % m]
        pin, qin = p[2] >= _NEAR_M, q[2] >= _NEAR_M
        if pin:
            out.append(p)
        if pin != qin:
            s = (_NEAR_M - p[2]) / (q[2] - p[2])
            out.append(p + s * (q - p))
    return out


def _flatten_levels(levels: list[np.ndarray]) -> tuple[np.ndarray, np.ndarray]:
    """Concatenate mip levels into one flat uint8 array and an (L, 3) offset table."""
    table = np.zeros((len(levels), 3), np.int32)
    offset = 0
    for k, lv in enumerate(levels):
        table[k] = (offset, lv.shape[1], lv.shape[0])
        offset += lv.size
    if offset >= 2**31:
        raise ValueError(
            f"ground map has {offset} bytes with mip levels; keep it under 2 GiB "
            "(use a coarser res_m or a smaller world extent)"
        )
    flat = np.concatenate([lv.reshape(-1) for lv in levels])
    return flat, table


@dataclass(frozen=True)
class Illumination:
    """Per-frame photometric model: exposure, white balance, gamma, tone curve, noise.

    A scene value ``v`` in [0, 255] becomes ``255 * S(clip(gain * a * v / 255) ** gamma)``
    with the camera's S-shaped tone curve ``S(x) = x**c / (x**c + (1 - x)**c)``
    (``c = contrast``; 1 is the identity), then Gaussian noise of ``noise_sigma`` is
    added. The curve is applied as a 256-entry table per channel. ``a`` is the automatic
    exposure gain, ``clip((255 * exposure_target / mean scene luma) ** auto_exposure,
    0.5, 2)``, metered on the frame itself (every 4th pixel, BT.601 luma of the scene
    before exposure); ``auto_exposure = 0`` fixes ``a = 1``.
    """

    gain: tuple[float, float, float] = (1.0, 1.0, 1.0)
    gamma: float = 1.0
    noise_sigma: float = 0.0  # [DN] standard deviation of additive Gaussian noise
    contrast: float = 1.0
    auto_exposure: float = 0.0  # strength in [0, 1]; 0 = fixed exposure
    exposure_target: float = 0.5  # mean scene luma aimed for, fraction of full scale

    def tone_table(self) -> np.ndarray:
        """Return the (3, 256) float32 table mapping scene values to output values."""
        if not self.gamma > 0:
            raise ValueError(f"illumination.gamma={self.gamma} must be > 0")
        if not 0.2 <= self.contrast <= 5.0:
            raise ValueError(f"illumination.contrast={self.contrast} must be in [0.2, 5]")
        if not 0.0 <= self.auto_exposure <= 1.0:
            raise ValueError(f"illumination.auto_exposure={self.auto_exposure} must be in [0, 1]")
        if not 0.05 <= self.exposure_target <= 0.95:
            raise ValueError(
                f"illumination.exposure_target={self.exposure_target} must be in [0.05, 0.95]"
            )
        v = np.arange(256, dtype=np.float64) / 255.0
        out = np.empty((3, 256), np.float32)
        for c in range(3):
            x = np.clip(self.gain[c] * v, 0.0, 1.0) ** self.gamma
            xc = x**self.contrast
            out[c] = 255.0 * xc / np.maximum(xc + (1.0 - x) ** self.contrast, 1e-12)
        return out


class Renderer:
    """Render frames of one scene through one camera model on one device.

    Parameters
    ----------
    scene : SceneArrays
        The static scene (uploaded once).
    model : PinholeModel
        The camera (its ray table is uploaded once).
    device : str, optional
        Warp device; None resolves as in :func:`exanav.kernels.device.resolve_device`.
    tile : int
        Screen tile edge for rectangle binning [px].
    capacity : int
        Most rectangles per tile.

    Notes
    -----
    The first :meth:`render` compiles the kernel (seconds on CPU with an empty cache,
    milliseconds once cached).
    """

    def __init__(
        self,
        scene: SceneArrays,
        model: PinholeModel,
        *,
        device: str | None = None,
        tile: int = 16,
        capacity: int = 48,
    ) -> None:
        init()
        from exanav.kernels import _render_kernels

        self._k = _render_kernels
        if tile < 4 or tile > 256:
            raise ValueError(f"tile={tile} must be in [4, 256] pixels")
        if capacity < 1:
            raise ValueError(f"capacity={capacity} must be >= 1")
        self.device = resolve_device(device)
        self.scene = scene
        self.model = model
        self.tile = tile
        self.capacity = capacity
        g = scene.ground
        levels = build_mip_pyramid(g.color)
        flat, table = _flatten_levels(levels)
        info = np.ascontiguousarray(np.dstack([g.traversable, g.material]))
        with wp.ScopedDevice(self.device):
            self._ground = wp.array(flat, dtype=wp.uint8)
            self._levels = wp.array(table, dtype=wp.int32)
            self._n_levels = len(levels)
            self._info = wp.array(info, dtype=wp.uint8)
            self._materials = wp.array(scene.materials, dtype=float)
            self._atlas = wp.array(np.ascontiguousarray(scene.atlas), dtype=wp.uint8)
            self._rays = wp.array(model.ray_table(), dtype=wp.vec3)
            self._rgb = wp.zeros((model.height, model.width, 3), dtype=wp.uint8)
            self._lin = wp.zeros((model.height, model.width, 3), dtype=float)
            self._luma = wp.zeros(1, dtype=float)
            self._gain = wp.ones(1, dtype=float)
            self._mask = wp.zeros((model.height, model.width), dtype=wp.uint8)
            ty_n = -(-model.height // tile)
            tx_n = -(-model.width // tile)
            self._tile_count = wp.zeros((ty_n, tx_n), dtype=wp.int32)
            self._tile_items = wp.zeros((ty_n, tx_n, capacity), dtype=wp.int32)
            self._rects = wp.zeros((1, RECT_FIELDS), dtype=float)
            self._dmin = wp.zeros(1, dtype=float)
            self._tone = wp.array(Illumination().tone_table(), dtype=float)
        self._tone_for = Illumination()
        self._ae = (0.0, 127.5)
        self._n_metered = 1.0
        self.last_visible = 0

    def render(
        self,
        rot: np.ndarray,
        origin: np.ndarray,
        rects: np.ndarray,
        illumination: Illumination | None = None,
        *,
        seed: int = 0,
    ) -> tuple[np.ndarray, np.ndarray]:
        """Render one frame.

        Parameters
        ----------
        rot : ndarray of shape (3, 3)
            World-from-camera rotation (columns: camera x right, y down, z forward in the
            world frame).
        origin : ndarray of shape (3,)
            Optical centre [m]; ``origin[2] > 0`` (above the ground).
        rects : ndarray of shape (N, 16), float32
            Rectangle records for this frame (static objects and pedestrians).
        illumination : Illumination, optional
            Photometric model; None is neutral and noise-free.
        seed : int
            Seeds the sensor noise of this frame.

        Returns
        -------
        rgb : ndarray of shape (H, W, 3), uint8
        mask : ndarray of shape (H, W), uint8
            1 where the visible surface is traversable ground (path or plaza), else 0.
        """
        rgb_dev, mask_dev = self.render_device(rot, origin, rects, illumination, seed=seed)
        return rgb_dev.numpy().copy(), mask_dev.numpy().copy()

    def render_device(
        self,
        rot: np.ndarray,
        origin: np.ndarray,
        rects: np.ndarray,
        illumination: Illumination | None = None,
        *,
        seed: int = 0,
    ) -> tuple[wp.array, wp.array]:
        """As :meth:`render`, returning the device arrays (overwritten by the next call)."""
        rot = np.asarray(rot, np.float64)
        origin = np.asarray(origin, np.float64).reshape(-1)
        if rot.shape != (3, 3) or not np.allclose(rot.T @ rot, np.eye(3), atol=1e-6):
            raise ValueError(f"rot must be a (3, 3) rotation matrix; got {rot!r}")
        _check_origin(origin, self.scene.ground)
        rects = np.ascontiguousarray(rects, dtype=np.float32)
        _check_rects(rects, self.scene.atlas.shape)
        ill = illumination or Illumination()
        if ill != self._tone_for:
            self._tone.assign(ill.tone_table())
            self._tone_for = ill
        counts, items, self.last_visible, dmin = bin_rectangles(
            rects, rot, origin, self.model, self.tile, self.capacity
        )
        s = self.scene
        with wp.ScopedDevice(self.device):
            self._luma.zero_()
            if rects.shape[0] == 0:
                rects = np.zeros((1, RECT_FIELDS), np.float32)
                dmin = np.zeros(1, np.float32)
            if self._rects.shape != rects.shape:
                self._rects = wp.array(rects, dtype=float)
                self._dmin = wp.array(dmin, dtype=float)
            else:
                self._rects.assign(rects)
                self._dmin.assign(dmin)
            self._tile_count.assign(counts)
            self._tile_items.assign(items)
            wp.launch(
                self._k.render_frame,
                dim=(self.model.height, self.model.width),
                inputs=[
                    self._rays,
                    wp.mat33(*rot.astype(np.float32).reshape(-1)),
                    wp.vec3(*origin.astype(np.float32)),
                    float(self.model.pixel_angle),
                    self._ground,
                    self._levels,
                    self._n_levels,
                    wp.vec2(*s.ground.origin_xy),
                    float(s.ground.res_m),
                    self._info,
                    self._materials,
                    self._atlas,
                    self._rects,
                    self._dmin,
                    self.tile,
                    self._tile_count,
                    self._tile_items,
                    wp.vec4(*[float(v) for v in s.sky_region]),
                    float(s.ceiling_z),
                    wp.vec4(*[float(v) for v in s.ceiling_region]),
                    float(s.ceiling_texel_m),
                    wp.vec3(*s._ceiling_mean),
                    wp.vec3(*[float(v) for v in s.haze]),
                    float(s.fog_m),
                    self._lin,
                    self._mask,
                    self._luma,
                ],
            )
            stride = int(self._k.LUMA_STRIDE)
            n_metered = (-(-self.model.height // stride)) * (-(-self.model.width // stride))
            self._n_metered = float(n_metered)
            self._ae = (float(ill.auto_exposure), 255.0 * float(ill.exposure_target))
            wp.launch(
                self._k.exposure_gain,
                dim=1,
                inputs=[self._luma, self._n_metered, self._ae[0], self._ae[1], self._gain],
            )
            wp.launch(
                self._k.expose,
                dim=(self.model.height, self.model.width),
                inputs=[
                    self._lin,
                    self._gain,
                    self._tone,
                    float(ill.noise_sigma),
                    int(seed) & 0x7FFFFFFF,
                    self._rgb,
                ],
            )
        return self._rgb, self._mask

    @property
    def last_exposure_gain(self) -> float:
        """Auto-exposure gain applied to the last frame (1 without auto exposure)."""
        return float(self._gain.numpy()[0])

