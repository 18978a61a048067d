"""``radarviz eval --ray``: the report's runs as Ray tasks, one per (run, source, chunk of frames).

Each task prepares its frames (``core.runio.prepared_frames``), runs the run's inference session and
returns the evaluators' streaming states (``DetectionEvaluator.state``, ``FreespaceEvaluator.state``,
the ``ParityAccumulator``) and its latencies; the driver merges them in plan order, so every number
in report.json equals the local run's (same frames, same order, same torch threads). The models,
the opened sources and the calibration frames travel once through Ray's object store in one context
(sources that read files lazily carry their paths: those must be on a folder every node sees).
"""

from __future__ import annotations

import hashlib
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable

import numpy as np

from core.cluster.connect import ClusterSpec, ray_cluster
from core.cluster.work import ChunkStore, cluster_meta, frame_chunks, map_stored, task_bar, task_cpus, worker_context
from core.config import Config, to_dict
from core.inference.parity import ParityAccumulator
from core.metrics.detection import DetectionEvaluator, DetectionState
from core.metrics.freespace import FreespaceEvaluator, FreespaceState
from core.model.net import NVRadarNet
from core.types import Sequence

__all__ = ["RunSetting", "EvalContext", "EvalTask", "ChunkResult", "eval_chunk", "evaluate_on_cluster", "task_key"]


@dataclass(frozen=True)
class RunSetting:
    """One report run: the index of its model, the inference setting and the int8 calibration inputs."""

    model: int
    backend: str
    precision: str
    calib: list[np.ndarray] | None = None


@dataclass
class EvalContext:
    """What every task reads, put once in the object store. ``sessions``: a worker's loaded inference
    sessions by run index (filled on the worker, empty when sent)."""

    models: list[NVRadarNet]
    cfgs: list[Config]
    sources: list[Sequence]
    names: list[str]
    settings: list[RunSetting]
    min_score: float
    threads: int
    sessions: dict[int, Any] = field(default_factory=dict)


@dataclass(frozen=True)
class EvalTask:
    """One task: the context's object-store reference, the run, the source and its frames."""

    ctx: Any
    run: int
    source: int
    frames: tuple[int, ...]


@dataclass(frozen=True)
class ChunkResult:
    detection: DetectionState
    freespace: FreespaceState
    parity: ParityAccumulator
    latency_ms: list[float]
    n_frames: int
    session: str
    seconds: float


def eval_chunk(task: EvalTask) -> ChunkResult:
    """The task body (on a worker): the frames of one chunk through one run, as evaluation states."""
    import torch

    from core.runio import compared_forward, prepared_frames, process_frames

    ctx: EvalContext = worker_context(task.ctx)
    torch.set_num_threads(ctx.threads)  # the driver's: the network's output depends on the thread count
    t0 = time.perf_counter()
    s = ctx.settings[task.run]
    model, cfg = ctx.models[s.model], ctx.cfgs[s.model]
    forward, parity, latency = compared_forward(model, s.backend, s.precision, s.calib, ctx.sessions.get(task.run))
    ctx.sessions[task.run] = forward.session
    frames = prepared_frames(ctx.sources[task.source], cfg, task.frames, ctx.names[task.source])
    det, fs, n = process_frames(forward, frames, cfg, min_score=ctx.min_score, mergeable=True)
    return ChunkResult(det.state(), fs.state(), parity, latency, n, forward.session.name, time.perf_counter() - t0)


def _digest(arrays: list[np.ndarray] | None) -> str:
    h = hashlib.sha256()
    for a in arrays or []:
        h.update(np.ascontiguousarray(a).tobytes())
    return h.hexdigest()[:16]


def task_key(ctx: EvalContext, tags: list[str], task: EvalTask) -> str:
    """What one task's result depends on (the ChunkStore key): the checkpoint's digest (``tags`` per
    model), the setting and its calibration inputs, the config, the source, the frames, the score floor
    and the torch threads."""
    s = ctx.settings[task.run]
    return ChunkStore.key("eval", tags[s.model], s.backend, s.precision, _digest(s.calib), to_dict(ctx.cfgs[s.model]),
                          ctx.names[task.source], task.frames, ctx.min_score, ctx.threads)


