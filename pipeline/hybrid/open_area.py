"""Where a path opens into an open area, read from the path follower's region.

On a path, the follower's region seen on the ground is a band bounded on both sides; where
the path meets a plaza the region widens past the path's own width, over the depth of the
plaza (whether its surface is classified as path or not, the band ends there). A bend
also widens the region, the path crossing the view, but only over about the path's width
in depth; a plaza's widening runs on for metres. So the cue is: the nearest ground row,
seen from the robot outwards, from which the region is wider than ``widen_ratio`` times
the path's width over at least ``depth_m`` of contiguous rows. The rows nearest the robot
see less ground than a path is wide and cannot tell; they do not count (a row must see
more ground than the threshold). The path's width is the median width of the band between
2.5 and 6 m ahead while no open area is in view.

:func:`open_distance` reads one mask; :class:`OpenAreaCue` follows it over frames (it must
hold for ``confirm_frames`` consecutive frames) and turns it into the odometric distance
at which the area begins. The explorer stops there; the hybrid navigator uses it to end an
edge at the area when the odometric length alone would end it short or long.
"""

from __future__ import annotations

import math
from functools import lru_cache

import numpy as np

from exanav.pipeline.path_following.acquisition import GroundCamera

__all__ = ["OpenAreaCue", "band_end_m", "open_distance", "path_width"]


@lru_cache(maxsize=8)
def _ground(camera: GroundCamera, width: int, height: int) -> tuple[np.ndarray, np.ndarray]:
    """Return the camera's row distances and lateral offsets, once per frame size (read-only)."""
    edges, lateral = camera.rows(width, height)
    edges.flags.writeable = False
    lateral.flags.writeable = False
    return edges, lateral


