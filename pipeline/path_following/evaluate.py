"""Scoring the path follower on photographs with hand-drawn path masks.

A dataset folder holds ``images/NAME.*`` with ``masks/NAME.png`` (single channel,
255 = path) and optionally ``unlabelled/`` images (overlays only), as in
``shared/data/paths-dev/``. Following that dataset's README, IoU is scored over the rows
from the first labelled row (the first row holding path in the mask) down, and the
steering sign a mask implies is the sign opposite to the mean of (row middle point -
width / 2) over its rows with path, when that mean exceeds 5 % of the width (REP-103:
w > 0 turns left); otherwise the mask implies no sign.

:func:`cross_validate_paths` scores a grid of follower settings (:class:`Candidate`) on
the labelled photographs and cross-validates choosing among them by leave-one-source-out
(:func:`exanav.pipeline.evaluation.cross_validation.leave_one_group_out`): photographs of one
source (one place, one camera) are alike, so a setting chosen on them is scored on the
other sources only. A photograph's source is :func:`photo_source` of its name unless a
groups file (:func:`read_groups`) says otherwise.
"""

from __future__ import annotations

import json
import logging
import math
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path

import cv2
import numpy as np

from exanav.maps.atomic import atomic_write_bytes, atomic_write_text
from exanav.pipeline.evaluation.cross_validation import CVResult, leave_one_group_out
from exanav.pipeline.path_following.config import PathFollowerConfig, method_config
from exanav.pipeline.path_following.contour import middle_points
from exanav.pipeline.path_following.follower import PathFollower
from exanav.pipeline.progress import task

