"""The hybrid navigator of thesis chapter 7: a topological route replayed primitive by primitive.

The route is a walk through a :class:`~exanav.maps.topological.TopologicalMap`. At a node (an open
area) the landmark replayer of chapter 5 (Algorithm 5) crosses it with the node's segment
map and hands over when it reports ``done``; on an edge (a naturally delimited path) the
path-following navigator of chapter 4 drives until the odometric distance travelled since
the hand-over equals the edge's recorded length (7.2: "the robot will follow the navigable
path until the estimated traveled distance is the same as the one recorded").

By default (``edge_end="open-area"``) an edge that ends where its path opens into an open
area ends there: the :class:`~exanav.pipeline.hybrid.open_area.OpenAreaCue` reads the area ahead
from the follower's region, and when it places the area within ``window`` of the recorded
length, the edge ends at the area instead. Odometry is off by about 1 % of the distance
(more in the simulator's rougher draws): over a 65 m edge that is most of a metre, more
than the node's first landmark segment can take back. ``edge_end="odometry"`` is the
thesis's rule alone.

An open area is entered only where its map says: a robot carried away on an edge finds
a path again and follows it to the edge's recorded length, somewhere else, and the
landmark replayer's own test (landmarks matched against the most matched earlier in the
segment) has no earlier frame to compare with. So until a node's replayer has had one
frame where the landmarks whose matches agree on its heading (``info["inliers"]``: the
matches within the mode window) are at least ``entry_min_support`` of the landmarks the
map predicts in view, ``entry_frames``
frames in a row below it fail the route, saying where and why. The robot then stops
where it was put down instead of reporting ``done`` metres away.

A primitive that fails stops the robot for good: the replayer's ``stopped`` (landmark lock
lost past its timeout) and the path navigator's ``failed`` (the path lost beyond the
acquisition scan) become the hybrid status ``failed``, with ``info["failure"]`` naming the
primitive, where it failed and why. It never drives on.
"""

from __future__ import annotations

import logging
import math
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from exanav.maps.landmarks import Route
from exanav.maps.topological import Step, TopologicalMap
from exanav.pipeline.hybrid.heading import ENTRY_WINDOW_M, PathHeading
from exanav.pipeline.hybrid.open_area import OpenAreaCue
from exanav.pipeline.navigator import Navigator, NavigatorOutput
from exanav.robot.types import Command, Pose2D

__all__ = ["FINAL_FAILURES", "HybridNavigator", "Primitive", "make_hybrid_navigator"]

_log = logging.getLogger(__name__)

#: Statuses of a primitive's navigator after which it never moves again.
FINAL_FAILURES = ("stopped", "failed")

#: Default ``entry_min_support``: the fraction of predicted landmarks whose matches must
#: agree on the heading in one of a node's first frames. Measured on the plaza route of
#: the faults experiment with the product's estimator (not cross-validated: one world),
#: the best of the first five entry frames was 0.83 on the taught track, 0.32 for an entry
#: 0.4 m off it (a pedestrian had pushed the robot aside; it ended 0.37 m off) and 0.22
#: for one 1 m to the left (ended 1.25 m off); carried 1 or 2 m to the right or 2 m to
#: the left, the robot reported done 2.1 to 4.2 m off, and the best was 0.095 to 0.136.
ENTRY_MIN_SUPPORT = 0.17
#: Default ``entry_frames``: frames in a row below it that fail the entry (one frame can
#: be a blank or an occluded one; five is a second at the experiments' 5 Hz).
ENTRY_FRAMES = 5


@dataclass
class Primitive:
    """The primitive being run: which route step, its navigator, its odometric progress."""

    index: int
    step: Step
    navigator: Any
    distance_m: float = 0.0
    last: Pose2D | None = None
    arriving: bool = False
    target_m: float | None = None
    cue: OpenAreaCue | None = None
    entered: bool = False
    entry_low: int = 0
    heading: PathHeading | None = None


