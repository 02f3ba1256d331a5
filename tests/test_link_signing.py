"""The signed robot link: only the controller holding the key can drive the board.

Pure pieces (signing, the signed codec) are checked with injected clocks; the attacks run
for real: a hostile sender on another local address (127.0.0.3) against the emulator over
UDP, a spoofed reply from another host carrying the robot's port, signed and unsigned
serial over a pty. Nothing sleeps: tests wait for replies with timeouts.
"""

from __future__ import annotations

import os
import socket
import stat
import threading
import tty

import pytest
import serial
from hypothesis import given, settings
from hypothesis import strategies as st

from exanav.pipeline.cli import main
from exanav.robot.config import RobotConfig
from exanav.robot.errors import AuthenticationError, NoResponseError, RobotReportedError
from exanav.robot.exabot import ExaBot
from exanav.robot.firmware import FirmwareEmulator, FirmwareServer
from exanav.robot.link import FdTransport, UdpServerTransport, UdpTransport
from exanav.robot.protocol import (
    MAX_FRAME_BYTES,
    SIGNED,
    Ack,
    Decoder,
    Flags,
    Heartbeat,
    LinkStats,
    Message,
    Nack,
    NackReason,
    ProtocolError,
    SetWheelSpeeds,
    Stop,
    TelemetryRequest,
    cobs_decode,
    cobs_encode,
    crc16,
    decode_frame,
    encode,
)
from exanav.robot.signing import (
    EPOCH_UNIX_S,
    KEY_BYTES,
    REPLAY_WINDOW_S,
    SIGNATURE_BYTES,
    AuthError,
    KeyFileError,
    Role,
    Signing,
    load_key,
    new_key,
    write_key,
)
from tests.test_protocol import MESSAGES

CFG = RobotConfig()
KEY = bytes(range(KEY_BYTES))
OTHER_KEY = bytes(range(100, 100 + KEY_BYTES))
T0 = 1_700_000_000.0  # a fixed Unix time for the injected clocks [s]
HOSTILE_HOST = "127.0.0.3"  # another local address: Linux routes all of 127/8 to loopback

# every kind the protocol documents (robot/PROTOCOL.md); "internal" would be a bug
DOCUMENTED_KINDS = {
    "crc", "length", "type", "version", "cobs", "overflow", "payload",
    "unsigned", "nokey", "signature", "replay",
}  # fmt: skip


class Clock:
    """A wall clock tests set by hand [Unix s]."""

    def __init__(self, t: float = T0) -> None:
        self.t = t

    def __call__(self) -> float:
        return self.t


def controller(key: bytes = KEY, t: float = T0) -> Signing:
    return Signing(key, Role.CONTROLLER, clock=Clock(t))


def board(key: bytes = KEY, t: float = T0) -> Signing:
    return Signing(key, Role.BOARD, clock=Clock(t))


def unstuffed(frame: bytes) -> bytes:
    return cobs_decode(frame[1:-1])


def restuff(raw: bytes) -> bytes:
    """Frame ``raw`` (without its CRC) with a correct CRC: what a forger can always do."""
    return b"\x00" + cobs_encode(raw + crc16(raw).to_bytes(2, "little")) + b"\x00"


def errors_of(decoder: Decoder) -> list[str]:
    return [e.kind for e in decoder.errors]


# ------------------------------------------------------------------------ signing
def test_signed_frame_layout():
    frame = encode(SetWheelSpeeds(10, -5.5, seq=1), controller())
    raw = unstuffed(frame)
    plain = unstuffed(encode(SetWheelSpeeds(10, -5.5, seq=1)))
    assert raw[0] == 1 | SIGNED and raw[1:8] == plain[1:8]  # seq, type, payload as before
    assert len(raw) == len(plain) + SIGNATURE_BYTES
    block = raw[8:-2]
    assert block[0] == Role.CONTROLLER
    stamp = int.from_bytes(block[1:7], "little")
    assert stamp == round((T0 - EPOCH_UNIX_S) * 1e5)  # 10 us ticks since 2015-01-01
    assert int.from_bytes(raw[-2:], "little") == crc16(raw[:-2])  # the CRC covers the MAC


