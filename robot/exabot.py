"""The host-side ExaBot driver: commands, telemetry, heartbeat and safety.

:class:`ExaBot` talks ``robot/PROTOCOL.md`` over an injected transport (see
:mod:`exanav.robot.link`); :meth:`ExaBot.open` builds one from a URL. Two daemon threads run
beside the caller: a *reader* that decodes every incoming frame and hands each reply to
the request waiting for its sequence number, and a *heartbeat* that keeps the firmware's
250 ms watchdog fed while the link works.

Safety rules (host side):

- Requests time out (``timeout_s``, measured on the injected ``clock``) and are retried
  at most ``retries`` times with the same sequence number (the firmware answers a repeat
  without executing it twice).
- :meth:`ExaBot.emergency_stop` never waits for another request: it writes its frame at
  once (three copies, for lossy links) and only then waits for the ack.
- The heartbeat sends ``Heartbeat`` only while the last speed command was acknowledged;
  after a failed speed command, after the firmware reports a watchdog trip, or while the
  optional ``command_ttl_s`` has expired, it sends ``Stop`` instead, so a stale speed is
  never kept alive.
- ``link_loss_after`` consecutive heartbeat failures declare the link lost: the driver
  sends best-effort ``Stop`` frames, calls ``on_link_lost`` and refuses speed commands
  (:class:`~exanav.robot.errors.LinkLostError`) until a heartbeat succeeds again; speeds are
  never restored automatically.

Authentication: with ``key=`` every frame is signed (a fresh timestamp per frame, retries
included) and only replies signed by the board, newer than the last one, are accepted
(``robot/PROTOCOL.md``, section 2.1). :meth:`ExaBot.open` refuses a ``udp://`` URL
without a key unless ``insecure=True``: on a network anyone can send frames.
"""

from __future__ import annotations

import logging
import math
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, fields

from exanav.robot.config import RobotConfig
from exanav.robot.errors import (
    AuthenticationError,
    ChecksumError,
    FrameError,
    LinkError,
    LinkLostError,
    NoResponseError,
    RobotReportedError,
)
from exanav.robot.link import Transport, as_transport, open_transport
from exanav.robot.odometry import velocity_to_pulse_rates
from exanav.robot.protocol import (
    Ack,
    ClearEmergencyStop,
    Decoder,
    EmergencyStop,
    Flags,
    Heartbeat,
    LinkStats,
    LinkStatsRequest,
    Message,
    Nack,
    ProtocolError,
    SetPidGains,
    SetWheelSpeeds,
    Stop,
    Telemetry,
    TelemetryRequest,
    encode,
)
from exanav.robot.signing import Role, Signing

__all__ = ["DriverStats", "ExaBot", "check_link_security"]

_log = logging.getLogger(__name__)

_WAIT_SLICE_S = 0.005  # real-time granularity of waits (the deadline uses ``clock``)
_KEY_HELP = "create one with `exanav keygen FILE` and give the same file to both ends"
_AUTH_KINDS = ("unsigned", "nokey", "signature", "replay")


def check_link_security(url: str, key: bytes | None, insecure: bool = False) -> None:
    """Refuse an unsigned UDP link unless ``insecure`` says so.

    Over UDP anyone who can reach the robot's port can send it frames, so a ``udp://``
    link needs a key; serial and TCP-to-emulator links may run unsigned.

    Raises
    ------
    ValueError
        For ``udp://`` with ``key=None`` and ``insecure=False`` (the message says how to
        create a key).
    """
    if url.startswith("udp://") and key is None and not insecure:
        raise ValueError(
            f"{url} is a network link and has no key, so anyone could drive the robot: "
            f"{_KEY_HELP} (--robot-key FILE here, --key FILE on the robot), or accept "
            "that risk with --robot-insecure (insecure=True in Python)"
        )


