"""Chapter 7 experiments in simulation: teach a hybrid route, replay it for loops, measure.

In the ``pavilion`` world (thesis 7.3 and 7.4: a 68 m loop of two conjoined sides followed
by segmentation, a 26 m straight out, a 180 degree bend and a 26 m straight back, and two
conjoined sides across an open plaza, taught with landmarks), a scripted operator teaches
the route of thesis 7.2: the path is followed by segmentation and its odometric length
recorded, the plaza is taught with landmarks (two turn-move segments back to the start).
The robot then replays the route for ``loops`` loops from ``start_right_m`` to the right
of the taught start (thesis 7.4: 0.6 m, 3 loops), with another odometry error draw and
another appearance. The same route is also taught and replayed with landmarks alone
(chapter 5), for the map size and the straight-edge comparison of 7.1. ``--set
world=plaza`` runs the ``plaza`` world's loop, whose straight is 30 m (75.8 m in all).

``exanav experiment hybrid [--seed N] [--json]`` prints::

    {"experiment": "hybrid", "path_length_m": L, "loops": [{"final_error_m": e}, ...],
     "map_bytes": b, "landmark_only_map_bytes": b0, "straight": {...}, "sides": [...], ...}

Measures, from the simulator's ground truth:

* ``loops[k].final_error_m``: distance between the robot's true position at the end of
  loop k (where the plaza's landmark map ends) and where the taught route ended [m];
* ``map_bytes``: the hybrid map's files (manifest and node maps); ``landmark_only_map_bytes``
  the binary landmark map of the same route taught with landmarks alone;
* ``straight``: lateral distance from the centre line of the route's first straight, for
  the hybrid replay and the landmark-only replay, after the first ``settle_m`` of it [m];
* ``sides``: the true position at the end of each side of every loop (the two straights,
  the bend, the plaza's segments), for the Monte Carlo of 7.3 over seeds
  (``bench/hybrid_report.py`` draws figure 7.1 from them).

``--set explore=true`` measures the edge by exploring (:mod:`exanav.pipeline.hybrid.explore`)
instead of teaching it; the operator then teaches only the plaza.
"""

from __future__ import annotations

import logging
import math
import tempfile
from collections.abc import Iterable
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np

from exanav.maps.io import dumps_binary
from exanav.maps.landmarks import Route
from exanav.maps.topological import TopologicalMap
from exanav.pipeline.experiments import Experiment
from exanav.pipeline.experiments.landmarks import default_extractor, make_sim, replay_config
from exanav.pipeline.experiments.params import parameters_of, settings_of
from exanav.pipeline.hybrid.heading import ENTRY_WINDOW_M
from exanav.pipeline.landmarks.features import FeatureExtractor
from exanav.pipeline.landmarks.replay import Replayer
from exanav.pipeline.landmarks.teach import TeachConfig, Teacher
from exanav.robot.sim.offset import pose_right_of
from exanav.robot.types import Command, Pose2D

if TYPE_CHECKING:
    from exanav.pipeline.hybrid.navigator import HybridNavigator
    from exanav.pipeline.runner import Sink

__all__ = ["EXPERIMENTS", "HybridSettings", "first_straight", "loop_ends", "replay_hybrid",
           "replay_navigator", "replay_progress", "rest", "run_hybrid", "teach_hybrid",
           "teach_progress"]

_log = logging.getLogger(__name__)