def test_timestamps_strictly_increase_on_a_frozen_clock():
    host = controller()
    stamps = [int.from_bytes(host.sign(b"x")[1:7], "little") for _ in range(5)]
    assert stamps == sorted(set(stamps)) and stamps[-1] - stamps[0] == 4


def test_a_board_without_a_clock_follows_the_controller():
    rtc_less = Signing(KEY, Role.BOARD, clock=lambda: 0.0)
    block = controller().sign(b"body")
    accepted = rtc_less.verify(b"body", block)
    reply = int.from_bytes(rtc_less.sign(b"reply")[1:7], "little")
    assert reply == accepted + 1


def test_verify_refuses_other_keys_reflection_replay_and_old_frames():
    host, bot = controller(), board()
    block = host.sign(b"body")
    with pytest.raises(AuthError, match="MAC") as exc:
        board(OTHER_KEY).verify(b"body", block)
    assert exc.value.kind == "signature"
    with pytest.raises(AuthError, match="MAC"):
        bot.verify(b"bodY", block)
    with pytest.raises(AuthError, match="link id 0") as exc:
        controller().verify(b"body", block)  # a host's own frame reflected back to it
    assert exc.value.kind == "signature"
    bot.verify(b"body", block)
    with pytest.raises(AuthError, match="not after") as exc:
        bot.verify(b"body", block)
    assert exc.value.kind == "replay"
    late = board(t=T0 + REPLAY_WINDOW_S + 1.0)
    with pytest.raises(AuthError, match=r"61\.0 s old") as exc:
        late.verify(b"body", host.sign(b"body"))
    assert exc.value.kind == "replay" and late.newest_accepted is None
    within = board(t=T0 + REPLAY_WINDOW_S - 1.0)
    assert within.verify(b"body", host.sign(b"body")) > 0


def test_keys_are_checked():
    with pytest.raises(ValueError, match="key of 31 bytes"):
        Signing(KEY[:31], Role.BOARD)
    with pytest.raises(ValueError, match="window_s=0"):
        Signing(KEY, Role.BOARD, window_s=0)
    assert len(new_key()) == KEY_BYTES and new_key() != new_key()


def test_key_files(tmp_path):
    path = write_key(tmp_path / "robot.key", KEY)
    assert load_key(path) == KEY
    assert path.read_text() == KEY.hex() + "\n"
    assert stat.S_IMODE(path.stat().st_mode) == 0o600
    with pytest.raises(FileExistsError, match="already exists"):
        write_key(path, OTHER_KEY)
    assert load_key(path) == KEY
    write_key(path, OTHER_KEY, overwrite=True)
    assert load_key(path) == OTHER_KEY
    (tmp_path / "spaced.key").write_text(" ".join(KEY.hex()[i : i + 8] for i in range(0, 64, 8)))
    assert load_key(tmp_path / "spaced.key") == KEY


@pytest.mark.parametrize(
    ("content", "match"),
    [
        (None, "cannot be read"),
        ("dir", "cannot be read"),
        (KEY.hex()[:62], "holds 31 bytes"),
        (KEY.hex() + "00", "holds 33 bytes"),
        ("zz" * 32, "not 64 hex digits"),
        ("0" * 5000, "longer than"),
    ],
)
def test_bad_key_files_are_one_line_errors(tmp_path, content, match):
    path = tmp_path / "robot.key"
    if content == "dir":
        path.mkdir()
    elif content is not None:
        path.write_text(content)
    with pytest.raises(KeyFileError, match=match) as exc:
        load_key(path)
    message = str(exc.value)
    assert "\n" not in message and "exanav keygen" in message and str(path) in message


# -------------------------------------------------------------------- signed codec
@settings(max_examples=300, deadline=None, derandomize=True)
@given(MESSAGES)
def test_signed_round_trip_of_every_message(message):
    frame = encode(message, controller())
    assert frame[0] == 0 and frame[-1] == 0 and 0 not in frame[1:-1]
    assert len(frame) <= MAX_FRAME_BYTES + 2
    decoder = Decoder(signing=board())
    assert decoder.feed(frame) == [message]
    assert not decoder.errors
    assert decoder.feed(frame) == [] and errors_of(decoder) == ["replay"]


