"""``exanav demo``: the report folder end to end (on the short plaza route), its defaults,
its one-line errors, and the trajectory plot's legend."""

from __future__ import annotations

import http.client
import json
import re
import subprocess
import sys
import time
from pathlib import Path
from urllib.parse import SplitResult, urlsplit

import cv2
import numpy as np
import pytest

from exanav.maps.store import MapStore
from exanav.pipeline.cli import build_parser, main
from exanav.pipeline.demo.plots import PlotLine, image_strip, trajectory_plot
from exanav.pipeline.demo.report import FILES, latency_medians
from exanav.pipeline.demo.session import DemoSettings, check_route

ROOT = Path(__file__).resolve().parents[1]


def _get(url: SplitResult, path: str) -> tuple[int, bytes]:
    """GET ``path`` from the live view at ``url`` with its token."""
    conn = http.client.HTTPConnection(url.hostname, url.port, timeout=10)
    try:
        conn.request("GET", f"{path}?{url.query}")
        response = conn.getresponse()
        return response.status, response.read()
    finally:
        conn.close()


def _watch_view(proc: subprocess.Popen) -> dict:
    """Read the view's address from the demo's stderr; return its first status with a step."""
    url = None
    for line in proc.stderr:
        if line.startswith("live view: http"):
            url = urlsplit(line.split()[-1])
            break
    assert url is not None, "the demo printed no live view address"
    assert url.hostname == "127.0.0.1" and url.query.startswith("token=")
    assert _get(url, "/status.json")[0] == 200
    unauthorised = http.client.HTTPConnection(url.hostname, url.port, timeout=10)
    unauthorised.request("GET", "/status.json")
    assert unauthorised.getresponse().status in (401, 403)  # the token is needed
    unauthorised.close()
    deadline = time.monotonic() + 120.0
    while time.monotonic() < deadline:
        code, body = _get(url, "/status.json")
        status = json.loads(body)
        if code == 200 and status["index"] >= 0:
            return status
        time.sleep(0.2)
    raise AssertionError("the live view never showed a step of the demo")


