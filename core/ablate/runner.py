"""The ablation runner: every variant x seed trained under the same budget, evaluated, reported.

Study folder (marked as radarviz's)::

    plan.json                  what is run (checked on --resume: the same plan or exit 2)
    cache/                     synthetic drives and prepared frames, shared by every run
    runs/<variant>/seed<k>/    run.json, run.log, train/ (core.train), result.json or failed.json
    report.json report.md metrics.png differences.png

Runs are child processes (``python -m core.ablate.worker``), ``parallel`` at a time with one thread
each (on a shared 2-core CPU two single-thread processes beat one process with two threads, and two
independent runs beat two DDP ranks of one run: no all-reduce at every step); ``parallel = 0`` runs
them in this process one after another (tests, ``--quick``). A run that fails is written to
``failed.json`` with its last error line and the others go on; the report lists it. ``resume``: runs
with a result are kept, the others run again (a run killed while training continues from its last
``checkpoint.pt``, see :mod:`core.ablate.worker`). SIGTERM stops the children (each writes its
checkpoint) and ends the study with exit 143.

Progress: ``PROGRESS {json}`` lines on stdout with ``step`` / ``steps`` (optimiser steps of the whole
study), ``runs_done`` / ``runs`` and ``eta_s``, as ``core.train`` prints them for the app's jobs.
"""

from __future__ import annotations

import dataclasses
import json
import math
import os
import signal
import subprocess
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable

from core.ablate.results import PENDING, load_result, run_dir, write_study_report
from core.ablate.variants import BASELINE, VARIANTS, resized_px
from core.config import Config, to_dict
from core.errors import DataError
from core.fsio import OWNED_MARKER, atomic_write, mark_owned, owned_kind
from core.parsers import loads_json

__all__ = ["Plan", "run_study", "report_finished", "study_runs", "Stopped", "PROGRESS_PREFIX"]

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

    def record(self) -> dict[str, Any]:
        return {"config": to_dict(self.config), "variants": list(self.variants), "seeds": self.seeds,
                "steps": self.steps, "data": self.data, "val": self.val, "crop": self.crop, "flip": self.flip,
                "frame_stride": self.frame_stride, "val_stride": self.val_stride}


def study_runs(plan: Plan) -> list[tuple[str, int]]:
    """(variant, seed) in the order they run: variant-major, the baseline's seeds first, so an
    interrupted study has complete seed sets (mean, spread and difference) for the variants it reached."""
    return [(v, s) for v in plan.variants for s in range(plan.seeds)]


_run_dir = run_dir
_load_result = load_result


def _variant_config(plan: Plan, variant: str, seed: int) -> tuple[Config, int | None]:
    v = VARIANTS[variant]
    cfg = v.apply(plan.config)
    cfg = cfg.replace(train=dataclasses.replace(cfg.train, seed=int(seed)))
    crop = plan.crop
    if crop is not None:
        crop = min(resized_px(crop, v.crop_scale), cfg.grid.size_px)
    return cfg, crop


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


def _prepare_frames(plan: Plan, cache: Path, emit: Callable[[dict], None], workers: int) -> None:
    """Generate the drives and prepare every frame each distinct config needs, once, before the runs:
    one task per (config, source), spread over ``workers`` processes of one pool."""
    from core.data import FrameDataset

    configs: dict[str, Config] = {}
    for v in plan.variants:
        cfg, _ = _variant_config(plan, v, 0)
        prep = json.dumps({k: to_dict(getattr(cfg, k)) for k in ("grid", "norm", "accum", "labels", "freespace")},
                          sort_keys=True)
        configs.setdefault(prep, cfg)
    tasks = []
    for specs, stride in ((plan.data, plan.frame_stride), (plan.val, plan.val_stride)):
        for spec in specs:  # the drive is generated (and cached) once, before the configs need it
            FrameDataset([spec], plan.config, cache_dir=cache, frame_stride=stride).sequence(0)
        for cfg in configs.values():
            ds = FrameDataset(specs, cfg, cache_dir=cache, frame_stride=stride)
            by_source: dict[int, list[int]] = {}
            for i in range(len(ds)):
                path = ds.cache_path(i)
                if path is not None and not path.exists():
                    by_source.setdefault(ds.items[i][0], []).append(i)
            tasks += [(ds, idx) for idx in by_source.values()]
    n_frames, done = sum(len(idx) for _, idx in tasks), 0
    emit({"event": "prepare", "progress": 0.0, "frames": n_frames, "configs": len(configs)})
    if workers > 1 and len(tasks) > 1:
        import multiprocessing as mp

        with mp.get_context("spawn").Pool(min(workers, len(tasks))) as pool:
            for n in pool.imap_unordered(_prepare_task, tasks):
                done += n
                emit({"event": "prepare", "progress": 0.0, "prepared": done, "frames": n_frames})
    else:
        for task in tasks:
            done += _prepare_task(task)
            emit({"event": "prepare", "progress": 0.0, "prepared": done, "frames": n_frames})


