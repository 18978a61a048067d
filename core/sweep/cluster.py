"""``radarviz sweep --ray``: the sweep's evaluation passes as Ray tasks, one per (config, source, chunk).

A sweep of an input parameter (``accum.rcs_min_dbsm``, ``accum.window_s``) makes one pass per value;
the other stages one base pass. Each task runs :func:`core.sweep.engine.run_pass` over its chunk and
returns the chunk's :class:`~core.sweep.engine.FrameCache` (decoded boxes, labels, targets, and the
p_occ maps / detections the stage needs) with the evaluators' states; :class:`ClusterPasses` joins
the chunks in plan order into the pass ``core.sweep.engine.sweep`` would have made here, so
sweep.json equals the local run's (same torch threads). Model, sources and calibration frames travel
once through Ray's object store.
"""

from __future__ import annotations

import hashlib
import time
from dataclasses import dataclass, field
from typing import Any, Callable

import numpy as np

from core.cluster.connect import ClusterSpec, ray_cluster
from core.cluster.work import ChunkStore, cluster_meta, frame_chunks, map_stored, task_bar, task_cpus, worker_context
from core.config import Config, to_dict
from core.metrics.detection import DetectionEvaluator, DetectionState
from core.metrics.freespace import FreespaceEvaluator, FreespaceState
from core.sweep.engine import FrameCache, Plan, run_pass
from core.types import Sequence

__all__ = ["SweepContext", "SweepTask", "PassPart", "pass_chunk", "ClusterPasses", "join_parts"]


@dataclass
class SweepContext:
    """What every task reads, put once in the object store (``session``: a worker's forward, filled there)."""

    model: Any
    backend: str
    precision: str
    calib: list[np.ndarray] | None
    sources: list[Sequence]
    names: list[str]
    configs: list[Config]
    keep: frozenset[str]
    min_score: float
    threads: int
    session: Any = field(default=None)


@dataclass(frozen=True)
class SweepTask:
    ctx: Any  # the SweepContext's object-store reference
    config: int
    source: int
    frames: tuple[int, ...]


@dataclass(frozen=True)
class PassPart:
    """One chunk of a pass: its frames' cache (no results yet) and the evaluators' states."""

    cache: FrameCache
    detection: DetectionState
    freespace: FreespaceState
    seconds: float


def pass_chunk(task: SweepTask) -> PassPart:
    """The task body (on a worker): one chunk of frames through one config's pass."""
    import torch

    from core.runio import make_forward

    ctx: SweepContext = worker_context(task.ctx)
    torch.set_num_threads(ctx.threads)  # the driver's: the network's output depends on the thread count
    t0 = time.perf_counter()
    if ctx.session is None:
        ctx.session = make_forward(ctx.model, ctx.precision, ctx.calib, backend=ctx.backend)
    plan: Plan = [(ctx.sources[task.source], ctx.names[task.source], list(task.frames))]
    cache, det, fs = run_pass(ctx.session, plan, ctx.configs[task.config], ctx.min_score, ctx.keep, mergeable=True)
    return PassPart(cache, det.state(), fs.state(), time.perf_counter() - t0)


def join_parts(parts: list[PassPart], cfg: Config, keep: frozenset[str]) -> FrameCache:
    """The chunks of one pass, in plan order, as one finished FrameCache (results from the merged states)."""
    out = FrameCache(needs=keep)
    det = DetectionEvaluator(cfg.eval, score_thresholds=tuple(cfg.model.score_thresholds))
    fs = FreespaceEvaluator(cfg.eval, grid=cfg.grid.scaled(2), p_occ=cfg.model.p_occ,
                            free_split=cfg.model.free_split)
    for part in parts:
        c = part.cache
        for name in ("preds", "gts", "targets", "p_occ", "points_xy", "raw_boxes", "latency_ms"):
            getattr(out, name).extend(getattr(c, name))
        det.merge(part.detection)
        fs.merge(part.freespace)
        out.seconds += part.seconds
    out.detection, out.freespace = det.evaluate(), fs.evaluate()
    return out


class ClusterPasses:
    """``core.sweep.engine.Passes`` on a Ray cluster; ``meta`` (after a call): the cluster record for sweep.json."""

    def __init__(self, spec: ClusterSpec, model: Any, plan: Plan, *, backend: str, precision: str,
                 calib: list[np.ndarray] | None, min_score: float, threads: int, chunk: int,
                 line: Callable[[int, int], str] | None = None, store: ChunkStore | None = None,
                 tag: str = "") -> None:
        self.spec, self.model, self.plan, self.backend, self.precision = spec, model, plan, backend, precision
        self.calib, self.min_score, self.threads, self.chunk, self.line = calib, min_score, threads, chunk, line
        self.store, self.tag = store, tag  # finished tasks kept for --resume, keyed with the checkpoint's digest
        self.meta: dict[str, Any] | None = None

    def _key(self, ctx: SweepContext, task: SweepTask) -> str:
        calib = [hashlib.sha256(np.ascontiguousarray(a).tobytes()).hexdigest()[:16] for a in self.calib or []]
        return ChunkStore.key("sweep", self.tag, self.backend, self.precision, calib, to_dict(ctx.configs[task.config]),
                              sorted(ctx.keep), ctx.names[task.source], task.frames, self.min_score, self.threads)

    def __call__(self, configs: list[Config], keep: frozenset[str]) -> list[FrameCache]:
        ctx = SweepContext(self.model, self.backend, self.precision, self.calib, [s for s, _, _ in self.plan],
                           [n for _, n, _ in self.plan], list(configs), frozenset(keep), self.min_score, self.threads)
        pieces = frame_chunks([ix for _, _, ix in self.plan], self.chunk)
        with ray_cluster(self.spec) as ray, task_bar(f"sweep on ray {self.spec.label}", self.line) as bar:
            ref = ray.put(ctx)
            cpus = task_cpus(ray, self.threads)
            items = [SweepTask(ref, k, s, tuple(ix)) for k in range(len(configs)) for s, ix in pieces]
            keys = [self._key(ctx, it) for it in items]
            results, times, resumed = map_stored(self.spec, pass_chunk, items, keys, self.store, num_cpus=cpus,
                                                 progress=bar)
        self.meta = {**cluster_meta(self.spec, times, cpus), "tasks": len(items), "resumed": resumed}
        return [join_parts([r for it, r in zip(items, results) if it.config == k], cfg, frozenset(keep))
                for k, cfg in enumerate(configs)]
