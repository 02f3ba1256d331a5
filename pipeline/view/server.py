"""The live web view: a sink of the run loop that serves its overlay, status and teleop.

:class:`LiveView` is a :class:`exanav.pipeline.runner.Sink`. Made before the run, it binds a
small HTTP server (the standard library's :class:`~http.server.ThreadingHTTPServer`, in
a daemon thread) on ``127.0.0.1`` by default and serves:

``GET /?token=T``
    The page (:mod:`exanav.pipeline.view._page`: inline HTML, CSS and script, nothing else).
``GET /status.json?token=T``
    The last step: index, time, command, the status rows of
    :func:`exanav.pipeline.view.status.status_fields`, the navigator's ``info`` (JSON-safe),
    the teleop actions this run accepts and the number of the newest frame.
``GET /frame.jpg?token=T``
    The newest overlay as JPEG (drawn at most ``max_fps`` times a second, and only
    while a page is watching).
``POST /command`` ``{"action": NAME}`` and ``POST /heartbeat``
    Teleop, into the :class:`~exanav.pipeline.view.teleop.TeleopChannel` that the loop's
    ``before_step`` empties with :meth:`LiveView.take_actions`.

Security: since teleop moves a robot, every request needs the run's random token (a
query parameter for GETs, the ``X-Exanav-Token`` header for POSTs: a header no page of
another origin can send without a CORS preflight, which this server never grants),
else 403. The ``Host`` header must name the loopback address the server listens on
(a DNS-rebinding page gets 403), a POST's ``Origin`` (when sent) must be this server's
and its ``Content-Type`` JSON; commands are rate-limited (429). A held motion stops
when the page's heartbeat goes quiet for ``heartbeat_timeout_s``.
"""

from __future__ import annotations

import hmac
import ipaddress
import json
import logging
import math
import secrets
import socket
import threading
import time
from collections.abc import Callable, Iterable
from dataclasses import dataclass
from http import HTTPStatus
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from typing import Any
from urllib.parse import parse_qs, urlsplit

import cv2
import numpy as np

from exanav.pipeline.runner import StepRecord
from exanav.pipeline.sinks import json_safe
from exanav.pipeline.view._page import PAGE
from exanav.pipeline.view.status import FIELDS, NA, banner_overlay, status_fields
from exanav.pipeline.view.teleop import RateLimiter, TeleopChannel

__all__ = ["DEFAULT_PORT", "LiveView", "ViewConfig"]

_log = logging.getLogger(__name__)

#: ``--view`` without a port listens here.
DEFAULT_PORT = 8765

_MAX_BODY = 1024  # the largest command body read [bytes]
_TOKEN_HEADER = "X-Exanav-Token"
_LOOPBACK_NAMES = ("127.0.0.1", "localhost", "[::1]")
_SECURITY_HEADERS = {
    "Cache-Control": "no-store",
    "X-Content-Type-Options": "nosniff",
    "Referrer-Policy": "no-referrer",  # the URL holds the token
    "X-Frame-Options": "DENY",
    "Content-Security-Policy": (
        "default-src 'none'; script-src 'unsafe-inline'; style-src 'unsafe-inline'; "
        "img-src 'self'; connect-src 'self'; base-uri 'none'; form-action 'none'; "
        "frame-ancestors 'none'"
    ),
}


