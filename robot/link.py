"""Transports between the host and the ExaBot board (thesis section 3.4).

The driver and the firmware emulator take any object with ``read(size) -> bytes``
(returns what is available, ``b""`` after a short timeout, never blocks for long),
``write(data) -> int`` and ``close()``: the :class:`Transport` protocol. pyserial's
``Serial`` objects already are one, so RS232 (``/dev/ttyUSB0``), ptys, ``loop://`` and
``socket://host:port`` all come from :func:`open_transport` through
``serial.serial_for_url``. UDP (the robot's Ethernet/Wi-Fi link; section 3.4.1 explains
why UDP, not TCP) is :class:`UdpTransport`, one frame per datagram; it takes datagrams
only from the robot's address (host and port). Who may *command* the robot is decided by
frame signing (:mod:`exanav.robot.signing`), not by addresses, which anyone on the network can
forge.

Server-side transports for the emulator: :class:`FdTransport` (a pty master),
:class:`UdpServerTransport` and :class:`TcpServerTransport`. :class:`LossyTransport`
wraps any transport and drops writes and reads with a seeded probability, for tests and
for trying a driver against a bad radio link.
"""

from __future__ import annotations

import errno
import logging
import os
import random
import select
import socket
import threading
from typing import Protocol, runtime_checkable

__all__ = [
    "FdTransport",
    "LossyTransport",
    "SerialTransport",
    "TcpServerTransport",
    "Transport",
    "UdpServerTransport",
    "UdpTransport",
    "as_transport",
    "open_transport",
    "parse_host_port",
]

_log = logging.getLogger(__name__)

DEFAULT_BAUDRATE = 115200
DEFAULT_READ_TIMEOUT_S = 0.01
_DATAGRAM_MAX = 2048


@runtime_checkable
class Transport(Protocol):
    """What the driver and emulator need from a byte link."""

    def read(self, size: int = 1) -> bytes:
        """Return up to ``size`` available bytes, or ``b""`` after a short timeout."""
        ...

    def write(self, data: bytes) -> int | None:
        """Send ``data`` (one whole frame for datagram links)."""
        ...

    def close(self) -> None:
        """Release the link."""
        ...


def parse_host_port(text: str, *, default_host: str = "127.0.0.1") -> tuple[str, int]:
    """Parse ``HOST:PORT`` (or ``PORT``) into ``(host, port)``.

    Raises
    ------
    ValueError
        If the port is not an integer in 0..65535.
    """
    host, sep, port = text.rpartition(":")
    if not sep:
        host, port = default_host, text
    try:
        number = int(port)
    except ValueError:
        raise ValueError(
            f"address {text!r}: port {port!r} is not an integer (use HOST:PORT)"
        ) from None
    if not 0 <= number <= 65535:
        raise ValueError(f"address {text!r}: port {number} must be in 0..65535")
    return host.strip("[]") or default_host, number


def open_transport(
    url: str,
    *,
    baudrate: int = DEFAULT_BAUDRATE,
    read_timeout_s: float = DEFAULT_READ_TIMEOUT_S,
) -> Transport:
    """Open a transport from a URL.

    Parameters
    ----------
    url : str
        ``udp://HOST:PORT`` for UDP; anything else goes to ``serial.serial_for_url``:
        a device (``/dev/ttyUSB0``, a pty path), ``loop://``, ``socket://HOST:PORT``,
        ``rfc2217://...``.
    baudrate : int
        Serial speed [bit/s] (ignored by UDP and sockets).
    read_timeout_s : float
        How long ``read`` waits for data before returning ``b""`` [s].
    """
    if not (read_timeout_s > 0):
        raise ValueError(f"read_timeout_s={read_timeout_s!r} must be > 0 seconds")
    if url.startswith("udp://"):
        host, port = parse_host_port(url[len("udp://") :])
        return UdpTransport(host, port, read_timeout_s=read_timeout_s)
    import serial  # pyserial; imported here so the protocol works without it

    return SerialTransport(serial.serial_for_url(url, baudrate=baudrate, timeout=read_timeout_s))


