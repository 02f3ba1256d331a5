"""An emulated ExaBot board that speaks ``robot/PROTOCOL.md`` (thesis sections 3.4 to 3.7).

:class:`FirmwareEmulator` is the board's logic with an injectable clock: the caller moves
its time with :meth:`~FirmwareEmulator.advance` (or :meth:`~FirmwareEmulator.advance_to`)
and hands it received bytes with :meth:`~FirmwareEmulator.receive`. Inside, every 8.1 ms
PID period it

1. samples the sensors (constants, or a callback the simulator sets),
2. applies the safety rules: the 250 ms command watchdog (motors stop, flag set), the
   front bumpers (no forward motion while pressed), the e-stop latch, the motor fault
   (over-current for 0.25 s cuts the motors and latches) and the low-battery flag,
3. runs each wheel's encoder + PID + motor model (:class:`exanav.robot.drive.DriveTrain`).

With a key (``FirmwareEmulator(key=...)``) the board obeys only frames signed with it
(``robot/PROTOCOL.md``, section 2.1) and signs its replies; unsigned, badly signed and
replayed frames are refused, never executed and never feed the watchdog. They are counted
(:class:`~exanav.robot.protocol.LinkStats`, answered to ``LinkStatsRequest``) and raise the
telemetry flag ``AUTH_REFUSED`` for :data:`AUTH_FLAG_S`.

:class:`FirmwareServer` connects an emulator to a transport: it reads frames, writes the
replies and, in real-time mode, advances the emulator to the wall clock. The
``exanav firmware-sim`` command runs one.
"""

from __future__ import annotations

import logging
import math
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field

from exanav.robot.config import RobotConfig
from exanav.robot.drive import DriveTrain, whole_periods
from exanav.robot.link import Transport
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
    MessageType,
    Nack,
    NackReason,
    ProtocolError,
    SetPidGains,
    SetWheelSpeeds,
    Stop,
    Telemetry,
    TelemetryRequest,
    encode,
)
from exanav.robot.signing import Role, Signing

__all__ = ["FirmwareEmulator", "FirmwareServer", "SensorReadings"]

_log = logging.getLogger(__name__)

MOTOR_FAULT_CURRENT_A = 1.8  # |current| above this ...
MOTOR_FAULT_TIME_S = 0.25  # ... for this long cuts the motors and latches MOTOR_FAULT
RETRY_WINDOW_S = 1.0  # a frame identical to the previous one within this is a retry
AUTH_FLAG_S = 1.0  # AUTH_REFUSED stays set this long after a refused frame [s]
# Refused without a reply: answering a forgery or a replay tells its sender nothing it
# needs, and a wrong-key host is told by its own driver (no signed reply arrives).
_SILENT_KINDS = {"signature", "replay"}
# Answered with an unsigned SIGNING_MISMATCH nack, so a host set up the other way (no key
# where the board has one, or the reverse) is told why it is refused.
_MISMATCH_KINDS = {"unsigned", "nokey"}
_AUTH_COUNTERS = {"unsigned": "unsigned", "nokey": "bad_signature",
                  "signature": "bad_signature", "replay": "replayed"}
_FRESH_TYPES = (TelemetryRequest, LinkStatsRequest)  # answered anew even when repeated
_HOST_TYPES = {
    MessageType.SET_WHEEL_SPEEDS,
    MessageType.STOP,
    MessageType.EMERGENCY_STOP,
    MessageType.CLEAR_EMERGENCY_STOP,
    MessageType.SET_PID_GAINS,
    MessageType.HEARTBEAT,
    MessageType.TELEMETRY_REQUEST,
    MessageType.LINK_STATS_REQUEST,
}


@dataclass(frozen=True, slots=True)
class SensorReadings:
    """What the board's sensor PIC measures at one instant.

    Attributes
    ----------
    ir_mm : tuple of 8 int
        Rangefinders [mm] (40..300, 0 = nothing in range), ring order as in Telemetry.
    sonar_mm : int
        Front sonar [mm] (10..4000, 0 = no echo).
    bumper_left, bumper_right : bool
        Front bumpers pressed.
    line_left, line_right : bool
        Floor line sensors see a line.
    battery_motor_v, battery_logic_v : float
        Battery voltages [V].
    """

    ir_mm: tuple[int, ...] = (0,) * 8
    sonar_mm: int = 0
    bumper_left: bool = False
    bumper_right: bool = False
    line_left: bool = False
    line_right: bool = False
    battery_motor_v: float = 7.4
    battery_logic_v: float = 5.0

    @property
    def bumper(self) -> bool:
        """Either front bumper pressed."""
        return self.bumper_left or self.bumper_right