@dataclass(frozen=True)
class ViewConfig:
    """Knobs of the live view.

    Attributes
    ----------
    max_fps : float
        Most overlays drawn and encoded a second (> 0).
    jpeg_quality : int
        JPEG quality, 1..100.
    watch_s : float
        Frames are drawn only while a page has asked for something this recently [s].
    heartbeat_timeout_s : float
        A held motion stops after this long without a heartbeat [s].
    command_rate_hz, command_burst : float, int
        Token bucket of ``POST /command``: sustained rate [1/s] and burst.
    heartbeat_rate_hz, heartbeat_burst : float, int
        Token bucket of ``POST /heartbeat`` (the page sends 10 a second).
    """

    max_fps: float = 10.0
    jpeg_quality: int = 80
    watch_s: float = 2.0
    heartbeat_timeout_s: float = 0.5
    command_rate_hz: float = 10.0
    command_burst: int = 10
    heartbeat_rate_hz: float = 40.0
    heartbeat_burst: int = 20

    def __post_init__(self) -> None:
        for name in ("max_fps", "watch_s", "heartbeat_timeout_s", "command_rate_hz",
                     "heartbeat_rate_hz"):
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and math.isfinite(value) and value > 0):
                raise ValueError(f"{name}={value!r} must be a positive number")
        if not (isinstance(self.jpeg_quality, int) and 1 <= self.jpeg_quality <= 100):
            raise ValueError(f"jpeg_quality={self.jpeg_quality!r} must be an integer 1..100")


def _is_loopback(host: str) -> bool:
    if host == "localhost":
        return True
    try:
        return ipaddress.ip_address(host.strip("[]")).is_loopback
    except ValueError:
        return False


class _Server(ThreadingHTTPServer):
    daemon_threads = True
    allow_reuse_address = False  # a second view on the same port must fail, not share it

    def __init__(self, address: tuple[str, int], view: LiveView) -> None:
        if ":" in address[0]:
            self.address_family = socket.AF_INET6
        self.view = view
        super().__init__(address, _Handler)


