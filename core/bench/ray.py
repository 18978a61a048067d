"""``radarviz bench ray``: eval and the RCS sweep on a local Ray cluster of 1 and 2 workers against the
local run (same frames, same results), the cost of a task, and the estimate for nuScenes on N nodes.

Data: ``--drives`` synthetic urban drives (seeds 0..), the first ``--frames`` labelled frames of each,
the bundled checkpoint (800 x 800 input) on PyTorch fp32 with one torch thread per worker (the local
reference runs with one thread too, so its numbers are the Ray runs' bit for bit; the local run with
torch's default threads is timed beside). Times are wall clock in this process, each the fastest of
``--repeats`` runs (default 1; the matmul figure and the load average of the same run say how loaded
the machine was).

Task cost: a trivial task's round trip on a warm one-CPU cluster (``round_trip_ms``), and the fixed
cost of an eval chunk, from the same frames in chunks of 1 and of ``--chunk`` frames on one worker:
``(T(1) - T(chunk)) / (tasks(1) - tasks(chunk))``. The estimate for the 850 nuScenes scenes (about
40 labelled key frames each) on N nodes of c cores follows docs/cluster.md:
``T = start + (F * t_frame + tasks * t_task) / (N * c * efficiency)``, with t_frame the one-worker Ray
time per frame, efficiency the measured 1 -> 2 worker speed-up over 2, and tasks = F / chunk.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import time
from typing import Any

from core.bench.common import matmul_gflops, print_table, run_standalone, write_json

NUSCENES_FRAMES = 850 * 40  # trainval scenes x labelled key frames (2 Hz over 20 s)
SWEEP_VALUES = 8  # the demo sweep of the RCS cutoff


def _setup(drives: int, frames: int) -> tuple[Any, Any, list]:
    """(model, cfg, plan): the bundled checkpoint and ``drives`` synthetic drives' first labelled frames."""
    from core.runio import load_model
    from core.sources.synthetic import make_sequence

    model, cfg, _ = load_model("bundled")
    plan = []
    for k in range(drives):
        seq = make_sequence("urban", seed=k, duration_s=max(2.0, frames * 0.6), rig="paper8")
        ix = [i for i in range(len(seq)) if seq[i].boxes is not None][:frames]
        plan.append((seq, f"synthetic:urban:seed={k}", ix))
    return model, cfg, plan


def _local_eval(model: Any, cfg: Any, plan: list, threads: int) -> tuple[float, dict]:
    import torch

    from core.runio import compared_forward, evaluate_frames, prepared_frames

    torch.set_num_threads(threads)
    t0 = time.perf_counter()
    forward, parity, _ = compared_forward(model, "torch", "fp32", None)
    frames = (f for seq, src, ix in plan for f in prepared_frames(seq, cfg, ix, src))
    res = evaluate_frames(forward, frames, cfg)
    return time.perf_counter() - t0, {"detection": res["detection"], "freespace": res["freespace"],
                                      "parity": parity.result()}


def _ray_eval(spec: Any, model: Any, cfg: Any, plan: list, chunk: int) -> tuple[float, dict, dict]:
    from core.evaluate_ray import EvalContext, RunSetting, evaluate_on_cluster

    ctx = EvalContext(models=[model], cfgs=[cfg], sources=[s for s, _, _ in plan], names=[n for _, n, _ in plan],
                      settings=[RunSetting(0, "torch", "fp32")], min_score=0.05, threads=1)
    t0 = time.perf_counter()
    out, cluster = evaluate_on_cluster(spec, ctx, [ix for _, _, ix in plan], chunk)
    o = out[0]
    return time.perf_counter() - t0, {"detection": o["detection"], "freespace": o["freespace"],
                                      "parity": o["parity"]}, cluster


def _sweep(model: Any, cfg: Any, plan: list, values: list[float], spec: Any, chunk: int) -> tuple[float, list]:
    import torch

    from core.runio import make_forward
    from core.sweep import sweep
    from core.sweep.cluster import ClusterPasses

    torch.set_num_threads(1)
    passes = None if spec is None else ClusterPasses(spec, model, plan, backend="torch", precision="fp32", calib=None,
                                                     min_score=0.05, threads=1, chunk=chunk)
    t0 = time.perf_counter()
    runs, _ = sweep(make_forward(model), plan, cfg, "accum.rcs_min_dbsm", values, min_score=0.05, passes=passes)
    keep = [{k: r[k] for k in ("value", "detection", "freespace", "n_frames")} for r in runs]
    return time.perf_counter() - t0, keep


