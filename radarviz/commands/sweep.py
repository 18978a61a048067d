"""``radarviz sweep``: one parameter over a list of values, evaluated over the whole data.

    radarviz sweep --checkpoint CKPT --data SPEC [--data ...] --param NAME --values V1,V2,... --out DIR
                   [--overwrite] [--frames N] [--every K] [--precision fp32|bf16] [--min-score S]
                   [--cache DIR] [--threads T] [--labels FILE]
                   [--ray local|auto|ADDRESS [--ray-cpus N] [--ray-chunk N] [--resume]]

NAME: ``model.score_thresholds.vehicle`` (``.pedestrian``, ``.cyclist``), ``labels.min_radar_points``,
``labels.filter_range_m``, ``accum.rcs_min_dbsm``, ``accum.window_s``, ``model.p_occ``. CKPT and SPEC
as ``radarviz eval`` takes them; the frames are chosen the same way (labelled frames, ``--frames``
per source, ``--every``). Only what the parameter feeds is recomputed (see ``core.sweep.params``); with
``--cache DIR`` the network pass of a score-threshold or label sweep is stored there and reused by the
next sweep of the same checkpoint, data and config. DIR receives sweep.json (``radarviz-sweep/1``,
see ``core.sweep.output``) and sweep.png; ``--labels FILE`` (a ``radarviz-label-corrections/1`` file of corrected
labels, as ``radarviz eval --labels`` and ``train --labels`` take it; one ``--data`` source) replaces the
labels of the frames it lists before the frames are chosen, and is part of the ``--cache`` key; at the
checkpoint's own value the metrics equal ``radarviz eval``'s report.json run on the same data. Progress:
one bar on stderr at a terminal, ``progress: I/N`` lines on stdout for the app (``core.progress``), then
``sweep: DIR``. ``--ray``: the network passes run as Ray tasks (``core.sweep.cluster``, one per value,
source and chunk of frames for an input parameter; the base pass otherwise), the same sweep.json
(its meta then names the cluster and the task count; docs/cluster.md).
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

from core.cluster.work import spec_of
from core.errors import DataError

__all__ = ["add_arguments", "run"]


def add_arguments(p: argparse.ArgumentParser) -> None:
    from core.sweep.params import PARAMS

    p.add_argument("--checkpoint", required=True, metavar="CKPT", help="checkpoint path or 'bundled'")
    p.add_argument("--data", action="append", required=True, metavar="SPEC",
                   help="synthetic:urban:seed=101, nuscenes:/path[:scene], rosbag:/path or a session folder (repeat to pool)")
    p.add_argument("--param", required=True, metavar="NAME", help="one of: " + ", ".join(PARAMS))
    p.add_argument("--values", required=True, metavar="V1,V2,...", help="comma-separated values")
    p.add_argument("--out", required=True, metavar="DIR", help="sweep folder to create")
    p.add_argument("--overwrite", action="store_true", help="replace a sweep folder radarviz wrote")
    p.add_argument("--frames", type=int, default=None, metavar="N", help="at most N frames per source")
    p.add_argument("--every", type=int, default=1, metavar="K", help="use every K-th frame")
    p.add_argument("--precision", default=None, choices=("fp32", "bf16"),
                   help="network precision on PyTorch (default: the checkpoint's default setting on this "
                        "machine, as the app and radarviz eval run it)")
    p.add_argument("--min-score", type=float, default=None,
                   help="score floor of the decoded boxes for AP (default: radarviz eval's)")
    p.add_argument("--cache", default=None, metavar="DIR",
                   help="keep the network pass here for later sweeps (score thresholds, label clean-up)")
    p.add_argument("--threads", type=int, default=None, help="torch threads (default: torch's)")
    p.add_argument("--labels", default=None, metavar="FILE",
                   help="corrected labels (radarviz-label-corrections/1 JSON) that replace the source's on the frames they list")
    from core.cluster.work import add_ray_arguments

    add_ray_arguments(p, resume=True)


def _labelled_sources(args, open_data):
    """The --data sources, with the --labels file's corrected labels on them (as radarviz eval applies
    them: the file goes with exactly one source)."""
    if not args.labels:
        return [open_data(d) for d in args.data]
    from core.sources.relabel import load_corrected_labels, with_labels

    corrected = load_corrected_labels(args.labels)
    if len(args.data) != 1:
        raise DataError(f"--labels applies to exactly one --data source, got {len(args.data)} "
                        f"(pass the one sequence the labels were made on)", path=args.labels)
    return [(with_labels(seq, corrected), name) for seq, name in (open_data(d) for d in args.data)]


def _candidates(args, sources):
    """(sequence, name, frame indices under --every / --frames) per source, labelled or not."""
    out = []
    for seq, name in sources:
        idx = list(range(0, len(seq), args.every))
        if args.frames is not None:
            idx = idx[: args.frames]
        if not idx:
            raise DataError("the data source has no frames", path=name)
        out.append((seq, name, idx))
    return out


def _plan(candidates):
    """The candidates' labelled frames (reading each frame); DataError when none has labels."""
    plan = [(seq, name, [i for i in idx if seq[i].boxes is not None]) for seq, name, idx in candidates]
    if not any(ix for _, _, ix in plan):
        raise DataError("none of the selected frames has labels (nothing to sweep over)",
                        path=", ".join(n for _, n, _ in plan))
    return plan


