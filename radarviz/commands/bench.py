"""``radarviz bench [TARGET]``: dispatches to the benchmark modules (each prints a table; --json writes figures)."""

from __future__ import annotations

import argparse
import importlib

from core.bench.common import add_bench_arguments
from core.errors import DataError

TARGETS: dict[str, str] = {
    "frame": "core.bench.frame",  # default: one frame end to end (accumulate -> RDM)
    "sim": "core.bench.sim",
    "preprocess": "core.bench.preprocess",
    "model": "core.bench.model",
    "gpu": "core.bench.gpu",  # the network on a CUDA device against its own GEMM floor (exits 0 without one)
    "ingest": "core.bench.ingest",
    "ingest-vendor": "core.bench.ingest_vendor",  # a 50 s, 60 Hz ARS430-like vendor bag: MB/s, detections/s
    "review": "core.bench.review",  # planted label errors: share found by the review queue, build time
    "review-demo": "core.bench.review_demo",  # demo queue: top rows that are pieces of labelled long vehicles
    "ray": "core.bench.ray",  # eval and the RCS sweep on 1 and 2 Ray workers against the local run; task cost
    "app": "radarviz.bench.app",
    "labelling": "radarviz.bench.labelling",  # edit confirmation, responsiveness during a job
    "ablate": "radarviz.bench.ablate",  # a tiny study under --parallel 1/2 and --ray local (1/2 CPUs): wall, per-run overhead
    "memory": "radarviz.bench.memory",  # server RSS after playing the session twice against the cache budget
}


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("target", nargs="?", default="frame", choices=list(TARGETS))
    add_bench_arguments(p)


def run(args: argparse.Namespace) -> int:
    name = TARGETS[args.target]
    try:
        module = importlib.import_module(name)
    except ModuleNotFoundError as e:
        if e.name is None or not name.startswith(e.name):
            raise
        # radarviz.bench is not in the wheel: the app benchmarks need the repository (sessions/, models/)
        raise DataError(f"radarviz bench {args.target}: {name} is not installed; run it from a source "
                        f"checkout (pip install -e .)") from None
    return int(module.main(args) or 0)
