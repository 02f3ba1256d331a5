"""Command-line options of the live web view: ``--view [PORT]`` and ``--view-host HOST``.

:mod:`exanav.pipeline.cli.plants` adds them to every mode that drives a plant, and ``exanav
follow`` to its closed loop; :func:`open_view` makes the :class:`exanav.pipeline.view.LiveView`
sink they ask for and prints its address, token included, on the terminal. In ``exanav
teach`` the page's teleop reaches the teacher through the same action queue as the
terminal keys (:class:`exanav.pipeline.cli.teach.KeyboardTeleop`'s ``extra`` source).
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Callable, Iterable
from typing import Any

from exanav.pipeline.cli.common import UsageError, name_text, port

__all__ = [
    "LOOPBACK",
    "add_view_arguments",
    "open_view",
    "path_overlay",
    "teleop_inputs",
    "view_sinks",
]

#: Where the view listens unless ``--view-host`` says otherwise.
LOOPBACK = "127.0.0.1"


def add_view_arguments(parser: argparse.ArgumentParser) -> None:
    """Add ``--view [PORT]`` and ``--view-host HOST``."""
    from exanav.pipeline.view import DEFAULT_PORT

    parser.add_argument(
        "--view", nargs="?", type=port, const=DEFAULT_PORT, default=None, metavar="PORT",
        help=f"serve a live web page of the run (overlay, status; teleop in teach) on PORT "
             f"(default {DEFAULT_PORT}; 0: any free port); its address, with the run's "
             "token, is printed on the terminal",
    )
    parser.add_argument(
        "--view-host", type=name_text, default=None, metavar="HOST",
        help=f"address the --view page listens on (default {LOOPBACK}, this machine only; "
             "0.0.0.0 lets the network in, still behind the token)",
    )


def open_view(
    args: argparse.Namespace,
    *,
    draw: Callable[[Any], Any] | None = None,
    plant: Any = None,
    teleop: Iterable[str] = (),
) -> Any:
    """Return the :class:`~exanav.pipeline.view.LiveView` of ``--view``, or None without it.

    The view listens before this returns, and its URL is printed on stderr. Pass it
    among the run's sinks (the run closes it).

    Parameters
    ----------
    args : argparse.Namespace
        From a parser with :func:`add_view_arguments`.
    draw : callable, optional
        The overlay of a step (default: the frame under a status banner).
    plant : object, optional
        The run's plant (link and battery rows).
    teleop : iterable of str
        Operator actions the page may send (none: the page only watches).

    Raises
    ------
    UsageError
        ``--view-host`` without ``--view``.
    OSError
        The port cannot be listened on; the message names it and the fix.
    """
    number = getattr(args, "view", None)
    host = getattr(args, "view_host", None)
    if number is None:
        if host is not None:
            raise UsageError(f"--view-host {host} sets where the --view page listens; "
                             "add --view [PORT]")
        return None
    from exanav.pipeline.view import LiveView

    host = host or LOOPBACK
    try:
        view = LiveView(draw=draw, plant=plant, teleop=teleop, host=host, port=number)
    except OSError as exc:
        why = exc.strerror or str(exc)
        raise OSError(f"--view {number}: cannot listen on {host}:{number} ({why}); choose "
                      "another port, or --view 0 for any free one") from None
    print(f"live view: {view.url}", file=sys.stderr)
    if host != LOOPBACK:
        print(f"live view: listening on {host}, not only this machine: anyone with the URL "
              "can watch" + (" and drive" if view.teleop else ""), file=sys.stderr)
    return view


def view_sinks(args: argparse.Namespace, **options: Any) -> list:
    """Return ``[LiveView]`` for ``--view``, or ``[]`` without it (options of :func:`open_view`)."""
    view = open_view(args, **options)
    return [] if view is None else [view]


def teleop_inputs(
    args: argparse.Namespace, plant: Any, actions: Iterable[str]
) -> tuple[Any, int | None]:
    """Return the inputs of a keyboard teach: the ``--view`` sink and the terminal.

    Returns ``(view, fd)``: the :class:`~exanav.pipeline.view.LiveView` taking ``actions`` from
    its page (None without ``--view``) and stdin's descriptor (None when stdin is not a
    terminal: the page alone drives).
    """
    view = open_view(args, plant=plant, teleop=actions)
    fd = sys.stdin.fileno() if sys.stdin.isatty() else None
    return view, fd


def path_overlay(navigator: Any) -> Callable[[Any], Any]:
    """Return ``draw(record)``: the path follower's figure 4.5 of the step, for the view.

    ``navigator`` is a :class:`~exanav.pipeline.path_following.navigator.PathNavigator`; a step
    on which its follower did not run (a scan, a stale cycle) shows the frame under the
    status banner instead. While the crossing hold steers, a note says so: the command
    drawn is then the held heading's, not the law's on the drawn middle points.
    """
    from exanav.pipeline.view import banner_overlay

    def draw(record: Any) -> Any:
        result = navigator.last_result
        if result is None or result.frame is None:
            return banner_overlay(record)
        hold = getattr(getattr(navigator, "crossing", None), "remaining_m", None)
        notes = () if hold is None else (f"crossing: heading held {hold:.1f} m more",)
        return result.overlay(notes=notes)

    return draw
