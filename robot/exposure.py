"""Frames that show too little of the scene to steer by: black or over-exposed.

A covered lens, a failed exposure or a camera turned to the sun gives a frame whose
pixels are nearly all clipped at one end of the range. Segmenting such a frame finds
shapes in what is left (a few dark pixels under a saturated white) and can report a
path, or an open area, that is not there; a landmark replayer finds no landmarks and
drives on by odometry. So the real robot's plant (:class:`exanav.robot.plant.RobotPlant`)
treats such a frame as no frame: stale input, on which the loop stops the robot.
"""

from __future__ import annotations

import numpy as np

__all__ = ["CLIPPED_FRACTION", "exposure_fault"]

#: A frame fails when at least this fraction of its pixels is clipped (black or white).
#: Real scenes stay far below it: a bright sky is at most half of the view, and the
#: simulator's worlds clip under 1 % of their pixels.
CLIPPED_FRACTION = 0.85
_DARK = 8  # a pixel whose brightest channel is at most this is black
_BRIGHT = 250  # a pixel whose darkest channel is at least this is saturated white


def exposure_fault(frame: np.ndarray, clipped_fraction: float = CLIPPED_FRACTION) -> str | None:
    """Return ``"black"`` or ``"overexposed"`` for a frame too clipped to use, else None.

    Parameters
    ----------
    frame : ndarray of shape (H, W, 3), uint8
        An RGB frame; an empty one (a loop that grabs no frames) passes.
    clipped_fraction : float
        The fraction of black, or of saturated, pixels at which the frame fails, in
        (0, 1].

    Notes
    -----
    Every other pixel of every other row is looked at (a quarter of the frame): the
    fraction of a frame that is clipped does not need them all.
    """
    if not 0.0 < clipped_fraction <= 1.0:
        raise ValueError(f"clipped_fraction={clipped_fraction!r} must be in (0, 1]")
    if frame.size == 0:
        return None
    if frame.ndim != 3 or frame.shape[2] != 3 or frame.dtype != np.uint8:
        raise ValueError(f"frame of shape {frame.shape} and dtype {frame.dtype} must be "
                         "(H, W, 3) uint8 RGB")
    sample = frame[::2, ::2]
    if (sample.max(axis=2) <= _DARK).mean() >= clipped_fraction:
        return "black"
    if (sample.min(axis=2) >= _BRIGHT).mean() >= clipped_fraction:
        return "overexposed"
    return None
