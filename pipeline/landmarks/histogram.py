"""Histogram voting for the steering correction (thesis section 5.3.5).

The horizontal differences ``p_x - u_x`` [px] between predicted map landmarks and their
matched current features vote into a histogram of 31 bins of 20 px (covering
[-310, 310) px, bin 15 centred on 0). The mode is the mean of all differences closer
than 30 px to the centre of the highest bin. The histogram also tells how much to trust
the mode (section 5.3.5, last paragraph; section 6.10.3): a clear peak means a
consistent set of correspondences, a flat histogram means mostly wrong ones.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["HistogramVote", "vote"]

N_BINS = 31
BIN_WIDTH_PX = 20.0
MODE_RADIUS_PX = 30.0


@dataclass(frozen=True)
class HistogramVote:
    """The histogram of horizontal differences and its mode.

    Attributes
    ----------
    counts : ndarray of shape (31,), float64
        Votes per bin (the sum of the votes' weights; a count with unit votes); bin
        ``i`` covers ``[-310 + 20 i, -290 + 20 i)`` px.
    centres : ndarray of shape (31,), float64
        Bin centres [px], -300 .. 300.
    n : int
        Differences that fell inside the histogram's range (each counted once).
    peak_bin : int
        Index of the highest bin (ties: the one closest to 0 px, then the lower index);
        -1 when ``n == 0``.
    peak : float
        Votes in the highest bin.
    second : float
        Votes in the highest bin that is not the peak bin or one of its two neighbours
        (a mode near a bin edge splits its votes over two bins; that is not a rival).
    support : float
        Votes within 30 px of the peak bin's centre (those averaged into the mode).
    mode : float or None
        The (weighted) mode [px]; None when ``n == 0``.
    """

    counts: np.ndarray
    centres: np.ndarray
    n: int
    peak_bin: int
    peak: float
    second: float
    support: float
    mode: float | None

    @property
    def confidence(self) -> float:
        """``(peak - second) / peak`` in [0, 1]: 1 for one clean peak, 0 when flat."""
        if self.peak <= 0:
            return 0.0
        return float(self.peak - self.second) / float(self.peak)

    def locked(
        self, min_support: float = 5, margin: float = 2, min_confidence: float = 0.0
    ) -> bool:
        """Return True when the mode can steer.

        That is ``support >= min_support``, ``peak > second + margin`` and
        ``confidence >= min_confidence``.

        ``margin = 2`` is the thesis's ``e`` (section 6.10.3, below 1 % false positives),
        made for a few unit votes. With k-NN candidates voting, every bin has a floor of
        wrong candidates whose noise alone exceeds 2 votes, so the peak must also stand
        out relative to its rival (``min_confidence``, 0: the thesis's rule).
        """
        return (
            self.mode is not None
            and self.support >= min_support
            and (self.peak > self.second + margin)
            and self.confidence >= min_confidence
        )

    def as_dict(self) -> dict:
        """JSON-ready fields (counts as a list)."""
        return {
            "counts": self.counts.tolist(),
            "n": self.n,
            "peak_bin": self.peak_bin,
            "peak": self.peak,
            "second": self.second,
            "support": self.support,
            "mode_px": self.mode,
            "confidence": self.confidence,
        }


def vote(
    differences: np.ndarray,
    *,
    weights: np.ndarray | None = None,
    refine: np.ndarray | None = None,
    n_bins: int = N_BINS,
    bin_width: float = BIN_WIDTH_PX,
    radius: float = MODE_RADIUS_PX,
) -> HistogramVote:
    """Vote horizontal differences into the histogram of section 5.3.5 and take its mode.

    Parameters
    ----------
    differences : ndarray of shape (M,)
        ``p_x - u_x`` [px] per correspondence (predicted minus observed column).
    weights : ndarray of shape (M,) or None
        Each difference's vote (> 0; None: 1 each, the thesis). Bins sum the weights and
        the mode is the weighted mean.
    refine : ndarray of shape (M,), bool, or None
        Differences that measure the mode (the estimator's matches): when any of them lie
        within ``radius`` of the highest bin's centre, the mode is their plain mean, so
        the candidates choose the bin but do not blur its value (wrong candidates inside
        the window pull the weighted mean towards the bin's centre). None: every vote.
    n_bins : int
        Odd number of bins (31).
    bin_width : float
        Bin width [px] (20).
    radius : float
        Differences closer than this to the highest bin's centre are averaged (30 px).

    Returns
    -------
    HistogramVote

    Raises
    ------
    ValueError
        On a non-1-D input, non-finite values, an even ``n_bins``, non-positive widths
        or weights that are not one positive number per difference.

    Notes
    -----
    Differences outside ``[-n_bins * bin_width / 2, n_bins * bin_width / 2)`` do not
    vote. The closeness test is strict (``|d - centre| < radius``).

    References
    ----------
    De Cristóforis (2013), section 5.3.5.
    """
    d = np.asarray(differences, dtype=np.float64)
    if d.ndim != 1:
        raise ValueError(f"differences shape={d.shape} must be 1-D (M,)")
    if not np.all(np.isfinite(d)):
        raise ValueError("differences contain NaN or inf; drop unmatched landmarks first")
    if weights is None:
        w = np.ones(d.shape)
    else:
        w = np.asarray(weights, dtype=np.float64)
        if w.shape != d.shape or not np.all(np.isfinite(w)) or np.any(w <= 0):
            raise ValueError(
                f"weights shape={w.shape} must be {d.shape}, one finite weight > 0 per "
                "difference"
            )
    if refine is not None:
        refine = np.asarray(refine, dtype=bool)
        if refine.shape != d.shape:
            raise ValueError(f"refine shape={refine.shape} must be {d.shape}, one flag each")
    if n_bins < 1 or n_bins % 2 == 0:
        raise ValueError(f"n_bins={n_bins} must be a positive odd number (31)")
    if not bin_width > 0 or not radius > 0:
        raise ValueError(f"bin_width={bin_width} and radius={radius} must be > 0")
    half = n_bins * bin_width / 2.0
    centres = (np.arange(n_bins) - n_bins // 2) * bin_width
    within = (d >= -half) & (d < half)
    inside, w = d[within], w[within]
    precise = None if refine is None else refine[within]
    idx = np.floor((inside + half) / bin_width).astype(np.int64)
    # bincount sums each bin in input order: the same sums on every run
    counts = np.bincount(np.clip(idx, 0, n_bins - 1), weights=w, minlength=n_bins)
    n = int(inside.size)
    if n == 0:
        return HistogramVote(counts, centres, 0, -1, 0, 0, 0, None)
    best = counts.max()
    candidates = np.flatnonzero(counts == best)
    peak_bin = int(candidates[np.argmin(np.abs(centres[candidates]))])
    rivals = counts.copy()
    rivals[max(peak_bin - 1, 0) : peak_bin + 2] = 0
    near = np.abs(inside - centres[peak_bin]) < radius
    if precise is not None and np.any(near & precise):
        mode = float(inside[near & precise].mean())
    else:
        mode = float(np.sum(inside[near] * w[near]) / np.sum(w[near]))
    return HistogramVote(
        counts=counts,
        centres=centres,
        n=n,
        peak_bin=peak_bin,
        peak=float(best),
        second=float(rivals.max()),
        support=float(w[near].sum()),
        mode=mode,
    )