class HybridNavigator:
    """Replay a topological route: landmark replay at nodes, path following on edges.

    Parameters
    ----------
    tmap : TopologicalMap
        Every node step of its route must have a landmark map (teach the open areas of an
        explored map first).
    make_replayer : callable
        ``make_replayer(route) -> Navigator``: a landmark replayer for one node's segment
        map, built afresh at every crossing (e.g. a
        :class:`~exanav.pipeline.landmarks.replay.Replayer` with ``loops=1``).
    path_navigator : Navigator
        The path follower used on every edge (e.g.
        :class:`~exanav.pipeline.path_following.navigator.PathNavigator`); its ``reset()`` is
        called at each edge's start.
    loops : int
        Traverse the route this many times (> 1 needs a closed route).
    clock : callable
        Time [s] of the frames (the simulator's own clock in experiments): the edge's
        last frame period, to stop exactly at the recorded length.
    edge_end : {"open-area", "odometry"}
        How an edge ends (see the module notes); ``"open-area"`` needs a path navigator
        with ``ground`` (its camera mounting) and ``last_result`` (its region).
    window_m : float
        ``"open-area"``: the area must be within ``max(window_m, 5 % of the length)`` of
        the recorded length for the edge to end there [m].
    entry_min_support : float or None
        A node is entered only once a frame's heading support reaches this fraction of
        the landmarks its map predicts in view; ``entry_frames`` frames in a row below it
        first fail the route (see the module notes). None: no check (the thesis).
    entry_frames : int
        See ``entry_min_support``.
    entry_window_m : float
        A node after an edge turns from the path's heading: the median odometric heading
        over the edge's last ``entry_window_m`` metres (:class:`PathHeading`).

    Notes
    -----
    ``info`` of every output carries ``primitive`` (``"node"`` or ``"edge"``), ``name``,
    ``step`` (index in the route), ``loop``, the edge's ``edge_distance_m`` and
    ``edge_length_m``, and ``handover`` (``"edge east -> node plaza"``) on the frame a
    primitive ends; the primitive's own info is under ``inner``. Status is the primitive's
    own while it runs, ``done`` after the last step of the last loop, ``failed`` when a
    primitive failed.
    """

    def __init__(
        self,
        tmap: TopologicalMap,
        make_replayer: Callable[[Route], Navigator],
        path_navigator: Navigator,
        *,
        loops: int = 1,
        clock: Callable[[], float] = time.monotonic,
        edge_end: str = "open-area",
        window_m: float = 3.0,
        entry_min_support: float | None = ENTRY_MIN_SUPPORT,
        entry_frames: int = ENTRY_FRAMES,
        entry_window_m: float = ENTRY_WINDOW_M,
    ) -> None:
        tmap.validate()
        PathHeading(entry_window_m)  # checks the window
        self.entry_window_m = float(entry_window_m)
        if entry_min_support is not None and not (
                math.isfinite(entry_min_support) and 0.0 < entry_min_support < 1.0):
            raise ValueError(f"entry_min_support={entry_min_support!r} must be in (0, 1) or None")
        if int(entry_frames) != entry_frames or entry_frames < 1:
            raise ValueError(f"entry_frames={entry_frames!r} must be a positive integer")
        self.entry_min_support = entry_min_support
        self.entry_frames = int(entry_frames)
        if edge_end not in ("open-area", "odometry"):
            raise ValueError(f"edge_end={edge_end!r} must be 'open-area' or 'odometry'")
        if edge_end == "open-area" and not hasattr(path_navigator, "ground"):
            raise ValueError("edge_end='open-area' reads the path navigator's ground camera; "
                             f"{type(path_navigator).__name__} has none (use 'odometry')")
        if not (math.isfinite(window_m) and window_m >= 0):
            raise ValueError(f"window_m={window_m!r} must be >= 0 metres")
        self.edge_end = edge_end
        self.window_m = float(window_m)
        if int(loops) != loops or loops < 1:
            raise ValueError(f"loops={loops!r} must be a positive integer")
        if loops > 1 and not tmap.closed:
            raise ValueError(
                f"loops={loops}: map {tmap.name!r} is not a closed route (it ends at another "
                "node than it starts); replay it once"
            )
        missing = tmap.untaught_nodes()
        if missing:
            raise ValueError(
                f"map {tmap.name!r}: open area(s) {', '.join(missing)} have no landmark map; "
                f"teach them with 'exanav teach --hybrid --map {tmap.name}'"
            )
        self.map = tmap
        self.make_replayer = make_replayer
        self.path_navigator = path_navigator
        self.loops = int(loops)
        self.clock = clock
        self.loop = 0
        self.phase = "run"  # "run", "done", "failed"
        self.failure: str | None = None
        self._current: Primitive | None = None
        self._last_time: float | None = None
        self.handovers: list[dict[str, Any]] = []

    # ------------------------------------------------------------------ primitives
    def _begin(self, index: int, odometry: Pose2D) -> Primitive:
        step = self.map.route[index]
        if step.kind == "node":
            node = self.map.nodes[step.name]
            assert node.landmarks is not None  # checked in __init__
            nav = self.make_replayer(node.landmarks)
        else:
            nav = self.path_navigator
            if hasattr(nav, "reset"):
                nav.reset()
        _log.info("hybrid: loop %d step %d: %s %s", self.loop, index, step.kind, step.name)
        prim = Primitive(index, step, nav, last=odometry)
        if step.kind == "edge":
            prim.heading = PathHeading(self.entry_window_m)
            prim.target_m = self.map.edges[step.name].length_m
            if self.edge_end == "open-area":
                prim.cue = OpenAreaCue(nav.ground)
        return prim

    def _edge_length(self, prim: Primitive) -> float:
        """Where the edge ends now [m]: the recorded length, or the open area's estimate."""
        assert prim.target_m is not None
        return prim.target_m

    def _watch(self, prim: Primitive, out: NavigatorOutput) -> None:
        """Move the edge's end to the open area ahead when it is near the recorded length."""
        result = getattr(prim.navigator, "last_result", None)
        if prim.cue is None or out.status != "ok" or result is None:
            return
        estimate = prim.cue.update(result.mask, prim.distance_m)
        recorded = self.map.edges[prim.step.name].length_m
        window = max(self.window_m, 0.05 * recorded)
        if estimate is not None and abs(estimate - recorded) <= window:
            prim.target_m = estimate

    def _next(self, prim: Primitive, odometry: Pose2D) -> Primitive | None:
        """Hand over from ``prim``; None when the route (all loops) is done."""
        index = prim.index + 1
        if index >= len(self.map.route):
            if self.loop + 1 >= self.loops:
                return None
            self.loop += 1
            index = 0
        nxt = self._begin(index, odometry)
        if prim.heading is not None and hasattr(nxt.navigator, "entry_heading"):
            # the node's first turn starts from the path's heading, as it was taught
            nxt.navigator.entry_heading = prim.heading.heading()
        self.handovers.append({
            "loop": self.loop, "from": f"{prim.step.kind} {prim.step.name}",
            "to": f"{nxt.step.kind} {nxt.step.name}",
            "odometry": [odometry.x, odometry.y, odometry.theta],
        })
        return nxt

    # ------------------------------------------------------------------ navigator
    def step(self, frame: np.ndarray, odometry: Pose2D) -> NavigatorOutput:
        """Run the current primitive on one frame; hand over when it ends."""
        if odometry is None:
            raise ValueError("odometry is None; the hybrid navigator measures edges by odometry")
        if self.phase != "run":
            return NavigatorOutput(Command.stop(), self.phase, {}, self._info(None))
        now = self.clock()
        period = None if self._last_time is None else now - self._last_time
        self._last_time = now
        if self._current is None:
            self._current = self._begin(0, odometry)
        handover: list[str] = []
        for _ in range(len(self.map.route) + 1):  # at most one pass over the route per frame
            prim = self._current
            out = self._run(prim, frame, odometry, period)
            if out is not None:
                info = self._info(prim, out)
                if handover:
                    info["handover"] = "; ".join(handover)
                return NavigatorOutput(out.command, out.status, dict(out.timings_ms), info)
            nxt = self._next(prim, odometry)
            handover.append(f"{prim.step.kind} {prim.step.name} -> "
                            + ("end" if nxt is None else f"{nxt.step.kind} {nxt.step.name}"))
            if nxt is None:
                self.phase = "done"
                info = self._info(prim)
                info["handover"] = "; ".join(handover)
                return NavigatorOutput(Command.stop(), "done", {}, info)
            self._current = nxt
        raise RuntimeError("hybrid route made no progress in one frame")  # pragma: no cover

    def _run(self, prim: Primitive, frame: np.ndarray, odometry: Pose2D,
             period: float | None) -> NavigatorOutput | None:
        """Return the primitive's output for this frame, or None when it has ended."""
        if prim.step.kind == "edge":
            assert prim.last is not None
            prim.distance_m += math.hypot(odometry.x - prim.last.x, odometry.y - prim.last.y)
            prim.last = odometry
            assert prim.heading is not None
            prim.heading.add(odometry)
            length = self._edge_length(prim)
            if prim.distance_m >= length or prim.arriving:
                return None
        out = prim.navigator.step(frame, odometry)
        if prim.step.kind == "node" and out.status not in FINAL_FAILURES:
            astray = self._check_entry(prim, out)
            if astray is not None:
                out = NavigatorOutput(Command.stop(), "failed", out.timings_ms,
                                      {**out.info, "failure": astray})
        if out.status in FINAL_FAILURES:
            reason = out.info.get("failure") or out.status
            where = (f"after {prim.distance_m:.2f} of {self._edge_length(prim):.2f} m"
                     if prim.step.kind == "edge"
                     else f"segment {out.info.get('segment', '?')}")
            self.failure = (f"{prim.step.kind} {prim.step.name!r} (route step {prim.index}, "
                            f"loop {self.loop + 1}) failed {where}: {reason}")
            self.phase = "failed"
            _log.warning("hybrid: %s", self.failure)
            return NavigatorOutput(Command.stop(), "failed", dict(out.timings_ms),
                                   {**out.info, "failure": self.failure})
        if out.done:
            return None
        if prim.step.kind == "edge":
            self._watch(prim, out)
        if prim.step.kind == "edge" and period is not None and period > 0:
            # do not run past the recorded length in the coming period: reach it, end there
            left = max(self._edge_length(prim) - prim.distance_m, 0.0)
            if left / period < out.command.v:
                prim.arriving = True
                return NavigatorOutput(Command(left / period, out.command.w), out.status,
                                       out.timings_ms, {**out.info, "arriving": True})
        return out

    def _check_entry(self, prim: Primitive, out: NavigatorOutput) -> str | None:
        """Return why the node's view does not match its map at entry, else None."""
        predicted, inliers = out.info.get("landmarks"), out.info.get("inliers")
        if self.entry_min_support is None or prim.entered or not predicted or inliers is None:
            return None  # checked already, or a frame without a vote (turning on the spot)
        support = inliers / predicted
        if support >= self.entry_min_support:
            prim.entered = True
            return None
        prim.entry_low += 1
        if prim.entry_low < self.entry_frames:
            return None
        return (f"entered where its map does not match: {inliers} of the "
                f"{predicted} landmarks in view agree on a heading ({100 * support:.0f} %, "
                f"below {100 * self.entry_min_support:.0f} %) for {prim.entry_low} frames "
                "in a row (carried away on the way, or the route's previous edge measured "
                "wrong)")

    def _info(self, prim: Primitive | None, out: NavigatorOutput | None = None) -> dict[str, Any]:
        info: dict[str, Any] = {"loop": self.loop}
        if prim is not None:
            info.update(primitive=prim.step.kind, name=prim.step.name, step=prim.index)
            if prim.step.kind == "edge":
                info.update(edge_distance_m=prim.distance_m,
                            edge_length_m=self._edge_length(prim),
                            edge_recorded_m=self.map.edges[prim.step.name].length_m)
        if out is not None:
            info["inner"] = out.info
            if "failure" in out.info:
                info["failure"] = out.info["failure"]
        elif self.failure:
            info["failure"] = self.failure
        return info

    @property
    def current(self) -> Primitive | None:
        """The primitive being run (None before the first frame)."""
        return self._current


