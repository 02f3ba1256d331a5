"""Scoring the path follower on photographs with hand-drawn path masks.

A dataset folder holds ``images/NAME.*`` with ``masks/NAME.png`` (single channel,
255 = path) and optionally ``unlabelled/`` images (overlays only), as in
``shared/data/paths-dev/``. Following that dataset's README, IoU is scored over the rows
from the first labelled row (the first row holding path in the mask) down, and the
steering sign a mask implies is the sign opposite to the mean of (row middle point -
width / 2) over its rows with path, when that mean exceeds 5 % of the width (REP-103:
w > 0 turns left); otherwise the mask implies no sign.
"""

from __future__ import annotations

import logging
from dataclasses import asdict, dataclass
from pathlib import Path

import cv2
import numpy as np

from maps.atomic import atomic_write_bytes, atomic_write_text
from pipeline.path_following.contour import middle_points
from pipeline.path_following.follower import PathFollower
from pipeline.progress import task

__all__ = [
    "EvalReport",
    "FrameScore",
    "evaluate_dataset",
    "find_frames",
    "implied_steering_sign",
    "labelled_iou",
]

_log = logging.getLogger(__name__)
_SUFFIXES = (".png", ".jpg", ".jpeg", ".bmp", ".ppm", ".tif", ".tiff", ".webp")
_RED = (255, 0, 0)


@dataclass(frozen=True)
class FrameScore:
    """The follower's result on one photograph.

    Attributes
    ----------
    frame : str
        File name.
    labelled : bool
        Whether a mask exists.
    iou : float or None
        IoU over the labelled rows (None without a mask).
    v, w : float
        Command [m/s], [rad/s] (REP-103).
    status : str
        Follower status.
    horizon_row : int
        Detected horizon row.
    expected_sign : int or None
        Sign of w the mask implies (0: not clearly off-centre; None: no mask).
    sign_ok : bool or None
        Whether ``sign(w)`` equals a non-zero ``expected_sign`` (None when there is none).
    width, height : int
        Frame size [px].
    """

    frame: str
    labelled: bool
    iou: float | None
    v: float
    w: float
    status: str
    horizon_row: int
    expected_sign: int | None
    sign_ok: bool | None
    width: int
    height: int


@dataclass(frozen=True)
class EvalReport:
    """Scores over a dataset.

    Attributes
    ----------
    mean_iou : float
        Mean IoU over the labelled frames (nan when there are none).
    sign_accuracy : float
        Fraction of the frames with a clear implied sign where w had that sign (nan when
        none has one).
    frames : list of FrameScore
        Every frame, labelled first, in name order.
    method : str
        Label of the configuration that was scored.
    """

    mean_iou: float
    sign_accuracy: float
    frames: list[FrameScore]
    method: str

    def to_json(self) -> dict:
        """Return the ``--json`` object: ``mean_iou``, ``sign_accuracy``, ``frames``."""
        return {
            "method": self.method,
            "mean_iou": _finite(self.mean_iou),
            "sign_accuracy": _finite(self.sign_accuracy),
            "frames": [asdict(f) for f in self.frames],
        }

    def table(self) -> str:
        """Return a Markdown table of the per-frame scores and the means."""
        lines = [
            "| frame | IoU | w [rad/s] | implied sign | sign ok | status | horizon |",
            "|---|---|---|---|---|---|---|",
        ]
        for f in self.frames:
            iou = "-" if f.iou is None else f"{f.iou:.3f}"
            exp = "-" if f.expected_sign is None else f"{f.expected_sign:+d}"
            ok = "-" if f.sign_ok is None else ("yes" if f.sign_ok else "**no**")
            lines.append(
                f"| {f.frame} | {iou} | {f.w:+.3f} | {exp} | {ok} | {f.status} | {f.horizon_row} |"
            )
        lines.append(f"| **mean** | **{self.mean_iou:.3f}** | | | {self.sign_accuracy:.2f} | | |")
        return "\n".join(lines)


def _finite(x: float) -> float | None:
    return None if not np.isfinite(x) else round(float(x), 6)


def labelled_iou(pred: np.ndarray, truth: np.ndarray) -> float:
    """IoU of two masks over the rows from the truth's first path row down.

    Parameters
    ----------
    pred, truth : ndarray of shape (H, W)
        Non-zero = path (truth: > 127).

    Returns
    -------
    float
        IoU in [0, 1]; 1.0 when both are empty over those rows, 0.0 for an empty truth
        and a non-empty prediction.
    """
    p = np.asarray(pred) != 0
    t = np.asarray(truth) > 127
    if p.shape != t.shape:
        raise ValueError(f"pred {p.shape} and truth {t.shape} must have the same shape")
    rows = np.flatnonzero(t.any(axis=1))
    r0 = int(rows[0]) if rows.size else 0
    p, t = p[r0:], t[r0:]
    union = np.logical_or(p, t).sum()
    return 1.0 if union == 0 else float(np.logical_and(p, t).sum() / union)