def _best(repeats: int, fn: Any, *a: Any) -> Any:
    """fn(*a) ``repeats`` times; the result of the fastest run (its time first): other jobs' load on a
    shared machine only ever adds time."""
    return min((fn(*a) for _ in range(max(1, repeats))), key=lambda r: r[0])


def _same(a: Any, b: Any) -> bool:
    return json.dumps(a, sort_keys=True, default=str) == json.dumps(b, sort_keys=True, default=str)


def _on_cluster(k: int, model: Any, cfg: Any, plan: list, values: list[float], chunk: int,
                overheads: bool, repeats: int) -> dict[str, Any]:
    """Start a local cluster of k CPUs, warm its workers, time eval and the sweep (and, for k = 1, the task costs)."""
    import ray

    from core.cluster.connect import ClusterSpec
    from core.cluster.tasks import map_tasks

    os.environ.setdefault("RAY_USAGE_STATS_ENABLED", "0")
    spec = ClusterSpec(None, k)
    t0 = time.perf_counter()
    ray.init(num_cpus=k, include_dashboard=False, _node_ip_address="127.0.0.1", log_to_driver=False,
             configure_logging=False)
    out: dict[str, Any] = {"workers": k, "start_s": time.perf_counter() - t0}
    try:
        _ray_eval(spec, model, cfg, plan, 1)  # warm: one task per frame, so every worker has imported torch and core
        if overheads:
            n = 40
            _, times = map_tasks(spec, abs, list(range(n)))
            out["round_trip_ms"] = 1000.0 * times.wall_s / n
        out["eval_s"], out["eval"], cluster = _best(repeats, _ray_eval, spec, model, cfg, plan, chunk)
        out["eval_tasks"] = cluster["tasks"]
        if overheads:
            t1, _, c1 = _best(repeats, _ray_eval, spec, model, cfg, plan, 1)
            out["chunk_cost_ms"] = 1000.0 * (t1 - out["eval_s"]) / max(c1["tasks"] - cluster["tasks"], 1)
        out["sweep_s"], out["sweep"] = _best(repeats, _sweep, model, cfg, plan, values, spec, chunk)
    finally:
        ray.shutdown()
    return out


def _estimate(t_eval: float, t_frame: float, t_task_s: float, eff: float, start_s: float,
              chunk: int) -> list[dict[str, Any]]:
    """Hours for eval and an 8-value RCS sweep over NUSCENES_FRAMES on N nodes of c cores (docs/cluster.md);
    t_eval / t_frame: one worker's seconds per frame of eval (with its parity forward) / of a sweep pass."""
    rows = []
    for cores in (2, 32):
        for nodes in (1, 4, 16, 64):
            row: dict[str, Any] = {"nodes": nodes, "cores_per_node": cores}
            for what, frames, t_one in (("eval_h", NUSCENES_FRAMES, t_eval),
                                        ("rcs_sweep_h", NUSCENES_FRAMES * SWEEP_VALUES, t_frame)):
                tasks = math.ceil(frames / chunk)
                row[what] = (start_s + (frames * t_one + tasks * t_task_s) / (nodes * cores * eff)) / 3600.0
            rows.append(row)
    return rows


_DEFAULT_THREADS: list[int] = []


