"""A function over a list of items as Ray tasks: each item one task, results in item order.

A task whose worker process dies (killed, out of memory) is run again by Ray, up to ``retries`` times;
a task that raises is not retried (the error is the user's to see, it would only happen again). The
function must be a module-level function of an importable module (Ray pickles it by reference), and
its items and results plain data (numpy arrays, dataclasses, dicts).
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import Any, Callable, Sequence, TypeVar

from core.cluster.connect import ClusterSpec, ray_cluster

T = TypeVar("T")
R = TypeVar("R")

Progress = Callable[[int, int], None]  # (tasks finished, tasks in all)


@dataclass(frozen=True)
class TaskTimes:
    """Wall time of a run of tasks (s): from submission to the last result, and how many tasks."""

    wall_s: float
    tasks: int


def map_tasks(spec: ClusterSpec, fn: Callable[..., R], items: Sequence[T], *, num_cpus: float = 1,
              retries: int = 3, progress: Progress | None = None,
              shared: dict[str, Any] | None = None,
              on_result: Callable[[int, R], None] | None = None) -> tuple[list[R], TaskTimes]:
    """``[fn(item) for item in items]`` as Ray tasks on the cluster ``spec`` (joined for the call unless
    one is initialised already). ``shared`` values are put in Ray's object store once and passed to
    every call as keyword arguments (``fn(item, **shared)``). ``progress(done, total)`` is called on
    the driver as tasks finish, ``on_result(index, result)`` too, before it (to keep finished results,
    e.g. for ``--resume``). The first task error is raised on the driver after the others are
    cancelled."""
    with ray_cluster(spec) as ray:
        remote = ray.remote(num_cpus=num_cpus, max_retries=retries, retry_exceptions=False)(_call)
        refs_shared = {k: ray.put(v) for k, v in (shared or {}).items()}
        t0 = time.perf_counter()
        refs = [remote.remote(fn, item, refs_shared) for item in items]
        index = {ref: i for i, ref in enumerate(refs)}
        out: list[Any] = [None] * len(refs)
        pending = list(refs)
        done = 0
        try:
            while pending:
                ready, pending = ray.wait(pending, num_returns=1)
                for ref in ready:
                    out[index[ref]] = ray.get(ref)
                    done += 1
                    if on_result is not None:
                        on_result(index[ref], out[index[ref]])
                if progress is not None:
                    progress(done, len(refs))
        except BaseException:
            for ref in pending:
                ray.cancel(ref, force=True)
            _drain(ray, pending)
            raise
        return out, TaskTimes(time.perf_counter() - t0, len(refs))


def _drain(ray: Any, refs: list[Any]) -> None:
    """Collect the outcome of cancelled tasks (their errors dropped): an error no one fetched is reported
    by Ray later, from one of its native threads (a stray thread in this process, and noise on stderr)."""
    for ref in refs:
        try:
            ray.get(ref, timeout=30)
        except Exception:  # cancelled, failed, or still running after the wait: nothing more to do
            pass


def _call(fn: Callable[..., Any], item: Any, shared: dict[str, Any]) -> Any:
    """The task body: object-store refs in ``shared`` arrive resolved only at the top level, so get them."""
    if shared:
        import ray

        shared = {k: (ray.get(v) if isinstance(v, ray.ObjectRef) else v) for k, v in shared.items()}
    return fn(item, **shared)
