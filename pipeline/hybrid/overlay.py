"""The hybrid navigator's live view: the running primitive's own figure plus a banner.

On an edge the path follower's figure 4.5 overlay (path contour, middle points, command);
at a node the landmark replayer's figure 5.2 view (matched landmarks and the histogram of
horizontal differences). A banner on top says which primitive runs (``EDGE east-loop
41.2/65.7 m``, ``NODE plaza seg 2``), the loop, and the hand-over of that frame.
"""

from __future__ import annotations

from typing import Any

import cv2
import numpy as np

__all__ = ["draw_hybrid_overlay"]

_EDGE = (40, 170, 230)
_NODE = (230, 150, 40)


def _banner(image: np.ndarray, text: str, colour: tuple[int, int, int],
            note: str = "") -> np.ndarray:
    h = 22 if not note else 40
    top = np.zeros((h, image.shape[1], 3), np.uint8)
    top[:] = colour
    cv2.putText(top, text, (6, 16), cv2.FONT_HERSHEY_SIMPLEX, 0.45, (0, 0, 0), 1, cv2.LINE_AA)
    if note:
        cv2.putText(top, note, (6, 34), cv2.FONT_HERSHEY_SIMPLEX, 0.42, (0, 0, 0), 1,
                    cv2.LINE_AA)
    return np.vstack([top, image])


def draw_hybrid_overlay(frame: np.ndarray, navigator: Any, output: Any) -> np.ndarray:
    """Draw the view of one hybrid step.

    Parameters
    ----------
    frame : ndarray of shape (H, W, 3), uint8
        The RGB frame the navigator saw.
    navigator : HybridNavigator
        Its current primitive's navigator is drawn (the replayer's last correction, or the
        path navigator's last result).
    output : NavigatorOutput
        The hybrid step's output (its ``info`` names the primitive and hand-overs).

    Returns
    -------
    ndarray of shape (H', W, 3), uint8 RGB
        The primitive's figure with the banner on top.
    """
    from exanav.pipeline.landmarks.overlay import draw_overlay

    info = output.info
    kind = info.get("primitive")
    prim = navigator.current
    inner_nav = prim.navigator if prim is not None else None
    loop = f"loop {info.get('loop', 0) + 1}/{navigator.loops}"
    if kind == "edge":
        result = getattr(inner_nav, "last_result", None)
        body = result.overlay(frame) if result is not None else frame.copy()
        text = (f"EDGE {info.get('name')}  {info.get('edge_distance_m', 0.0):.1f}/"
                f"{info.get('edge_length_m', 0.0):.1f} m  {output.status}  {loop}")
        colour = _EDGE
    else:
        inner = info.get("inner", {})
        body = draw_overlay(frame, getattr(inner_nav, "last_correction", None),
                            getattr(inner_nav, "last_features", None),
                            status=f"{output.status} seg {inner.get('segment', 0)}")
        text = f"NODE {info.get('name', '')}  seg {inner.get('segment', 0)}  {loop}"
        colour = _NODE
    if output.status == "failed":
        colour = (230, 60, 60)
    note = info.get("failure") or (f"hand-over: {info['handover']}" if "handover" in info
                                   else "")
    return _banner(np.ascontiguousarray(body), text, colour, note)
