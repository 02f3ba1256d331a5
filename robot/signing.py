"""Frame signing for the ExaBot link: a pre-shared key, HMAC-SHA256 and timestamps (no I/O).

An authenticated link carries, in every frame, a *signature block* (``robot/PROTOCOL.md``,
section 2.1), as MAVLink 2's message signing does:

``link_id:u8  timestamp:u48  mac:8 bytes``

- ``link_id`` says who signed: :attr:`Role.CONTROLLER` (the host) or :attr:`Role.BOARD`.
  A receiver accepts only its peer's role, so a frame reflected back to its sender fails.
- ``timestamp`` counts :data:`TICK_S` (10 us) since :data:`EPOCH_UNIX_S` (2015-01-01 UTC,
  MAVLink's epoch); each sender's timestamps strictly increase.
- ``mac`` is HMAC-SHA256 with the 32-byte key over every byte before it, truncated to
  :data:`MAC_BYTES`.

A receiver accepts a signed frame only when its MAC verifies, its link id is the peer's,
its timestamp is newer than the newest one accepted from that peer, and it is no more
than :data:`REPLAY_WINDOW_S` older than the receiver's own clock. A recorded frame
therefore cannot be played again.

:class:`Signing` holds one endpoint's key and timestamp state; :mod:`exanav.robot.protocol`
calls it from ``encode`` and the ``Decoder``. The key file helpers (:func:`new_key`,
:func:`write_key`, :func:`load_key`) implement the key setup of PROTOCOL.md.
"""

from __future__ import annotations

import enum
import hashlib
import hmac
import math
import os
import secrets
import struct
import threading
import time
from collections.abc import Callable
from pathlib import Path

__all__ = [
    "EPOCH_UNIX_S",
    "KEY_BYTES",
    "MAC_BYTES",
    "REPLAY_WINDOW_S",
    "SIGNATURE_BYTES",
    "TICK_S",
    "AuthError",
    "KeyFileError",
    "Role",
    "Signing",
    "load_key",
    "new_key",
    "write_key",
]

KEY_BYTES = 32
"""Length of the pre-shared secret [bytes] (HMAC-SHA256's block-sized key)."""

MAC_BYTES = 8
"""Length of the truncated HMAC [bytes]: 64 bits, so a forger needs ~2**63 tries."""

TICK_S = 1e-5
"""One timestamp tick [s] (MAVLink's 10 us)."""

EPOCH_UNIX_S = 1_420_070_400
"""Timestamp zero: 2015-01-01T00:00:00Z as Unix time [s] (MAVLink's signing epoch)."""

REPLAY_WINDOW_S = 60.0
"""How much older than the receiver's clock a timestamp may be [s] (MAVLink's minute)."""

_BLOCK = struct.Struct("<B6s")  # link_id, timestamp (u48 little-endian)
SIGNATURE_BYTES = _BLOCK.size + MAC_BYTES
"""Length of the signature block (link id, timestamp, MAC) [bytes]."""

_TICKS_PER_S = 100_000  # multiplying by it is exact where dividing by TICK_S is not
_MAX_TIMESTAMP = (1 << 48) - 1
_KEY_HEX = 2 * KEY_BYTES
_KEY_FILE_MAX = 1024  # a key file is 65 bytes; anything much longer is the wrong file


class Role(enum.IntEnum):
    """Who signs a frame: the ``link_id`` of the signature block."""

    CONTROLLER = 0
    BOARD = 1

    @property
    def peer(self) -> Role:
        """The role whose frames this one accepts."""
        return Role.BOARD if self is Role.CONTROLLER else Role.CONTROLLER


class AuthError(Exception):
    """A signed frame (or a missing signature) that a :class:`Signing` refuses.

    Attributes
    ----------
    kind : str
        ``"signature"`` (the MAC does not verify or the link id is not the peer's) or
        ``"replay"`` (the timestamp is not newer than the newest accepted, or too old).
    detail : str
        Human-readable description.
    """

    def __init__(self, kind: str, detail: str) -> None:
        super().__init__(f"{kind}: {detail}")
        self.kind = kind
        self.detail = detail


