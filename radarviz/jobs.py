"""Training and evaluation jobs: child processes launched from the app, one at a time per session.

A job is ``python -m radarviz.cli train|eval ...`` (or any argv, for tests) run in its own process
group, with stdout and stderr going to ``job.log`` in its folder (training: ``<session>/runs/<id>/``,
where the model dropdown finds checkpoints; evaluation: ``<session>/jobs/<id>/``). The folder also holds
``job.json`` (status, argv, times; rewritten atomically), the corrected labels (``labels.json``) and
the config (``config.toml``) the job was given, and whatever the child writes (checkpoints, reports).

Progress (read by a monitor thread that polls files; nothing here blocks viser's event loop):

* ``metrics.jsonl`` anywhere under the job folder (core.train writes one per logged step, see
  docs/model.md): ``step`` and ``steps`` (or ``total``) give the progress; ``progress`` (0..1)
  overrides; every other numeric key except ``NOT_CURVES`` is a curve (``loss``, the per-head losses
  ``cls`` / ``reg`` / ``occ``, the task weights ``w_cls`` ...); ``checkpoint`` / ``report`` name files.
* otherwise lines of job.log: ``PROGRESS {json}`` (core.train), ``progress: 12/300 name``
  (core.evaluate), ``step 12/300``, ``progress 0.4`` or ``40%``.

ETA = elapsed since the first progress report x (1 - p) / (p - p_first). Cancel: SIGTERM to the
process group, SIGKILL after ``grace_s`` (``train_grace_s`` for train jobs: core.train finishes its
step, writes its final checkpoint and exits by itself); a second Cancel of a job sends SIGKILL at once. A job that exits non-zero is "failed" with ``error`` = the
last meaningful line of its log (the exception or ``error:`` line) and the log tail kept.
"""

from __future__ import annotations

import json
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

__all__ = ["Job", "JobRunner", "JobError", "PRESETS", "preset_overrides", "check_config", "prepare_train",
           "prepare_eval", "job_config", "source_spec_text", "python_argv",
           "parse_progress_line", "readable_line", "read_metrics", "find_outputs"]


class JobError(DataError):
    """A job that cannot start (bad config, empty data, unknown preset)."""


# name -> Config section overrides (merged over the session's config)
PRESETS: dict[str, dict[str, dict[str, Any]]] = {
    # the session's own grid (so the app can draw the new model's predictions), a thin network, few steps
    "quick demo": {
        "model": {"width": 0.125},
        "train": {"steps": 20, "batch_size": 1, "precision": "fp32", "channels_last": False, "workers": 0,
                  "log_every": 1, "ckpt_every": 20, "warmup_steps": 2, "lr": 3e-3},
    },
    "paper 800": {
        "grid": {"size_px": 800, "extent_m": 100.0},
        "model": {"width": 1.0, "input_size": 800},
        "train": {},
    },
    "paper 1024": {
        "grid": {"size_px": 1024, "extent_m": 100.0},
        "model": {"width": 1.0, "input_size": 1024},
        "train": {},
    },
}
# every n-th frame of the session's data goes into the job (quick demo: a handful of frames)
PRESET_FRAME_STRIDE = {"quick demo": 20, "paper 800": 1, "paper 1024": 1}


def preset_overrides(name: str) -> dict[str, dict[str, Any]]:
    if name not in PRESETS:
        raise JobError(f"unknown preset {name!r} (one of: {', '.join(PRESETS)})")
    return PRESETS[name]


def check_config(cfg, n_frames: int | None, *, where: str = "job") -> None:
    """Refuse before start: grid not divisible by 16, input size != grid, no frames."""
    size = cfg.grid.size_px
    if size % 16:
        raise JobError(f"grid.size_px = {size} is not divisible by 16 (the encoder downsamples by 16); "
                       "choose e.g. 64, 800 or 1024", path=where)
    if cfg.model.input_size != size:
        raise JobError(f"model.input_size = {cfg.model.input_size} differs from grid.size_px = {size}", path=where)
    if n_frames is not None and n_frames <= 0:
        raise JobError("the session has no labelled frames: nothing to train or evaluate on", path=where)
    if getattr(cfg.train, "steps", 1) <= 0:
        raise JobError(f"train.steps = {cfg.train.steps} must be positive", path=where)


