"""Tables, CSV, PNG plots and a Markdown summary of a feature study (thesis 6.11).

- per-location outcome tables like Tables 6.1 (epipolar) and 6.2 (histogram voting);
- success rate vs number of features (Figure 6.18) and extraction time vs number of
  features (Figure 6.20), as PNG plots drawn with OpenCV/NumPy and as CSV;
- ``summary.md`` gathering all of it.

Every file is written atomically (:mod:`exanav.maps.atomic`).
"""

from __future__ import annotations

import csv
import io
import math
import os
from collections.abc import Sequence
from pathlib import Path

import cv2
import numpy as np

from exanav.maps.atomic import atomic_write_bytes, atomic_write_text
from exanav.pipeline.evaluation.heading import Outcome
from exanav.pipeline.evaluation.study import StudyResult

__all__ = [
    "format_location_table",
    "format_summary_table",
    "line_plot",
    "write_report",
]

ROMAN = ("I", "II", "III", "IV", "V", "VI", "VII", "VIII", "IX", "X")
SURF_NOTE = "SURF: n/a (patented, not built into the OpenCV pip wheels)"

# BGR colours for up to eight series (OpenCV draws BGR)
_COLOURS = (
    (180, 119, 31),
    (14, 127, 255),
    (44, 160, 44),
    (40, 39, 214),
    (189, 103, 148),
    (75, 86, 140),
    (194, 119, 227),
    (127, 127, 127),
)


def _place_name(p: int) -> str:
    return ROMAN[p] if p < len(ROMAN) else str(p + 1)


def _table_count(result: StudyResult, n_features: int | None) -> int:
    counts = result.config.counts
    if n_features is not None:
        if n_features not in counts:
            raise ValueError(f"n_features={n_features} was not evaluated; choose one of {counts}")
        return n_features
    return 1000 if 1000 in counts else max(counts)


def format_location_table(
    result: StudyResult,
    method: str,
    n_features: int | None = None,
    tolerance: str = "2deg",
) -> str:
    """Format a Markdown table of outcomes per location and scheme, as thesis Tables 6.1/6.2.

    Parameters
    ----------
    result : StudyResult
    method : str
        ``"histogram"`` (Table 6.2) or ``"epipolar"`` (Table 6.1).
    n_features : int or None
        The feature count (None: 1000 if evaluated, else the largest).
    tolerance : str
        ``"2deg"`` (the thesis), ``"35px"`` or ``"20px"``.

    Returns
    -------
    str
        Rows Location x Outcome, columns the schemes (and SURF as n/a), in percent.
    """
    tol = result.config.tolerances_px
    if tolerance not in tol:
        raise ValueError(f"tolerance={tolerance!r} is unknown; use one of {', '.join(tol)}")
    n = _table_count(result, n_features)
    schemes = list(result.config.features)
    places = sorted({p.place for p in result.places})
    header = ["Location", "Outcome", *schemes, "surf"]
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    for place in [*places, None]:
        counts = {
            s: result.outcome_counts(s, n, method, tol[tolerance], place=place) for s in schemes
        }
        for k, outcome in enumerate(Outcome):
            cells = []
            for s in schemes:
                total = sum(counts[s].values())
                cells.append(f"{100.0 * counts[s][outcome.value] / total:.1f}" if total else "-")
            label = ("Σ" if place is None else _place_name(place)) if k == 0 else ""
            lines.append(
                "| " + " | ".join([label, outcome.value.capitalize(), *cells, "n/a"]) + " |"
            )
    return "\n".join(lines)


