"""Errors of the robot link and driver, split by who found the fault.

``LinkError`` and its subclasses are found by the host (no reply, corrupt replies, the
link is gone); ``RobotReportedError`` means the firmware answered and refused (a nack).
The naming follows minimalmodbus (``MasterReportedException`` vs
``SlaveReportedException``).
"""

from __future__ import annotations

from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from exanav.robot.protocol import Message, NackReason

__all__ = [
    "AuthenticationError",
    "ChecksumError",
    "ExaBotError",
    "FrameError",
    "LinkError",
    "LinkLostError",
    "NoResponseError",
    "RobotReportedError",
]


class ExaBotError(Exception):
    """Base of every robot-layer error."""


class LinkError(ExaBotError):
    """The host could not complete an exchange with the robot."""


class NoResponseError(LinkError):
    """No valid reply arrived within the timeout, after every retry."""


class ChecksumError(LinkError):
    """Only replies with a bad CRC arrived within the timeout, after every retry."""


class FrameError(LinkError):
    """Only malformed replies (bad framing, length, type or version) arrived."""


class AuthenticationError(LinkError):
    """Only replies that failed authentication arrived (``robot/PROTOCOL.md``, 2.1).

    They were unsigned on a signed link, signed with another key, or replayed.
    """


class LinkLostError(NoResponseError):
    """The heartbeat failed repeatedly: the driver has stopped driving (see ExaBot)."""


class RobotReportedError(ExaBotError):
    """The firmware refused a command (a nack).

    Attributes
    ----------
    reason : NackReason
        Why the firmware said no.
    request : Message
        The refused command.
    """

    def __init__(self, reason: NackReason, request: Message) -> None:
        hint = _HINTS.get(reason.name, "")
        super().__init__(f"robot refused {type(request).__name__}: {reason.name}{hint}")
        self.reason = reason
        self.request = request


_HINTS = {
    "SIGNING_MISMATCH": (
        " (the robot requires signed frames and this end has no key, or this end signs "
        "and the robot has none: give both ends the same key file)"
    ),
}
