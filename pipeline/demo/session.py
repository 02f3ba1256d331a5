"""The demo's two runs in the simulator: a scripted hybrid teach, then a replay for loops.

The teach and the replay are the hybrid experiment's own (:mod:`exanav.pipeline.experiments.hybrid`:
:func:`teach_hybrid`, :func:`replay_hybrid`); this module starts them at the route's first
waypoint, keeps what the report shows (both trajectories, the odometric pose of the replay,
per-stage timings by primitive, a few overlays) and measures the final error of each loop.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np

from exanav.maps.topological import TopologicalMap
from exanav.pipeline.experiments.hybrid import (
    HybridSettings,
    loop_ends,
    replay_hybrid,
    replay_navigator,
    rest,
    teach_hybrid,
)
from exanav.pipeline.experiments.landmarks import default_extractor, make_sim
from exanav.robot.sim.offset import pose_right_of
from exanav.robot.types import Pose2D

if TYPE_CHECKING:
    from exanav.pipeline.view import LiveView

__all__ = [
    "DemoSettings",
    "Replayed",
    "Taught",
    "check_route",
    "replay_phase",
    "teach_phase",
]

#: Where along each edge of the first loop the path-following strip takes a frame, as
#: fractions of the edge's length.
STRIP_AT = (0.3, 0.8)


@dataclass(frozen=True)
class DemoSettings:
    """What the demo runs.

    Attributes
    ----------
    world, route : str
        Simulator world and a route of it with hybrid ``primitives``.
    loops : int
        Loops replayed (a closed route for more than 1).
    seed : int
        Seeds the teach (``1000 seed + 1``) and replay (``1000 seed + 2``) simulations.
    start_right_m : float
        The replay starts this far right of the taught start [m].
    edge_end : {"open-area", "odometry"}
        How the replay ends an edge (:class:`exanav.pipeline.hybrid.navigator.HybridNavigator`).
    map_name : str
        Name of the hybrid map written (``NAME.hmap`` and ``NAME.nodes/``).
    """

    world: str = "campus"
    route: str = "demo"
    loops: int = 3
    seed: int = 0
    start_right_m: float = 0.6
    edge_end: str = "open-area"
    map_name: str = "demo"

    def hybrid(self) -> HybridSettings:
        """Return the hybrid experiment's settings for this demo (0.3 m/s, 5 Hz, robust)."""
        return HybridSettings(world=self.world, route=self.route, loops=self.loops,
                              start_right_m=self.start_right_m, landmark_only=False,
                              edge_end=self.edge_end)


def check_route(settings: DemoSettings) -> Any:
    """Return the settings' route; ValueError naming the option and the fix if it cannot run."""
    from exanav.robot.sim import load_world

    spec = load_world(settings.world)
    hybrid = sorted(n for n, r in spec.routes.items() if r.primitives)
    route = spec.routes.get(settings.route)
    if route is None or not route.primitives:
        why = "is not a route" if route is None else "has no hybrid primitives"
        raise ValueError(f"--route {settings.route}: {why} of world {settings.world!r}; "
                         f"choose one of {hybrid or 'none (add primitives to a route)'}")
    first, last = route.primitives[0], route.primitives[-1]
    begin = first.source if first.kind == "edge" else first.name
    end = last.target if last.kind == "edge" else last.name
    if settings.loops > 1 and begin != end:
        raise ValueError(f"--loops {settings.loops}: route {settings.route!r} is open (it "
                         f"starts at {begin!r} and ends at {end!r}); use --loops 1 or a "
                         "closed route")
    return route


# ----------------------------------------------------------------------------- recording
class _Recorder:
    """A sink that keeps poses, per-stage timings by primitive and the report's overlays.

    With a ``navigator`` (the replay's hybrid navigator) it also draws the overlays of the
    first loop: the path-following frames at :data:`STRIP_AT` of every edge, and for every
    node the landmark frame with the most histogram votes; ``progress`` hears of each loop.
    """

    def __init__(self, navigator: Any = None,
                 progress: Callable[[str], None] | None = None) -> None:
        self.navigator = navigator
        self.progress = progress
        self.true: list[Pose2D] = []
        self.odometry: list[Pose2D] = []
        self.timings: dict[str, list[dict[str, float]]] = {"edge": [], "node": []}
        self.strip: list[np.ndarray] = []
        self.nodes: dict[str, tuple[int, np.ndarray]] = {}
        self._taken: set[tuple[int, str, float]] = set()
        self._loop = 0
        self._t0 = time.perf_counter()

    def on_step(self, record: Any) -> None:
        out = record.output
        info = out.info
        if record.true is not None:
            self.true.append(record.true)
        if record.odometry is not None:
            self.odometry.append(record.odometry)
        kind = info.get("primitive")
        if kind in self.timings and out.timings_ms:
            self.timings[kind].append(dict(out.timings_ms))
        if self.navigator is None:
            return
        loop = int(info.get("loop", 0))
        if loop != self._loop and self.progress is not None:
            self.progress(f"replay: loop {self._loop + 1} of {self.navigator.loops} done "
                          f"({time.perf_counter() - self._t0:.0f} s)")
        self._loop = loop
        if loop == 0 and record.frame.size:
            self._keep_overlays(kind, record, info)

    def _keep_overlays(self, kind: str | None, record: Any, info: dict[str, Any]) -> None:
        from exanav.pipeline.hybrid.overlay import draw_hybrid_overlay

        out = record.output
        if kind == "edge":
            length = float(info.get("edge_length_m") or 0.0)
            done = float(info.get("edge_distance_m", 0.0))
            for frac in STRIP_AT:
                key = (int(info.get("step", 0)), str(info.get("name")), frac)
                if length > 0 and done >= frac * length and key not in self._taken:
                    self._taken.add(key)
                    self.strip.append(draw_hybrid_overlay(record.frame, self.navigator, out))
        elif kind == "node" and "features" in out.timings_ms:
            prim = self.navigator.current
            corr = getattr(prim.navigator, "last_correction", None) if prim else None
            votes = 0 if corr is None else int(corr.histogram.n)
            name = str(info.get("name"))
            if votes > self.nodes.get(name, (-1, None))[0]:
                self.nodes[name] = (votes, draw_hybrid_overlay(record.frame, self.navigator,
                                                               out))

    def close(self) -> None:
        """Nothing to release."""


