"""The live view without a browser: teleop channel, rate limits, the server's checks, the CLI.

The server runs for real on an ephemeral loopback port; requests go through
``http.client`` so every header (Host, Origin, the token) is the test's. Time is a
fake clock wherever the heartbeat or the rate limits decide.
"""

from __future__ import annotations

import http.client
import json
import socket
from urllib.parse import urlsplit

import cv2
import numpy as np
import pytest

from exanav.pipeline.navigator import NavigatorOutput
from exanav.pipeline.runner import StepRecord, run
from exanav.pipeline.view import LiveView, RateLimiter, TeleopChannel, ViewConfig, status_fields
from exanav.pipeline.view.status import NA
from exanav.robot.types import Command, Pose2D

ACTIONS = ("forward", "left", "right", "stop", "quit")


class FakeClock:
    def __init__(self) -> None:
        self.t = 100.0

    def __call__(self) -> float:
        return self.t


@pytest.fixture
def clock() -> FakeClock:
    return FakeClock()


@pytest.fixture
def view(clock: FakeClock):
    v = LiveView(port=0, teleop=ACTIONS, clock=clock)
    yield v
    v.close()


def request(view: LiveView, method: str, path: str, *, body: bytes | None = None,
            headers: dict[str, str] | None = None, token: str | None = "",
            host: str | None = None) -> tuple[int, dict[str, str], bytes]:
    """Send one request; ``token=""`` means the view's own (None: none at all)."""
    token = view.token if token == "" else token
    hdrs = {"Host": host or f"127.0.0.1:{view.port}"}
    if method == "GET" and token is not None:
        path += ("&" if "?" in path else "?") + f"token={token}"
    if method == "POST":
        hdrs["Content-Type"] = "application/json"
        if token is not None:
            hdrs["X-Exanav-Token"] = token
    hdrs.update(headers or {})
    conn = http.client.HTTPConnection("127.0.0.1", view.port, timeout=5)
    try:
        conn.putrequest(method, path, skip_host=True)
        for key, value in hdrs.items():
            conn.putheader(key, value)
        conn.putheader("Content-Length", str(len(body or b"")))
        conn.endheaders(body)
        response = conn.getresponse()
        return response.status, dict(response.getheaders()), response.read()
    finally:
        conn.close()


def command(view: LiveView, action: str, **options) -> tuple[int, dict]:
    status, _, body = request(view, "POST", "/command",
                              body=json.dumps({"action": action}).encode(), **options)
    return status, json.loads(body)


def record(index: int, *, status: str = "teaching", info: dict | None = None,
           frame: np.ndarray | None = None, v: float = 0.0) -> StepRecord:
    frame = np.full((240, 320, 3), index % 256, np.uint8) if frame is None else frame
    out = NavigatorOutput(Command(v, 0.0), status, {"total": 1.0}, info or {})
    return StepRecord(index, index * 0.2, frame, Pose2D(), None, out)


# teleop channel and rate limiter ----------------------------------------------------
def test_channel_passes_actions_in_order_once(clock: FakeClock) -> None:
    channel = TeleopChannel(ACTIONS, clock=clock)
    channel.push("left")
    channel.push("stop")
    assert channel.take() == ["left", "stop"]
    assert channel.take() == []


def test_channel_refuses_unknown_actions_and_an_unstoppable_set(clock: FakeClock) -> None:
    channel = TeleopChannel(("forward", "stop"), clock=clock)
    with pytest.raises(ValueError, match="'path' is not one of"):
        channel.push("path")
    with pytest.raises(ValueError, match="cannot stop it; add 'stop'"):
        TeleopChannel(("forward",))
    with pytest.raises(ValueError, match="at least one action"):
        TeleopChannel(())


def test_channel_queue_is_bounded(clock: FakeClock) -> None:
    channel = TeleopChannel(ACTIONS, clock=clock)
    for _ in range(32):
        channel.push("stop")
    with pytest.raises(ValueError, match="waiting for the loop"):
        channel.push("stop")


