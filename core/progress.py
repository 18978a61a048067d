"""Progress on the command line: one bar per command phase, in one place that every command uses.

    with progress_bar(total, "eval", unit="frame", record=lambda i, n: f"progress: {i}/{n}") as bar:
        for ...:
            bar.update()          # one more done (or bar.update(k))
        # or, for a core function that reports progress(done, total):  fn(..., progress=bar.tick)

Two audiences, two streams:

* **People** get one tqdm bar on stderr (refreshed in place with carriage returns, at most 5 times a
  second), shown when stderr is a terminal.
* **Programs** (the app's job panel, which reads a job's stdout + stderr from ``job.log``, see
  ``radarviz.jobs.protocol``) get the command's machine-readable *records*: the ``record(done, total)``
  line, printed on stdout and flushed, every ``every`` items and at the end, exactly as the commands
  printed them before the bar. They are printed when stdout is not a terminal (a job's log, a pipe, a
  file), so a person at a terminal sees the bar and not hundreds of lines, and a job sees the lines it
  always read.

``RADARVIZ_PROGRESS`` overrides the choice:

==========  ============================================================================================
``auto``    (default) the bar when stderr is a terminal; the records when stdout is not one
``bar``     the bar even when stderr is not a terminal (a CI log that renders carriage returns); records as auto
``lines``   no bar; the records on stdout also on a terminal (the plain fallback: one line per ``every``)
``off``     neither (a job run this way shows no progress)
==========  ============================================================================================

Thread-safe: updates may come from worker threads (a Ray driver's result loop, viser's pool).
"""

from __future__ import annotations

import os
import sys
import threading
from contextlib import contextmanager
from typing import IO, Any, Callable, Iterator

__all__ = ["MODES", "PhaseProgress", "ProgressBar", "progress_bar", "progress_mode"]

MODES = ("auto", "bar", "lines", "off")
ENV = "RADARVIZ_PROGRESS"

Record = Callable[[int, int], str]  # (done, total) -> the machine-readable line


def progress_mode() -> str:
    """The ``RADARVIZ_PROGRESS`` mode (``auto`` when unset or not one of :data:`MODES`)."""
    mode = os.environ.get(ENV, "auto").strip().lower()
    return mode if mode in MODES else "auto"


def _isatty(stream: IO[str]) -> bool:
    try:
        return bool(stream.isatty())
    except (AttributeError, ValueError):  # closed or not a real stream
        return False


class ProgressBar:
    """One phase's progress: a bar on ``stderr`` and/or records on ``stdout`` (see the module doc).

    ``total`` None: unknown (the bar counts without a percentage; records get 0 as the total).
    ``initial``: items already done (a resumed run) -- counted, not reported as new."""

    def __init__(self, total: int | None, desc: str, *, unit: str = "frame", record: Record | None = None,
                 every: int = 1, initial: int = 0, mode: str | None = None,
                 stdout: IO[str] | None = None, stderr: IO[str] | None = None) -> None:
        self.total, self.desc, self.done = total, desc, int(initial)
        self._stdout = stdout if stdout is not None else sys.stdout
        self._stderr = stderr if stderr is not None else sys.stderr
        mode = mode or progress_mode()
        show_bar = mode == "bar" or (mode == "auto" and _isatty(self._stderr))
        self._records = mode == "lines" or (mode in ("auto", "bar") and not _isatty(self._stdout))
        self._record, self._every = record, max(1, int(every))
        self._lock = threading.Lock()
        self._bar: Any = None
        self._shows_bar = show_bar
        if show_bar:
            self._bar = _bar_class()(total=total, initial=self.done, desc=desc, unit=unit, file=self._stderr,
                             dynamic_ncols=True, mininterval=0.2, leave=True)

    @property
    def shows_bar(self) -> bool:
        """Whether a bar is (or was, once closed) drawn on stderr."""
        return self._shows_bar

    @property
    def prints_records(self) -> bool:
        """Whether machine-readable lines (``record``'s, :meth:`emit`'s) go to stdout."""
        return self._records

    def emit(self, line: str) -> None:
        """A machine-readable line of the command's own (``PROGRESS {json}``), on stdout when records are on."""
        if self._records:
            self.write(line)

    def update(self, n: int = 1) -> None:
        """``n`` more items done."""
        with self._lock:
            self._advance(self.done + int(n))

    def set(self, done: int, total: int | None = None) -> None:
        """``done`` items done in all (and a new ``total`` when given); never moves the bar back."""
        with self._lock:
            if total is not None and total != self.total:
                self.total = int(total)
                if self._bar is not None:
                    self._bar.total = self.total
                    self._bar.refresh()
            self._advance(max(self.done, int(done)))

    def tick(self, done: int, total: int) -> None:
        """:meth:`set` as the ``progress(done, total)`` callback that core functions take."""
        self.set(done, total)

    def describe(self, desc: str) -> None:
        """A new label for the bar (e.g. the run being evaluated)."""
        with self._lock:
            self.desc = desc
            if self._bar is not None:
                self._bar.set_description(desc, refresh=False)

    def postfix(self, values: dict[str, Any]) -> None:
        """Figures shown after the bar (e.g. the loss); nothing when no bar is drawn."""
        with self._lock:
            if self._bar is not None:
                self._bar.set_postfix(values, refresh=False)

    def write(self, line: str, file: IO[str] | None = None) -> None:
        """Print a line (default stdout) without breaking the bar: it is cleared, the line printed, redrawn."""
        out = file if file is not None else self._stdout
        with self._lock:
            if self._bar is not None:
                self._bar.clear()
            print(line, file=out, flush=True)
            if self._bar is not None:
                self._bar.refresh()

    def close(self) -> None:
        """End the bar (its last state stays on screen, one line)."""
        with self._lock:
            if self._bar is not None:
                self._bar.close()
                self._bar = None

    def _advance(self, done: int) -> None:
        step = done - self.done
        self.done = done
        if self._bar is not None and step > 0:
            self._bar.update(step)
        if self._records and self._record is not None and (done % self._every == 0 or done == self.total):
            print(self._record(done, self.total or 0), file=self._stdout, flush=True)


