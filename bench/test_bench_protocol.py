"""Protocol codec throughput and driver round-trip latency against the emulator.

Run: ``.venv/bin/pytest bench/test_bench_protocol.py``. CPU only (no Warp). The
round trips go driver -> pty or UDP on 127.0.0.1 -> emulator thread -> back, so they
measure Python scheduling on this machine more than the protocol; a real ExaBot at
115200 bit/s adds about 5.4 ms of line time per telemetry exchange.
"""

from __future__ import annotations

import os
import tty

import pytest
import serial

from exanav.robot.exabot import ExaBot
from exanav.robot.firmware import FirmwareEmulator, FirmwareServer
from exanav.robot.link import FdTransport, UdpServerTransport, UdpTransport
from exanav.robot.protocol import Decoder, SetWheelSpeeds, Telemetry, encode

TELEMETRY = Telemetry(time_ms=123, left_count=1000, right_count=-1000, ir_mm=(150,) * 8, seq=9)


def test_encode_telemetry(benchmark):
    frame = benchmark(encode, TELEMETRY)
    assert Decoder().feed(frame) == [TELEMETRY]


def test_decode_stream_of_100_frames(benchmark):
    stream = b"".join(encode(SetWheelSpeeds(i / 10, -i / 10, seq=i)) for i in range(100))

    def run():
        return Decoder().feed(stream)

    out = benchmark(run)
    assert len(out) == 100 and out[7] == SetWheelSpeeds(0.7, -0.7, seq=7)


@pytest.fixture(params=["pty", "udp"])
def bot(request):
    fw = FirmwareEmulator()
    cleanup = []
    if request.param == "pty":
        master, slave = os.openpty()
        tty.setraw(slave)
        server = FirmwareServer(fw, FdTransport(master)).start()
        link = serial.serial_for_url(os.ttyname(slave), baudrate=115200, timeout=0.01)
        cleanup.append(lambda: os.close(slave))
    else:
        st = UdpServerTransport("127.0.0.1", 0)
        server = FirmwareServer(fw, st).start()
        link = UdpTransport(*st.address)
    driver = ExaBot(link, heartbeat_s=None)
    yield driver
    driver.close()
    server.stop()
    for fn in cleanup:
        fn()


def test_telemetry_round_trip(benchmark, bot):
    tel = benchmark(bot.telemetry)
    assert isinstance(tel, Telemetry) and bot.stats.timeouts == 0
