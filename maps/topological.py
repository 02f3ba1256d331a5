"""The topological map of hybrid navigation (thesis sections 7.1-7.2).

The map is a directed graph. A :class:`Node` is an open area, crossed by the landmark
teach-and-replay method of chapter 5 with its own landmark segment map
(:class:`exanav.maps.landmarks.Route`). An :class:`Edge` is a naturally delimited path, followed
by segmentation-based path following (chapter 4) until odometry has measured the edge's
length. That length was recorded while teaching (``"driven"``), measured while exploring
(``"explored"``) or typed in without driving the path (``"typed"``: "if the length of the
path is known in advance, it can be incorporated into the map", section 7.2).

The route is a walk through the graph, the "scripted sequence" of movement primitives the
robot replays: a list of :class:`Step`, each naming a node to cross or an edge to follow.

Files: :mod:`exanav.maps.topological_io` (``NAME.hmap`` plus ``NAME.nodes/<node>.lmap``).
"""

from __future__ import annotations

import math
import numbers
from dataclasses import dataclass, field

from exanav.maps.landmarks import Route
from exanav.maps.names import check_name

__all__ = ["EDGE_SOURCES", "STEP_KINDS", "Edge", "Node", "Step", "TopologicalMap"]

EDGE_SOURCES = ("driven", "typed", "explored")
STEP_KINDS = ("node", "edge")


@dataclass
class Node:
    """An open area, crossed by landmark replay (thesis chapter 5).

    Attributes
    ----------
    name : str
        Unique within the map; follows :func:`exanav.maps.names.check_name` (it names the node's
        map file).
    landmarks : Route or None
        The area's landmark segment map; None for an open area not taught yet (for
        example one found while exploring).
    description : str
        Free text for the operator.
    """

    name: str
    landmarks: Route | None = None
    description: str = ""

    def __post_init__(self) -> None:
        self.check()

    def check(self) -> None:
        """Raise ValueError if a field has a wrong type or value (the fields are mutable)."""
        check_name(self.name, "node name")
        if self.landmarks is not None and not isinstance(self.landmarks, Route):
            raise ValueError(
                f"node {self.name!r}: landmarks={type(self.landmarks).__name__} must be a "
                "exanav.maps.landmarks.Route, or None for an open area not taught yet"
            )
        if not isinstance(self.description, str):
            raise ValueError(f"node {self.name!r}: description={self.description!r} must be a str")

    @property
    def taught(self) -> bool:
        """True once the open area has a landmark map."""
        return self.landmarks is not None

    @property
    def length_m(self) -> float:
        """Length [m] of the node's landmark route (0 while not taught)."""
        return self.landmarks.length_m if self.landmarks is not None else 0.0


@dataclass(frozen=True)
class Edge:
    """A naturally delimited path from node ``source`` to node ``target``.

    Attributes
    ----------
    name : str
        Unique within the map; follows :func:`exanav.maps.names.check_name`.
    source, target : str
        Names of the node the path leaves and the node it arrives at (may be equal).
    length_m : float
        Odometric distance [m] to follow the path for; finite and > 0.
    recorded : str
        How the length was obtained, one of :data:`EDGE_SOURCES`.
    """

    name: str
    source: str
    target: str
    length_m: float
    recorded: str = "driven"

    def __post_init__(self) -> None:
        check_name(self.name, "edge name")
        for end in ("source", "target"):
            check_name(getattr(self, end), f"edge {self.name!r}: {end} node name")
        length = self.length_m
        if isinstance(length, bool) or not isinstance(length, numbers.Real):
            raise ValueError(f"edge {self.name!r}: length_m={length!r} must be a number of metres")
        if not math.isfinite(length) or length <= 0:
            raise ValueError(
                f"edge {self.name!r}: length_m={length!r} must be finite and > 0 (the "
                "odometric length of the path [m]; drive or measure it, or type it in)"
            )
        object.__setattr__(self, "length_m", float(length))
        if self.recorded not in EDGE_SOURCES:
            raise ValueError(
                f"edge {self.name!r}: recorded={self.recorded!r} must be one of "
                f"{', '.join(EDGE_SOURCES)}"
            )


@dataclass(frozen=True)
class Step:
    """One movement primitive of the route.

    Attributes
    ----------
    kind : str
        ``"node"``: cross the open area by landmark replay; ``"edge"``: follow the path.
    name : str
        The node or edge.
    """

    kind: str
    name: str

    def __post_init__(self) -> None:
        if self.kind not in STEP_KINDS:
            raise ValueError(
                f"step kind={self.kind!r} must be 'node' (cross an open area) or 'edge' "
                "(follow a path)"
            )
        check_name(self.name, f"{self.kind} step name")


