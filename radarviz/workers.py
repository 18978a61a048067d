"""Workers: the threads and services one owner (the app) started, stopped together.

Whoever starts a thread owns it and stops it. The app holds one :class:`Workers`; panels start their
background work through it (``app.workers.start(...)``) instead of ``threading.Thread(...).start()``, and
services with their own ``close()`` (the job supervisor, the state writer, the pipeline's prefetcher)
are registered with :meth:`Workers.add`. :meth:`Workers.stop` then, in one call:

1. sets every thread's cancel event (a worker polls it between steps: a sweep value, a frame, a wait),
2. joins every thread until the deadline,
3. closes the registered services, newest first (each gets what is left of the timeout),

and returns the names of what is still running at the deadline (also logged), so ``App.stop()`` ends in
bounded time and says what did not. A thread that runs one long native call (an inference session being
timed) cannot be interrupted inside it; it sees the cancel event after the call and exits.
"""

from __future__ import annotations

import logging
import threading
import time
from dataclasses import dataclass, field
from typing import Any, Callable

__all__ = ["Worker", "Workers"]

log = logging.getLogger(__name__)


@dataclass
class Worker:
    """One thread of an owner: ``cancel`` is set when the owner stops (or the starter cancels it)."""

    thread: threading.Thread
    cancel: threading.Event = field(default_factory=threading.Event)

    @property
    def name(self) -> str:
        return self.thread.name

    def alive(self) -> bool:
        return self.thread.is_alive()

    def join(self, timeout: float | None = None) -> bool:
        """Wait for the thread; True when it ended."""
        if self.thread is not threading.current_thread():
            self.thread.join(timeout)
        return not self.thread.is_alive()


class Workers:
    """The threads and closable services of one owner; :meth:`stop` cancels and joins them all."""

    def __init__(self, owner: str = "radarviz") -> None:
        self.owner = owner
        self._lock = threading.Lock()
        self._workers: list[Worker] = []
        self._services: list[tuple[str, Callable[[float], Any]]] = []
        self._stopped = False

    def start(self, target: Callable[..., Any], *args: Any, name: str,
              cancel: threading.Event | None = None) -> Worker:
        """Start ``target(*args)`` in a daemon thread named ``name``, owned here. ``cancel``: the event the
        target watches (a new one when None; pass the target's own when it takes one in ``args``).
        After :meth:`stop` nothing starts (a draw still finishing on an app that is ending may ask): the
        worker comes back cancelled and never run."""
        w = Worker(threading.Thread(target=target, args=args, name=name, daemon=True), cancel or threading.Event())
        with self._lock:
            if self._stopped:
                log.debug("%s is stopping: %s not started", self.owner, name)
                w.cancel.set()
                return w
            self._workers = [x for x in self._workers if x.alive()]  # ended ones need no join
            self._workers.append(w)
        w.thread.start()
        return w

    def add(self, name: str, close: Callable[[float], Any]) -> None:
        """Register a service that :meth:`stop` closes by calling ``close(timeout_s)``."""
        with self._lock:
            self._services.append((name, close))

    @property
    def stopping(self) -> bool:
        return self._stopped

    def running(self) -> list[str]:
        """Names of the threads started here that are still alive."""
        with self._lock:
            return [w.name for w in self._workers if w.alive()]

    def stop(self, timeout: float = 10.0) -> list[str]:
        """Cancel every thread, join them, then close every service (newest first); all within
        ``timeout`` seconds (a service gets at least 1 s even when a thread used the rest). Returns what
        was still running at the deadline (empty when all ended). Nothing starts here afterwards."""
        deadline = time.monotonic() + timeout
        with self._lock:
            self._stopped = True
            workers, services = list(self._workers), list(reversed(self._services))
            self._services = []
        for w in workers:
            w.cancel.set()
        for w in workers:
            w.join(max(0.0, deadline - time.monotonic()))
        left: list[str] = []
        for name, close in services:
            try:
                close(max(1.0, deadline - time.monotonic()))
            except Exception:  # one failing service must not keep the others open
                log.exception("closing %s failed", name)
                left.append(name)
        me = threading.current_thread()  # a worker that stops its owner (a session switch) is not waited for
        left = [w.name for w in workers if w.alive() and w.thread is not me] + left
        if left:
            log.warning("%s: still running %.0f s after stop: %s", self.owner, timeout, ", ".join(left))
        return left
