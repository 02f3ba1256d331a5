"""Operator actions from the live view's page to the loop: a queue with a dead-man heartbeat.

The web server's threads :meth:`TeleopChannel.push` the actions the page sends (the
same action names the terminal keys become in ``exanav teach``: ``forward``, ``left``,
``right``, ``stop``, ``quit``, and for a hybrid teach ``landmarks``, ``path``, ``end``,
``typed``); the loop's ``before_step`` takes them with :meth:`TeleopChannel.take` and
applies them exactly as it applies typed keys. A motion action (``forward``, ``left``,
``right``) is *held* until a non-motion action arrives; while one is held the page must
send a heartbeat at least every ``heartbeat_timeout_s``, or :meth:`take` adds a
``stop``: a closed tab, a crashed browser or a lost network stops the robot.

:class:`RateLimiter` is the token bucket that bounds how fast the page may send.
Both read an injected clock, so tests never sleep.
"""

from __future__ import annotations

import math
import threading
import time
from collections.abc import Callable, Iterable

__all__ = ["MOTION_ACTIONS", "RateLimiter", "TeleopChannel"]

#: Actions that move the robot until something else is sent (held).
MOTION_ACTIONS = frozenset({"forward", "left", "right"})

#: Pending actions kept at most; the page cannot queue more than a few cycles' worth.
MAX_PENDING = 32


class RateLimiter:
    """A token bucket: ``burst`` requests at once, ``rate_hz`` a second after that.

    Parameters
    ----------
    rate_hz : float
        Sustained rate [1/s] (> 0).
    burst : int
        Bucket size (>= 1).
    clock : callable
        Seconds, monotonic.
    """

    def __init__(self, rate_hz: float, burst: int, *,
                 clock: Callable[[], float] = time.monotonic) -> None:
        if not (math.isfinite(rate_hz) and rate_hz > 0):
            raise ValueError(f"rate_hz={rate_hz!r} must be a positive rate in 1/s")
        if isinstance(burst, bool) or not isinstance(burst, int) or burst < 1:
            raise ValueError(f"burst={burst!r} must be an integer >= 1")
        self.rate_hz = float(rate_hz)
        self.burst = burst
        self.clock = clock
        self._tokens = float(burst)
        self._last = clock()
        self._lock = threading.Lock()

    def allow(self) -> bool:
        """Take one token; False when the bucket is empty (the request is refused)."""
        with self._lock:
            now = self.clock()
            self._tokens = min(self.burst, self._tokens + (now - self._last) * self.rate_hz)
            self._last = now
            if self._tokens < 1.0:
                return False
            self._tokens -= 1.0
            return True


class TeleopChannel:
    """Thread-safe queue of operator actions with the held-motion heartbeat.

    Parameters
    ----------
    actions : iterable of str
        The actions this run accepts (non-empty; :meth:`push` refuses others).
    heartbeat_timeout_s : float
        Longest silence while a motion is held before :meth:`take` adds ``stop`` [s].
    clock : callable
        Seconds, monotonic (the same clock for the server's threads and the loop).

    Attributes
    ----------
    lost : int
        How many times a held motion was stopped for want of a heartbeat.
    """

    def __init__(
        self,
        actions: Iterable[str],
        *,
        heartbeat_timeout_s: float = 0.5,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        self.actions = tuple(dict.fromkeys(actions))
        if not self.actions or not all(isinstance(a, str) and a for a in self.actions):
            raise ValueError(f"actions={actions!r} must name at least one action")
        if "stop" not in self.actions and MOTION_ACTIONS & set(self.actions):
            raise ValueError(f"actions={self.actions} move the robot but cannot stop it; "
                             "add 'stop'")
        if not (math.isfinite(heartbeat_timeout_s) and heartbeat_timeout_s > 0):
            raise ValueError(f"heartbeat_timeout_s={heartbeat_timeout_s!r} must be > 0 seconds")
        self.heartbeat_timeout_s = float(heartbeat_timeout_s)
        self.clock = clock
        self.lost = 0
        self._pending: list[str] = []
        self._held: str | None = None
        self._beat = clock()
        self._lock = threading.Lock()

    @property
    def held(self) -> str | None:
        """The motion action in force from the page, or None."""
        with self._lock:
            return self._held

    def push(self, action: str) -> None:
        """Queue ``action`` for the loop (a motion action also counts as a heartbeat).

        Raises
        ------
        ValueError
            If ``action`` is not one of :attr:`actions`, or the queue is full.
        """
        if action not in self.actions:
            raise ValueError(f"action={action!r} is not one of {list(self.actions)}")
        with self._lock:
            if len(self._pending) >= MAX_PENDING:
                raise ValueError(f"{MAX_PENDING} actions are waiting for the loop; "
                                 "send fewer")
            self._pending.append(action)
            self._held = action if action in MOTION_ACTIONS else None
            self._beat = self.clock()

    def heartbeat(self) -> None:
        """Note that the page is alive: a held motion goes on."""
        with self._lock:
            self._beat = self.clock()

    def take(self) -> list[str]:
        """Return the actions pushed since the last call, then ``stop`` if the page went quiet.

        Called by the loop once a cycle. A held motion whose last heartbeat is older
        than :attr:`heartbeat_timeout_s` ends with a ``stop`` appended (once).
        """
        with self._lock:
            out, self._pending = self._pending, []
            if self._held is not None and self.clock() - self._beat > self.heartbeat_timeout_s:
                self._held = None
                self.lost += 1
                out.append("stop")
            return out
