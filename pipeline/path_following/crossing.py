"""Crossing a band of another surface that lies across the path (a crossing or joining path).

The chapter-4 follower learns its path from the ground just ahead of the robot (the ROI,
4.6.2) and has no notion of which path it was on. Where another path crosses or joins
it, a band of another surface lies across the path with the path's own surface beyond.
The follower's region ends at the band, its middle points run to whichever side reaches
farther, and once the ROI is on the band the path model is the band's: the robot turns
onto the other path. (On the campus world's north path, the gravel cross path's end
turned the robot south by 100 degrees within 2 m.)

The cue is the colour of the ground along the robot's axis. Each frame, the pixels that
see the ground within ``half_width_m`` of the axis are binned by their distance ahead
(``step_m`` bins from ``near_m`` to ``far_m``, by the camera's mounting:
:class:`~exanav.pipeline.path_following.acquisition.GroundCamera`) and each bin's median
colour is reduced to its chromaticity ``(R, G) / (R + G + B)``. Chromaticity, not
brightness: a shadow lying across the path darkens its surface but changes its colour
little, and needs no crossing. A bin *matches* the path when its chromaticity lies within
``max_chroma`` of the path's own: the median of the nearest bins over the last
``memory_frames`` frames followed.

A crossing is in view when the near bins match, a run of at least ``min_gap_m`` of bins
that do not match begins within ``trigger_m`` ahead, and at least ``min_beyond_m`` of
matching bins lie beyond it: the path goes on past the band. It is looked for only on a
straight stretch, while the headings of those frames lie within ``max_turn_deg`` of their
median: in a bend the axis leaves the path, and past the grass inside a bend lies the
path's own far side. The navigator then holds
the odometric heading it had (the median over the last frames followed) until it has
driven to the band's far edge plus ``margin_m`` (at most ``max_hold_m``), and follows
again. A band with no path beyond it (the path's end, a plaza of another surface, a
pedestrian in front) is not a crossing: the follower goes on as the thesis has it.

Only what a real robot has is used: the frames, the odometric pose and the camera's
mounting.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass

import numpy as np

from exanav.pipeline.path_following.acquisition import GroundCamera
from exanav.robot.types import Command, Pose2D

__all__ = ["CROSSING", "CrossingConfig", "CrossingHold", "ground_bins", "surface_chroma"]


@dataclass(frozen=True)
class CrossingConfig:
    """Settings of :class:`CrossingHold` (distances ahead of the robot's centre [m]).

    ``max_chroma`` was chosen on the plaza world's path alone, the campus world held out;
    the geometry (bins, trigger, gap, beyond) was set looking at the campus north path's
    junction and is not cross-validated (docs/FOLLOW.md).
    """

    near_m: float = 0.6
    far_m: float = 6.0
    step_m: float = 0.25
    half_width_m: float = 0.4
    max_chroma: float = 0.07
    memory_frames: int = 10
    trigger_m: float = 2.0
    min_gap_m: float = 0.5
    min_beyond_m: float = 1.0
    margin_m: float = 0.3
    max_hold_m: float = 4.0
    heading_gain: float = 1.0
    max_turn_deg: float = 10.0

    def __post_init__(self) -> None:
        for name in ("near_m", "far_m", "step_m", "half_width_m", "max_chroma", "trigger_m",
                     "min_gap_m", "min_beyond_m", "max_hold_m", "heading_gain", "max_turn_deg"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0):
                raise ValueError(f"CrossingConfig.{name}={value!r} must be a finite number > 0")
        if not (math.isfinite(self.margin_m) and self.margin_m >= 0):
            raise ValueError(f"CrossingConfig.margin_m={self.margin_m!r} must be >= 0 [m]")
        if not self.near_m + self.step_m <= self.trigger_m < self.far_m:
            raise ValueError(
                f"CrossingConfig: need near_m + step_m <= trigger_m < far_m; got near_m="
                f"{self.near_m}, step_m={self.step_m}, trigger_m={self.trigger_m}, "
                f"far_m={self.far_m}"
            )
        if isinstance(self.memory_frames, bool) or int(self.memory_frames) != self.memory_frames \
                or self.memory_frames < 1:
            raise ValueError(f"CrossingConfig.memory_frames={self.memory_frames!r} must be an "
                             "integer >= 1")


#: The crossing hold's settings by default.
CROSSING = CrossingConfig()


def ground_bins(camera: GroundCamera, width: int, height: int,
                config: CrossingConfig) -> list[np.ndarray]:
    """Flat pixel indices of each ground bin along the robot's axis.

    Returns
    -------
    list of ndarray of int64
        Bin ``k`` holds the pixels whose centre sees the ground between
        ``near_m + k step_m`` and ``near_m + (k + 1) step_m`` ahead and within
        ``half_width_m`` of the axis (empty for bins the frame does not see).
    """
    edges, lateral = camera.rows(width, height)
    with np.errstate(invalid="ignore"):
        centre = 0.5 * (edges[:-1] + edges[1:])
    n = round((config.far_m - config.near_m) / config.step_m)
    bins = []
    for k in range(n):
        lo = config.near_m + k * config.step_m
        rows = np.flatnonzero((centre >= lo) & (centre < lo + config.step_m))
        near_axis = np.abs(lateral[rows]) < config.half_width_m
        r, c = np.nonzero(near_axis)
        bins.append((rows[r] * width + c).astype(np.int64))
    return bins


def surface_chroma(frame: np.ndarray, bins: list[np.ndarray]) -> np.ndarray:
    """Median chromaticity ``(R, G) / (R + G + B)`` of each bin of an RGB frame.

    Returns
    -------
    ndarray of shape (len(bins), 2), float64
        NaN for an empty bin or a black one.

    Notes
    -----
    Each channel's median comes from the bin's 256-level histogram (the mean of the two
    middle values for an even count, as :func:`numpy.median` gives): one pass over the
    pixels for every bin, which runs on every frame the robot follows a path.
    """
    sizes = np.array([idx.size for idx in bins], dtype=np.int64)
    out = np.full((len(bins), 2), np.nan)
    if not sizes.any():
        return out
    flat = 3 * np.concatenate(bins)  # a channel's values, taken from the flat frame
    which = np.repeat(np.arange(len(bins)), sizes) * 256
    lower, upper = (sizes - 1) // 2, sizes // 2
    median = np.empty((len(bins), 3))
    values = np.ascontiguousarray(frame).reshape(-1)
    for c in range(3):
        cum = np.bincount(which + np.take(values, flat + c), minlength=256 * len(bins))
        cum = np.cumsum(cum.reshape(len(bins), 256), axis=1)
        low = np.argmax(cum > lower[:, None], axis=1)
        high = np.argmax(cum > upper[:, None], axis=1)
        median[:, c] = 0.5 * (low + high)
    total = median.sum(axis=1)
    ok = (sizes > 0) & (total > 0)
    out[ok] = median[ok, :2] / total[ok, None]
    return out


class CrossingHold:
    """Hold the path's heading across a band of another surface (see the module notes).

    Parameters
    ----------
    camera : GroundCamera
        The camera's mounting.
    config : CrossingConfig, optional
    max_w : float
        The largest turn rate the hold commands [rad/s].
    """

    def __init__(self, camera: GroundCamera, config: CrossingConfig | None = None, *,
                 max_w: float = 1.5) -> None:
        self.camera = camera
        self.config = CrossingConfig() if config is None else config
        self.max_w = float(max_w)
        self._bins: dict[tuple[int, int], list[np.ndarray]] = {}
        self.reset()

    def reset(self) -> None:
        """Forget the path's colour, headings and any hold (a new run or edge)."""
        m = self.config.memory_frames
        self._colour: deque[np.ndarray] = deque(maxlen=m)
        self._headings: deque[float] = deque(maxlen=m)
        self._speeds: deque[float] = deque(maxlen=m)
        self._last: Pose2D | None = None
        self._travelled = 0.0
        self._hold: tuple[float, float] | None = None  # (heading [rad], until [m])
        self.crossings = 0

    @property
    def remaining_m(self) -> float | None:
        """How much farther the hold drives [m]; None when not holding."""
        if self._hold is None:
            return None
        return max(self._hold[1] - self._travelled, 0.0)

    def step(self, frame: np.ndarray, odometry: Pose2D | None,
             command: Command | None) -> Command | None:
        """Return the hold's command for this frame, or None to let the law steer.

        ``command`` is the law's command (None: the follower found no path); it teaches
        the hold the path's colour, heading and speed while no crossing is in view.
        """
        if odometry is None:
            self.reset()
            return None
        if self._last is not None:
            self._travelled += math.hypot(odometry.x - self._last.x, odometry.y - self._last.y)
        self._last = odometry
        if self._hold is not None:
            heading, until = self._hold
            if self._travelled < until:
                return self._steer(heading, odometry.theta)
            self._hold = None
        if command is None:
            return None
        chroma = surface_chroma(frame, self._frame_bins(frame))
        gap = self.crossing_ahead(chroma)
        if gap is not None:
            heading = _median_angle(self._headings)
            hold_m = min(gap + self.config.margin_m, self.config.max_hold_m)
            self._hold = (heading, self._travelled + hold_m)
            self.crossings += 1
            return self._steer(heading, odometry.theta)
        self.learn(chroma, odometry.theta, command.v)
        return None

    def learn(self, chroma: np.ndarray, heading: float, speed: float) -> None:
        """Take a frame followed on the path: its nearest bins' colour, heading and speed.

        ``chroma`` is the frame's :func:`surface_chroma`; a frame whose nearest bins see
        no ground is left out.
        """
        near = chroma[: self._near_bins()]
        near = near[np.all(np.isfinite(near), axis=1)]
        if near.size:
            self._colour.append(np.median(near, axis=0))
            self._headings.append(heading)
            self._speeds.append(speed)

    def crossing_ahead(self, chroma: np.ndarray) -> float | None:
        """Return the distance to a crossing band's far edge [m]; None when none is in view.

        ``chroma`` is the frame's :func:`surface_chroma`. Bins are read outwards:
        matching bins, then a band of at least ``min_gap_m`` of bins that do not match
        (empty bins neither end nor extend it) beginning within ``trigger_m``, then
        ``min_beyond_m`` of matching bins. Nothing is in view before ``memory_frames``
        frames were learnt, nor while those frames' headings spread by more than
        ``max_turn_deg`` about their median: in a bend the axis leaves the path, and past
        the grass inside a bend lies the path's own far side.
        """
        if len(self._colour) < self.config.memory_frames:
            return None
        if not self._straight():
            return None
        return self._gap(chroma)

    # ------------------------------------------------------------------ internals
    def _straight(self) -> bool:
        """Return True when the headings learnt lie within ``max_turn_deg`` of their median."""
        median = _median_angle(self._headings)
        limit = math.radians(self.config.max_turn_deg)
        return all(abs(math.remainder(h - median, math.tau)) <= limit for h in self._headings)

    def _frame_bins(self, frame: np.ndarray) -> list[np.ndarray]:
        h, w = frame.shape[:2]
        if (w, h) not in self._bins:
            self._bins[(w, h)] = ground_bins(self.camera, w, h, self.config)
        return self._bins[(w, h)]

    def _near_bins(self) -> int:
        """Bins nearer than the nearest a crossing may begin at: the path under the robot."""
        cfg = self.config
        return max(1, round(cfg.min_gap_m / cfg.step_m))

    def _gap(self, chroma: np.ndarray) -> float | None:
        cfg = self.config
        colour = np.median(np.asarray(self._colour), axis=0)
        dist = np.hypot(*(chroma - colour).T)
        seen = np.isfinite(dist)
        match = seen & (dist <= cfg.max_chroma)
        n_near = self._near_bins()
        if not match[:n_near].all():
            return None
        k, n = n_near, dist.size
        while k < n and (match[k] or not seen[k]):
            k += 1
        begin = cfg.near_m + k * cfg.step_m
        if begin > cfg.trigger_m:
            return None
        end = k
        while end < n and not match[end]:
            end += 1
        beyond = end
        while beyond < n and (match[beyond] or not seen[beyond]):
            beyond += 1
        gap_m = (end - k) * cfg.step_m
        beyond_m = int(match[end:beyond].sum()) * cfg.step_m
        if gap_m < cfg.min_gap_m or beyond_m < cfg.min_beyond_m:
            return None
        return cfg.near_m + end * cfg.step_m

    def _steer(self, heading: float, theta: float) -> Command:
        error = math.remainder(heading - theta, math.tau)
        w = float(np.clip(self.config.heading_gain * error, -self.max_w, self.max_w))
        v = float(np.median(self._speeds)) if self._speeds else 0.0
        return Command(v, w)


def _median_angle(angles: deque[float]) -> float:
    """Return the median of headings near each other, unwrapped about the latest [rad]."""
    ref = angles[-1]
    return ref + float(np.median([math.remainder(a - ref, math.tau) for a in angles]))