def implied_steering_sign(truth: np.ndarray, min_offset_frac: float = 0.05) -> int:
    """Return the REP-103 sign of w a path mask implies (0: not clearly off-centre).

    Parameters
    ----------
    truth : ndarray of shape (H, W)
        Path mask (> 127 = path).
    min_offset_frac : float
        The mean middle-point offset must exceed this fraction of the width.
    """
    t = np.asarray(truth) > 127
    mids = middle_points(t)
    if mids.shape[0] == 0:
        return 0
    offset = float(np.mean(mids[:, 1] - t.shape[1] / 2.0))
    if abs(offset) <= min_offset_frac * t.shape[1]:
        return 0
    return -1 if offset > 0 else 1


def _read_rgb(path: Path) -> np.ndarray:
    bgr = cv2.imdecode(np.fromfile(path, np.uint8), cv2.IMREAD_COLOR)
    if bgr is None:
        raise ValueError(f"{path}: not a readable image")
    return cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB)


def find_frames(root: str | Path) -> list[tuple[str, Path, Path | None]]:
    """List ``(name, image_path, mask_path or None)`` of a dataset folder (module notes).

    Raises
    ------
    FileNotFoundError
        If ``root`` has neither ``images/`` nor ``unlabelled/`` images.
    """
    base = Path(root)
    out: list[tuple[str, Path, Path | None]] = []
    for sub, labelled in (("images", True), ("unlabelled", False)):
        folder = base / sub
        if not folder.is_dir():
            continue
        for path in sorted(folder.iterdir()):
            if path.suffix.lower() not in _SUFFIXES:
                continue
            mask = base / "masks" / f"{path.stem}.png" if labelled else None
            if mask is not None and not mask.is_file():
                _log.warning("%s has no mask %s: overlay only", path.name, mask)
                mask = None
            out.append((path.name, path, mask))
    if not out:
        raise FileNotFoundError(
            f"{base}: no images/ or unlabelled/ images; expected images/NAME.* and "
            f"masks/NAME.png (255 = path)"
        )
    return out


def _write_png(path: Path, rgb: np.ndarray) -> None:
    ok, buf = cv2.imencode(".png", cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR))
    if not ok:
        raise OSError(f"could not encode {path}")
    atomic_write_bytes(path, buf.tobytes())


def _score_frame(
    follower: PathFollower, name: str, path: Path, mask_path: Path | None
) -> tuple[FrameScore, np.ndarray]:
    """Run the follower on one photograph; return its score and its overlay."""
    image = _read_rgb(path)
    follower.reset()  # unrelated photographs: no temporal state carries over
    result = follower.step(image)
    iou = expected = ok = None
    overlay = result.overlay() if mask_path is None else None
    if mask_path is not None:
        truth = cv2.imread(str(mask_path), cv2.IMREAD_GRAYSCALE)
        if truth is None or truth.shape != image.shape[:2]:
            raise ValueError(
                f"{mask_path}: mask must be a single-channel PNG of the image's size "
                f"{image.shape[1]}x{image.shape[0]}"
            )
        iou = labelled_iou(result.mask, truth)
        overlay = result.overlay(notes=[f"IoU {iou:.3f} (labelled rows)"])
        expected = implied_steering_sign(truth)
        ok = None if expected == 0 else bool(np.sign(result.w) == expected)
        contours, _ = cv2.findContours(
            (truth > 127).astype(np.uint8), cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_SIMPLE
        )
        cv2.drawContours(overlay, contours, -1, _RED, max(1, image.shape[1] // 320))
    score = FrameScore(
        frame=name,
        labelled=mask_path is not None,
        iou=None if iou is None else round(iou, 6),
        v=round(result.v, 6),
        w=round(result.w, 6),
        status=result.status,
        horizon_row=int(result.horizon_row),
        expected_sign=expected,
        sign_ok=ok,
        width=int(image.shape[1]),
        height=int(image.shape[0]),
    )
    return score, overlay


def evaluate_dataset(
    follower: PathFollower,
    root: str | Path,
    *,
    report_dir: str | Path | None = None,
    method: str = "thesis",
) -> EvalReport:
    """Run ``follower`` on every photograph of a dataset and score it (module notes).

    Parameters
    ----------
    follower : PathFollower
        The configured follower.
    root : path
        Dataset folder.
    report_dir : path, optional
        Where to write ``<stem>.png`` overlays (labelled frames also show the true path
        outline in red), ``report.md`` and ``report.json``.
    method : str
        Label stored in the report.

    Returns
    -------
    EvalReport
    """
    frames = find_frames(root)
    out_dir = Path(report_dir) if report_dir is not None else None
    scores: list[FrameScore] = []
    with task("eval-paths", total=max(len(frames), 1), unit="images") as progress:
        for name, path, mask_path in frames:
            score, overlay = _score_frame(follower, name, path, mask_path)
            scores.append(score)
            if out_dir is not None:
                _write_png(out_dir / f"{Path(name).stem}.png", overlay)
            progress.advance(note=name)
    ious = [s.iou for s in scores if s.iou is not None]
    signs = [s.sign_ok for s in scores if s.sign_ok is not None]
    report = EvalReport(
        mean_iou=float(np.mean(ious)) if ious else float("nan"),
        sign_accuracy=float(np.mean(signs)) if signs else float("nan"),
        frames=scores,
        method=method,
    )
    if out_dir is not None:
        import json

        atomic_write_text(out_dir / "report.json", json.dumps(report.to_json(), indent=1))
        atomic_write_text(
            out_dir / "report.md", f"# Path detection: {method}\n\n{report.table()}\n"
        )
    return report
