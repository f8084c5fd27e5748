"""Progress of long commands, on standard error: a live line on a terminal, plain lines off one.

Every long command shows its progress the same way (:func:`progress`).  On a
terminal it is one live line (rich: description, bar, count, elapsed time)
that disappears when the work ends.  Off a terminal (``make demo > log 2>&1``,
a CI log, a pipe) a line such as::

    mc-pin: simulating poses: 12/35 (34 %), 5 s

is printed every ``MC_PIN_PROGRESS_INTERVAL`` seconds (default 5; 0 prints a
line at every update and none between) while the work goes on, whether or not it reported anything since (a background thread
keeps the pace through a long fit that reports nothing), and a last line when
it ends.  Work shorter than one interval prints nothing, so a quick command,
or one failing quickly, leaves standard error as it was.  Standard output is
never touched: it carries the results (tables, ``--json -``).
"""

from __future__ import annotations

import math
import os
import sys
import threading
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from typing import IO

#: Seconds between progress lines off a terminal (environment: MC_PIN_PROGRESS_INTERVAL).
INTERVAL = 5.0


def interval_from_environment() -> float:
    """``MC_PIN_PROGRESS_INTERVAL`` (seconds, finite, >= 0), else :data:`INTERVAL`; a bad value is ignored."""
    text = os.environ.get("MC_PIN_PROGRESS_INTERVAL", "")
    try:
        value = float(text)
    except ValueError:
        return INTERVAL
    return value if math.isfinite(value) and value >= 0 else INTERVAL


def elapsed_text(seconds: float) -> str:
    """``7 s``, ``2 min 05 s``, ``1 h 02 min``."""
    seconds = int(seconds)
    if seconds < 60:
        return f"{seconds} s"
    if seconds < 3600:
        return f"{seconds // 60} min {seconds % 60:02d} s"
    return f"{seconds // 3600} h {seconds % 3600 // 60:02d} min"


class Display:
    """What the work sees: ``update``, ``advance``, and the two callbacks the library's long functions take."""

    def update(self, completed: int | None = None, description: str | None = None, advance: int = 0) -> None:
        raise NotImplementedError

    def advance(self, steps: int = 1) -> None:
        """Count ``steps`` more done."""
        self.update(advance=steps)

    def describe(self, text: str) -> None:
        """A new description (a stage of the work): a ``progress(text)`` callback."""
        self.update(description=text)

    def count(self, done: int) -> None:
        """The count done so far: a ``progress(done)`` callback."""
        self.update(completed=done)


class LineProgress(Display):
    """Progress as plain lines at a steady pace, for a stream that is not a terminal.

    Args:
        description: What is being done ("simulating poses").
        total: The count the work goes to, or None (a stage description only).
        stream: Where the lines go (standard error).
        clock: Seconds, monotonic (``time.monotonic``; tests give their own).
        interval: Seconds between lines; 0 prints a line at every update.
    """

    def __init__(
        self,
        description: str,
        total: int | None,
        stream: IO[str],
        clock: Callable[[], float] = time.monotonic,
        interval: float = INTERVAL,
    ) -> None:
        self.description, self.total, self.completed = description, total, 0
        self.stream, self.clock, self.interval = stream, clock, interval
        self.start = self.last = clock()
        self.printed = 0
        self._lock = threading.Lock()

    def update(self, completed: int | None = None, description: str | None = None, advance: int = 0) -> None:
        """New state of the work; prints a line when an interval has passed since the last."""
        with self._lock:
            if completed is not None:
                self.completed = completed
            self.completed += advance
            if description is not None:
                self.description = description
        self.tick()

    def tick(self) -> None:
        """Print the current state if ``interval`` has passed since the last line (or the start)."""
        with self._lock:
            now = self.clock()
            if now - self.last >= self.interval:
                self._print(now)

    def finish(self, succeeded: bool = True) -> None:
        """The last line (done, or stopped by an error), only if a line was printed before:
        short work stays silent."""
        with self._lock:
            if self.printed:
                self._print(self.clock(), "done in " if succeeded else "stopped after ")

    def line(self, now: float, elapsed_prefix: str = "") -> str:
        """The text of a progress line at time ``now``."""
        count = ""
        if self.total is not None:
            share = f" ({100 * self.completed / self.total:.0f} %)" if self.total > 0 else ""
            count = f": {self.completed}/{self.total}{share}"
        return f"mc-pin: {self.description}{count}, {elapsed_prefix}{elapsed_text(now - self.start)}"

    def _print(self, now: float, elapsed_prefix: str = "") -> None:
        print(self.line(now, elapsed_prefix), file=self.stream, flush=True)
        self.last, self.printed = now, self.printed + 1


class LiveProgress(Display):
    """Progress as one live line on a terminal (rich), removed when the work ends."""

    def __init__(self, description: str, total: int | None, stream: IO[str]) -> None:
        from rich.console import Console
        from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn

        columns = [TextColumn("{task.description}"), BarColumn()]
        if total is not None:
            columns.append(MofNCompleteColumn())
        self._progress = Progress(*columns, TimeElapsedColumn(), console=Console(file=stream), transient=True)
        self._task = self._progress.add_task(description, total=total)

    def update(self, completed: int | None = None, description: str | None = None, advance: int = 0) -> None:
        self._progress.update(self._task, completed=completed, description=description, advance=advance or None)

    def start(self) -> None:
        self._progress.start()

    def finish(self) -> None:
        self._progress.stop()


@contextmanager
def progress(
    description: str,
    total: int | None = None,
    stream: IO[str] | None = None,
    clock: Callable[[], float] = time.monotonic,
    interval: float | None = None,
    heartbeat: bool = True,
) -> Iterator[Display]:
    """Show the progress of the work inside the ``with`` block on ``stream`` (standard error).

    Args:
        description: What is being done.
        total: The count the work goes to (poses, seeds...), or None.
        stream: Default ``sys.stderr`` (looked up when called).
        clock: Monotonic seconds, for the lines off a terminal.
        interval: Seconds between lines off a terminal (default: the environment's, see module).
        heartbeat: Off a terminal, a background thread prints at the pace even while the
            work reports nothing (tests may turn it off and drive ``tick`` by updates).
    """
    stream = sys.stderr if stream is None else stream
    isatty = getattr(stream, "isatty", None)
    if isatty is not None and isatty():
        live = LiveProgress(description, total, stream)
        live.start()
        try:
            yield live
        finally:
            live.finish()
        return
    lines = LineProgress(description, total, stream, clock, interval_from_environment() if interval is None else interval)
    stop = threading.Event()
    thread = None
    if heartbeat and lines.interval > 0:  # interval 0: a line at every update, nothing between
        pace = min(lines.interval, 1.0)

        def beat() -> None:
            while not stop.wait(pace):
                lines.tick()

        thread = threading.Thread(target=beat, name="mc-pin-progress", daemon=True)
        thread.start()
    succeeded = False
    try:
        yield lines
        succeeded = True
    finally:
        stop.set()
        if thread is not None:
            thread.join()
        lines.finish(succeeded)


__all__ = ["progress", "Display", "LineProgress", "LiveProgress", "INTERVAL", "elapsed_text", "interval_from_environment"]