_STEP_RE = re.compile(r"(?:^|\bstep\s*[:=]?\s*|\s)(\d+)\s*/\s*(\d+)\b", re.I)
_PCT_RE = re.compile(r"(\d+(?:\.\d+)?)\s*%")
_PROG_RE = re.compile(r"\bprogress\s*[:=]?\s*(\d*\.?\d+)", re.I)


def parse_progress_line(line: str) -> float | None:
    """Progress 0..1 from one log line (``step 3/10``, ``3/10``, ``progress 0.3``, ``30%``) or None."""
    if line.startswith("PROGRESS {"):  # core.train: PROGRESS {"step": .., "steps": ..}
        try:
            obj = json.loads(line[len("PROGRESS "):])
        except json.JSONDecodeError:
            obj = None
        if isinstance(obj, dict):
            return _progress_of(obj)
    m = _STEP_RE.search(line)
    if m and int(m.group(2)) > 0:
        return min(1.0, int(m.group(1)) / int(m.group(2)))
    m = _PROG_RE.search(line)
    if m:
        v = float(m.group(1))
        return min(1.0, v / 100.0 if v > 1.0 else v)
    m = _PCT_RE.search(line)
    if m:
        return min(1.0, float(m.group(1)) / 100.0)
    return None


def readable_line(line: str) -> str:
    """A job log line for people: a ``PROGRESS {json}`` line as ``step 3/20 · loss 0.812 · ETA 12 s``
    (``done`` / ``stopped`` events name the step and the checkpoint); any other line as it is."""
    if not line.startswith("PROGRESS {"):
        return line
    try:
        obj = json.loads(line[len("PROGRESS "):])
    except json.JSONDecodeError:
        return line
    if not isinstance(obj, dict):
        return line
    step, total = obj.get("step"), obj.get("steps", obj.get("total"))
    where = f"step {step}/{total}" if step is not None and total is not None else "progress"
    event = obj.get("event")
    if event in ("done", "stopped"):
        out = obj.get("model") or obj.get("checkpoint")
        return f"{event} at {where}" + (f": {Path(str(out)).name}" if out else "")
    parts = [where] + [f"{k} {obj[k]:.3g}" for k in ("loss", "cls", "reg", "occ")
                       if isinstance(obj.get(k), (int, float))]
    if isinstance(obj.get("eta_s"), (int, float)):
        parts.append(f"ETA {obj['eta_s']:.0f} s")
    return " · ".join(parts)


def _progress_of(obj: dict) -> float | None:
    if isinstance(obj.get("progress"), (int, float)):
        return float(min(1.0, max(0.0, obj["progress"])))
    step = obj.get("step")
    total = obj.get("total", obj.get("steps", obj.get("total_steps")))
    if isinstance(step, (int, float)) and isinstance(total, (int, float)) and total > 0:
        return float(min(1.0, max(0.0, step / total)))
    return None


def read_metrics(path: Path, start: int = 0) -> tuple[list[dict], int]:
    """JSON objects from a metrics.jsonl from byte ``start`` on; a last partial line is left for later."""
    try:
        with open(path, "rb") as f:
            f.seek(start)
            data = f.read()
    except OSError:
        return [], start
    end = data.rfind(b"\n")
    if end < 0:
        return [], start
    out = []
    for line in data[:end].split(b"\n"):
        try:
            obj = json.loads(line)
        except (json.JSONDecodeError, UnicodeDecodeError):
            continue
        if isinstance(obj, dict):
            out.append(obj)
    return out, start + end + 1


# numeric metrics.jsonl keys that are not loss / task-weight curves
NOT_CURVES = frozenset({"step", "steps", "total", "total_steps", "progress", "time", "epoch", "n_pos", "lr",
                        "samples_per_s", "eta_s"})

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
                "report": self.report}


Listener = Callable[[Job], None]


class JobRunner:
    """Queue and run jobs of one session; a monitor thread polls every ``poll_s`` seconds.

    ``submit(kind, argv, ...)`` -> Job (queued; starts when the previous one ends). ``cancel(id)``.
    Listeners ``fn(job)`` are called from the monitor thread on every change (progress, status).
    ``on_finish`` hooks ``fn(job)`` run once when a job ends (e.g. add its checkpoint to the dropdown).
    """

    def __init__(self, session_dir: str | Path, *, poll_s: float = 0.25, grace_s: float = 3.0,
                 train_grace_s: float = 120.0, log_lines: int = 40) -> None:
        self.session_dir = Path(session_dir)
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
        if job_id is None or job_dir is None:
            job_id, job_dir = self.new_job_dir(kind)
        job = Job(id=job_id, kind=kind, argv=[str(a) for a in argv], dir=Path(job_dir), preset=preset,
                  env=dict(env or {}))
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
                import logging
                logging.getLogger(__name__).exception("job listener failed")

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
        root = str(Path(__file__).resolve().parents[1])  # the repo, so `-m radarviz.cli` / `core` import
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
                import logging
                logging.getLogger(__name__).exception("job monitor")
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
                    import logging
                    logging.getLogger(__name__).exception("job finish hook failed")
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
                p = _progress_of(obj)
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


