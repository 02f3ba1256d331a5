"""``exanav teach --hybrid --map NAME``: teach a hybrid route (thesis 7.2).

The operator switches movement primitives: ``l`` starts landmark mapping of the next open
area (then drive it as in ``exanav teach``: up forward, left/right turn, space stop and
close the segment), ``p`` starts path following along the next path (the robot drives by
itself; its odometric distance is recorded), ``e`` ends the running primitive, ``t`` types
the next ``--edge-length`` in (the path is not driven: carry the robot to its end), ``q``
saves and quits. Open areas are named by ``--nodes`` in the order they are reached
(default ``area-1``, ``area-2``, ...); a path goes from the area the route is at to the
next one. A path's length known in advance is given as ``--edge-length NAME=METRES`` and
is not driven.

With ``--sim WORLD --auto`` a scripted operator plays the world route's ``primitives``
(:class:`~exanav.pipeline.hybrid.teach.ScriptedHybridOperator`): ``--edge-length`` names the
route's edges it types in instead of driving, carrying the robot to their ends.

A map made by ``exanav explore`` whose open areas are not taught yet is completed: its
edges keep their explored lengths (they are not driven again) and the operator teaches
only the open areas; this needs no ``--overwrite``, and the explored map is kept as
``NAME.bak``. Any other map of the same name is replaced only with ``--overwrite`` (kept as
``NAME.bak`` too); the maps directory is checked before the robot moves, and a map whose
save fails is written to ``./exanav-unsaved-maps`` (or a temporary directory) instead.
"""

from __future__ import annotations

import argparse
import math
import sys
from collections.abc import Callable, Iterator
from typing import Any

from exanav.pipeline.cli._mapsave import check_target, save_map
from exanav.pipeline.cli._view import teleop_inputs, view_sinks
from exanav.pipeline.cli.common import UsageError
from exanav.pipeline.cli.teach import KeyboardTeleop, apply_drive_key

__all__ = ["HYBRID_ACTIONS", "HybridKeyboardTeleop", "parse_edge_lengths", "run_hybrid_teach"]

_HYBRID_KEYS = {
    "\x1b[A": "forward",
    "\x1b[B": "stop",
    "\x1b[C": "right",
    "\x1b[D": "left",
    " ": "stop",
    "l": "landmarks",
    "p": "path",
    "e": "end",
    "t": "typed",
    "q": "quit",
    "Q": "quit",
}

#: The operator actions of a hybrid teach (the live view's teleop accepts these).
HYBRID_ACTIONS = tuple(dict.fromkeys(_HYBRID_KEYS.values()))


def parse_edge_lengths(items: list[str]) -> dict[str, float]:
    """Parse ``NAME=METRES`` items; one-line errors name the item and the fix."""
    out: dict[str, float] = {}
    for item in items:
        name, sep, value = item.partition("=")
        try:
            metres = float(value)
        except ValueError:
            metres = math.nan
        if not sep or not name or not (math.isfinite(metres) and metres > 0):
            raise ValueError(f"--edge-length {item!r} must be NAME=METRES with a length > 0 "
                             "(e.g. --edge-length east-path=31.5)")
        if name in out:
            raise ValueError(f"--edge-length names {name!r} twice; give each edge once")
        out[name] = metres
    return out


def _names(spec: str | None) -> Iterator[str]:
    given = [n.strip() for n in spec.split(",")] if spec else []
    if any(not n for n in given):
        raise ValueError(f"--nodes {spec!r} must be comma-separated names (e.g. plaza,yard)")
    yield from given
    k = 1
    while True:
        yield f"area-{k}"
        k += 1