@dataclass(frozen=True)
class HybridSettings:
    """The setup of the hybrid experiment.

    Attributes
    ----------
    world, route : str
        Simulator world and the route whose ``primitives`` say how it is taught.
    loops : int
        Loops replayed (thesis 7.4: 3).
    start_right_m : float
        The replay starts this far right of the taught start [m] (thesis: 0.6).
    rate_hz : float
        Camera and control rate [Hz] (5, as the chapter-5 experiments).
    latency_s : float
        Frame-to-command latency in simulated time [s].
    speed_m_s : float
        Teach and landmark-replay forward speed [m/s].
    method : str
        Path follower preset.
    straight : tuple of float, optional
        ``(x_from, x_to)`` [m]: the part of the first straight (y = 0) where lateral
        errors are measured. By default the route's first edge's first straight, from the
        start to 1 m before the bend (:func:`first_straight`).
    settle_m : float
        Metres of the straight, after ``x_from``, that the offset start may use to settle.
    landmark_only : bool
        Also teach and replay the route with landmarks alone (map size, straight edge).
    explore : bool
        Measure the edges by exploring instead of teaching them.
    edge_end : {"open-area", "odometry"}
        How the replay ends an edge (:class:`~exanav.pipeline.hybrid.navigator.HybridNavigator`):
        at the open area when it is in sight near the recorded length, or by odometry
        alone (the thesis).
    max_time_s : float
        Simulated time limit of each run [s].
    entry_window_m : float
        Metres of an edge's end whose median odometric heading a node after it is taught
        and replayed from (:class:`~exanav.pipeline.hybrid.heading.PathHeading`).
    """

    world: str = "pavilion"
    route: str = "loop"
    loops: int = 3
    start_right_m: float = 0.6
    rate_hz: float = 5.0
    latency_s: float = 0.05
    speed_m_s: float = 0.3
    method: str = "robust"
    straight: tuple[float, float] | None = None
    settle_m: float = 5.0
    landmark_only: bool = True
    explore: bool = False
    edge_end: str = "open-area"
    max_time_s: float = 3000.0
    entry_window_m: float = ENTRY_WINDOW_M

    def __post_init__(self) -> None:
        """Validate; errors name the field, its value and the fix."""
        if int(self.loops) != self.loops or self.loops < 1:
            raise ValueError(f"loops={self.loops!r} must be an integer >= 1")
        for name in ("rate_hz", "speed_m_s", "max_time_s", "entry_window_m"):
            value = getattr(self, name)
            if not (isinstance(value, int | float) and math.isfinite(value) and value > 0):
                raise ValueError(f"{name}={value!r} must be a number > 0")
        for name in ("latency_s", "settle_m"):
            value = getattr(self, name)
            if not (isinstance(value, int | float) and math.isfinite(value) and value >= 0):
                raise ValueError(f"{name}={value!r} must be a number >= 0")
        if not (isinstance(self.start_right_m, int | float)
                and math.isfinite(self.start_right_m) and abs(self.start_right_m) <= 0.9):
            raise ValueError(f"start_right_m={self.start_right_m!r} must be within the 2 m "
                             "path: a number in [-0.9, 0.9] m")
        if self.edge_end not in ("open-area", "odometry"):
            raise ValueError(f"edge_end={self.edge_end!r} must be 'open-area' or 'odometry'")
        if self.straight is not None and not self.straight[1] > self.straight[0]:
            raise ValueError(f"straight={self.straight!r} must be (x_from, x_to), x_to > x_from")


# ------------------------------------------------------------------------- building blocks
def _path_navigator(method: str, device: str | None, latency_frames: int):
    from exanav.pipeline.path_following.navigator import make_path_navigator

    return make_path_navigator(method, device=device, acquire="auto",
                               frame_delay=latency_frames)


def rest(sim: Any, dt: float, n: int = 5) -> Pose2D:
    """Let the robot come to rest; return where it stopped."""
    for _ in range(n):
        sim.step(Command.stop(), dt)
    return sim.true_pose


class _Trace:
    """A sink that keeps the true pose of every frame and the frames of hand-overs."""

    def __init__(self, sim: Any) -> None:
        self.sim = sim
        self.poses: list[Pose2D] = []
        self.events: list[tuple[int, str, Any]] = []
        self._segment: tuple[int, int] | None = None

    def on_step(self, record: Any) -> None:
        out = record.output
        self.poses.append(self.sim.true_pose)
        info = out.info
        if "handover" in info:
            self.events.append((len(self.poses) - 1, info["handover"], info.get("loop")))
        inner = info.get("inner", info)
        seg = (inner.get("loop", 0), inner.get("segment")) if "segment" in inner else None
        if seg is not None and seg != self._segment:
            if self._segment is not None:
                self.events.append((len(self.poses) - 1, "segment", seg))
            self._segment = seg

    def close(self) -> None:
        """Nothing to release."""


# ---------------------------------------------------------------------------------- phases
def teach_progress(primitives: int, label: str = "teach") -> Sink:
    """Return a progress sink for a scripted hybrid teach of ``primitives`` route steps.

    The share done is the steps already taught (the teacher's ``steps`` counts the one
    being taught too); the note names the step being taught.
    """
    from exanav.pipeline.sinks import ProgressSink

    total = max(int(primitives), 1)

    def fraction(record: Any) -> float:
        return max(int(record.output.info.get("steps", 0)) - 1, 0) / total

    def where(record: Any) -> str:
        info = record.output.info
        step = min(int(info.get("steps", 0)), total)
        kind, name = info.get("primitive"), info.get("name")
        return f"{label} step {max(step, 1)}/{total}" + (f" {kind} {name}" if kind else "")

    return ProgressSink(where, fraction=fraction, label=label)