def _row_widths(mask: np.ndarray, camera: GroundCamera, max_range_m: float
                ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Return, per ground row bottom up: near distance, region width, view width, bounded.

    Rows without any region pixel have width 0. ``bounded``: the region does not touch
    the image's left or right border in that row.
    """
    m = np.asarray(mask) != 0
    if m.ndim != 2 or min(m.shape) < 2:
        raise ValueError(f"mask has shape {m.shape}; pass an (H, W) path mask, H, W >= 2")
    h, w = m.shape
    edges, lateral = _ground(camera, w, h)
    rows = np.flatnonzero(np.isfinite(edges[:-1]) & (edges[1:] <= max_range_m))[::-1]
    if rows.size == 0:
        z = np.zeros(0)
        return z, z, z, np.zeros(0, bool)
    on = m[rows]
    any_on = on.any(axis=1)
    first = on.argmax(axis=1)
    last = w - 1 - on[:, ::-1].argmax(axis=1)
    width = np.where(any_on, np.abs(lateral[rows, first] - lateral[rows, last]), 0.0)
    view = np.abs(lateral[rows, 0] - lateral[rows, w - 1])
    bounded = any_on & (first > 0) & (last < w - 1)
    return edges[rows + 1], width, view, bounded


def path_width(mask: np.ndarray, camera: GroundCamera | None = None, *,
               near_m: float = 2.5, far_m: float = 6.0) -> float | None:
    """Median ground width [m] of the path band between ``near_m`` and ``far_m`` ahead.

    Only rows whose region is bounded inside the image on both sides count; None when
    there are none (no band in view).
    """
    near, width, _, bounded = _row_widths(mask, camera or GroundCamera(), far_m)
    keep = bounded & (near >= near_m)
    return float(np.median(width[keep])) if keep.any() else None


def band_end_m(mask: np.ndarray, camera: GroundCamera | None = None, *,
               max_range_m: float = 12.0) -> float:
    """Distance ahead [m] to where the region's band under the robot ends.

    The band is the run of ground rows holding region pixels that starts at the nearest
    row; it ends at the first row without any. ``inf`` when the band runs on to
    ``max_range_m`` (or the horizon), or when the nearest row holds no region pixel.
    Bends end a band inside the view too, so this reads where a path ends only once the
    path is known to end (the explorer's turn back).
    """
    near, width, _, _ = _row_widths(mask, camera or GroundCamera(), max_range_m)
    return _band_end(near, width)


def _band_end(near: np.ndarray, width: np.ndarray) -> float:
    """:func:`band_end_m` from the rows of :func:`_row_widths`."""
    on = width > 0
    if not on.size or not on[0] or on.all():
        return math.inf
    return float(near[int(np.argmax(~on))])


def open_distance(mask: np.ndarray, threshold_m: float, camera: GroundCamera | None = None,
                  *, depth_m: float = 3.0, max_range_m: float = 12.0) -> float:
    """Distance ahead [m] from which the path region stays wider than ``threshold_m``.

    Parameters
    ----------
    mask : ndarray of shape (H, W)
        The path follower's region (non-zero = path).
    threshold_m : float
        Ground width [m] beyond which a row is open area, not path (> 0).
    camera : GroundCamera, optional
        The camera's mounting (default: the ExaBot's).
    depth_m : float
        The wide rows must run on, contiguously, over this much ground [m] (> 0); a run
        that reaches ``max_range_m`` counts when it is at least half that deep.
    max_range_m : float
        Rows seeing beyond this are not read [m].

    Returns
    -------
    float
        The near edge of the first such run; ``inf`` when there is none.
    """
    rows = _row_widths(mask, camera or GroundCamera(), max_range_m)
    return _open_run(rows, threshold_m, depth_m)[0]


def _open_run(rows: tuple[np.ndarray, ...], threshold_m: float, depth_m: float
              ) -> tuple[float, float]:
    """Return :func:`open_distance` and the nearest row that can tell [m] (both inf if none).

    ``rows`` are :func:`_row_widths`'s, read once per frame.
    """
    if not threshold_m > 0:
        raise ValueError(f"threshold_m={threshold_m} must be > 0")
    if not depth_m > 0:
        raise ValueError(f"depth_m={depth_m} must be > 0")
    near, width, view, _ = rows
    usable = view > threshold_m
    if not usable.any():
        return math.inf, math.inf
    first = float(near[np.argmax(usable)])
    wide = (width > threshold_m) & usable
    start = None
    for k in range(len(near)):
        if not usable[k]:
            continue
        if wide[k]:
            start = k if start is None else start
            if near[k] - near[start] >= depth_m:
                return float(near[start]), first
        elif start is not None:
            start = None
    if start is not None and near[-1] - near[start] >= depth_m / 2:
        return float(near[start]), first
    return math.inf, first


class OpenAreaCue:
    """The open area ahead, followed over frames as an odometric distance.

    Parameters
    ----------
    camera : GroundCamera
        The camera's mounting.
    widen_ratio : float
        A row is open area when the region is this many times wider than the path (> 1).
    default_width_m : float
        The path's width [m] until it has been measured.
    confirm_frames : int
        The cue must hold this many consecutive frames (>= 1).
    depth_m, max_range_m : float
        As :func:`open_distance`.

    Notes
    -----
    :meth:`update` takes each frame's region and the odometric distance travelled so far;
    once confirmed, :attr:`estimate_m` is the median of the last 9 estimates (travelled
    plus distance ahead), refined while the area is in view, and kept once it is within
    the nearest readable row or a frame sees the area start at that row. An area seen
    from the nearest readable row before any estimate starts where the robot is.
    """

    def __init__(self, camera: GroundCamera, *, widen_ratio: float = 1.6,
                 default_width_m: float = 2.0, confirm_frames: int = 3, depth_m: float = 3.0,
                 max_range_m: float = 12.0) -> None:
        if not widen_ratio > 1:
            raise ValueError(f"widen_ratio={widen_ratio} must be > 1")
        if not default_width_m > 0:
            raise ValueError(f"default_width_m={default_width_m} must be > 0")
        if int(confirm_frames) != confirm_frames or confirm_frames < 1:
            raise ValueError(f"confirm_frames={confirm_frames!r} must be an integer >= 1")
        self.camera = camera
        self.widen_ratio = float(widen_ratio)
        self.confirm_frames = int(confirm_frames)
        self.median_frames = max(9, self.confirm_frames)
        self.depth_m = float(depth_m)
        self.max_range_m = float(max_range_m)
        self._default = float(default_width_m)
        self._widths: list[float] = []
        self._run: list[float] = []
        self.estimate_m: float | None = None
        #: :func:`band_end_m` of the last frame :meth:`update` read
        self.band_end_m = math.inf

    @property
    def width_m(self) -> float:
        """The path's width measured so far [m] (the default before any band was seen)."""
        return float(np.median(self._widths[-200:])) if self._widths else self._default

    def update(self, mask: np.ndarray, travelled_m: float) -> float | None:
        """Read one frame's region; return the confirmed estimate [m] (None until then).

        Once the estimated start is no farther than the nearest row that can tell (the
        robot is within about 2.5 m of it), or a frame sees the area start at that row, a
        frame only says the area is no farther: the estimate is kept.
        """
        rows = _row_widths(mask, self.camera, self.max_range_m)
        self.band_end_m = _band_end(rows[0], rows[1])
        d, first = _open_run(rows, self.widen_ratio * self.width_m, self.depth_m)
        if self.estimate_m is not None and travelled_m + first >= self.estimate_m:
            # the area's start is nearer than the nearest row that can tell: no frame can
            # place it again (one that turned, the robot swerving at the area's edge, sees
            # the edge farther along its own view)
            return self.estimate_m
        if math.isfinite(d):
            at_first_row = d <= first + 0.05
            if at_first_row and self.estimate_m is not None:
                return self.estimate_m
            # An area seen from the nearest row that can tell, before any estimate, was not
            # seen coming: the region did not widen ahead, it filled the view once the
            # follower's model took the area's surface for path, which it does only with
            # the robot at it. The area starts here, not a row's distance ahead.
            self._run.append(travelled_m if at_first_row else travelled_m + d)
            if len(self._run) >= self.confirm_frames:
                # a median over the last few frames: one or two frames that misread the
                # area's edge (seen as farther) must not move the end, which is kept
                # once the robot is too near to read it again
                self.estimate_m = float(np.median(self._run[-self.median_frames:]))
            return self.estimate_m
        if self.estimate_m is not None:
            return self.estimate_m  # a frame that misses a confirmed area says nothing new
        self._run.clear()
        if self.estimate_m is None:
            w = path_width(mask, self.camera)
            if w is not None:
                self._widths.append(w)
        return self.estimate_m