class HybridKeyboardTeleop(KeyboardTeleop):
    """Keyboard teleop of a hybrid teach, as the loop's ``before_step``.

    Parameters
    ----------
    teacher : HybridTeacher
    fd : int or None
        File descriptor to read keys from (stdin in cbreak mode); None without a terminal.
    nodes : str or None
        ``--nodes``: the open areas' names in order.
    typed : dict of str to float
        ``--edge-length`` entries, typed in order with ``t``.
    pace_s : float, optional
        Real seconds per cycle (the simulator driven by a person).
    extra : callable, optional
        Another source of the same actions (the live view's page), as in
        :class:`~exanav.pipeline.cli.teach.KeyboardTeleop`.

    Notes
    -----
    A key the teacher refuses (a path from the wrong place) does not stop the teach:
    :attr:`message` says why.
    """

    def __init__(self, teacher: Any, fd: int | None, *, nodes: str | None,
                 typed: dict[str, float], pace_s: float | None = None,
                 extra: Callable[[], list[str]] | None = None) -> None:
        super().__init__(teacher, fd, pace_s=pace_s, keys=_HYBRID_KEYS, extra=extra)
        self._names = _names(nodes)
        self._next_node: str | None = None
        self._typed = list(typed.items())
        self._edges = 0
        self.message = ""

    def _peek(self) -> str:
        if self._next_node is None:
            self._next_node = next(self._names)
        return self._next_node

    def _take(self) -> str:
        name = self._peek()
        self._next_node = None
        return name

    def _at(self) -> str:
        route = self.teacher.route
        if not route:
            return self._take()
        last = route[-1]
        return last.name if last.kind == "node" else self.teacher.edges[last.name].target

    def apply(self, action: str) -> None:
        """Apply one operator action; a refused one is kept in :attr:`message`."""
        self.teacher.message = ""
        try:
            self._apply(action)
        except ValueError as exc:  # the operator's mistake: say so, keep teaching
            self.message = str(exc)
        else:
            self.message = self.teacher.message or self.message

    def _apply(self, action: str) -> None:
        t = self.teacher
        if action == "landmarks":
            at = self._at() if t.route and t.route[-1].kind == "edge" else self._take()
            t.start_node(at)
        elif action == "path":
            source = self._at()
            self._edges += 1
            t.start_edge(f"path-{self._edges}", source, self._peek())
        elif action == "typed":
            if not self._typed:
                raise ValueError("no --edge-length left to type in")
            name, metres = self._typed.pop(0)
            t.typed_edge(name, self._at(), self._peek(), metres)
        elif action == "end":
            t.end_primitive()
        elif action == "quit":
            self.quit = True
        elif t.teacher is not None:  # driving keys act on the open area's teacher
            apply_drive_key(t.teacher, action)


def _status(record: Any) -> str:
    out, info = record.output, record.output.info
    inner = info.get("inner", {})
    if info.get("primitive") == "edge":
        what = f"path {info.get('name')}: {info.get('edge_distance_m', 0.0):6.2f} m"
    elif info.get("primitive") == "node":
        what = (f"area {info.get('name')}: segment {inner.get('segment', -1) + 1} "
                f"{inner.get('mode', ''):<8} d {inner.get('distance_m', 0.0):5.2f} m "
                f"mapped {inner.get('mapped', 0):5d}")
    else:
        what = "idle: l=landmarks p=path t=typed edge e=end q=save"
    return f"{out.status:<9} step {info.get('steps', 0)}  {what}"


def _explored(store: Any, name: str) -> Any:
    """Return the map ``name`` if it is a hybrid map with untaught open areas, else None."""
    if name not in store.names() or store.kind(name) != "hybrid":
        return None
    tmap = store.load_topological(name)
    untaught = [n for n, node in tmap.nodes.items() if node.landmarks is None]
    return tmap if untaught else None