def format_summary_table(result: StudyResult) -> str:
    """Format a Markdown table of every (scheme, method, count) summary row."""
    header = [
        "features",
        "method",
        "n",
        "keypoints",
        "correct 35px %",
        "incorrect 35px %",
        "failure %",
        "error 20px %",
        "error 35px %",
        "correct 2° %",
        "incorrect 2° %",
        "extract CPU ms",
    ]
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    for row in result.summary():
        lines.append(
            "| "
            + " | ".join(
                [
                    row["features"],
                    row["method"],
                    str(row["n_features"]),
                    f"{row['mean_keypoints']:.0f}",
                    f"{100 * row['correct']:.1f}",
                    f"{100 * row['incorrect']:.1f}",
                    f"{100 * row['failure']:.1f}",
                    f"{100 * row['error_rate_20px']:.1f}",
                    f"{100 * row['error_rate_35px']:.1f}",
                    f"{100 * row['correct_2deg']:.1f}",
                    f"{100 * row['incorrect_2deg']:.1f}",
                    f"{row['extract_ms']:.1f}",
                ]
            )
            + " |"
        )
    return "\n".join(lines)


def _nice_ticks(lo: float, hi: float, n: int = 5) -> np.ndarray:
    if not hi > lo:
        hi = lo + 1.0
    raw = (hi - lo) / n
    mag = 10 ** math.floor(math.log10(raw))
    step = min((s * mag for s in (1, 2, 2.5, 5, 10) if s * mag >= raw), default=10 * mag)
    return np.arange(math.floor(lo / step) * step, hi + 0.5 * step, step)


