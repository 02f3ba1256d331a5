"""Autonomous exploration of the paths (the future work of thesis chapter 8).

Path following replaces the operator on the naturally delimited paths: the robot follows
the path by itself, measures its odometric length, and stops where the path opens into an
open area; the operator then teaches only the open areas (``exanav teach --hybrid``).

The cue (:func:`open_distance`): the path follower's region, seen on the ground, widens
past ``widen_ratio`` times the path's own width. On a path the region is a band bounded on
both sides; where the path meets a plaza the region spans the whole view (an open area
looks like ground that continues sideways; whether its surface is classified as path or
not, the path's band ends there). The rows near the robot see less ground than a path is
wide, so the cue reads the rows that see ``2.5 m`` or more ahead (the nearest row whose
view is wider than the threshold) up to ``max_range_m``; the distance of the nearest wide
row is where the area begins, and the edge's length is the odometric distance travelled
plus that distance.
"""

from __future__ import annotations

import logging
import math
from typing import Any

import numpy as np

from maps.topological import Edge, Node, Step, TopologicalMap
from pipeline.hybrid.navigator import FINAL_FAILURES
from pipeline.navigator import NavigatorOutput
from pipeline.path_following.acquisition import GroundCamera
from robot.types import Command, Pose2D

__all__ = ["Explorer", "open_distance", "path_width"]

_log = logging.getLogger(__name__)


