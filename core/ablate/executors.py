"""Where a study's runs execute, behind one small interface that the scheduler
(:func:`core.ablate.schedule.run_pending`) drives the same way for all of them:

* :class:`InlineExecutor` (``--parallel 0``, ``--quick``): in this process, one run after another;
* :class:`ProcessExecutor` (``--parallel N``): ``N`` child processes ``python -m core.ablate.worker``;
* :class:`RayExecutor` (``--ray auto|ADDRESS|local``): one Ray task per run with ``cpus`` CPUs
  (:func:`core.ablate.worker.run_task`), retried by Ray when its worker dies.

``submit(key, run_dir)`` hands a run over (at most ``slots`` at a time are handed); ``wait(timeout_s)``
returns the runs that ended since the last call (possibly none); ``stop()`` asks the running ones to
stop (they keep their checkpoints, ``--resume`` continues them); ``close()`` ends what is left. A run
ends as an :class:`Outcome`: its result record, or the line saying why it failed.

Ray is imported only by :class:`RayExecutor` (through :mod:`core.cluster.connect`).
"""

from __future__ import annotations

import contextlib
import math
import os
import signal
import subprocess
import sys
import time
import uuid
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Protocol

from core.ablate.results import load_result

__all__ = ["RunKey", "Outcome", "Executor", "InlineExecutor", "ProcessExecutor", "RayExecutor", "error_line"]

RunKey = tuple[str, int]  # (variant, seed)


@dataclass(frozen=True)
class Outcome:
    """How a run ended: ``record`` (its result.json) when it finished, else None and ``error``.
    ``task_s``: wall seconds from its hand-over to its end as the executor saw them (the run's own
    ``wall_s`` plus process or task start, imports and scheduling: the per-run overhead), of which
    ``queued_s`` waiting for a CPU (Ray tasks: handed over all at once, placed as CPUs free up)."""

    key: RunKey
    record: dict | None
    error: str = ""
    task_s: float = math.nan
    queued_s: float = 0.0


class Executor(Protocol):
    slots: int  # runs handed over at a time
    label: str  # where the runs execute, for the log and report.json

    def submit(self, key: RunKey, run_dir: Path) -> None: ...

    def wait(self, timeout_s: float) -> list[Outcome]: ...

    def started(self, key: RunKey) -> bool: ...

    def stop(self) -> None: ...

    def close(self) -> None: ...


def error_line(log: Path) -> str:
    """The last line of a run's log that looks like an error (else its last line)."""
    try:
        lines = [x.strip() for x in log.read_text(errors="replace").splitlines() if x.strip()]
    except OSError:
        return "no log"
    for x in reversed(lines):
        if "error" in x.lower() or x.startswith(("Traceback", "RuntimeError", "ValueError")):
            return x[:300]
    return lines[-1][:300] if lines else "no output"


def _exception_line(e: BaseException) -> str:
    first = str(e).splitlines()[0][:300] if str(e) else ""
    return f"{type(e).__name__}: {first}"


class InlineExecutor:
    """Runs in this process, one at a time: ``wait`` runs the next handed-over run to its end."""

    slots = 1
    label = "in-process"

    def __init__(self) -> None:
        self._queue: list[tuple[RunKey, Path]] = []
        self._stopped = False

    def submit(self, key: RunKey, run_dir: Path) -> None:
        self._queue.append((key, run_dir))

    def started(self, key: RunKey) -> bool:
        return True

    def wait(self, timeout_s: float) -> list[Outcome]:
        from core.ablate import worker  # looked up at the call: tests replace worker.run_one

        if not self._queue:
            return []
        if self._stopped:
            out, self._queue = [Outcome(k, None, "not run (study stopped)") for k, _ in self._queue], []
            return out
        key, rd = self._queue.pop(0)
        t0 = time.perf_counter()
        try:  # the run's own PROGRESS lines go to its log, as a child's do
            with open(rd / "run.log", "a") as logf, contextlib.redirect_stdout(logf):
                rec = worker.run_one(rd)
        except Exception as e:  # one failing run is reported, the others go on
            return [Outcome(key, None, _exception_line(e), time.perf_counter() - t0)]
        return [Outcome(key, rec, task_s=time.perf_counter() - t0)]

    def stop(self) -> None:
        self._stopped = True  # the run under way (if any) has ended: wait runs nothing more

    def close(self) -> None:
        self._queue.clear()


