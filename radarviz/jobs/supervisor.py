"""Job supervisor: child processes launched from the app, one at a time per session.

A job is ``python -m radarviz.cli KIND ...`` (or any argv, for tests) run in its own process group,
with stdout and stderr going to ``job.log`` in its folder (training: ``<session>/runs/<id>/``, where
the model dropdown finds checkpoints; other jobs: ``<session>/jobs/<id>/``). The folder also holds
``job.json`` (status, argv, times; rewritten atomically) and whatever the child writes (checkpoints,
reports). A monitor thread polls the folder (radarviz.jobs.protocol); nothing here blocks viser's
event loop.

ETA = elapsed since the first progress report x (1 - p) / (p - p_first). Cancel: SIGTERM to the
process group, SIGKILL after ``grace_s`` (``train_grace_s`` for train jobs: core.train finishes its
step, writes its final checkpoint and exits by itself); a second Cancel of a job sends SIGKILL at
once. A job that exits non-zero is "failed" with ``error`` = the last meaningful line of its log (the
exception or ``error:`` line) and the log tail kept.
"""

from __future__ import annotations

import json
import logging
import os
import re
import signal
import subprocess
import sys
import threading
import time
import uuid
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable

from core.errors import DataError
from core.fsio import atomic_write, mark_owned
from radarviz.jobs.protocol import NOT_CURVES, parse_progress_line, progress_of, read_metrics

__all__ = ["Job", "JobRunner", "find_outputs", "python_argv"]

log = logging.getLogger(__name__)

_CKPT_NAMES = ("final.pt", "model.pt", "last.pt", "best.pt")


def find_outputs(job_dir: Path) -> tuple[Path | None, Path | None]:
    """(checkpoint, report.md) a job left in its folder (newest; None when absent)."""
    pts = [p for p in job_dir.rglob("*.pt") if p.is_file()]
    ckpt = None
    if pts:
        named = [p for p in pts if p.name in _CKPT_NAMES]
        pool = named or pts
        ckpt = max(pool, key=lambda p: (p.stat().st_mtime, -_CKPT_NAMES.index(p.name) if p.name in _CKPT_NAMES else 0))
    reports = [p for p in job_dir.rglob("report.md") if p.is_file()]
    report = max(reports, key=lambda p: p.stat().st_mtime) if reports else None
    return ckpt, report


@dataclass
class Job:
    """One job. status: queued | running | done | failed | cancelled. progress 0..1; eta_s None when unknown.

    curves: name -> list of (step, value) from metrics.jsonl (losses per head, task weights).
    """

    id: str
    kind: str
    argv: list[str]
    dir: Path
    preset: str = ""
    status: str = "queued"
    progress: float = 0.0
    eta_s: float | None = None
    created: float = field(default_factory=time.time)
    started: float | None = None
    ended: float | None = None
    returncode: int | None = None
    error: str | None = None
    checkpoint: str | None = None
    report: str | None = None
    curves: dict[str, list[tuple[float, float]]] = field(default_factory=dict)
    log_tail: list[str] = field(default_factory=list)
    env: dict[str, str] = field(default_factory=dict)
    cluster: str | None = None  # the Ray cluster it runs on (--ray ADDRESS), None: this machine
    _proc: subprocess.Popen | None = field(default=None, repr=False)
    _cancel_at: float | None = field(default=None, repr=False)
    _metrics_pos: dict = field(default_factory=dict, repr=False)
    _first_progress: tuple[float, float] | None = field(default=None, repr=False)
    _settled: threading.Event = field(default_factory=threading.Event, repr=False)  # finished + hooks run

    @property
    def log_path(self) -> Path:
        return self.dir / "job.log"

    @property
    def finished(self) -> bool:
        return self.status in ("done", "failed", "cancelled")

    def summary(self) -> dict[str, Any]:
        return {"id": self.id, "kind": self.kind, "preset": self.preset, "argv": self.argv, "status": self.status,
                "progress": self.progress, "created": self.created, "started": self.started, "ended": self.ended,
                "returncode": self.returncode, "error": self.error, "checkpoint": self.checkpoint,
                "report": self.report, "cluster": self.cluster}


Listener = Callable[[Job], None]


