"""``radarviz bench ablate``: the same tiny ablation study (baseline + cleanup_8, one seed each, a
64 px grid, 12 steps; ``--quick``: 4 steps) under each scheduler form: ``--parallel 1`` / ``--parallel 2``
(one-thread child processes) and ``--ray local`` with a 1-CPU and a 2-CPU local cluster (one CPU per
run task).

Per form: the study's wall time (frame preparation, runs, report; the Ray cluster's start and stop
included), the runs' own ``wall_s`` summed, and the per-run overhead: the run's time as the scheduler
saw it (hand-over to result, ``task_s``) minus the time it waited for a CPU (``queued_s``: Ray tasks
are handed over at once) and minus its own ``wall_s``: process start and imports for a child;
task scheduling, worker start, imports and the result's way back for a Ray task. Every form gives the
same runs (tests/core/ablate/test_ray.py checks weights and metrics). The matmul GFLOP/s of the same
run stands beside the times: the machine is shared. (In radarviz.bench, not core.bench: it runs
core.ablate, which trains, and core's benchmarks are independent of the run-level commands.)
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import tempfile
import time
from pathlib import Path
from typing import Any

from core.bench.common import matmul_gflops, print_table, run_standalone, write_json

__all__ = ["main", "tiny_plan"]

FORMS = (("--parallel 1", 1, None), ("--parallel 2", 2, None), ("--ray local, 1 CPU", 1, 1),
         ("--ray local, 2 CPUs", 2, 2))


def tiny_plan(steps: int, **kw: Any):
    """The plan of tests/core/ablate/test_ray.py: the --quick world at 64 px, baseline + cleanup_8, one seed."""
    from core.ablate.runner import Plan
    from core.config import Config
    from core.sources import parse_spec

    cfg = Config()
    cfg = cfg.replace(grid=dataclasses.replace(cfg.grid, size_px=64, extent_m=16.0),
                      model=dataclasses.replace(cfg.model, width=0.125, input_size=64),
                      train=dataclasses.replace(cfg.train, batch_size=1, precision="fp32", workers=0, ckpt_every=1,
                                                log_every=1, warmup_steps=1, channels_last=False)).validate()
    return Plan(config=cfg, variants=["baseline", "cleanup_8"], seeds=1, steps=steps,
                data=[parse_spec("synthetic:urban:seed=1,duration_s=1.5")],
                val=[parse_spec("synthetic:urban:seed=2,duration_s=1.5")], frame_stride=5, val_stride=5, **kw)


def _one(name: str, parallel: int, ray_cpus: int | None, steps: int, tmp: Path) -> dict:
    from core.ablate.runner import run_study
    from core.cluster.connect import ClusterSpec

    cluster = None if ray_cpus is None else ClusterSpec(None, ray_cpus)
    out = tmp / name.replace(" ", "_").replace(",", "")
    t0 = time.perf_counter()
    run_study(tiny_plan(steps, parallel=parallel, cluster=cluster), out, emit=lambda rec: None, log=lambda s: None)
    wall = time.perf_counter() - t0
    runs = json.loads((out / "report.json").read_text())["runs"]
    done = [r for r in runs if r["status"] == "done"]
    over = [r["task_s"] - r["queued_s"] - r["wall_s"] for r in done]
    return {"form": name, "study s": wall, "runs wall_s sum": sum(r["wall_s"] for r in done),
            "overhead s/run": sum(over) / len(over) if over else float("nan"), "runs done": f"{len(done)}/{len(runs)}",
            "fs IoU": ",".join(f"{r['metrics']['fs_iou']:.4f}" for r in done)}


def main(args: argparse.Namespace) -> int:
    steps = 4 if getattr(args, "quick", False) else 12
    gflops = matmul_gflops()
    rows = []
    with tempfile.TemporaryDirectory(prefix="radarviz-bench-ablate-") as t:
        for name, parallel, ray_cpus in FORMS:
            rows.append(_one(name, parallel, ray_cpus, steps, Path(t)))
    gflops_after = matmul_gflops()
    print_table(f"ablate: 2 runs x {steps} steps at 64 px, one thread each (matmul {gflops:.0f} GFLOP/s before, "
                f"{gflops_after:.0f} after)", rows,
                ["form", "study s", "runs wall_s sum", "overhead s/run", "runs done", "fs IoU"])
    write_json(getattr(args, "json", None), {"steps": steps, "matmul_gflops": [gflops, gflops_after], "forms": rows})
    return 0


if __name__ == "__main__":
    run_standalone(main, __doc__)
