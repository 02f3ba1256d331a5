"""Autonomous exploration of the paths (the future work of thesis chapter 8).

Path following replaces the operator on the naturally delimited paths: the robot follows
the path by itself, measures its odometric length, and stops where the path opens into an
open area; the operator then teaches only the open areas (``exanav teach --hybrid``).

The cue is :class:`~exanav.pipeline.hybrid.open_area.OpenAreaCue`: the path follower's region,
seen on the ground, widens past ``widen_ratio`` times the path's own width over metres of
depth. The edge's length is the odometric distance travelled plus the distance ahead to
where the area begins; the robot follows on to that point and stops. A path can also just
end, into ground the follower does not take for path: when the follower loses the path
(``no_path``, or its acquisition scan starts) after ``min_edge_m`` of following, the edge
ends there, at the odometric distance of the first frame without a path. And a path
that ends where the follower still takes the ground under the robot for path makes it
turn back on itself: once the odometric heading has turned by more than ``turn_back_deg``
within ``turn_back_m`` of travel (a bend of a path turns far less: the plaza's hairpin, of
2.5 m radius, turns 46 degrees in 2 m) and the robot has followed on for ``confirm_m``
without facing the old way again, the edge ends where that turn began. (A follower that
turns at a shadow across the path and comes back to it has made a detour; its length
stays in the edge's odometric length.) A follower that swerves where its path ends begins
the turn while it still sees the path's last metres ahead: the edge ends where the band of
path seen from the turn's first pose ends.
"""

from __future__ import annotations

import logging
import math
from typing import Any

import numpy as np

from exanav.maps.topological import Edge, Node, Step, TopologicalMap
from exanav.pipeline.hybrid.navigator import FINAL_FAILURES
from exanav.pipeline.hybrid.open_area import OpenAreaCue
from exanav.pipeline.navigator import NavigatorOutput
from exanav.robot.types import Command, Pose2D

__all__ = ["Explorer"]

