"""Leak check for the whole suite: a test (and a test module) must end every thread and child process it
started.

Loaded by tests/conftest.py as a pytest plugin. Two autouse fixtures compare ``threading.enumerate()`` and
this process's children (psutil, recursive) before and after: one per test, one per module (module-scoped
fixtures such as a started app or a browser are torn down after the module's last test). What is still
there after a grace period fails the test with its name (thread name and target, child pid and command
line). A test that uses a longer-lived fixture of the project (a started app, a browser) is checked at
its module's end instead: what such a fixture's object starts while serving the test lives as long as
the fixture; what is still there when the module ends fails it, naming the test it appeared in. The terminal summary prints what was left after the whole run (the number the issue asks for).

Threads and processes that exist before the first test (pytest's own, the interpreter's) and native
threads without a Python ``Thread`` object (OpenMP, OpenVINO pools, which live as long as the process)
are not counted; the summary prints the process's OS thread count beside for reference.
"""

from __future__ import annotations

import os
import threading
import time
from collections.abc import Iterator
from typing import Any

import psutil
import pytest

GRACE_S = float(os.environ.get("RADARVIZ_LEAK_GRACE_S", "3.0"))  # a thread told to stop may take a moment


def _children() -> dict[tuple[int, float], str]:
    """(pid, create time) -> command line of every descendant process, zombies included (not reaped)."""
    out: dict[tuple[int, float], str] = {}
    for p in psutil.Process().children(recursive=True):
        try:
            out[(p.pid, p.create_time())] = f"pid {p.pid} [{p.status()}] " + " ".join(p.cmdline()[:6])[:200]
        except psutil.Error:  # ended between the listing and the look
            continue
    return out


def _describe(t: threading.Thread) -> str:
    target = getattr(t, "_target", None)
    where = getattr(target, "__qualname__", None) or type(t).__name__
    mod = getattr(target, "__module__", None)
    return f"thread {t.name!r} ({mod + '.' if mod else ''}{where}, daemon={t.daemon})"


_REPORTED: set[Any] = set()  # threads and child keys a test already failed for: the module does not repeat them
_STARTED_BY: dict[Any, str] = {}  # thread or child key -> the test it appeared in (checked at its module's end)


def _left(threads_before: set[threading.Thread], kids_before: dict, grace_s: float) -> dict[Any, str]:
    """What appeared since ``*_before`` and is still alive after up to ``grace_s`` seconds: key -> description."""
    deadline = time.monotonic() + grace_s
    while True:
        threads = [t for t in threading.enumerate()
                   if t not in threads_before and t not in _REPORTED and t.is_alive()]
        kids = {k: v for k, v in _children().items() if k not in kids_before and k not in _REPORTED}
        if (not threads and not kids) or time.monotonic() >= deadline:
            return {**{t: _describe(t) for t in threads}, **{k: f"child process {v}" for k, v in kids.items()}}
        time.sleep(0.05)


def _end_resource_tracker() -> None:
    """multiprocessing's resource tracker is one process per interpreter, started by the first use of the
    spawn or forkserver start methods (torch.multiprocessing.spawn in the DDP test) and meant to live until
    the interpreter exits; multiprocessing starts it again when it is needed. Stopped after each test (it
    then reports semaphores or shared memory left unreleased), so it is neither blamed on a test nor left
    at the end of the run."""
    from multiprocessing import resource_tracker

    rt = resource_tracker._resource_tracker
    if getattr(rt, "_pid", None) is not None:
        rt._stop()


def _fail(what: str, left: dict[Any, str]) -> None:
    _REPORTED.update(left)
    lines = [v + (f" (appeared during {_STARTED_BY[k]})" if k in _STARTED_BY else "") for k, v in left.items()]
    pytest.fail(f"{what} left {len(left)} worker(s) running:\n  " + "\n  ".join(lines), pytrace=False)


def _shares_a_fixture(item: Any) -> bool:
    """True when the test uses one of the project's fixtures that outlive it (module, class, package or
    session scope: a started app, a browser). Workers such a fixture's object starts while serving this
    test (viser's callback pool, a page's connection) legitimately live until that fixture ends, so
    they are checked at the end of the module instead, naming this test."""
    info = getattr(item, "_fixtureinfo", None)
    for defs in (info.name2fixturedefs.values() if info is not None else ()):
        d = defs[-1]
        mod = getattr(d.func, "__module__", "") or ""
        if d.scope != "function" and not mod.startswith(("_pytest", "tests.leaks", "pytest")):
            return True
    return False


@pytest.fixture(autouse=True, scope="module")
def _no_leaked_workers_module(request: Any) -> Iterator[None]:
    threads_before, kids_before = set(threading.enumerate()), _children()
    yield
    _end_resource_tracker()
    left = _left(threads_before, kids_before, GRACE_S)
    if left:
        _fail(f"module {request.module.__name__}", left)


@pytest.fixture(autouse=True)
def _no_leaked_workers(request: Any) -> Iterator[None]:
    threads_before, kids_before = set(threading.enumerate()), _children()
    yield
    _end_resource_tracker()
    if _shares_a_fixture(request.node):
        for k in _left(threads_before, kids_before, 0.0):
            _STARTED_BY.setdefault(k, request.node.nodeid)
        return
    left = _left(threads_before, kids_before, GRACE_S)
    if left:
        _fail(f"test {request.node.nodeid}", left)


_START: dict[str, Any] = {}


def pytest_sessionstart(session: Any) -> None:
    _START["threads"], _START["kids"] = set(threading.enumerate()), _children()


def pytest_terminal_summary(terminalreporter: Any) -> None:
    if not _START:
        return
    threads = [t for t in threading.enumerate() if t not in _START["threads"] and t.is_alive()]
    kids = {k: v for k, v in _children().items() if k not in _START["kids"]}
    tr = terminalreporter
    tr.write_sep("-", "workers left after the run")
    tr.write_line(f"python threads started during the run and still alive: {len(threads)}; child processes: "
                  f"{len(kids)}; OS threads of this process: {psutil.Process().num_threads()}")
    for line in [_describe(t) for t in threads] + list(kids.values()):
        tr.write_line("  " + line)
