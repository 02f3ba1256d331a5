"""The control law of thesis section 4.8, in REP-103 signs.

The thesis computes, from the ``n`` middle points ``x_i`` of the path and the image
width ``W``::

    w_thesis = alpha * sum_i (x_i - W / 2)
    v        = beta * n - |w_thesis|

so a path to the right of the image centre (``x_i > W / 2``) gives ``w_thesis > 0``: the
thesis's positive angular speed turns the robot *right*, towards the path. exanav sends
REP-103 commands, where ``w > 0`` turns *left* (counter-clockwise seen from above), so

    w = -alpha * sum_i (x_i - c),   c = (W - 1) / 2

The centre ``c`` is measured between pixel centres, so a path symmetric about the image
centre gives exactly ``w = 0`` and a mirrored frame gives exactly ``-w`` (the thesis's
``W / 2`` differs by half a pixel). ``v`` is clipped to ``[0, max_v]`` and ``w`` to
``[-max_w, max_w]`` after the law is applied.

The thesis's prose says the linear speed is *inversely proportional* to the angular speed,
"slowing down the robot whenever it has to take a sharp turn"; its formula subtracts, so
a path more than ``beta * n`` rad/s off centre stops the robot and turns it on the spot
while the path is in plain view. ``slowdown="inverse"`` takes the prose at its word::

    v = (beta * n)^2 / (beta * n + |w|)

the same speed and the same first-order slowdown (``dv/d|w| = -1``) near ``w = 0``, but a
sharp turn slows the robot down without stopping it: it drives the arc, as a person on a
bending path does. ``slowdown="subtract"`` is the formula as printed.
"""

from __future__ import annotations

import numpy as np

from exanav.robot.types import Command

__all__ = ["SLOWDOWNS", "control_law"]

#: The linear-speed rules of :func:`control_law`.
SLOWDOWNS = ("subtract", "inverse")


def control_law(
    x: np.ndarray,
    width: int,
    *,
    alpha: float,
    beta: float,
    max_v: float,
    max_w: float,
    slowdown: str = "subtract",
) -> Command:
    """Turn the middle points of the path into a velocity command (4.8).

    Parameters
    ----------
    x : ndarray of shape (n,)
        Column [px] of each middle point.
    width : int
        Image width W [px].
    alpha : float
        Angular constant [rad/s per px of summed offset].
    beta : float
        Linear constant [m/s per middle point].
    max_v, max_w : float
        Clips of the linear [m/s] and angular [rad/s] speeds.
    slowdown : {"subtract", "inverse"}
        ``v = beta n - |w|`` (the thesis's formula) or ``v = (beta n)^2 / (beta n + |w|)``
        (its prose: never a stop while middle points are seen); see the module notes.

    Returns
    -------
    Command
        ``v`` [m/s] >= 0 and ``w`` [rad/s] (REP-103: w > 0 turns left). No middle
        points give ``Command(0, 0)``.
    """
    if width < 1:
        raise ValueError(f"width={width} must be >= 1 pixel")
    for name, value in (("alpha", alpha), ("beta", beta), ("max_v", max_v), ("max_w", max_w)):
        if not value > 0:
            raise ValueError(f"{name}={value} must be > 0")
    if slowdown not in SLOWDOWNS:
        raise ValueError(f"slowdown={slowdown!r}; choose one of {', '.join(SLOWDOWNS)}")
    xs = np.asarray(x, dtype=np.float64).reshape(-1)
    n = xs.size
    if n == 0:
        return Command.stop()
    # Summed offset from the centre column: sum(x) - n (W - 1) / 2. Python floats for
    # the scalars (np.clip on a scalar costs more than the whole law).
    w = -alpha * (float(xs.sum()) - n * 0.5 * (width - 1))
    speed = beta * n
    # w before its clip: the slowdown answers how sharp a turn the path asks for
    v = speed - abs(w) if slowdown == "subtract" else speed * speed / (speed + abs(w))
    return Command(v=min(max(v, 0.0), max_v), w=min(max(w, -max_w), max_w))
