"""Progress on stderr: the reporter's bar and plain lines, nested tasks, the runner's sink."""

from __future__ import annotations

import io

import pytest

from exanav.pipeline.progress import Reporter, current_reporter, format_duration, reporting, task
from tests.test_runner import FakePlant, Recorder


class FakeClock:
    def __init__(self) -> None:
        self.t = 100.0

    def __call__(self) -> float:
        return self.t


class Terminal(io.StringIO):
    def isatty(self) -> bool:
        return True


def test_format_duration() -> None:
    assert format_duration(0) == "0:00"
    assert format_duration(75.4) == "1:15"
    assert format_duration(3725) == "1:02:05"
    assert format_duration(float("inf")) == "?"


def test_plain_lines_every_tenth_and_a_last_line() -> None:
    clock, out = FakeClock(), io.StringIO()
    with reporting(Reporter(out, clock=clock)), task("study", total=20, unit="images") as t:
        for _ in range(20):
            clock.t += 1.0
            t.advance(note="frame")
    lines = out.getvalue().splitlines()
    assert len(lines) == 11  # one per tenth, then the end
    assert lines[0].startswith("study  10%  2/20 images  0:02 elapsed, ETA 0:18")
    assert lines[0].endswith("frame")
    assert "\r" not in out.getvalue()
    assert lines[-1] == "study: finished, 20/20 images in 0:20"


def test_plain_lines_every_interval_when_the_end_is_unknown() -> None:
    clock, out = FakeClock(), io.StringIO()
    with reporting(Reporter(out, clock=clock, interval_s=10.0)), task("teach") as t:
        for k in range(25):
            clock.t += 1.0
            t.update(note=f"segment {k}")
    lines = out.getvalue().splitlines()
    assert lines == ["teach  0:10 elapsed  segment 9", "teach  0:20 elapsed  segment 19",
                     "teach: finished in 0:25"]


def test_a_short_run_of_unknown_length_writes_nothing() -> None:
    clock, out = FakeClock(), io.StringIO()
    with reporting(Reporter(out, clock=clock)), task("teach") as t:
        clock.t += 3.0
        t.update(note="segment 1")
    assert out.getvalue() == ""


def test_terminal_bar_is_redrawn_in_place_and_ends_the_line() -> None:
    clock, out = FakeClock(), Terminal()
    reporter = Reporter(out, clock=clock, redraw_s=0.5)
    assert reporter.mode == "bar"
    with reporting(reporter), task("experiment follow", total=4, unit="runs") as t:
        for _ in range(4):
            clock.t += 1.0
            t.advance()
            t.update(note="x")  # same instant: not redrawn
    text = out.getvalue()
    assert text.count("\r") == 5 and text.endswith("\n") and text.count("\n") == 1
    assert "[#####---------------]  25%  1/4 runs  0:01 elapsed, ETA 0:03" in text
    assert "[####################] 100%  4/4 runs  0:04 elapsed, ETA 0:00" in text


def test_a_nested_task_is_one_unit_of_its_parent() -> None:
    clock, out = FakeClock(), io.StringIO()
    reporter = Reporter(out, clock=clock, interval_s=1e9)
    with reporting(reporter), task("experiment", total=2, unit="runs") as outer:
        with task("run 1", total=1.0) as inner:
            inner.update(0.5, note="centre 5/10 m")
            assert outer.fraction == pytest.approx(0.25)
            assert reporter.line().endswith("centre 5/10 m")
            inner.update(1.0)
            assert outer.fraction < 0.5  # only the parent's count completes a unit
        assert outer.done == 1 and outer.fraction == 0.5
        with task("run 2", total=10, unit="frames") as inner:
            inner.advance(5)
            assert outer.fraction == pytest.approx(0.75)
    assert reporter.tasks == []
    assert out.getvalue().splitlines()[-1] == "experiment: finished, 2/2 runs in 0:00"


def test_no_reporter_or_mode_off_shows_nothing() -> None:
    assert current_reporter() is None
    with task("library work", total=3) as t:  # outside any reporting block
        t.advance(3)
        assert t.fraction == 1.0
    out = io.StringIO()
    with reporting(Reporter(Terminal(), mode="off")) as r, task("quiet", total=1) as t:
        t.advance()
        assert r.mode == "off"
    assert out.getvalue() == ""


def test_bad_arguments_are_refused() -> None:
    with pytest.raises(ValueError, match="mode='loud'"):
        Reporter(io.StringIO(), mode="loud")
    with pytest.raises(ValueError, match="interval_s=0"):
        Reporter(io.StringIO(), interval_s=0)
    with pytest.raises(ValueError, match="total=0"):
        task("x", total=0)


def test_progress_sink_shows_a_run_with_its_fraction() -> None:
    from exanav.pipeline.runner import run
    from exanav.pipeline.sinks import ProgressSink

    out, steps = io.StringIO(), 10
    sink = ProgressSink(lambda r: f"frame {r.index}", stream=out,
                        fraction=lambda r: (r.index + 1) / steps, label="replay")
    run(Recorder(steps), FakePlant(), rate_hz=10.0, sinks=[sink])
    lines = out.getvalue().splitlines()
    assert len(lines) == steps + 1  # a tenth a frame, then the end
    assert lines[0].startswith("replay  10%") and lines[0].endswith("frame 0")
    assert lines[-1].startswith("replay: finished in ")


def test_json_lines_of_a_run_are_the_same_with_progress(tmp_path) -> None:
    from exanav.pipeline.runner import run
    from exanav.pipeline.sinks import JsonLinesSink, ProgressSink

    def lines(reporter: Reporter | None) -> str:
        path = tmp_path / f"{reporter is None}.jsonl"
        with reporting(reporter):
            run(Recorder(6), FakePlant(), rate_hz=10.0,
                sinks=[JsonLinesSink.open(path), ProgressSink(fraction=lambda r: r.index / 5)])
        return path.read_text()

    err = io.StringIO()
    assert lines(Reporter(err)) == lines(None)
    assert err.getvalue().startswith("run  ") and "100%" in err.getvalue()
    assert err.getvalue().splitlines()[-1].startswith("run: finished in ")