@dataclass
class DriverStats:
    """Counters of the driver's traffic."""

    requests: int = 0
    retries: int = 0
    timeouts: int = 0
    nacks: int = 0
    stale_replies: int = 0
    heartbeats: int = 0
    heartbeat_failures: int = 0
    link_losses: int = 0
    unsigned_replies: int = 0  # refused: no signature on a signed link
    bad_signatures: int = 0  # refused: another key, a forgery, or signed on an unsigned link
    replayed_replies: int = 0  # refused: a signed reply that is not newer than the last


class _Pending:
    __slots__ = ("event", "reply")

    def __init__(self) -> None:
        self.event = threading.Event()
        self.reply: Message | None = None


class ExaBot:
    """Driver for one ExaBot board.

    Parameters
    ----------
    transport : Transport
        An open link (``read``/``write``/``close``); the driver owns it from now on.
    config : RobotConfig, optional
        Kinematics and limits (track, wheel, PID period, max pulses, watchdog).
    timeout_s : float
        How long one attempt waits for its reply [s], on ``clock``.
    retries : int
        Extra attempts after the first (>= 0).
    heartbeat_s : float or None
        Heartbeat period [s] (< ``config.watchdog_s``); None: no heartbeat thread (call
        :meth:`heartbeat` yourself).
    link_loss_after : int
        Consecutive failed heartbeats that declare the link lost.
    command_ttl_s : float or None
        When set, a speed command older than this is not kept alive by the heartbeat
        (a host-side dead man's switch for a hung control loop) [s].
    clock : callable
        ``clock() -> seconds`` for deadlines and the TTL (default ``time.monotonic``).
    on_link_lost : callable, optional
        Called with the :class:`~exanav.robot.errors.LinkLostError` when the link is declared lost.
    key : bytes, optional
        The link's 32-byte key (:func:`exanav.robot.signing.load_key`): frames are signed and
        only replies signed by the board are accepted. None: unsigned (a serial link
        with signing off; see :meth:`open` for UDP).
    wall_clock : callable
        ``wall_clock() -> Unix seconds`` for signature timestamps and the replay window
        (default ``time.time``); unused without a key.

    Examples
    --------
    >>> from exanav.robot.signing import load_key
    >>> bot = ExaBot.open("udp://192.168.0.10:5005", key=load_key("robot.key"))  # doctest: +SKIP
    >>> bot.set_velocity(0.3, 0.0)  # doctest: +SKIP
    >>> bot.telemetry().sonar_mm  # doctest: +SKIP
    """

    def __init__(
        self,
        transport: Transport,
        *,
        config: RobotConfig | None = None,
        timeout_s: float = 0.1,
        retries: int = 2,
        heartbeat_s: float | None = 0.1,
        link_loss_after: int = 3,
        command_ttl_s: float | None = None,
        clock: Callable[[], float] = time.monotonic,
        on_link_lost: Callable[[LinkLostError], None] | None = None,
        key: bytes | None = None,
        wall_clock: Callable[[], float] = time.time,
    ) -> None:
        self.config = config or RobotConfig()
        if not (math.isfinite(timeout_s) and timeout_s > 0):
            raise ValueError(f"timeout_s={timeout_s!r} must be a positive number of seconds")
        if not (isinstance(retries, int) and retries >= 0):
            raise ValueError(f"retries={retries!r} must be an integer >= 0")
        if heartbeat_s is not None and not 0 < heartbeat_s < self.config.watchdog_s:
            raise ValueError(
                f"heartbeat_s={heartbeat_s!r} must be in (0, watchdog_s="
                f"{self.config.watchdog_s}) so the firmware watchdog stays fed; or None"
            )
        if not (isinstance(link_loss_after, int) and link_loss_after >= 1):
            raise ValueError(f"link_loss_after={link_loss_after!r} must be an integer >= 1")
        if command_ttl_s is not None and not command_ttl_s > 0:
            raise ValueError(f"command_ttl_s={command_ttl_s!r} must be > 0 seconds or None")
        self.signing = None if key is None else Signing(key, Role.CONTROLLER, clock=wall_clock)
        self.transport = as_transport(transport)
        self.timeout_s = float(timeout_s)
        self.retries = retries
        self.heartbeat_s = heartbeat_s
        self.link_loss_after = link_loss_after
        self.command_ttl_s = command_ttl_s
        self.clock = clock
        self.on_link_lost = on_link_lost
        self.stats = DriverStats()
        self.last_telemetry: Telemetry | None = None
        self.watchdog_tripped = False
        self._decoder = Decoder(on_error=self._on_decode_error, signing=self.signing)
        self._error_kinds: dict[str, int] = {}
        self._write_lock = threading.Lock()
        self._state_lock = threading.Lock()
        self._pending: dict[int, _Pending] = {}
        self._seq = 0
        self._speed_confirmed = False
        self._command_time = -math.inf
        self._commanded = (0.0, 0.0)
        self._heartbeat_failures = 0
        self._link_lost = threading.Event()
        self._closed = threading.Event()
        self._reader = threading.Thread(target=self._read_loop, name="exabot-reader", daemon=True)
        self._reader.start()
        self._heartbeat_thread: threading.Thread | None = None
        if heartbeat_s is not None:
            self._heartbeat_thread = threading.Thread(
                target=self._heartbeat_loop, name="exabot-heartbeat", daemon=True
            )
            self._heartbeat_thread.start()

    @classmethod
    def open(
        cls,
        url: str,
        *,
        baudrate: int = 115200,
        key: bytes | None = None,
        insecure: bool = False,
        **kwargs: object,
    ) -> ExaBot:
        """Open ``url`` (see :func:`exanav.robot.link.open_transport`) and return a driver on it.

        ``key`` signs the link; a ``udp://`` URL without one is refused unless
        ``insecure`` (:func:`check_link_security`). ``kwargs`` go to the constructor
        (``timeout_s``, ``retries``, ``heartbeat_s``, ...).
        """
        check_link_security(url, key, insecure)
        transport = open_transport(url, baudrate=baudrate)
        try:
            return cls(transport, key=key, **kwargs)  # type: ignore[arg-type]
        except BaseException:
            transport.close()
            raise

    # ------------------------------------------------------------------- state
    @property
    def link_ok(self) -> bool:
        """False once the link has been declared lost (until a heartbeat succeeds)."""
        return not self._link_lost.is_set()

    @property
    def commanded(self) -> tuple[float, float]:
        """Last acknowledged (left, right) wheel speeds [pulses per PID period]."""
        return self._commanded

    def wait_link_lost(self, timeout: float) -> bool:
        """Block until the link is declared lost or ``timeout`` real seconds pass."""
        return self._link_lost.wait(timeout)

    # ----------------------------------------------------------------- threads
    def _on_decode_error(self, error: ProtocolError) -> None:
        with self._state_lock:
            self._error_kinds[error.kind] = self._error_kinds.get(error.kind, 0) + 1
        if error.kind == "unsigned":
            self.stats.unsigned_replies += 1
        elif error.kind in ("signature", "nokey"):
            self.stats.bad_signatures += 1
        elif error.kind == "replay":
            self.stats.replayed_replies += 1

    def _read_loop(self) -> None:
        while not self._closed.is_set():
            try:
                data = self.transport.read(4096)
            except Exception as exc:  # a vanished serial port, a closed socket
                if self._closed.is_set():
                    break
                _log.error("ExaBot link read failed: %s", exc)
                self._closed.wait(0.05)  # back off instead of spinning on a dead port
                continue
            if not data:
                continue
            for message in self._decoder.feed(data):
                if not int(message.TYPE) & 0x80:  # not a reply (e.g. our own echo)
                    self.stats.stale_replies += 1
                    continue
                with self._state_lock:
                    slot = self._pending.get(message.seq)
                if slot is None or slot.event.is_set():
                    self.stats.stale_replies += 1
                    continue
                slot.reply = message
                slot.event.set()

    def _heartbeat_loop(self) -> None:
        assert self.heartbeat_s is not None
        while not self._closed.wait(self.heartbeat_s):
            self.heartbeat()

    # ---------------------------------------------------------------- requests
    def _next_seq(self) -> int:
        with self._state_lock:
            self._seq = (self._seq + 1) & 0xFFFF
            return self._seq

    def _send(self, message: Message, copies: int = 1) -> None:
        """Write ``copies`` frames of ``message``, each signed anew (a timestamp is used once).

        Signing happens under the write lock so timestamps reach the wire in order: the
        board refuses a timestamp older than one it has accepted.
        """
        with self._write_lock:
            for _ in range(copies):
                self.transport.write(encode(message, self.signing))

    def _wait(self, slot: _Pending, deadline: float) -> bool:
        while True:
            remaining = deadline - self.clock()
            if remaining <= 0:
                return slot.event.is_set()
            if slot.event.wait(min(remaining, _WAIT_SLICE_S)):
                return True

    def request(
        self,
        message: Message,
        *,
        retries: int | None = None,
        timeout_s: float | None = None,
        copies: int = 1,
    ) -> Message:
        """Send ``message`` (its ``seq`` is replaced) and return the reply.

        Parameters
        ----------
        message : Message
            A host-to-robot message.
        retries, timeout_s : optional
            Override the driver's defaults for this request.
        copies : int
            Frames written per attempt (e-stop sends several over lossy links).

        Raises
        ------
        RobotReportedError
            The firmware answered with a nack.
        NoResponseError, ChecksumError, FrameError
            No valid reply after every attempt (which one says what was seen instead).
        """
        if self._closed.is_set():
            raise LinkError("the driver is closed")
        retries = self.retries if retries is None else retries
        timeout = self.timeout_s if timeout_s is None else timeout_s
        seq = self._next_seq()
        msg = type(message)(**{**_fields(message), "seq": seq})
        encode(msg)  # a bad field raises here, before anything is sent
        slot = _Pending()
        with self._state_lock:
            self._pending[seq] = slot
            errors_before = dict(self._error_kinds)
        self.stats.requests += 1
        try:
            for attempt in range(retries + 1):
                if attempt:
                    self.stats.retries += 1
                self._send(msg, copies)
                if self._wait(slot, self.clock() + timeout):
                    break
            else:
                self.stats.timeouts += 1
                with self._state_lock:
                    seen = {
                        k: v - errors_before.get(k, 0)
                        for k, v in self._error_kinds.items()
                        if v > errors_before.get(k, 0)
                    }
                what = f"{type(msg).__name__} seq={seq}"
                tries = f"{retries + 1} attempt(s) of {timeout * 1e3:.0f} ms"
                raise self._timeout_error(what, tries, seen)
        finally:
            with self._state_lock:
                self._pending.pop(seq, None)
        reply = slot.reply
        assert reply is not None
        if isinstance(reply, Nack):
            self.stats.nacks += 1
            raise RobotReportedError(reply.reason, msg)
        return reply

    def _timeout_error(self, what: str, tries: str, seen: dict[str, int]) -> LinkError:
        """Return the error for a request without a valid reply, from what came instead."""
        if seen.get("unsigned"):
            return AuthenticationError(
                f"{what}: only unsigned replies in {tries}: the robot has no key; start it "
                "with the same key file (firmware-sim --key FILE)"
            )
        if seen.get("signature") or seen.get("nokey"):
            fix = ("give both ends the same key file" if self.signing is not None
                   else "it signs its frames: pass its key file (--robot-key FILE)")
            return AuthenticationError(
                f"{what}: only replies that fail the signature check in {tries}: {fix}"
            )
        if seen.get("replay"):
            return AuthenticationError(
                f"{what}: only replayed or stale replies in {tries}: a recorded reply, or the "
                "robot's clock is more than a minute behind this one"
            )
        if seen.get("crc"):
            return ChecksumError(f"{what}: only corrupt (CRC) replies in {tries}")
        if seen:
            return FrameError(f"{what}: only malformed replies {seen} in {tries}")
        hint = ("" if self.signing is None else
                " (a robot with another key, or with a clock more than a minute ahead of "
                "this one, stays silent: check both ends use the same key file)")
        return NoResponseError(f"{what}: no reply in {tries}{hint}")

    # ---------------------------------------------------------------- commands
    def set_wheel_speeds(self, left: float, right: float) -> None:
        """Command both wheels [encoder pulses per PID period, signed, |x| <= max].

        Raises
        ------
        ValueError
            If a speed is not finite or exceeds ``config.max_pulses_per_period``.
        LinkLostError
            While the link is declared lost.
        RobotReportedError
            E-stop latched, bumper pressed (forward), motor fault or out of range.
        """
        limit = self.config.max_pulses_per_period
        for name, value in (("left", left), ("right", right)):
            if not (math.isfinite(value) and abs(value) <= limit):
                raise ValueError(
                    f"{name}={value!r} must be a finite speed within +-{limit} pulses per "
                    "period (use set_velocity to scale a body velocity into range)"
                )
        if self._link_lost.is_set():
            raise LinkLostError("link lost: speed commands are refused until it recovers")
        try:
            self.request(SetWheelSpeeds(float(left), float(right)))
        except (LinkError, RobotReportedError):
            with self._state_lock:
                self._speed_confirmed = False  # the heartbeat now sends Stop
            raise
        with self._state_lock:
            self._speed_confirmed = True
            self._command_time = self.clock()
            self._commanded = (round(left, 2), round(right, 2))
            self.watchdog_tripped = False

    def set_velocity(self, v: float, w: float) -> tuple[float, float]:
        """Drive at ``v`` [m/s] forward and ``w`` [rad/s] counter-clockwise.

        Wheel speeds beyond the maximum are scaled down together (the turn radius is
        kept). Returns the (left, right) pulses per period sent.
        """
        left, right = velocity_to_pulse_rates(v, w, self.config)
        peak = max(abs(left), abs(right))
        limit = float(self.config.max_pulses_per_period)
        if peak > limit:
            left, right = left * limit / peak, right * limit / peak
        left, right = round(left, 2), round(right, 2)
        self.set_wheel_speeds(left, right)
        return left, right

    def stop(self) -> None:
        """Stop under control: both wheel setpoints to zero (the PIDs brake)."""
        with self._state_lock:
            self._speed_confirmed = False
            self._commanded = (0.0, 0.0)
        self.request(Stop())

    def emergency_stop(self, *, wait: bool = True) -> bool:
        """Latch the firmware's e-stop now, even while another request is in flight.

        Three copies of the frame go out immediately; with ``wait`` the call then waits
        (with retries) for the ack and raises :class:`~exanav.robot.errors.NoResponseError` if
        none comes. Returns True when acknowledged (False when ``wait=False``).
        """
        with self._state_lock:
            self._speed_confirmed = False
            self._commanded = (0.0, 0.0)
        if not wait:
            self._send(EmergencyStop(seq=self._next_seq()), copies=3)
            return False
        self.request(EmergencyStop(), copies=3)
        return True

    def clear_emergency_stop(self) -> None:
        """Release the e-stop latch (and a latched motor fault); the robot stays stopped."""
        self.request(ClearEmergencyStop())

    def set_pid_gains(self, kp: float, ki: float, kd: float) -> None:
        """Set both motors' PID gains (PWM duty per pulse; see :mod:`exanav.robot.pid`)."""
        self.request(SetPidGains(kp, ki, kd))

    def telemetry(self) -> Telemetry:
        """Request and return one :class:`~exanav.robot.protocol.Telemetry`.

        The reply is also kept as :attr:`last_telemetry`. A reported watchdog trip is
        logged and stops the heartbeat from keeping the old command alive.
        """
        reply = self.request(TelemetryRequest())
        if not isinstance(reply, Telemetry):
            raise FrameError(f"expected Telemetry, got {type(reply).__name__}")
        previous = self.last_telemetry
        self.last_telemetry = reply
        if reply.flags & Flags.AUTH_REFUSED and not (
            previous is not None and previous.flags & Flags.AUTH_REFUSED
        ):
            _log.warning(
                "ExaBot board refused unauthenticated frames (another sender on the link?); "
                "link_stats() has the counts"
            )
        if reply.flags & Flags.WATCHDOG_TRIPPED:
            with self._state_lock:
                first = not self.watchdog_tripped
                self.watchdog_tripped = True
                self._speed_confirmed = False
                self._commanded = (0.0, 0.0)
            if first:
                _log.warning("ExaBot firmware watchdog tripped: motors were stopped")
        return reply

    def link_stats(self) -> LinkStats:
        """Request and return the board's frame counters (:class:`~robot.protocol.LinkStats`).

        They count frames accepted, and refused as unsigned, badly signed, replayed or
        corrupt.
        """
        reply = self.request(LinkStatsRequest())
        if not isinstance(reply, LinkStats):
            raise FrameError(f"expected LinkStats, got {type(reply).__name__}")
        return reply

    def heartbeat(self) -> bool:
        """Run one heartbeat exchange now; return True when it was acknowledged.

        Sends ``Stop`` instead of ``Heartbeat`` while no acknowledged speed command is
        current (see the module notes). Counts failures towards link loss.
        """
        with self._state_lock:
            keep = self._speed_confirmed
            if keep and self.command_ttl_s is not None:
                keep = self.clock() - self._command_time <= self.command_ttl_s
        message: Message = Heartbeat() if keep else Stop()
        try:
            reply = self.request(message, retries=0)
        except (LinkError, RobotReportedError) as exc:
            if self._closed.is_set():
                return False
            self.stats.heartbeat_failures += 1
            self._heartbeat_failures += 1
            _log.debug("heartbeat failed (%d): %s", self._heartbeat_failures, exc)
            if self._heartbeat_failures >= self.link_loss_after and not self._link_lost.is_set():
                self._declare_link_lost()
            return False
        self.stats.heartbeats += 1
        self._heartbeat_failures = 0
        if self._link_lost.is_set() and isinstance(reply, Ack):
            _log.warning("ExaBot link recovered; speeds stay zero until commanded again")
            self._link_lost.clear()
        return True

    def _declare_link_lost(self) -> None:
        with self._state_lock:
            self._speed_confirmed = False
            self._commanded = (0.0, 0.0)
        self.stats.link_losses += 1
        error = LinkLostError(
            f"no heartbeat reply {self._heartbeat_failures} times in a row: link lost, "
            "driving stopped"
        )
        _log.error("ExaBot %s", error)
        self._link_lost.set()
        try:
            self._send(Stop(seq=self._next_seq()), copies=3)
        except Exception as exc:  # the link is gone; the firmware watchdog stops it
            _log.debug("best-effort stop failed: %s", exc)
        if self.on_link_lost is not None:
            try:
                self.on_link_lost(error)
            except Exception:
                _log.exception("on_link_lost callback failed")

    # ------------------------------------------------------------------ closing
    def close(self) -> None:
        """Send a best-effort stop, end the threads and close the transport."""
        if self._closed.is_set():
            return
        try:
            self._send(Stop(seq=self._next_seq()))
        except Exception as exc:
            _log.debug("stop on close failed: %s", exc)
        self._closed.set()
        if self._heartbeat_thread is not None:
            self._heartbeat_thread.join(timeout=2.0)
        self._reader.join(timeout=2.0)
        try:
            self.transport.close()
        except Exception as exc:
            _log.debug("closing the transport failed: %s", exc)

    def __enter__(self) -> ExaBot:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def _fields(message: Message) -> dict[str, object]:
    return {f.name: getattr(message, f.name) for f in fields(message)}
