"""Chapter 5 experiments in simulation: teach a route, replay it, measure the final error.

Each experiment teaches a world's route with a scripted operator (who watches the robot
and drives it turn-move along the route's waypoints), then replays the map with the
landmark replayer (Algorithm 5) in a new run: another odometry error draw and another
appearance (time of day; pedestrians outdoors). It reports the distance between the
final true position of replay and of teach, and the same replay with the heading
correction off (odometry only).

``exanav experiment indoor|outdoor|convergence [--seed N] [--json]`` prints::

    {"experiment": NAME, "path_length_m": L, "loops": [{"final_error_m": e}, ...],
     "odometry_only_final_error_m": e0, ...}

Thesis figures (section 5.5): indoor 0.45 m (1.4 %) from the taught start and 0.93 m
(2.9 %) from 0.3 m to the right; outdoor 0.57 m (1.05 %); convergence < 0.05 m after 3
loops of a 5 m square started 1 m to the right.
"""

from __future__ import annotations

import logging
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np

from exanav.maps.landmarks import Route
from exanav.pipeline.experiments import Experiment
from exanav.pipeline.experiments.params import Parameter, parser_for
from exanav.pipeline.landmarks.features import FeatureExtractor, create
from exanav.pipeline.landmarks.operator import ScriptedOperator
from exanav.pipeline.landmarks.replay import ReplayConfig, Replayer
from exanav.pipeline.landmarks.teach import TeachConfig, Teacher
from exanav.pipeline.landmarks.uncertainty import limits
from exanav.pipeline.progress import task
from exanav.pipeline.runner import StepRecord, run
from exanav.pipeline.sinks import ProgressSink
from exanav.robot.sim.offset import pose_right_of
from exanav.robot.types import Command, Pose2D

__all__ = [
    "EXPERIMENTS",
    "Scenario",
    "default_extractor",
    "make_sim",
    "replay_config",
    "replay_route",
    "run_scenario",
    "teach_route",
]

_log = logging.getLogger(__name__)

FRAME_DT_S = 0.2  # camera and control period of the experiments [s] (5 Hz)
TEACH_SPEED_M_S = 0.3
REPLAY_SPEED_M_S = 0.3


def default_extractor() -> FeatureExtractor:
    """STAR + BRIEF on the 2x enlarged 320x240 simulator frame (see features.create)."""
    return create("star-brief", 600, threshold=10, upsample=2)


@dataclass(frozen=True)
class Scenario:
    """One experiment's setup.

    Attributes
    ----------
    world : str
        Simulator world (``robot/sim/worlds``).
    route : str or None
        Route name in the world (None: the first one).
    starts_right_m : tuple of float
        One replay per entry, started this far to the right of the taught start [m].
    loops : int
        Loops of the route per replay (closed routes).
    teach_appearance, replay_appearance : dict
        Keyword arguments of :class:`exanav.robot.sim.Appearance` for the two phases.
    waypoints : ndarray or None
        Override the route's waypoints (short test routes).
    """

    world: str
    route: str | None = None
    starts_right_m: tuple[float, ...] = (0.0,)
    loops: int = 1
    teach_appearance: dict = field(default_factory=dict)
    replay_appearance: dict = field(default_factory=dict)
    waypoints: np.ndarray | None = None


# ---------------------------------------------------------------------- scripted teach
def teach_route(
    sim: Any,
    waypoints: np.ndarray,
    teacher: Teacher,
    *,
    dt: float = FRAME_DT_S,
    max_steps: int = 20000,
    on_step: Callable[[Any], None] | None = None,
    segment_ends: list[Pose2D] | None = None,
) -> Route:
    """Drive ``sim`` along ``waypoints`` turn-move while ``teacher`` records.

    The scripted operator (:class:`~exanav.pipeline.landmarks.operator.ScriptedOperator`)
    sees the true pose (a person watching the robot): it turns on the spot towards the
    next waypoint, then drives forward, steering gently towards it, until the
    waypoint is reached along the leg; then it stops (closing the segment). It runs in
    :func:`exanav.pipeline.runner.run` at ``1 / dt`` Hz. The true pose at the end of each leg
    is appended to ``segment_ends`` if given.
    """
    if not (math.isfinite(dt) and dt > 0):
        raise ValueError(f"dt={dt!r} must be a positive control period in seconds")
    operator = ScriptedOperator(teacher, waypoints, lambda: sim.true_pose, max_steps=max_steps,
                                on_step=on_step, segment_ends=segment_ends)
    legs = len(operator.waypoints) - 1
    progress = ProgressSink(lambda _r: f"teach leg {min(operator.leg + 1, legs)}/{legs}",
                            fraction=lambda _r: operator.leg / legs, label="teach")
    log = run(operator, sim, rate_hz=1.0 / dt, max_time_s=math.inf, sinks=[progress])
    assert log.finished and operator.route is not None  # the operator bounds every phase
    return operator.route