class ProcessExecutor:
    """``slots`` child processes at a time, ``threads`` torch threads each; stdout and stderr to run.log."""

    def __init__(self, slots: int, threads: int = 1, grace_s: float = 30.0) -> None:
        self.slots, self.threads, self.grace_s = slots, threads, grace_s
        self.label = f"{slots} local process{'es' if slots > 1 else ''}"
        self._active: dict[RunKey, tuple[subprocess.Popen, Any, Path]] = {}
        self._t0: dict[RunKey, float] = {}
        self._env = dict(os.environ, OMP_NUM_THREADS=str(threads), MKL_NUM_THREADS=str(threads))

    def submit(self, key: RunKey, run_dir: Path) -> None:
        logf = open(run_dir / "run.log", "a")
        p = subprocess.Popen([sys.executable, "-m", "core.ablate.worker", str(run_dir), str(self.threads)],
                             stdout=logf, stderr=subprocess.STDOUT, env=self._env, cwd=os.getcwd())
        self._active[key] = (p, logf, run_dir)
        self._t0[key] = time.perf_counter()

    def started(self, key: RunKey) -> bool:
        return key in self._active

    def wait(self, timeout_s: float) -> list[Outcome]:
        deadline = time.monotonic() + timeout_s
        while True:
            out = [self._end(k) for k, (p, _, _) in list(self._active.items()) if p.poll() is not None]
            if out or not self._active or time.monotonic() >= deadline:
                return out
            time.sleep(min(0.2, max(0.0, deadline - time.monotonic())))

    def _end(self, key: RunKey) -> Outcome:
        p, logf, rd = self._active.pop(key)
        logf.close()
        task_s = time.perf_counter() - self._t0.pop(key)
        rec = load_result(rd) if p.returncode == 0 else None
        if rec is not None:
            return Outcome(key, rec, task_s=task_s)
        return Outcome(key, None, f"exit {p.returncode}: {error_line(rd / 'run.log')}", task_s)

    def stop(self) -> None:
        for p, _, _ in self._active.values():
            if p.poll() is None:
                p.send_signal(signal.SIGTERM)  # each child writes its checkpoint and exits

    def close(self) -> None:
        self.stop()
        for key in list(self._active):
            p = self._active[key][0]
            try:
                p.wait(self.grace_s)
            except subprocess.TimeoutExpired:
                p.kill()
                p.wait()
            self._end(key)


class RayExecutor:
    """One Ray task per run (``cpus`` CPUs, as many torch threads), every run handed over at once so Ray
    places them as CPUs free up; a task whose worker dies is retried up to ``retries`` times (the retry
    trains from step 0: the same result). The cluster is joined (or, for ``local``, started) here and
    left (stopped) by :meth:`close`."""

    slots = 1 << 30

    def __init__(self, spec: Any, cpus: int = 1, retries: int = 3) -> None:
        from core.ablate.worker import run_task
        from core.cluster.connect import ray_cluster

        self._stack = contextlib.ExitStack()
        self.ray = self._stack.enter_context(ray_cluster(spec))
        self.label = f"ray {spec.label}"
        self.cpus, self.retries = cpus, retries
        self._remote = self.ray.remote(num_cpus=cpus, max_retries=retries, retry_exceptions=False)(run_task)
        self._token = uuid.uuid4().hex  # this submission: a second attempt under it is Ray's retry
        self._refs: dict[Any, tuple[RunKey, Path, float]] = {}
        self._handed: dict[RunKey, float] = {}  # time.time() of the hand-over, to compare with the task's start

    def submit(self, key: RunKey, run_dir: Path) -> None:
        ref = self._remote.remote(str(Path(run_dir).resolve()), self.cpus, self._token)
        self._refs[ref] = (key, Path(run_dir), time.perf_counter())
        self._handed[key] = time.time()

    def started(self, key: RunKey) -> bool:
        """Whether the task of ``key`` has begun on a worker (it wrote this submission's attempt.json)."""
        rd = next((rd for k, rd, _ in self._refs.values() if k == key), None)
        try:
            return rd is not None and self._token in (rd / "attempt.json").read_text()
        except OSError:
            return False

    def wait(self, timeout_s: float) -> list[Outcome]:
        if not self._refs:
            return []
        ready, _ = self.ray.wait(list(self._refs), num_returns=1, timeout=timeout_s)
        return [self._end(ref) for ref in ready]

    def _end(self, ref: Any) -> Outcome:
        key, _, t0 = self._refs.pop(ref)
        task_s, handed = time.perf_counter() - t0, self._handed.pop(key)
        try:
            rec = self.ray.get(ref)
        except self.ray.exceptions.TaskCancelledError:
            return Outcome(key, None, "cancelled (study stopped)", task_s)
        except self.ray.exceptions.RayError as e:  # the worker died more often than retried
            return Outcome(key, None, f"{type(e).__name__} after {self.retries} retries: "
                                      f"{(str(e).splitlines() or [''])[0][:250]}", task_s)
        if not isinstance(rec, dict):
            return Outcome(key, None, f"no result ({rec!r:.100})", task_s)
        queued_s = max(0.0, float(rec.pop("task_started", handed)) - handed)
        if rec.get("status") == "done":
            return Outcome(key, rec, task_s=task_s, queued_s=queued_s)
        return Outcome(key, None, str(rec.get("error", "no result")), task_s, queued_s)

    def stop(self) -> None:
        for ref in self._refs:
            self.ray.cancel(ref, force=True)  # the runs' checkpoints stay: --resume continues them

    def close(self) -> None:
        try:
            self.stop()
            self._refs.clear()
        finally:
            self._stack.close()