class KeyFileError(ValueError):
    """A key file that cannot be read or does not hold a 32-byte key; says how to fix it."""


def _check_key(key: bytes) -> bytes:
    if not isinstance(key, bytes | bytearray) or len(key) != KEY_BYTES:
        size = len(key) if isinstance(key, bytes | bytearray) else type(key).__name__
        raise ValueError(
            f"key of {size} bytes: a link key is exactly {KEY_BYTES} bytes "
            "(load one with exanav.robot.signing.load_key; create it with `exanav keygen FILE`)"
        )
    return bytes(key)


class Signing:
    """One endpoint of a signed link: its key, its timestamps and its replay guard.

    Parameters
    ----------
    key : bytes
        The 32-byte pre-shared secret (the same on both ends).
    role : Role
        Which end this is; frames it signs carry ``role``, frames it accepts carry
        ``role.peer``.
    clock : callable
        ``clock() -> seconds since the Unix epoch`` (default ``time.time``): where a new
        timestamp starts and what the replay window is measured against.
    window_s : float
        How much older than ``clock()`` an accepted timestamp may be [s].

    Attributes
    ----------
    newest_accepted : int or None
        The newest timestamp accepted from the peer [ticks].

    Notes
    -----
    Timestamps this endpoint signs never go backwards and never repeat: each is at least
    one tick after the previous one and after the newest accepted from the peer, so a
    board without a real-time clock can pass ``clock=lambda: 0.0`` and follow the
    controller's time (as MAVLink asks of systems without one). Thread safe.
    """

    def __init__(
        self,
        key: bytes,
        role: Role,
        *,
        clock: Callable[[], float] = time.time,
        window_s: float = REPLAY_WINDOW_S,
    ) -> None:
        self._key = _check_key(key)
        self.role = Role(role)
        if not callable(clock):
            raise ValueError(f"clock={clock!r} must be a callable returning Unix seconds")
        if not window_s > 0:
            raise ValueError(f"window_s={window_s!r} must be > 0 seconds")
        self.clock = clock
        self.window_ticks = round(window_s * _TICKS_PER_S)
        self.newest_accepted: int | None = None
        self._last_signed = -1
        self._lock = threading.Lock()

    def now_ticks(self) -> int:
        """Return this endpoint's clock as a timestamp [ticks], clipped to 48 bits."""
        ticks = math.floor((self.clock() - EPOCH_UNIX_S) * _TICKS_PER_S)
        return min(max(ticks, 0), _MAX_TIMESTAMP)

    def mac(self, data: bytes) -> bytes:
        """Return the truncated HMAC-SHA256 of ``data`` under the key."""
        return hmac.new(self._key, data, hashlib.sha256).digest()[:MAC_BYTES]

    def sign(self, body: bytes) -> bytes:
        """Return the signature block for ``body`` (the frame bytes before it).

        Takes the next timestamp: call it once per frame put on the wire (a retry of the
        same message is signed again).
        """
        with self._lock:
            floor = max(self._last_signed, self.newest_accepted or -1) + 1
            stamp = max(self.now_ticks(), floor)
            if stamp > _MAX_TIMESTAMP:
                raise OverflowError("signing timestamps are exhausted (48-bit counter)")
            self._last_signed = stamp
        block = _BLOCK.pack(int(self.role), stamp.to_bytes(6, "little"))
        return block + self.mac(body + block)

    def verify(self, body: bytes, block: bytes) -> int:
        """Check the signature block ``block`` of ``body``; return its timestamp.

        On success the timestamp becomes :attr:`newest_accepted`.

        Raises
        ------
        AuthError
            ``"signature"`` or ``"replay"`` (nothing is remembered then).
        ValueError
            If ``block`` is not :data:`SIGNATURE_BYTES` long (a caller's bug).
        """
        if len(block) != SIGNATURE_BYTES:
            raise ValueError(f"a signature block is {SIGNATURE_BYTES} bytes, not {len(block)}")
        head, mac = block[: _BLOCK.size], block[_BLOCK.size :]
        if not hmac.compare_digest(self.mac(body + head), mac):
            raise AuthError("signature", "the MAC does not verify under this link's key")
        link_id, raw_stamp = _BLOCK.unpack(head)
        if link_id != int(self.role.peer):
            raise AuthError(
                "signature", f"link id {link_id} is not the peer's ({int(self.role.peer)})"
            )
        stamp = int.from_bytes(raw_stamp, "little")
        with self._lock:
            newest = self.newest_accepted
            if newest is not None and stamp <= newest:
                raise AuthError("replay", f"timestamp {stamp} is not after {newest}")
            oldest = self.now_ticks() - self.window_ticks
            if stamp < oldest:
                age_s = (oldest + self.window_ticks - stamp) * TICK_S
                raise AuthError("replay", f"timestamp {stamp} is {age_s:.1f} s old")
            self.newest_accepted = stamp
        return stamp