__all__ = [
    "Candidate",
    "EvalReport",
    "FrameScore",
    "PathsCVReport",
    "cross_validate_paths",
    "default_candidates",
    "evaluate_dataset",
    "find_frames",
    "implied_steering_sign",
    "labelled_iou",
    "photo_source",
    "read_candidates",
    "read_groups",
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
    report = _report(scores, method)
    if out_dir is not None:
        atomic_write_text(out_dir / "report.json", json.dumps(report.to_json(), indent=1))
        atomic_write_text(
            out_dir / "report.md", f"# Path detection: {method}\n\n{report.table()}\n"
        )
    return report


def _report(scores: list[FrameScore], method: str) -> EvalReport:
    """Return the report of ``scores``: the means over the frames that have them."""
    ious = [s.iou for s in scores if s.iou is not None]
    signs = [s.sign_ok for s in scores if s.sign_ok is not None]
    return EvalReport(
        mean_iou=float(np.mean(ious)) if ious else float("nan"),
        sign_accuracy=float(np.mean(signs)) if signs else float("nan"),
        frames=scores,
        method=method,
    )


def photo_source(name: str) -> str:
    """Return the source (place) of a photograph: its file stem up to the first ``_``.

    ``freiburg_nb3.png`` -> ``freiburg``, ``umd_corridor_A00001.png`` -> ``umd``; a stem
    without ``_`` is its own source.
    """
    return Path(name).stem.split("_", 1)[0]


def read_groups(path: str | Path) -> dict[str, str]:
    """Read a groups file: one ``NAME SOURCE`` per line (``#`` starts a comment).

    ``NAME`` is a photograph's file name or stem; photographs it does not name keep
    :func:`photo_source`. Returns ``{NAME: SOURCE}`` as written.

    Raises
    ------
    ValueError
        For a line that is not two words, or a name given twice.
    OSError
        If the file cannot be read.
    """
    out: dict[str, str] = {}
    text = Path(path).read_text(encoding="utf-8")
    for number, line in enumerate(text.splitlines(), start=1):
        words = line.split("#", 1)[0].split()
        if not words:
            continue
        if len(words) != 2:
            raise ValueError(
                f"groups file {path}, line {number}: {line.strip()!r} must be 'NAME SOURCE' "
                "(a photograph's file name and its source, separated by spaces)"
            )
        name, source = words
        if name in out:
            raise ValueError(f"groups file {path}, line {number}: {name!r} is given twice")
        out[name] = source
    return out


def _sources(names: Sequence[str], overrides: Mapping[str, str] | None) -> dict[str, str]:
    """Return every photograph's source: ``overrides`` by name or stem, else the prefix."""
    given = dict(overrides or {})
    out = {}
    for name in names:
        key = name if name in given else Path(name).stem
        out[name] = given.pop(key, None) or photo_source(name)
    if given:
        unknown = sorted(given)[0]
        raise ValueError(
            f"groups names {unknown!r}, which is no labelled photograph of the dataset; "
            f"use a file name or stem of images/ ({', '.join(names[:3])}, ...)"
        )
    return out


def _tupled(value: object) -> object:
    """JSON lists as tuples (a config's floors are tuples)."""
    return tuple(_tupled(v) for v in value) if isinstance(value, list) else value


@dataclass(frozen=True)
class Candidate:
    """A follower setting to score: a preset with overrides by name.

    Attributes
    ----------
    name : str
        Label in tables and JSON.
    method : str
        Preset (a name of :data:`.config.PRESETS`: ``"thesis"``, ``"robust"``, ``"adaptive"``).
    overrides : dict
        Settings on top, as :meth:`.PathFollowerConfig.override` takes them
        (``"stage.field"`` keys or flat names).
    """

    name: str
    method: str
    overrides: dict[str, object] = field(default_factory=dict)

    def config(self, segmenter: str | None = None) -> PathFollowerConfig:
        """Return the configuration; ``segmenter`` applies unless the overrides set one.

        Raises
        ------
        ValueError
            For an unknown method or setting, or a value a stage rejects.
        """
        changes = dict(self.overrides)
        if segmenter is not None and not {"segmenter", "segment.algorithm"} & set(changes):
            changes["segmenter"] = segmenter
        return method_config(self.method, **changes)

    @classmethod
    def from_json(cls, name: str, obj: object, *, default_method: str, where: str) -> Candidate:
        """Build a candidate from a JSON object of overrides (``"method"`` picks the preset).

        Raises
        ------
        ValueError
            Naming ``where`` and the candidate, when ``obj`` is no object or a setting is
            refused.
        """
        if not name:
            raise ValueError(f"{where}: a candidate needs a name")
        if not isinstance(obj, dict):
            raise ValueError(
                f"{where}: candidate {name!r} must be a JSON object of settings "
                f'(e.g. {{"method": "robust", "path_model.coverage": 0.2}}); got {obj!r}'
            )
        overrides = {k: _tupled(v) for k, v in obj.items() if k != "method"}
        method = obj.get("method", default_method)
        candidate = cls(name, str(method), overrides)
        try:
            candidate.config()
        except (TypeError, ValueError) as exc:
            raise ValueError(f"{where}: candidate {name!r}: {exc}") from None
        return candidate


def _no_repeats(pairs: list[tuple[str, object]]) -> dict[str, object]:
    keys = [k for k, _ in pairs]
    repeated = sorted({k for k in keys if keys.count(k) > 1})
    if repeated:
        raise ValueError(f"{repeated[0]!r} is given twice")
    return dict(pairs)


def read_candidates(path: str | Path, *, default_method: str = "robust") -> list[Candidate]:
    """Read a candidates file: a JSON object ``{NAME: {settings}, ...}``, in file order.

    Each value is an object of :meth:`.PathFollowerConfig.override` settings, with an
    optional ``"method"`` (default ``default_method``), e.g.
    ``{"robust": {}, "wide ROI": {"path_model.roi_width_frac": 0.3}}``.

    Raises
    ------
    ValueError
        For a file that is not such an object (the message names the file and the fault).
    OSError
        If the file cannot be read.
    """
    where = f"candidates file {path}"
    text = Path(path).read_text(encoding="utf-8")
    try:
        obj = json.loads(text, object_pairs_hook=_no_repeats)
    except json.JSONDecodeError as exc:
        raise ValueError(f"{where}: not JSON ({exc.msg} at line {exc.lineno})") from None
    except ValueError as exc:
        raise ValueError(f"{where}: {exc}") from None
    if not isinstance(obj, dict) or not obj:
        raise ValueError(
            f"{where}: must be a non-empty JSON object of candidates, "
            '{"NAME": {"stage.field": value, ...}, ...}'
        )
    return [
        Candidate.from_json(name, value, default_method=default_method, where=where)
        for name, value in obj.items()
    ]


def _std_floor(h_deg: float, s: float, v: float) -> tuple[float, float, float]:
    return (h_deg**2, s**2, v**2)


#: The default grid's variations of the robust preset: one knob at a time, one step each
#: way (the steps of bench/results/paths-history.md where it tried them).
_ROBUST_STEPS: tuple[dict[str, object], ...] = (
    {"classify.floor": _std_floor(25.0, 0.12, 0.16)},
    {"classify.floor": _std_floor(40.0, 0.17, 0.21)},
    {"classify.floor_gain": None},
    {"classify.floor_gain": 1.0},
    {"classify.floor_gain": 4.0},
    {"path_model.mahalanobis_threshold": 0.5},
    {"path_model.mahalanobis_threshold": 2.0},
    {"path_model.coverage": 0.05},
    {"path_model.coverage": 0.2},
    {"horizon.max_frac": 0.25, "horizon.prior_frac": 0.25},
    {"horizon.max_frac": 0.45, "horizon.prior_frac": 0.45},
    {"path_model.roi_width_frac": 0.3},
    {"region.widen": None},
    {"region.widen": 2.0},
    {"classify.shadow.tolerance": None},
    {"classify.blanket_rows": None},
)


def _label(value: object) -> str:
    if isinstance(value, tuple):
        return "(" + ", ".join(f"{v:g}" for v in value) + ")"
    return f"{value:g}" if isinstance(value, float) else str(value)


def default_candidates(method: str = "robust") -> list[Candidate]:
    """Return the default grid of :func:`cross_validate_paths` (18 candidates).

    ``method``'s preset comes first, then the other preset, then the robust preset with
    one knob moved one step each way (:data:`_ROBUST_STEPS`).

    The first candidate is the default that ties fall back to and the in-sample
    baseline of :class:`PathsCVReport`.
    """
    if method not in ("thesis", "robust"):
        raise ValueError(f"method={method!r} is not known; use thesis or robust")
    other = "thesis" if method == "robust" else "robust"
    out = [Candidate(method, method), Candidate(other, other)]
    for step in _ROBUST_STEPS:
        name = "robust " + " ".join(f"{k}={_label(v)}" for k, v in step.items())
        out.append(Candidate(name, "robust", dict(step)))
    return out


def _mean(values: Iterable[float]) -> float:
    vals = list(values)
    return math.fsum(vals) / len(vals) if vals else float("nan")


@dataclass(frozen=True)
class PathsCVReport:
    """Leave-one-source-out cross-validation of a candidate grid (:func:`cross_validate_paths`).

    Attributes
    ----------
    candidates : tuple of Candidate
        The grid, in order; the first is the default (the in-sample baseline).
    reports : dict of str to EvalReport
        Every candidate's scores on the labelled photographs, by candidate name.
    segmenters : dict of str to str
        The segmenter each candidate ran with.
    groups : dict of str to str
        Photograph -> source.
    cv : CVResult
        The selection by mean IoU (pooled over photographs) and its folds.
    device : str
        Where the followers ran.
    """

    candidates: tuple[Candidate, ...]
    reports: dict[str, EvalReport]
    segmenters: dict[str, str]
    groups: dict[str, str]
    cv: CVResult
    device: str

    def _signs(self, candidate: str, photos: Iterable[str]) -> tuple[int, int]:
        """Return (right, clearly off-centre) over ``photos``."""
        wanted = set(photos)
        oks = [
            f.sign_ok
            for f in self.reports[candidate].frames
            if f.frame in wanted and f.sign_ok is not None
        ]
        return sum(oks), len(oks)

    def _folds(self) -> list[dict]:
        out = []
        for f in self.cv.folds:
            photos = sorted(n for n, g in self.groups.items() if g == f.held_out)
            right, signed = self._signs(f.chosen, photos)
            out.append({
                "held_out": f.held_out,
                "photos": photos,
                "chosen": f.chosen,
                "train_mean_iou": _finite(f.train_score),
                "held_out_mean_iou": _finite(f.held_out_score),
                "held_out_sign_accuracy": _finite(right / signed) if signed else None,
                "held_out_signs_right": right,
                "held_out_signs_clear": signed,
            })  # fmt: skip
        return out

    def to_json(self) -> dict:
        """Return the ``--cv --json`` object (keys documented in docs/PATHS.md)."""
        default = self.candidates[0].name
        chosen = self.cv.chosen_all
        folds = self._folds()
        right = sum(f["held_out_signs_right"] for f in folds)
        clear = sum(f["held_out_signs_clear"] for f in folds)
        return {
            "cv_mean_iou": _finite(self.cv.cv_score),
            "cv_mean_iou_per_source": _finite(_mean(f.held_out_score for f in self.cv.folds)),
            "cv_sign_accuracy": _finite(right / clear) if clear else None,
            "default": default,
            "in_sample_mean_iou": _finite(self.cv.in_sample[default]),
            "chosen": chosen,
            "chosen_in_sample_mean_iou": _finite(self.cv.in_sample[chosen]),
            "folds": folds,
            "candidates": [
                {
                    "name": c.name,
                    "method": c.method,
                    "overrides": dict(c.overrides),
                    "segmenter": self.segmenters[c.name],
                    "in_sample_mean_iou": _finite(self.cv.in_sample[c.name]),
                    "sign_accuracy": _finite(self.reports[c.name].sign_accuracy),
                    "iou": {f.frame: f.iou for f in self.reports[c.name].frames},
                }
                for c in self.candidates
            ],
            "groups": dict(self.groups),
            "device": self.device,
        }

    def table(self) -> str:
        """Return the folds, the scores and the candidates as Markdown."""
        obj = self.to_json()
        sources = sorted(set(self.groups.values()))
        lines = [
            f"leave-one-source-out over {len(sources)} sources ({len(self.groups)} labelled "
            f"photos), {len(self.candidates)} candidates, on {self.device}; chosen by mean "
            "IoU on the other sources",
            "",
            "| held out | photos | chosen | train mean IoU | held-out mean IoU | held-out sign |",
            "|---|---|---|---|---|---|",
        ]
        for f in obj["folds"]:
            signs = (
                f"{f['held_out_signs_right']}/{f['held_out_signs_clear']}"
                if f["held_out_signs_clear"]
                else "-"
            )
            lines.append(
                f"| {f['held_out']} | {len(f['photos'])} | {f['chosen']} | "
                f"{f['train_mean_iou']:.3f} | {f['held_out_mean_iou']:.3f} | {signs} |"
            )
        cv_signs = obj["cv_sign_accuracy"]
        lines += [
            "",
            f"cross-validated mean IoU (pooled over the {len(self.groups)} held-out photos): "
            f"**{obj['cv_mean_iou']:.3f}** (mean of the sources: "
            f"{obj['cv_mean_iou_per_source']:.3f}; held-out sign right: "
            f"{'-' if cv_signs is None else f'{cv_signs:.2f}'})",
            f"in-sample mean IoU: default {obj['default']} {obj['in_sample_mean_iou']:.3f}; "
            f"chosen on all photos: {obj['chosen']} {obj['chosen_in_sample_mean_iou']:.3f}",
            "",
            "| candidate | segmenter | in-sample mean IoU | sign right | "
            + " | ".join(sources)
            + " |",
            "|---|---|---|---|" + "---|" * len(sources),
        ]
        for c in obj["candidates"]:
            by_source = [
                _mean(iou for n, iou in c["iou"].items() if self.groups[n] == s) for s in sources
            ]
            sign = "-" if c["sign_accuracy"] is None else f"{c['sign_accuracy']:.2f}"
            lines.append(
                f"| {c['name']} | {c['segmenter']} | {c['in_sample_mean_iou']:.3f} | {sign} | "
                + " | ".join(f"{v:.3f}" for v in by_source)
                + " |"
            )
        return "\n".join(lines)


def cross_validate_paths(
    candidates: Sequence[Candidate],
    root: str | Path,
    *,
    groups: Mapping[str, str] | None = None,
    segmenter: str | None = None,
    device: str | None = None,
) -> PathsCVReport:
    """Score every candidate on the labelled photographs; cross-validate choosing one.

    Each candidate runs once over the labelled photographs of ``root`` (the expensive
    part); :func:`.leave_one_group_out` then chooses, for each source, the candidate with
    the best mean IoU over the other sources' photographs and scores it on the held-out
    source. Unlabelled photographs are not used.

    Parameters
    ----------
    candidates : sequence of Candidate
        The grid (:func:`default_candidates`); names must differ. The first is the
        default: exact ties go to the earlier candidate.
    root : path
        Dataset folder (module notes).
    groups : mapping of str to str, optional
        Photograph name or stem -> source, for photographs whose source is not
        :func:`photo_source` of their name (:func:`read_groups`).
    segmenter : str, optional
        Segmenter for candidates that do not set one (default: each preset's ``auto``).
    device : str, optional
        Warp device of the followers.

    Returns
    -------
    PathsCVReport

    Raises
    ------
    ValueError
        For an empty grid, repeated names, fewer than two sources, or a candidate a
        configuration refuses.
    """
    if not candidates:
        raise ValueError("candidates is empty; give at least one follower setting")
    names = [c.name for c in candidates]
    repeated = sorted({n for n in names if names.count(n) > 1})
    if repeated:
        raise ValueError(f"candidate name {repeated[0]!r} is given twice; names must differ")
    frames = [(n, p, m) for n, p, m in find_frames(root) if m is not None]
    if not frames:
        raise ValueError(f"{root}: no labelled photographs (images/NAME.* with masks/NAME.png)")
    sources = _sources([n for n, _, _ in frames], groups)
    if len(set(sources.values())) < 2:
        raise ValueError(
            f"{root}: every labelled photograph is from source "
            f"{next(iter(sources.values()))!r}; leaving one source out needs at least 2 "
            "(name photographs SOURCE_*.png or give a groups file)"
        )
    configs = [c.config(segmenter) for c in candidates]  # every refusal before any run
    reports: dict[str, EvalReport] = {}
    segmenters: dict[str, str] = {}
    resolved = ""
    with task("eval-paths --cv", total=len(candidates), unit="candidates"):
        for candidate, config in zip(candidates, configs, strict=True):
            follower = PathFollower(config, device=device)
            resolved = str(follower.device)
            segmenters[candidate.name] = follower.segmenter
            scores = []
            with task(candidate.name, total=len(frames), unit="images") as progress:
                for name, path, mask_path in frames:
                    scores.append(_score_frame(follower, name, path, mask_path)[0])
                    progress.advance(note=f"{candidate.name}: {name}")
            reports[candidate.name] = _report(scores, candidate.method)
    table = {n: {f.frame: float(f.iou) for f in r.frames} for n, r in reports.items()}
    cv = leave_one_group_out(table, sources)
    return PathsCVReport(tuple(candidates), reports, segmenters, sources, cv, resolved)