# ---- building the train / eval jobs of a session ---------------------------------------------------

EVAL_FRAMES = {"quick demo": 6, "paper 800": None, "paper 1024": None}


def source_spec_text(source: dict[str, Any]) -> str:
    """A session's [source] table (absolute paths) as the ``--data`` short form of core.sources.parse_spec."""
    kind = source.get("kind")
    items = [f"{k}={v}" for k, v in source.items() if k != "kind"]
    for k, v in source.items():
        if isinstance(v, str) and ("," in v or ":" in v or "=" in v) and k != "kind":
            raise JobError(f"source key '{k}' = {v!r} has ',', ':' or '=' and cannot be passed to a job")
    return f"{kind}:" + ",".join(items)


def job_config(base, preset: str):
    """The session's Config with a preset's overrides (core.config.Config)."""
    import dataclasses
    ov = preset_overrides(preset)
    sections = {name: dataclasses.replace(getattr(base, name), **fields) for name, fields in ov.items() if fields}
    cfg = base.replace(**sections)
    if "input_size" not in ov.get("model", {}):  # the network follows the (session's) grid
        cfg = cfg.replace(model=dataclasses.replace(cfg.model, input_size=cfg.grid.size_px))
    return cfg


def prepare_train(runner: JobRunner, *, base_config, source: dict[str, Any], preset: str,
                  labels_doc: dict | None, n_frames: int | None, steps: int | None = None) -> Job:
    """Check, write config.toml + labels.json into a new job folder, queue ``radarviz train``.

    The job trains on the session's data (``--data``); the corrected labels go with ``--labels FILE``.
    """
    cfg = job_config(base_config, preset)
    check_config(cfg, n_frames, where=f"preset {preset!r}")
    data = source_spec_text(source)
    jid, d = runner.new_job_dir("train")
    cfg.save(d / "config.toml")
    argv = python_argv("train", "--config", str(d / "config.toml"), "--out", str(d / "out"), "--data", data,
                       "--no-progress", "--frame-stride", str(PRESET_FRAME_STRIDE.get(preset, 1)),
                       "--cache", str(runner.session_dir / "cache" / "train"))
    if steps is not None:
        argv += ["--steps", str(int(steps))]
    if labels_doc is not None:
        atomic_write(d / "labels.json", json.dumps(labels_doc, allow_nan=False))
        argv += ["--labels", str(d / "labels.json")]
    return runner.submit("train", argv, job_id=jid, job_dir=d, preset=preset, env={"OMP_NUM_THREADS": "1"})


def prepare_eval(runner: JobRunner, *, checkpoint: str, session_dir: str | Path, preset: str,
                 n_frames: int | None, labels_doc: dict | None = None) -> Job:
    """Queue ``radarviz eval`` of ``checkpoint`` on the session's data; the report lands in the job folder."""
    preset_overrides(preset)
    if n_frames is not None and n_frames <= 0:
        raise JobError("the session has no labelled frames: nothing to evaluate", path=session_dir)
    if not checkpoint:
        raise JobError("no checkpoint chosen to evaluate")
    if checkpoint != "bundled" and not Path(checkpoint).is_file():
        raise JobError(f"checkpoint {checkpoint} does not exist")
    jid, d = runner.new_job_dir("eval")
    argv = python_argv("eval", "--checkpoint", str(checkpoint), "--data", str(Path(session_dir).resolve()),
                       "--out", str(d / "report"))
    if EVAL_FRAMES.get(preset):
        argv += ["--frames", str(EVAL_FRAMES[preset]), "--every", str(PRESET_FRAME_STRIDE.get(preset, 1))]
    if labels_doc is not None:
        atomic_write(d / "labels.json", json.dumps(labels_doc, allow_nan=False))
        argv += ["--labels", str(d / "labels.json")]
    return runner.submit("eval", argv, job_id=jid, job_dir=d, preset=preset, env={"OMP_NUM_THREADS": "1"})