SensorSource = Callable[[float], SensorReadings]
"""A callback ``f(time_s) -> SensorReadings`` (e.g. the simulator's world query)."""


@dataclass
class FirmwareStats:
    """Counters of what the emulator received and did."""

    frames: int = 0
    heartbeats: int = 0
    speed_commands: int = 0
    telemetry_requests: int = 0
    nacks: int = 0
    duplicates: int = 0
    watchdog_trips: int = 0
    bad_frames: int = 0  # corrupt: framing, CRC, version, type or payload
    unsigned: int = 0  # refused: no signature where one is required
    bad_signature: int = 0  # refused: wrong MAC or link id, or signed while keyless
    replayed: int = 0  # refused: a correctly signed frame that is not newer
    by_type: dict[str, int] = field(default_factory=dict)

    @property
    def refused(self) -> int:
        """Frames refused as unauthenticated (unsigned, badly signed or replayed)."""
        return self.unsigned + self.bad_signature + self.replayed


class FirmwareEmulator:
    """The ExaBot board: protocol handling, safety rules and the drive train.

    Parameters
    ----------
    config : RobotConfig, optional
        Robot parameters (PID period, watchdog, limits, battery threshold).
    sensors : SensorReadings, optional
        Constant sensor values (default: nothing in range, batteries full).
    sensor_source : callable, optional
        ``f(time_s) -> SensorReadings`` called every PID period; overrides ``sensors``.
    drive : DriveTrain, optional
        The wheels to run (default: a new ``DriveTrain(config)``); a simulator passes its
        own so the board's PIDs move the simulated robot. The emulator steps it: nobody
        else should.
    key : bytes, optional
        The link's 32-byte key (:func:`exanav.robot.signing.load_key`): only frames signed with
        it are obeyed, and replies are signed. None: unsigned frames only (a serial link
        where signing is off).
    wall_clock : callable
        ``wall_clock() -> Unix seconds`` for signature timestamps and the replay window
        (default ``time.time``); unused without a key.

    Attributes
    ----------
    time_s : float
        Emulated time since power-on [s]; only :meth:`advance` moves it.
    drive : DriveTrain
        The two wheels (their true travel is ``drive.wheel_travel_m``).
    estop_latched, watchdog_tripped, motor_fault : bool
        Safety state (also in :attr:`flags`).
    stats : FirmwareStats
        Counters.
    signing : Signing or None
        The board's signing state (None without a key).
    observers : list of callable
        Each is called as ``f(message, replies)`` after a message is handled (tests wait on
        events set here).

    Notes
    -----
    Thread safety: every public method takes the emulator's lock, so a server thread
    feeding bytes and a test or simulator thread advancing time can share one emulator.
    """

    def __init__(
        self,
        config: RobotConfig | None = None,
        *,
        sensors: SensorReadings | None = None,
        sensor_source: SensorSource | None = None,
        drive: DriveTrain | None = None,
        key: bytes | None = None,
        wall_clock: Callable[[], float] = time.time,
    ) -> None:
        self.config = config or RobotConfig()
        self.signing = None if key is None else Signing(key, Role.BOARD, clock=wall_clock)
        self.drive = drive if drive is not None else DriveTrain(self.config)
        self.sensors = sensors or SensorReadings()
        self.sensor_source = sensor_source
        self.readings = self.sensors
        self.time_s = 0.0
        self._now = 0.0
        self._pending_s = 0.0
        self.last_command_s = 0.0
        self.estop_latched = False
        self.watchdog_tripped = False
        self.motor_fault = False
        self.bumper_blocked = False
        self._overcurrent_s = [0.0, 0.0]
        self.decoder = Decoder(on_error=self._on_decode_error, signing=self.signing)
        self._decode_replies: list[tuple[Message, bool]] = []  # (reply, signed)
        self._refused_s = -math.inf
        self._last: tuple[Message, float, list[Message]] | None = None
        self.stats = FirmwareStats()
        self.observers: list[Callable[[Message, list[Message]], None]] = []
        self.lock = threading.RLock()
        self._sample_sensors()

    # ------------------------------------------------------------------ state
    @property
    def battery_low(self) -> bool:
        """Motor battery below ``config.battery_low_v``."""
        return self.readings.battery_motor_v < self.config.battery_low_v

    @property
    def flags(self) -> Flags:
        """Current status bits."""
        out = Flags.NONE
        if self.watchdog_tripped:
            out |= Flags.WATCHDOG_TRIPPED
        if self.estop_latched:
            out |= Flags.ESTOP_LATCHED
        if self.battery_low:
            out |= Flags.BATTERY_LOW
        if self.motor_fault:
            out |= Flags.MOTOR_FAULT
        if self.bumper_blocked:
            out |= Flags.BUMPER_BLOCKED
        if self.time_s - self._refused_s < AUTH_FLAG_S:
            out |= Flags.AUTH_REFUSED
        return out

    @property
    def wheel_setpoints(self) -> tuple[float, float]:
        """The (left, right) setpoints the PIDs are tracking [pulses per period]."""
        return self.drive.pulse_rates

    def set_sensors(self, readings: SensorReadings) -> None:
        """Replace the constant sensor readings (used when no ``sensor_source`` is set)."""
        with self.lock:
            self.sensors = readings
            self._sample_sensors()

    def _sample_sensors(self) -> None:
        if self.sensor_source is not None:
            self.readings = self.sensor_source(self._now)
        else:
            self.readings = self.sensors

    # ------------------------------------------------------------------- time
    def advance(self, dt: float) -> int:
        """Move emulated time forward by ``dt`` seconds; return PID periods run.

        Raises
        ------
        ValueError
            If ``dt`` is negative or not finite.
        """
        if not (math.isfinite(dt) and dt >= 0.0):
            raise ValueError(f"dt={dt!r} must be a finite number of seconds >= 0")
        with self.lock:
            period = self.config.pid_period_s
            end = self.time_s + dt
            n, self._pending_s = whole_periods(self._pending_s, dt, period)
            for k in range(n):
                self._now = end - self._pending_s - (n - 1 - k) * period  # period end
                self._period()
            self.time_s = end
            return n

    step = advance

    def advance_to(self, t: float) -> int:
        """Advance to absolute emulated time ``t`` (no-op when already past it)."""
        with self.lock:
            return self.advance(max(0.0, t - self.time_s))

    def _period(self) -> None:
        """One PID period: sensors, safety, then the drive train."""
        self._sample_sensors()
        cfg = self.config
        # watchdog: no valid frame for watchdog_s -> stop and flag
        if not self.watchdog_tripped and self._now - self.last_command_s > cfg.watchdog_s:
            if self.drive.pulse_rates != (0.0, 0.0):
                _log.warning(
                    "watchdog: no valid frame for %.0f ms, motors stopped", 1e3 * cfg.watchdog_s
                )
            self.stats.watchdog_trips += 1
            self.watchdog_tripped = True
            self.drive.brake()
        # bumpers: no forward motion while pressed
        left, right = self.drive.pulse_rates
        if self.readings.bumper and (left > 0 or right > 0):
            self.drive.set_pulse_rates(min(left, 0.0), min(right, 0.0))
            for wheel, sp in ((self.drive.left, left), (self.drive.right, right)):
                if sp > 0:
                    wheel.brake()
            self.bumper_blocked = True
        elif not self.readings.bumper:
            self.bumper_blocked = False
        # over-current fault circuit (section 3.5.2)
        for i, current in enumerate(self.drive.motor_currents_a):
            if abs(current) > MOTOR_FAULT_CURRENT_A:
                self._overcurrent_s[i] += cfg.pid_period_s
            else:
                self._overcurrent_s[i] = 0.0
            if self._overcurrent_s[i] >= MOTOR_FAULT_TIME_S and not self.motor_fault:
                _log.warning("motor fault: %s motor over %.1f A", "lr"[i], MOTOR_FAULT_CURRENT_A)
                self.motor_fault = True
        if self.estop_latched or self.motor_fault:
            self.drive.brake()
        self.drive.step(cfg.pid_period_s)

    # --------------------------------------------------------------- protocol
    def _on_decode_error(self, error: ProtocolError) -> None:
        counter = _AUTH_COUNTERS.get(error.kind)
        if counter is None:
            self.stats.bad_frames += 1
        else:
            setattr(self.stats, counter, getattr(self.stats, counter) + 1)
            self._refused_s = self.time_s
            _log.debug("refused an unauthenticated frame: %s", error)
        if error.seq is None or error.kind in _SILENT_KINDS:
            return  # CRC or framing error, forgery or replay: nothing to answer
        ref = error.frame[3] if len(error.frame) > 3 else 0
        if error.kind in _MISMATCH_KINDS:
            self._decode_replies.append(
                (Nack(ref, NackReason.SIGNING_MISMATCH, seq=error.seq), False)
            )
            return
        if error.kind == "version":
            reason = NackReason.UNSUPPORTED_VERSION
        elif error.kind == "type":
            reason = NackReason.UNKNOWN_TYPE
        else:
            reason = NackReason.BAD_PAYLOAD
        # a frame of another version was never authenticated: its nack goes unsigned;
        # the others passed the signature check before their type and payload were read
        signed = self.signing is not None and error.kind != "version"
        self._decode_replies.append((Nack(ref, reason, seq=error.seq), signed))

    def receive(self, data: bytes) -> list[bytes]:
        """Feed received bytes; return the encoded reply frames, in order.

        With a key, replies to accepted frames are signed; a frame refused for its
        signing (unsigned, or signed without a key) gets an unsigned ``SIGNING_MISMATCH``
        nack; a forged or replayed one gets nothing.
        """
        with self.lock:
            self._decode_replies = []
            out: list[bytes] = []
            for message in self.decoder.feed(data):
                out.extend(encode(r, self.signing) for r in self.handle(message))
            for reply, signed in self._decode_replies:
                out.append(encode(reply, self.signing if signed else None))
            self._decode_replies = []
            return out

    def handle(self, message: Message) -> list[Message]:
        """Handle one decoded message at the current emulated time; return the replies."""
        with self.lock:
            self.stats.frames += 1
            name = type(message).__name__
            self.stats.by_type[name] = self.stats.by_type.get(name, 0) + 1
            if message.TYPE not in _HOST_TYPES:
                replies: list[Message] = [
                    Nack(int(message.TYPE), NackReason.UNKNOWN_TYPE, seq=message.seq)
                ]
            else:
                self.last_command_s = self.time_s  # any valid host frame feeds the watchdog
                last = self._last
                if (
                    last is not None
                    and last[0] == message
                    and self.time_s - last[1] <= RETRY_WINDOW_S
                    and not isinstance(message, _FRESH_TYPES)
                ):
                    self.stats.duplicates += 1  # a retry: answer again, do not redo
                    replies = last[2]
                else:
                    replies = self._execute(message)
                    self._last = (message, self.time_s, replies)
            self.stats.nacks += sum(isinstance(r, Nack) for r in replies)
            for observer in list(self.observers):
                try:
                    observer(message, replies)
                except Exception:
                    _log.exception("firmware observer failed")
            return replies

    def _ack(self, message: Message) -> list[Message]:
        return [Ack(int(message.TYPE), seq=message.seq)]

    def _nack(self, message: Message, reason: NackReason) -> list[Message]:
        return [Nack(int(message.TYPE), reason, seq=message.seq)]

    def _execute(self, message: Message) -> list[Message]:
        if isinstance(message, SetWheelSpeeds):
            self.stats.speed_commands += 1
            limit = self.config.max_pulses_per_period
            if abs(message.left) > limit or abs(message.right) > limit:
                return self._nack(message, NackReason.OUT_OF_RANGE)
            if self.estop_latched:
                return self._nack(message, NackReason.ESTOP_LATCHED)
            if self.motor_fault:
                return self._nack(message, NackReason.MOTOR_FAULT)
            if self.readings.bumper and (message.left > 0 or message.right > 0):
                self.bumper_blocked = True
                return self._nack(message, NackReason.BUMPER_PRESSED)
            self.watchdog_tripped = False
            self.drive.set_pulse_rates(message.left, message.right)
            return self._ack(message)
        if isinstance(message, Stop):
            self.drive.set_pulse_rates(0.0, 0.0)
            return self._ack(message)
        if isinstance(message, EmergencyStop):
            if not self.estop_latched:
                _log.warning("emergency stop latched")
            self.estop_latched = True
            self.drive.brake()
            return self._ack(message)
        if isinstance(message, ClearEmergencyStop):
            self.estop_latched = False
            self.motor_fault = False
            self._overcurrent_s = [0.0, 0.0]
            self.drive.brake()
            return self._ack(message)
        if isinstance(message, SetPidGains):
            for wheel in (self.drive.left, self.drive.right):
                wheel.pid.set_gains(message.kp, message.ki, message.kd)
            return self._ack(message)
        if isinstance(message, Heartbeat):
            self.stats.heartbeats += 1
            return self._ack(message)
        if isinstance(message, TelemetryRequest):
            self.stats.telemetry_requests += 1
            return [self.telemetry(seq=message.seq)]
        if isinstance(message, LinkStatsRequest):
            return [self.link_stats(seq=message.seq)]
        return self._nack(message, NackReason.UNKNOWN_TYPE)  # pragma: no cover

    def link_stats(self, *, seq: int = 0) -> LinkStats:
        """Build the :class:`LinkStats` message: what the board accepted and refused."""
        with self.lock:
            s = self.stats

            def u32(v: int) -> int:
                return v & 0xFFFFFFFF

            return LinkStats(
                signing=self.signing is not None,
                accepted=u32(s.frames),
                unsigned=u32(s.unsigned),
                bad_signature=u32(s.bad_signature),
                replayed=u32(s.replayed),
                corrupt=u32(s.bad_frames),
                seq=seq,
            )

    def telemetry(self, *, seq: int = 0) -> Telemetry:
        """Build the :class:`Telemetry` message for the current state."""
        with self.lock:
            r = self.readings
            lc, rc = self.drive.encoder_counts
            ls, rs = self.drive.measured_pulse_rates
            il, ir = self.drive.motor_currents_a

            def int32(v: int) -> int:
                return (v + (1 << 31)) % (1 << 32) - (1 << 31)

            def clip(v: float, lo: float, hi: float) -> float:
                return min(hi, max(lo, v))

            return Telemetry(
                time_ms=round(self.time_s * 1000.0) & 0xFFFFFFFF,
                left_count=int32(lc),
                right_count=int32(rc),
                left_speed=float(ls),
                right_speed=float(rs),
                ir_mm=tuple(int(clip(v, 0, 65535)) for v in r.ir_mm),
                sonar_mm=int(clip(r.sonar_mm, 0, 65535)),
                bumper_left=r.bumper_left,
                bumper_right=r.bumper_right,
                line_left=r.line_left,
                line_right=r.line_right,
                battery_motor_v=round(clip(r.battery_motor_v, 0.0, 65.535), 3),
                battery_logic_v=round(clip(r.battery_logic_v, 0.0, 65.535), 3),
                current_left_a=round(clip(il, -32.768, 32.767), 3),
                current_right_a=round(clip(ir, -32.768, 32.767), 3),
                flags=self.flags,
                seq=seq,
            )