def test_held_motion_stops_once_when_the_heartbeat_goes_quiet(clock: FakeClock) -> None:
    channel = TeleopChannel(ACTIONS, heartbeat_timeout_s=0.5, clock=clock)
    channel.push("forward")
    assert channel.take() == ["forward"]
    for _ in range(5):  # heartbeats every 0.3 s keep it going
        clock.t += 0.3
        channel.heartbeat()
        assert channel.take() == []
    assert channel.held == "forward"
    clock.t += 0.51
    assert channel.take() == ["stop"]
    assert channel.held is None and channel.lost == 1
    clock.t += 5.0
    assert channel.take() == []  # nothing held: no second stop


def test_no_stop_without_a_held_motion(clock: FakeClock) -> None:
    channel = TeleopChannel(ACTIONS, clock=clock)
    channel.push("forward")
    channel.push("stop")  # released in time
    clock.t += 10.0
    assert channel.take() == ["forward", "stop"]
    assert channel.lost == 0


def test_rate_limiter_allows_a_burst_then_the_rate(clock: FakeClock) -> None:
    limit = RateLimiter(10.0, 3, clock=clock)
    assert [limit.allow() for _ in range(4)] == [True, True, True, False]
    clock.t += 0.15  # 1.5 tokens back
    assert limit.allow() and not limit.allow()
    with pytest.raises(ValueError, match="rate_hz"):
        RateLimiter(0.0, 1)
    with pytest.raises(ValueError, match="burst"):
        RateLimiter(1.0, 0)


# the server -------------------------------------------------------------------------
def test_listens_on_loopback_only_by_default(view: LiveView) -> None:
    assert view._server.server_address[0] == "127.0.0.1"
    url = urlsplit(view.url)
    assert (url.hostname, url.port) == ("127.0.0.1", view.port)
    assert url.query == f"token={view.token}" and len(view.token) >= 32
    other_run = LiveView(port=0, clock=FakeClock())
    other_run.close()
    assert other_run.token != view.token  # a token per run
    with pytest.raises(ConnectionRefusedError):  # nothing on the machine's other addresses
        other = socket.create_connection(("127.0.0.2", view.port), timeout=2)
        other.close()


def test_page_needs_the_token_and_loads_nothing_from_elsewhere(view: LiveView) -> None:
    assert request(view, "GET", "/", token=None)[0] == 403
    assert request(view, "GET", "/", token="x" * 43)[0] == 403
    status, headers, body = request(view, "GET", "/")
    assert status == 200 and headers["Content-Type"].startswith("text/html")
    page = body.decode()
    assert "<script>" in page and "<style>" in page
    for external in ("src=\"http", "href=\"http", "<link", "src=\"//", "@import"):
        assert external not in page
    assert "frame-ancestors 'none'" in headers["Content-Security-Policy"]
    assert headers["Referrer-Policy"] == "no-referrer"


def test_foreign_host_header_is_refused(view: LiveView) -> None:
    # a DNS-rebinding page reaches 127.0.0.1 under its own name
    assert request(view, "GET", "/status.json", host=f"evil.example:{view.port}")[0] == 403
    assert request(view, "GET", "/status.json", host=f"localhost:{view.port}")[0] == 200
    assert command(view, "forward", host=f"evil.example:{view.port}")[0] == 403
    assert view.take_actions() == []


def test_commands_need_the_token_in_the_header(view: LiveView) -> None:
    status, body = command(view, "forward", token=None)
    assert status == 403 and "token" in body["error"]
    assert command(view, "forward", token="wrong-token-of-enough-length")[0] == 403
    assert view.take_actions() == []
    assert command(view, "forward") == (200, {"queued": "forward"})
    assert view.take_actions() == ["forward"]


