"""The ExaBot driver against the firmware emulator over a real pty and UDP on 127.0.0.1.

The emulator's time is injected (it only moves when a test advances it), so watchdog and
speed checks are exact; the driver's deadlines read an injected clock where a test needs
time to pass. Nothing sleeps: tests wait on events with timeouts.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import threading
import time
import tty
from pathlib import Path

import pytest
import serial

from exanav.pipeline.cli import main
from exanav.robot.config import RobotConfig
from exanav.robot.errors import (
    ChecksumError,
    FrameError,
    LinkError,
    LinkLostError,
    NoResponseError,
    RobotReportedError,
)
from exanav.robot.exabot import ExaBot
from exanav.robot.firmware import FirmwareEmulator, FirmwareServer
from exanav.robot.link import FdTransport, LossyTransport, UdpServerTransport, UdpTransport
from exanav.robot.protocol import (
    Ack,
    Decoder,
    Flags,
    Heartbeat,
    Nack,
    NackReason,
    SetWheelSpeeds,
    Stop,
    Telemetry,
    TelemetryRequest,
    encode,
)
from exanav.robot.signing import load_key

CFG = RobotConfig()
REPO = Path(__file__).resolve().parents[1]


class FakeClock:
    """A clock tests move by hand (``step`` > 0: it also advances on every read)."""

    def __init__(self, step: float = 0.0) -> None:
        self.t = 1000.0
        self.step = step
        self._lock = threading.Lock()

    def __call__(self) -> float:
        with self._lock:
            self.t += self.step
            return self.t

    def advance(self, dt: float) -> None:
        with self._lock:
            self.t += dt


class Pair:
    def __init__(self, bot: ExaBot, fw: FirmwareEmulator, server: FirmwareServer, cleanup):
        self.bot, self.fw, self.server, self._cleanup = bot, fw, server, cleanup

    def close(self):
        self.bot.close()
        self.server.stop()
        self._cleanup()


def make_pty_pair(**driver_kw) -> Pair:
    master, slave = os.openpty()
    tty.setraw(slave)
    fw = FirmwareEmulator(CFG)
    server = FirmwareServer(fw, FdTransport(master)).start()
    port = serial.serial_for_url(os.ttyname(slave), baudrate=115200, timeout=0.01)
    bot = ExaBot(port, config=CFG, **{"heartbeat_s": None, **driver_kw})
    return Pair(bot, fw, server, lambda: os.close(slave))


def make_udp_pair(lossy: dict | None = None, **driver_kw) -> Pair:
    fw = FirmwareEmulator(CFG)
    st = UdpServerTransport("127.0.0.1", 0)
    server = FirmwareServer(fw, st).start()
    link = UdpTransport(*st.address)
    if lossy is not None:
        link = LossyTransport(link, **lossy)
    bot = ExaBot(link, config=CFG, **{"heartbeat_s": None, **driver_kw})
    return Pair(bot, fw, server, lambda: None)


@pytest.fixture(params=["pty", "udp"])
def pair(request):
    p = make_pty_pair() if request.param == "pty" else make_udp_pair()
    yield p
    p.close()


# ------------------------------------------------------------ against the emulator
def test_speed_command_reaches_the_wheels(pair):
    bot, fw = pair.bot, pair.fw
    bot.set_wheel_speeds(10, -10)
    assert fw.drive.pulse_rates == (10.0, -10.0)
    for _ in range(10):
        fw.advance(0.05)
        assert bot.heartbeat()
    left, right = fw.drive.measured_pulse_rates
    assert abs(left - 10) <= 1 and abs(right + 10) <= 1
    tel = bot.telemetry()
    assert tel.left_count > 100 and tel.right_count < -100
    assert bot.last_telemetry == tel and tel.flags == Flags.NONE
    sent = bot.set_velocity(0.2, 0.0)
    assert sent[0] == sent[1] == pytest.approx(CFG.m_s_to_pulses_per_period(0.2), abs=0.01)
    assert fw.drive.pulse_rates == sent


def test_watchdog_stops_the_motors_within_300_ms(pair):
    bot, fw = pair.bot, pair.fw
    bot.set_wheel_speeds(12, 12)
    t_cmd = fw.time_s
    while fw.drive.pulse_rates != (0.0, 0.0):
        fw.advance(0.001)
        assert fw.time_s - t_cmd < 0.5, "watchdog never tripped"
    assert fw.time_s - t_cmd <= 0.300
    tel = bot.telemetry()
    assert tel.flags & Flags.WATCHDOG_TRIPPED and bot.watchdog_tripped
    stops = fw.stats.by_type.get("Stop", 0)
    bot.heartbeat()  # after a trip the heartbeat must not revive the old command
    assert fw.stats.by_type.get("Stop", 0) == stops + 1
    assert fw.drive.pulse_rates == (0.0, 0.0)


def test_estop_latches(pair):
    bot, fw = pair.bot, pair.fw
    bot.set_wheel_speeds(8, 8)
    fw.advance(0.1)
    assert bot.emergency_stop() is True
    assert fw.estop_latched and fw.drive.pulse_rates == (0.0, 0.0)
    with pytest.raises(RobotReportedError) as info:
        bot.set_wheel_speeds(5, 5)
    assert info.value.reason == NackReason.ESTOP_LATCHED
    assert isinstance(info.value.request, SetWheelSpeeds)
    assert bot.telemetry().flags & Flags.ESTOP_LATCHED
    bot.clear_emergency_stop()
    bot.set_wheel_speeds(5, 5)
    assert fw.drive.pulse_rates == (5.0, 5.0)


def test_estop_goes_out_while_the_driver_is_busy():
    """A request blocked waiting for a reply does not delay the e-stop."""
    clock = FakeClock(step=1e-4)  # creeps, so a lost reply cannot hang the test
    p = make_udp_pair(clock=clock, timeout_s=30.0, retries=0)
    try:
        got_request = threading.Event()
        p.fw.observers.append(
            lambda m, r: got_request.set() if isinstance(m, TelemetryRequest) else None
        )
        # make the board swallow telemetry replies: the request below waits for ever
        real_write = p.server.transport.write

        def write(frame):
            if Decoder().feed(frame)[0].__class__ is Telemetry:
                return len(frame)
            return real_write(frame)

        p.server.transport.write = write
        outcome = {}

        def busy():
            try:
                p.bot.telemetry()
            except LinkError as exc:
                outcome["error"] = exc

        worker = threading.Thread(target=busy, daemon=True)
        worker.start()
        assert got_request.wait(5.0)
        t0 = time.monotonic()
        assert p.bot.emergency_stop() is True
        assert time.monotonic() - t0 < 2.0
        assert p.fw.estop_latched and worker.is_alive()  # still busy
        clock.advance(60.0)  # now let the busy request time out
        worker.join(5.0)
        assert isinstance(outcome.get("error"), NoResponseError)
    finally:
        p.close()


def test_dropped_udp_datagrams_do_not_wedge_the_driver():
    lossy = {"drop_write": 0.3, "drop_read": 0.3, "seed": 7}
    p = make_udp_pair(lossy=lossy, timeout_s=0.05, retries=3)
    try:
        ok = failed = 0
        for i in range(40):
            t0 = time.monotonic()
            try:
                if i % 2:
                    p.bot.set_wheel_speeds(i % 7, -(i % 5))
                else:
                    p.bot.telemetry()
                ok += 1
            except NoResponseError:
                failed += 1
            # bounded: at most (retries + 1) timeouts per call, plus scheduling slack
            assert time.monotonic() - t0 < 4 * 0.05 + 1.0
        link = p.bot.transport
        assert link.dropped_writes > 0 and link.dropped_reads > 0
        assert ok >= 20, (ok, failed)
        assert not p.bot._pending  # nothing left behind
        link.enabled = False  # the radio is back
        p.bot.set_wheel_speeds(3, 3)
        assert p.fw.drive.pulse_rates == (3.0, 3.0)
        assert p.bot.telemetry().seq == p.bot._seq
    finally:
        p.close()


def test_background_heartbeat_feeds_the_watchdog():
    p = make_udp_pair(heartbeat_s=0.02)
    try:
        beats = threading.Event()

        def watch(m, r):
            if isinstance(m, Heartbeat) and p.fw.stats.heartbeats >= 3:
                beats.set()

        p.bot.set_wheel_speeds(4, 4)
        p.fw.observers.append(watch)
        assert beats.wait(5.0)
        assert p.fw.stats.heartbeats >= 3 and p.bot.link_ok
    finally:
        p.close()


# ------------------------------------------------------------------ fake boards
class FakeBoard:
    """An in-memory transport that answers each request through ``reply(message)``."""

    def __init__(self, reply):
        self.reply = reply
        self.decoder = Decoder()
        self.received = []
        self._out = bytearray()
        self._cv = threading.Condition()
        self.closed = False

    def write(self, data):
        for message in self.decoder.feed(data):
            self.received.append(message)
            out = self.reply(message)
            if out:
                with self._cv:
                    self._out += out
                    self._cv.notify_all()
        return len(data)

    def read(self, size=4096):
        with self._cv:
            if not self._out:
                self._cv.wait(0.005)
            data, self._out[:] = bytes(self._out[:size]), self._out[size:]
            return data

    def close(self):
        self.closed = True


def ack(message):
    return encode(Ack(int(message.TYPE), seq=message.seq))


def corrupt(frame: bytes) -> bytes:
    bad = bytearray(frame)
    bad[3] ^= 0x40
    return bytes(bad)


def test_timeouts_and_bounded_retries_on_the_injected_clock():
    board = FakeBoard(lambda m: b"")  # never answers
    bot = ExaBot(board, heartbeat_s=None, timeout_s=0.1, retries=2, clock=FakeClock(0.01))
    t0 = time.monotonic()
    with pytest.raises(NoResponseError, match="3 attempt"):
        bot.set_wheel_speeds(1, 1)
    assert time.monotonic() - t0 < 2.0
    assert [type(m) for m in board.received] == [SetWheelSpeeds] * 3
    assert len({m.seq for m in board.received}) == 1  # a retry repeats the seq
    assert bot.stats.retries == 2 and bot.stats.timeouts == 1
    bot.close()
    assert board.closed and isinstance(board.received[-1], Stop)


def test_checksum_and_frame_errors_are_typed():
    bot = ExaBot(
        FakeBoard(lambda m: corrupt(ack(m))), heartbeat_s=None, retries=1, clock=FakeClock(0.01)
    )
    with pytest.raises(ChecksumError):
        bot.stop()
    bot.close()
    short = b"\x00\x02\x01\x00"  # a frame too short to hold a header
    bot = ExaBot(FakeBoard(lambda m: short), heartbeat_s=None, retries=0, clock=FakeClock(0.01))
    with pytest.raises(FrameError):
        bot.stop()
    bot.close()
    assert issubclass(ChecksumError, LinkError) and issubclass(FrameError, LinkError)


def test_nack_raises_and_heartbeat_then_sends_stop():
    def reply(m):
        if isinstance(m, SetWheelSpeeds):
            return encode(Nack(0x01, NackReason.BUMPER_PRESSED, seq=m.seq))
        return ack(m)

    board = FakeBoard(reply)
    bot = ExaBot(board, heartbeat_s=None)
    with pytest.raises(RobotReportedError, match="BUMPER_PRESSED"):
        bot.set_wheel_speeds(5, 5)
    bot.heartbeat()
    assert isinstance(board.received[-1], Stop)
    bot.close()


def test_link_loss_stops_driving_and_reports():
    mute = threading.Event()
    board = FakeBoard(lambda m: b"" if mute.is_set() else ack(m))
    lost = []
    bot = ExaBot(
        board,
        heartbeat_s=None,
        link_loss_after=3,
        clock=FakeClock(0.01),
        on_link_lost=lost.append,
    )
    bot.set_wheel_speeds(10, 10)
    assert bot.heartbeat()
    assert isinstance(board.received[-1], Heartbeat)  # confirmed speed: plain heartbeat
    mute.set()
    assert not bot.heartbeat() and not bot.heartbeat() and bot.link_ok
    assert not bot.heartbeat()
    assert not bot.link_ok and bot.wait_link_lost(0.0)
    assert len(lost) == 1 and isinstance(lost[0], LinkLostError)
    assert isinstance(board.received[-1], Stop)  # best-effort stop went out
    with pytest.raises(LinkLostError):
        bot.set_wheel_speeds(10, 10)
    mute.clear()
    assert bot.heartbeat() and bot.link_ok
    assert isinstance(board.received[-1], Stop)  # the old speed is not revived
    assert bot.commanded == (0.0, 0.0)
    bot.set_wheel_speeds(2, 2)
    bot.close()


def test_command_ttl_is_a_dead_mans_switch():
    board = FakeBoard(ack)
    clock = FakeClock(step=1e-4)  # creeps, so a lost reply cannot hang the test
    bot = ExaBot(board, heartbeat_s=None, command_ttl_s=0.5, clock=clock)
    bot.set_wheel_speeds(6, 6)
    bot.heartbeat()
    assert isinstance(board.received[-1], Heartbeat)
    clock.advance(0.6)
    bot.heartbeat()
    assert isinstance(board.received[-1], Stop)
    bot.close()


def test_set_velocity_scales_into_range_and_validation():
    board = FakeBoard(ack)
    bot = ExaBot(board, heartbeat_s=None)
    left, right = bot.set_velocity(3.0, 1.0)  # far beyond 1.18 m/s
    assert max(abs(left), abs(right)) == pytest.approx(30.0)
    assert right / left == pytest.approx((3.0 + 0.095) / (3.0 - 0.095), rel=1e-3)
    with pytest.raises(ValueError, match="left=31"):
        bot.set_wheel_speeds(31, 0)
    with pytest.raises(ValueError, match=r"heartbeat_s=0\.3"):
        ExaBot(FakeBoard(ack), heartbeat_s=0.3)
    with pytest.raises(ValueError, match="retries=-1"):
        ExaBot(FakeBoard(ack), retries=-1)
    bot.close()
    with pytest.raises(LinkError, match="closed"):
        bot.stop()


def test_echoed_requests_are_not_replies():
    bot = ExaBot.open("loop://", heartbeat_s=None, retries=0, clock=FakeClock(0.01))
    with pytest.raises(NoResponseError):
        bot.stop()
    assert bot.stats.stale_replies >= 1
    bot.close()


# --------------------------------------------------------------------- the CLI
@pytest.mark.parametrize("mode", ["--udp", "--pty"])
def test_firmware_sim_cli_in_real_time(mode, tmp_path):
    args = [sys.executable, "-m", "exanav.pipeline", "firmware-sim", mode]
    key = None
    if mode == "--udp":  # signed (UDP needs a key); the pty runs unsigned
        key_file = tmp_path / "robot.key"
        assert main(["keygen", str(key_file)]) == 0
        key = load_key(key_file)
        args += ["127.0.0.1:0", "--key", str(key_file)]
    # a suite started in the background of a script inherits SIGINT ignored, and so would
    # the board; give it the default so that SIGINT is its Ctrl-C, however pytest was run
    proc = subprocess.Popen(
        args, cwd=REPO, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
        preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL),
    )
    try:
        where = proc.stdout.readline().strip()
        assert where.startswith("udp://127.0.0.1:") if mode == "--udp" else where.startswith("/")
        with ExaBot.open(where, key=key, heartbeat_s=0.05, timeout_s=0.5) as bot:
            bot.set_wheel_speeds(6, 6)
            deadline = time.monotonic() + 10.0
            tel = bot.telemetry()
            while tel.left_count < 50 and time.monotonic() < deadline:
                tel = bot.telemetry()  # real time runs on the board: wait for motion
            assert tel.left_count >= 50 and not tel.flags & Flags.WATCHDOG_TRIPPED
        proc.send_signal(signal.SIGINT)
        out, _err = proc.communicate(timeout=10)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.communicate()
    summary = json.loads(out.strip().splitlines()[-1])
    assert summary["where"] == where and summary["speed_commands"] == 1
    assert summary["heartbeats"] >= 1 and summary["bad_frames"] == 0
    assert summary["signing"] == (key is not None)
    assert summary["unsigned"] == summary["bad_signature"] == summary["replayed"] == 0
