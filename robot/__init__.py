"""The robot: protocol, transports, ExaBot driver, PID, motor, odometry and simulator."""

__all__ = ["ExaBot"]


def __getattr__(name: str) -> object:
    """Lazily export :class:`exanav.robot.exabot.ExaBot` as ``exanav.robot.ExaBot``."""
    if name == "ExaBot":
        from exanav.robot.exabot import ExaBot

        return ExaBot
    raise AttributeError(f"module 'exanav.robot' has no attribute {name!r}")
