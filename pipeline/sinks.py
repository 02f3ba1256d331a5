"""Ready-made sinks for :func:`exanav.pipeline.runner.run`: JSON lines, a status line, overlays.

A sink sees every cycle of a run as a :class:`~exanav.pipeline.runner.StepRecord` and is closed
once when the run ends (also after an exception). The trajectory log itself is the
:class:`~exanav.pipeline.runner.RunLog` that ``run`` returns.
"""

from __future__ import annotations

import json
import math
from collections.abc import Callable
from pathlib import Path
from typing import IO, Any

import cv2
import numpy as np

from exanav.maps.atomic import atomic_write_bytes
from exanav.pipeline.progress import Task
from exanav.pipeline.progress import task as progress_task
from exanav.pipeline.runner import StepRecord
from exanav.robot.types import Pose2D

__all__ = ["JsonLinesSink", "OverlaySink", "ProgressSink", "json_safe"]

#: Arrays with more elements than this are dropped from JSON lines (images, masks).
MAX_JSON_ARRAY = 64


_DROP = object()  # marks a value without a small JSON form


def json_safe(value: Any, *, max_array: int = MAX_JSON_ARRAY) -> Any:
    """Return ``value`` as plain JSON data, or None when it has no small JSON form.

    NumPy scalars become Python numbers, arrays of at most ``max_array`` elements
    nested lists, non-finite floats None, poses ``{"x", "y", "theta"}``; dicts, lists
    and tuples are converted item by item. Arrays larger than ``max_array`` and
    objects without a JSON form are dropped from dicts and lists (None at the top).

    Parameters
    ----------
    value : object
    max_array : int
        Largest array kept (>= 0).

    Returns
    -------
    object
        Something :func:`json.dumps` writes with ``allow_nan=False``.
    """
    out = _safe(value, max_array)
    return None if out is _DROP else out


def _safe(value: Any, max_array: int) -> Any:
    if value is None or isinstance(value, (bool, str)):
        return value
    if isinstance(value, np.bool_):
        return bool(value)
    if isinstance(value, (int, np.integer)):
        return int(value)
    if isinstance(value, (float, np.floating)):
        f = float(value)
        return f if math.isfinite(f) else None
    if isinstance(value, Pose2D):
        return {"x": _safe(value.x, max_array), "y": _safe(value.y, max_array),
                "theta": _safe(value.theta, max_array)}
    if isinstance(value, np.ndarray):
        if value.size > max_array or value.dtype == object:
            return _DROP
        return _safe(value.tolist(), max_array)
    if isinstance(value, dict):
        items = ((str(k), _safe(v, max_array)) for k, v in value.items())
        return {k: v for k, v in items if v is not _DROP}
    if isinstance(value, (list, tuple)):
        if len(value) > max_array:
            return _DROP
        return [v for v in (_safe(x, max_array) for x in value) if v is not _DROP]
    return _DROP


class JsonLinesSink:
    """Write one JSON object per step to a text stream.

    Each line holds ``index``, ``t``, ``v``, ``w``, ``status``, ``odometry``, ``true``
    (poses or null), ``timings_ms`` and the navigator's ``info`` made JSON-safe
    (:func:`json_safe`: numpy values converted, non-finite floats null, large arrays
    dropped).

    Parameters
    ----------
    stream : text stream
        Anything with ``write`` (an open file, ``sys.stdout``); flushed per line.
    close_stream : bool
        Close ``stream`` in :meth:`close` (True when the sink opened the file).
    """

    def __init__(self, stream: IO[str], *, close_stream: bool = False) -> None:
        if not callable(getattr(stream, "write", None)):
            raise ValueError(f"stream={stream!r} must be a text stream with write()")
        self.stream = stream
        self.close_stream = close_stream
        self.lines = 0

    @classmethod
    def open(cls, path: str | Path) -> JsonLinesSink:
        """Return a sink writing to a new file at ``path`` (its folder is created)."""
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        return cls(path.open("w", encoding="utf-8"), close_stream=True)

    @staticmethod
    def line(record: StepRecord) -> dict[str, Any]:
        """Return the JSON object written for ``record``."""
        out = record.output
        return {
            "index": record.index,
            "t": json_safe(record.t),
            "v": json_safe(out.command.v),
            "w": json_safe(out.command.w),
            "status": out.status,
            "odometry": json_safe(record.odometry),
            "true": json_safe(record.true),
            "timings_ms": json_safe(out.timings_ms),
            "info": json_safe(out.info),
        }

    def on_step(self, record: StepRecord) -> None:
        """Write the record's line."""
        self.stream.write(json.dumps(self.line(record), allow_nan=False) + "\n")
        self.stream.flush()
        self.lines += 1

    def close(self) -> None:
        """Flush, and close the stream when the sink owns it."""
        if self.close_stream:
            self.stream.close()
        else:
            self.stream.flush()