def _prepare_task(job: tuple[Any, list[int]]) -> int:
    """Pool task: prepare (and cache) the frames ``idx`` of one dataset."""
    ds, idx = job
    for i in idx:
        ds.raw(i)
    return len(idx)


class _Stop:
    def __init__(self) -> None:
        self.requested = False
        self.children: list[subprocess.Popen] = []

    def handle(self, signum: int, frame: Any) -> None:
        self.requested = True
        for p in self.children:
            if p.poll() is None:
                p.send_signal(signal.SIGTERM)


def _last_step(run_dir: Path) -> int:
    path = run_dir / "train" / "metrics.jsonl"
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


def _error_line(log: Path) -> str:
    try:
        lines = [x.strip() for x in log.read_text(errors="replace").splitlines() if x.strip()]
    except OSError:
        return "no log"
    for x in reversed(lines):
        if "error" in x.lower() or x.startswith(("Traceback", "RuntimeError", "ValueError")):
            return x[:300]
    return lines[-1][:300] if lines else "no output"


def run_study(plan: Plan, out: str | Path, *, resume: bool = False,
              emit: Callable[[dict], None] | None = None, log: Callable[[str], None] | None = None) -> dict:
    """Run the study into ``out``; returns the summary (see :func:`core.ablate.report.summarize`)."""
    out = Path(out)
    for v in plan.variants:
        if v not in VARIANTS:
            raise DataError(f"unknown variant {v!r} (known: {', '.join(VARIANTS)})")
    if plan.variants[:1] != [BASELINE]:
        raise DataError("the first variant of a study must be the baseline")
    for v in plan.variants:  # every variant's config must be valid before anything runs
        cfg, crop = _variant_config(plan, v, 0)
        if crop is not None and (crop % 16 or crop > cfg.grid.size_px):
            raise DataError(f"--crop {plan.crop} gives {crop} px for {v}: must be a multiple of 16 and at most "
                            f"the grid ({cfg.grid.size_px} px)")
    _prepare_folder(out, plan, resume)
    emit = emit or (lambda rec: print(PROGRESS_PREFIX + json.dumps(rec), flush=True))
    log = log or (lambda s: print(s, file=sys.stderr, flush=True))
    cache = out / "cache"
    t_study = time.perf_counter()
    todo = study_runs(plan)
    total_steps = len(todo) * plan.steps
    results: dict[tuple[str, int], dict] = {}
    for v, s in todo:
        rd = _run_dir(out, v, s)
        rec = _load_result(rd)
        if rec is not None:
            results[(v, s)] = rec
    pending = [k for k in todo if k not in results]
    if resume and results:
        log(f"ablate: {len(results)} of {len(todo)} runs already done, {len(pending)} to run")
    stop = _Stop()
    previous = signal.signal(signal.SIGTERM, stop.handle) if _main_thread() else None
    try:
        if pending:
            log(f"ablate: preparing frames for {len(plan.variants)} variants")
            _prepare_frames(plan, cache, emit, plan.parallel)
        for v, s in pending:
            _write_run_json(plan, out, v, s, cache)
        t_runs = time.perf_counter()
        failures: dict[tuple[str, int], str] = {}
        if plan.parallel <= 0:
            _run_inline(pending, out, results, failures, emit, log, total_steps, len(todo), plan, t_runs)
        else:
            _run_children(pending, out, results, failures, emit, log, total_steps, len(todo), plan, t_runs, stop)
    finally:
        if previous is not None:
            signal.signal(signal.SIGTERM, previous)
    def missing(v: str, s: int) -> dict:
        err = failures.get((v, s), "not run (study stopped)" if stop.requested else "not run")
        return {"status": "failed", "variant": v, "seed": s, "error": err}

    summary = write_study_report(plan, out, todo, results, missing, time.perf_counter() - t_study)
    emit({"event": "done", "step": total_steps, "steps": total_steps, "runs_done": len(results),
          "runs": len(todo), "failed": len(todo) - len(results), "report": str(out / "report.md")})
    if stop.requested:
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


def _write_run_json(plan: Plan, out: Path, v: str, s: int, cache: Path) -> None:
    cfg, crop = _variant_config(plan, v, s)
    ref, _ = _variant_config(plan, BASELINE, s)
    rd = _run_dir(out, v, s)
    rd.mkdir(parents=True, exist_ok=True)
    (rd / "failed.json").unlink(missing_ok=True)
    atomic_write(rd / "run.json", json.dumps({
        "variant": v, "seed": s, "config": to_dict(cfg), "reference_config": to_dict(ref), "steps": plan.steps,
        "data": plan.data, "val": plan.val, "crop": crop, "flip": plan.flip, "frame_stride": plan.frame_stride,
        "val_stride": plan.val_stride, "cache": str(cache.resolve())}, indent=1))


