"""What the app can run as a job: job kinds and presets, both registrable, and the preparation of a
job folder (checked config, corrected labels) before it is queued.

A *kind* (``train``, ``eval``, or one another module adds with :func:`register_kind`) builds and
queues a job from a :class:`JobRequest`; a *preset* (:func:`register_preset`) is a set of Config
section overrides with the frame subsampling it uses. The Jobs panel offers every registered kind and
preset; :func:`prepare` starts a job of any kind.
"""

from __future__ import annotations

import dataclasses
import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable

from core.config import Config
from core.errors import DataError
from core.fsio import atomic_write
from radarviz.jobs.supervisor import Job, JobRunner, python_argv

__all__ = ["JobError", "JobRequest", "JobKind", "Preset", "KINDS", "PRESETS", "register_kind", "register_preset",
           "preset_overrides", "check_config", "job_config", "source_spec_text", "prepare", "prepare_train",
           "prepare_eval", "labels_file"]


class JobError(DataError):
    """A job that cannot start (bad config, empty data, unknown preset or kind)."""


@dataclass(frozen=True)
class Preset:
    """Config section overrides merged over the session's config, and the frames a job uses:
    every ``frame_stride``-th frame; ``eval_frames`` caps an evaluation (None: all)."""

    overrides: dict[str, dict[str, Any]]
    frame_stride: int = 1
    eval_frames: int | None = None


PRESETS: dict[str, Preset] = {}


def register_preset(name: str, preset: Preset) -> None:
    """Offer ``preset`` under ``name`` to every job kind (a later registration replaces it)."""
    PRESETS[name] = preset


# the session's own grid (so the app can draw the new model's predictions), a thin network, few steps
register_preset("quick demo", Preset({
    "model": {"width": 0.125},
    "train": {"steps": 20, "batch_size": 1, "precision": "fp32", "channels_last": False, "workers": 0,
              "log_every": 1, "ckpt_every": 20, "warmup_steps": 2, "lr": 3e-3},
}, frame_stride=20, eval_frames=6))
register_preset("paper 800", Preset({"grid": {"size_px": 800, "extent_m": 100.0},
                                     "model": {"width": 1.0, "input_size": 800}, "train": {}}))
register_preset("paper 1024", Preset({"grid": {"size_px": 1024, "extent_m": 100.0},
                                      "model": {"width": 1.0, "input_size": 1024}, "train": {}}))


@dataclass(frozen=True)
class JobRequest:
    """What the app knows when the user starts a job: the session and what is in use."""

    runner: JobRunner
    preset: str
    base_config: Config  # the parameters in use (session config with the thresholds set in the app)
    source: dict[str, Any]  # the session's [source] table, absolute paths
    session_dir: Path
    checkpoint: str | None  # the checkpoint in use ("bundled" or a path)
    n_frames: int | None
    labels_doc: dict[str, Any] | None = None  # the corrected labels (radarviz.labels/1 document)
    compare: str | None = None  # checkpoint B of the Model tab (an evaluation scores it beside A)


@dataclass(frozen=True)
class JobKind:
    """A kind of job: ``title`` for its button, ``prepare(request) -> Job`` checks and queues one."""

    title: str
    prepare: Callable[[JobRequest], Job]
    uses_checkpoint: bool = False  # True: it runs on the checkpoint in use (the panel names it)
    extra: dict[str, Any] = field(default_factory=dict)


KINDS: dict[str, JobKind] = {}


def register_kind(name: str, kind: JobKind) -> None:
    """Make job kind ``name`` startable from the Jobs panel (a later registration replaces it)."""
    KINDS[name] = kind


def prepare(kind: str, request: JobRequest) -> Job:
    """Check and queue a job of ``kind`` (JobError for an unknown kind or a request it refuses)."""
    if kind not in KINDS:
        raise JobError(f"unknown job kind {kind!r} (one of: {', '.join(KINDS)})")
    return KINDS[kind].prepare(request)


def preset_overrides(name: str) -> dict[str, dict[str, Any]]:
    if name not in PRESETS:
        raise JobError(f"unknown preset {name!r} (one of: {', '.join(PRESETS)})")
    return PRESETS[name].overrides


def check_config(cfg: Config, n_frames: int | None, *, where: str = "job") -> None:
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