def _labels_digest(args) -> str:
    """SHA-256 of the --labels file: the corrected labels are part of every key a pass is kept under."""
    from core.inference.choice import checkpoint_digest  # a file's SHA-256

    return checkpoint_digest(args.labels)


def _cached_pass(args, p, path, cfg, min_score, candidates):
    """(key, stored pass) for --cache; the key is made of the candidate frames, and the stored pass
    says which of them are labelled, so a pass from the cache reads no frame of the data."""
    from core.sweep.engine import needs_of
    from core.sweep.store import cache_key, load_cache

    if not args.cache or p.stage not in ("decode", "labels"):
        return None, None
    data = [n for _, n, _ in candidates]
    if args.labels:  # the stored pass holds the labels: corrected ones are another pass
        data.append("labels:" + _labels_digest(args))
    key = cache_key(path, data, [ix for _, _, ix in candidates], cfg, min_score, args.precision, args.backend)
    cache = load_cache(Path(args.cache), key, needs_of(p))
    ok = cache is not None and cache.plan_frames is not None and len(cache.plan_frames) == len(candidates)
    return key, cache if ok else None


class _Forward:
    """``core.runio.make_forward(model, precision, calib, backend)``, made on the first call (or when its
    name is asked); ``calib()``: int8 calibration inputs."""

    def __init__(self, model: object, precision: str, backend: str = "torch", calib=None) -> None:
        self._model, self._precision, self._backend, self._calib, self._fn = model, precision, backend, calib, None

    def _get(self):
        from core.evaluate import make_forward

        if self._fn is None:
            calib = self._calib() if self._precision == "int8" and self._calib is not None else None
            self._fn = make_forward(self._model, self._precision, calib, backend=self._backend)
        return self._fn

    def name(self) -> str:
        return self._get().session.name

    def __call__(self, x):
        return self._get()(x)


def _cluster_passes(args, spec, model, path, plan, calib, min_score):
    """core.sweep.cluster.ClusterPasses for --ray (None without it): the passes as Ray tasks."""
    if spec is None:
        return None
    import torch

    from core.cluster.work import ChunkStore
    from core.inference.choice import checkpoint_digest
    from core.sweep.cluster import ClusterPasses

    return ClusterPasses(spec, model, plan, backend=args.backend, precision=args.precision,
                         calib=calib() if args.precision == "int8" else None, min_score=min_score,
                         threads=torch.get_num_threads(), chunk=args.ray_chunk,
                         line=lambda i, n: f"progress: {i}/{n} tasks on ray {spec.label}",
                         store=ChunkStore(Path(args.out), bool(args.resume)),
                         tag=checkpoint_digest(path) + (f" labels {_labels_digest(args)}" if args.labels else ""))