# ------------------------------------------------------------------------ key files
def new_key() -> bytes:
    """Return a fresh random 32-byte key from the operating system's CSPRNG.

    Notes
    -----
    Deliberately not seeded: a key anyone could reproduce from a seed protects nothing.
    """
    return secrets.token_bytes(KEY_BYTES)


def write_key(path: str | os.PathLike[str], key: bytes, *, overwrite: bool = False) -> Path:
    """Write ``key`` to ``path`` as 64 hex digits and a newline, readable by the owner only.

    Raises
    ------
    FileExistsError
        If ``path`` exists and not ``overwrite`` (a key in use would be lost).
    OSError
        If the file cannot be written.
    """
    key = _check_key(key)
    target = Path(path)
    flags = os.O_WRONLY | os.O_CREAT | (os.O_TRUNC if overwrite else os.O_EXCL)
    try:
        fd = os.open(target, flags, 0o600)
    except FileExistsError:
        raise FileExistsError(
            f"{target} already exists: it may be the key a robot uses; choose another name "
            "or delete it first"
        ) from None
    with os.fdopen(fd, "w", encoding="ascii") as f:
        f.write(key.hex() + "\n")
        f.flush()
        os.fsync(f.fileno())
    return target


def load_key(path: str | os.PathLike[str]) -> bytes:
    """Read a key file written by :func:`write_key` (64 hex digits; whitespace ignored).

    Raises
    ------
    KeyFileError
        If the file is missing, unreadable, or does not hold exactly 32 bytes of hex; the
        message names the file and says how to create a key.
    """
    target = Path(path)
    fix = "create a key with `exanav keygen FILE` and pass the same file to both ends"
    try:
        with target.open("rb") as f:
            data = f.read(_KEY_FILE_MAX + 1)  # bounded: a wrong path may be a device
    except OSError as exc:
        reason = exc.strerror or type(exc).__name__
        raise KeyFileError(f"key file {str(target)!r} cannot be read ({reason}): {fix}") from None
    if len(data) > _KEY_FILE_MAX:
        raise KeyFileError(f"key file {str(target)!r} is longer than {_KEY_FILE_MAX} bytes: {fix}")
    text = b"".join(data.split())
    try:
        key = bytes.fromhex(text.decode("ascii"))
    except (UnicodeDecodeError, ValueError):
        raise KeyFileError(
            f"key file {str(target)!r} is not {_KEY_HEX} hex digits: {fix}"
        ) from None
    if len(key) != KEY_BYTES:
        raise KeyFileError(
            f"key file {str(target)!r} holds {len(key)} bytes, a link key is {KEY_BYTES} "
            f"({_KEY_HEX} hex digits): {fix}"
        )
    return key