class FirmwareServer:
    """Serve a :class:`FirmwareEmulator` over a transport.

    Parameters
    ----------
    emulator : FirmwareEmulator
        The board.
    transport : Transport
        Its link (a pty master, a UDP or TCP server socket, ...).
    clock : callable, optional
        ``clock() -> seconds``. When given, each poll advances the emulator to
        ``clock() - clock_at_start`` (real-time mode, as ``exanav firmware-sim`` runs);
        when None the emulator's time only moves when the caller advances it (tests).

    Attributes
    ----------
    frames_out : int
        Reply frames written.
    """

    def __init__(
        self,
        emulator: FirmwareEmulator,
        transport: Transport,
        *,
        clock: Callable[[], float] | None = None,
    ) -> None:
        self.emulator = emulator
        self.transport = transport
        self.clock = clock
        self._t0 = clock() if clock is not None else 0.0
        self._time_offset = emulator.time_s
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self.frames_out = 0

    def poll(self) -> int:
        """Read once, answer, advance time (real-time mode); return bytes received."""
        data = self.transport.read(4096)
        if data:
            for frame in self.emulator.receive(data):
                self.transport.write(frame)
                self.frames_out += 1
        if self.clock is not None:
            self.emulator.advance_to(self._time_offset + self.clock() - self._t0)
        return len(data)

    def serve_forever(self) -> None:
        """Poll until :meth:`stop` is called (the transport's read timeout paces it)."""
        while not self._stop.is_set():
            try:
                self.poll()
            except OSError as exc:
                if self._stop.is_set():
                    break
                _log.error("firmware server: transport failed: %s", exc)
                raise

    def start(self) -> FirmwareServer:
        """Serve in a daemon thread; returns ``self``."""
        self._thread = threading.Thread(target=self.serve_forever, name="exabot-fw", daemon=True)
        self._thread.start()
        return self

    def stop(self, *, close: bool = True) -> None:
        """Stop the serving thread (and close the transport when ``close``)."""
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=2.0)
        if close:
            self.transport.close()

    def __enter__(self) -> FirmwareServer:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.stop()