@pytest.fixture(scope="module")
def spur_report(tmp_path_factory):
    """Run the demo once on the plaza's short hybrid route (6 m of path, a 2 m node).

    It runs as a user runs it, with ``--view 0``, and its live view is read over HTTP
    while the teach drives.
    """
    out = tmp_path_factory.mktemp("demo")
    proc = subprocess.Popen(
        [sys.executable, "-m", "exanav.pipeline", "demo", "--world", "plaza", "--route", "spur",
         "--loops", "1", "--repeat", "1", "--device", "cpu", "--out", str(out),
         "--view", "0"],
        stdin=subprocess.DEVNULL, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        status = _watch_view(proc)
        stdout, _ = proc.communicate(timeout=600)
    finally:
        proc.kill()
        proc.wait()
    return proc.returncode, stdout, out, status


def _png(path: Path) -> np.ndarray:
    image = cv2.imread(str(path))
    assert image is not None, f"{path} is not a readable PNG"
    return image


def test_demo_prints_a_line_per_phase_and_the_report_path(spur_report):
    code, stdout, out, _ = spur_report
    assert code == 0
    lines = stdout.splitlines()
    for phase in ("teach:", "replay:", "report:"):
        assert any(phase in line for line in lines), (phase, stdout)
    assert lines[-1] == f"report: {out / 'report.md'}"


def test_demo_serves_its_run_on_the_live_view(spur_report):
    code, _, _, status = spur_report
    assert code == 0
    fields = status["fields"]
    assert fields["status"] in ("teaching", "following", "ok", "turning", "done"), fields
    assert fields["primitive"].split()[0] in ("edge", "node"), fields
    assert fields["command"].startswith("v ")


def test_demo_report_says_what_was_done_and_measured(spur_report):
    _, _, out, _ = spur_report
    text = (out / "report.md").read_text()
    for section in ("## What was done", "## Final error per loop", "## Map",
                    "## Per-stage latency on cpu", "## Pictures",
                    "## Kernels on one photograph"):
        assert section in text
    assert "World `plaza`, route `spur`" in text
    assert re.search(r"\| 1 \| edge `east-straight` \| path following, plaza -> lawn \| 5\.\d\d",
                     text)
    assert re.search(r"\| 2 \| node `lawn` \| landmarks: 1 turn-move segment, \d+ landmarks",
                     text)
    (error,) = re.findall(r"^\| 1 \| (\d+\.\d+) \| \(", text, flags=re.M)
    assert float(error) < 0.1  # path following took out the 0.6 m offset, landmarks the rest
    # both kinds of primitive have per-stage medians
    assert "Path following (edge frames)" in text and "| segment |" in text
    assert "Landmark replay (node frames)" in text and "| features |" in text
    assert "| quickshift |" in text and "| frame |" in text  # the kernel timing tables


def test_demo_pictures_are_real_images(spur_report):
    _, _, out, _ = spur_report
    trajectory = _png(out / FILES["trajectory"])
    assert trajectory.shape[1] == 1000 and trajectory.shape[0] > 200
    strip = _png(out / FILES["strip"])
    assert strip.shape[1] > 2 * 320 and strip.shape[0] >= 240  # two edge frames side by side
    landmarks = _png(out / FILES["landmarks"])
    assert landmarks.shape[0] > 240  # the frame with the histogram strip under it
    assert _png(out / FILES["kernels"]).shape == (480, 640, 3)
    for image in (trajectory, strip, landmarks):
        assert float(np.std(image)) > 10
        assert (out / FILES["trajectory"]).stat().st_size > 10_000


def test_demo_map_loads_and_matches_the_report(spur_report):
    _, _, out, _ = spur_report
    store = MapStore(out / "maps")
    tmap = store.load_topological("demo")
    assert list(tmap.edges) == ["east-straight"] and tmap.nodes["lawn"].taught
    assert (out / "maps" / "demo.hmap").is_file() and (out / "maps" / "demo.nodes").is_dir()
    info = store.hybrid_info("demo")
    text = (out / "report.md").read_text()
    assert f"{info.bytes} bytes" in text
    assert f"{len(info.nodes)} nodes, {len(info.edges)} edge," in text


def test_make_demo_runs_the_campus_loop_by_default():
    makefile = (ROOT / "Makefile").read_text()
    (recipe,) = re.findall(r"^demo:.*\n\t(.+)$", makefile, flags=re.M)
    argv = recipe.split()
    assert argv[0].endswith("exanav") and argv[1] == "demo"
    args = build_parser().parse_args(argv[1:])
    assert (args.world, args.route, args.loops, args.edge_end) == ("campus", "demo", 3,
                                                                   "open-area")
    assert args.out == Path("demo-output") and args.device is None
    settings = DemoSettings(world=args.world, route=args.route, loops=args.loops)
    assert settings.start_right_m == 0.6
    hybrid = settings.hybrid()
    assert (hybrid.speed_m_s, hybrid.rate_hz) == (0.3, 5.0)


def test_the_campus_demo_route_is_a_short_closed_hybrid_loop_starting_on_its_path():
    from exanav.robot.sim.world import build_world

    route = check_route(DemoSettings())
    kinds = [p.kind for p in route.primitives]
    assert kinds == ["edge", "node", "edge", "node"]  # path, turn, path, plaza
    assert route.primitives[0].source == route.primitives[-1].name  # closed
    assert route.length_m < 40  # 3 loops and the teach fit the 3-minute budget
    start = route.start_pose
    world = build_world("campus")
    assert world.on_path(start.x, start.y)
    last = np.asarray(route.primitives[-1].waypoints[-1])
    assert np.allclose(last, [start.x, start.y])  # the plaza node ends where the loop starts


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["--route", "short"], "--route short: has no hybrid primitives"),
        (["--route", "nope"], "--route nope: is not a route of world 'campus'"),
        (["--world", "plaza", "--route", "spur"], "--loops 3: route 'spur' is open"),
        (["--world", "nope"], "world 'nope' is not bundled"),
        (["--image", "missing.png"], "missing.png"),
        (["--loops", "0"], "--loops"),
    ],
)
def test_demo_refuses_bad_input_in_one_line(tmp_path, capsys, argv, message):
    assert main(["demo", "--out", str(tmp_path / "out"), *argv]) == 2
    err = capsys.readouterr().err
    assert message in err and len(err.strip().splitlines()) == 1, err
    assert not (tmp_path / "out" / "report.md").exists()


def test_every_legend_line_stays_visible_where_the_lines_coincide():
    xy = np.stack([np.linspace(0, 10, 50), np.zeros(50)], axis=1)
    colours = [(70, 180, 70), (30, 70, 220), (220, 60, 30)]
    lines = [PlotLine("wide", xy, colours[0], 7), PlotLine("solid", xy, colours[1], 2),
             PlotLine("dashed", xy, colours[2], 2, 7)]
    image = trajectory_plot(lines, width_px=600)
    assert image.shape[1] == 600
    band = image[image.shape[0] // 3: 2 * image.shape[0] // 3]  # the lines, not the legend
    for colour in colours:
        near = np.all(np.abs(band.astype(int) - colour) < 25, axis=2)
        assert near.sum() > 100, f"colour {colour} is hidden"


def test_plot_and_strip_arguments_are_checked():
    with pytest.raises(ValueError, match="width_px=100 must be >= 300"):
        trajectory_plot([PlotLine("a", np.zeros((2, 2)), (0, 0, 0))], width_px=100)
    with pytest.raises(ValueError, match="finite"):
        trajectory_plot([PlotLine("a", np.array([[0.0, np.nan], [1, 1]]), (0, 0, 0))])
    with pytest.raises(ValueError, match="at least one image"):
        image_strip([])
    a, b = np.zeros((4, 3, 3), np.uint8), np.zeros((6, 2, 3), np.uint8)
    assert image_strip([a, b], gap_px=1).shape == (6, 6, 3)


def test_latency_medians_are_per_stage_over_the_frames_that_ran_it():
    frames = [{"features": 10.0, "match": 2.0, "total": 13.0}, {"total": 1.0},
              {"features": 30.0, "match": 4.0, "total": 35.0}]
    assert latency_medians(frames) == [("features", 20.0, 2), ("match", 3.0, 2),
                                       ("total", 13.0, 3)]