class JobRunner:
    """Queue and run jobs of one session; a monitor thread polls every ``poll_s`` seconds.

    ``submit(kind, argv, ...)`` -> Job (queued; starts when the previous one ends). ``cancel(id)``.
    Listeners ``fn(job)`` are called from the monitor thread on every change (progress, status).
    ``on_finish`` hooks ``fn(job)`` run once when a job ends (e.g. add its checkpoint to the dropdown).
    """

    def __init__(self, session_dir: str | Path, *, poll_s: float = 0.25, grace_s: float = 3.0,
                 train_grace_s: float = 120.0, log_lines: int = 40, cluster: str | None = None) -> None:
        self.session_dir = Path(session_dir)
        self.cluster = cluster  # [cluster] address: commands that take --ray get it (radarviz.jobs.cluster)
        self.jobs_dir = self.session_dir / "jobs"
        self.poll_s, self.grace_s, self.log_lines = poll_s, grace_s, log_lines
        self.train_grace_s = train_grace_s
        self.jobs: list[Job] = []
        self._lock = threading.RLock()
        self._listeners: list[Listener] = []
        self._finish_hooks: list[Listener] = []
        self._stop = threading.Event()
        self._wake = threading.Event()
        self._thread = threading.Thread(target=self._loop, name="radarviz-jobs", daemon=True)
        self._thread.start()

    # ---- public ----------------------------------------------------------------------------------
    def on_change(self, fn: Listener) -> Listener:
        self._listeners.append(fn)
        return fn

    def on_finish(self, fn: Listener) -> Listener:
        self._finish_hooks.append(fn)
        return fn

    def new_job_dir(self, kind: str) -> tuple[str, Path]:
        """A fresh folder: training runs under <session>/runs/ (where the model dropdown looks),
        other jobs under <session>/jobs/."""
        jid = time.strftime("%Y%m%d-%H%M%S") + f"-{kind}-{uuid.uuid4().hex[:4]}"
        d = (self.session_dir / "runs" if kind == "train" else self.jobs_dir) / jid
        d.mkdir(parents=True, exist_ok=True)
        mark_owned(d, "run" if kind == "train" else "job")  # ours: a later overwrite may remove it
        return jid, d

    def submit(self, kind: str, argv: list[str], *, job_id: str | None = None, job_dir: Path | None = None,
               preset: str = "", env: dict[str, str] | None = None) -> Job:
        from radarviz.jobs.cluster import with_cluster

        if job_id is None or job_dir is None:
            job_id, job_dir = self.new_job_dir(kind)
        argv, cluster = with_cluster([str(a) for a in argv], self.cluster)
        job = Job(id=job_id, kind=kind, argv=argv, dir=Path(job_dir), preset=preset, env=dict(env or {}),
                  cluster=cluster)
        with self._lock:
            self.jobs.append(job)
        self._save(job)
        self._emit(job)
        self._wake.set()
        return job

    def cancel(self, job_id: str) -> bool:
        """Cancel a queued (dropped at once) or running job (SIGTERM now, SIGKILL after the grace; a
        second cancel of a running job sends SIGKILL at once)."""
        with self._lock:
            job = self.get(job_id)
            if job is None or job.finished:
                return False
            if job.status == "queued":
                job.status, job.ended = "cancelled", time.time()
                job._settled.set()
            elif job._cancel_at is not None:
                self._signal(job, signal.SIGKILL)
            else:
                job._cancel_at = time.time()
                self._signal(job, signal.SIGTERM)
        self._save(job)
        self._emit(job)
        self._wake.set()
        return True

    def get(self, job_id: str) -> Job | None:
        with self._lock:
            return next((j for j in self.jobs if j.id == job_id), None)

    @property
    def running(self) -> Job | None:
        with self._lock:
            return next((j for j in self.jobs if j.status == "running"), None)

    def queued(self) -> list[Job]:
        with self._lock:
            return [j for j in self.jobs if j.status == "queued"]

    def wait(self, job_id: str, timeout: float = 60.0) -> Job:
        """Block until the job ends (tests and CLI only; never call from a GUI callback)."""
        t_end = time.time() + timeout
        while time.time() < t_end:
            j = self.get(job_id)
            if j is not None and j.finished and j._settled.wait(0.05):
                return j
            time.sleep(0.05)
        raise TimeoutError(f"job {job_id} still {self.get(job_id).status} after {timeout} s")

    def close(self, kill: bool = True) -> None:
        self._stop.set()
        self._wake.set()
        if kill:
            with self._lock:
                for j in self.jobs:
                    if j.status == "running":
                        self._signal(j, signal.SIGKILL)
        self._thread.join(timeout=2.0)

    # ---- internals -------------------------------------------------------------------------------
    def _emit(self, job: Job) -> None:
        for fn in list(self._listeners):
            try:
                fn(job)
            except Exception:
                log.exception("job listener failed")

    def _save(self, job: Job) -> None:
        try:
            atomic_write(job.dir / "job.json", json.dumps(job.summary(), indent=1))
        except DataError:
            pass

    def _signal(self, job: Job, sig: int) -> None:
        p = job._proc
        if p is None or p.poll() is not None:
            return
        try:
            os.killpg(p.pid, sig)
        except (ProcessLookupError, PermissionError):
            pass

    def _start(self, job: Job) -> None:
        env = dict(os.environ)
        env.update(job.env)
        env.setdefault("PYTHONUNBUFFERED", "1")
        env.pop("RADARVIZ_TOKEN", None)  # the server's secret stays with the server
        root = str(Path(__file__).resolve().parents[2])  # the repo, so `-m radarviz.cli` / `core` import
        env["PYTHONPATH"] = root + (os.pathsep + env["PYTHONPATH"] if env.get("PYTHONPATH") else "")
        log = open(job.log_path, "ab")
        try:
            job._proc = subprocess.Popen(job.argv, cwd=str(job.dir), stdout=log, stderr=subprocess.STDOUT,
                                         stdin=subprocess.DEVNULL, env=env, start_new_session=True)
        except OSError as e:
            job.status, job.ended = "failed", time.time()
            job.error = f"cannot start {job.argv[0]}: {e.strerror}"
            log.close()
            return
        log.close()  # the child holds its own descriptor
        job.status, job.started = "running", time.time()

    def _loop(self) -> None:
        while not self._stop.is_set():
            try:
                self._tick()
            except Exception:  # the monitor must survive anything a job does
                log.exception("job monitor")
            self._wake.wait(self.poll_s)
            self._wake.clear()

    def _tick(self) -> None:
        changed: list[Job] = []
        finished: list[Job] = []
        with self._lock:
            job = self.running
            if job is None:
                nxt = next((j for j in self.jobs if j.status == "queued"), None)
                if nxt is not None:
                    self._start(nxt)
                    changed.append(nxt)
                    if nxt.finished:
                        finished.append(nxt)
                    job = nxt if nxt.status == "running" else None
        if job is not None and job.status == "running":
            if self._poll_progress(job):
                changed.append(job)
            rc = job._proc.poll() if job._proc else None
            grace = self.train_grace_s if job.kind == "train" else self.grace_s
            if rc is None and job._cancel_at is not None and time.time() - job._cancel_at > grace:
                self._signal(job, signal.SIGKILL)
            if rc is not None:
                self._poll_progress(job)
                self._finish(job, rc)
                changed.append(job)
                finished.append(job)
                self._wake.set()  # start the next one without waiting a poll period
        for j in {id(j): j for j in changed}.values():
            self._save(j)
            self._emit(j)
        for j in finished:
            for fn in list(self._finish_hooks):
                try:
                    fn(j)
                except Exception:
                    log.exception("job finish hook failed")
            j._settled.set()

    def _finish(self, job: Job, rc: int) -> None:
        job.returncode, job.ended = rc, time.time()
        job.log_tail = _tail(job.log_path, self.log_lines)
        ckpt, report = find_outputs(job.dir)
        job.checkpoint = str(ckpt) if ckpt else job.checkpoint
        job.report = str(report) if report else job.report
        if job._cancel_at is not None:
            job.status = "cancelled"
        elif rc == 0:
            job.status, job.progress, job.eta_s = "done", 1.0, 0.0
        else:
            job.status = "failed"
            job.error = _error_line(job.log_tail, rc)

    def _poll_progress(self, job: Job) -> bool:
        before = (job.progress, len(job.log_tail), sum(len(v) for v in job.curves.values()))
        prog = None
        for path in sorted(job.dir.rglob("metrics.jsonl")):
            rows, pos = read_metrics(path, job._metrics_pos.get(path, 0))
            job._metrics_pos[path] = pos
            for obj in rows:
                p = progress_of(obj)
                if p is not None:
                    prog = p
                step = obj.get("step", len(job.curves.get("loss", [])))
                for k, v in obj.items():
                    if isinstance(v, (int, float)) and not isinstance(v, bool) and k not in NOT_CURVES:
                        job.curves.setdefault(k, []).append((float(step), float(v)))
                if isinstance(obj.get("checkpoint"), str):
                    job.checkpoint = str((path.parent / obj["checkpoint"]).resolve())
                if isinstance(obj.get("report"), str):
                    job.report = str((path.parent / obj["report"]).resolve())
        job.log_tail = _tail(job.log_path, self.log_lines)
        if prog is None:
            for line in reversed(job.log_tail):
                prog = parse_progress_line(line)
                if prog is not None:
                    break
        now = time.time()
        if prog is not None and prog >= job.progress:
            job.progress = prog
            if job._first_progress is None:
                job._first_progress = (now, prog)
            t0, p0 = job._first_progress
            if prog > p0 and prog < 1.0:
                job.eta_s = (now - t0) * (1.0 - prog) / (prog - p0)
            elif prog >= 1.0:
                job.eta_s = 0.0
        after = (job.progress, len(job.log_tail), sum(len(v) for v in job.curves.values()))
        return after != before


def _tail(path: Path, n: int) -> list[str]:
    try:
        with open(path, "rb") as f:
            f.seek(0, os.SEEK_END)
            size = f.tell()
            f.seek(max(0, size - 16384))
            data = f.read()
    except OSError:
        return []
    text = data.decode("utf-8", "replace").replace("\r", "\n")
    return [l for l in text.split("\n") if l.strip()][-n:]


def _error_line(tail: list[str], rc: int) -> str:
    for line in reversed(tail):
        s = line.strip()
        if re.search(r"(error|exception|traceback|killed)", s, re.I) and not s.startswith("File "):
            return f"{s} (exit code {rc})"
    last = tail[-1].strip() if tail else "no output"
    sig = f", signal {-rc}" if rc < 0 else ""
    return f"{last} (exit code {rc}{sig})"


def python_argv(*args: str) -> list[str]:
    """``python -m radarviz.cli ARGS`` with this interpreter."""
    return [sys.executable, "-m", "radarviz.cli", *args]