def main(args: argparse.Namespace) -> int:  # long: one benchmark, its cases and tables in order
    import torch

    _DEFAULT_THREADS[:] = [torch.get_num_threads()]
    quick = bool(getattr(args, "quick", False))
    drives, frames, chunk = (2, 2, 2) if quick else (4, 6, 3)
    values = [-40.0, -10.0] if quick else [-40.0, -20.0, -10.0]
    gflops = matmul_gflops()
    print(f"matmul reference: {gflops:.1f} GFLOP/s (fp32 4096^2, torch); load average "
          f"{os.getloadavg()[0]:.2f} on {os.cpu_count()} CPUs")
    model, cfg, plan = _setup(drives, frames)
    n_frames = sum(len(ix) for _, _, ix in plan)
    repeats = int(getattr(args, "repeats", None) or 1)
    print(f"{drives} drives x {frames} frames = {n_frames} frames, {len(values)} RCS values, chunk {chunk}; "
          f"each time the fastest of {repeats} run(s)")
    loc1_s, loc1 = _best(repeats, _local_eval, model, cfg, plan, 1)
    loc2_s, _ = _best(repeats, _local_eval, model, cfg, plan, torch_default_threads())
    sw_loc_s, sw_loc = _best(repeats, _sweep, model, cfg, plan, values, None, chunk)
    ray1 = _on_cluster(1, model, cfg, plan, values, chunk, True, repeats)
    ray2 = _on_cluster(2, model, cfg, plan, values, chunk, False, repeats)
    rows: list[dict[str, Any]] = [{"run": "local, 1 thread", "eval_s": loc1_s, "sweep_s": sw_loc_s, "same": "reference"},
            {"run": f"local, {torch_default_threads()} threads", "eval_s": loc2_s, "sweep_s": None, "same": "-"}]
    for r in (ray1, ray2):
        same = _same(r["eval"], loc1) and _same(r["sweep"], sw_loc)
        rows.append({"run": f"ray local, {r['workers']} worker(s)", "eval_s": r["eval_s"], "sweep_s": r["sweep_s"],
                     "start_s": r["start_s"], "tasks": r["eval_tasks"], "same": "yes" if same else "NO"})
    for row in rows:
        row["eval_speedup"] = loc1_s / row["eval_s"]
        row["sweep_speedup"] = sw_loc_s / row["sweep_s"] if row["sweep_s"] else None
        row["gflops"] = gflops
    print_table(f"eval ({n_frames} frames) and the RCS sweep ({len(values)} values x {n_frames} frames), wall s; "
                "speed-up against the local 1-thread run", rows,
                ["run", "eval_s", "eval_speedup", "sweep_s", "sweep_speedup", "start_s", "tasks", "same", "gflops"])
    s12 = ray1["sweep_s"] / ray2["sweep_s"]
    e12 = ray1["eval_s"] / ray2["eval_s"]
    t_task = ray1["chunk_cost_ms"] / 1000.0
    t_frame = max((ray1["sweep_s"] - ray1["eval_tasks"] * len(values) * t_task) / (n_frames * len(values)), 1e-6)
    t_eval = max((ray1["eval_s"] - ray1["eval_tasks"] * t_task) / n_frames, 1e-6)
    print(f"\n1 -> 2 workers: eval x{e12:.2f}, sweep x{s12:.2f}; trivial task round trip {ray1['round_trip_ms']:.1f} ms; "
          f"fixed cost per eval chunk {ray1['chunk_cost_ms']:.0f} ms; per frame per worker: eval {t_eval:.3f} s, "
          f"sweep pass {t_frame:.3f} s (matmul {gflops:.1f} GFLOP/s)")
    eff = min(max(s12 / 2.0, 0.05), 1.0)
    est = _estimate(t_eval, t_frame, t_task, eff, ray1["start_s"], 16)
    print_table(f"estimate: {NUSCENES_FRAMES} nuScenes frames (850 scenes x 40), chunk 16, efficiency {eff:.2f}, "
                "this machine's per-core speed, hours", est, ["nodes", "cores_per_node", "eval_h", "rcs_sweep_h"])
    write_json(getattr(args, "json", None), {"matmul_gflops": gflops, "frames": n_frames, "values": values,
                                             "runs": rows, "round_trip_ms": ray1["round_trip_ms"],
                                             "chunk_cost_ms": ray1["chunk_cost_ms"], "t_frame_s": t_frame, "t_eval_s": t_eval,
                                             "efficiency": eff, "estimate": est, "quick": quick})
    return 0


def torch_default_threads() -> int:
    """torch's default intra-op threads here (what a run without --threads uses), read before any is set."""
    return _DEFAULT_THREADS[0]


if __name__ == "__main__":
    run_standalone(main, __doc__)