_log = logging.getLogger(__name__)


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
    widen_ratio, default_width_m, confirm_frames, max_range_m
        Of the :class:`~exanav.pipeline.hybrid.open_area.OpenAreaCue`.
    min_edge_m : float
        Losing the path before this much following is not an end [m] (the start).
    turn_back_deg, turn_back_m : float
        Turning by more than ``turn_back_deg`` within ``turn_back_m`` of travel, while
        following, is turning back where the path ended [deg, m].
    confirm_m : float
        A turn back counts once the robot has followed on this far without facing the
        old way again [m]; the edge ends where the turn began, plus the band of path seen
        ahead from there.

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
        max_range_m: float = 12.0,
        min_edge_m: float = 2.0,
        turn_back_deg: float = 100.0,
        turn_back_m: float = 2.0,
        confirm_m: float = 3.0,
    ) -> None:
        if not (math.isfinite(min_edge_m) and min_edge_m >= 0):
            raise ValueError(f"min_edge_m={min_edge_m!r} must be >= 0 metres")
        if not (math.isfinite(turn_back_deg) and 0 < turn_back_deg <= 180):
            raise ValueError(f"turn_back_deg={turn_back_deg!r} must be in (0, 180] degrees")
        if not (math.isfinite(turn_back_m) and turn_back_m > 0):
            raise ValueError(f"turn_back_m={turn_back_m!r} must be > 0 metres")
        if not (math.isfinite(confirm_m) and confirm_m >= 0):
            raise ValueError(f"confirm_m={confirm_m!r} must be >= 0 metres")
        self.min_edge_m = float(min_edge_m)
        self.turn_back_rad = math.radians(turn_back_deg)
        self.turn_back_m = float(turn_back_m)
        self.confirm_m = float(confirm_m)
        # (distance, heading, band end ahead) of each frame while following
        self._headings: list[tuple[float, float, float]] = []
        # the path's end, the heading before the turn, the distance the turn was seen at
        self._turn: tuple[float, float, float] | None = None
        self._ended_m: float | None = None
        self.nav = path_navigator
        self.source, self.target, self.edge = source, target, edge
        self.cue = OpenAreaCue(path_navigator.ground, widen_ratio=widen_ratio,
                               default_width_m=default_width_m, confirm_frames=confirm_frames,
                               max_range_m=max_range_m)
        self.distance_m = 0.0
        self.phase = "follow"
        self._last: Pose2D | None = None
        self.failure: str | None = None

    @property
    def width_m(self) -> float:
        """The path's width measured so far [m] (the default before any band was seen)."""
        return self.cue.width_m

    @property
    def length_m(self) -> float | None:
        """The edge's length [m] once the open area is in sight (refined as it nears)."""
        return self._ended_m if self._ended_m is not None else self.cue.estimate_m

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
        if out.status in ("no_path", "acquiring") and self.distance_m >= self.min_edge_m:
            self._ended_m = self.distance_m  # the path ended here, into what is not path
            self.phase = "done"
            _log.info("explore: path %s lost after %.2f m: it ends there", self.edge,
                      self.distance_m)
            return NavigatorOutput(Command.stop(), "done", out.timings_ms, self._info())
        result = getattr(self.nav, "last_result", None)
        seen = out.status == "ok" and result is not None
        if seen:
            self.cue.update(result.mask, self.distance_m)
        if out.status == "ok" and self.distance_m >= self.min_edge_m:
            # the band of path ahead, read by the cue from the same rows
            ended = self._turned_back(odometry.theta,
                                      self.cue.band_end_m if seen else math.inf)
            if ended is not None:
                self._ended_m = ended
                self.phase = "done"
                _log.info("explore: turned back on path %s after %.2f m: it ends there",
                          self.edge, ended)
                return NavigatorOutput(Command.stop(), "done", out.timings_ms, self._info())
        status = "arriving" if self.length_m is not None else out.status
        return NavigatorOutput(out.command, status, out.timings_ms,
                               {**self._info(), "inner": out.info})

    def _turned_back(self, theta: float, ahead_m: float) -> float | None:
        """Where the path of a confirmed turn back ends [m]; None while there is none (yet).

        The heading is unwrapped along the way, so a turn is the net rotation over the
        last ``turn_back_m`` of travel, not an angle folded into (-180, 180]. A turn back
        is confirmed once the robot has followed on for ``confirm_m`` without turning
        forward again: a follower that turned at a shadow across the path and comes back
        to it has made a detour, not found the path's end. The path ends where the turn
        began plus ``ahead_m`` of that frame (the band of path it saw ahead), when finite.
        """
        if self._headings:
            last = self._headings[-1][1]
            theta = last + math.remainder(theta - last, math.tau)
        self._headings.append((self.distance_m, theta, ahead_m))
        while self.distance_m - self._headings[0][0] > self.turn_back_m:
            self._headings.pop(0)
        if self._turn is not None:
            ended, before, seen_at = self._turn
            if abs(math.remainder(theta - before, math.tau)) < 0.5 * math.pi:
                # facing the old way again (either way round): a detour; the turn
                # forward is not a new turn back, so the window starts afresh
                self._turn = None
                self._headings = [(self.distance_m, theta, ahead_m)]
                return None
            return ended if self.distance_m - seen_at >= self.confirm_m else None
        start = self._headings[0][1]
        if abs(theta - start) <= self.turn_back_rad:
            return None
        # the turn began at the last heading still within a tenth of the limit of the
        # window's first: the robot drove straight up to there
        began, seen = self._headings[0][0], self._headings[0][2]
        for d, h, a in self._headings:
            if abs(h - start) <= 0.1 * self.turn_back_rad:
                began, seen = d, a
        end = began + seen if math.isfinite(seen) else began
        self._turn = (end, start, self.distance_m)
        return None

    def _info(self) -> dict[str, Any]:
        info: dict[str, Any] = {"phase": self.phase, "distance_m": self.distance_m,
                                "path_width_m": self.width_m}
        if self.length_m is not None:
            info["edge_length_m"] = self.length_m
        if self.failure:
            info["failure"] = self.failure
        return info

    def result(self, name: str, scheme: str = "star-brief",
               base: TopologicalMap | None = None) -> TopologicalMap:
        """Return the explored map: the edge and its two (untaught) open areas.

        With ``base`` (an explored map whose walk ends at this edge's ``source``), the
        edge is added to it: the route crosses ``source`` (untaught) and follows the new
        edge, so one map holds every path explored, in the order they were driven.

        Raises
        ------
        ValueError
            If no open area was reached, or ``base`` already has an edge of this name,
            uses another feature scheme or its walk ends elsewhere.
        """
        if self.length_m is None:
            raise ValueError(f"no open area was reached after {self.distance_m:.2f} m of path; "
                             "explore longer (--max-time) or check the path is visible")
        edge = Edge(self.edge, self.source, self.target, self.length_m, "explored")
        if base is None:
            nodes = {self.source: Node(self.source), self.target: Node(self.target)}
            return TopologicalMap(name, scheme, nodes, {self.edge: edge},
                                  [Step("edge", self.edge)])
        if self.edge in base.edges:
            raise ValueError(f"map {base.name!r} already has an edge {self.edge!r}; name the "
                             "new path otherwise (--edge)")
        if base.scheme != scheme:
            raise ValueError(f"map {base.name!r} uses features {base.scheme!r}, not {scheme!r}")
        if base.end != self.source:
            raise ValueError(f"map {base.name!r}'s walk ends at open area {base.end!r}, not "
                             f"{self.source!r}: explore a path leaving {base.end!r} "
                             f"(--from {base.end}) or start another map")
        nodes = dict(base.nodes)
        nodes.setdefault(self.target, Node(self.target))
        return TopologicalMap(name, scheme, nodes, {**base.edges, self.edge: edge},
                              [*base.route, Step("node", self.source), Step("edge", self.edge)],
                              image_size=base.image_size)
