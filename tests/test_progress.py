"""Progress of long commands (mc_pin.progress): lines at a steady pace off a terminal, a live line on one.

The clock is injected (no wall-clock assert): a test moves time by hand and
reads what was printed.  The command-line tests set MC_PIN_PROGRESS_INTERVAL=0
(a line at every update) and read the captured standard error.
"""

from __future__ import annotations

import io
import os
import subprocess
import sys
import threading
from pathlib import Path

import pytest

from mc_pin.progress import LineProgress, elapsed_text, interval_from_environment, progress

MC_PIN = Path(sys.executable).with_name("mc-pin")


class Clock:
    """Seconds that move only when the test says so."""

    def __init__(self) -> None:
        self.now = 100.0

    def __call__(self) -> float:
        return self.now


class Terminal(io.StringIO):
    def isatty(self) -> bool:
        return True


def test_nothing_before_an_interval_then_a_line_per_interval():
    clock, stream = Clock(), io.StringIO()
    lines = LineProgress("simulating poses", 35, stream, clock, interval=5.0)
    lines.update(completed=3)
    clock.now += 4.9
    lines.update(completed=12)
    assert stream.getvalue() == ""  # shorter than one interval: silent
    clock.now += 0.1
    lines.update(completed=13)
    assert stream.getvalue() == "mc-pin: simulating poses: 13/35 (37 %), 5 s\n"
    clock.now += 3.0
    lines.update(completed=20)  # within the interval after that line
    assert stream.getvalue().count("\n") == 1


def test_the_pace_holds_while_the_work_reports_nothing():
    """tick() (what the heartbeat thread calls) prints every interval without any update."""
    clock, stream = Clock(), io.StringIO()
    lines = LineProgress("calibrating", None, stream, clock, interval=5.0)
    for _ in range(3):
        clock.now += 5.0
        lines.tick()
        lines.tick()  # twice in the same instant: one line
    assert stream.getvalue().splitlines() == ["mc-pin: calibrating, 5 s", "mc-pin: calibrating, 10 s", "mc-pin: calibrating, 15 s"]
    lines.update(description="calibrating: level +geometry")
    clock.now += 65.0
    lines.tick()
    lines.finish()
    assert stream.getvalue().splitlines()[-2:] == [
        "mc-pin: calibrating: level +geometry, 1 min 20 s",
        "mc-pin: calibrating: level +geometry, done in 1 min 20 s",
    ]


def test_context_short_work_is_silent_long_work_ends_with_done_or_stopped():
    clock, stream = Clock(), io.StringIO()
    with progress("seeds", 2, stream=stream, clock=clock, interval=5.0, heartbeat=False) as bar:
        bar.advance()
        bar.advance()
    assert stream.getvalue() == ""
    with progress("seeds", 2, stream=stream, clock=clock, interval=5.0, heartbeat=False) as bar:
        clock.now += 6.0
        bar.advance()
        clock.now += 1.0
        bar.advance()
    assert stream.getvalue().splitlines() == ["mc-pin: seeds: 1/2 (50 %), 6 s", "mc-pin: seeds: 2/2 (100 %), done in 7 s"]
    stream = io.StringIO()
    with pytest.raises(KeyError):
        with progress("fitting", stream=stream, clock=clock, interval=5.0, heartbeat=False) as bar:
            clock.now += 5.0
            bar.describe("fitting: level +offsets")
            raise KeyError("an error inside the work")
    assert stream.getvalue().splitlines()[-1] == "mc-pin: fitting: level +offsets, stopped after 5 s"


def test_the_heartbeat_thread_prints_without_updates():
    """With the clock moving and the work silent, the background thread prints lines by itself."""
    clock, stream, seen = Clock(), io.StringIO(), threading.Event()

    class Stream(io.StringIO):
        def write(self, text: str) -> int:
            seen.set()
            return stream.write(text)

    with progress("long fit", stream=Stream(), clock=clock, interval=5.0):
        clock.now += 12.0
        assert seen.wait(timeout=60), "the heartbeat printed nothing"
    assert stream.getvalue().splitlines()[0] == "mc-pin: long fit, 12 s"
    assert stream.getvalue().splitlines()[-1] == "mc-pin: long fit, done in 12 s"


def test_on_a_terminal_one_live_line():
    """A terminal gets rich's live line (redrawn in place: carriage returns, no plain progress lines)."""
    stream = Terminal()
    with progress("live work", 3, stream=stream) as bar:
        bar.advance()
        bar.count(3)
    text = stream.getvalue()
    assert "live work" in text and "\x1b[" in text and "mc-pin: live work" not in text


def test_elapsed_text_and_the_environment(monkeypatch):
    assert [elapsed_text(s) for s in (0, 59.9, 60, 125, 3725)] == ["0 s", "59 s", "1 min 00 s", "2 min 05 s", "1 h 02 min"]
    for text, expected in (("2.5", 2.5), ("0", 0.0), ("-1", 5.0), ("nan", 5.0), ("soon", 5.0), ("", 5.0)):
        monkeypatch.setenv("MC_PIN_PROGRESS_INTERVAL", text)
        assert interval_from_environment() == expected, text


def _run(tmp_path: Path, *args: str) -> subprocess.CompletedProcess:
    env = {**os.environ, "MC_PIN_PROGRESS_INTERVAL": "0"}
    return subprocess.run([str(MC_PIN), *args], cwd=tmp_path, env=env, capture_output=True, text=True, timeout=600)


def test_simulate_and_plan_print_progress_lines_on_stderr_off_a_terminal(tmp_path):
    """Off a terminal (captured pipes) a long command's progress is plain lines on stderr, none on stdout."""
    done = _run(tmp_path, "simulate", "multicraft", "--poses", "4", "--out", "data.csv", "--truth", "truth.json")
    assert done.returncode == 0, done.stderr
    lines = done.stderr.splitlines()
    assert "mc-pin: simulating poses: 4/4 (100 %), done in" in lines[-1]
    assert any(line.startswith("mc-pin: simulating poses: ") for line in lines[:-1])
    assert "mc-pin: simulating" not in done.stdout and "wrote data.csv" in done.stdout
    done = _run(tmp_path, "plan", "multicraft", "--poses", "3", "--candidates", "12")
    assert done.returncode == 0, done.stderr
    assert done.stderr.splitlines()[-1].startswith("mc-pin: choosing poses: 3/3 (100 %), done in")


def test_jacobians_report_each_method(tmp_path):
    done = _run(tmp_path, "jacobians", "ur5", "--poses", "2")
    assert done.returncode == 0, done.stderr
    for method in ("paper", "pinocchio", "autodiff", "finite_diff"):
        assert f"mc-pin: Jacobians: {method}: " in done.stderr
    assert done.stderr.splitlines()[-1].startswith("mc-pin: Jacobians: finite_diff: 8/8 (100 %), done in")