def test_another_origin_cannot_drive(view: LiveView) -> None:
    for headers in ({"Origin": "http://evil.example"},
                    {"Origin": f"http://localhost:{view.port}"},  # not the Host it sent
                    {"Sec-Fetch-Site": "cross-site"},
                    {"Sec-Fetch-Site": "same-site"}):
        status, body = command(view, "forward", headers=headers)
        assert status == 403, headers
        assert "may not drive" in body["error"]
    ok = command(view, "stop", headers={"Origin": f"http://127.0.0.1:{view.port}",
                                        "Sec-Fetch-Site": "same-origin"})
    assert ok[0] == 200
    assert view.take_actions() == ["stop"]


def test_bad_command_bodies_are_400_or_415(view: LiveView) -> None:
    assert command(view, "fly")[0] == 400
    status, _, _ = request(view, "POST", "/command", body=b"not json")
    assert status == 400
    status, _, _ = request(view, "POST", "/command", body=b'{"action": "stop"}',
                           headers={"Content-Type": "text/plain"})
    assert status == 415  # what a cross-site form could send
    status, _, _ = request(view, "POST", "/command", body=b"{" + b" " * 2000 + b"}")
    assert status == 400
    assert view.take_actions() == []


def test_commands_are_rate_limited(view: LiveView, clock: FakeClock) -> None:
    burst = view.config.command_burst
    codes = [command(view, "stop")[0] for _ in range(burst + 2)]
    assert codes == [200] * burst + [429, 429]
    clock.t += 1.0
    assert command(view, "stop")[0] == 200
    assert len(view.take_actions()) == burst + 1


def test_lost_page_stops_a_held_motion(view: LiveView, clock: FakeClock) -> None:
    command(view, "forward")
    assert view.take_actions() == ["forward"]
    for _ in range(4):
        clock.t += 0.3
        assert request(view, "POST", "/heartbeat", body=b"{}")[0] == 200
        assert view.take_actions() == []
    clock.t += 0.6  # the page is gone
    assert view.take_actions() == ["stop"]
    status = json.loads(request(view, "GET", "/status.json")[2])
    assert status["lost"] == 1 and status["held"] is None


def test_a_view_without_teleop_refuses_commands() -> None:
    v = LiveView(port=0)
    try:
        status, body = command(v, "forward")
        assert status == 409 and "no teleop" in body["error"]
        assert v.take_actions() == []
        assert json.loads(request(v, "GET", "/status.json")[2])["teleop"] == []
    finally:
        v.close()


def test_status_and_frames_follow_the_steps(view: LiveView, clock: FakeClock) -> None:
    assert request(view, "GET", "/frame.jpg")[0] == 503  # no frame yet
    before = json.loads(request(view, "GET", "/status.json")[2])  # a page is watching now
    assert before["index"] == -1 and before["fields"]["mode"] == NA
    info = {"segment": 1, "mode": "forward", "distance_m": 1.25}
    view.on_step(record(7, info=info, v=0.15))
    status = json.loads(request(view, "GET", "/status.json")[2])
    assert status["index"] == 7 and status["frame"] == 0
    assert status["fields"]["segment"] == "2" and status["fields"]["mode"] == "forward"
    assert status["fields"]["distance"] == "1.25 m" and "+0.15" in status["fields"]["command"]
    assert status["teleop"] == list(ACTIONS)
    code, headers, jpeg = request(view, "GET", "/frame.jpg")
    assert code == 200 and headers["Content-Type"] == "image/jpeg"
    img = cv2.imdecode(np.frombuffer(jpeg, np.uint8), cv2.IMREAD_COLOR)
    assert img.shape[1] == 320 and img.shape[0] > 240  # the frame under the banner
    view.on_step(record(8))  # too soon for max_fps: same frame
    assert json.loads(request(view, "GET", "/status.json")[2])["frame"] == 0
    clock.t += 0.2
    view.on_step(record(9))
    assert json.loads(request(view, "GET", "/status.json")[2])["frame"] == 1
    assert request(view, "GET", "/frame.jpg")[2] != jpeg


