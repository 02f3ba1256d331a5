"""Teaching a hybrid route (thesis 7.2): the operator switches movement primitives.

The operator starts either primitive. Landmark mapping of an open area is chapter 5's
teach, driven turn-move by the operator (:class:`~exanav.pipeline.landmarks.teach.Teacher`).
Path following runs by itself (the chapter-4 navigator) until the operator ends it; the
odometric distance travelled is recorded as the edge's length. An edge whose length is
known in advance is typed in without driving it (7.2: "there is no need to traverse this
path during the learning phase"). The result is a
:class:`~exanav.maps.topological.TopologicalMap` whose route is the walk taught.

:class:`HybridTeacher` is a navigator (the loop drives it like any mode);
:class:`ScriptedHybridOperator` plays the operator in the simulator from a world route's
``primitives``.
"""

from __future__ import annotations

import logging
import math
from collections.abc import Callable
from typing import Any

import numpy as np

from exanav.maps.topological import Edge, Node, Step, TopologicalMap
from exanav.pipeline.hybrid.heading import ENTRY_WINDOW_M, PathHeading
from exanav.pipeline.hybrid.navigator import FINAL_FAILURES
from exanav.pipeline.navigator import Navigator, NavigatorOutput
from exanav.robot.types import Command, Pose2D

__all__ = ["HybridTeacher", "ScriptedHybridOperator", "edge_end_pose"]

_log = logging.getLogger(__name__)