def run_hybrid_teach(args: argparse.Namespace) -> int:
    """Run ``exanav teach --hybrid`` (see the module notes); return the exit status."""
    from exanav.maps.store import MapStore
    from exanav.pipeline.cli.plants import rate_hz
    from exanav.pipeline.cli.teach import (
        build_plant,
        build_sinks,
        close_plant,
        make_extractor,
        report_interrupted,
        run_teleop,
    )
    from exanav.pipeline.hybrid.teach import HybridTeacher, ScriptedHybridOperator, edge_end_pose
    from exanav.pipeline.landmarks.operator import ScriptedOperator
    from exanav.pipeline.landmarks.teach import TeachConfig, Teacher
    from exanav.pipeline.path_following.navigator import make_path_navigator
    from exanav.pipeline.runner import run

    store = MapStore(args.maps_dir)
    store.check_name(args.map)
    if args.format != "binary":
        raise UsageError("--format text is for landmark maps; a hybrid map's node maps are "
                         "binary (drop --format)")
    if args.auto and not args.sim:
        raise UsageError("--auto drives a simulator route; use it with --sim WORLD")
    if not args.auto and args.view is None and not sys.stdin.isatty():
        raise UsageError("keyboard teleop needs a terminal on stdin; with --sim pass --auto "
                         "to let a scripted operator drive the world's route, or drive from "
                         "the --view page")
    typed = parse_edge_lengths(args.edge_length)
    explored = _explored(store, args.map)
    check_target(store, args.map, overwrite=args.overwrite, completing=explored is not None)
    recorded: dict[str, str] = {}
    if explored is not None:
        for edge in explored.edges.values():
            typed.setdefault(edge.name, edge.length_m)
            recorded[edge.name] = edge.recorded
    hz = rate_hz(args)
    plant = build_plant(args)
    extractor = make_extractor(args)
    device = args.device
    teacher = HybridTeacher(
        args.map,
        lambda node: Teacher(extractor, TeachConfig(), name=node, device=None),
        make_path_navigator(args.method, device=device, acquire="auto"),
        scheme=extractor.scheme,
    )
    try:
        if args.auto:
            route = _hybrid_route(plant, args.route)
            if route.primitives[0].kind == "edge":
                # path following starts on the path: put the robot down where the route
                # starts, as its operator would, wherever the world's own start is
                plant.carry(route.start_pose)
            navigator: Any = ScriptedHybridOperator(
                teacher, route.primitives, lambda: plant.true_pose,
                lambda t, waypoints: ScriptedOperator(t, waypoints, lambda: plant.true_pose),
                typed_lengths=typed, carry=plant.carry,
                end_pose=lambda prim: edge_end_pose(plant.world, prim))
            log = run(navigator, plant, rate_hz=hz, max_time_s=math.inf,
                      sinks=build_sinks(args, _status) + view_sinks(args, plant=plant),
                      meta={"map": args.map})
        else:
            print("teach --hybrid: l=landmarks p=path t=typed edge e=end primitive  "
                  "up/left/right/space drive  q=save and quit", file=sys.stderr)
            view, fd = teleop_inputs(args, plant, HYBRID_ACTIONS)
            teleop = HybridKeyboardTeleop(teacher, fd, nodes=args.nodes, typed=typed,
                                          pace_s=args.period if args.sim else None,
                                          extra=view.take_actions if view else None)
            sinks = build_sinks(args, _status) + ([view] if view else [])
            log = run_teleop(teacher, plant, hz, teleop, sinks, {"map": args.map})
    finally:
        close_plant(plant)
    if report_interrupted(log, f"teach of hybrid map {args.map!r}"):
        return 130
    if log.stop_reason == "failed":
        print(f"exanav teach: {teacher.failure}; saving the route taught before it",
              file=sys.stderr)
    tmap = teacher.finish() if not args.auto else (navigator.result or teacher.finish())
    if recorded:
        from dataclasses import replace

        tmap.edges = {k: replace(e, recorded=recorded.get(k, e.recorded))
                      for k, e in tmap.edges.items()}
    saved = save_map(store, args.map, lambda s, name: s.save_topological(name, tmap),
                     what="hybrid map")
    info = store.hybrid_info(args.map).as_dict()
    if args.json:
        from exanav.pipeline.cli.common import print_json

        print_json({**info, "backup": saved.backup})
    else:
        kinds = ", ".join(f"{s['kind']} {s['name']}" for s in info["route"])
        print(f"saved hybrid map {args.map}: {kinds}; {info['path_length_m']:.2f} m of path, "
              f"{info['landmark_length_m']:.2f} m of landmarks, {info['bytes']} bytes -> "
              f"{saved.path}" + (f"; {saved.note}" if saved.note else ""))
    return 0 if log.stop_reason != "failed" else 1


def _hybrid_route(plant: Any, name: str | None) -> Any:
    routes = plant.world.routes
    if name is not None:
        route = plant.route(name)
        if not route.primitives:
            raise ValueError(f"--route {name}: route has no hybrid primitives; choose one of "
                             f"{[n for n, r in routes.items() if r.primitives]}")
        return route
    for route in routes.values():
        if route.primitives:
            return route
    raise ValueError(f"world {plant.world.spec.name!r} has no route with hybrid primitives; "
                     "teach by keyboard or add 'primitives' to a route")