def test_frames_are_drawn_only_while_a_page_watches(clock: FakeClock) -> None:
    drawn = []

    def draw(rec: StepRecord) -> np.ndarray:
        drawn.append(rec.index)
        return rec.frame

    v = LiveView(port=0, draw=draw, clock=clock, config=ViewConfig(watch_s=2.0))
    try:
        v.on_step(record(0))
        assert drawn == []
        request(v, "GET", "/status.json")
        clock.t += 1.0
        v.on_step(record(1))
        clock.t += 5.0
        v.on_step(record(2))
        assert drawn == [1]
    finally:
        v.close()


def test_a_broken_overlay_falls_back_to_the_banner(clock: FakeClock,
                                                   caplog: pytest.LogCaptureFixture) -> None:
    v = LiveView(port=0, draw=lambda rec: np.zeros((4, 4), np.uint8), clock=clock)
    try:
        request(v, "GET", "/status.json")
        v.on_step(record(0))
        assert request(v, "GET", "/frame.jpg")[0] == 200
        assert "could not be drawn" in caplog.text
    finally:
        v.close()


def test_status_fields_of_replay_hybrid_and_a_robot() -> None:
    class Robot:
        link_errors = 2

        class last_telemetry:  # stands for a Telemetry message
            battery_motor_v = 7.1234

    replay = {"segment": 0, "distance_m": 2.0, "segment_length_m": 5.5, "confidence": 0.8,
              "locked": True}
    fields = status_fields(record(1, status="ok", info=replay), Robot())
    assert fields["distance"] == "2.00 / 5.50 m" and fields["confidence"] == "0.80 locked"
    assert fields["link"] == "ok, 2 errors so far" and fields["battery"] == "7.12 V"
    hybrid = {"primitive": "node", "name": "plaza",
              "inner": {"segment": 2, "mode_px": 1.0, "histogram": {"confidence": 0.5}}}
    fields = status_fields(record(1, status="ok", info=hybrid))
    assert fields["primitive"] == "node plaza" and fields["segment"] == "3"
    assert fields["confidence"] == "0.50"
    assert fields["battery"] == NA and fields["link"] == NA
    teaching = {"mode": "teaching", "primitive": "node", "name": "plaza",
                "inner": {"mode": "forward", "segment": 0, "distance_m": 0.5}}
    fields = status_fields(record(1, info=teaching))
    assert fields["mode"] == "teaching: forward" and fields["distance"] == "0.50 m"
    stale = status_fields(record(1, status="stale", frame=np.zeros((0, 0, 3), np.uint8)))
    assert stale["link"].startswith("stale")


def test_arguments_are_checked() -> None:
    with pytest.raises(ValueError, match="port=70000"):
        LiveView(port=70000)
    with pytest.raises(ValueError, match="host="):
        LiveView(port=0, host=" ")
    with pytest.raises(ValueError, match="token must be"):
        LiveView(port=0, token="short")
    with pytest.raises(ValueError, match="max_fps"):
        ViewConfig(max_fps=0)


def test_a_wildcard_bind_accepts_any_host_but_still_needs_the_token() -> None:
    v = LiveView(port=0, host="0.0.0.0", teleop=ACTIONS)
    try:
        assert v.allowed_hosts() is None
        assert urlsplit(v.url).hostname == "127.0.0.1"
        assert request(v, "GET", "/status.json", host="robot.lan:1")[0] == 200
        assert request(v, "GET", "/status.json", host="robot.lan:1", token=None)[0] == 403
        assert command(v, "forward", host="robot.lan:1",
                       headers={"Origin": "http://evil.example"})[0] == 403
    finally:
        v.close()