@dataclass
class TopologicalMap:
    """The hybrid method's map: open areas, the paths between them, and the walk.

    Attributes
    ----------
    name : str
        The map name (follows :func:`exanav.maps.names.check_name`).
    scheme : str
        Feature scheme of every node's landmark route (``"star-brief"``, thesis ch. 6).
    nodes : dict of str to Node
        Keyed by ``Node.name``.
    edges : dict of str to Edge
        Keyed by ``Edge.name``.
    route : list of Step
        The walk the robot replays, in order.
    image_size : tuple of int
        (width, height) [px] of the camera; every taught node's route has it too.

    Notes
    -----
    The fields are plain data so that the teacher and the explorer can build a map step
    by step; :meth:`validate` checks the whole and is called by the file functions. The
    walk starts at the first step's node (or the first edge's source); after a node step
    the walk is at that node, after an edge step at the edge's target.

    References
    ----------
    .. [1] De Cristoforis, P. (2013). Vision-based mobile robot system for monocular
       navigation in indoor/outdoor environments. PhD thesis, UBA. Sections 7.1-7.2.
    """

    name: str
    scheme: str
    nodes: dict[str, Node] = field(default_factory=dict)
    edges: dict[str, Edge] = field(default_factory=dict)
    route: list[Step] = field(default_factory=list)
    image_size: tuple[int, int] = (320, 240)

    def validate(self) -> None:
        """Check the map as a whole.

        Raises
        ------
        ValueError
            Naming what is wrong and how to fix it: a bad name, a dict key that is not its
            value's name, node names equal but for case (their files would collide on
            case-insensitive file systems), an edge endpoint that is not a node, a length
            that is not finite and > 0, a node route whose scheme or image size differs
            from the map's, an empty route, a step naming no node or edge, or a route that
            is not a walk.
        """
        check_name(self.name, "map name")
        if not isinstance(self.scheme, str) or not self.scheme:
            raise ValueError(f"scheme={self.scheme!r} must be a feature scheme name")
        size = self.image_size
        if (
            not isinstance(size, tuple | list)
            or len(size) != 2
            or not all(isinstance(x, int) and not isinstance(x, bool) and x > 0 for x in size)
        ):
            raise ValueError(f"image_size={size!r} must be (width, height) in pixels, both > 0")
        self._validate_nodes()
        self._validate_edges()
        self._validate_walk()

    def _validate_nodes(self) -> None:
        if not isinstance(self.nodes, dict):
            raise ValueError(f"nodes={type(self.nodes).__name__} must be a dict name -> Node")
        folded: dict[str, str] = {}
        for key, node in self.nodes.items():
            if not isinstance(node, Node):
                raise ValueError(f"nodes[{key!r}]={type(node).__name__} must be a Node")
            node.check()
            if key != node.name:
                raise ValueError(
                    f"nodes[{key!r}] holds node {node.name!r}; key every node by its name"
                )
            other = folded.setdefault(node.name.lower(), node.name)
            if other != node.name:
                raise ValueError(
                    f"node names {other!r} and {node.name!r} differ only in case; their "
                    "map files would collide on some file systems, rename one"
                )
            route = node.landmarks
            if route is None:
                continue
            if route.scheme != self.scheme:
                raise ValueError(
                    f"node {node.name!r}: its landmarks use scheme {route.scheme!r} but the "
                    f"map's scheme is {self.scheme!r}; teach it again with {self.scheme!r}"
                )
            if tuple(route.image_size) != tuple(self.image_size):
                raise ValueError(
                    f"node {node.name!r}: its landmarks were taught at image size "
                    f"{tuple(route.image_size)} but the map's is {tuple(self.image_size)}; "
                    "teach it again with the map's camera size"
                )

    def _validate_edges(self) -> None:
        if not isinstance(self.edges, dict):
            raise ValueError(f"edges={type(self.edges).__name__} must be a dict name -> Edge")
        for key, edge in self.edges.items():
            if not isinstance(edge, Edge):
                raise ValueError(f"edges[{key!r}]={type(edge).__name__} must be an Edge")
            if key != edge.name:
                raise ValueError(
                    f"edges[{key!r}] holds edge {edge.name!r}; key every edge by its name"
                )
            # Edge checks its own fields when built; a frozen dataclass can still be
            # changed with object.__setattr__, so the length is checked again here.
            if not math.isfinite(edge.length_m) or edge.length_m <= 0:
                raise ValueError(
                    f"edge {edge.name!r}: length_m={edge.length_m!r} must be finite and > 0"
                )
            for end in ("source", "target"):
                node = getattr(edge, end)
                if node not in self.nodes:
                    raise ValueError(
                        f"edge {edge.name!r}: {end} node {node!r} is not in the map "
                        f"(nodes: {', '.join(self.nodes) or 'none'}); add the node first"
                    )

    def _validate_walk(self) -> None:
        if not isinstance(self.route, list) or not self.route:
            raise ValueError(
                "route is empty; list the steps to replay, e.g. "
                "[Step('node', 'entrance'), Step('edge', 'hall')]"
            )
        at: str | None = None
        for i, step in enumerate(self.route):
            if not isinstance(step, Step):
                raise ValueError(f"route[{i}]={type(step).__name__} must be a Step")
            if step.kind == "node":
                if step.name not in self.nodes:
                    raise ValueError(
                        f"route[{i}] crosses node {step.name!r}, which is not in the map "
                        f"(nodes: {', '.join(self.nodes) or 'none'})"
                    )
                if at is not None and step.name != at:
                    raise ValueError(
                        f"route[{i}] crosses node {step.name!r} but the walk is at node "
                        f"{at!r}; the route must be a walk through the graph"
                    )
                at = step.name
            else:
                edge = self.edges.get(step.name)
                if edge is None:
                    raise ValueError(
                        f"route[{i}] follows edge {step.name!r}, which is not in the map "
                        f"(edges: {', '.join(self.edges) or 'none'})"
                    )
                if at is not None and edge.source != at:
                    raise ValueError(
                        f"route[{i}] follows edge {edge.name!r} ({edge.source} -> "
                        f"{edge.target}) but the walk is at node {at!r}; the route must be a "
                        "walk through the graph"
                    )
                at = edge.target

    @property
    def start(self) -> str:
        """The node the walk starts at (the first node step, or the first edge's source)."""
        first = self.route[0]
        return first.name if first.kind == "node" else self.edges[first.name].source

    @property
    def end(self) -> str:
        """The node the walk ends at (the last node step, or the last edge's target)."""
        last = self.route[-1]
        return last.name if last.kind == "node" else self.edges[last.name].target

    @property
    def closed(self) -> bool:
        """True if the walk ends where it starts, so it can be replayed in a loop."""
        return self.start == self.end

    def primitives(self) -> list[tuple[Step, Node | Edge]]:
        """Return the route's steps with the node or edge each one names, in order."""
        return [
            (step, self.nodes[step.name] if step.kind == "node" else self.edges[step.name])
            for step in self.route
        ]

    def untaught_nodes(self) -> list[str]:
        """Return the route's nodes that have no landmarks yet, in route order, once each."""
        names = [
            step.name
            for step in self.route
            if step.kind == "node" and self.nodes[step.name].landmarks is None
        ]
        return list(dict.fromkeys(names))

    @property
    def path_length_m(self) -> float:
        """Sum of the edge lengths [m] over the route's edge steps (path following)."""
        return float(sum(self.edges[s.name].length_m for s in self.route if s.kind == "edge"))

    @property
    def landmark_length_m(self) -> float:
        """Sum of the node route lengths [m] over the route's node steps (untaught: 0)."""
        return float(sum(self.nodes[s.name].length_m for s in self.route if s.kind == "node"))

    @property
    def length_m(self) -> float:
        """Odometric length [m] of the whole walk: path following plus landmark replay."""
        return self.path_length_m + self.landmark_length_m

    def equals(self, other: TopologicalMap) -> bool:
        """Exact equality, node routes included (the file-format round trip)."""

        def same_node(a: Node, b: Node) -> bool:
            if a.name != b.name or a.description != b.description:
                return False
            if a.landmarks is None or b.landmarks is None:
                return a.landmarks is None and b.landmarks is None
            return a.landmarks.equals(b.landmarks)

        return (
            self.name == other.name
            and self.scheme == other.scheme
            and tuple(self.image_size) == tuple(other.image_size)
            and list(self.nodes) == list(other.nodes)
            and all(same_node(self.nodes[k], other.nodes[k]) for k in self.nodes)
            and self.edges == other.edges
            and self.route == other.route
        )