@settings(max_examples=100, deadline=None, derandomize=True)
@given(st.lists(MESSAGES, min_size=1, max_size=8), st.data())
def test_signed_streams_survive_any_split(messages, data):
    host = controller()
    stream = b"".join(encode(m, host) for m in messages)
    cuts = sorted(data.draw(st.lists(st.integers(0, len(stream)), max_size=12)))
    decoder = Decoder(signing=board())
    out = []
    for lo, hi in zip([0, *cuts], [*cuts, len(stream)], strict=True):
        out += decoder.feed(stream[lo:hi])
    assert out == messages and not decoder.errors


def test_signing_mismatches_are_reported_with_their_seq():
    keyed = Decoder(signing=board())
    assert keyed.feed(encode(Stop(seq=41))) == []
    assert errors_of(keyed) == ["unsigned"] and keyed.errors[0].seq == 41
    keyless = Decoder()
    assert keyless.feed(encode(Stop(seq=42), controller())) == []
    assert errors_of(keyless) == ["nokey"] and keyless.errors[0].seq == 42
    wrong = Decoder(signing=board(OTHER_KEY))
    assert wrong.feed(encode(Stop(seq=43), controller())) == []
    assert errors_of(wrong) == ["signature"]


def test_a_forger_who_fixes_the_crc_still_fails_the_mac():
    raw = bytearray(unstuffed(encode(SetWheelSpeeds(0, 0, seq=7), controller())))
    raw[4] = 20 * 100 & 0xFF  # left speed's low byte
    decoder = Decoder(signing=board())
    assert decoder.feed(restuff(bytes(raw[:-2]))) == []
    assert errors_of(decoder) == ["signature"]
    short = bytes([1 | SIGNED]) + raw[1:4] + b"\x01\x02"  # claims signed, no room for a block
    assert decoder.feed(restuff(short)) == [] and errors_of(decoder)[-1] == "signature"


def test_every_single_bit_flip_of_a_signed_frame_is_caught():
    host, bot = controller(), board()
    for i in range(1, 28):
        for bit in range(8):
            frame = bytearray(encode(SetWheelSpeeds(12.5, -3.25, seq=77), host))
            if i >= len(frame) - 1:
                break
            frame[i] ^= 1 << bit
            decoder = Decoder(signing=bot)
            assert decoder.feed(bytes(frame)) == [], (i, bit)
            assert set(errors_of(decoder)) <= DOCUMENTED_KINDS and decoder.errors


@settings(max_examples=300, deadline=None, derandomize=True)
@given(MESSAGES, st.data())
def test_mangled_signed_frames_give_only_documented_errors(message, data):
    frame = bytearray(encode(message, controller()))
    for _ in range(data.draw(st.integers(1, 4))):
        op = data.draw(st.sampled_from(["flip", "insert", "delete"]))
        i = data.draw(st.integers(0, len(frame) - 1))
        if op == "flip":
            frame[i] ^= data.draw(st.integers(1, 255))
        elif op == "insert":
            frame.insert(i, data.draw(st.integers(0, 255)))
        elif len(frame) > 1:
            del frame[i]
    decoder = Decoder(signing=board())
    got = decoder.feed(bytes(frame) + b"\x00")  # a delimiter ends what a deletion left open
    assert all(m == message for m in got)  # nothing but the original can pass the MAC
    assert set(errors_of(decoder)) <= DOCUMENTED_KINDS
    if not got:
        assert decoder.errors


@settings(max_examples=200, deadline=None, derandomize=True)
@given(st.binary(max_size=3000), st.lists(MESSAGES, min_size=1, max_size=3))
def test_garbage_into_a_signed_decoder(garbage, messages):
    decoder = Decoder(signing=board())
    assert decoder.feed(garbage) == []  # random bytes never carry a valid MAC
    assert set(errors_of(decoder)) <= DOCUMENTED_KINDS
    assert len(decoder._buffer) <= MAX_FRAME_BYTES
    host = controller()
    assert decoder.feed(b"".join(encode(m, host) for m in messages)) == messages


