"""Text on overlays that stays readable on any background.

Light text straight on a camera frame disappears against a bright sky, and a thick black
outline at small sizes runs the letters together. Every overlay label is drawn instead
on a translucent dark box (:func:`draw_label`, :func:`draw_lines`): the frame still shows
through, the letters keep their shapes. Positions are the label's top-left corner in
pixels (x, y), so blocks are laid out without font metrics at the call site.
"""

from __future__ import annotations

from collections.abc import Sequence

import cv2
import numpy as np

__all__ = ["FONT", "TEXT", "draw_label", "draw_lines", "label_scale", "shade", "text_size"]

FONT = cv2.FONT_HERSHEY_SIMPLEX
TEXT = (255, 255, 255)  # RGB
BOX_ALPHA = 0.6  # share of the dark box over the frame


def label_scale(width_px: int) -> float:
    """Return a font scale for a frame ``width_px`` wide: 0.4 at 320 px, growing slowly."""
    return 0.4 * max(width_px / 320.0, 0.5) ** 0.5


def text_size(text: str, scale: float) -> tuple[int, int, int]:
    """Return ``(width, height, baseline)`` of ``text`` at ``scale`` [px]."""
    (w, h), base = cv2.getTextSize(text, FONT, scale, 1)
    return w, h, base


def shade(img: np.ndarray, x0: int, y0: int, x1: int, y1: int,
          alpha: float = BOX_ALPHA) -> None:
    """Darken ``img[y0:y1, x0:x1]`` in place by ``alpha`` (clipped to the image)."""
    h, w = img.shape[:2]
    x0, x1 = max(0, int(x0)), min(w, int(x1))
    y0, y1 = max(0, int(y0)), min(h, int(y1))
    if x1 <= x0 or y1 <= y0:
        return
    region = img[y0:y1, x0:x1].astype(np.float32)
    img[y0:y1, x0:x1] = (region * (1.0 - alpha)).astype(np.uint8)


def draw_label(img: np.ndarray, text: str, x: int, y: int, *, scale: float = 0.4,
               colour: tuple[int, int, int] = TEXT, pad: int = 2) -> tuple[int, int]:
    """Draw ``text`` with its top-left corner at ``(x, y)`` on a translucent dark box.

    Parameters
    ----------
    img : ndarray of shape (H, W, 3), uint8
        Drawn on in place.
    text : str
    x, y : int
        Top-left corner of the box [px].
    scale : float
        OpenCV font scale (:func:`label_scale` suits the frame's width).
    colour : tuple of 3 int
        Text colour, in the image's channel order.
    pad : int
        Box margin around the text [px].

    Returns
    -------
    tuple of 2 int
        ``(x1, y1)``, the box's bottom-right corner (exclusive).
    """
    tw, th, base = text_size(text, scale)
    x1, y1 = x + tw + 2 * pad, y + th + base + 2 * pad
    shade(img, x, y, x1, y1)
    cv2.putText(img, text, (x + pad, y + pad + th), FONT, scale, colour, 1, cv2.LINE_AA)
    return x1, y1


def draw_lines(img: np.ndarray, lines: Sequence[str], x: int, y: int, *, scale: float = 0.4,
               colour: tuple[int, int, int] = TEXT) -> int:
    """Draw ``lines`` one under the other from ``(x, y)``, each on its dark box.

    Returns the row just below the last box (``y`` when ``lines`` is empty).
    """
    for text in lines:
        if text:
            _, y = draw_label(img, text, x, y, scale=scale, colour=colour)
    return y