class SerialTransport:
    """A pyserial port as a low-latency transport.

    ``Serial.read(n)`` waits until ``n`` bytes or its timeout; this adapter waits for the
    first byte only and then takes whatever else is already buffered, so a reply is
    handed on as soon as it arrives.

    Parameters
    ----------
    port : serial.SerialBase
        An open port (from ``serial.serial_for_url``); its ``timeout`` bounds ``read``.
    """

    def __init__(self, port: object) -> None:
        self.port = port

    def read(self, size: int = 4096) -> bytes:
        """Return the bytes available (at most ``size``), ``b""`` after the port timeout."""
        first = self.port.read(1)  # type: ignore[attr-defined]
        if not first or size <= 1:
            return first
        waiting = self.port.in_waiting  # type: ignore[attr-defined]
        if waiting:
            return first + self.port.read(min(waiting, size - 1))  # type: ignore[attr-defined]
        return first

    def write(self, data: bytes) -> int:
        """Write ``data`` and return the count written."""
        return self.port.write(data) or 0  # type: ignore[attr-defined]

    def close(self) -> None:
        """Close the port."""
        self.port.close()  # type: ignore[attr-defined]


def as_transport(link: object) -> Transport:
    """Return ``link`` as a :class:`Transport`, wrapping a raw pyserial port if needed."""
    if hasattr(link, "in_waiting") and not isinstance(link, SerialTransport):
        return SerialTransport(link)
    for name in ("read", "write", "close"):
        if not callable(getattr(link, name, None)):
            raise TypeError(
                f"{type(link).__name__} is not a transport: it needs read(size), write(data) "
                "and close() (see exanav.robot.link.Transport)"
            )
    return link  # type: ignore[return-value]


def _resolve_ipv4(host: str, port: int) -> str:
    """Return the IPv4 address of ``host`` (a name or a dotted quad)."""
    try:
        infos = socket.getaddrinfo(host, port, socket.AF_INET, socket.SOCK_DGRAM)
    except socket.gaierror as exc:
        raise ValueError(
            f"udp://{host}:{port}: host {host!r} cannot be resolved ({exc.strerror}); "
            "use the robot's IPv4 address or a name this machine can resolve"
        ) from None
    return str(infos[0][4][0])


class UdpTransport:
    """A UDP client: each ``write`` is one datagram to ``(host, port)``.

    Parameters
    ----------
    host, port : str, int
        The robot's address (a name is resolved once, to IPv4).
    read_timeout_s : float
        ``read`` returns ``b""`` after this long without a datagram [s].
    sock : socket.socket, optional
        An existing UDP socket to use. By default a new socket is *connected* to the
        robot: the operating system binds it to the local address that routes to the
        robot (not 0.0.0.0) on an ephemeral port and delivers only datagrams from the
        robot's host and port.

    Attributes
    ----------
    address : tuple of (str, int)
        The robot's resolved ``(ip, port)``.
    foreign_datagrams : int
        Datagrams read from any other address and dropped (only a caller's unconnected
        ``sock`` can receive them).
    """

    def __init__(
        self,
        host: str,
        port: int,
        *,
        read_timeout_s: float = DEFAULT_READ_TIMEOUT_S,
        sock: socket.socket | None = None,
    ) -> None:
        self.address = (_resolve_ipv4(host, port), port)
        self.foreign_datagrams = 0
        self._connected = sock is None
        self.sock = sock or socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        try:
            if self._connected:
                self.sock.connect(self.address)
            self.sock.settimeout(read_timeout_s)
        except OSError:
            self.sock.close()
            raise

    def read(self, size: int = _DATAGRAM_MAX) -> bytes:
        """Return one datagram's bytes (``size`` is ignored), or ``b""`` on timeout.

        A datagram from any address but the robot's (host and port) is dropped.
        """
        try:
            data, peer = self.sock.recvfrom(_DATAGRAM_MAX)
        except (TimeoutError, BlockingIOError):
            return b""
        except ConnectionRefusedError:  # ICMP port unreachable from an earlier send
            return b""
        except OSError as exc:
            if exc.errno in (errno.EBADF, errno.ENOTSOCK):
                return b""
            raise
        if tuple(peer[:2]) != self.address:
            self.foreign_datagrams += 1
            return b""
        return data

    def write(self, data: bytes) -> int:
        """Send ``data`` as one datagram to the robot."""
        try:
            if self._connected:
                return self.sock.send(data)
            return self.sock.sendto(data, self.address)
        except ConnectionRefusedError:
            return 0

    def close(self) -> None:
        """Close the socket."""
        self.sock.close()


