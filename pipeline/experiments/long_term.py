"""Long-term teach and replay: the outdoor route taught in one appearance, replayed in others.

Chapter 6 of the thesis asks whether the landmarks of a feature scheme still match
across days, seasons and times of day, on pairs of images. This experiment asks the
same question in closed loop: the 54 m campus route of the ``outdoor`` experiment
(thesis 5.5.2) is taught once under each of a small set of named appearances
(:data:`APPEARANCES`: season, sun, exposure, colour temperature, pedestrians) and each
map is replayed under every *other* appearance, so 4 appearances give 12 ordered
(teach, replay) pairs. Teach and replay use the product's defaults, read at run time
from :mod:`exanav.pipeline.experiments.landmarks`: the feature scheme of
:func:`~exanav.pipeline.experiments.landmarks.default_extractor` and the replayer setting of
:func:`~exanav.pipeline.experiments.landmarks.replay_config`, driven by the same
:func:`~exanav.pipeline.experiments.landmarks.teach_route` and
:func:`~exanav.pipeline.experiments.landmarks.replay_route` as ``exanav experiment outdoor``.

Per pair it reports:

* ``completed``: the replayer reported ``done``, i.e. it traversed every taught segment
  to its end. A replay that stopped (lock lost for longer than the replayer's
  ``lost_timeout_s``, or a kidnap stop) or ran out of ``max_steps`` frames is not
  completed. A completed replay may still have been lost (heading held by odometry) on
  some frames: ``lost_frames`` counts them.
* ``final_error_m``: the distance between where the replaying robot came to rest and
  where the taught run ended (true positions) [m], whether completed or not.
* ``matching``: how well the replay matched its map, to find where and why a pair
  fails: per segment, the frames matched, the mean landmarks matched per frame, the
  histogram's votes and peak, the share of frames locked; where the lock was first
  lost; the largest distance from the route's centre line.

The goal is the thesis's same-day outdoor figure: every pair completes with a final
error of at most 1.05 % of the route (0.57 m of 54 m).

``exanav experiment long-term [--seed N] [--json] [--set appearances=a,b]
[--set route_m=3] [--set max_steps=N]`` prints::

    {"experiment": "long-term", "path_length_m": L,
     "pairs": [{"teach": A, "replay": B, "completed": bool, "final_error_m": e,
                "final_error_pct": p, "meets_goal": bool, "lost_frames": n,
                "statuses": {...}, "matching": {...}}, ...],
     "odometry_only": {"teach": A, "final_error_m": e0} | null, ...}

Seeds: the teach under the k-th appearance runs in simulator seed ``1000 * seed + 10 + k``
and the replay of pair (k, j) in ``1000 * seed + 100 + 10 * k + j``; each run has its own
odometry error draw, sensor noise and pedestrians.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, replace
from typing import Any

import numpy as np

from exanav.pipeline.experiments import Experiment
from exanav.pipeline.experiments.landmarks import (
    OUTDOOR,
    TEACH_SPEED_M_S,
    default_extractor,
    make_sim,
    replay_config,
    replay_route,
    teach_route,
)
from exanav.pipeline.experiments.params import parameters_of
from exanav.pipeline.landmarks.teach import TeachConfig, Teacher
from exanav.pipeline.progress import task
from exanav.robot.types import Pose2D

__all__ = [
    "APPEARANCES",
    "EXPERIMENTS",
    "GOAL_FINAL_ERROR_PCT",
    "LongTermSettings",
    "render_appearances",
    "route_waypoints",
    "run_long_term",
]

#: The thesis's same-day outdoor final error, as a share of the route (0.57 m of 54 m) [%].
GOAL_FINAL_ERROR_PCT = 1.05

#: Named appearances (keyword arguments of :class:`exanav.robot.sim.Appearance`). They differ in
#: what chapter 6 varies: season (foliage colour and density, grass, snow on the ground),
#: the sun (shadow direction, length and strength), exposure and white balance, and people.
APPEARANCES: dict[str, dict[str, Any]] = {
    "summer-noon": {
        "season": "summer", "sun_azimuth_deg": 160.0, "sun_elevation_deg": 60.0,
        "gain": 1.0, "color_temperature_k": 6500.0, "clouds": 0.3, "pedestrians": 6,
    },
    "autumn-afternoon": {
        "season": "autumn", "sun_azimuth_deg": 235.0, "sun_elevation_deg": 18.0,
        "gain": 0.9, "color_temperature_k": 4800.0, "shadow_strength": 0.55,
        "clouds": 0.4, "pedestrians": 4,
    },
    "winter-snow": {
        "season": "winter", "sun_azimuth_deg": 190.0, "sun_elevation_deg": 22.0,
        "gain": 1.05, "color_temperature_k": 7500.0, "shadow_strength": 0.3,
        "clouds": 0.85, "pedestrians": 2,
    },
    "spring-evening": {
        "season": "spring", "sun_azimuth_deg": 290.0, "sun_elevation_deg": 10.0,
        "gain": 0.7, "gamma": 1.15, "color_temperature_k": 3800.0, "shadow_strength": 0.35,
        "clouds": 0.7, "pedestrians": 6,
    },
}


@dataclass(frozen=True)
class LongTermSettings:
    """The long-term experiment's setup (its ``--set`` options).

    Attributes
    ----------
    appearances : tuple of str
        Which of :data:`APPEARANCES` to teach and replay in (at least 2, each once); every
        ordered pair of two different ones is replayed.
    route_m : float or None
        Drive only the first ``route_m`` metres of the route (a short route for tests);
        None: the whole route.
    max_steps : int
        Frames a replay may take before it counts as not completed (5 Hz).
    same_appearance : bool
        Also replay each map in the appearance it was taught in (a same-day reference).
    odometry_only : bool
        Also replay the first appearance's map with the heading correction off.
    """

    appearances: tuple[str, ...] = tuple(APPEARANCES)
    route_m: float | None = None
    max_steps: int = 40000
    same_appearance: bool = False
    odometry_only: bool = True

    def __post_init__(self) -> None:
        """Validate; errors name the field, its value and the fix."""
        unknown = [a for a in self.appearances if a not in APPEARANCES]
        if unknown:
            raise ValueError(f"appearances={','.join(self.appearances)}: {unknown[0]!r} is not "
                             f"one; choose from {', '.join(APPEARANCES)}")
        if len(set(self.appearances)) != len(self.appearances) or len(self.appearances) < 2:
            raise ValueError(f"appearances={','.join(self.appearances)} must name at least 2 "
                             "different appearances, each once")
        if self.route_m is not None and not (math.isfinite(self.route_m)
                                             and self.route_m >= 1.0):
            raise ValueError(f"route_m={self.route_m} must be >= 1 m (or none for the whole "
                             "route)")
        if self.max_steps < 1:
            raise ValueError(f"max_steps={self.max_steps} must be >= 1 frame")


def route_waypoints(waypoints: np.ndarray, length_m: float | None) -> np.ndarray:
    """Return the first ``length_m`` metres of the polyline ``waypoints`` (N, 2).

    None, or a length at least the polyline's, returns the waypoints unchanged; otherwise
    the last waypoint is interpolated on the leg where the length runs out.
    """
    pts = np.asarray(waypoints, np.float64)
    if length_m is None:
        return pts
    legs = np.linalg.norm(np.diff(pts, axis=0), axis=1)
    ends = np.cumsum(legs)
    if length_m >= ends[-1]:
        return pts
    k = int(np.searchsorted(ends, length_m))
    before = ends[k] - legs[k]
    t = (length_m - before) / legs[k]
    last = pts[k] + t * (pts[k + 1] - pts[k])
    return np.vstack([pts[: k + 1], last[None, :]])


def render_appearances(
    names: tuple[str, ...] = tuple(APPEARANCES),
    pose: Pose2D | None = None,
    *,
    device: str | None = None,
) -> dict[str, np.ndarray]:
    """Render the campus camera frame at ``pose`` under each named appearance.

    Parameters
    ----------
    names : tuple of str
        Keys of :data:`APPEARANCES`.
    pose : Pose2D, optional
        Camera pose (default: the outdoor route's start, facing along it).
    device : str, optional
        Warp device of the renderer.

    Returns
    -------
    dict of str to ndarray of shape (H, W, 3), uint8
        RGB frames, by appearance name.
    """
    frames = {}
    for name in names:
        sim = make_sim(OUTDOOR.world, 0, device, APPEARANCES[name], start=pose)
        frames[name] = sim.render()[0]
    return frames


class _MatchSink:
    """Per segment of a replay: frames matched, landmarks matched, histogram votes, lock.

    Only frames where the replayer matched (moving along a segment, locked or not)
    count; ``first_lost`` is where the lock was first lost (segment from 1, distance
    along it) and ``lateral_max_m`` the largest distance from the route's centre line.
    """

    def __init__(self, waypoints: np.ndarray) -> None:
        from exanav.robot.sim.world import Route as Polyline

        self.polyline = Polyline("replay", np.asarray(waypoints, np.float64))
        self.segments: dict[int, list[tuple[float, float, float, bool]]] = {}
        self.first_lost: dict[str, float] | None = None
        self.lateral_max_m = 0.0

    def on_step(self, record: Any) -> None:
        info = record.output.info
        if record.true is not None:
            lateral = abs(self.polyline.lateral_error(record.true.x, record.true.y))
            self.lateral_max_m = max(self.lateral_max_m, lateral)
        if "matches" not in info:
            return
        segment = int(info["segment"])
        hist = info["histogram"]
        self.segments.setdefault(segment, []).append(
            (float(info["matches"]), float(hist["n"]), float(hist["peak"]), bool(info["locked"])))
        if not info["locked"] and self.first_lost is None:
            self.first_lost = {"segment": segment + 1, "distance_m": float(info["distance_m"])}

    def close(self) -> None:
        """Nothing to release."""

    def summary(self) -> dict[str, Any]:
        """JSON-ready per-segment means and the whole replay's."""
        rows = [r for k in sorted(self.segments) for r in self.segments[k]]
        per = []
        for k in sorted(self.segments):
            m = np.asarray(self.segments[k], np.float64)
            per.append({"segment": k + 1, "frames": len(m), "mean_matches": float(m[:, 0].mean()),
                        "mean_votes": float(m[:, 1].mean()),
                        "mean_peak_votes": float(m[:, 2].mean()),
                        "locked_fraction": float(m[:, 3].mean())})
        m = np.asarray(rows, np.float64).reshape(-1, 4)
        mean = m.mean(axis=0) if len(m) else np.zeros(4)
        return {
            "matched_frames": len(m),
            "mean_matches": float(mean[0]),
            "mean_votes": float(mean[1]),
            "mean_peak_votes": float(mean[2]),
            "locked_fraction": float(mean[3]),
            "first_lost": self.first_lost,
            "lateral_max_m": self.lateral_max_m,
            "segments": per,
        }


def run_long_term(seed: int = 0, device: str | None = None, **options: Any) -> dict[str, Any]:
    """Teach under each appearance, replay in the others (``exanav experiment long-term``).

    Parameters
    ----------
    seed : int
        Seeds every run (see the module notes).
    device : str, optional
        Warp device.
    **options
        :class:`LongTermSettings` fields.

    Returns
    -------
    dict
        See the module notes.
    """
    settings = LongTermSettings(**options)
    n = len(settings.appearances)
    replays = n * (n if settings.same_appearance else n - 1) + int(settings.odometry_only)
    with task("experiment long-term", total=n + replays, unit="runs"):
        return _run(settings, seed, device)


def _run(settings: LongTermSettings, seed: int, device: str | None) -> dict[str, Any]:
    extractor = default_extractor()
    config = replay_config()
    names = settings.appearances
    result: dict[str, Any] = {
        "experiment": "long-term",
        "path_length_m": 0.0,
        "pairs": [],
        "seed": seed,
        "world": OUTDOOR.world,
        "scheme": extractor.scheme,
        "replay_config": asdict(config),
        "goal_final_error_pct": GOAL_FINAL_ERROR_PCT,
        "appearances": {name: APPEARANCES[name] for name in names},
        "maps": {},
    }
    taught = {}
    for k, name in enumerate(names):
        sim = make_sim(OUTDOOR.world, 1000 * seed + 10 + k, device, APPEARANCES[name])
        world_route = (sim.route(OUTDOOR.route) if OUTDOOR.route
                       else next(iter(sim.world.routes.values())))
        waypoints = route_waypoints(world_route.waypoints, settings.route_m)
        start = sim.true_pose
        teacher = Teacher(extractor, TeachConfig(forward_speed_m_s=TEACH_SPEED_M_S),
                          name=f"long-term-{name}", device=device)
        route = teach_route(sim, waypoints, teacher)
        taught[name] = (route, sim.true_pose, start, waypoints)
        length = float(np.linalg.norm(np.diff(waypoints, axis=0), axis=1).sum())
        result["path_length_m"] = length
        result["maps"][name] = {"segments": len(route.segments),
                                "landmarks": route.n_landmarks, "length_m": route.length_m}
    length = result["path_length_m"]
    for k, teach in enumerate(names):
        route, teach_end, start, waypoints = taught[teach]
        for j, replay in enumerate(names):
            if j == k and not settings.same_appearance:
                continue
            sim = make_sim(OUTDOOR.world, 1000 * seed + 100 + 10 * k + j, device,
                           APPEARANCES[replay], start=start)
            seen = _MatchSink(waypoints)
            trace = replay_route(sim, route, extractor, config, max_steps=settings.max_steps,
                                 device=device, sinks=[seen])
            end = trace.loop_ends[-1]
            error = math.hypot(end.x - teach_end.x, end.y - teach_end.y)
            completed = trace.statuses.get("done", 0) > 0
            result["pairs"].append({
                "teach": teach,
                "replay": replay,
                "completed": completed,
                "final_error_m": error,
                "final_error_pct": 100.0 * error / length,
                "meets_goal": completed and 100.0 * error / length <= GOAL_FINAL_ERROR_PCT,
                "lost_frames": trace.statuses.get("lost", 0),
                "frames": trace.steps,
                "statuses": trace.statuses,
                "matching": seen.summary(),
            })
    cross = [p for p in result["pairs"] if p["teach"] != p["replay"]]
    result["pairs_meeting_goal"] = sum(p["meets_goal"] for p in cross)
    result["all_pairs_meet_goal"] = all(p["meets_goal"] for p in cross)
    result["odometry_only"] = None
    if settings.odometry_only:  # the odometry draw of the pair's replay, seen blind
        teach, replay = names[0], names[1]
        route, teach_end, start, _ = taught[teach]
        sim = make_sim(OUTDOOR.world, 1000 * seed + 101, device, APPEARANCES[replay],
                       start=start)
        trace = replay_route(sim, route, extractor,
                             replace(config, correct=False, visual_distance=False),
                             max_steps=settings.max_steps, device=device)
        end = trace.loop_ends[-1]
        error = math.hypot(end.x - teach_end.x, end.y - teach_end.y)
        result["odometry_only"] = {"teach": teach, "replay": replay, "final_error_m": error,
                                   "final_error_pct": 100.0 * error / length,
                                   "completed": trace.statuses.get("done", 0) > 0}
    return result


def _table(result: dict[str, Any]) -> str:
    length = result["path_length_m"]
    goal = result["goal_final_error_pct"]
    lines = [
        f"experiment long-term (seed {result['seed']}, {result['world']}, {result['scheme']}): "
        f"path {length:.1f} m, goal: every pair completes within {goal:.2f} % "
        f"({goal * length / 100.0:.2f} m)",
        f"  {'teach':<18} {'replay':<18} {'completed':<9} {'final error':>11} {'':>8}  lost",
    ]
    for p in result["pairs"]:
        lines.append(
            f"  {p['teach']:<18} {p['replay']:<18} {'yes' if p['completed'] else 'NO':<9} "
            f"{p['final_error_m']:9.3f} m {p['final_error_pct']:6.2f} %  "
            f"{p['lost_frames']}/{p['frames']}{'' if p['meets_goal'] else '  (misses goal)'}"
        )
    cross = [p for p in result["pairs"] if p["teach"] != p["replay"]]
    lines.append(f"  {result['pairs_meeting_goal']}/{len(cross)} pairs meet the goal")
    odo = result.get("odometry_only")
    if odo is not None:
        lines.append(f"  odometry only ({odo['teach']} -> {odo['replay']}): final error "
                     f"{odo['final_error_m']:.3f} m ({odo['final_error_pct']:.2f} %)")
    return "\n".join(lines)


EXPERIMENTS = {
    "long-term": Experiment(
        "long-term",
        "outdoor route taught in one season/time of day, replayed in each of the others",
        run_long_term,
        _table,
        parameters_of(LongTermSettings),
    ),
}
