"""The demo's report folder: ``report.md``, the pictures and the hybrid map.

Every file is written atomically (:mod:`exanav.maps.atomic`, :class:`exanav.maps.store.MapStore`),
so a crash leaves each file whole or absent; the map is saved as soon as it is taught.
"""

from __future__ import annotations

import os
from pathlib import Path

import cv2
import numpy as np

from exanav.maps.atomic import atomic_write_bytes, atomic_write_text
from exanav.maps.store import HybridMapInfo, MapStore
from exanav.pipeline.demo.plots import Marker, PlotLine, image_strip, trajectory_plot
from exanav.pipeline.demo.session import Replayed, Taught

__all__ = [
    "FILES",
    "device_description",
    "draw_trajectories",
    "latency_medians",
    "report_markdown",
    "save_map",
    "write_pictures",
    "write_png",
    "write_report",
]

#: The pictures of the report folder, by role.
FILES = {
    "trajectory": "trajectory.png",
    "strip": "path_following_strip.png",
    "landmarks": "landmark_replay.png",
    "kernels": "kernels_overlay.png",
}

#: Why the demo ends edges as it does, for the report.
_EDGE_END_WHY = {
    "odometry": "",
    "open-area": ", the replay's default",
}

TAUGHT = (70, 180, 70)  # RGB
REPLAYED = (30, 70, 220)
ODOMETRY = (220, 60, 30)


def write_png(path: Path, rgb: np.ndarray) -> Path:
    """Write an RGB image as PNG atomically; return the path."""
    ok, png = cv2.imencode(".png", cv2.cvtColor(np.ascontiguousarray(rgb), cv2.COLOR_RGB2BGR))
    if not ok:
        raise OSError(f"{path}: could not encode the PNG")
    return atomic_write_bytes(path, png.tobytes())


def save_map(out_dir: Path, taught: Taught) -> HybridMapInfo:
    """Save the taught map as ``out_dir/maps/NAME.hmap`` + ``NAME.nodes/``; return its summary."""
    store = MapStore(out_dir / "maps")
    name = taught.settings.map_name
    store.save_topological(name, taught.tmap)
    return store.hybrid_info(name)


def device_description(device: str) -> str:
    """Return ``"cpu (2 cores)"`` or ``"cuda:0 (NVIDIA H100 80GB HBM3)"`` for a Warp alias."""
    import warp as wp

    if device == "cpu":
        return f"cpu ({os.cpu_count()} cores)"
    return f"{device} ({wp.get_device(device).name})"


def draw_trajectories(taught: Taught, replayed: Replayed) -> np.ndarray:
    """Draw the taught, replayed and odometric trajectories over the world's ground map.

    The taught line is a wide band at the bottom, the replay a narrower solid line on it
    and the replay's odometry (where the robot believed it was) a dashed line on top, so
    that each stays visible where they coincide.
    """
    from exanav.robot.sim.world import build_world

    def xy(poses: list) -> np.ndarray:
        return np.array([[p.x, p.y] for p in poses], np.float64).reshape(-1, 2)

    s = taught.settings
    lines = [
        PlotLine("taught (true path of the teach)", xy(taught.poses), TAUGHT, 7),
        PlotLine(f"replayed, {s.loops} loop{'s' * (s.loops > 1)} (true path)",
                 xy(replayed.true), REPLAYED, 2),
        PlotLine("odometry only (where the replay believed it was)", xy(replayed.odometry),
                 ODOMETRY, 2, 7),
    ]
    markers = [
        Marker("taught start", taught.start.x, taught.start.y, (0, 0, 0), cv2.MARKER_SQUARE),
        Marker(f"replay start ({s.start_right_m:g} m right)", replayed.start.x,
               replayed.start.y, (0, 0, 0), cv2.MARKER_TRIANGLE_UP),
    ]
    markers += [Marker("loop ends" if k == 0 else "", p.x, p.y, (150, 0, 150),
                       cv2.MARKER_TILTED_CROSS) for k, p in enumerate(replayed.loop_ends)]
    ground = build_world(s.world).scene.ground
    return trajectory_plot(lines, markers, ground=ground,
                           title=f"{s.world} / route {s.route}: teach and replay (x, y in m)")


def latency_medians(frames: list[dict[str, float]]) -> list[tuple[str, float, int]]:
    """Return ``(stage, median ms, frames)`` for every stage in ``frames``' timings."""
    stages: dict[str, list[float]] = {}
    for timings in frames:
        for stage, ms in timings.items():
            stages.setdefault(stage, []).append(float(ms))
    return [(k, float(np.median(v)), len(v)) for k, v in stages.items()]


def _count(n: int, word: str) -> str:
    return f"{n} {word}{'s' * (n != 1)}"


def _primitives(taught: Taught, info: HybridMapInfo) -> list[str]:
    """Return the table of the route's primitives: kind, how taught, length."""
    nodes = {n.name: n for n in info.nodes}
    lines = ["| step | primitive | what | length [m] | taught by |", "|---:|---|---|---:|---|"]
    how = {"driven": "driven: the path follower drove it, its odometric length recorded",
           "typed": "typed: its length given, not driven",
           "explored": "explored: its length measured by exploring"}
    for k, step in enumerate(info.route, start=1):
        if step.kind == "edge":
            e = next(e for e in info.edges if e.name == step.name)
            lines.append(f"| {k} | edge `{e.name}` | path following, {e.source} -> "
                         f"{e.target} | {e.length_m:.2f} | {how.get(e.recorded, e.recorded)} |")
        else:
            n = nodes[step.name]
            lines.append(f"| {k} | node `{n.name}` | landmarks: "
                         f"{_count(n.segments, 'turn-move segment')}, {n.landmarks} landmarks | "
                         f"{n.length_m:.2f} | the scripted operator drove it turn-move |")
    return lines


