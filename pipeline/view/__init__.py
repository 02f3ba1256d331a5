"""The live web view of a run: overlay, status and teleop on a local page (``--view``).

:class:`LiveView` is a sink of :func:`exanav.pipeline.runner.run` that serves the page from
the standard library's HTTP server; teleop from the page reaches the teacher through
the same action queue as the terminal's keys (:class:`TeleopChannel`, emptied by the
loop's ``before_step``).
"""

from exanav.pipeline.view.server import DEFAULT_PORT, LiveView, ViewConfig
from exanav.pipeline.view.status import banner_overlay, status_fields
from exanav.pipeline.view.teleop import MOTION_ACTIONS, RateLimiter, TeleopChannel

__all__ = [
    "DEFAULT_PORT",
    "MOTION_ACTIONS",
    "LiveView",
    "RateLimiter",
    "TeleopChannel",
    "ViewConfig",
    "banner_overlay",
    "status_fields",
]