def make_hybrid_navigator(
    tmap: TopologicalMap,
    extractor: Any,
    replay_config: Any,
    path_navigator: Navigator,
    *,
    loops: int = 1,
    clock: Callable[[], float] = time.monotonic,
    device: str | None = None,
    edge_end: str = "open-area",
    entry_window_m: float = ENTRY_WINDOW_M,
) -> HybridNavigator:
    """Build the hybrid navigator with chapter-5 replayers for the nodes.

    Parameters
    ----------
    tmap : TopologicalMap
    extractor : FeatureExtractor
        The scheme the nodes were taught with.
    replay_config : ReplayConfig
        Of every node's :class:`~exanav.pipeline.landmarks.replay.Replayer`.
    path_navigator : Navigator
        The edges' path follower
        (:func:`~exanav.pipeline.path_following.navigator.make_path_navigator`).
    loops, clock, edge_end, entry_window_m
        As :class:`HybridNavigator`.
    device : str, optional
        The replayers' matching device.
    """
    from exanav.pipeline.landmarks.replay import Replayer

    if extractor.scheme != tmap.scheme:
        raise ValueError(f"map {tmap.name!r} was taught with --scheme {tmap.scheme}; replay "
                         "with the same scheme")
    return HybridNavigator(
        tmap,
        lambda route: Replayer(route, extractor, replay_config, device=device, clock=clock),
        path_navigator, loops=loops, clock=clock, edge_end=edge_end,
        entry_window_m=entry_window_m,
    )