# ----------------------------------------------------------------------------- replay
@dataclass
class ReplayTrace:
    """What one replay did: true poses at each loop and segment end, per-frame statuses."""

    loop_ends: list[Pose2D]
    statuses: dict[str, int]
    steps: int
    poses: list[tuple[float, float]]
    segment_ends: list[Pose2D] = field(default_factory=list)


class _TraceSink:
    """Collect a :class:`ReplayTrace` from the steps of a replay run."""

    POSE_EVERY = 5  # frames between two samples of the true trajectory

    def __init__(self, replayer: Replayer) -> None:
        self.replayer = replayer
        self.trace = ReplayTrace([], {}, 0, [])
        self._loop = 0
        self._where = (0, 0)

    def on_step(self, record: StepRecord) -> None:
        rep, trace, status = self.replayer, self.trace, record.output.status
        trace.steps += 1
        trace.statuses[status] = trace.statuses.get(status, 0) + 1
        if record.index and record.index % self.POSE_EVERY == 0:
            # the pose reached after the previous frame's command
            trace.poses.append((record.true.x, record.true.y))
        if (rep.loop, rep.segment_index) != self._where and status != "done":
            trace.segment_ends.append(record.true)
            self._where = (rep.loop, rep.segment_index)
        if rep.loop != self._loop:
            trace.loop_ends.append(record.true)
            self._loop = rep.loop

    def close(self) -> None:
        """Nothing to release."""


def replay_route(
    sim: Any,
    route: Route,
    extractor: FeatureExtractor,
    config: ReplayConfig,
    *,
    loops: int = 1,
    dt: float = FRAME_DT_S,
    max_steps: int = 40000,
    device: str | None = None,
    sinks: Sequence[Any] = (),
) -> ReplayTrace:
    """Replay ``route`` in ``sim`` with a :class:`Replayer` until it is done or stops.

    The replayer runs in :func:`exanav.pipeline.runner.run` at ``1 / dt`` Hz for at most
    ``max_steps`` frames; then the robot comes to rest (five stopped periods) and its
    final true pose ends both ``loop_ends`` and ``segment_ends``. ``sinks`` also see
    every step (:mod:`exanav.pipeline.sinks`).
    """
    if not (math.isfinite(dt) and dt > 0):
        raise ValueError(f"dt={dt!r} must be a positive control period in seconds")
    rep = Replayer(route, extractor, config, device=device, clock=lambda: sim.time_s, loops=loops)
    sink = _TraceSink(rep)
    n = len(route.segments)

    def replayed(_record: StepRecord) -> float:
        return (rep.loop * n + min(rep.segment_index, n)) / (loops * n)

    def where(_record: StepRecord) -> str:
        segment = min(rep.segment_index, n - 1) + 1
        return f"replay loop {min(rep.loop + 1, loops)}/{loops} segment {segment}/{n}"

    progress = ProgressSink(where, fraction=replayed, label="replay")
    log = run(rep, sim, rate_hz=1.0 / dt, max_time_s=max_steps * dt, sinks=[sink, progress, *sinks])
    trace = sink.trace
    if log.stop_reason == "time" and trace.steps % _TraceSink.POSE_EVERY == 0:
        trace.poses.append((sim.true_pose.x, sim.true_pose.y))
    # let the robot come to rest: the final position is where it stops
    for _ in range(5):
        sim.step(Command.stop(), dt)
    trace.loop_ends.append(sim.true_pose)
    trace.segment_ends.append(sim.true_pose)
    return trace


