"""Contact sheet of the follower's overlays on a dataset's unlabelled photos (docs figure).

Usage::

    .venv/bin/python bench/make_unlabelled_sheet.py [--dataset ../shared/data/paths-dev]
        [--method robust] [--segmenter graph] [--out docs/img/unlabelled-robust.png]

Runs ``evaluate_dataset`` (the overlays of ``exanav eval-paths --report``) on the CPU and
tiles the overlays of ``unlabelled/`` into one PNG, each letterboxed into the same cell
with its file name underneath.
"""

from __future__ import annotations

import argparse
import logging
import sys
import tempfile
from pathlib import Path

import cv2
import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from exanav.pipeline.path_following import PathFollower  # noqa: E402
from exanav.pipeline.path_following.config import METHODS, method_config  # noqa: E402
from exanav.pipeline.path_following.evaluate import evaluate_dataset  # noqa: E402

CELL_W, CELL_H, CAPTION_H, COLUMNS = 300, 169, 18, 4  # [px]


def _cell(bgr: np.ndarray, caption: str) -> np.ndarray:
    """Letterbox ``bgr`` into one cell and write ``caption`` below it."""
    out = np.full((CELL_H + CAPTION_H, CELL_W, 3), 255, np.uint8)
    h, w = bgr.shape[:2]
    scale = min(CELL_W / w, CELL_H / h)
    size = (max(1, round(w * scale)), max(1, round(h * scale)))
    small = cv2.resize(bgr, size, interpolation=cv2.INTER_AREA)
    y0, x0 = (CELL_H - size[1]) // 2, (CELL_W - size[0]) // 2
    out[y0 : y0 + size[1], x0 : x0 + size[0]] = small
    cv2.putText(out, caption, (4, CELL_H + 13), cv2.FONT_HERSHEY_SIMPLEX, 0.4, (0, 0, 0), 1,
                cv2.LINE_AA)  # fmt: skip
    return out


def main(argv: list[str] | None = None) -> int:
    """Write the contact sheet (module docstring)."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--dataset", default=str(ROOT.parent / "shared" / "data" / "paths-dev"))
    ap.add_argument("--method", default="robust", choices=METHODS)
    ap.add_argument("--segmenter", default="graph", choices=("graph", "quickshift"))
    ap.add_argument("--out", default=str(ROOT / "docs" / "img" / "unlabelled-robust.png"))
    args = ap.parse_args(argv)
    logging.disable(logging.WARNING)
    follower = PathFollower(method_config(args.method, segmenter=args.segmenter), device="cpu")
    with tempfile.TemporaryDirectory() as tmp:
        report = evaluate_dataset(follower, args.dataset, report_dir=tmp, method=args.method)
        frames = [f for f in report.frames if not f.labelled]
        if not frames:
            raise SystemExit(f"{args.dataset}: no unlabelled/ photos")
        cells = []
        for f in frames:
            bgr = cv2.imread(str(Path(tmp) / f"{Path(f.frame).stem}.png"), cv2.IMREAD_COLOR)
            cells.append(_cell(bgr, f"{Path(f.frame).stem}  w {f.w:+.2f}  {f.status}"))
    blank = np.full_like(cells[0], 255)
    cells += [blank] * (-len(cells) % COLUMNS)
    rows = [np.hstack(cells[i : i + COLUMNS]) for i in range(0, len(cells), COLUMNS)]
    sheet = np.vstack(rows)
    ok, buf = cv2.imencode(".png", sheet, [cv2.IMWRITE_PNG_COMPRESSION, 9])
    if not ok:
        raise OSError(f"could not encode {args.out}")
    Path(args.out).write_bytes(buf.tobytes())
    print(f"{args.out}: {len(frames)} overlays, {sheet.shape[1]}x{sheet.shape[0]}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
