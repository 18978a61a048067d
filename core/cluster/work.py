"""What the commands' Ray code shares: the ``--ray`` arguments, frame chunks, the context a worker
fetches once, the CPUs a task asks for, and one progress bar counting finished tasks.

A command puts one *context* object (models, opened sources, configs) in Ray's object store and sends
tasks that carry only its reference and a few indices; :func:`worker_context` fetches it once per
worker process and keeps it (with whatever the task body caches on it, e.g. inference sessions).
Ray is imported only inside these functions, and only when a command was given ``--ray``.
"""

from __future__ import annotations

import argparse
import contextlib
import hashlib
import json
import pickle
import shutil
from collections import OrderedDict
from pathlib import Path
from typing import Any, Callable, Iterator, Sequence

from core.cluster.connect import ClusterSpec, check_reachable, parse_spec
from core.cluster.tasks import Progress, TaskTimes, map_tasks
from core.errors import DataError
from core.fsio import atomic_write

__all__ = ["add_ray_arguments", "spec_of", "ChunkStore", "map_stored", "frame_chunks", "worker_context", "task_cpus", "task_bar",
           "cluster_meta", "DEFAULT_CHUNK"]

DEFAULT_CHUNK = 8  # frames per task: large enough that the per-task cost (a few ms) is small beside it
_KEEP = 2  # contexts a worker process keeps (one command's, and the one before)
_CONTEXTS: OrderedDict[str, Any] = OrderedDict()


def add_ray_arguments(p: argparse.ArgumentParser, resume: bool = False) -> None:
    """``--ray local|auto|ADDRESS``, ``--ray-cpus N`` (local cluster) and ``--ray-chunk N`` (frames per task);
    ``resume``: also ``--resume`` (reuse the finished tasks an interrupted ``--ray`` run kept)."""
    p.add_argument("--ray", default=None, metavar="local|auto|ADDRESS",
                   help="run the frames as Ray tasks: 'local' (a cluster of this machine on 127.0.0.1), 'auto' "
                        "(the cluster of `ray start` here) or HOST:PORT / ray://HOST:PORT (pip install radarviz[ray]); "
                        "the results equal the local run's with the same --threads")
    p.add_argument("--ray-cpus", type=int, default=None, metavar="N", help="CPUs of the --ray local cluster "
                   "(default: all of this machine's)")
    p.add_argument("--ray-chunk", type=int, default=DEFAULT_CHUNK, metavar="N",
                   help=f"frames per Ray task (default {DEFAULT_CHUNK})")
    if resume:
        p.add_argument("--resume", action="store_true",
                       help="with --ray: reuse the tasks an interrupted run of the same command finished "
                            "(kept beside the output in .<name>.ray-chunks/ until the output is written)")


def spec_of(args: argparse.Namespace) -> ClusterSpec | None:
    """The cluster of the parsed ``--ray`` arguments (None: run here, in-process); DataError on bad values."""
    cpus, chunk = getattr(args, "ray_cpus", None), getattr(args, "ray_chunk", DEFAULT_CHUNK)
    if cpus is not None and cpus < 1:
        raise DataError(f"--ray-cpus must be at least 1, got {cpus}")
    if chunk < 1:
        raise DataError(f"--ray-chunk must be at least 1, got {chunk}")
    if getattr(args, "resume", False) and getattr(args, "ray", None) is None:
        raise DataError("--resume continues an interrupted --ray run: give the same --ray too")
    spec = parse_spec(getattr(args, "ray", None), cpus)
    if spec is not None:
        check_reachable(spec)  # before any work: a wrong address is one line, not an endless retry
    return spec


def frame_chunks(frames: list[list[int]], size: int) -> list[tuple[int, list[int]]]:
    """(source index, frame indices) pieces of at most ``size`` frames each, in plan order: merging the
    pieces' results in this order is merging the frames in the order the local run takes them."""
    return [(s, ix[k:k + size]) for s, ix in enumerate(frames) for k in range(0, len(ix), size)]