def _segment_errors(
    start: Pose2D, teach_ends: list[Pose2D], replay_ends: list[Pose2D]
) -> list[list[float]]:
    """(along, lateral) error [m] of each replayed segment end against the taught one.

    Along is measured in the taught segment's direction, lateral positive to its left.
    """
    n = len(teach_ends)
    out = []
    for k, p in enumerate(replay_ends):
        j = k % n
        a = teach_ends[j - 1] if j else start
        b = teach_ends[j]
        dx, dy = b.x - a.x, b.y - a.y
        norm = math.hypot(dx, dy) or 1.0
        ux, uy = dx / norm, dy / norm
        ex, ey = p.x - b.x, p.y - b.y
        out.append([ex * ux + ey * uy, ux * ey - uy * ex])
    return out


def make_sim(world: str, seed: int, device: str | None, appearance: dict | None = None,
             start: Pose2D | None = None):
    """Return a seeded simulation of ``world`` under ``appearance``, from ``start``."""
    from exanav.robot.sim import Appearance, Simulation

    return Simulation(
        world, seed=seed, device=device, appearance=Appearance(**(appearance or {})), start=start
    )


def replay_config(speed_m_s: float = REPLAY_SPEED_M_S) -> ReplayConfig:
    """Return the experiments' replay setting: Algorithm 5 plus the visual distance correction."""
    return ReplayConfig(
        speed_m_s=speed_m_s,
        lost_speed_m_s=0.15,
        hfov_rad=math.radians(66.0),
        visual_distance=True,
    )


def run_scenario(
    name: str,
    scenario: Scenario,
    *,
    seed: int = 0,
    device: str | None = None,
    extractor: FeatureExtractor | None = None,
    config: ReplayConfig | None = None,
    odometry_only: bool = True,
    algorithm5_only: bool = True,
) -> dict[str, Any]:
    """Teach, replay (once per start offset) and replay odometry-only; return the JSON.

    The replays in ``loops`` use Algorithm 5 plus the visual distance correction
    (:func:`exanav.pipeline.landmarks.replay.estimate_distance`); ``algorithm5_only`` repeats
    them with the odometric distance counter of the thesis, and the odometry-only replay
    turns the heading correction off as well.
    """
    config = config or replay_config()
    repeats = 2 if algorithm5_only and config.visual_distance else 1
    runs = 1 + repeats * len(scenario.starts_right_m) + int(odometry_only)
    with task(f"experiment {name}", total=runs, unit="runs"):  # teach and each replay
        return _run_scenario(name, scenario, seed=seed, device=device, extractor=extractor,
                             config=config, odometry_only=odometry_only,
                             algorithm5_only=algorithm5_only)