def _row_widths(mask: np.ndarray, camera: GroundCamera, max_range_m: float
                ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Return, per ground row bottom up: near distance, region width, view width, bounded.

    ``bounded``: the region does not touch the image's left or right border in that row.
    """
    m = np.asarray(mask) != 0
    h, w = m.shape
    edges, lateral = camera.rows(w, h)
    rows = np.flatnonzero(m.any(axis=1) & np.isfinite(edges[:-1])
                          & (edges[1:] <= max_range_m))[::-1]
    if rows.size == 0:
        z = np.zeros(0)
        return z, z, z, np.zeros(0, bool)
    first = m[rows].argmax(axis=1)
    last = w - 1 - m[rows, ::-1].argmax(axis=1)
    width = np.abs(lateral[rows, first] - lateral[rows, last])
    view = np.abs(lateral[rows, 0] - lateral[rows, w - 1])
    bounded = (first > 0) & (last < w - 1)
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


def open_distance(mask: np.ndarray, threshold_m: float, camera: GroundCamera | None = None,
                  *, max_range_m: float = 8.0) -> float:
    """Distance ahead [m] where the path region first gets wider than ``threshold_m``.

    Parameters
    ----------
    mask : ndarray of shape (H, W)
        The path follower's region (non-zero = path).
    threshold_m : float
        Ground width [m] beyond which the region is an open area, not a path (> 0).
    camera : GroundCamera, optional
        The camera's mounting (default: the ExaBot's).
    max_range_m : float
        Rows seeing beyond this are not read [m].

    Returns
    -------
    float
        ``inf`` when no row within range is wider (a path continues as far as seen).
    """
    if not threshold_m > 0:
        raise ValueError(f"threshold_m={threshold_m} must be > 0")
    near, width, view, _ = _row_widths(mask, camera or GroundCamera(), max_range_m)
    wide = (width > threshold_m) & (view > threshold_m)
    return float(near[np.argmax(wide)]) if wide.any() else math.inf


class Explorer:
    """Follow a path by itself to where it opens into an open area; record the edge.

    Parameters
    ----------
    path_navigator : PathNavigator
        Drives the path; its ``last_result.mask`` is read for the cue and its ``ground``
        is the camera mounting.
    source, target : str
        Names of the open areas the path leaves and reaches (the same name for a loop).
    edge : str
        The edge's name.
    widen_ratio : float
        The area begins where the region is this many times wider than the path (> 1).
    default_width_m : float
        The path's width [m] until it has been measured (the first frames).
    confirm_frames : int
        The cue must hold this many consecutive frames (>= 1).
    max_range_m : float
        Rows seeing beyond this are not read [m].

    Notes
    -----
    Statuses: the path navigator's while following, ``arriving`` once the open area is in
    sight (the robot follows on to where it begins), ``done`` at that point (final),
    ``failed`` when path following failed (final). :meth:`result` returns the map: the
    edge, its two nodes (not taught) and a route of that one edge.
    """

    def __init__(
        self,
        path_navigator: Any,
        *,
        source: str = "start",
        target: str = "end",
        edge: str = "path-1",
        widen_ratio: float = 1.6,
        default_width_m: float = 2.0,
        confirm_frames: int = 3,
        max_range_m: float = 8.0,
    ) -> None:
        if not widen_ratio > 1:
            raise ValueError(f"widen_ratio={widen_ratio} must be > 1")
        if not default_width_m > 0:
            raise ValueError(f"default_width_m={default_width_m} must be > 0")
        if int(confirm_frames) != confirm_frames or confirm_frames < 1:
            raise ValueError(f"confirm_frames={confirm_frames!r} must be an integer >= 1")
        self.nav = path_navigator
        self.source, self.target, self.edge = source, target, edge
        self.widen_ratio = float(widen_ratio)
        self.confirm_frames = int(confirm_frames)
        self.max_range_m = float(max_range_m)
        self.distance_m = 0.0
        self.length_m: float | None = None
        self.phase = "follow"
        self._widths: list[float] = []
        self._default_width = float(default_width_m)
        self._estimates: list[float] = []
        self._last: Pose2D | None = None
        self.failure: str | None = None

    @property
    def width_m(self) -> float:
        """The path's width measured so far [m] (the default before any band was seen)."""
        return float(np.median(self._widths)) if self._widths else self._default_width

    def step(self, frame: np.ndarray, odometry: Pose2D) -> NavigatorOutput:
        """Follow the path for one frame, watching for the open area."""
        if odometry is None:
            raise ValueError("odometry is None; exploring measures the path by odometry")
        if self.phase in ("done", "failed"):
            return NavigatorOutput(Command.stop(), self.phase, {}, self._info())
        if self._last is not None:
            self.distance_m += math.hypot(odometry.x - self._last.x, odometry.y - self._last.y)
        self._last = odometry
        if self.length_m is not None and self.distance_m >= self.length_m:
            self.phase = "done"
            _log.info("explore: edge %s ends after %.2f m", self.edge, self.length_m)
            return NavigatorOutput(Command.stop(), "done", {}, self._info())
        out = self.nav.step(frame, odometry)
        if out.status in FINAL_FAILURES:
            self.phase = "failed"
            self.failure = (f"path following failed after {self.distance_m:.2f} m: "
                            f"{out.info.get('failure', out.status)}")
            return NavigatorOutput(Command.stop(), "failed", out.timings_ms, self._info())
        result = getattr(self.nav, "last_result", None)
        if out.status == "ok" and result is not None and self.length_m is None:
            self._watch(result.mask)
        status = "arriving" if self.length_m is not None else out.status
        return NavigatorOutput(out.command, status, out.timings_ms,
                               {**self._info(), "inner": out.info})

    def _watch(self, mask: np.ndarray) -> None:
        ground = self.nav.ground
        d = open_distance(mask, self.widen_ratio * self.width_m, ground,
                          max_range_m=self.max_range_m)
        if math.isfinite(d):
            self._estimates.append(self.distance_m + d)
            if len(self._estimates) >= self.confirm_frames:
                self.length_m = float(np.median(self._estimates[-self.confirm_frames:]))
                _log.info("explore: open area %.2f m ahead; edge %.2f m", d, self.length_m)
            return
        self._estimates.clear()
        w = path_width(mask, ground)
        if w is not None:
            self._widths.append(w)

    def _info(self) -> dict[str, Any]:
        info: dict[str, Any] = {"phase": self.phase, "distance_m": self.distance_m,
                                "path_width_m": self.width_m}
        if self.length_m is not None:
            info["edge_length_m"] = self.length_m
        if self.failure:
            info["failure"] = self.failure
        return info

    def result(self, name: str, scheme: str = "star-brief") -> TopologicalMap:
        """Return the explored map: the edge and its two (untaught) open areas."""
        if self.length_m is None:
            raise ValueError(f"no open area was reached after {self.distance_m:.2f} m of path; "
                             "explore longer (--max-time) or check the path is visible")
        nodes = {self.source: Node(self.source), self.target: Node(self.target)}
        edges = {self.edge: Edge(self.edge, self.source, self.target, self.length_m,
                                 "explored")}
        return TopologicalMap(name, scheme, nodes, edges, [Step("edge", self.edge)])