def worker_context(ref: Any) -> Any:
    """The object behind an object-store reference, fetched once per worker process (the last two kept)."""
    import ray

    key = ref.hex()
    if key not in _CONTEXTS:
        _CONTEXTS[key] = ray.get(ref)
        while len(_CONTEXTS) > _KEEP:
            _CONTEXTS.popitem(last=False)
    _CONTEXTS.move_to_end(key)
    return _CONTEXTS[key]


def task_cpus(ray: Any, threads: int) -> int:
    """CPUs one task asks for: the torch threads it runs (so the scheduler never oversubscribes a node),
    at most the CPUs of the cluster's largest node (a task that fits no node would wait for ever)."""
    per_node = [n.get("Resources", {}).get("CPU", 0) for n in ray.nodes() if n.get("Alive")]
    most = int(max(per_node, default=1))
    return max(1, min(int(threads), most))


@contextlib.contextmanager
def task_bar(desc: str, line: Callable[[int, int], str] | None = None) -> Iterator[Progress]:
    """A progress callback (tasks done, tasks in all): one bar of finished tasks (core.progress: on
    stderr at a terminal) and ``line(done, total)``, the ``progress:`` record the app's jobs read on
    stdout; the bar closes on exit."""
    from core.progress import progress_bar

    with progress_bar(None, desc, unit="task", record=line) as bar:
        yield bar.set


def cluster_meta(spec: ClusterSpec, times: TaskTimes, cpus_per_task: int) -> dict[str, Any]:
    """How a report names where it ran: {"address": "local" | the address, "tasks", "cpus_per_task", "wall_s"}."""
    return {"address": spec.label, "tasks": times.tasks, "cpus_per_task": cpus_per_task, "wall_s": times.wall_s}


class ChunkStore:
    """Finished task results of a ``--ray`` run, kept beside its output (``.<name>.ray-chunks/``) until
    the output is written: one pickle per task, named by the digest of everything the task reads, so
    an entry from another checkpoint, config or frame list is never taken. Written by this program
    only (pickle: never point ``--resume`` at a folder someone else can write)."""

    def __init__(self, output: Path, resume: bool) -> None:
        self.folder = output.parent / f".{output.name}.ray-chunks"
        self.resume = resume

    @staticmethod
    def key(*parts: Any) -> str:
        return hashlib.sha256(json.dumps(parts, sort_keys=True, default=str).encode()).hexdigest()[:32]

    def get(self, key: str) -> Any | None:
        """The kept result (only with ``resume``), None when absent or unreadable."""
        path = self.folder / f"{key}.pkl"
        if not self.resume or not path.is_file():
            return None
        try:
            return pickle.loads(path.read_bytes())
        except (OSError, pickle.UnpicklingError, EOFError, AttributeError, ImportError):
            return None

    def put(self, key: str, value: Any) -> None:
        self.folder.mkdir(parents=True, exist_ok=True)
        atomic_write(self.folder / f"{key}.pkl", pickle.dumps(value), fsync=False)

    def clear(self) -> None:
        shutil.rmtree(self.folder, ignore_errors=True)


def map_stored(spec: ClusterSpec, fn: Callable[[Any], Any], items: Sequence[Any], keys: Sequence[str],
               store: ChunkStore | None, *, num_cpus: float, progress: Progress | None = None
               ) -> tuple[list[Any], TaskTimes, int]:
    """:func:`core.cluster.tasks.map_tasks` that keeps each result in ``store`` as it arrives and, with
    ``store.resume``, takes the results kept there instead of running their tasks again. Returns the
    results in item order, the run's times and how many results came from the store."""
    kept = [store.get(k) for k in keys] if store is not None else [None] * len(items)
    todo = [i for i, r in enumerate(kept) if r is None]

    def keep(j: int, result: Any) -> None:
        if store is not None:
            store.put(keys[todo[j]], result)

    def shifted(done: int, total: int) -> None:
        if progress is not None:
            progress(len(items) - len(todo) + done, len(items))

    ran, times = map_tasks(spec, fn, [items[i] for i in todo], num_cpus=num_cpus, progress=shifted,
                           on_result=keep)
    for i, r in zip(todo, ran):
        kept[i] = r
    return kept, times, len(items) - len(todo)