def _progress(emit: Callable[[dict], None], results: dict[tuple[str, int], dict], running_steps: int, total_steps: int, n_runs: int, steps: int, t0: float,
              done_at_start: int, current: str) -> None:
    done_steps = len(results) * steps + running_steps
    new = done_steps - done_at_start * steps
    el = time.perf_counter() - t0
    eta = (total_steps - done_steps) * el / new if new > 0 else None
    emit({"event": "run", "run": current, "step": done_steps, "steps": total_steps, "runs_done": len(results),
          "runs": n_runs, "eta_s": None if eta is None else round(eta, 1)})


def _finished(log: Callable[[str], None], v: str, s: int, rec: dict) -> None:
    m = rec["metrics"]
    log(f"ablate: {v} seed {s} done in {rec['wall_s']:.0f} s, {rec.get('cpu_s', 0.0):.0f} CPU s (train "
        f"{rec['train_s']:.0f} s, eval {rec['eval_s']:.0f} s): mAP {m['map']:.3f}, vehicle AP {m['ap_vehicle']:.3f}, free-space IoU "
        f"{m['fs_iou']:.3f}")


def _fail(out: Path, v: str, s: int, err: str, failures: dict[tuple[str, int], str],
          log: Callable[[str], None]) -> None:
    failures[(v, s)] = err
    atomic_write(_run_dir(out, v, s) / "failed.json", json.dumps({"variant": v, "seed": s, "error": err}))
    log(f"ablate: {v} seed {s} FAILED: {err}")


def _run_inline(pending: list[tuple[str, int]], out: Path, results: dict[tuple[str, int], dict],
                failures: dict[tuple[str, int], str], emit: Callable[[dict], None], log: Callable[[str], None],
                total_steps: int, n_runs: int, plan: Plan, t0: float) -> None:
    import contextlib

    from core.ablate.worker import run_one

    start = len(results)
    for v, s in pending:
        _progress(emit, results, 0, total_steps, n_runs, plan.steps, t0, start, f"{v}/seed{s}")
        rd = _run_dir(out, v, s)
        try:  # the run's own PROGRESS lines go to its log, as a child's do
            with open(rd / "run.log", "a") as logf, contextlib.redirect_stdout(logf):
                rec = run_one(rd)
        except Exception as e:  # one failing run is reported, the others go on
            _fail(out, v, s, f"{type(e).__name__}: {str(e).splitlines()[0][:300] if str(e) else ''}", failures, log)
            continue
        results[(v, s)] = rec
        _finished(log, v, s, rec)
    _progress(emit, results, 0, total_steps, n_runs, plan.steps, t0, start, "")


def _run_children(pending: list[tuple[str, int]], out: Path, results: dict[tuple[str, int], dict],
                  failures: dict[tuple[str, int], str], emit: Callable[[dict], None], log: Callable[[str], None],
                  total_steps: int, n_runs: int, plan: Plan, t0: float, stop: _Stop) -> None:
    queue = list(pending)
    active: dict[tuple[str, int], tuple[subprocess.Popen, Any]] = {}
    start = len(results)
    env = dict(os.environ, OMP_NUM_THREADS="1", MKL_NUM_THREADS="1")
    last = ""
    while queue or active:
        while queue and len(active) < plan.parallel and not stop.requested:
            v, s = queue.pop(0)
            rd = _run_dir(out, v, s)
            logf = open(rd / "run.log", "a")
            p = subprocess.Popen([sys.executable, "-m", "core.ablate.worker", str(rd), "1"], stdout=logf,
                                 stderr=subprocess.STDOUT, env=env, cwd=os.getcwd())
            stop.children.append(p)
            active[(v, s)] = (p, logf)
        if stop.requested and not active:
            break
        time.sleep(1.0)
        for key in list(active):
            p, logf = active[key]
            rc = p.poll()
            if rc is None:
                continue
            logf.close()
            del active[key]
            stop.children.remove(p)
            v, s = key
            rec = _load_result(_run_dir(out, v, s)) if rc == 0 else None
            if rec is not None:
                results[key] = rec
                _finished(log, v, s, rec)
            elif not stop.requested:
                _fail(out, v, s, f"exit {rc}: {_error_line(_run_dir(out, v, s) / 'run.log')}", failures, log)
        running = sum(_last_step(_run_dir(out, v, s)) for v, s in active)
        names = ",".join(f"{v}/seed{s}" for v, s in active)
        line = f"{len(results)}|{running}|{names}"
        if line != last:
            last = line
            _progress(emit, results, running, total_steps, n_runs, plan.steps, t0, start, names)