def evaluate_on_cluster(spec: ClusterSpec, ctx: EvalContext, frames: list[list[int]], chunk: int,
                        line: Callable[[int, int], str] | None = None, store: ChunkStore | None = None,
                        tags: list[str] | None = None) -> tuple[list[dict[str, Any]], dict[str, Any]]:
    """Per run of ``ctx.settings``: {"detection", "freespace", "n_frames", "parity", "latency_ms", "session",
    "seconds"} merged from its tasks, and the cluster record for the report (address, task count).
    ``frames``: the labelled frames of each source; ``line(done, total)``: progress in tasks; ``store``:
    keeps each finished task (and gives back those a resumed run kept), keyed with ``tags``, one
    digest per model."""
    pieces = frame_chunks(frames, chunk)
    with ray_cluster(spec) as ray, task_bar(f"eval on ray {spec.label}", line) as bar:
        ref = ray.put(ctx)
        cpus = task_cpus(ray, ctx.threads)
        items = [EvalTask(ref, r, s, tuple(ix)) for r in range(len(ctx.settings)) for s, ix in pieces]
        keys = [task_key(ctx, tags or [str(k) for k in range(len(ctx.models))], it) for it in items]
        results, times, resumed = map_stored(spec, eval_chunk, items, keys, store, num_cpus=cpus, progress=bar)
    out = []
    for r, s in enumerate(ctx.settings):
        cfg = ctx.cfgs[s.model]
        det = DetectionEvaluator(cfg.eval, score_thresholds=tuple(cfg.model.score_thresholds))
        fs = FreespaceEvaluator(cfg.eval, grid=cfg.grid.scaled(2), p_occ=cfg.model.p_occ,
                                free_split=cfg.model.free_split)
        parity, latency, n, seconds, session = ParityAccumulator(), [], 0, 0.0, ""
        for item, res in zip(items, results):
            if item.run != r:
                continue
            det.merge(res.detection)
            fs.merge(res.freespace)
            parity.merge(res.parity)
            latency += res.latency_ms
            n, seconds, session = n + res.n_frames, seconds + res.seconds, res.session
        out.append({"detection": det.evaluate(), "freespace": fs.evaluate(), "n_frames": n,
                    "parity": parity.result(), "latency_ms": latency, "session": session, "seconds": seconds})
    return out, {**cluster_meta(spec, times, cpus), "tasks": len(items), "resumed": resumed}


def cluster_outcomes(spec: ClusterSpec, jobs: list[tuple], models: list[Any], plan: list[tuple],
                     args: Any) -> tuple[list[dict[str, Any]], dict[str, Any]]:
    """``radarviz eval --ray``: each run's metrics from Ray tasks, equal to those of core.evaluate's local
    loop, and the report's ``cluster`` record. ``jobs``: (model index, backend, precision, run name,
    calibration inputs, note) per run; ``models``: (model, config, path); ``plan``: (sequence, name,
    frame indices) per source."""
    import torch

    from core.inference.choice import checkpoint_digest

    ctx = EvalContext(models=[m for m, _, _ in models], cfgs=[c for _, c, _ in models],
                      sources=[seq for seq, _, _ in plan], names=[n for _, n, _ in plan],
                      settings=[RunSetting(mi, b, p, calib) for mi, b, p, _, calib, _ in jobs],
                      min_score=args.min_score, threads=torch.get_num_threads())
    outcomes, cluster = evaluate_on_cluster(spec, ctx, [ix for _, _, ix in plan], args.ray_chunk,
                                            lambda i, n: f"progress: {i}/{n} tasks on ray {spec.label}",
                                            ChunkStore(Path(args.out), bool(args.resume)),
                                            [checkpoint_digest(p) for _, _, p in models])
    print(f"ray: {cluster['tasks']} tasks on {cluster['address']} ({cluster['resumed']} kept from an interrupted "
          f"run) in {cluster['wall_s']:.1f} s", flush=True)
    return outcomes, cluster
