"""The debugging picture of thesis figure 4.5, drawn on a copy of the frame.

Green: the ROI rectangle the path model is learnt from. Yellow line: the detected
horizon. Blue: the path contour. Yellow dots: the middle points the control law uses.
Top-left, two bars: the linear speed (top, 0 to 1 of ``max_v``, filling rightwards) and
the angular speed (bottom, -1 to 1 of ``max_w``, filling from the centre towards the side
the robot turns to: leftwards for w > 0, a left turn in REP-103). Right of each bar its
label, ``v`` or ``w``, with the command in m/s or rad/s when given; below them the status
and any notes. Text sits on a translucent dark box (:mod:`exanav.pipeline.annotate`), readable
on a bright sky.
"""

from __future__ import annotations

from collections.abc import Sequence

import cv2
import numpy as np

from exanav.pipeline.annotate import draw_lines, label_scale, shade, text_size

__all__ = ["BLUE", "GREEN", "YELLOW", "draw_overlay"]

GREEN = (0, 255, 0)  # RGB
YELLOW = (255, 255, 0)
BLUE = (0, 64, 255)
_BAR_BG = (40, 40, 40)
_BAR_FG = (255, 255, 255)


def draw_overlay(
    frame: np.ndarray,
    *,
    roi: tuple[int, int, int, int] | None,
    horizon_row: int | None,
    contour: np.ndarray,
    midpoints: np.ndarray,
    v_frac: float,
    w_frac: float,
    v: float | None = None,
    w: float | None = None,
    status: str | None = None,
    notes: Sequence[str] = (),
) -> np.ndarray:
    """Draw figure 4.5's annotations on a copy of ``frame``.

    Parameters
    ----------
    frame : ndarray of shape (H, W, 3), uint8
        The RGB camera frame.
    roi : tuple of 4 int or None
        ``(r0, c0, r1, c1)`` half-open ROI rectangle in frame coordinates.
    horizon_row : int or None
        Frame row of the horizon.
    contour : ndarray of shape (N, 2)
        Path contour as (col, row) frame coordinates (may be empty).
    midpoints : ndarray of shape (n, 2)
        Middle points as (row, x) frame coordinates (may be empty).
    v_frac : float
        Linear speed as a fraction of its maximum, [0, 1].
    w_frac : float
        Angular speed as a fraction of its maximum, [-1, 1] (REP-103 sign).
    v, w : float, optional
        The command [m/s, rad/s], written beside the bars (None: the label alone).
    status : str, optional
        Written under the bars (the navigator's status).
    notes : sequence of str
        More lines under the status (a score, a method).

    Returns
    -------
    ndarray of shape (H, W, 3), uint8
        The annotated RGB copy.
    """
    img = np.ascontiguousarray(np.asarray(frame, dtype=np.uint8)).copy()
    if img.ndim != 3 or img.shape[2] != 3:
        raise ValueError(f"frame has shape {img.shape}; pass an (H, W, 3) RGB frame")
    h, width = img.shape[:2]
    thick = max(1, round(width / 320))
    if contour is not None and len(contour):
        cv2.polylines(img, [np.asarray(contour, np.int32).reshape(-1, 1, 2)], True, BLUE, thick)
    if roi is not None:
        r0, c0, r1, c1 = (int(x) for x in roi)
        cv2.rectangle(img, (c0, r0), (c1 - 1, r1 - 1), GREEN, thick)
    if horizon_row is not None and 0 <= horizon_row < h:
        cv2.line(img, (0, int(horizon_row)), (width - 1, int(horizon_row)), YELLOW, thick)
    if midpoints is not None and len(midpoints):
        pts = np.asarray(midpoints, dtype=np.float64)
        step = max(1, len(pts) // 40)
        for row, x in pts[::step]:
            cv2.circle(img, (round(x), round(row)), thick + 1, YELLOW, -1)
    bottom = _speed_bars(img, v_frac, w_frac, v, w)
    lines = [status or "", *notes]
    draw_lines(img, lines, max(3, width // 100), bottom + 2, scale=label_scale(width))
    return img


def _bar_labels(img: np.ndarray, x: int, rows: tuple[int, int], pitch: int,
                v: float | None, w: float | None) -> int:
    """Write ``v ...`` and ``w ...`` right of the bars centred on ``rows``; return the bottom."""
    texts = ("v" if v is None else f"v {v:+.2f} m/s", "w" if w is None else f"w {w:+.2f} rad/s")
    # the glyphs fill most of a bar's pitch, so the two rows never touch
    scale = max(0.3, 0.8 * pitch / text_size("W", 1.0)[1])
    sizes = [text_size(t, scale) for t in texts]
    top = rows[0] - sizes[0][1] // 2 - 2
    bottom = rows[1] + sizes[1][1] // 2 + sizes[1][2] + 1
    shade(img, x - 2, top, x + max(s[0] for s in sizes) + 3, bottom)
    for text, row, (_, th, _) in zip(texts, rows, sizes, strict=True):
        cv2.putText(img, text, (x, row + th // 2), cv2.FONT_HERSHEY_SIMPLEX, scale, _BAR_FG, 1,
                    cv2.LINE_AA)
    return bottom


def _speed_bars(img: np.ndarray, v_frac: float, w_frac: float, v: float | None,
                w: float | None) -> int:
    """Draw figure 4.5's speed bars top-left with their labels; return the rows' bottom."""
    h, width = img.shape[:2]
    bw, bh, pad = max(40, width // 5), max(4, h // 40), max(3, width // 100)
    x0, y0 = pad, pad
    y1 = y0 + bh + pad
    shade(img, x0 - 2, y0 - 2, x0 + bw + 3, y1 + bh + 3)  # the bars' frame on a bright sky
    cv2.rectangle(img, (x0, y0), (x0 + bw, y0 + bh), _BAR_BG, -1)
    vf = float(np.clip(v_frac, 0.0, 1.0))
    if vf > 0:
        cv2.rectangle(img, (x0, y0), (x0 + round(vf * bw), y0 + bh), _BAR_FG, -1)
    cv2.rectangle(img, (x0, y1), (x0 + bw, y1 + bh), _BAR_BG, -1)
    mid = x0 + bw // 2
    wf = float(np.clip(w_frac, -1.0, 1.0))
    end = mid - round(wf * bw / 2)  # w > 0 (left turn) fills to the left
    if end != mid:
        cv2.rectangle(img, (min(mid, end), y1), (max(mid, end), y1 + bh), _BAR_FG, -1)
    cv2.line(img, (mid, y1), (mid, y1 + bh), YELLOW, 1)
    rows = (y0 + bh // 2, y1 + bh // 2)
    labels = _bar_labels(img, x0 + bw + pad + 2, rows, bh + pad, v, w)
    return max(labels, y1 + bh + 3)