class HybridTeacher:
    """Record a topological route while the operator switches primitives.

    Parameters
    ----------
    name : str
        The map's name.
    make_teacher : callable
        ``make_teacher(node_name) -> Teacher``: a fresh chapter-5 teacher for one open area.
    path_navigator : Navigator
        Drives the edges by itself; ``reset()`` at each edge's start.
    scheme : str
        Feature scheme of the node maps (the teachers' extractor's).
    entry_window_m : float
        A node after an edge is taught from the path's heading: the median odometric
        heading over the edge's last ``entry_window_m`` metres (:class:`PathHeading`).

    Notes
    -----
    Operator methods: :meth:`start_node` (the operator then drives with :attr:`teacher`'s
    ``forward``/``turn``/``stop``), :meth:`start_edge`, :meth:`end_primitive`,
    :meth:`typed_edge`, :meth:`finish`. Statuses: ``idle`` (no primitive: stopped),
    ``teaching`` (a node), ``following`` (an edge), ``failed`` (path following failed while
    teaching an edge: final, the robot stops).
    """

    def __init__(
        self,
        name: str,
        make_teacher: Callable[[str], Any],
        path_navigator: Navigator,
        *,
        scheme: str,
        entry_window_m: float = ENTRY_WINDOW_M,
    ) -> None:
        PathHeading(entry_window_m)  # checks the window before anything is taught
        self.entry_window_m = float(entry_window_m)
        self.name = name
        self.make_teacher = make_teacher
        self.path_navigator = path_navigator
        self.scheme = scheme
        self.nodes: dict[str, Node] = {}
        self.edges: dict[str, Edge] = {}
        self.route: list[Step] = []
        self.teacher: Any = None
        self.mode = "idle"
        self.failure: str | None = None
        self.message = ""
        self._edge: tuple[str, str, str] | None = None
        self._distance = 0.0
        self._last: Pose2D | None = None
        self._image_size: tuple[int, int] | None = None
        self._heading = PathHeading(self.entry_window_m)
        self._entry_heading: float | None = None  # the path's, when the last edge ended

    # ------------------------------------------------------------------ operator
    def start_node(self, name: str) -> None:
        """Begin landmark mapping of open area ``name`` (ends the running primitive)."""
        self.end_primitive()
        if name in self.nodes and self.nodes[name].landmarks is not None:
            # crossing an area taught before: the route reuses its map
            self.route.append(Step("node", name))
            _log.info("hybrid teach: node %s already taught; reused", name)
            return
        self.teacher = self.make_teacher(name)
        if self._entry_heading is not None and hasattr(self.teacher, "entry_heading"):
            self.teacher.entry_heading = self._entry_heading
        self.mode = "teaching"
        self.route.append(Step("node", name))
        self.nodes.setdefault(name, Node(name))

    def start_edge(self, name: str, source: str, target: str) -> None:
        """Begin following path ``name`` from node ``source`` to ``target``."""
        self.end_primitive()
        self._check_edge(name, source, target)
        if hasattr(self.path_navigator, "reset"):
            self.path_navigator.reset()
        self._edge = (name, source, target)
        self._distance = 0.0
        self._last = None
        self._heading = PathHeading(self.entry_window_m)
        self.mode = "following"
        self._walk_to(source)

    def typed_edge(self, name: str, source: str, target: str, length_m: float) -> None:
        """Add edge ``name`` with a length known in advance, without driving it."""
        self.end_primitive()
        if not (math.isfinite(length_m) and length_m > 0):
            raise ValueError(f"edge {name!r}: length {length_m!r} m must be finite and > 0")
        self._check_edge(name, source, target)
        self._walk_to(source)
        self.edges[name] = Edge(name, source, target, float(length_m), "typed")
        self.route.append(Step("edge", name))
        self.nodes.setdefault(target, Node(target))

    def end_primitive(self) -> None:
        """End the running primitive: close the node map, or record the edge's length."""
        # a node entered after a driven edge turns from the path's heading (PathHeading)
        self._entry_heading = (self._heading.heading()
                               if self.mode == "following" and self._edge is not None else None)
        if self.mode == "teaching":
            route = self.teacher.finish()
            route.name = self.route[-1].name
            self._image_size = tuple(route.image_size)
            self.nodes[self.route[-1].name] = Node(self.route[-1].name, route)
        elif self.mode == "following" and self._edge is not None:
            name, source, target = self._edge
            self._edge = None
            if self._distance > 0:
                self.edges[name] = Edge(name, source, target, self._distance, "driven")
                self.route.append(Step("edge", name))
                self.nodes.setdefault(target, Node(target))
                _log.info("hybrid teach: edge %s %.2f m", name, self._distance)
            else:  # nothing to record: the operator changed their mind
                self.message = (f"edge {name!r} was ended before the robot moved: not "
                                "recorded (drive it, or type its length with --edge-length)")
                _log.warning("hybrid teach: %s", self.message)
        self.teacher = None
        if self.mode != "failed":
            self.mode = "idle"

    def finish(self) -> TopologicalMap:
        """End the running primitive and return the validated topological map."""
        self.end_primitive()
        tmap = TopologicalMap(self.name, self.scheme, dict(self.nodes), dict(self.edges),
                              list(self.route), image_size=self._image_size or (320, 240))
        tmap.validate()
        return tmap

    def _check_edge(self, name: str, source: str, target: str) -> None:
        if name in self.edges:
            old = self.edges[name]
            if (old.source, old.target) != (source, target):
                raise ValueError(f"edge {name!r} was taught from {old.source} to {old.target}; "
                                 f"give the path from {source} to {target} another name")

    def _walk_to(self, node: str) -> None:
        """Check that the walk is at ``node``, where an edge leaves (an empty walk starts there)."""
        self.nodes.setdefault(node, Node(node))
        if not self.route:
            return
        last = self.route[-1]
        at = last.name if last.kind == "node" else self.edges[last.name].target
        if at != node:
            raise ValueError(f"the route is at {at!r}; an edge from {node!r} cannot follow")

    # ------------------------------------------------------------------ navigator
    @property
    def distance_m(self) -> float:
        """Odometric distance of the edge being followed [m]."""
        return self._distance

    def observe(self, odometry: Pose2D) -> None:
        """Count the edge's odometric distance up to ``odometry`` (idempotent per pose).

        An operator who ends the edge on this frame calls it first, so the length
        includes the travel up to the moment the edge was ended.
        """
        if self.mode != "following":
            return
        if self._last is not None:
            self._distance += math.hypot(odometry.x - self._last.x, odometry.y - self._last.y)
        self._last = odometry
        self._heading.add(odometry)

    def step(self, frame: np.ndarray, odometry: Pose2D) -> NavigatorOutput:
        """Record one frame with the running primitive; return its command."""
        self._image_size = (int(frame.shape[1]), int(frame.shape[0]))
        info: dict[str, Any] = {"mode": self.mode, "steps": len(self.route)}
        if self.mode == "teaching":
            out = self.teacher.step(frame, odometry)
            info.update(primitive="node", name=self.route[-1].name, inner=out.info)
            return NavigatorOutput(out.command, "teaching", out.timings_ms, info)
        if self.mode == "following" and self._edge is not None:
            self.observe(odometry)
            out = self.path_navigator.step(frame, odometry)
            info.update(primitive="edge", name=self._edge[0], edge_distance_m=self._distance,
                        inner=out.info)
            if out.status in FINAL_FAILURES:
                self.failure = (f"path following failed on edge {self._edge[0]!r} after "
                                f"{self._distance:.2f} m: {out.info.get('failure', out.status)}")
                self.mode = "failed"
                info["failure"] = self.failure
                return NavigatorOutput(Command.stop(), "failed", out.timings_ms, info)
            return NavigatorOutput(out.command, "following", out.timings_ms, info)
        if self.mode == "failed":
            info["failure"] = self.failure
            return NavigatorOutput(Command.stop(), "failed", {}, info)
        return NavigatorOutput(Command.stop(), "idle", {}, info)


def edge_end_pose(world: Any, primitive: Any) -> Pose2D:
    """Return where an edge primitive ends: its ``end`` point, heading along the path there.

    Parameters
    ----------
    world : exanav.robot.sim.World
        The world whose path surface ``primitive.path`` is.
    primitive : exanav.robot.sim.world.RoutePrimitive
        An edge primitive.
    """
    surface = next((s for s in world.spec.surfaces if s.name == primitive.path), None)
    if surface is None:
        raise ValueError(f"edge {primitive.name!r}: the world has no path {primitive.path!r}")
    pts = np.asarray(surface.points, np.float64)
    end = np.asarray(primitive.end, np.float64)
    k = int(np.argmin(np.linalg.norm(pts - end, axis=1)))
    a, b = (pts[k - 1], pts[k]) if k > 0 else (pts[1], pts[0])
    return Pose2D(float(end[0]), float(end[1]),
                  math.atan2(float(b[1] - a[1]), float(b[0] - a[0])))


