"""Progress of long work on stderr: a bar with ETA on a terminal, plain lines otherwise.

Library code says how far it has come; the application decides where that goes, as with
:mod:`logging`. Work opens a :func:`task` (a label and a total, or no total when the end
is unknown) and advances it; a task opened inside another stands for one unit of its
parent (its end counts that unit), so an experiment of 8 runs, each a loop of frames,
shows one line that moves smoothly from 0 to 100 %. Nothing is shown unless a
:class:`Reporter` is active (:func:`reporting`): the ``exanav`` command line activates
one on stderr for every command (``-q`` turns it off), so progress never mixes with the
JSON on stdout.

On a terminal the reporter redraws one line (a carriage return), at most every
``redraw_s``, with a bar, the percentage, the units done and the ETA. On anything else
(a pipe, a log file, CI) it writes a plain line when ``interval_s`` has passed since the
last one or when the work has crossed another tenth of its total, and a last line when
it ends, if it wrote any: a short run of unknown length writes nothing.
"""

from __future__ import annotations

import contextlib
import math
import shutil
import sys
import time
from collections.abc import Callable, Iterator
from contextvars import ContextVar
from typing import IO

__all__ = ["MODES", "Reporter", "Task", "current_reporter", "format_duration", "reporting",
           "task"]

#: How a :class:`Reporter` shows progress (``auto``: ``bar`` on a terminal, else ``lines``).
MODES = ("auto", "bar", "lines", "off")

BAR_WIDTH = 20  # characters of the terminal bar


def format_duration(seconds: float) -> str:
    """Return ``seconds`` as ``m:ss`` or ``h:mm:ss`` (``?`` when not finite)."""
    if not math.isfinite(seconds) or seconds < 0:
        return "?"
    s = round(seconds)
    h, rest = divmod(s, 3600)
    m, s = divmod(rest, 60)
    return f"{h}:{m:02d}:{s:02d}" if h else f"{m}:{s:02d}"


def _units(value: float) -> str:
    return f"{value:g}" if value == int(value) else f"{value:.1f}"


class Task:
    """One piece of work: ``done`` of ``total`` units, with a note on what it is doing.

    Made by :func:`task`; use it as a context manager (or call :meth:`close`). A task
    opened while this one is open stands for this task's next unit: its fraction is
    added to ``done`` while it runs, and its end counts the unit as done. Work without
    such children counts its units with :meth:`advance`.

    Attributes
    ----------
    label : str
    total : float or None
        Units of the whole work (None: unknown, no bar or ETA).
    unit : str
        Name of the units, shown after the count (``"runs"``, ``"images"``).
    done : float
        Units finished.
    note : str
        What is happening now (shown after the bar).
    """

    def __init__(self, reporter: Reporter | None, label: str, total: float | None,
                 unit: str, parent: Task | None) -> None:
        if total is not None and not (math.isfinite(total) and total > 0):
            raise ValueError(f"total={total!r} must be a positive number of units or None")
        self.reporter = reporter
        self.label = label
        self.total = None if total is None else float(total)
        self.unit = unit
        self.parent = parent
        self.done = 0.0
        self.note = ""
        self.partial = 0.0  # fraction of the unit an open child task has done
        self.closed = False

    @property
    def fraction(self) -> float | None:
        """Share of the work done in [0, 1], the open child's part included (None: unknown)."""
        if self.total is None:
            return None
        return min(1.0, max(0.0, (self.done + self.partial) / self.total))

    def advance(self, units: float = 1.0, note: str | None = None) -> None:
        """Count ``units`` more as done (an open child's part is then dropped)."""
        self.update(self.done + units, note)

    def update(self, done: float | None = None, note: str | None = None) -> None:
        """Set the units done and/or the note, and show the progress."""
        if done is not None:
            self.done = float(done)
            self.partial = 0.0
        if note is not None:
            self.note = note
        self._changed()

    def _changed(self) -> None:
        if self.closed:
            return
        child, parent = self, self.parent
        while parent is not None and not parent.closed:
            own = child.fraction
            # a child never completes its parent's unit: the parent's advance does
            parent.partial = 0.0 if own is None else min(own, 0.999)
            child, parent = parent, parent.parent
        if self.reporter is not None:
            self.reporter.show()

    def close(self) -> None:
        """End the task; the outermost task's end writes the last line."""
        if self.closed:
            return
        self.closed = True
        parent = self.parent
        if parent is not None and not parent.closed:
            parent.done += 1.0  # the unit this task stood for is done
            parent.partial = 0.0
        if self.reporter is not None:
            self.reporter.finish(self)

    def __enter__(self) -> Task:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


