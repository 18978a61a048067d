"""The one scheduler of a study's runs: hand the pending runs to an executor
(:mod:`core.ablate.executors`: in this process, child processes, or Ray tasks), collect each run's
outcome as it ends, record failures, report progress, stop on request.

Progress: ``emit`` gets ``{"event": "run", "run": names, "step", "steps", "runs_done", "runs",
"eta_s"}`` whenever the finished runs or the running steps change (``step`` / ``steps``: optimiser
steps of the whole study, the running runs' steps read from their ``train/metrics.jsonl``); ``tick``
(the CLI's tqdm bar) gets the number of finished runs.
"""

from __future__ import annotations

import json
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable

from core.ablate.executors import Executor, Outcome, RunKey
from core.ablate.results import run_dir
from core.fsio import atomic_write
from core.parsers import loads_json

__all__ = ["StudyState", "run_pending", "last_step"]


@dataclass
class StudyState:
    """What the scheduler updates: finished runs' records and failed runs' error lines, by (variant, seed).
    ``stop_requested`` is set by the SIGTERM handler of the runner (read between waits)."""

    out: Path
    n_runs: int
    steps: int  # optimiser steps per run
    results: dict[RunKey, dict] = field(default_factory=dict)
    failures: dict[RunKey, str] = field(default_factory=dict)
    stop_requested: bool = False


def last_step(rd: Path) -> int:
    """The last optimiser step a run logged (0 when none)."""
    path = rd / "train" / "metrics.jsonl"
    try:
        with open(path, "rb") as f:
            f.seek(max(0, path.stat().st_size - 4096))
            tail = f.read().decode(errors="replace").splitlines()
    except OSError:
        return 0
    for line in reversed(tail):
        try:
            return int(loads_json(line, path)["step"])
        except (ValueError, KeyError, TypeError):  # DataError is a ValueError
            continue
    return 0


def _finished(log: Callable[[str], None], key: RunKey, rec: dict) -> None:
    m = rec["metrics"]
    log(f"ablate: {key[0]} seed {key[1]} done in {rec['wall_s']:.0f} s, {rec.get('cpu_s', 0.0):.0f} CPU s (train "
        f"{rec['train_s']:.0f} s, eval {rec['eval_s']:.0f} s): mAP {m['map']:.3f}, vehicle AP "
        f"{m['ap_vehicle']:.3f}, free-space IoU {m['fs_iou']:.3f}")


def _record(state: StudyState, o: Outcome, log: Callable[[str], None]) -> None:
    if o.record is not None:  # report.json lists the run with its task time (result.json stays the run's own)
        state.results[o.key] = dict(o.record, task_s=round(o.task_s, 2), queued_s=round(o.queued_s, 2))
        _finished(log, o.key, o.record)
    elif not state.stop_requested:  # a run stopped on request is "not run", not failed
        v, s = o.key
        state.failures[o.key] = o.error
        atomic_write(run_dir(state.out, v, s) / "failed.json", json.dumps({"variant": v, "seed": s, "error": o.error}))
        log(f"ablate: {v} seed {s} FAILED: {o.error}")


def run_pending(pending: list[RunKey], executor: Executor, state: StudyState, emit: Callable[[dict], None],
                log: Callable[[str], None], tick: Callable[[int], None] | None = None) -> None:
    """Run ``pending`` on ``executor`` until each has an outcome (or, after a stop request, until the
    running ones have ended); outcomes go into ``state``."""
    queue, active = list(pending), list[RunKey]()
    t0, start = time.perf_counter(), len(state.results)
    total = state.n_runs * state.steps
    last, stopping = "", False
    while queue or active:
        while queue and len(active) < executor.slots and not state.stop_requested:
            key = queue.pop(0)
            executor.submit(key, run_dir(state.out, *key))
            active.append(key)
        if state.stop_requested and not stopping:
            stopping = True
            queue.clear()
            executor.stop()
        if not active:
            break
        running = sum(last_step(run_dir(state.out, *k)) for k in active)
        names = ",".join(f"{v}/seed{s}" for v, s in active if executor.started((v, s)))
        line = f"{len(state.results)}|{running}|{names}"
        if line != last:
            last = line
            done = len(state.results) * state.steps + running
            new, el = done - start * state.steps, time.perf_counter() - t0
            eta = (total - done) * el / new if new > 0 else None
            emit({"event": "run", "run": names, "step": done, "steps": total, "runs_done": len(state.results),
                  "runs": state.n_runs, "eta_s": None if eta is None else round(eta, 1)})
        for o in executor.wait(1.0):
            active.remove(o.key)
            _record(state, o, log)
            if tick is not None:
                tick(len(state.results))
