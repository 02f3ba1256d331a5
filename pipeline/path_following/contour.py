"""Path contour and middle points from the classified mask (thesis 4.7, 4.8).

The classified mask may hold several unconnected path patches. As the thesis found more
robust, the patch with the largest contour *perimeter* is kept; its filled contour is
opened (erosion then dilation) to cut off peninsulas, and the contour is extracted again.
Holes inside the chosen patch (a grass tuft, a puddle) are filled: the path is what the
outer contour encloses.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import cv2
import numpy as np

#: Rows with path pixels the perspective cut scans before it tests the widening.
WIDEN_MIN_ROWS = 3

__all__ = [
    "ContourResult",
    "cut_where_widening",
    "extract_path_contour",
    "middle_points",
    "middle_points_of_contour",
]


@dataclass(frozen=True)
class ContourResult:
    """The selected path region of one crop.

    Attributes
    ----------
    mask : ndarray of shape (H, W), uint8
        1 inside the final path contour (holes filled), else 0.
    contour : ndarray of shape (N, 2), int32
        The final contour as (col, row) points in crop coordinates; empty (0, 2) when no
        path was found.
    """

    mask: np.ndarray
    contour: np.ndarray

    @property
    def found(self) -> bool:
        """True when a path region was found."""
        return self.contour.shape[0] > 0


def _largest_contour(
    mask: np.ndarray, roi: tuple[int, int, int, int] | None = None
) -> np.ndarray | None:
    """Return the external contour of ``mask`` chosen as the path, or None.

    Without ``roi``: the contour with the largest perimeter (thesis 4.7). With ``roi``
    (``(r0, c0, r1, c1)``): the one whose filled region overlaps the ROI most, ties and
    no overlap at all falling back to the perimeter.
    """
    contours, _ = cv2.findContours(mask, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_NONE)
    return _choose(contours, mask, roi)


def _contour_and_region(
    patch: np.ndarray, roi: tuple[int, int, int, int] | None
) -> tuple[np.ndarray, np.ndarray] | None:
    """Return the chosen external contour of a 0/1 ``patch`` and its fill, or None.

    The fill is ``patch`` itself (not a copy) when it is one component without holes:
    the fill of such a component's contour is the component. The tree's top-level
    contours are the external ones, in the same order.
    """
    contours, hierarchy = cv2.findContours(patch, cv2.RETR_TREE, cv2.CHAIN_APPROX_NONE)
    if len(contours) <= 1:
        return (contours[0], patch) if contours else None
    top = [c for c, link in zip(contours, hierarchy[0], strict=True) if link[3] < 0]
    chosen = _choose(top, patch, roi)
    return None if chosen is None else (chosen, _fill(patch.shape, chosen))


def _choose(
    contours: Sequence[np.ndarray], mask: np.ndarray, roi: tuple[int, int, int, int] | None
) -> np.ndarray | None:
    """Return the contour chosen as the path among the external ``contours`` of ``mask``."""
    if not contours:
        return None
    if roi is not None and len(contours) > 1:
        r0, c0, r1, c1 = roi
        meets = []
        if r1 > r0 and c1 > c0:
            for i, c in enumerate(contours):
                x, y, bw, bh = cv2.boundingRect(c)
                if x < c1 and y < r1 and x + bw > c0 and y + bh > r0:
                    meets.append(i)
        if len(meets) == 1 and mask[max(r0, 0) : r1, max(c0, 0) : c1].any():
            # A foreground pixel in the ROI lies in the fill of an external contour whose
            # box meets the ROI: with only one such contour, it overlaps most (no tie).
            return contours[meets[0]]
        overlaps = [0] * len(contours)
        # Each filled contour is drawn only into an ROI-sized canvas (OpenCV clips the
        # fill, which at the canvas edge can differ from the full-size fill by a pixel),
        # and only when its bounding box meets the ROI: far cheaper than a full frame.
        canvas = np.zeros((max(r1 - r0, 0), max(c1 - c0, 0)), dtype=np.uint8)
        for i in meets:
            c = contours[i]
            canvas[:] = 0
            cv2.drawContours(canvas, [c], -1, 1, thickness=cv2.FILLED, offset=(-c0, -r0))
            overlaps[i] = int(np.count_nonzero(canvas))
        if max(overlaps) > 0:
            best = max(overlaps)
            tied = [i for i, o in enumerate(overlaps) if o == best]
            return max((contours[i] for i in tied), key=lambda c: cv2.arcLength(c, True))
    # Ties break on the first contour OpenCV returns (deterministic for a given mask).
    perimeters = [cv2.arcLength(c, True) for c in contours]
    return contours[int(np.argmax(perimeters))]


def _is_01_uint8(r: np.ndarray) -> bool:
    """Return True for a non-empty uint8 array of only 0 and 1 (what the fills give)."""
    return r.dtype == np.uint8 and r.size > 0 and int(r.max()) <= 1


def _fill(shape: tuple[int, int], contour: np.ndarray) -> np.ndarray:
    out = np.zeros(shape, dtype=np.uint8)
    cv2.drawContours(out, [contour], -1, 1, thickness=cv2.FILLED)
    return out


def extract_path_contour(
    mask: np.ndarray,
    opening_ksize: int = 7,
    *,
    roi: tuple[int, int, int, int] | None = None,
    widen: float | None = None,
) -> ContourResult:
    """Select the path patch with the largest contour, open it, and contour it again.

    Parameters
    ----------
    mask : ndarray of shape (H, W), uint8 or bool
        Classified mask of the crop: non-zero = path.
    opening_ksize : int
        Side [px] of the square structuring element of the opening; 0 disables it.
    roi : tuple of 4 int, optional
        ``(r0, c0, r1, c1)`` in mask coordinates: choose the patch overlapping the ROI
        most instead of the largest perimeter (a shadow or the lawn beside the path can
        outgrow the path's patch; the thesis found the perimeter more robust on its data).
    widen : float, optional
        Perspective prior: a path narrows towards the horizon, so going up
        from the bottom row, the region is cut at the first row whose width exceeds
        ``widen`` times the narrowest row below it (see :func:`cut_where_widening`).
        None (the thesis) keeps the whole region.

    Returns
    -------
    ContourResult
        The filled final region and its contour.
    """
    m = np.asarray(mask)
    if m.ndim != 2:
        raise ValueError(f"mask has shape {m.shape}; pass one (H, W) mask")
    if opening_ksize < 0:
        raise ValueError(f"opening_ksize={opening_ksize} must be >= 0 (0 = no opening)")
    # findContours reads any non-zero uint8 as foreground: convert only other dtypes.
    m = np.ascontiguousarray(m) if m.dtype == np.uint8 else (m != 0).astype(np.uint8)
    first = _largest_contour(m, roi)
    if first is None:
        return _nothing(m)
    patch = _fill(m.shape, first)
    if opening_ksize > 1:
        kernel = np.ones((opening_ksize, opening_ksize), dtype=np.uint8)
        patch = cv2.morphologyEx(patch, cv2.MORPH_OPEN, kernel)
    chosen = _contour_and_region(patch, roi)
    if chosen is None:
        return _nothing(m)
    final, region = chosen
    if widen is not None:
        _check_widen(widen)
        cut = _cut_from_widths(_row_widths01(region), widen, WIDEN_MIN_ROWS)
        if cut > 0:
            region[:cut] = 0
            chosen = _contour_and_region(region, roi)
            if chosen is None:
                return _nothing(m)
            final, region = chosen
    return ContourResult(region, final.reshape(-1, 2).astype(np.int32))


def _nothing(mask: np.ndarray) -> ContourResult:
    """Return the result of a mask without a path region."""
    return ContourResult(np.zeros_like(mask), np.zeros((0, 2), dtype=np.int32))


def _check_widen(widen: float) -> None:
    if not widen > 1.0:
        raise ValueError(f"widen={widen} must be > 1 (a factor on the narrowest row below)")


def cut_where_widening(
    region: np.ndarray, widen: float, *, min_rows: int = WIDEN_MIN_ROWS
) -> int:
    """Return the first row to keep under the perspective prior (0: keep every row).

    Scanning up from the bottom, the width of each row (its path pixels) is compared with
    the narrowest row seen below it; the first row wider than ``widen`` times that
    minimum, after at least ``min_rows`` rows with path pixels, starts what is cut (that
    row and every row above it). The scan stops at the region's top (its first empty
    row). A path seen from the ground narrows with distance; a
    tree band or a verge that the classification joins to it above a neck widens again.

    Parameters
    ----------
    region : ndarray of shape (H, W)
        Non-zero = path.
    widen : float
        Allowed widening factor (> 1).
    min_rows : int
        Rows with path pixels scanned before the test starts.

    Returns
    -------
    int
        Index of the first row kept (rows above it are cut); 0 when nothing is cut.
    """
    _check_widen(widen)
    if min_rows < 1:
        raise ValueError(f"min_rows={min_rows} must be >= 1")
    r = np.asarray(region)
    widths = _row_widths01(r) if r.ndim == 2 and _is_01_uint8(r) else np.count_nonzero(r, axis=1)
    return _cut_from_widths(widths, widen, min_rows)


def _row_widths01(region: np.ndarray) -> np.ndarray:
    """Return the path pixels of each row of a 0/1 uint8 region (int64)."""
    h, w = region.shape
    if w % 8 == 0 and w <= 8 * 255 and region.flags.c_contiguous:
        # Eight pixels per 64-bit word: the words' sum keeps each byte lane below 256,
        # so the row's count is the sum of its lanes.
        lanes = region.view(np.uint64).sum(axis=1, dtype=np.uint64)
        return lanes.view(np.uint8).reshape(h, 8).sum(axis=1, dtype=np.int64)
    # (Not cv2.reduce: in a frame loop it can wait ~1 ms for OpenCV's idle thread pool,
    # measured on the 2-core CI-class VM.)
    return region.sum(axis=1, dtype=np.int64)


def _cut_from_widths(widths: np.ndarray, widen: float, min_rows: int) -> int:
    """:func:`cut_where_widening` of a region with these row widths (top row first)."""
    up = widths[::-1]  # bottom first
    n = up.shape[0]
    # First indices by argmax on bools (no index arrays made): the first filled row, the
    # first gap above it (the region's rows end there), the first row too wide.
    filled = up > 0
    start = int(np.argmax(filled))
    if not filled[start]:
        return 0
    run = up[start:]
    gap = run == 0
    end = int(np.argmax(gap))
    run = run[:end] if gap[end] else run
    if run.shape[0] <= min_rows:
        return 0
    narrowest = np.minimum.accumulate(run)
    # Row i (i >= min_rows, i.e. after min_rows rows) against the narrowest of rows < i.
    wider = run[min_rows:] > widen * narrowest[min_rows - 1 : -1]
    first = int(np.argmax(wider))
    if wider[first]:
        return n - (start + first + min_rows)
    return 0  # (rows above a gap hold no path pixels of this region: nothing to cut)


def middle_points(region: np.ndarray) -> np.ndarray:
    """Return the middle point of every row of a path region (4.8).

    Parameters
    ----------
    region : ndarray of shape (H, W)
        Non-zero = path (the filled final contour).

    Returns
    -------
    ndarray of shape (n, 2), float64
        ``(row, x)`` for each row holding path pixels, top to bottom, where
        ``x = (leftmost + rightmost) / 2`` in column units (pixel centres).
    """
    r = np.asarray(region)
    if r.ndim != 2:
        raise ValueError(f"region has shape {r.shape}; pass one (H, W) mask")
    # A 0/1 uint8 region (what extract_path_contour gives) is read as bool without a copy.
    r = r.view(np.bool_) if _is_01_uint8(r) else r != 0
    rows = np.flatnonzero(r.any(axis=1))
    if rows.size == 0:
        return np.zeros((0, 2), dtype=np.float64)
    sub = r[rows]
    left = np.argmax(sub, axis=1)
    # The rightmost pixel is the first of the mirrored rows (a contiguous flip is cheaper
    # for argmax than a reversed view).
    mirrored = cv2.flip(sub.view(np.uint8), 1).view(np.bool_)
    right = sub.shape[1] - 1 - np.argmax(mirrored, axis=1)
    return np.column_stack([rows.astype(np.float64), 0.5 * (left + right)])


def middle_points_of_contour(contour: np.ndarray) -> np.ndarray:
    """Return :func:`middle_points` of the filled ``contour``, read from its points alone.

    The leftmost and rightmost pixels of every row of a filled external contour are
    points of the contour (it holds every boundary pixel: ``CHAIN_APPROX_NONE``), and
    every contour point lies in the fill, so the per-row extremes of the few hundred
    points give what a scan of the whole region gives (the follower's control stage).

    Parameters
    ----------
    contour : ndarray of shape (N, 2), integer
        ``(col, row)`` points, as in :attr:`ContourResult.contour` (N may be 0).

    Returns
    -------
    ndarray of shape (n, 2), float64
        ``(row, x)`` per row, top to bottom, as :func:`middle_points` of the fill.
    """
    pts = np.asarray(contour).reshape(-1, 2)
    if pts.shape[0] == 0:
        return np.zeros((0, 2), dtype=np.float64)
    span = int(pts[:, 0].max()) + 1
    # One sort of row * span + col orders the points by row, then column (int32 keys
    # when the points are int32 and the keys fit: they sort faster).
    if pts.dtype != np.int32 or (int(pts[:, 1].max()) + 1) * span >= 2**31:
        pts = pts.astype(np.int64)
    cols = pts[:, 0]
    key = np.sort(pts[:, 1] * pts.dtype.type(span) + cols)
    rows = key // span
    change = np.flatnonzero(rows[1:] != rows[:-1])
    first = np.concatenate(([0], change + 1))
    last = np.concatenate((change, [key.shape[0] - 1]))
    row = rows[first]
    out = np.empty((first.shape[0], 2))
    out[:, 0] = row
    out[:, 1] = 0.5 * ((key[first] - row * span) + (key[last] - row * span))
    return out