# ---------------------------------------------------------------------------------- phases
@dataclass
class Taught:
    """The teach run: the map, where it started and ended, and the true trajectory."""

    settings: DemoSettings
    route: Any
    start: Pose2D
    tmap: TopologicalMap
    end: Pose2D
    poses: list[Pose2D]
    frames: int
    wall_s: float


@dataclass
class Replayed:
    """The replay run: status, loop errors, trajectories, timings and overlays."""

    start: Pose2D
    status: str
    failure: str | None
    loop_ends: list[Pose2D]
    loop_errors_m: list[float]
    true: list[Pose2D]
    odometry: list[Pose2D]
    timings: dict[str, list[dict[str, float]]]
    strip: list[np.ndarray]
    node_views: dict[str, np.ndarray]
    handovers: list[dict[str, Any]] = field(default_factory=list)
    frames: int = 0
    wall_s: float = 0.0


def teach_phase(settings: DemoSettings, *, device: str | None,
                view: LiveView | None = None) -> Taught:
    """Teach the route with the scripted hybrid operator, from the route's first waypoint.

    Parameters
    ----------
    settings : DemoSettings
    device : str or None
        Warp device of the renderer, the path follower and the landmark matching.
    view : exanav.pipeline.view.LiveView, optional
        Shows the teach (the frame under its status banner); it keeps serving after
        the phase (the caller closes it).
    """
    t0 = time.perf_counter()
    route = check_route(settings)
    start = route.start_pose
    sim = make_sim(settings.world, 1000 * settings.seed + 1, device, start=start)
    recorder = _Recorder()
    sinks = [recorder] if view is None else [recorder, view.run_sink()]
    tmap = teach_hybrid(sim, settings.hybrid(), settings.map_name, device=device,
                        extractor=default_extractor(), sinks=sinks)
    end = rest(sim, 1.0 / settings.hybrid().rate_hz)
    return Taught(settings, route, start, tmap, end, recorder.true, len(recorder.true),
                  time.perf_counter() - t0)


def replay_phase(taught: Taught, *, device: str | None,
                 progress: Callable[[str], None] | None = None,
                 view: LiveView | None = None) -> Replayed:
    """Replay the taught map for the settings' loops from the offset start.

    ``progress`` is called with a line as each loop ends. ``view``, a
    :class:`exanav.pipeline.view.LiveView`, shows the replay's hybrid overlay; it keeps
    serving after the phase (the caller closes it).
    """
    t0 = time.perf_counter()
    settings = taught.settings
    hybrid = settings.hybrid()
    start = pose_right_of(taught.start, settings.start_right_m)
    sim = make_sim(settings.world, 1000 * settings.seed + 2, device, start=start)
    extractor = default_extractor()
    nav = replay_navigator(sim, taught.tmap, hybrid, device=device, extractor=extractor)
    recorder = _Recorder(nav, progress)
    sinks: list[Any] = [recorder]
    if view is not None:
        from exanav.pipeline.hybrid.overlay import draw_hybrid_overlay

        sinks.append(view.run_sink(lambda r: draw_hybrid_overlay(r.frame, nav, r.output)))
    log, trace = replay_hybrid(sim, taught.tmap, hybrid, device=device, extractor=extractor,
                               navigator=nav, sinks=sinks)
    final = rest(sim, 1.0 / hybrid.rate_hz)
    ends = loop_ends(trace, taught.tmap, settings.loops, final)
    errors = [math.hypot(p.x - taught.end.x, p.y - taught.end.y) for p in ends]
    return Replayed(
        start=start, status=log.stop_reason, failure=log.meta.get("failure"), loop_ends=ends,
        loop_errors_m=errors, true=recorder.true, odometry=recorder.odometry,
        timings=recorder.timings, strip=recorder.strip,
        node_views={name: img for name, (_, img) in recorder.nodes.items()},
        handovers=list(nav.handovers), frames=len(log.t), wall_s=time.perf_counter() - t0,
    )