def _run_scenario(
    name: str,
    scenario: Scenario,
    *,
    seed: int,
    device: str | None,
    extractor: FeatureExtractor | None,
    config: ReplayConfig,
    odometry_only: bool,
    algorithm5_only: bool,
) -> dict[str, Any]:
    extractor = extractor or default_extractor()
    teach_sim = make_sim(scenario.world, 1000 * seed + 1, device, scenario.teach_appearance)
    world_route = (
        teach_sim.route(scenario.route)
        if scenario.route
        else next(iter(teach_sim.world.routes.values()))
    )
    waypoints = scenario.waypoints if scenario.waypoints is not None else world_route.waypoints
    start = teach_sim.true_pose
    teacher = Teacher(
        extractor, TeachConfig(forward_speed_m_s=TEACH_SPEED_M_S), name=name, device=device
    )
    teach_ends: list[Pose2D] = []
    route = teach_route(teach_sim, waypoints, teacher, segment_ends=teach_ends)
    teach_end = teach_sim.true_pose
    path_length = float(np.linalg.norm(np.diff(np.asarray(waypoints), axis=0), axis=1).sum())
    result: dict[str, Any] = {
        "experiment": name,
        "path_length_m": path_length * scenario.loops,
        "loops": [],
        "odometry_only_final_error_m": None,
        "seed": seed,
        "world": scenario.world,
        "scheme": extractor.scheme,
        "map": {
            "segments": len(route.segments),
            "landmarks": route.n_landmarks,
            "length_m": route.length_m,
        },
        "teach_end": [teach_end.x, teach_end.y],
    }
    result["method"] = "algorithm5+visual_distance" if config.visual_distance else "algorithm5"

    def replays(cfg: ReplayConfig) -> list[dict[str, Any]]:
        entries = []
        for i, right in enumerate(scenario.starts_right_m):
            sim = make_sim(
                scenario.world,
                1000 * seed + 2 + i,
                device,
                scenario.replay_appearance,
                start=pose_right_of(start, right),
            )
            trace = replay_route(sim, route, extractor, cfg, loops=scenario.loops, device=device)
            errors = [math.hypot(p.x - teach_end.x, p.y - teach_end.y) for p in trace.loop_ends]
            entry = {
                "start_right_m": right,
                "final_error_m": errors[-1],
                "final_error_percent": 100.0 * errors[-1] / (path_length * scenario.loops),
                "statuses": trace.statuses,
            }
            if scenario.loops > 1:
                entry["loop_errors_m"] = errors
                entry["segment_errors_m"] = _segment_errors(start, teach_ends, trace.segment_ends)
            entries.append(entry)
        if scenario.loops > 1:  # convergence: one entry per loop, the experiment's JSON shape
            first = entries[0]
            entries = [
                {"final_error_m": e, "loop": k + 1, "statuses": first["statuses"]}
                for k, e in enumerate(first["loop_errors_m"])
            ]
            entries[0]["segment_errors_m"] = first["segment_errors_m"]
        return entries

    result["loops"] = replays(config)
    if algorithm5_only and config.visual_distance:
        a5 = replays(replace(config, visual_distance=False))
        result["algorithm5_only"] = {"loops": [{"final_error_m": e["final_error_m"]} for e in a5]}
        if "segment_errors_m" in a5[0]:
            result["algorithm5_only"]["segment_errors_m"] = a5[0]["segment_errors_m"]
    if odometry_only:
        sim = make_sim(
            scenario.world,
            1000 * seed + 2,
            device,
            scenario.replay_appearance,
            start=pose_right_of(start, scenario.starts_right_m[0]),
        )
        trace = replay_route(
            sim,
            route,
            extractor,
            replace(config, correct=False, visual_distance=False),
            loops=scenario.loops,
            device=device,
        )
        p = trace.loop_ends[-1]
        result["odometry_only_final_error_m"] = math.hypot(p.x - teach_end.x, p.y - teach_end.y)
    return result


# ------------------------------------------------------------------------ experiments
INDOOR = Scenario(
    "corridor",
    starts_right_m=(0.0, 0.3),
    teach_appearance={},
    replay_appearance={"gain": 0.8, "color_temperature_k": 4200.0},
)
OUTDOOR = Scenario(
    "campus",
    teach_appearance={"sun_azimuth_deg": 150.0, "sun_elevation_deg": 42.0},
    replay_appearance={
        "sun_azimuth_deg": 230.0,
        "sun_elevation_deg": 25.0,
        "gain": 0.85,
        "color_temperature_k": 5200.0,
        "pedestrians": 6,
    },
)
CONVERGENCE = Scenario(
    "square",
    starts_right_m=(1.0,),
    loops=3,
    replay_appearance={"sun_azimuth_deg": 200.0, "gain": 0.9},
)


def _run(name: str, scenario: Scenario) -> Callable[..., dict[str, Any]]:
    def run(seed: int = 0, device: str | None = None, **options: Any) -> dict[str, Any]:
        return run_scenario(name, scenario, seed=seed, device=device, **options)

    return run


def run_convergence(seed: int = 0, device: str | None = None, **options: Any) -> dict[str, Any]:
    """Run the 5 m square (5.5.3) and fit the loop-to-loop error contraction."""
    result = run_scenario("convergence", CONVERGENCE, seed=seed, device=device, **options)
    errs = [entry["final_error_m"] for entry in result["loops"]]
    result["thesis_final_error_m"] = 0.05
    if len(errs) >= 3 and errs[0] > 0:
        # loop-to-loop contraction and floor: e_{k+1} = h4 e_k + o4 (a loop = 4 segments)
        e = np.asarray(errs)
        x, y = e[:-1], e[1:]
        a_mat = np.stack([x, np.ones_like(x)], axis=1)
        h4, o4 = np.linalg.lstsq(a_mat, y, rcond=None)[0]
        result["loop_contraction"] = float(h4)
        if 0 <= h4 < 1 and o4 >= 0:
            result["loop_error_limit_m"] = float(limits(float(h4), float(o4))[0])
    seg = result.get("algorithm5_only", {}).get("segment_errors_m")
    if seg and len(seg) >= 4:
        result["stability"] = stability_from_segments(np.asarray(seg), seed=seed)
    return result