class LiveView:
    """Serve a run's overlay, status and teleop on a local web page (a Sink).

    Parameters
    ----------
    draw : callable, optional
        ``draw(record) -> (H, W, 3) uint8 RGB``, the overlay of a step (default
        :func:`~exanav.pipeline.view.status.banner_overlay`: the frame under a status banner).
    plant : object, optional
        The run's plant, for the link and battery rows (read each step).
    teleop : iterable of str
        The operator actions the page may send (empty: a view without teleop).
    host : str
        Address to listen on (``127.0.0.1``; anything else exposes the view to that
        network, still behind the token).
    port : int
        TCP port, 0..65535 (0: any free port; :attr:`port` says which).
    token : str, optional
        The secret every request must carry (default: 32 random bytes, URL-safe).
    clock : callable
        Monotonic seconds for frame pacing, rate limits and the heartbeat.
    config : ViewConfig, optional

    Raises
    ------
    ValueError
        Bad ``port`` or ``host`` text.
    OSError
        If the address cannot be listened on (in use, not this machine's).
    """

    def __init__(
        self,
        *,
        draw: Callable[[StepRecord], np.ndarray] | None = None,
        plant: Any = None,
        teleop: Iterable[str] = (),
        host: str = "127.0.0.1",
        port: int = DEFAULT_PORT,
        token: str | None = None,
        clock: Callable[[], float] = time.monotonic,
        config: ViewConfig | None = None,
    ) -> None:
        if isinstance(port, bool) or not isinstance(port, int) or not 0 <= port <= 65535:
            raise ValueError(f"port={port!r} must be an integer 0..65535 (0: any free port)")
        if not isinstance(host, str) or not host.strip() or any(c.isspace() for c in host):
            raise ValueError(f"host={host!r} must be an address such as 127.0.0.1")
        if draw is not None and not callable(draw):
            raise ValueError(f"draw={draw!r} must be a callable draw(record) -> RGB image")
        self.config = config or ViewConfig()
        self.draw = draw or banner_overlay
        self.plant = plant
        self.clock = clock
        self.token = token if token is not None else secrets.token_urlsafe(32)
        if len(self.token) < 16:
            raise ValueError("token must be at least 16 characters (default: a random one)")
        actions = tuple(teleop)
        self.teleop = (TeleopChannel(actions, heartbeat_timeout_s=self.config.heartbeat_timeout_s,
                                     clock=clock) if actions else None)
        self.command_limit = RateLimiter(self.config.command_rate_hz, self.config.command_burst,
                                         clock=clock)
        self.heartbeat_limit = RateLimiter(self.config.heartbeat_rate_hz,
                                           self.config.heartbeat_burst, clock=clock)
        self._lock = threading.Lock()
        self._status: dict[str, Any] = self._empty_status()
        self._jpeg: bytes | None = None
        self._frame_id = -1
        self._last_frame_t = -math.inf
        self._watched_t = -math.inf
        self._draw_failed = False
        self._server = _Server((host.strip("[]"), port), self)
        self.host = host
        self.port = int(self._server.server_address[1])
        self._closed = False
        self._thread = threading.Thread(target=self._server.serve_forever,
                                        kwargs={"poll_interval": 0.1},
                                        name=f"exanav-view-{self.port}", daemon=True)
        self._thread.start()

    # addresses ---------------------------------------------------------------------
    @property
    def url(self) -> str:
        """The page's address with the token (what the operator opens)."""
        host = self.host
        if host in ("0.0.0.0", "::", "[::]"):
            host = "127.0.0.1"  # a wildcard is no address to open; this machine is one
        if ":" in host and not host.startswith("["):
            host = f"[{host}]"
        return f"http://{host}:{self.port}/?token={self.token}"

    def allowed_hosts(self) -> set[str] | None:
        """``Host`` header values accepted; None (any, the token decides) off loopback."""
        if not _is_loopback(self.host.strip("[]")):
            return None
        names = {*_LOOPBACK_NAMES, self.host if ":" not in self.host else f"[{self.host}]"}
        return {f"{name}:{self.port}" for name in names}

    # the loop's side ---------------------------------------------------------------
    def take_actions(self) -> list[str]:
        """Return the page's actions since the last call (``stop`` when its heartbeat died)."""
        return self.teleop.take() if self.teleop is not None else []

    def on_step(self, record: StepRecord) -> None:
        """Publish the step's status; draw and encode its overlay when a page is watching."""
        self.publish(record, self.draw)

    def run_sink(self, draw: Callable[[StepRecord], np.ndarray] | None = None) -> _RunSink:
        """Return a sink for one of several runs that share this view (a command of phases).

        The sink publishes with ``draw`` (default: the view's own); its ``close`` leaves
        the view serving, so the page stays up between runs. Close the view itself
        after the last run.
        """
        if draw is not None and not callable(draw):
            raise ValueError(f"draw={draw!r} must be a callable draw(record) -> RGB image")
        return _RunSink(self, draw or self.draw)

    def publish(self, record: StepRecord, draw: Callable[[StepRecord], np.ndarray]) -> None:
        """Publish ``record``'s status, and its overlay by ``draw`` when one is due."""
        status = self._status_of(record)
        now = self.clock()
        with self._lock:
            watched = now - self._watched_t <= self.config.watch_s
            due = now - self._last_frame_t >= 1.0 / self.config.max_fps
        jpeg = self._encode(record, draw) if watched and due else None
        with self._lock:
            if jpeg is not None:
                self._jpeg = jpeg
                self._frame_id += 1
                self._last_frame_t = now
            status["frame"] = self._frame_id
            self._status = status

    def close(self) -> None:
        """Stop serving and release the port (once)."""
        if self._closed:
            return
        self._closed = True
        self._server.shutdown()
        self._server.server_close()
        self._thread.join(timeout=5.0)

    # what the server's threads read ------------------------------------------------
    def status(self) -> dict[str, Any]:
        """Return the newest status object (a copy), marking the view as watched."""
        with self._lock:
            self._watched_t = self.clock()
            out = dict(self._status)
        if self.teleop is not None:
            out["held"] = self.teleop.held
            out["lost"] = self.teleop.lost
        return out

    def frame(self) -> tuple[int, bytes | None]:
        """Return the newest frame's number and JPEG bytes (None before the first)."""
        with self._lock:
            self._watched_t = self.clock()
            return self._frame_id, self._jpeg

    def check_token(self, given: str | None) -> bool:
        """Whether ``given`` is this run's token (compared in constant time)."""
        return given is not None and hmac.compare_digest(given.encode(), self.token.encode())

    # helpers -----------------------------------------------------------------------
    def _empty_status(self) -> dict[str, Any]:
        return {"index": -1, "t": 0.0, "fields": dict.fromkeys(FIELDS, NA), "info": {},
                "teleop": list(self.teleop.actions) if self.teleop else [], "frame": -1}

    def _status_of(self, record: StepRecord) -> dict[str, Any]:
        out = record.output
        return {
            "index": record.index,
            "t": json_safe(record.t),
            "v": json_safe(out.command.v),
            "w": json_safe(out.command.w),
            "fields": status_fields(record, self.plant),
            "info": json_safe(out.info) or {},
            "teleop": list(self.teleop.actions) if self.teleop else [],
        }

    def _encode(self, record: StepRecord,
                draw: Callable[[StepRecord], np.ndarray]) -> bytes | None:
        if not record.frame.size:
            draw = banner_overlay  # a stale cycle has no frame to draw on
        try:
            img = np.asarray(draw(record))
            if img.ndim != 3 or img.shape[2] != 3 or img.dtype != np.uint8:
                raise ValueError(f"draw returned an image of shape {img.shape} and dtype "
                                 f"{img.dtype}; it must be (H, W, 3) uint8 RGB")
        except Exception as exc:  # a broken overlay must not stop the robot's run
            if not self._draw_failed:
                _log.warning("live view: the overlay could not be drawn (%s); showing the "
                             "plain frame", exc)
                self._draw_failed = True
            img = banner_overlay(record)
        bgr = cv2.cvtColor(np.ascontiguousarray(img), cv2.COLOR_RGB2BGR)
        ok, buf = cv2.imencode(".jpg", bgr, [cv2.IMWRITE_JPEG_QUALITY, self.config.jpeg_quality])
        return buf.tobytes() if ok else None