class Reporter:
    """Shows the open tasks on a text stream (one line: the outermost task's progress).

    Parameters
    ----------
    stream : text stream, optional
        Default ``sys.stderr`` (read when the reporter is made).
    mode : {"auto", "bar", "lines", "off"}
        ``auto``: ``bar`` when ``stream`` is a terminal, else ``lines``.
    interval_s : float
        Plain lines: at most this long between two lines [s] (> 0).
    redraw_s : float
        Terminal: at least this long between two redraws [s] (>= 0).
    clock : callable
        Monotonic seconds (injected in tests).
    """

    def __init__(
        self,
        stream: IO[str] | None = None,
        *,
        mode: str = "auto",
        interval_s: float = 10.0,
        redraw_s: float = 0.2,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        if mode not in MODES:
            raise ValueError(f"mode={mode!r} must be one of {', '.join(MODES)}")
        if not (math.isfinite(interval_s) and interval_s > 0):
            raise ValueError(f"interval_s={interval_s!r} must be > 0 seconds")
        if not (math.isfinite(redraw_s) and redraw_s >= 0):
            raise ValueError(f"redraw_s={redraw_s!r} must be >= 0 seconds")
        self.stream = stream if stream is not None else sys.stderr
        if mode == "auto":
            isatty = getattr(self.stream, "isatty", None)
            mode = "bar" if callable(isatty) and isatty() else "lines"
        self.mode = mode
        self.interval_s = interval_s
        self.redraw_s = redraw_s
        self.clock = clock
        self.tasks: list[Task] = []  # open tasks, outermost first
        self._start = 0.0
        self._last = -math.inf  # when the last line was written or drawn
        self._tenth = 0  # plain lines: tenths of the total already reported
        self._wrote = False
        self._width = 0  # terminal: length of the line on screen

    def open(self, label: str, total: float | None = None, unit: str = "") -> Task:
        """Open a task under the innermost open one (see :func:`task`)."""
        parent = self.tasks[-1] if self.tasks else None
        t = Task(self, label, total, unit, parent)
        if parent is None:
            self._start, self._last, self._tenth, self._wrote = self.clock(), self.clock(), 0, False
        self.tasks.append(t)
        return t

    def line(self) -> str:
        """Return the progress line of the open tasks (empty when none is open)."""
        if not self.tasks:
            return ""
        root = self.tasks[0]
        elapsed = self.clock() - self._start
        parts = [root.label]
        frac = root.fraction
        if frac is not None:
            if self.mode == "bar":  # a redrawn line keeps its layout
                filled = round(BAR_WIDTH * frac)
                bar = "#" * filled + "-" * (BAR_WIDTH - filled)
                parts.append(f"[{bar}] {100 * frac:3.0f}%")
            else:
                parts.append(f"{100 * frac:.0f}%")
            if root.unit:
                parts.append(f"{_units(min(root.done, root.total))}/{_units(root.total)} "
                             f"{root.unit}")
            eta = elapsed * (1 - frac) / frac if frac > 0 else math.inf
            parts.append(f"{format_duration(elapsed)} elapsed, ETA {format_duration(eta)}")
        else:
            parts.append(f"{format_duration(elapsed)} elapsed")
        notes = [root.note] if root.note else []
        notes += [t.note or t.label for t in self.tasks[1:] if t.note or t.label]
        if notes:
            parts.append(" | ".join(notes))
        return "  ".join(parts)

    def show(self) -> None:
        """Draw or write the line if it is time to (see the class notes)."""
        if self.mode == "off" or not self.tasks:
            return
        now = self.clock()
        if self.mode == "bar":
            if now - self._last >= self.redraw_s:
                self._draw(self.line())
                self._last = now
            return
        frac = self.tasks[0].fraction
        tenth = int(10 * frac + 1e-9) if frac is not None else self._tenth
        if now - self._last >= self.interval_s or tenth > self._tenth:
            self._write(self.line())
            self._last, self._tenth = now, max(tenth, self._tenth)

    def finish(self, t: Task) -> None:
        """Remove a closed task; the outermost one's end writes the last line."""
        if t not in self.tasks:
            return
        index = self.tasks.index(t)
        if index == 0:
            self._end()
            self.tasks.clear()  # the children of a finished task are finished with it
        else:
            del self.tasks[index]

    def _end(self) -> None:
        if self.mode == "bar" and self._wrote:
            self._draw(self.line())
            self.stream.write("\n")
            self.stream.flush()
        elif self.mode == "lines" and self._wrote:
            root = self.tasks[0]
            elapsed = format_duration(self.clock() - self._start)
            count = ("" if root.total is None or not root.unit else
                     f", {_units(min(root.done, root.total))}/{_units(root.total)} {root.unit}")
            self._write(f"{root.label}: finished{count} in {elapsed}")
        self._wrote = False

    def _draw(self, text: str) -> None:
        columns = shutil.get_terminal_size((100, 24)).columns
        text = text[: max(columns - 1, 10)]
        pad = " " * max(self._width - len(text), 0)
        self.stream.write("\r" + text + pad)
        self.stream.flush()
        self._width = len(text)
        self._wrote = True

    def _write(self, text: str) -> None:
        self.stream.write(text + "\n")
        self.stream.flush()
        self._wrote = True


_REPORTER: ContextVar[Reporter | None] = ContextVar("exanav_progress_reporter", default=None)


def current_reporter() -> Reporter | None:
    """Return the active reporter (None: progress is not shown)."""
    return _REPORTER.get()


@contextlib.contextmanager
def reporting(reporter: Reporter | None) -> Iterator[Reporter | None]:
    """Show the progress of the tasks opened inside the block with ``reporter``.

    None shows nothing (as outside any block). Open tasks are closed at the end.
    """
    token = _REPORTER.set(reporter)
    try:
        yield reporter
    finally:
        _REPORTER.reset(token)
        if reporter is not None:
            for t in list(reporter.tasks):
                t.close()


def task(label: str, total: float | None = None, unit: str = "") -> Task:
    """Open a task on the active reporter (a task that shows nothing when none is active).

    Parameters
    ----------
    label : str
        What the work is (``"experiment follow"``); a nested task's label is shown as
        its parent's note while it has none of its own.
    total : float, optional
        Units of the whole work (> 0); None when the end is unknown.
    unit : str
        Name of the units (``"runs"``).

    Returns
    -------
    Task
        A context manager; :meth:`Task.advance` counts units done.
    """
    reporter = current_reporter()
    if reporter is None:
        return Task(None, label, total, unit, None)
    return reporter.open(label, total, unit)
