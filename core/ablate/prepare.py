"""The frames a study needs, prepared once before its runs: the drives generated, then every frame each
distinct preprocessing config of the variants needs, written to the study's frame cache
(``DIR/cache/``, :class:`core.data.FrameDataset`'s cache files).

One task per (config, source): spread over a spawn pool of ``workers`` processes, or, on a Ray cluster
(``--ray``), one Ray task each (:func:`core.cluster.tasks.map_tasks`). The cache goes through the
*shared folder*, not Ray's object store: a task writes the frames' files, the runs read them, so a
cluster of several nodes needs the study folder on a file system every node mounts at the same path.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import TYPE_CHECKING, Any, Callable

from core.ablate.variants import VARIANTS, resized_px
from core.config import Config, to_dict

if TYPE_CHECKING:
    from core.ablate.runner import Plan
    from core.cluster.connect import ClusterSpec

__all__ = ["variant_config", "prepare_frames", "prepare_task"]

_PREP_SECTIONS = ("grid", "norm", "accum", "labels", "freespace")


def variant_config(plan: "Plan", variant: str, seed: int) -> tuple[Config, int | None]:
    """The config of one run (the variant's change of the baseline, ``train.seed`` = seed) and its
    training crop in px (None: the whole grid)."""
    import dataclasses

    v = VARIANTS[variant]
    cfg = v.apply(plan.config)
    cfg = cfg.replace(train=dataclasses.replace(cfg.train, seed=int(seed)))
    crop = plan.crop
    if crop is not None:
        crop = min(resized_px(crop, v.crop_scale), cfg.grid.size_px)
    return cfg, crop


def _tasks(plan: "Plan", cache: Path) -> tuple[list[tuple[Any, list[int]]], int]:
    """(dataset, frame indices not cached yet) per (distinct config, source); and the configs' count."""
    from core.data import FrameDataset

    configs: dict[str, Config] = {}
    for v in plan.variants:
        cfg, _ = variant_config(plan, v, 0)
        key = json.dumps({k: to_dict(getattr(cfg, k)) for k in _PREP_SECTIONS}, sort_keys=True)
        configs.setdefault(key, cfg)
    tasks: list[tuple[Any, list[int]]] = []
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
    return tasks, len(configs)


def prepare_frames(plan: "Plan", cache: Path, emit: Callable[[dict], None], workers: int,
                   cluster: "ClusterSpec | None" = None) -> None:
    """Prepare (and cache) every frame the study's runs read that is not cached yet; ``emit`` gets
    ``{"event": "prepare", "prepared": n, "frames": total}`` as tasks finish (on Ray
    ``tasks_done`` / ``tasks`` instead of ``prepared``)."""
    tasks, n_configs = _tasks(plan, cache)
    n_frames = sum(len(idx) for _, idx in tasks)
    emit({"event": "prepare", "progress": 0.0, "frames": n_frames, "configs": n_configs})
    done = 0

    def count(n: int) -> None:
        nonlocal done
        done += n
        emit({"event": "prepare", "progress": 0.0, "prepared": done, "frames": n_frames})

    if cluster is not None and tasks:
        from core.cluster.tasks import map_tasks

        def finished(d: int, n: int) -> None:  # Ray says how many tasks finished, not which
            emit({"event": "prepare", "progress": 0.0, "tasks_done": d, "tasks": n, "frames": n_frames})

        map_tasks(cluster, prepare_task, tasks, num_cpus=1, progress=finished)
    elif workers > 1 and len(tasks) > 1:
        import multiprocessing as mp

        with mp.get_context("spawn").Pool(min(workers, len(tasks))) as pool:
            for n in pool.imap_unordered(prepare_task, tasks):
                count(n)
    else:
        for task in tasks:
            count(prepare_task(task))


def prepare_task(job: tuple[Any, list[int]]) -> int:
    """One task: prepare (and cache) the frames ``idx`` of one dataset; returns how many."""
    ds, idx = job
    for i in idx:
        ds.raw(i)
    return len(idx)
