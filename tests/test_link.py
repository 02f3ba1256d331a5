"""Transports: serial URLs (loop://, pty, socket://), UDP on loopback, the lossy wrapper."""

from __future__ import annotations

import os
import threading
import tty

import pytest
import serial

from exanav.robot.link import (
    FdTransport,
    LossyTransport,
    SerialTransport,
    TcpServerTransport,
    UdpServerTransport,
    UdpTransport,
    as_transport,
    open_transport,
    parse_host_port,
)
from exanav.robot.protocol import Decoder, Heartbeat, encode


def read_until(transport, n: int, attempts: int = 200) -> bytes:
    """Read until ``n`` bytes arrived (each read returns after its own short timeout)."""
    out = b""
    for _ in range(attempts):
        out += transport.read(4096)
        if len(out) >= n:
            break
    return out


def test_loop_url_round_trip():
    link = open_transport("loop://")
    assert isinstance(link, SerialTransport)
    frame = encode(Heartbeat(seq=5))
    link.write(frame)
    assert Decoder().feed(read_until(link, len(frame))) == [Heartbeat(seq=5)]
    assert link.read(10) == b""  # nothing more: returns after the timeout, empty
    link.close()


def test_pty_both_ways():
    master, slave = os.openpty()
    tty.setraw(slave)
    host = open_transport(os.ttyname(slave))
    board = FdTransport(master)
    try:
        data = bytes(range(256)) * 4  # every byte value, incl. 0x00, 0x0a, 0x11, 0x13
        host.write(data)
        assert read_until(board, len(data)) == data
        board.write(data[::-1])
        assert read_until(host, len(data)) == data[::-1]
    finally:
        host.close()
        board.close()
        os.close(slave)


def test_udp_loopback_datagrams():
    server = UdpServerTransport("127.0.0.1", 0)
    client = UdpTransport(*server.address)
    try:
        assert server.write(b"nobody yet") == 0  # no peer known: dropped
        client.write(b"ping")
        assert read_until(server, 4) == b"ping"
        server.write(b"pong")
        assert read_until(client, 4) == b"pong"
    finally:
        client.close()
        server.close()


def test_tcp_server_with_socket_url():
    server = TcpServerTransport("127.0.0.1", 0)
    host, port = server.address
    client = open_transport(f"socket://{host}:{port}")
    try:
        client.write(b"hello")
        assert read_until(server, 5) == b"hello"
        server.write(b"world")
        assert read_until(client, 5) == b"world"
    finally:
        client.close()
        server.close()


def test_lossy_transport_is_seeded_and_counts():
    def run(seed):
        inner = open_transport("loop://")
        lossy = LossyTransport(inner, drop_write=0.5, drop_read=0.0, seed=seed)
        for i in range(40):
            lossy.write(bytes([i + 1]))
        got = read_until(inner, 40 - lossy.dropped_writes, attempts=50)
        inner.close()
        return got, lossy.dropped_writes

    a, b = run(3), run(3)
    assert a == b and 5 < a[1] < 35
    assert len(a[0]) == 40 - a[1]
    with pytest.raises(ValueError, match=r"drop_write=1\.5"):
        LossyTransport(open_transport("loop://"), drop_write=1.5)


def test_lossy_transport_can_be_disabled():
    inner = open_transport("loop://")
    lossy = LossyTransport(inner, drop_write=1.0, drop_read=1.0)
    lossy.write(b"x")
    assert lossy.dropped_writes == 1
    lossy.enabled = False
    lossy.write(b"y")
    assert read_until(lossy, 1) == b"y"
    inner.close()


def test_parse_host_port_and_url_errors():
    assert parse_host_port("10.0.0.2:5005") == ("10.0.0.2", 5005)
    assert parse_host_port("5005") == ("127.0.0.1", 5005)
    with pytest.raises(ValueError, match="port 'x'"):
        parse_host_port("host:x")
    with pytest.raises(ValueError, match="70000"):
        parse_host_port("host:70000")
    with pytest.raises(ValueError, match="read_timeout_s=0"):
        open_transport("loop://", read_timeout_s=0)


def test_as_transport_wraps_raw_serial_and_rejects_others():
    port = serial.serial_for_url("loop://", timeout=0.01)
    assert isinstance(as_transport(port), SerialTransport)
    with pytest.raises(TypeError, match="not a transport"):
        as_transport(object())
    port.close()


def test_fd_transport_after_peer_closed_returns_empty():
    master, slave = os.openpty()
    os.close(slave)
    board = FdTransport(master)
    done = threading.Event()

    def reader():
        board.read(16)
        done.set()

    threading.Thread(target=reader, daemon=True).start()
    assert done.wait(2.0)
    board.close()
    assert board.read(4) == b""