def stability_from_segments(errors: np.ndarray, *, seed: int = 0) -> dict[str, Any]:
    """Fit the section 5.4 model to one replay's segment-end errors, then check it.

    ``errors`` (N, 2) are (along, lateral) errors after each segment of the square with
    the odometric distance counter (Algorithm 5 alone, the model's assumption). With
    ``a_i = |along_i|`` and ``b_i = |lateral_i|``, equation 5.1 gives ``h`` (lateral
    reduction: ``b_{i+1} = h a_i``) and ``o`` (odometric growth: ``a_{i+1} = b_i + o``).
    A seeded Monte Carlo of many robots with these ``h`` and ``o`` then shows the
    uncertainty converging to equation 5.3
    (:func:`~exanav.pipeline.landmarks.uncertainty.monte_carlo`).
    """
    from exanav.pipeline.landmarks.uncertainty import estimate_h_o, monte_carlo

    a, b = np.abs(errors[:, 0]), np.abs(errors[:, 1])
    h, o = estimate_h_o(a, b)
    h = float(min(max(h, 0.0), 0.95))
    o = float(max(o, 1e-3))
    a_inf, b_inf = limits(h, o)
    start_sigma = float(max(a[0], b[0]))
    mc = monte_carlo(
        h,
        o,
        n_seeds=4000,
        n_segments=80,
        initial_sigma_m=start_sigma,
        rng=np.random.default_rng(seed),
    )
    return {
        "h": h,
        "o_m": o,
        "a_inf_m": a_inf,
        "b_inf_m": b_inf,
        "measured_a_m": a.tolist(),
        "measured_b_m": b.tolist(),
        "monte_carlo": {
            "seeds": 4000,
            "h": mc.h,
            "o_m": mc.o,
            "a_inf_m": mc.a_inf,
            "b_inf_m": mc.b_inf,
            "final_a_m": float(mc.a[-1]),
            "final_b_m": float(mc.b[-1]),
        },
    }


def _table(result: dict[str, Any]) -> str:
    lines = [
        f"experiment {result['experiment']} (seed {result['seed']}, {result['world']}, "
        f"{result['scheme']}): path {result['path_length_m']:.1f} m, map "
        f"{result['map']['segments']} segments / {result['map']['landmarks']} landmarks"
    ]
    a5 = result.get("algorithm5_only", {}).get("loops", [])
    for k, entry in enumerate(result["loops"]):
        e = entry["final_error_m"]
        travelled = result["path_length_m"]
        if "loop" in entry:  # error after loop k relative to the k loops driven so far
            travelled *= entry["loop"] / len(result["loops"])
        pct = 100.0 * e / travelled
        if "loop" in entry:
            label = f"after loop {entry['loop']}"
        else:
            label = f"start {entry['start_right_m']:+.1f} m right"
        extra = f"   (Algorithm 5 alone {a5[k]['final_error_m']:6.3f} m)" if k < len(a5) else ""
        lines.append(f"  {label:<24} final error {e:6.3f} m ({pct:4.2f} %){extra}")
    e0 = result.get("odometry_only_final_error_m")
    if e0 is not None:
        lines.append(
            f"  {'odometry only':<24} final error {e0:6.3f} m "
            f"({100.0 * e0 / result['path_length_m']:4.2f} %)"
        )
    return "\n".join(lines)


#: The ``--set`` options of the chapter-5 experiments (:func:`run_scenario`'s switches).
PARAMETERS = (
    Parameter("odometry_only", *parser_for(bool)),
    Parameter("algorithm5_only", *parser_for(bool)),
)

EXPERIMENTS = {
    "indoor": Experiment(
        "indoor",
        "corridor route (5.5.1): taught start and 0.3 m to the right",
        _run("indoor", INDOOR),
        _table,
        PARAMETERS,
    ),
    "outdoor": Experiment(
        "outdoor",
        "campus route with pedestrians (5.5.2)",
        _run("outdoor", OUTDOOR),
        _table,
        PARAMETERS,
    ),
    "convergence": Experiment(
        "convergence",
        "5 m square from 1 m to the right, 3 loops (5.5.3)",
        run_convergence,
        _table,
        PARAMETERS,
    ),
}