class UdpServerTransport:
    """The emulator's UDP side: bound to ``(host, port)``, replies to the last sender.

    ``port=0`` picks a free port (see :attr:`address`).
    :class:`exanav.robot.firmware.FirmwareServer` answers each datagram before reading the next, so
    a reply goes to the sender of the frame it answers; whether that sender may command the board is
    the signature's business (:class:`exanav.robot.firmware.FirmwareEmulator` with a key).
    """

    def __init__(
        self, host: str = "127.0.0.1", port: int = 0, *, read_timeout_s: float = 0.002
    ) -> None:
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind((host, port))
        self.sock.settimeout(read_timeout_s)
        self.peer: tuple[str, int] | None = None

    @property
    def address(self) -> tuple[str, int]:
        """The bound ``(host, port)``."""
        host, port = self.sock.getsockname()[:2]
        return host, port

    def read(self, size: int = _DATAGRAM_MAX) -> bytes:
        """Return one datagram's bytes, or ``b""`` on timeout."""
        try:
            data, peer = self.sock.recvfrom(_DATAGRAM_MAX)
        except (TimeoutError, BlockingIOError, ConnectionRefusedError):
            return b""
        except OSError as exc:
            if exc.errno in (errno.EBADF, errno.ENOTSOCK):
                return b""
            raise
        self.peer = peer[:2]
        return data

    def write(self, data: bytes) -> int:
        """Send ``data`` to the last peer (dropped if nobody has written yet)."""
        if self.peer is None:
            return 0
        try:
            return self.sock.sendto(data, self.peer)
        except (ConnectionRefusedError, OSError):
            return 0

    def close(self) -> None:
        """Close the socket."""
        self.sock.close()


class FdTransport:
    """A raw file descriptor (e.g. a pty master) as a transport.

    Parameters
    ----------
    fd : int
        Open descriptor; ``close()`` closes it when ``owns=True``.
    read_timeout_s : float
        ``read`` waits at most this long for data [s].
    """

    def __init__(self, fd: int, *, read_timeout_s: float = 0.002, owns: bool = True) -> None:
        self.fd = fd
        self.read_timeout_s = read_timeout_s
        self.owns = owns
        self._closed = False

    def read(self, size: int = 4096) -> bytes:
        """Return up to ``size`` bytes, ``b""`` on timeout or when the other side is gone."""
        if self._closed:
            return b""
        try:
            ready, _, _ = select.select([self.fd], [], [], self.read_timeout_s)
            if not ready:
                return b""
            return os.read(self.fd, size)
        except OSError as exc:  # EIO: pty slave closed; EBADF: closed under us
            if exc.errno in (errno.EIO, errno.EBADF, errno.EAGAIN):
                return b""
            raise

    def write(self, data: bytes) -> int:
        """Write all of ``data``."""
        view = memoryview(data)
        total = 0
        while total < len(view):
            try:
                total += os.write(self.fd, view[total:])
            except BlockingIOError:
                select.select([], [self.fd], [], 0.01)
            except OSError as exc:
                if exc.errno in (errno.EIO, errno.EBADF):
                    return total
                raise
        return total

    def close(self) -> None:
        """Close the descriptor (when owned)."""
        if not self._closed:
            self._closed = True
            if self.owns:
                os.close(self.fd)


