"""The replay view of thesis figure 5.2: what the robot sees while it replays a segment.

Drawn on the camera frame: the current features (small blue circles), the predicted
positions of the map landmarks visible at this distance (yellow crosses), the
correspondences (lines from predicted to detected; green when the difference falls within
the mode window of the histogram, red otherwise), and below the image the histogram of
horizontal differences with the highest bin and the mode marked.
"""

from __future__ import annotations

import cv2
import numpy as np

from exanav.pipeline.annotate import draw_label, label_scale
from exanav.pipeline.landmarks.features import Features
from exanav.pipeline.landmarks.histogram import MODE_RADIUS_PX
from exanav.pipeline.landmarks.replay import FrameCorrection

__all__ = ["draw_overlay"]

_FEATURE = (60, 140, 255)
_PREDICTED = (255, 220, 0)
_INLIER = (40, 220, 40)
_OUTLIER = (230, 40, 40)
_TEXT = (255, 255, 255)


def draw_overlay(
    frame: np.ndarray,
    correction: FrameCorrection | None,
    features: Features | None,
    *,
    status: str = "",
    histogram_height: int = 80,
) -> np.ndarray:
    """Draw the figure 5.2 view.

    Parameters
    ----------
    frame : ndarray of shape (H, W, 3), uint8
        The RGB camera frame.
    correction : FrameCorrection or None
        This frame's pairing and vote (None: only the frame and features).
    features : Features or None
        The features detected in ``frame``.
    status : str
        Text for the top-left corner (e.g. ``"ok  seg 1  d 2.35/7.03 m"``).
    histogram_height : int
        Height of the histogram strip under the image [px] (>= 20).

    Returns
    -------
    ndarray of shape (H + histogram_height, W, 3), uint8
        RGB image.

    Raises
    ------
    ValueError
        If ``frame`` is not (H, W, 3) uint8 or ``histogram_height`` < 20.
    """
    frame = np.asarray(frame)
    if frame.ndim != 3 or frame.shape[2] != 3 or frame.dtype != np.uint8:
        raise ValueError(f"frame shape={frame.shape} dtype={frame.dtype} must be (H, W, 3) uint8")
    if histogram_height < 20:
        raise ValueError(f"histogram_height={histogram_height} must be >= 20")
    h, w = frame.shape[:2]
    out = np.zeros((h + histogram_height, w, 3), np.uint8)
    out[:h] = frame
    img = out[:h]
    if features is not None:
        for c, r in features.xy:
            cv2.circle(img, (round(float(c)), round(float(r))), 3, _FEATURE, 1, cv2.LINE_AA)
    if correction is not None:
        hist = correction.histogram
        centre = hist.centres[hist.peak_bin] if hist.peak_bin >= 0 else None
        for c, r in correction.predicted:
            cv2.drawMarker(
                img, (round(float(c)), round(float(r))), _PREDICTED, cv2.MARKER_CROSS, 7, 1
            )
        if features is not None:
            for (t, s), diff in zip(correction.pairs, correction.differences, strict=True):
                p = correction.predicted[t]
                q = features.xy[s]
                inlier = centre is not None and abs(diff - centre) < MODE_RADIUS_PX
                cv2.line(
                    img,
                    (round(float(p[0])), round(float(p[1]))),
                    (round(float(q[0])), round(float(q[1]))),
                    _INLIER if inlier else _OUTLIER,
                    1,
                    cv2.LINE_AA,
                )
        _draw_histogram(out[h:], correction)
    if status:
        draw_label(img, status, 2, 2, scale=label_scale(img.shape[1]), colour=_TEXT)
    return out


def _draw_histogram(strip: np.ndarray, correction: FrameCorrection) -> None:
    hist = correction.histogram
    sh, sw = strip.shape[:2]
    strip[:] = 30
    n_bins = hist.counts.shape[0]
    bar_w = sw / n_bins
    top = max(int(hist.counts.max()), 1)
    for i, count in enumerate(hist.counts):
        x0, x1 = int(i * bar_w) + 1, int((i + 1) * bar_w) - 1
        y0 = sh - 2 - int((sh - 16) * count / top)
        colour = _INLIER if i == hist.peak_bin else (170, 170, 170)
        if count:
            cv2.rectangle(strip, (x0, y0), (x1, sh - 2), colour, -1)
    cv2.line(strip, (sw // 2, 12), (sw // 2, sh - 1), (90, 90, 90), 1)
    if hist.mode is not None:
        span = n_bins * (hist.centres[1] - hist.centres[0])
        xm = round((hist.mode / span + 0.5) * sw)
        cv2.line(strip, (xm, 12), (xm, sh - 1), _PREDICTED, 1)
        text = f"mode {hist.mode:+.1f} px  n {hist.n}  conf {hist.confidence:.2f}"
    else:
        text = "no votes"
    cv2.putText(strip, text, (4, 10), cv2.FONT_HERSHEY_SIMPLEX, 0.35, _TEXT, 1, cv2.LINE_AA)
