"""What the live view shows of a step: the status fields, and a plain overlay.

:func:`status_fields` reads the fields the page lists (mode, primitive, segment,
distance, histogram confidence, link state, battery) from the navigator's ``info`` (a
hybrid navigator's running primitive under ``info["inner"]``) and from the plant; a
field that neither provides is ``"n/a"``. :func:`banner_overlay` is the view of modes
that draw no figure of their own (teaching): the frame under a one-line banner.
"""

from __future__ import annotations

import math
from typing import Any

import cv2
import numpy as np

from exanav.pipeline.runner import StepRecord

__all__ = ["FIELDS", "NA", "banner_overlay", "status_fields"]

#: The page's status rows, in order.
FIELDS = ("status", "command", "mode", "primitive", "segment", "distance", "confidence",
          "link", "battery")

#: Shown where neither the navigator nor the plant says anything.
NA = "n/a"

_BANNER_PX = 22  # banner height over a 240-row frame [px]


def _lookup(info: dict[str, Any], key: str) -> Any:
    """``info[key]``, else the hybrid navigator's running primitive's ``inner[key]``."""
    if key in info and info[key] is not None:
        return info[key]
    inner = info.get("inner")
    return inner.get(key) if isinstance(inner, dict) else None


def _number(value: Any) -> float | None:
    if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)):
        return None
    f = float(value)
    return f if math.isfinite(f) else None


def _distance(info: dict[str, Any]) -> str:
    done = _number(_lookup(info, "edge_distance_m"))
    total = _number(_lookup(info, "edge_length_m"))
    if done is None:
        done = _number(_lookup(info, "distance_m"))
        total = _number(_lookup(info, "segment_length_m"))
    if done is None:
        return NA
    return f"{done:.2f} m" if total is None else f"{done:.2f} / {total:.2f} m"


def _segment(info: dict[str, Any]) -> str:
    index = _number(_lookup(info, "segment"))
    # navigators count segments from 0; -1 means none open yet
    return NA if index is None or index < 0 else str(int(index) + 1)


def _confidence(info: dict[str, Any]) -> str:
    value = _number(_lookup(info, "confidence"))
    if value is None:
        hist = _lookup(info, "histogram")
        value = _number(hist.get("confidence")) if isinstance(hist, dict) else None
    if value is None:
        return NA
    locked = _lookup(info, "locked")
    return f"{value:.2f}" + ("" if locked is None else (" locked" if locked else " not locked"))


def _link(record: StepRecord, plant: Any) -> str:
    if record.output.status == "stale":
        return "stale: no frame or telemetry"
    errors = getattr(plant, "link_errors", None)
    if isinstance(errors, int) and not isinstance(errors, bool):
        return "ok" if errors == 0 else f"ok, {errors} errors so far"
    return NA


def _battery(plant: Any) -> str:
    telemetry = getattr(plant, "last_telemetry", None)
    volts = _number(getattr(telemetry, "battery_motor_v", None))
    return NA if volts is None else f"{volts:.2f} V"


def status_fields(record: StepRecord, plant: Any = None) -> dict[str, str]:
    """Return the page's status rows for ``record`` (every key of :data:`FIELDS`).

    Parameters
    ----------
    record : StepRecord
        The step to describe.
    plant : object, optional
        The run's plant: ``link_errors`` (a real robot's link) and
        ``last_telemetry.battery_motor_v`` are read when it has them.

    Returns
    -------
    dict of str to str
        Display text; ``"n/a"`` where nothing provides the field.
    """
    out, info = record.output, record.output.info or {}
    primitive = info.get("primitive")
    name = info.get("name")
    mode = _lookup(info, "mode")
    inner = info.get("inner")
    inner_mode = inner.get("mode") if isinstance(inner, dict) else None
    if inner_mode is not None and inner_mode != mode:  # a hybrid teach: its own, then the node's
        mode = inner_mode if mode is None else f"{mode}: {inner_mode}"
    return {
        "status": str(out.status),
        "command": f"v {out.command.v:+.2f} m/s  w {out.command.w:+.2f} rad/s",
        "mode": NA if mode is None else str(mode),
        "primitive": NA if primitive is None else f"{primitive} {name or ''}".strip(),
        "segment": _segment(info),
        "distance": _distance(info),
        "confidence": _confidence(info),
        "link": _link(record, plant),
        "battery": _battery(plant),
    }


def banner_overlay(record: StepRecord) -> np.ndarray:
    """Return the record's frame under a banner of its time, status, command and mode.

    Returns
    -------
    ndarray of shape (H + banner, W, 3), uint8
        RGB; a stale cycle (an empty frame) gives a grey 320x240 panel.
    """
    frame = record.frame
    if frame.ndim != 3 or frame.shape[0] == 0 or frame.shape[1] == 0:
        frame = np.full((240, 320, 3), 64, np.uint8)
    height, width = frame.shape[:2]
    banner = max(_BANNER_PX, height // 11)
    out = np.zeros((height + banner, width, 3), np.uint8)
    out[banner:] = frame
    fields = status_fields(record)
    text = f"{record.t:.1f} s  {fields['status']}  {fields['command']}"
    if fields["mode"] != NA:
        text += f"  {fields['mode']}"
    scale = banner / 40.0
    cv2.putText(out, text, (4, int(banner * 0.72)), cv2.FONT_HERSHEY_SIMPLEX, scale,
                (255, 255, 255), 1, cv2.LINE_AA)
    return out