def test_decode_frame_checks_signing_after_version_and_before_type():
    raw = unstuffed(encode(Heartbeat(seq=3), controller()))
    assert decode_frame(raw, board()) == Heartbeat(seq=3)
    wrong_version = bytes([2 | SIGNED]) + raw[1:-2]
    with pytest.raises(ProtocolError) as exc:
        decode_frame(wrong_version + crc16(wrong_version).to_bytes(2, "little"), board())
    assert exc.value.kind == "version"
    unknown_type = bytes(raw[:3]) + b"\x42" + raw[4:-2]  # the MAC no longer matches
    with pytest.raises(ProtocolError) as exc:
        decode_frame(unknown_type + crc16(unknown_type).to_bytes(2, "little"), board())
    assert exc.value.kind == "signature"


# ------------------------------------------------------------ the emulated board
def replies(fw: FirmwareEmulator, frame: bytes, signing: Signing | None) -> list[Message]:
    decoder = Decoder(signing=signing)
    out = [m for r in fw.receive(frame) for m in decoder.feed(r)]
    assert not decoder.errors, list(decoder.errors)
    return out


def test_the_board_obeys_signed_frames_and_signs_its_replies():
    fw = FirmwareEmulator(CFG, key=KEY, wall_clock=Clock())
    host = controller()
    assert replies(fw, encode(SetWheelSpeeds(8, 8, seq=1), host), host) == [Ack(1, seq=1)]
    assert fw.drive.pulse_rates == (8.0, 8.0)
    (stats,) = replies(fw, encode(TelemetryRequest(seq=2), host), host)
    assert not stats.flags & Flags.AUTH_REFUSED
    assert fw.link_stats() == LinkStats(signing=True, accepted=2)


def test_the_board_refuses_and_counts_unauthenticated_frames():
    fw = FirmwareEmulator(CFG, key=KEY, wall_clock=Clock())
    host = controller()
    recorded = encode(SetWheelSpeeds(20, 20, seq=1), host)
    replies(fw, recorded, host)
    replies(fw, encode(Stop(seq=2), host), host)
    fw.advance(0.2)
    # unsigned: not executed, told why (unsigned, so a keyless host can read it)
    assert replies(fw, encode(SetWheelSpeeds(20, 20, seq=3)), None) == [
        Nack(0x01, NackReason.SIGNING_MISMATCH, seq=3)
    ]
    assert fw.receive(recorded) == []  # replayed: silently refused
    assert fw.receive(encode(SetWheelSpeeds(20, 20, seq=4), controller(OTHER_KEY))) == []
    assert fw.receive(encode(Ack(1, seq=5), board())) == []  # a board's frame reflected
    assert fw.drive.pulse_rates == (0.0, 0.0)
    assert fw.last_command_s == 0.0  # none of them fed the watchdog
    assert (fw.stats.unsigned, fw.stats.replayed, fw.stats.bad_signature) == (1, 1, 2)
    stats = fw.link_stats()
    assert stats.signing and stats.accepted == 2 and stats.refused == 4 and stats.corrupt == 0
    assert fw.flags & Flags.AUTH_REFUSED
    fw.advance(1.0)
    assert not fw.flags & Flags.AUTH_REFUSED


def test_a_keyless_board_refuses_signed_frames_and_says_why():
    fw = FirmwareEmulator(CFG)
    assert replies(fw, encode(SetWheelSpeeds(5, 5, seq=9), controller()), None) == [
        Nack(0x01, NackReason.SIGNING_MISMATCH, seq=9)
    ]
    assert fw.drive.pulse_rates == (0.0, 0.0) and fw.stats.bad_signature == 1
    assert replies(fw, encode(SetWheelSpeeds(5, 5, seq=10)), None) == [Ack(1, seq=10)]
    assert fw.link_stats() == LinkStats(signing=False, accepted=1, bad_signature=1)


def test_signed_bad_payload_is_answered_signed():
    fw = FirmwareEmulator(CFG, key=KEY, wall_clock=Clock())
    host = controller()
    raw = unstuffed(encode(Stop(seq=6), host))[:-2]
    body = raw[: -SIGNATURE_BYTES] + b"\x01"  # a payload byte a Stop does not have
    frame = restuff(body + host.sign(body))
    assert replies(fw, frame, host) == [Nack(0x02, NackReason.BAD_PAYLOAD, seq=6)]
    assert fw.stats.bad_frames == 1 and fw.stats.refused == 0