def line_plot(
    series: dict[str, tuple[Sequence[float], Sequence[float]]],
    *,
    title: str,
    xlabel: str,
    ylabel: str,
    size: tuple[int, int] = (800, 520),
    ylim: tuple[float, float] | None = None,
) -> np.ndarray:
    """Draw a line plot with axes, ticks and a legend using OpenCV only.

    Parameters
    ----------
    series : dict of name -> (x, y)
        Up to eight series; NaN points are skipped.
    title, xlabel, ylabel : str
    size : (width, height)
        Canvas size [px].
    ylim : (lo, hi) or None
        Y range (None: from the data).

    Returns
    -------
    ndarray of shape (height, width, 3), uint8 BGR
    """
    if not series:
        raise ValueError("series is empty; pass at least one name -> (x, y)")
    if len(series) > len(_COLOURS):
        raise ValueError(f"{len(series)} series; at most {len(_COLOURS)} can be told apart")
    width, height = size
    img = np.full((height, width, 3), 255, np.uint8)
    left, right, top, bottom = 70, 170, 40, 60
    xs = np.concatenate([np.asarray(x, float) for x, _ in series.values()])
    ys = np.concatenate([np.asarray(y, float) for _, y in series.values()])
    ys = ys[np.isfinite(ys)]
    x0, x1 = float(xs.min()), float(xs.max())
    if x1 <= x0:
        x1 = x0 + 1.0
    if ylim is None:
        y0, y1 = (float(ys.min()), float(ys.max())) if ys.size else (0.0, 1.0)
        y0 = min(y0, 0.0)
        if y1 <= y0:
            y1 = y0 + 1.0
        y1 += 0.05 * (y1 - y0)
    else:
        y0, y1 = ylim

    def px(x: float, y: float) -> tuple[int, int]:
        u = left + (x - x0) / (x1 - x0) * (width - left - right)
        v = height - bottom - (y - y0) / (y1 - y0) * (height - top - bottom)
        return round(u), round(v)

    font = cv2.FONT_HERSHEY_SIMPLEX
    black, grey = (0, 0, 0), (220, 220, 220)
    for ty in _nice_ticks(y0, y1):
        if y0 <= ty <= y1:
            u0, v = px(x0, ty)
            cv2.line(img, (u0, v), (width - right, v), grey, 1)
            cv2.putText(img, f"{ty:g}", (5, v + 4), font, 0.4, black, 1, cv2.LINE_AA)
    for tx in sorted({float(x) for x in xs}):
        u, v = px(tx, y0)
        cv2.line(img, (u, v), (u, v + 5), black, 1)
        cv2.putText(img, f"{tx:g}", (u - 12, v + 20), font, 0.4, black, 1, cv2.LINE_AA)
    cv2.rectangle(img, px(x0, y1), px(x1, y0), black, 1)
    cv2.putText(img, title, (left, 25), font, 0.6, black, 1, cv2.LINE_AA)
    cv2.putText(
        img,
        xlabel,
        (left + (width - left - right) // 2 - 60, height - 15),
        font,
        0.5,
        black,
        1,
        cv2.LINE_AA,
    )
    cv2.putText(img, ylabel, (5, top - 10), font, 0.45, black, 1, cv2.LINE_AA)
    for k, (name, (x, y)) in enumerate(series.items()):
        colour = _COLOURS[k]
        pts = [px(float(a), float(b)) for a, b in zip(x, y, strict=True) if math.isfinite(b)]
        if len(pts) > 1:
            cv2.polylines(img, [np.array(pts, np.int32)], False, colour, 2, cv2.LINE_AA)
        for p in pts:
            cv2.circle(img, p, 4, colour, -1, cv2.LINE_AA)
        ly = top + 20 + 22 * k
        cv2.line(img, (width - right + 10, ly), (width - right + 35, ly), colour, 2)
        cv2.putText(img, name, (width - right + 40, ly + 5), font, 0.45, black, 1, cv2.LINE_AA)
    return img


def _png(img: np.ndarray) -> bytes:
    ok, buf = cv2.imencode(".png", img)
    if not ok:  # pragma: no cover - OpenCV always encodes a uint8 BGR image
        raise RuntimeError("PNG encoding failed")
    return buf.tobytes()


def _csv(rows: list[dict[str, object]]) -> str:
    if not rows:
        return ""
    out = io.StringIO()
    # rows may differ in keys (a grid's rows carry "estimator"): the union, in order
    fields = list(dict.fromkeys(k for row in rows for k in row))
    writer = csv.DictWriter(out, fieldnames=fields, lineterminator="\n")
    writer.writeheader()
    writer.writerows(rows)
    return out.getvalue()


def write_report(result: StudyResult, directory: str | os.PathLike[str]) -> dict[str, Path]:
    """Write the study's CSV files, PNG plots and ``summary.md`` into ``directory``.

    Parameters
    ----------
    result : StudyResult
    directory : path
        Created if missing.

    Returns
    -------
    dict of str -> Path
        ``summary_csv``, ``pairs_csv``, ``locations_csv``, ``extraction_csv``,
        ``success_png``, ``extract_png``, ``summary_md``.
    """
    out = Path(directory)
    cfg = result.config
    tol = cfg.tolerances_px
    summary = result.summary()
    paths: dict[str, Path] = {}
    flat = [
        {k: v for k, v in row.items() if k != "lopo"}
        | ({"lopo_error_rate_35px": row["lopo"]["error_rate_35px"]} if "lopo" in row else {})
        for row in summary
    ]
    paths["summary_csv"] = atomic_write_text(out / "summary.csv", _csv(flat))

    pair_rows: list[dict[str, object]] = []
    for r in result.records:
        pair_rows.append(
            {
                "features": r.scheme,
                "n_features": r.n_features,
                "method": r.method,
                "estimator": r.estimator,
                "place": r.place + 1,
                "season_a": r.a + 1,
                "season_b": r.b + 1,
                "truth_px": r.truth_px,
                "shift_px": "" if math.isnan(r.shift_px) else f"{r.shift_px:.2f}",
                "matches": r.n_matches,
                "support": r.support,
                "second": r.second,
                **{f"outcome_{k}": r.outcome(v).value for k, v in tol.items()},
                "failure": r.failure or "",
            }
        )
    paths["pairs_csv"] = atomic_write_text(out / "pairs.csv", _csv(pair_rows))

    loc_rows: list[dict[str, object]] = []
    places = sorted({p.place for p in result.places})
    for s in cfg.features:
        for m in cfg.methods:
            for n in cfg.counts:
                for place in [*places, None]:
                    for name, t in tol.items():
                        c = result.outcome_counts(s, n, m, t, place=place)
                        total = sum(c.values())
                        if total:
                            loc_rows.append(
                                {
                                    "features": s,
                                    "method": m,
                                    "n_features": n,
                                    "location": "all" if place is None else place + 1,
                                    "tolerance": name,
                                    "pairs": total,
                                    **{k: v / total for k, v in c.items()},
                                }
                            )
    paths["locations_csv"] = atomic_write_text(out / "locations.csv", _csv(loc_rows))

    ext_rows = []
    for s in cfg.features:
        for n in cfg.counts:
            ms, kps = result.extraction(s, n)
            ext_rows.append(
                {"features": s, "n_features": n, "mean_keypoints": kps, "extract_ms": ms}
            )
    paths["extraction_csv"] = atomic_write_text(out / "extraction.csv", _csv(ext_rows))

    # Figure 6.18: success rate vs number of features, one panel per method
    panels = []
    for m in cfg.methods:
        series = {}
        for s in cfg.features:
            rows = [r for r in summary if r["features"] == s and r["method"] == m]
            series[s] = ([r["n_features"] for r in rows], [100 * r["correct"] for r in rows])
        panels.append(
            line_plot(
                series,
                title=f"{m}: correct within 35 px vs features per image",
                xlabel="features per image",
                ylabel="correct [%]",
                ylim=(0.0, 100.0),
            )
        )
    paths["success_png"] = atomic_write_bytes(
        out / "success_vs_features.png", _png(np.vstack(panels))
    )
    # Figure 6.20: extraction time vs number of features
    series = {
        s: (
            [r["n_features"] for r in ext_rows if r["features"] == s],
            [r["extract_ms"] for r in ext_rows if r["features"] == s],
        )
        for s in cfg.features
    }
    paths["extract_png"] = atomic_write_bytes(
        out / "extract_time_vs_features.png",
        _png(
            line_plot(
                series,
                title="extraction CPU time per image (1 thread) vs features per image",
                xlabel="features per image",
                ylabel="time [ms]",
            )
        ),
    )

    n_table = _table_count(result, None)
    margin = "none (no failure outcome)" if cfg.margin is None else cfg.margin
    parts = [
        f"# Feature evaluation: {result.dataset}",
        "",
        f"{cfg.pairs.capitalize()} pairs per (scheme, count, method): "
        f"{summary[0]['pairs'] if summary else 0}. "
        f"Correct within 20 px, 35 px (GRIEF papers) and 2 degrees (thesis, "
        f"{tol['2deg']:.0f} px at {cfg.px_per_degree:g} px/deg). Error rate = incorrect + "
        f"failure. Wall time {result.wall_s:.1f} s.",
        "",
        f"Settings: ratio {cfg.ratio}, cross-check {cfg.cross_check}, histogram n = "
        f"{cfg.bin_width} px, e = {margin}, vertical limit {cfg.vertical_limit_px}, "
        f"voting {cfg.voting} (k = {cfg.knn}, match weight {cfg.match_weight:g}"
        + (f", grid {[list(g) for g in cfg.grid]} chosen leave-one-place-out" if cfg.grid else "")
        + "), "
        f"detector thresholds {dict(cfg.thresholds) or 'default'}, STAR (max size, line "
        f"thresholds, non-max) {tuple(cfg.star)}, grey from {cfg.grey}. Epipolar intrinsics are "
        f"derived, not calibrated: "
        + (
            f"horizontal FOV {cfg.hfov_deg:g} deg."
            if cfg.hfov_deg is not None
            else f"f = {cfg.px_per_degree:g} * 180 / pi px, principal point at the centre."
        ),
        "",
        SURF_NOTE + ".",
        "",
        "## Summary",
        "",
        format_summary_table(result),
    ]
    for m in cfg.methods:
        table = "6.2" if m == "histogram" else "6.1"
        for t in ("2deg", "35px"):
            parts += [
                "",
                f"## {m} per location, {n_table} features, judged at {t} (as thesis Table {table})",
                "",
                format_location_table(result, m, n_table, t),
            ]
    parts += [
        "",
        "![success vs features](success_vs_features.png)",
        "",
        "![extraction time](extract_time_vs_features.png)",
        "",
    ]
    paths["summary_md"] = atomic_write_text(out / "summary.md", "\n".join(parts))
    return paths