class TcpServerTransport:
    """The emulator's TCP side for ``socket://`` clients: one client at a time.

    ``port=0`` picks a free port (see :attr:`address`). When the client disconnects the
    next ``read`` waits for a new one.
    """

    def __init__(
        self, host: str = "127.0.0.1", port: int = 0, *, read_timeout_s: float = 0.002
    ) -> None:
        self.server = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
        self.server.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        self.server.bind((host, port))
        self.server.listen(1)
        self.server.settimeout(read_timeout_s)
        self.read_timeout_s = read_timeout_s
        self.client: socket.socket | None = None
        self._lock = threading.Lock()

    @property
    def address(self) -> tuple[str, int]:
        """The listening ``(host, port)``."""
        host, port = self.server.getsockname()[:2]
        return host, port

    def read(self, size: int = 4096) -> bytes:
        """Return available bytes from the client (accepting one if none), or ``b""``."""
        if self.client is None:
            try:
                client, _ = self.server.accept()
            except (TimeoutError, BlockingIOError, OSError):
                return b""
            client.settimeout(self.read_timeout_s)
            with self._lock:
                self.client = client
        try:
            data = self.client.recv(size)
        except (TimeoutError, BlockingIOError):
            return b""
        except OSError:
            data = b""
        if not data:  # disconnected
            with self._lock:
                if self.client is not None:
                    self.client.close()
                self.client = None
        return data

    def write(self, data: bytes) -> int:
        """Send ``data`` to the client (dropped when none is connected)."""
        with self._lock:
            client = self.client
        if client is None:
            return 0
        try:
            client.sendall(data)
        except OSError:
            return 0
        return len(data)

    def close(self) -> None:
        """Close the client and the listening socket."""
        with self._lock:
            if self.client is not None:
                self.client.close()
                self.client = None
        self.server.close()


class LossyTransport:
    """Wrap a transport and drop some writes and reads (seeded, deterministic).

    Parameters
    ----------
    inner : Transport
        The real link.
    drop_write, drop_read : float
        Probability in [0, 1] of discarding each ``write`` call / each non-empty ``read``
        result (for UDP: one datagram).
    seed : int
        Seed of the private random generator.

    Attributes
    ----------
    dropped_writes, dropped_reads : int
        How many were dropped.
    enabled : bool
        Set False to pass everything through (e.g. "the radio came back").
    """

    def __init__(
        self, inner: Transport, drop_write: float = 0.2, drop_read: float = 0.2, *, seed: int = 0
    ) -> None:
        for name, p in (("drop_write", drop_write), ("drop_read", drop_read)):
            if not 0.0 <= p <= 1.0:
                raise ValueError(f"{name}={p!r} must be a probability in [0, 1]")
        self.inner = inner
        self.drop_write = drop_write
        self.drop_read = drop_read
        self._rng = random.Random(seed)
        self._lock = threading.Lock()
        self.dropped_writes = 0
        self.dropped_reads = 0
        self.enabled = True

    def _drop(self, p: float) -> bool:
        with self._lock:
            return self.enabled and self._rng.random() < p

    def read(self, size: int = _DATAGRAM_MAX) -> bytes:
        """Read from the inner transport; maybe discard what came."""
        data = self.inner.read(size)
        if data and self._drop(self.drop_read):
            self.dropped_reads += 1
            return b""
        return data

    def write(self, data: bytes) -> int:
        """Write to the inner transport, or pretend to."""
        if self._drop(self.drop_write):
            self.dropped_writes += 1
            return len(data)
        return self.inner.write(data) or 0

    def close(self) -> None:
        """Close the inner transport."""
        self.inner.close()
