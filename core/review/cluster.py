"""``radarviz review --ray``: the network stage of each frame as Ray tasks, one per chunk of frames.

The expensive, per-frame part of the queue is the :class:`~core.review.compute.NetStage` (accumulate,
rasterise, the network, its candidates); a task computes the stages of its frames and returns them,
and the driver puts them in the :class:`~core.review.run.Prepared`'s StageCache, so the queue is then
built here from the same stages, in frame order: the same items in the same order as the local run
(propagation, the track gaps and the ranking read every frame, and are cheap). The model, the opened
source and the calibration inputs travel once through Ray's object store.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Callable

from core.cluster.connect import ClusterSpec, ray_cluster
from core.cluster.tasks import map_tasks
from core.cluster.work import cluster_meta, frame_chunks, task_bar, task_cpus, worker_context
from core.config import Config
from core.review.compute import Forward, NetStage, compute_stage, model_forward
from core.review.run import ForwardSetting, Prepared
from core.types import Sequence

__all__ = ["ReviewContext", "ReviewTask", "stage_chunk", "stages_on_cluster"]


@dataclass
class ReviewContext:
    """What every task reads, put once in the object store (``forward``: a worker's, made there)."""

    seq: Sequence
    cfg: Config
    made: ForwardSetting
    threads: int
    forward: Forward | None = field(default=None)


@dataclass(frozen=True)
class ReviewTask:
    ctx: Any  # the ReviewContext's object-store reference
    frames: tuple[int, ...]


def stage_chunk(task: ReviewTask) -> list[NetStage]:
    """The task body (on a worker): the NetStages of the chunk's frames, in its order."""
    import torch

    ctx: ReviewContext = worker_context(task.ctx)
    torch.set_num_threads(ctx.threads)  # the driver's: the network's output depends on the thread count
    if ctx.forward is None:
        m = ctx.made
        ctx.forward, _ = model_forward(m.model, ctx.cfg, m.backend, m.precision, m.calib)
    return [compute_stage(ctx.seq, i, ctx.cfg, ctx.forward) for i in task.frames]


def stages_on_cluster(spec: ClusterSpec, prep: Prepared, frames: list[int] | None, chunk: int,
                      line: Callable[[int, int], str] | None = None) -> dict[str, Any]:
    """Fill ``prep.cache`` with the stages of ``frames`` (None: all) computed by Ray tasks; the cluster
    record (address, task count) for the queue's meta."""
    import torch

    if prep.made is None:
        raise ValueError("stages_on_cluster needs a Prepared from open_review_data (it names its model)")
    idx = list(range(len(prep.seq))) if frames is None else list(frames)
    pieces = frame_chunks([idx], chunk)
    ctx = ReviewContext(prep.seq, prep.cfg, prep.made, torch.get_num_threads())
    with ray_cluster(spec) as ray, task_bar(f"review on ray {spec.label}", line) as bar:
        ref = ray.put(ctx)
        cpus = task_cpus(ray, ctx.threads)
        items = [ReviewTask(ref, tuple(ix)) for _, ix in pieces]
        results, times = map_tasks(spec, stage_chunk, items, num_cpus=cpus, progress=bar)
    for item, stages in zip(items, results):
        for i, st in zip(item.frames, stages):
            prep.cache.put(prep.key, i, st)
    return cluster_meta(spec, times, cpus)
