"""The demo's pictures, drawn with OpenCV: the trajectory plot and strips of overlays.

:func:`trajectory_plot` draws trajectories in world metres over the world's ground map
(washed out), with a metre grid, tick labels, axis titles and a legend. Lines that run on
top of each other stay visible by style: the first lines are drawn wide and the later ones
narrower on top, and a dashed line lets the one under it show through its gaps.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import cv2
import numpy as np

__all__ = ["Marker", "PlotLine", "image_strip", "trajectory_plot"]

_FONT = cv2.FONT_HERSHEY_SIMPLEX
_INK = (30, 30, 30)
_GRID = (205, 205, 205)


@dataclass(frozen=True)
class PlotLine:
    """One trajectory of the plot.

    Attributes
    ----------
    label : str
        Legend text.
    xy : ndarray of shape (N, 2)
        World points [m].
    colour : tuple of 3 int
        RGB.
    width_px : int
        Line width [px].
    dash_px : int
        Dash and gap length [px] (0: solid).
    """

    label: str
    xy: np.ndarray
    colour: tuple[int, int, int]
    width_px: int = 2
    dash_px: int = 0


@dataclass(frozen=True)
class Marker:
    """A labelled point of the plot (a start, a loop's end).

    Attributes
    ----------
    label : str
        Legend text ("" for none: a marker of a style already in the legend).
    x, y : float
        World position [m].
    colour : tuple of 3 int
        RGB.
    shape : int
        An OpenCV marker type (``cv2.MARKER_*``).
    """

    label: str
    x: float
    y: float
    colour: tuple[int, int, int]
    shape: int = cv2.MARKER_CROSS


class _Frame:
    """World metres to canvas pixels: x to the right, y up."""

    def __init__(self, box: tuple[float, float, float, float], scale: float,
                 left: int, top: int) -> None:
        self.x0, self.y0, self.x1, self.y1 = box
        self.scale, self.left, self.top = scale, left, top

    def px(self, xy: np.ndarray) -> np.ndarray:
        xy = np.asarray(xy, np.float64).reshape(-1, 2)
        col = self.left + (xy[:, 0] - self.x0) * self.scale
        row = self.top + (self.y1 - xy[:, 1]) * self.scale
        return np.stack([col, row], axis=1)

    @property
    def size(self) -> tuple[int, int]:
        """Plot area (width, height) [px]."""
        return (round((self.x1 - self.x0) * self.scale), round((self.y1 - self.y0) * self.scale))


def _tick_step(span_m: float, target: int = 8) -> float:
    """Return a 1-2-5 step that gives about ``target`` ticks over ``span_m``."""
    raw = span_m / target
    base = 10.0 ** math.floor(math.log10(raw))
    return next(m * base for m in (1, 2, 5, 10) if m * base >= raw)


def _background(canvas: np.ndarray, frame: _Frame, ground: object | None) -> None:
    """Paint the ground map under the plot area, washed out towards white."""
    w, h = frame.size
    if ground is None or w < 2 or h < 2:
        return
    color = np.asarray(ground.color)
    res = float(ground.res_m)
    ox, oy = (float(v) for v in ground.origin_xy)
    # ground rows grow with y (south up in the array); the canvas is north-up
    c0 = int(np.clip((frame.x0 - ox) / res, 0, color.shape[1] - 1))
    c1 = int(np.clip((frame.x1 - ox) / res, c0 + 1, color.shape[1]))
    r0 = int(np.clip((frame.y0 - oy) / res, 0, color.shape[0] - 1))
    r1 = int(np.clip((frame.y1 - oy) / res, r0 + 1, color.shape[0]))
    patch = np.ascontiguousarray(color[r0:r1, c0:c1][::-1])
    patch = cv2.resize(patch, (w, h), interpolation=cv2.INTER_AREA)
    washed = 255 - (255 - patch.astype(np.float32)) * 0.35
    canvas[frame.top:frame.top + h, frame.left:frame.left + w] = washed.astype(np.uint8)


def _axes(canvas: np.ndarray, frame: _Frame) -> None:
    """Grid lines every tick, tick labels in metres, axis titles and the plot's border."""
    w, h = frame.size
    step = _tick_step(max(frame.x1 - frame.x0, frame.y1 - frame.y0))
    for axis in (0, 1):
        lo, hi = (frame.x0, frame.x1) if axis == 0 else (frame.y0, frame.y1)
        for k in range(math.ceil(lo / step), math.floor(hi / step) + 1):
            v = k * step
            text = f"{v:g}"
            if axis == 0:
                c = int(np.rint(frame.px(np.array([v, frame.y0]))[0, 0]))
                cv2.line(canvas, (c, frame.top), (c, frame.top + h), _GRID, 1)
                size = cv2.getTextSize(text, _FONT, 0.45, 1)[0]
                cv2.putText(canvas, text, (c - size[0] // 2, frame.top + h + 18), _FONT, 0.45,
                            _INK, 1, cv2.LINE_AA)
            else:
                r = int(np.rint(frame.px(np.array([frame.x0, v]))[0, 1]))
                cv2.line(canvas, (frame.left, r), (frame.left + w, r), _GRID, 1)
                size = cv2.getTextSize(text, _FONT, 0.45, 1)[0]
                cv2.putText(canvas, text, (frame.left - size[0] - 6, r + 5), _FONT, 0.45, _INK,
                            1, cv2.LINE_AA)
    cv2.rectangle(canvas, (frame.left, frame.top), (frame.left + w, frame.top + h), _INK, 1)
    cv2.putText(canvas, "x [m]", (frame.left + w // 2 - 20, frame.top + h + 40), _FONT, 0.55,
                _INK, 1, cv2.LINE_AA)
    label = np.full((24, 60, 3), 255, np.uint8)
    cv2.putText(label, "y [m]", (4, 17), _FONT, 0.55, _INK, 1, cv2.LINE_AA)
    label = np.ascontiguousarray(np.rot90(label))
    r = frame.top + h // 2 - label.shape[0] // 2
    if r >= 0 and r + label.shape[0] <= canvas.shape[0]:
        canvas[r:r + label.shape[0], 4:4 + label.shape[1]] = label


def _polyline(canvas: np.ndarray, pts: np.ndarray, colour: tuple[int, int, int], width: int,
              dash: int) -> None:
    """Draw ``pts`` [px] solid, or dashed with dashes and gaps of ``dash`` px of arc length."""
    if len(pts) < 2:
        return
    if dash <= 0:
        cv2.polylines(canvas, [np.round(pts * 16).astype(np.int32)], False, colour, width,
                      cv2.LINE_AA, shift=4)
        return
    seg = np.diff(pts, axis=0)
    s = np.concatenate([[0.0], np.cumsum(np.hypot(seg[:, 0], seg[:, 1]))])
    for start in np.arange(0.0, s[-1], 2 * dash):
        ts = np.linspace(start, min(start + dash, s[-1]), 6)
        piece = np.stack([np.interp(ts, s, pts[:, 0]), np.interp(ts, s, pts[:, 1])], axis=1)
        cv2.polylines(canvas, [np.round(piece * 16).astype(np.int32)], False, colour, width,
                      cv2.LINE_AA, shift=4)


def _legend(canvas: np.ndarray, frame: _Frame, lines: Sequence[PlotLine],
            markers: Sequence[Marker], occupied: np.ndarray) -> None:
    """Draw the legend in the plot corner that covers the fewest trajectory points."""
    entries = [("line", ln) for ln in lines] + [("marker", m) for m in markers if m.label]
    width = 60 + max(cv2.getTextSize(e.label, _FONT, 0.5, 1)[0][0] for _, e in entries)
    height = 12 + 24 * len(entries)
    w, h = frame.size
    corners = [(frame.left + w - width - 10, frame.top + 10), (frame.left + 10, frame.top + 10),
               (frame.left + w - width - 10, frame.top + h - height - 10),
               (frame.left + 10, frame.top + h - height - 10)]

    def covered(corner: tuple[int, int]) -> int:
        c, r = corner
        inside = ((occupied[:, 0] >= c) & (occupied[:, 0] <= c + width)
                  & (occupied[:, 1] >= r) & (occupied[:, 1] <= r + height))
        return int(inside.sum())

    c, r = min(corners, key=covered)
    cv2.rectangle(canvas, (c, r), (c + width, r + height), (255, 255, 255), -1)
    cv2.rectangle(canvas, (c, r), (c + width, r + height), _INK, 1)
    for k, (kind, e) in enumerate(entries):
        y = r + 18 + 24 * k
        if kind == "line":
            sample = np.array([[c + 8.0, y - 4.0], [c + 48.0, y - 4.0]])
            _polyline(canvas, sample, e.colour, e.width_px, min(e.dash_px, 8))
        else:
            cv2.drawMarker(canvas, (c + 28, y - 4), e.colour, e.shape, 14, 2, cv2.LINE_AA)
        cv2.putText(canvas, e.label, (c + 56, y + 1), _FONT, 0.5, _INK, 1, cv2.LINE_AA)


def trajectory_plot(lines: Sequence[PlotLine], markers: Sequence[Marker] = (), *,
                    ground: object | None = None, title: str = "", width_px: int = 1000,
                    margin_m: float = 2.0) -> np.ndarray:
    """Draw trajectories in world metres.

    Parameters
    ----------
    lines : sequence of PlotLine
        Drawn in order (the first at the bottom) and listed in the legend in that order.
    markers : sequence of Marker
        Drawn on top of the lines.
    ground : exanav.robot.sim.world ground map, optional
        Anything with ``color`` (an (H, W, 3) uint8 image whose row r is at
        ``origin_xy[1] + r res_m``), ``origin_xy`` and ``res_m``; painted washed out under
        the plot.
    title : str
        Text above the plot.
    width_px : int
        Canvas width [px] (>= 300).
    margin_m : float
        World margin around the points [m].

    Returns
    -------
    ndarray of shape (H, width_px, 3), uint8 RGB
    """
    if width_px < 300:
        raise ValueError(f"width_px={width_px} must be >= 300")
    points = [np.asarray(ln.xy, np.float64).reshape(-1, 2) for ln in lines]
    points += [np.array([[m.x, m.y]]) for m in markers]
    allxy = np.concatenate([p for p in points if len(p)] or [np.zeros((1, 2))])
    if not np.all(np.isfinite(allxy)):
        raise ValueError("trajectory points must be finite")
    lo, hi = allxy.min(axis=0) - margin_m, allxy.max(axis=0) + margin_m
    left, top, right, bottom = 70, 40 if title else 16, 20, 56
    scale = (width_px - left - right) / max(hi[0] - lo[0], 1e-6)
    frame = _Frame((lo[0], lo[1], hi[0], hi[1]), scale, left, top)
    h = frame.size[1]
    canvas = np.full((top + h + bottom, width_px, 3), 255, np.uint8)
    _background(canvas, frame, ground)
    _axes(canvas, frame)
    for ln, xy in zip(lines, points, strict=False):
        _polyline(canvas, frame.px(xy), ln.colour, ln.width_px, ln.dash_px)
    for m in markers:
        c, r = np.rint(frame.px(np.array([m.x, m.y]))[0]).astype(int)
        cv2.drawMarker(canvas, (int(c), int(r)), m.colour, m.shape, 14, 2, cv2.LINE_AA)
    _legend(canvas, frame, lines, markers, frame.px(allxy))
    if title:
        cv2.putText(canvas, title, (left, 26), _FONT, 0.6, _INK, 1, cv2.LINE_AA)
    return canvas


def image_strip(images: Sequence[np.ndarray], gap_px: int = 6) -> np.ndarray:
    """Put RGB images side by side on white, tops aligned, ``gap_px`` apart.

    Returns
    -------
    ndarray of shape (max H, sum W + gaps, 3), uint8
    """
    if not images:
        raise ValueError("image_strip needs at least one image")
    height = max(im.shape[0] for im in images)
    width = sum(im.shape[1] for im in images) + gap_px * (len(images) - 1)
    out = np.full((height, width, 3), 255, np.uint8)
    c = 0
    for im in images:
        out[:im.shape[0], c:c + im.shape[1]] = im
        c += im.shape[1] + gap_px
    return out