def source_spec_text(source: dict[str, Any]) -> str:
    """A session's [source] table (absolute paths) as the ``--data`` short form of core.sources.parse_spec."""
    kind = source.get("kind")
    items = [f"{k}={v}" for k, v in source.items() if k != "kind"]
    for k, v in source.items():
        if isinstance(v, str) and ("," in v or ":" in v or "=" in v) and k != "kind":
            raise JobError(f"source key '{k}' = {v!r} has ',', ':' or '=' and cannot be passed to a job")
    return f"{kind}:" + ",".join(items)


def job_config(base: Config, preset: str) -> Config:
    """The session's Config with a preset's overrides."""
    ov = preset_overrides(preset)
    sections = {name: dataclasses.replace(getattr(base, name), **fields) for name, fields in ov.items() if fields}
    cfg = base.replace(**sections)
    if "input_size" not in ov.get("model", {}):  # the network follows the (session's) grid
        cfg = cfg.replace(model=dataclasses.replace(cfg.model, input_size=cfg.grid.size_px))
    return cfg


def labels_file(job_dir: Path, labels_doc: dict[str, Any] | None) -> list[str]:
    """Write the corrected labels into the job folder; the ``--labels FILE`` arguments ([] for none)."""
    if labels_doc is None:
        return []
    atomic_write(job_dir / "labels.json", json.dumps(labels_doc, allow_nan=False))
    return ["--labels", str(job_dir / "labels.json")]


def prepare_train(runner: JobRunner, *, base_config: Config, source: dict[str, Any], preset: str,
                  labels_doc: dict[str, Any] | None, n_frames: int | None, steps: int | None = None) -> Job:
    """Check, write config.toml + labels.json into a new job folder, queue ``radarviz train``.

    The job trains on the session's data (``--data``); the corrected labels go with ``--labels FILE``.
    """
    cfg = job_config(base_config, preset)
    check_config(cfg, n_frames, where=f"preset {preset!r}")
    data = source_spec_text(source)
    jid, d = runner.new_job_dir("train")
    cfg.save(d / "config.toml")
    argv = python_argv("train", "--config", str(d / "config.toml"), "--out", str(d / "out"), "--data", data,
                       "--no-progress", "--frame-stride", str(PRESETS[preset].frame_stride),
                       "--cache", str(runner.session_dir / "cache" / "train"))
    if steps is not None:
        argv += ["--steps", str(int(steps))]
    argv += labels_file(d, labels_doc)
    return runner.submit("train", argv, job_id=jid, job_dir=d, preset=preset, env={"OMP_NUM_THREADS": "1"})


def prepare_eval(runner: JobRunner, *, checkpoint: str, session_dir: str | Path, preset: str,
                 n_frames: int | None, labels_doc: dict[str, Any] | None = None, compare: str | None = None) -> Job:
    """Queue ``radarviz eval`` of ``checkpoint`` (and of ``compare``, checkpoint B: one report column
    each) on the session's data; the report lands in the job folder."""
    preset_overrides(preset)
    if n_frames is not None and n_frames <= 0:
        raise JobError("the session has no labelled frames: nothing to evaluate", path=session_dir)
    if not checkpoint:
        raise JobError("no checkpoint chosen to evaluate")
    ckpts = {"checkpoint": checkpoint} | ({"checkpoint B": compare} if compare and compare != checkpoint else {})
    for what, c in ckpts.items():
        if c != "bundled" and not Path(c).is_file():
            raise JobError(f"{what} {c} does not exist")
    jid, d = runner.new_job_dir("eval")
    argv = python_argv("eval", *[a for c in ckpts.values() for a in ("--checkpoint", str(c))],
                       "--data", str(Path(session_dir).resolve()), "--out", str(d / "report"))
    p = PRESETS[preset]
    if p.eval_frames:
        argv += ["--frames", str(p.eval_frames), "--frame-stride", str(p.frame_stride)]
    argv += labels_file(d, labels_doc)
    return runner.submit("eval", argv, job_id=jid, job_dir=d, preset=preset, env={"OMP_NUM_THREADS": "1"})


register_kind("train", JobKind("Start training", lambda r: prepare_train(
    r.runner, base_config=r.base_config, source=r.source, preset=r.preset, labels_doc=r.labels_doc,
    n_frames=r.n_frames)))
register_kind("eval", JobKind("Start evaluation", lambda r: prepare_eval(
    r.runner, checkpoint=r.checkpoint or "", session_dir=r.session_dir, preset=r.preset, n_frames=r.n_frames,
    labels_doc=r.labels_doc, compare=r.compare), uses_checkpoint=True))