# through the loop ---------------------------------------------------------------------
class RecordingPlant:
    """A plant whose frames change every step and that keeps every command it gets."""

    def __init__(self) -> None:
        self.commands: list[Command] = []
        self.pose = Pose2D()

    def camera(self) -> np.ndarray:
        return np.full((240, 320, 3), len(self.commands) % 256, np.uint8)

    @property
    def odometry_pose(self) -> Pose2D:
        return self.pose

    @property
    def true_pose(self) -> None:
        return None

    def step(self, cmd: Command, dt: float) -> None:
        self.commands.append(cmd)
        self.pose = Pose2D(self.pose.x + cmd.v * dt, 0.0, 0.0)


class DrivenTeacher:
    """The operator methods of a chapter-5 teacher and a step that obeys them."""

    def __init__(self) -> None:
        self.command = Command.stop()

    def forward(self) -> None:
        self.command = Command(0.15, 0.0)

    def turn(self, direction: float) -> None:
        self.command = Command(0.0, 0.5 * direction)

    def stop(self) -> None:
        self.command = Command.stop()

    def step(self, frame: np.ndarray, odometry: Pose2D) -> NavigatorOutput:
        return NavigatorOutput(self.command, "teaching", {}, {"mode": "x"})


def test_page_commands_reach_the_plant_through_the_keyboard_teleop(clock: FakeClock) -> None:
    from exanav.pipeline.cli.teach import TEACH_ACTIONS, KeyboardTeleop

    v = LiveView(port=0, teleop=TEACH_ACTIONS, clock=clock)
    plant, teacher = RecordingPlant(), DrivenTeacher()
    teleop = KeyboardTeleop(teacher, None, extra=v.take_actions)
    script = {2: "forward", 5: "left", 8: "stop", 11: "quit"}

    def before_step(log) -> None:
        action = script.get(len(log))
        if action is not None:
            assert command(v, action)[0] == 200
        teleop(log)

    log = run(teacher, plant, rate_hz=5.0, max_time_s=60.0, before_step=before_step,
              stop_when=teleop.stop_when, sinks=[v])
    assert log.stop_reason == "stop_when"
    assert [c.v for c in plant.commands[:5]] == [0.0, 0.0, 0.15, 0.15, 0.15]
    assert plant.commands[5].w > 0 and plant.commands[8] == Command.stop()
    assert len(plant.commands) == 12
    with pytest.raises(OSError):  # the run closed the view: its port is free again
        http.client.HTTPConnection("127.0.0.1", v.port, timeout=2).request("GET", "/")


# the command line ---------------------------------------------------------------------
def test_cli_view_host_without_view_is_a_one_line_error(capsys, tmp_path) -> None:
    from exanav.pipeline.cli import main

    rc = main(["teach", "--sim", "plaza", "--auto", "--map", "m", "--maps-dir",
               str(tmp_path), "--view-host", "0.0.0.0"])
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2 and len(err) == 1
    assert "--view-host 0.0.0.0" in err[0] and "add --view" in err[0]


def test_cli_view_on_a_taken_port_is_a_one_line_error(capsys) -> None:
    from exanav.pipeline.cli import main

    with socket.socket() as taken:
        taken.bind(("127.0.0.1", 0))
        taken.listen()
        port = taken.getsockname()[1]
        rc = main(["follow", "--sim", "plaza", "--max-time", "0.5", "--view", str(port)])
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2 and len(err) == 1
    assert f"--view {port}: cannot listen on 127.0.0.1:{port}" in err[0]
    assert "--view 0" in err[0]


def test_cli_follow_view_needs_a_closed_loop(capsys, tmp_path) -> None:
    from exanav.pipeline.cli import main

    rc = main(["follow", "--images", str(tmp_path), "--view"])
    err = capsys.readouterr().err
    assert rc == 2 and "--view needs a closed loop" in err