def replay_progress(tmap: TopologicalMap, loops: int, label: str = "replay") -> Sink:
    """Return a progress sink for a hybrid replay of ``tmap`` for ``loops`` loops.

    The share done is the route steps finished over all loops, read from the
    navigator's ``loop`` and ``step`` in each cycle's status.
    """
    from exanav.pipeline.sinks import ProgressSink

    n = max(len(tmap.route), 1)
    loops = max(int(loops), 1)

    def fraction(record: Any) -> float:
        info = record.output.info
        return (int(info.get("loop", 0)) * n + int(info.get("step", 0))) / (loops * n)

    def where(record: Any) -> str:
        info = record.output.info
        loop = min(int(info.get("loop", 0)) + 1, loops)
        step = int(info.get("step", 0)) + 1
        kind, name = info.get("primitive"), info.get("name")
        return (f"{label} loop {loop}/{loops} step {step}/{n}"
                + (f" {kind} {name}" if kind else ""))

    return ProgressSink(where, fraction=fraction, label=label)


def teach_hybrid(sim: Any, settings: HybridSettings, name: str, *, device: str | None,
                 extractor: FeatureExtractor, typed: dict[str, float] | None = None,
                 sinks: Iterable[Sink] = ()) -> TopologicalMap:
    """Teach the world route's primitives with the scripted operator; return the map.

    ``sinks`` see every frame of the teach (the demo keeps the taught trajectory).
    """
    from exanav.pipeline.hybrid.teach import HybridTeacher, ScriptedHybridOperator, edge_end_pose
    from exanav.pipeline.landmarks.operator import ScriptedOperator
    from exanav.pipeline.runner import run

    route = sim.route(settings.route)
    period = 1.0 / settings.rate_hz
    frames_late = int(settings.latency_s // period)
    teacher = HybridTeacher(
        name,
        lambda node: Teacher(extractor, TeachConfig(forward_speed_m_s=settings.speed_m_s),
                             name=node, device=device),
        _path_navigator(settings.method, device, frames_late),
        scheme=extractor.scheme, entry_window_m=settings.entry_window_m,
    )
    operator = ScriptedHybridOperator(
        teacher, route.primitives, lambda: sim.true_pose,
        lambda t, waypoints: ScriptedOperator(t, waypoints, lambda: sim.true_pose),
        typed_lengths=typed, carry=sim.carry, end_pose=lambda p: edge_end_pose(sim.world, p),
    )
    log = run(operator, sim, rate_hz=settings.rate_hz, latency_s=settings.latency_s,
              max_time_s=settings.max_time_s, sinks=sinks)
    if operator.result is None:
        raise RuntimeError(f"hybrid teach did not finish ({log.stop_reason}): "
                           f"{teacher.failure or 'time limit'}")
    return operator.result


def explore_edges(sim: Any, settings: HybridSettings, *, device: str | None) -> dict[str, float]:
    """Explore every edge of the route by path following; return the measured lengths."""
    from exanav.pipeline.hybrid.explore import Explorer
    from exanav.pipeline.hybrid.teach import edge_end_pose
    from exanav.pipeline.progress import task
    from exanav.pipeline.runner import run
    from exanav.pipeline.sinks import ProgressSink

    lengths = {}
    edges = [p for p in sim.route(settings.route).primitives if p.kind == "edge"]
    with task("explore", total=len(edges) or None, unit="edges"):
        for prim in edges:
            explorer = Explorer(_path_navigator(settings.method, device, 0), source=prim.source,
                                target=prim.target, edge=prim.name)
            progress = ProgressSink(lambda _r, name=prim.name: f"explore edge {name}",
                                    label="explore")
            run(explorer, sim, rate_hz=settings.rate_hz, latency_s=settings.latency_s,
                max_time_s=settings.max_time_s, sinks=[progress])
            if explorer.length_m is None:
                raise RuntimeError(f"exploring edge {prim.name!r} found no open area: "
                                   f"{explorer.failure or 'time limit'}")
            lengths[prim.name] = explorer.length_m
            sim.carry(edge_end_pose(sim.world, prim))  # on to the next edge's start, by hand
    return lengths


def replay_navigator(sim: Any, tmap: TopologicalMap, settings: HybridSettings, *,
                     device: str | None, extractor: FeatureExtractor) -> HybridNavigator:
    """Return the hybrid navigator that replays ``tmap`` in ``sim`` for ``settings.loops``."""
    from exanav.pipeline.hybrid.navigator import make_hybrid_navigator

    period = 1.0 / settings.rate_hz
    return make_hybrid_navigator(
        tmap, extractor, replay_config(settings.speed_m_s),
        _path_navigator(settings.method, device, int(settings.latency_s // period)),
        loops=settings.loops, clock=lambda: sim.time_s, device=device,
        edge_end=settings.edge_end, entry_window_m=settings.entry_window_m,
    )


def replay_hybrid(sim: Any, tmap: TopologicalMap, settings: HybridSettings, *,
                  device: str | None, extractor: FeatureExtractor,
                  navigator: HybridNavigator | None = None, sinks: Iterable[Sink] = (),
                  ) -> tuple[Any, _Trace]:
    """Replay ``tmap`` for ``settings.loops`` loops; return the run log and the trace.

    ``navigator`` is one from :func:`replay_navigator` when a sink draws from it (the
    demo's overlays); by default it is built here. ``sinks`` see every frame too.
    """
    from exanav.pipeline.runner import run

    nav = navigator or replay_navigator(sim, tmap, settings, device=device,
                                        extractor=extractor)
    trace = _Trace(sim)
    log = run(nav, sim, rate_hz=settings.rate_hz, latency_s=settings.latency_s,
              max_time_s=settings.max_time_s, sinks=[trace, *sinks])
    log.meta["failure"] = nav.failure
    return log, trace


def replay_landmarks(sim: Any, route: Route, settings: HybridSettings, loops: int, *,
                     device: str | None, extractor: FeatureExtractor) -> tuple[Any, _Trace]:
    """Replay a landmark-only route (chapter 5) for ``loops`` loops."""
    from exanav.pipeline.runner import run
    from exanav.pipeline.sinks import ProgressSink

    rep = Replayer(route, extractor, replay_config(settings.speed_m_s), device=device,
                   clock=lambda: sim.time_s, loops=loops)
    trace = _Trace(sim)
    n = len(route.segments)
    progress = ProgressSink(
        lambda _r: f"landmark replay loop {min(rep.loop + 1, loops)}/{loops}",
        fraction=lambda _r: (rep.loop * n + min(rep.segment_index, n)) / (loops * max(n, 1)),
        label="landmark replay")
    log = run(rep, sim, rate_hz=settings.rate_hz, latency_s=settings.latency_s,
              max_time_s=settings.max_time_s, sinks=[trace, progress])
    return log, trace


# -------------------------------------------------------------------------------- measures
def loop_ends(trace: _Trace, tmap: TopologicalMap, loops: int, final: Pose2D) -> list[Pose2D]:
    """Return the true pose where each loop ended (the last: where the robot came to rest).

    A loop ends at the hand-over from the route's last step to its first.
    """
    last, first = tmap.route[-1], tmap.route[0]
    closing = f"{last.kind} {last.name} -> {first.kind} {first.name}"
    ends = [trace.poses[i] for i, text, _ in trace.events
            if isinstance(text, str) and closing in text.split("; ")]
    return [*ends, final][:loops]


def straight_errors(poses: list[Pose2D], straight: tuple[float, float], settle_m: float,
                    y_line: float = 0.0) -> dict[str, float | None]:
    """Lateral error [m] on the straight ``x_from + settle_m <= x <= x_to`` at y = y_line.

    Only the first pass (the first loop) is measured: the poses up to the first time the
    robot leaves the straight's far end.
    """
    a, b = straight
    ys: list[float] = []
    for p in poses:
        if p.x > b:
            break
        if a + settle_m <= p.x <= b and abs(p.y - y_line) < 2.5 and math.cos(p.theta) > 0:
            ys.append(p.y - y_line)
    if not ys:
        return {"lateral_rms_m": None, "lateral_max_m": None, "samples": 0}
    y = np.abs(np.asarray(ys))
    return {"lateral_rms_m": float(np.sqrt(np.mean(y * y))), "lateral_max_m": float(y.max()),
            "samples": len(ys)}


def first_straight(sim: Any, route: str) -> tuple[float, float, float]:
    """Return ``(x_from, x_to, bend_x)`` of the first straight of ``route``'s first edge [m].

    The straight runs along y = 0 from the route's start to the path's first bend, at
    ``bend_x``; lateral errors are measured from the start to 1 m before the bend.
    """
    edge = next((p for p in sim.route(route).primitives if p.kind == "edge"), None)
    if edge is None:
        raise ValueError(f"route={route!r} has no edge: the straight-edge measure needs one")
    surface = next(s for s in sim.world.spec.surfaces if s.name == edge.path)
    bend_x = float(np.asarray(surface.points, np.float64)[1, 0])
    x_from = float(sim.route(route).waypoints[0, 0])
    if not bend_x - 1.0 > x_from:
        raise ValueError(f"route={route!r}: its first path leg is too short to measure")
    return x_from, bend_x - 1.0, bend_x


def _side_points(trace: _Trace, bend_x: float) -> list[dict[str, Any]]:
    """Return the true positions at the end of every side, in order.

    The sides: the straight out and the bend (crossings of ``x = bend_x``), the straight
    back (the edge's end) and each of the plaza's landmark segments.
    """
    out: list[dict[str, Any]] = []
    side = 0
    loop = 0
    for k in range(1, len(trace.poses)):
        p0, p1 = trace.poses[k - 1], trace.poses[k]
        if (p0.x - bend_x) * (p1.x - bend_x) <= 0 and p0.x != p1.x and abs(p1.y - 2.5) < 4:
            out.append({"loop": loop, "side": "straight out" if p1.x > p0.x else "bend",
                        "x": p1.x, "y": p1.y})
        for i, text, seg in trace.events:
            if i != k:
                continue
            if isinstance(text, str) and text.startswith("edge"):
                out.append({"loop": loop, "side": "straight back", "x": p1.x, "y": p1.y})
            elif text == "segment" and seg is not None:
                out.append({"loop": loop, "side": f"plaza {side + 1}", "x": p1.x, "y": p1.y})
                side += 1
            elif isinstance(text, str) and text.startswith("node") and (
                    "-> edge" in text or "-> end" in text):
                out.append({"loop": loop, "side": f"plaza {side + 1}", "x": p1.x, "y": p1.y})
                loop += 1
                side = 0
    return out


# ------------------------------------------------------------------------------ experiment
def run_hybrid(seed: int = 0, device: str | None = None, **options: Any) -> dict[str, Any]:
    """Teach, replay for loops, and compare with landmarks alone (``exanav experiment hybrid``).

    Parameters
    ----------
    seed : int
        Seeds the teach and replay simulations (odometry errors, sensor noise).
    device : str, optional
        Warp device.
    **options
        :class:`HybridSettings` fields.

    Returns
    -------
    dict
        See the module notes.
    """
    from exanav.pipeline.progress import task

    settings = settings_of(HybridSettings, options, tuples=("straight",))
    phases = 2 + int(settings.explore) + 2 * int(settings.landmark_only)
    with task("experiment hybrid", total=phases, unit="phases"):  # each phase's run a unit
        return _run_hybrid(settings, seed, device)


def _run_hybrid(settings: HybridSettings, seed: int, device: str | None) -> dict[str, Any]:
    from exanav.maps.store import MapStore

    extractor = default_extractor()
    teach_sim = make_sim(settings.world, 1000 * seed + 1, device)
    start = teach_sim.true_pose
    world_route = teach_sim.route(settings.route)
    typed = None
    if settings.explore:
        typed = explore_edges(make_sim(settings.world, 1000 * seed + 5, device), settings,
                              device=device)
    tmap = teach_hybrid(teach_sim, settings, "hybrid", device=device, extractor=extractor,
                        typed=typed, sinks=[teach_progress(len(world_route.primitives))])
    if typed:  # lengths measured by exploring, not typed by a person
        from dataclasses import replace

        tmap.edges = {k: replace(e, recorded="explored") if k in typed else e
                      for k, e in tmap.edges.items()}
    teach_end = rest(teach_sim, 1.0 / settings.rate_hz)
    with tempfile.TemporaryDirectory() as tmp:
        store = MapStore(tmp)
        store.save_topological("hybrid", tmap)
        map_bytes = int(store.hybrid_info("hybrid").as_dict()["bytes"])
    result: dict[str, Any] = {
        "experiment": "hybrid",
        "seed": seed,
        "world": settings.world,
        "path_length_m": tmap.length_m * settings.loops,
        "route_length_m": tmap.length_m,
        "world_route_length_m": world_route.length_m,
        "edges": [{"name": e.name, "from": e.source, "to": e.target, "length_m": e.length_m,
                   "recorded": e.recorded} for e in tmap.edges.values()],
        "map_bytes": map_bytes,
        "edge_end": settings.edge_end,
        "teach_end": [teach_end.x, teach_end.y],
    }
    sim = make_sim(settings.world, 1000 * seed + 2, device,
               start=pose_right_of(start, settings.start_right_m))
    log, trace = replay_hybrid(sim, tmap, settings, device=device, extractor=extractor,
                               sinks=[replay_progress(tmap, settings.loops)])
    final = rest(sim, 1.0 / settings.rate_hz)
    ends = loop_ends(trace, tmap, settings.loops, final)
    result["loops"] = [{"loop": k + 1, "final_error_m": math.hypot(p.x - teach_end.x,
                                                                   p.y - teach_end.y)}
                       for k, p in enumerate(ends)]
    result["status"] = log.stop_reason
    result["failure"] = log.meta.get("failure")
    x_from, x_to, bend_x = first_straight(teach_sim, settings.route)
    result["sides"] = _side_points(trace, bend_x)
    line = settings.straight or (x_from, x_to)
    straight = {"hybrid": straight_errors(trace.poses, line, settings.settle_m)}
    if settings.landmark_only:
        only = _landmark_only(settings, seed, device, extractor, start, world_route, line)
        result["landmark_only_map_bytes"] = only.pop("map_bytes")
        result["map_ratio"] = result["landmark_only_map_bytes"] / max(map_bytes, 1)
        straight["landmark_only"] = only.pop("straight")
        result["landmark_only"] = only
    result["straight"] = straight
    return result


def _landmark_only(settings: HybridSettings, seed: int, device: str | None,
                   extractor: FeatureExtractor, start: Pose2D, world_route: Any,
                   line: tuple[float, float]) -> dict[str, Any]:
    """Teach the same route with landmarks alone and replay one loop of it."""
    from exanav.pipeline.experiments.landmarks import teach_route

    sim = make_sim(settings.world, 1000 * seed + 3, device)
    teacher = Teacher(extractor, TeachConfig(forward_speed_m_s=settings.speed_m_s),
                      name="landmarks", device=device)
    route = teach_route(sim, world_route.waypoints, teacher, dt=1.0 / settings.rate_hz)
    end = rest(sim, 1.0 / settings.rate_hz)
    replay_sim = make_sim(settings.world, 1000 * seed + 4, device,
                      start=pose_right_of(start, settings.start_right_m))
    log, trace = replay_landmarks(replay_sim, route, settings, 1, device=device,
                                  extractor=extractor)
    final = rest(replay_sim, 1.0 / settings.rate_hz)
    return {
        "map_bytes": len(dumps_binary(route)),
        "landmarks": route.n_landmarks,
        "segments": len(route.segments),
        "status": log.stop_reason,
        "final_error_m": math.hypot(final.x - end.x, final.y - end.y),
        "straight": straight_errors(trace.poses, line, settings.settle_m),
    }


def _table(result: dict[str, Any]) -> str:
    lines = [f"hybrid: {result['world']} route {result['route_length_m']:.1f} m x "
             f"{len(result['loops'])} loops, seed {result['seed']}, status {result['status']}"]
    for e in result["edges"]:
        lines.append(f"  edge {e['name']}: {e['from']} -> {e['to']}, {e['length_m']:.2f} m "
                     f"({e['recorded']})")
    for loop in result["loops"]:
        lines.append(f"  loop {loop['loop']}: final error {loop['final_error_m']:.3f} m")
    if result.get("failure"):
        lines.append(f"  failure: {result['failure']}")
    lines.append(f"  map {result['map_bytes']} bytes")
    if "landmark_only_map_bytes" in result:
        lines.append(f"  landmark-only map {result['landmark_only_map_bytes']} bytes "
                     f"({result['map_ratio']:.1f} x the hybrid map)")
    for kind, s in result["straight"].items():
        if s["lateral_rms_m"] is not None:
            lines.append(f"  straight, {kind}: lateral rms {s['lateral_rms_m']:.3f} m, "
                         f"max {s['lateral_max_m']:.3f} m ({s['samples']} frames)")
    return "\n".join(lines)


EXPERIMENTS = {
    "hybrid": Experiment(
        "hybrid",
        "hybrid teach and replay of the 68 m pavilion loop: 3 loops from 0.6 m off (thesis 7.4)",
        run_hybrid, _table, parameters_of(HybridSettings),
    ),
}