def _loops(taught: Taught, replayed: Replayed) -> list[str]:
    lines = ["| loop | final error [m] | true position at the loop's end [m] |",
             "|---:|---:|---|"]
    for k, (err, p) in enumerate(zip(replayed.loop_errors_m, replayed.loop_ends,
                                     strict=True), start=1):
        lines.append(f"| {k} | {err:.3f} | ({p.x:.2f}, {p.y:.2f}) |")
    return lines


def _latency(replayed: Replayed) -> list[str]:
    out: list[str] = []
    for kind, title in (("edge", "Path following (edge frames)"),
                        ("node", "Landmark replay (node frames)")):
        rows = latency_medians(replayed.timings.get(kind, []))
        if not rows:
            continue
        out += [f"{title}:", "", "| stage | median ms | frames |", "|---|---:|---:|"]
        out += [f"| {stage} | {ms:.2f} | {n} |" for stage, ms, n in rows]
        out.append("")
    return out


def report_markdown(taught: Taught, replayed: Replayed, info: HybridMapInfo, *,
                    device: str, kernels_md: str, command: str) -> str:
    """Return the text of ``report.md``.

    Parameters
    ----------
    taught, replayed : Taught, Replayed
        The two runs.
    info : HybridMapInfo
        The saved map's summary.
    device : str
        The device, as :func:`device_description` words it.
    kernels_md : str
        The kernel timing tables (:func:`exanav.pipeline.demo.kernel_table.kernel_table`).
    command : str
        The command line that made the report.
    """
    s, h = taught.settings, taught.settings.hybrid()
    edge_end = {"odometry": "at the edge's recorded odometric length (the thesis's rule)",
                "open-area": "where the open area is seen ahead, near the recorded length"}
    text = [
        "# exanav demo: hybrid teach and replay (thesis chapter 7) in the simulator", "",
        f"`{command}` on {device}, seed {s.seed}.", "",
        "## What was done", "",
        f"- World `{s.world}`, route `{s.route}` ({taught.route.length_m:.1f} m by its "
        f"waypoints): {taught.route.description}.",
        f"- Teach: a scripted operator played the route's primitives at {h.speed_m_s:g} m/s "
        f"and {h.rate_hz:g} Hz from ({taught.start.x:.2f}, {taught.start.y:.2f}): on each "
        f"edge the path follower (`{h.method}`) drove by itself and the edge's odometric "
        "length was recorded; each node was taught with landmarks (STAR + BRIEF), driven "
        f"turn-move through its waypoints. {taught.frames} frames, {taught.wall_s:.0f} s.",
        f"- Replay: {s.loops} loop{'s' * (s.loops > 1)} from {s.start_right_m:g} m right "
        "of the taught start, with another odometry error draw; each edge ended "
        f"{edge_end[s.edge_end]} (`--edge-end {s.edge_end}`{_EDGE_END_WHY[s.edge_end]}). "
        f"Status `{replayed.status}`"
        + (f", failure: {replayed.failure}" if replayed.failure else "")
        + f"; {replayed.frames} frames, {replayed.wall_s:.0f} s.", "",
        *_primitives(taught, info), "",
        "## Final error per loop", "",
        f"Distance from the true position where each loop ended to where the teach ended "
        f"({taught.end.x:.2f}, {taught.end.y:.2f}).", "",
        *_loops(taught, replayed), "",
        "## Map", "",
        f"Hybrid map `maps/{info.name}.hmap` with `maps/{info.name}.nodes/`: "
        f"{info.bytes} bytes (manifest {info.manifest_bytes} bytes), "
        f"{_count(len(info.nodes), 'node')}, {_count(len(info.edges), 'edge')}, "
        f"{info.landmarks} landmarks; "
        f"{info.path_length_m:.1f} m of path following and {info.landmark_length_m:.1f} m "
        f"of landmarks per loop (`exanav maps show {info.name} --maps-dir "
        f"{info.path.parent}` lists it).", "",
        f"## Per-stage latency on {device}", "",
        "Medians of the replay's per-frame `timings_ms` (wall-clock milliseconds; on a "
        "shared machine they include waiting for the processor).", "",
        *_latency(replayed),
        "## Pictures", "",
        f"- Trajectories: ![trajectories]({FILES['trajectory']})",
        f"- Path following on the first loop's edges (figure 4.5: ROI, horizon, contour, "
        f"middle points, speed bars): ![path following]({FILES['strip']})",
        f"- Landmark replay at each node, the frame with the most votes (figure 5.2: "
        f"landmarks, matches, histogram of horizontal differences): "
        f"![landmark replay]({FILES['landmarks']})", "",
        "## Kernels on one photograph", "",
        f"![kernels]({FILES['kernels']})", "",
        kernels_md, "",
    ]
    return "\n".join(text)


def write_pictures(out_dir: Path, taught: Taught, replayed: Replayed,
                   kernels_overlay: np.ndarray) -> dict[str, Path]:
    """Write the report's PNGs into ``out_dir``; return them by role (see :data:`FILES`)."""
    pictures = {
        "trajectory": draw_trajectories(taught, replayed),
        "kernels": kernels_overlay,
    }
    if replayed.strip:
        pictures["strip"] = image_strip(replayed.strip)
    if replayed.node_views:
        pictures["landmarks"] = image_strip(list(replayed.node_views.values()))
    return {role: write_png(out_dir / FILES[role], img) for role, img in pictures.items()}


def write_report(out_dir: Path, text: str) -> Path:
    """Write ``report.md`` into ``out_dir`` atomically; return its path."""
    return atomic_write_text(out_dir / "report.md", text)
