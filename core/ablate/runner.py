"""The ablation runner: every variant x seed trained under the same budget, evaluated, reported.

Study folder (marked as radarviz's)::

    plan.json                  what is run (checked on --resume: the same plan or exit 2)
    cache/                     synthetic drives and prepared frames, shared by every run
    runs/<variant>/seed<k>/    run.json, run.log, train/ (core.train), result.json or failed.json
    report.json report.md metrics.png differences.png

Runs are child processes (``python -m core.ablate.worker``), ``parallel`` at a time with
``cpus_per_run`` (default one) thread each (on a shared 2-core CPU two single-thread processes beat one
process with two threads, and two independent runs beat two DDP ranks of one run: no all-reduce at
every step); ``parallel = 0`` runs them in this process one after another (tests, ``--quick``);
``cluster`` (``--ray``) runs each as a Ray task of ``cpus_per_run`` CPUs. The three are executors of
:mod:`core.ablate.executors` under the one scheduler of :mod:`core.ablate.schedule`. A run that fails is written to
``failed.json`` with its last error line and the others go on; the report lists it. ``resume``: runs
with a result are kept, the others run again (a run killed while training continues from its last
``checkpoint.pt``, see :mod:`core.ablate.worker`). SIGTERM stops the children (each writes its
checkpoint; Ray tasks are cancelled, their checkpoints stay) and ends the study with exit 143.

Progress: ``PROGRESS {json}`` lines on stdout with ``step`` / ``steps`` (optimiser steps of the whole
study), ``runs_done`` / ``runs`` and ``eta_s``, as ``core.train`` prints them for the app's jobs.
"""

from __future__ import annotations

import contextlib
import json
import math
import signal
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any, Callable

from core.ablate.executors import Executor, InlineExecutor, ProcessExecutor, RayExecutor
from core.ablate.prepare import prepare_frames, variant_config
from core.ablate.results import PENDING, load_result, run_dir, write_study_report
from core.ablate.schedule import StudyState, run_pending
from core.ablate.variants import BASELINE, VARIANTS
from core.config import Config, to_dict
from core.errors import DataError
from core.fsio import OWNED_MARKER, atomic_write, mark_owned, owned_kind

if TYPE_CHECKING:
    from core.cluster.connect import ClusterSpec

__all__ = ["Plan", "run_study", "report_finished", "study_runs", "write_run_json", "Stopped", "PROGRESS_PREFIX"]

PROGRESS_PREFIX = "PROGRESS "
_PLAN_KEYS = ("config", "variants", "seeds", "steps", "data", "val", "crop", "flip", "frame_stride", "val_stride")


@dataclass(frozen=True)
class Plan:
    """What a study runs. data / val: source specs (``core.sources.parse_spec`` dicts) with their
    display texts; crop: training crop of the baseline in px (None: whole grid); seeds: 0..seeds-1
    (``train.seed``)."""

    config: Config
    variants: list[str]
    seeds: int
    steps: int
    data: list[dict]
    val: list[dict]
    data_text: list[str] = field(default_factory=list)
    val_text: list[str] = field(default_factory=list)
    crop: int | None = None
    flip: bool = True
    frame_stride: int = 1
    val_stride: int = 1
    parallel: int = 1
    command: str = ""
    config_text: str = ""
    cluster: "ClusterSpec | None" = None  # --ray: runs as Ray tasks there (None: parallel processes)
    cpus_per_run: int = 1  # CPUs (torch threads) of one run: a child process's or a Ray task's

    def record(self) -> dict[str, Any]:
        return {"config": to_dict(self.config), "variants": list(self.variants), "seeds": self.seeds,
                "steps": self.steps, "data": self.data, "val": self.val, "crop": self.crop, "flip": self.flip,
                "frame_stride": self.frame_stride, "val_stride": self.val_stride}


def study_runs(plan: Plan) -> list[tuple[str, int]]:
    """(variant, seed) in the order they run: variant-major, the baseline's seeds first, so an
    interrupted study has complete seed sets (mean, spread and difference) for the variants it reached."""
    return [(v, s) for v in plan.variants for s in range(plan.seeds)]


def _prepare_folder(out: Path, plan: Plan, resume: bool) -> None:
    rec = plan.record()
    if out.exists() or out.is_symlink():
        if not resume:
            raise DataError("exists (pass --resume to continue the study there, or choose a new --out)", path=out)
        if owned_kind(out) != "ablation" or not (out / "plan.json").is_file():
            raise DataError(f"is not an ablation study radarviz wrote (no {OWNED_MARKER} / plan.json)", path=out)
        try:
            old = json.loads((out / "plan.json").read_text())
        except (OSError, ValueError) as e:
            raise DataError(f"plan.json cannot be read ({e})", path=out / "plan.json") from None
        diff = [k for k in _PLAN_KEYS if json.dumps(old.get(k), sort_keys=True) != json.dumps(rec[k], sort_keys=True)]
        if diff:
            raise DataError(f"holds a study with other settings ({', '.join(diff)} differ); use a new --out", path=out)
        return
    out.mkdir(parents=True)
    mark_owned(out, "ablation")
    atomic_write(out / "plan.json", json.dumps(rec, indent=1))