def test_hybrid_teleop_takes_the_page_actions_too() -> None:
    from exanav.pipeline.cli.teach_hybrid import HYBRID_ACTIONS, HybridKeyboardTeleop

    class HybridTeacher:
        def __init__(self) -> None:
            self.route: list = []
            self.teacher = None
            self.message = ""
            self.started: list[str] = []

        def start_node(self, name: str) -> None:
            self.started.append(name)

    teacher = HybridTeacher()
    pending = [["landmarks"], [], ["quit"]]
    teleop = HybridKeyboardTeleop(teacher, None, nodes="plaza", typed={},
                                  extra=lambda: pending.pop(0))
    for _ in range(3):
        teleop(None)
    assert teacher.started == ["plaza"] and teleop.stop_when(None)
    assert {"landmarks", "path", "end", "typed", "quit", "forward", "stop"} <= set(HYBRID_ACTIONS)


def _line_with(stream, text: str, lines: list[str]) -> str:
    for line in stream:
        lines.append(line)
        if text in line:
            return line
    raise AssertionError(f"no line with {text!r} in {lines}")


@pytest.mark.slow
def test_cli_teach_is_driven_from_the_view_without_a_terminal(tmp_path) -> None:
    """``exanav teach --sim plaza --view 0`` with no terminal: the page alone drives and saves."""
    import subprocess
    import sys
    import time

    proc = subprocess.Popen(
        [sys.executable, "-m", "exanav.pipeline", "teach", "--sim", "plaza", "--map", "web",
         "--maps-dir", str(tmp_path), "--view", "0", "--scheme", "orb", "--period", "0.1"],
        stdin=subprocess.DEVNULL, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        lines: list[str] = []
        url = urlsplit(_line_with(proc.stderr, "live view: http", lines).split()[-1])
        assert (url.hostname, url.query[:6]) == ("127.0.0.1", "token=")

        class Remote:  # what `request` needs of a view
            port = url.port
            token = url.query[len("token="):]

        def status() -> dict:
            return json.loads(request(Remote, "GET", "/status.json")[2])

        deadline = time.monotonic() + 60.0
        assert command(Remote, "forward")[0] == 200
        while not (status().get("v") or 0) > 0:
            assert time.monotonic() < deadline, "the forward command never reached the robot"
            time.sleep(0.05)
        assert command(Remote, "quit")[0] == 200
        out, err = proc.communicate(timeout=60)
    finally:
        proc.kill()
        proc.wait()
    assert proc.returncode == 0, err
    assert "saved map web: 1 segments" in out
    assert (tmp_path / "web.lmap").is_file()


def test_runs_of_one_command_share_a_view(clock: FakeClock) -> None:
    v = LiveView(port=0, clock=clock)
    try:
        request(v, "GET", "/status.json")
        for phase, shade in enumerate((40, 200)):
            sink = v.run_sink(lambda rec, shade=shade: np.full((60, 80, 3), shade, np.uint8))
            log = run(DrivenTeacher(), RecordingPlant(), rate_hz=5.0, max_time_s=0.2,
                      sinks=[sink])
            assert log.stop_reason == "time"
            img = cv2.imdecode(np.frombuffer(request(v, "GET", "/frame.jpg")[2], np.uint8),
                               cv2.IMREAD_COLOR)
            assert img.shape == (60, 80, 3) and abs(int(img.mean()) - shade) <= 2, phase
            clock.t += 1.0
        assert request(v, "GET", "/status.json")[0] == 200  # still serving after both runs
    finally:
        v.close()
    with pytest.raises(ValueError, match="draw="):
        v.run_sink(draw="overlay")


def test_request_logs_leave_the_token_out(view: LiveView, caplog: pytest.LogCaptureFixture) -> None:
    with caplog.at_level("DEBUG", logger="exanav.pipeline.view.server"):
        assert request(view, "GET", "/status.json")[0] == 200
        assert request(view, "GET", "/nowhere")[0] == 404
    assert "/status.json" in caplog.text and "/nowhere" in caplog.text
    assert view.token not in caplog.text