def default_progress(record: StepRecord) -> str:
    """Return a generic status line: frame, time, status, command and total time."""
    out = record.output
    total = out.timings_ms.get("total", 0.0)
    return (f"frame {record.index:6d}  t {record.t:7.1f} s  {out.status:<8}  "
            f"v {out.command.v:+.2f}  w {out.command.w:+.2f}  {total:5.1f} ms")


class ProgressSink:
    """The run's progress through :mod:`exanav.pipeline.progress`, its status line as the note.

    On a terminal one line is rewritten as the run goes (with a bar and ETA when
    ``fraction`` is given); elsewhere a plain line every 10 s or tenth of the run.

    Parameters
    ----------
    format : callable, optional
        ``format(record) -> str``, the status (default :func:`default_progress`).
    stream : text stream, optional
        Show on this stream with a reporter of the sink's own (a bar on a terminal,
        plain lines otherwise). Default: the active reporter
        (:func:`exanav.pipeline.progress.reporting`; the command line's, on stderr); none
        active, nothing is shown.
    fraction : callable, optional
        ``fraction(record) -> float``, the share of the run done in [0, 1] (a taught
        route's length driven, say); None when the end is unknown.
    label : str
        What the run is (the line starts with it).
    """

    def __init__(
        self,
        format: Callable[[StepRecord], str] | None = None,
        *,
        stream: IO[str] | None = None,
        fraction: Callable[[StepRecord], float] | None = None,
        label: str = "run",
    ) -> None:
        from exanav.pipeline.progress import Reporter

        self.format = format or default_progress
        self.fraction = fraction
        self.label = label
        self.stream = stream
        self._reporter = Reporter(stream) if stream is not None else None
        self._task: Task | None = None

    def on_step(self, record: StepRecord) -> None:
        """Update the run's progress and status."""
        if self._task is None:  # opened at the first step: the run has begun
            total = None if self.fraction is None else 1.0
            self._task = (self._reporter.open(self.label, total) if self._reporter is not None
                          else progress_task(self.label, total))
        done = None if self.fraction is None else self.fraction(record)
        self._task.update(done, self.format(record))

    def close(self) -> None:
        """End the run's progress (its last line, when it showed any)."""
        if self._task is not None:
            self._task.close()


class OverlaySink:
    """Write a drawn view of every ``every``-th step as PNG, atomically.

    Parameters
    ----------
    folder : str or Path
        Created if needed; files are ``{prefix}_{index:06d}.png``.
    draw : callable
        ``draw(record) -> ndarray of shape (H, W, 3), uint8 RGB``.
    every : int
        Step interval (>= 1).
    prefix : str
        File name prefix.
    """

    def __init__(
        self,
        folder: str | Path,
        draw: Callable[[StepRecord], np.ndarray],
        *,
        every: int = 1,
        prefix: str = "overlay",
    ) -> None:
        if isinstance(every, bool) or not isinstance(every, int) or every < 1:
            raise ValueError(f"every={every!r} must be an integer >= 1 (1: every step)")
        if not callable(draw):
            raise ValueError(f"draw={draw!r} must be a callable draw(record) -> RGB image")
        if not prefix or "/" in prefix:
            raise ValueError(f"prefix={prefix!r} must be a non-empty file name prefix")
        self.folder = Path(folder)
        self.draw = draw
        self.every = every
        self.prefix = prefix
        self.written: list[Path] = []

    def on_step(self, record: StepRecord) -> None:
        """Draw and write the record's image when its index is a multiple of ``every``."""
        if record.index % self.every:
            return
        img = np.asarray(self.draw(record))
        if img.ndim != 3 or img.shape[2] != 3 or img.dtype != np.uint8:
            raise ValueError(
                f"draw returned an image of shape {img.shape} and dtype {img.dtype}; "
                "it must be (H, W, 3) uint8 RGB"
            )
        ok, png = cv2.imencode(".png", cv2.cvtColor(img, cv2.COLOR_RGB2BGR))
        if not ok:
            raise ValueError(f"could not encode the overlay of step {record.index} as PNG")
        path = self.folder / f"{self.prefix}_{record.index:06d}.png"
        self.written.append(atomic_write_bytes(path, png.tobytes()))

    def close(self) -> None:
        """Nothing is held open between steps."""