class ScriptedHybridOperator:
    """The operator of a hybrid teach in the simulator, scripted from a world route.

    For each of the route's ``primitives``: an edge starts path following and ends it when
    the robot (its true pose: a person watching it) has passed the edge's ``end`` point; a
    node is taught turn-move through its waypoints by the chapter-5 scripted operator. An
    edge named in ``typed_lengths`` is typed in with that length instead, and the robot is
    carried to the edge's end (``carry(pose)``), as a person would.

    Parameters
    ----------
    teacher : HybridTeacher
    primitives : sequence of exanav.robot.sim.world.RoutePrimitive
    true_pose : callable
        The robot's true pose now.
    make_node_operator : callable
        ``make_node_operator(teacher, waypoints) -> Navigator`` (the chapter-5 scripted
        operator driving a :class:`~exanav.pipeline.landmarks.teach.Teacher`), ``done`` at the end.
    typed_lengths : dict of str to float
        Edge name -> length [m] typed in instead of driving.
    carry : callable, optional
        ``carry(pose)`` puts the robot down at ``pose`` (needed with ``typed_lengths``).
    end_pose : callable, optional
        ``end_pose(primitive) -> Pose2D`` where a typed edge leaves the robot.
    pass_radius_m : float
        The edge ends once the robot is within this distance of ``end`` and past it along
        its heading [m].
    """

    def __init__(
        self,
        teacher: HybridTeacher,
        primitives: Any,
        true_pose: Callable[[], Pose2D],
        make_node_operator: Callable[[Any, np.ndarray], Navigator],
        *,
        typed_lengths: dict[str, float] | None = None,
        carry: Callable[[Pose2D], None] | None = None,
        end_pose: Callable[[Any], Pose2D] | None = None,
        pass_radius_m: float = 1.5,
    ) -> None:
        self.teacher = teacher
        self.primitives = list(primitives)
        if not self.primitives:
            raise ValueError("the world route has no hybrid primitives; add 'primitives' to it")
        self.true_pose = true_pose
        self.make_node_operator = make_node_operator
        self.typed = dict(typed_lengths or {})
        unknown = sorted(set(self.typed) - {p.name for p in self.primitives if p.kind == "edge"})
        if unknown:
            edges = [p.name for p in self.primitives if p.kind == "edge"]
            raise ValueError(f"--edge-length names {unknown}, not edges of the route "
                             f"(its edges: {', '.join(edges)})")
        if self.typed and (carry is None or end_pose is None):
            raise ValueError("typed edge lengths need carry and end_pose to move the robot")
        self.carry = carry
        self.end_pose = end_pose
        self.pass_radius_m = float(pass_radius_m)
        self._k = -1
        self._node_op: Any = None
        self.result: Any = None

    def _advance(self) -> None:
        self._k += 1
        if self._k >= len(self.primitives):
            self.result = self.teacher.finish()
            return
        prim = self.primitives[self._k]
        if prim.kind == "node":
            self.teacher.start_node(prim.name)
            self._node_op = (self.make_node_operator(self.teacher.teacher, prim.waypoints)
                             if self.teacher.mode == "teaching" else None)
        elif prim.name in self.typed:
            self.teacher.typed_edge(prim.name, prim.source, prim.target, self.typed[prim.name])
            assert self.carry is not None and self.end_pose is not None
            self.carry(self.end_pose(prim))
            self._advance()
        else:
            self.teacher.start_edge(prim.name, prim.source, prim.target)

    def _passed(self, end: np.ndarray) -> bool:
        p = self.true_pose()
        dx, dy = float(end[0]) - p.x, float(end[1]) - p.y
        ahead = dx * math.cos(p.theta) + dy * math.sin(p.theta)
        return math.hypot(dx, dy) <= self.pass_radius_m and ahead <= 0.0

    def step(self, frame: np.ndarray, odometry: Pose2D) -> NavigatorOutput:
        """Play the operator for one frame and return the teacher's command."""
        if self._k < 0:
            self._advance()
        self.teacher.observe(odometry)
        for _ in range(len(self.primitives) + 1):
            if self.result is not None:
                info = {"steps": len(self.result.route)}
                return NavigatorOutput(Command.stop(), "done", {}, info)
            prim = self.primitives[self._k]
            if prim.kind == "edge" and self._passed(prim.end):
                self._advance()
                continue
            if prim.kind == "node" and self._node_op is not None:
                out = self._node_op.step(frame, odometry)
                if out.done:
                    self._advance()
                    continue
                return out
            if prim.kind == "node":  # an area taught before: nothing to drive
                self._advance()
                continue
            return self.teacher.step(frame, odometry)
        raise RuntimeError("scripted hybrid operator made no progress")  # pragma: no cover