def _check(plan: Plan) -> None:
    for v in plan.variants:
        if v not in VARIANTS:
            raise DataError(f"unknown variant {v!r} (known: {', '.join(VARIANTS)})")
    if plan.variants[:1] != [BASELINE]:
        raise DataError("the first variant of a study must be the baseline")
    for v in plan.variants:  # every variant's config must be valid before anything runs
        cfg, crop = variant_config(plan, v, 0)
        if crop is not None and (crop % 16 or crop > cfg.grid.size_px):
            raise DataError(f"--crop {plan.crop} gives {crop} px for {v}: must be a multiple of 16 and at most "
                            f"the grid ({cfg.grid.size_px} px)")


def _executor(plan: Plan) -> Executor:
    """Where the runs execute: the Ray cluster of ``plan.cluster``, else ``plan.parallel`` processes
    (0: this process). One scheduler (:func:`core.ablate.schedule.run_pending`) drives each."""
    if plan.cluster is not None:
        return RayExecutor(plan.cluster, cpus=plan.cpus_per_run)
    if plan.parallel <= 0:
        return InlineExecutor()
    return ProcessExecutor(plan.parallel, threads=plan.cpus_per_run)


def run_study(plan: Plan, out: str | Path, *, resume: bool = False, emit: Callable[[dict], None] | None = None,
              log: Callable[[str], None] | None = None, tick: Callable[[int], None] | None = None) -> dict:
    """Run the study into ``out``; returns the summary (see :func:`core.ablate.report.summarize`).
    ``tick(runs finished)`` is called as runs end (the CLI's progress bar)."""
    out = Path(out)
    _check(plan)
    _prepare_folder(out, plan, resume)
    emit = emit or (lambda rec: print(PROGRESS_PREFIX + json.dumps(rec), flush=True))
    log = log or (lambda s: print(s, file=sys.stderr, flush=True))
    cache = out / "cache"
    t_study = time.perf_counter()
    todo = study_runs(plan)
    state = StudyState(out, len(todo), plan.steps)
    state.results = {k: rec for k in todo if (rec := load_result(run_dir(out, *k))) is not None}
    pending = [k for k in todo if k not in state.results]
    if resume and state.results:
        log(f"ablate: {len(state.results)} of {len(todo)} runs already done, {len(pending)} to run")

    def on_sigterm(signum: int, frame: Any) -> None:
        state.stop_requested = True  # the scheduler stops the runs at its next look

    if pending:
        with contextlib.closing(_executor(plan)) as ex:
            # after the executor: ray.init installs a SIGTERM handler of its own that aborts the process
            previous = signal.signal(signal.SIGTERM, on_sigterm) if _main_thread() else None
            try:
                log(f"ablate: preparing frames for {len(plan.variants)} variants; runs on {ex.label}")
                prepare_frames(plan, cache, emit, plan.parallel, plan.cluster)
                for v, s in pending:
                    write_run_json(plan, out, v, s, cache)
                run_pending(pending, ex, state, emit, log, tick)
            finally:
                if previous is not None:
                    signal.signal(signal.SIGTERM, previous)

    def missing(v: str, s: int) -> dict:
        err = state.failures.get((v, s), "not run (study stopped)" if state.stop_requested else "not run")
        return {"status": "failed", "variant": v, "seed": s, "error": err}

    summary = write_study_report(plan, out, todo, state.results, missing, time.perf_counter() - t_study)
    n_done = len(state.results)
    emit({"event": "done", "step": len(todo) * plan.steps, "steps": len(todo) * plan.steps, "runs_done": n_done,
          "runs": len(todo), "failed": len(todo) - n_done, "report": str(out / "report.md")})
    if state.stop_requested:
        raise Stopped()
    return summary


def report_finished(plan: Plan, out: str | Path) -> dict:
    """Write the report of the runs finished so far in the study folder ``out`` (which must hold this
    plan), running nothing; the others are listed as not finished. Returns the summary."""
    out = Path(out)
    if not (out / "plan.json").is_file():
        raise DataError("holds no ablation study (no plan.json) to report on", path=out)
    _prepare_folder(out, plan, resume=True)
    todo = study_runs(plan)
    results = {k: rec for k in todo if (rec := load_result(run_dir(out, *k))) is not None}

    def pending(v: str, s: int) -> dict:
        return {"status": PENDING, "variant": v, "seed": s, "error": "not finished when this report was written"}

    return write_study_report(plan, out, todo, results, pending, math.nan)


class Stopped(Exception):
    """The study was stopped by SIGTERM (the report of what finished is written)."""


def _main_thread() -> bool:
    import threading

    return threading.current_thread() is threading.main_thread()


def write_run_json(plan: Plan, out: Path, v: str, s: int, cache: Path) -> None:
    """The run.json of run (v, s): its config, the reference config, data and budget (core.ablate.worker reads it)."""
    cfg, crop = variant_config(plan, v, s)
    ref, _ = variant_config(plan, BASELINE, s)
    rd = run_dir(out, v, s)
    rd.mkdir(parents=True, exist_ok=True)
    (rd / "failed.json").unlink(missing_ok=True)
    atomic_write(rd / "run.json", json.dumps({
        "variant": v, "seed": s, "config": to_dict(cfg), "reference_config": to_dict(ref), "steps": plan.steps,
        "data": plan.data, "val": plan.val, "crop": crop, "flip": plan.flip, "frame_stride": plan.frame_stride,
        "val_stride": plan.val_stride, "cache": str(cache.resolve())}, indent=1))