# -------------------------------------------------------------------- over UDP
class Tap:
    """A transport wrapper that records every frame the driver writes (an eavesdropper)."""

    def __init__(self, inner: UdpTransport) -> None:
        self.inner = inner
        self.written: list[bytes] = []

    def read(self, size: int = 2048) -> bytes:
        return self.inner.read(size)

    def write(self, data: bytes) -> int:
        self.written.append(bytes(data))
        return self.inner.write(data)

    def close(self) -> None:
        self.inner.close()


@pytest.fixture
def udp_board():
    fw = FirmwareEmulator(CFG, key=KEY)
    server = FirmwareServer(fw, UdpServerTransport("127.0.0.1", 0)).start()
    yield fw, server.transport.address
    server.stop()


@pytest.fixture
def hostile():
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.bind((HOSTILE_HOST, 0))
    sock.settimeout(2.0)
    yield sock
    sock.close()


def test_a_hostile_sender_on_another_address_cannot_move_the_wheels(udp_board, hostile):
    fw, address = udp_board
    tap = Tap(UdpTransport(*address))
    bot = ExaBot(tap, config=CFG, key=KEY, heartbeat_s=None, timeout_s=0.5)
    try:
        assert tap.inner.sock.getsockname()[0] == "127.0.0.1"  # not bound to 0.0.0.0
        bot.set_wheel_speeds(20, 20)
        recorded = tap.written[-1]
        bot.set_wheel_speeds(0, 0)  # the driver commands 0 ...
        hostile.sendto(recorded, address)  # ... a recording of its 20, 20 is replayed,
        hostile.sendto(encode(SetWheelSpeeds(20, 20, seq=1), controller(OTHER_KEY)), address)
        hostile.sendto(encode(SetWheelSpeeds(20, 20, seq=2)), address)  # and sent unsigned
        reply, _ = hostile.recvfrom(2048)  # the board answers in order: all are handled
        assert Decoder().feed(reply) == [Nack(0x01, NackReason.SIGNING_MISMATCH, seq=2)]
        assert fw.drive.pulse_rates == (0.0, 0.0)
        stats = bot.link_stats()
        assert (stats.replayed, stats.bad_signature, stats.unsigned) == (1, 1, 1)
        assert bot.telemetry().flags & Flags.AUTH_REFUSED
        bot.set_wheel_speeds(5, 5)  # the controller still drives
        assert fw.drive.pulse_rates == (5.0, 5.0)
        assert bot.stats.bad_signatures == bot.stats.unsigned_replies == 0
    finally:
        bot.close()


@pytest.mark.parametrize("given_socket", [False, True], ids=["connected", "given-socket"])
def test_a_spoofed_reply_from_another_host_with_the_robots_port_is_ignored(given_socket):
    robot = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    robot.bind(("127.0.0.1", 0))
    robot.settimeout(2.0)
    port = robot.getsockname()[1]
    spoofer = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    spoofer.bind((HOSTILE_HOST, port))  # the robot's port, on another host
    sock = None
    if given_socket:  # an unconnected socket: the driver's own address check must drop it
        sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        sock.bind(("127.0.0.1", 0))
    link = UdpTransport("127.0.0.1", port, sock=sock)
    bot = ExaBot(link, heartbeat_s=None, retries=0, timeout_s=0.3)

    def answer(genuine: bool) -> None:
        data, driver = robot.recvfrom(2048)
        (request,) = Decoder().feed(data)
        reply = encode(Ack(int(request.TYPE), seq=request.seq))
        spoofer.sendto(reply, driver)
        if genuine:
            robot.sendto(reply, driver)

    try:
        for genuine in (False, True):
            thread = threading.Thread(target=answer, args=(genuine,))
            thread.start()
            if genuine:
                bot.stop()  # the robot's own reply is taken
            else:
                with pytest.raises(NoResponseError, match="no reply"):
                    bot.stop()
            thread.join()
        assert bot.stats.stale_replies == 0  # the spoofed Ack never reached the decoder
        if given_socket:
            assert link.foreign_datagrams == 2
    finally:
        bot.close()
        robot.close()
        spoofer.close()