class _RunSink:
    """One run's sink of a shared :class:`LiveView` (see :meth:`LiveView.run_sink`)."""

    def __init__(self, view: LiveView, draw: Callable[[StepRecord], np.ndarray]) -> None:
        self.view = view
        self.draw = draw

    def on_step(self, record: StepRecord) -> None:
        """Publish the step on the shared view."""
        self.view.publish(record, self.draw)

    def close(self) -> None:
        """End this run only: the view keeps serving for the next one."""


class _Handler(BaseHTTPRequestHandler):
    server: _Server
    server_version = "exanav-view"
    sys_version = ""

    def log_request(self, code: int | str = "-", size: int | str = "-") -> None:
        # the path only: the query holds the token
        _log.debug("live view %s %s %s -> %s", self.address_string(), self.command,
                   urlsplit(getattr(self, "path", "")).path, code)

    def log_message(self, format: str, *args: Any) -> None:
        _log.debug("live view %s: " + format, self.address_string(), *args)

    # replies -----------------------------------------------------------------------
    def _send(self, status: HTTPStatus, body: bytes, content_type: str,
              extra: dict[str, str] | None = None) -> None:
        self.send_response(status)
        self.send_header("Content-Type", content_type)
        self.send_header("Content-Length", str(len(body)))
        for key, value in {**_SECURITY_HEADERS, **(extra or {})}.items():
            self.send_header(key, value)
        self.end_headers()
        if self.command != "HEAD":
            self.wfile.write(body)

    def _json(self, status: HTTPStatus, obj: Any) -> None:
        self._send(status, json.dumps(obj, allow_nan=False).encode(), "application/json")

    def _error(self, status: HTTPStatus, message: str) -> None:
        self._json(status, {"error": message})

    # checks ------------------------------------------------------------------------
    def _refusal(self, token: str | None) -> str | None:
        """Why this request is refused (403), or None."""
        view = self.server.view
        host = self.headers.get("Host", "")
        allowed = view.allowed_hosts()
        if allowed is not None and host not in allowed:
            return f"Host {host!r} is not this view's address; open {view.url.split('?')[0]}"
        if not view.check_token(token):
            return "missing or wrong token: open the URL printed on the terminal"
        return None

    def _post_refusal(self) -> tuple[HTTPStatus, str] | None:
        refused = self._refusal(self.headers.get(_TOKEN_HEADER))
        if refused:
            return HTTPStatus.FORBIDDEN, refused
        origin = self.headers.get("Origin")
        if origin is not None and origin != f"http://{self.headers.get('Host', '')}":
            return HTTPStatus.FORBIDDEN, f"Origin {origin!r} may not drive this robot"
        site = self.headers.get("Sec-Fetch-Site")
        if site is not None and site not in ("same-origin", "none"):
            return HTTPStatus.FORBIDDEN, f"a {site} request may not drive this robot"
        kind = self.headers.get("Content-Type", "").split(";")[0].strip().lower()
        if kind != "application/json":
            return HTTPStatus.UNSUPPORTED_MEDIA_TYPE, "send the command as application/json"
        return None

    def _body(self) -> Any:
        try:
            length = int(self.headers.get("Content-Length", "0"))
        except ValueError:
            length = -1
        if not 0 <= length <= _MAX_BODY:
            raise ValueError(f"Content-Length must be 0..{_MAX_BODY} bytes")
        data = self.rfile.read(length) if length else b"{}"
        try:
            return json.loads(data.decode("utf-8"))
        except (UnicodeDecodeError, json.JSONDecodeError) as exc:
            raise ValueError(f"the body is not JSON: {exc}") from None

    # routes ------------------------------------------------------------------------
    def do_GET(self) -> None:
        url = urlsplit(self.path)
        token = parse_qs(url.query).get("token", [None])[0]
        routes = {"/": self._page, "/index.html": self._page, "/status.json": self._status,
                  "/frame.jpg": self._frame}
        route = routes.get(url.path)
        if route is None:
            self._error(HTTPStatus.NOT_FOUND, f"no {url.path} here; the page is /")
            return
        refused = self._refusal(token)
        if refused:
            self._error(HTTPStatus.FORBIDDEN, refused)
            return
        route()

    do_HEAD = do_GET

    def _page(self) -> None:
        self._send(HTTPStatus.OK, PAGE.encode(), "text/html; charset=utf-8")

    def _status(self) -> None:
        self._json(HTTPStatus.OK, self.server.view.status())

    def _frame(self) -> None:
        number, jpeg = self.server.view.frame()
        if jpeg is None:
            self._error(HTTPStatus.SERVICE_UNAVAILABLE, "no frame yet")
            return
        self._send(HTTPStatus.OK, jpeg, "image/jpeg", {"X-Frame-Number": str(number)})

    def do_POST(self) -> None:
        path = urlsplit(self.path).path
        if path not in ("/command", "/heartbeat"):
            self._error(HTTPStatus.NOT_FOUND, f"no {path} here; POST /command or /heartbeat")
            return
        refused = self._post_refusal()
        if refused:
            self._error(*refused)
            return
        view = self.server.view
        if view.teleop is None:
            self._error(HTTPStatus.CONFLICT, "this run takes no teleop: the navigator drives")
            return
        if path == "/heartbeat":
            self._heartbeat(view)
        else:
            self._command(view)

    def _heartbeat(self, view: LiveView) -> None:
        if not view.heartbeat_limit.allow():
            self._error(HTTPStatus.TOO_MANY_REQUESTS, "heartbeats too fast")
            return
        assert view.teleop is not None
        view.teleop.heartbeat()
        self._json(HTTPStatus.OK, {"held": view.teleop.held})

    def _command(self, view: LiveView) -> None:
        if not view.command_limit.allow():
            self._error(HTTPStatus.TOO_MANY_REQUESTS,
                        f"commands too fast: at most {view.config.command_rate_hz:g} a second")
            return
        assert view.teleop is not None
        try:
            body = self._body()
            action = body.get("action") if isinstance(body, dict) else None
            if not isinstance(action, str):
                raise ValueError('send {"action": NAME}')
            view.teleop.push(action)
        except ValueError as exc:
            self._error(HTTPStatus.BAD_REQUEST, str(exc))
            return
        self._json(HTTPStatus.OK, {"queued": action})