class PhaseProgress:
    """One bar per phase of a command whose progress arrives as (phase, done, total) reports (``radarviz
    ablate``: preparing frames, then training runs): a new phase closes the last bar and opens its own.

    :meth:`emit` / :meth:`write` go through the current bar (records on stdout as :class:`ProgressBar`'s)."""

    def __init__(self, desc: str, *, units: dict[str, str] | None = None, mode: str | None = None,
                 stdout: IO[str] | None = None, stderr: IO[str] | None = None) -> None:
        self.desc, self._units, self._phase = desc, dict(units or {}), ""
        self._opts: dict[str, Any] = {"mode": mode, "stdout": stdout, "stderr": stderr}
        self.bar = ProgressBar(None, desc, **self._opts)

    def set(self, phase: str, done: int, total: int | None = None) -> None:
        """``done`` of ``total`` in ``phase`` (a phase other than the current one starts a new bar)."""
        if phase != self._phase:
            self.bar.close()
            self._phase = phase
            self.bar = ProgressBar(total, f"{self.desc} {phase}", unit=self._units.get(phase, "item"), **self._opts)
        self.bar.set(done, total)

    def emit(self, line: str) -> None:
        self.bar.emit(line)

    def write(self, line: str, file: IO[str] | None = None) -> None:
        self.bar.write(line, file)

    def close(self) -> None:
        self.bar.close()


_BAR_CLASS: list[type] = []


def _bar_class() -> type:
    """tqdm without its monitor thread (a bar refreshes on updates; no thread outlives a command)."""
    if not _BAR_CLASS:
        from tqdm import tqdm

        _BAR_CLASS.append(type("Bar", (tqdm,), {"monitor_interval": 0}))
    return _BAR_CLASS[0]


@contextmanager
def progress_bar(total: int | None, desc: str, *, unit: str = "frame", record: Record | None = None,
                 every: int = 1, initial: int = 0, mode: str | None = None,
                 stdout: IO[str] | None = None, stderr: IO[str] | None = None) -> Iterator[ProgressBar]:
    """A :class:`ProgressBar` for one phase of a command, closed when the block ends (also on an error).

    ``record(done, total)``: the machine-readable line of the command (``progress: 3/20``), printed on
    stdout every ``every`` items and at ``total`` when records are on. ``mode`` defaults to
    ``RADARVIZ_PROGRESS``; ``stdout`` / ``stderr`` to sys.stdout / sys.stderr (read when called)."""
    bar = ProgressBar(total, desc, unit=unit, record=record, every=every, initial=initial, mode=mode,
                      stdout=stdout, stderr=stderr)
    try:
        yield bar
    finally:
        bar.close()