def run(args: argparse.Namespace) -> int:
    import torch

    from core.evaluate import DEFAULT_MIN_SCORE, collect_skips, load_model, open_data
    from core.fsio import check_replaceable
    from core.memory import check_memory
    from core.progress import progress_bar
    from core.sweep import best_of, param, parse_values, sweep, sweep_record, value_of, write_sweep_dir
    from core.sweep.store import save_cache

    if args.threads:
        torch.set_num_threads(args.threads)
    out = Path(args.out)
    check_replaceable(out, args.overwrite, kind="sweep")
    spec = spec_of(args)
    if args.frames is not None and args.frames < 1:
        raise DataError(f"--frames must be at least 1, got {args.frames}")
    if args.every < 1:
        raise DataError(f"--every must be at least 1, got {args.every}")
    p = param(args.param)
    values = parse_values(p, args.values)
    min_score = DEFAULT_MIN_SCORE if args.min_score is None else float(args.min_score)
    if not 0.0 < min_score < 1.0:
        raise DataError(f"--min-score must be in (0, 1), got {min_score}")
    model, cfg, path = load_model(args.checkpoint)
    check_memory(cfg, "eval", path)  # core.memory: before any frame is prepared
    if args.precision is None:  # the one default setting (core.inference.choice.default_for)
        from core.inference.choice import default_for

        args.backend, args.precision, why = default_for(path)
        print(f"inference: {args.backend} {args.precision} ({why})", flush=True)
    else:
        args.backend = "torch"
    t_start, cpu_start = time.perf_counter(), time.process_time()
    with collect_skips() as skips:
        candidates = _candidates(args, _labelled_sources(args, open_data))
        key, cache = _cached_pass(args, p, path, cfg, min_score, candidates)
        cached = cache is not None
        if cache is not None and cache.plan_frames is not None:  # (the stored pass has them)
            plan = [(seq, name, list(ix)) for (seq, name, _), ix in zip(candidates, cache.plan_frames)]
        else:
            plan = _plan(candidates)
        res = f"{cfg.grid.size_px}x{cfg.grid.size_px}"
        setting = "" if (args.backend, args.precision) == ("torch", "fp32") else f" {args.backend} {args.precision}"
        info = {"name": f"{path.stem} {res}{setting}",
                "checkpoint": str(path), "resolution": res, "backend": args.backend, "precision": args.precision,
                "session": "", "data": [n for _, n, _ in plan],
                "frames": {n: ix for _, n, ix in plan}, "parity": None, "calibration": ""}
        def calib():  # int8 (only when it is the default): inputs of the first labelled frames
            from core.runio import prepared_frames

            seq, name, ix = next((q for q in plan if q[2]), plan[0])
            return [f.x[None] for f in prepared_frames(seq, cfg, ix[:8], name)]

        forward = _Forward(model, args.precision, args.backend, calib)
        # a pass from the cache needs no network: the session is loaded only when a frame is run
        info["session"] = cache.session if cache is not None and cache.session else forward.name()

        passes = _cluster_passes(args, spec, model, path, plan, calib, min_score)
        with progress_bar(None, f"sweep {args.param}", unit="step", record=lambda i, n: f"progress: {i}/{n}") as bar:
            runs, cache = sweep(forward, plan, cfg, args.param, values, min_score=min_score, run_info=info,
                                cache=cache, progress=bar.tick, passes=passes)
        if key is not None and cache is not None and not cached:
            cache.session, cache.plan_frames = info["session"], [ix for _, _, ix in plan]
            save_cache(Path(args.cache), key, cache)
    best = best_of(args.param, runs)
    seconds, cpu = time.perf_counter() - t_start, time.process_time() - cpu_start
    meta = {"created_utc": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()), "command": " ".join(sys.argv),
            "stage": p.stage, "seconds": seconds, "cpu_seconds": cpu, "base_pass_cached": cached,
            "base_pass_seconds": None if cache is None else cache.seconds, "skipped": skips.summary(),
            "labels": args.labels}
    if passes is not None and passes.meta is not None:
        meta["cluster"] = passes.meta
    record = sweep_record(args.param, values, runs, best, current=value_of(cfg, args.param), meta=meta)
    write_sweep_dir(out, record, args.overwrite)
    if passes is not None and passes.store is not None:
        passes.store.clear()  # the finished tasks were kept for --resume only
    _print_result(args.param, p, runs, best, seconds, cpu, cached)
    print(f"sweep: {out}", flush=True)
    return 0


def _print_result(name, p, runs, best, seconds, cpu, cached):
    nf = runs[0]["n_frames"] if runs else 0
    for r in runs:
        print(f"{name} = {r['value']:g}: {best['metric_name']} {p.metric(r):.4f}")
    bv = "none" if best["value"] is None else f"{best['value']:g}"
    print(f"best {name} = {bv} ({best['metric_name']} {best['metric']:.4f}); {len(runs)} values over "
          f"{nf} frames in {seconds:.1f} s ({cpu:.1f} s CPU)" + (" (network pass from the cache)" if cached else ""))
