"""core.progress: one bar on stderr for people, the machine-readable records on stdout for programs."""

from __future__ import annotations

import io
import threading

import pytest

from core.progress import ProgressBar, progress_bar, progress_mode


class _Tty(io.StringIO):
    """A captured stream that says it is a terminal."""

    def isatty(self) -> bool:
        return True


def _record(i: int, n: int) -> str:
    return f"progress: {i}/{n}"


def _bar_lines(text: str) -> list[str]:
    """Lines of a captured stderr (a tqdm bar refreshes in place with carriage returns)."""
    return [line for line in text.split("\n") if line.strip()]


def test_terminal_gets_one_bar_and_no_record_lines():
    out, err = _Tty(), _Tty()
    with progress_bar(200, "eval", record=_record, mode="auto", stdout=out, stderr=err) as bar:
        for _ in range(200):
            bar.update()
    assert bar.shows_bar and not bar.prints_records
    assert out.getvalue() == ""  # no per-frame lines on a terminal
    lines = _bar_lines(err.getvalue())
    assert len(lines) == 1, lines  # one bar, refreshed in place
    assert "eval" in lines[0] and "200/200" in lines[0].split("\r")[-1]


def test_a_pipe_gets_the_records_unchanged_and_no_bar():
    out, err = io.StringIO(), io.StringIO()
    with progress_bar(5, "sweep", record=_record, mode="auto", stdout=out, stderr=err) as bar:
        for i in range(1, 6):
            bar.tick(i, 5)
    assert not bar.shows_bar and bar.prints_records
    assert err.getvalue() == ""
    assert out.getvalue().splitlines() == [f"progress: {i}/5" for i in range(1, 6)]


def test_every_thins_the_records_and_keeps_the_last():
    out = io.StringIO()
    with progress_bar(25, "review", record=_record, every=10, mode="lines", stdout=out, stderr=_Tty()) as bar:
        for i in range(1, 26):
            bar.set(i)
    assert not bar.shows_bar
    assert out.getvalue().splitlines() == ["progress: 10/25", "progress: 20/25", "progress: 25/25"]


def test_bar_mode_draws_on_a_captured_stream_and_off_draws_nothing():
    err = io.StringIO()
    with progress_bar(50, "train", unit="step", mode="bar", stdout=io.StringIO(), stderr=err) as bar:
        bar.update(50)
    assert len(_bar_lines(err.getvalue())) == 1 and "50/50" in err.getvalue()
    out, err = _Tty(), _Tty()
    with progress_bar(50, "train", record=_record, mode="off", stdout=out, stderr=err) as bar:
        bar.update(50)
    assert out.getvalue() == "" and err.getvalue() == ""


def test_set_never_moves_back_and_takes_a_new_total():
    out = io.StringIO()
    bar = ProgressBar(None, "x", record=_record, mode="lines", stdout=out, stderr=io.StringIO())
    bar.set(3, 10)
    bar.set(2)  # an out-of-order report
    assert (bar.done, bar.total) == (3, 10)
    bar.close()
    assert out.getvalue().splitlines() == ["progress: 3/10", "progress: 3/10"]


def test_write_keeps_the_bar_one_line():
    out, err = _Tty(), _Tty()
    with progress_bar(4, "train", mode="bar", stdout=out, stderr=err) as bar:
        for _ in range(4):
            bar.update()
            bar.write('PROGRESS {"step": 1}')
    assert out.getvalue().splitlines() == ['PROGRESS {"step": 1}'] * 4
    assert len(_bar_lines(err.getvalue())) == 1


def test_updates_from_threads_all_count():
    with progress_bar(400, "tasks", mode="off") as bar:
        threads = [threading.Thread(target=lambda: [bar.update() for _ in range(100)]) for _ in range(4)]
        for t in threads:
            t.start()
        for t in threads:
            t.join()
    assert bar.done == 400


@pytest.mark.parametrize("value, mode", [("bar", "bar"), (" LINES ", "lines"), ("nonsense", "auto"), ("", "auto")])
def test_mode_from_the_environment(monkeypatch, value, mode):
    monkeypatch.setenv("RADARVIZ_PROGRESS", value)
    assert progress_mode() == mode