def test_udp_without_a_key_is_refused_unless_insecure(udp_board):
    _, (host, port) = udp_board
    with pytest.raises(ValueError, match="exanav keygen FILE") as exc:
        ExaBot.open(f"udp://{host}:{port}")
    assert "insecure" in str(exc.value)
    with ExaBot.open(f"udp://{host}:{port}", insecure=True, heartbeat_s=None) as bot:
        with pytest.raises(RobotReportedError, match=r"SIGNING_MISMATCH.*same key file"):
            bot.stop()  # the board has a key: it tells an unsigned host why it says no
    with ExaBot.open(f"udp://{host}:{port}", key=KEY, heartbeat_s=None) as bot:
        bot.stop()


def test_udp_names_are_resolved_and_bad_ones_named():
    link = UdpTransport("localhost", 9)
    try:
        assert link.address == ("127.0.0.1", 9)
    finally:
        link.close()
    with pytest.raises(ValueError, match="cannot be resolved"):
        UdpTransport("no-such-host.invalid", 9)


# --------------------------------------------------------------- over a serial pty
def pty_pair(board_key: bytes | None, driver_key: bytes | None, **driver_kw):
    master, slave = os.openpty()
    tty.setraw(slave)
    fw = FirmwareEmulator(CFG, key=board_key)
    server = FirmwareServer(fw, FdTransport(master)).start()
    port = serial.serial_for_url(os.ttyname(slave), baudrate=115200, timeout=0.01)
    bot = ExaBot(port, config=CFG, key=driver_key, **{"heartbeat_s": None, **driver_kw})

    def close() -> None:
        bot.close()
        server.stop()
        os.close(slave)

    return bot, fw, close


@pytest.mark.parametrize("key", [KEY, None], ids=["signed", "unsigned"])
def test_serial_link_signed_or_not(key):
    bot, fw, close = pty_pair(key, key)
    try:
        bot.set_wheel_speeds(10, -10)
        assert fw.drive.pulse_rates == (10.0, -10.0)
        for _ in range(5):
            fw.advance(0.05)
            assert bot.heartbeat()
        assert bot.telemetry().left_count > 10
        assert bot.emergency_stop()  # three copies, each signed anew: none is a replay
        stats = bot.link_stats()
        assert stats.signing == (key is not None) and stats.refused == 0
        assert stats.accepted >= 10 and fw.stats.duplicates == 2
    finally:
        close()


def test_serial_with_the_wrong_key_is_refused():
    bot, fw, close = pty_pair(KEY, OTHER_KEY, retries=1, timeout_s=0.1)
    try:
        with pytest.raises(NoResponseError, match="same key file"):
            bot.set_wheel_speeds(10, 10)
        assert fw.drive.pulse_rates == (0.0, 0.0)
        assert fw.stats.bad_signature == 2 and fw.stats.frames == 0
    finally:
        close()


def test_serial_key_on_one_end_only_says_which():
    bot, fw, close = pty_pair(None, KEY, retries=0, timeout_s=0.2)
    try:
        with pytest.raises(AuthenticationError, match=r"only unsigned replies.*--key FILE"):
            bot.set_wheel_speeds(10, 10)
        assert fw.drive.pulse_rates == (0.0, 0.0) and bot.stats.unsigned_replies == 1
    finally:
        close()
    bot, fw, close = pty_pair(KEY, None, retries=0, timeout_s=0.2)
    try:
        with pytest.raises(RobotReportedError, match="SIGNING_MISMATCH"):
            bot.set_wheel_speeds(10, 10)
        assert fw.drive.pulse_rates == (0.0, 0.0) and fw.stats.unsigned == 1
    finally:
        close()


class Doubling:
    """A transport that hands every chunk read twice (a link that duplicates frames)."""

    def __init__(self, inner) -> None:
        self.inner = inner
        self.port = getattr(inner, "port", None)

    def read(self, size: int = 4096) -> bytes:
        data = self.inner.read(size)
        return data + data

    def write(self, data: bytes) -> int:
        return self.inner.write(data)

    def close(self) -> None:
        self.inner.close()


def test_a_repeated_board_reply_is_refused_as_a_replay():
    master, slave = os.openpty()
    tty.setraw(slave)
    fw = FirmwareEmulator(CFG, key=KEY)
    server = FirmwareServer(fw, Doubling(FdTransport(master))).start()
    port = serial.serial_for_url(os.ttyname(slave), baudrate=115200, timeout=0.01)
    bot = ExaBot(Doubling(port), config=CFG, key=KEY, heartbeat_s=None)
    try:
        bot.set_wheel_speeds(3, 3)
        bot.stop()
        assert fw.stats.replayed >= 2  # the board saw each request twice
        assert bot.stats.replayed_replies >= 2  # and the driver each reply
        assert fw.drive.pulse_rates == (0.0, 0.0)
    finally:
        bot.close()
        server.stop()
        os.close(slave)


# ------------------------------------------------------------------------ the CLI
def test_keygen_and_firmware_sim_key_errors(tmp_path, capsys):
    path = tmp_path / "robot.key"
    assert main(["keygen", str(path)]) == 0
    assert len(load_key(path)) == KEY_BYTES
    assert stat.S_IMODE(path.stat().st_mode) == 0o600
    capsys.readouterr()
    cases = [
        (["keygen", str(path)], "already exists"),
        (["firmware-sim", "--udp", "127.0.0.1:0", "--duration", "0.1"], "exanav keygen FILE"),
        (["firmware-sim", "--pty", "--key", str(tmp_path / "missing.key")], "cannot be read"),
        (["firmware-sim", "--udp", "127.0.0.1:0", "--key", str(path), "--insecure"],
         "not allowed with"),
        (["firmware-sim", "--socket", "-1"], "port"),
    ]
    for argv, match in cases:
        assert exit_status(argv) == 2, argv
        err = capsys.readouterr().err
        assert match in err and err.count("\n") == 1 and "Traceback" not in err, argv
    (tmp_path / "short.key").write_text("abcd\n")
    assert exit_status(["firmware-sim", "--pty", "--key", str(tmp_path / "short.key")]) == 2
    assert "holds 2 bytes" in capsys.readouterr().err


def exit_status(argv: list[str]) -> int:
    """Run ``exanav ARGV`` in this process; argparse's refusals exit, the rest return."""
    try:
        return main(argv)
    except SystemExit as exc:
        return int(exc.code)


def test_protocol_md_documents_the_signed_layout():
    from pathlib import Path

    text = (Path(__file__).resolve().parents[1] / "robot" / "PROTOCOL.md").read_text()
    assert LinkStats.FORMAT.format in text and f"{LinkStats.FORMAT.size} bytes" in text
    assert f"{SIGNATURE_BYTES}-byte signature" in text and "first 8 bytes of HMAC" in text
    assert f"stuffed: {MAX_FRAME_BYTES} bytes" in text


# ------------------------------------------------- --robot URL on the driving commands
def test_robot_commands_refuse_an_unsigned_udp_link(tmp_path, capsys):
    frames = tmp_path / "frames"
    frames.mkdir()
    base = ["follow", "--images", str(frames), "--device", "cpu", "--robot", "udp://127.0.0.1:9"]
    for extra, match in [
        ([], "exanav keygen FILE"),
        (["--robot-key", str(tmp_path / "missing.key")], "cannot be read"),
        (["--robot-key", str(tmp_path / "k"), "--robot-insecure"], "not allowed with"),
    ]:
        assert exit_status([*base, *extra]) == 2
        err = capsys.readouterr().err
        assert match in err and err.count("\n") == 1, extra


def test_robot_key_signs_the_plants_link(tmp_path, udp_board):
    import argparse

    import cv2
    import numpy as np

    from exanav.pipeline.cli.plants import add_plant_arguments, open_plant
    from exanav.robot.types import Command

    fw, (host, port) = udp_board
    frames = tmp_path / "frames"
    frames.mkdir()
    cv2.imwrite(str(frames / "0.png"), np.zeros((24, 32, 3), np.uint8))
    key_file = write_key(tmp_path / "robot.key", KEY)
    parser = argparse.ArgumentParser()
    add_plant_arguments(parser)
    url = f"udp://{host}:{port}"
    args = parser.parse_args(["--images", str(frames), "--robot", url, "--robot-key",
                              str(key_file)])
    plant = open_plant(args)
    try:
        assert plant.bot.signing is not None
        plant.step(Command(0.2, 0.0), 0.01)
        left, right = fw.drive.pulse_rates
        assert left == right > 0 and fw.stats.refused == 0
    finally:
        plant.close()
    assert fw.drive.pulse_rates == (0.0, 0.0)  # halted on close
