"""``radarviz ablate``: train and evaluate every variant of the paper's design choices over seeds.

    radarviz ablate --config FILE --data SPEC... --val SPEC... [--variants NAME,...] [--steps N]
                    [--seeds K] --out DIR [--resume [--report-only]] [--quick] [--crop PX] [--no-flip]
                    [--frame-stride K] [--val-stride K] [--parallel N | --ray auto|ADDRESS|local]
                    [--cpus-per-run C] [--ray-cpus N]

Writes DIR/report.md, DIR/report.json and PNG plots (see core.ablate). ``--quick`` runs every variant
for a few steps on a tiny synthetic world in this process (a test of the whole path, not a result).
``--ray`` runs every run as a Ray task of C CPUs on that cluster (``local``: one started on this machine
for the command, at most ``--ray-cpus`` CPUs) instead of ``--parallel`` child processes: the same
scheduler, resumable the same way (docs/ablations.md). Without it Ray is not imported.
Bad input (unknown variant, a bad config or data spec, DIR taken) -> one line, exit 2.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import shlex
import sys

from core.errors import DataError
from core.progress import PhaseProgress

QUICK_DATA = ["synthetic:urban:seed=1,duration_s=1.5"]
QUICK_VAL = ["synthetic:urban:seed=2,duration_s=1.5"]


def add_arguments(p: argparse.ArgumentParser) -> None:
    from core.ablate.variants import VARIANTS

    p.add_argument("--config", required=True, metavar="FILE", help="TOML config of the baseline")
    p.add_argument("--data", nargs="+", action="extend", default=None, metavar="SPEC",
                   help="training sources (synthetic:urban:seed=1,duration_s=10, nuscenes:..., rosbag:...)")
    p.add_argument("--val", nargs="+", action="extend", default=None, metavar="SPEC",
                   help="held-out sources the runs are evaluated on")
    p.add_argument("--variants", default=None, metavar="NAME,...",
                   help=f"variants besides the baseline (default all): {', '.join(VARIANTS)}")
    p.add_argument("--steps", type=int, default=None, help="optimiser steps per run (default: train.steps)")
    p.add_argument("--seeds", type=int, default=3, help="seeds per variant (train.seed 0..K-1)")
    p.add_argument("--out", required=True, metavar="DIR", help="study folder")
    p.add_argument("--resume", action="store_true", help="continue the study in DIR (finished runs are kept)")
    p.add_argument("--report-only", action="store_true",
                   help="with --resume: write DIR's report of the runs finished so far and run nothing")
    p.add_argument("--quick", action="store_true",
                   help="every variant for a few steps on a tiny synthetic world, in this process (a test)")
    p.add_argument("--crop", type=int, default=None, metavar="PX",
                   help="train on random PX windows of the baseline grid (scaled with input_1024)")
    p.add_argument("--no-flip", action="store_true", help="no mirror augmentation")
    p.add_argument("--frame-stride", type=int, default=1, metavar="K", help="every K-th training frame")
    p.add_argument("--val-stride", type=int, default=1, metavar="K", help="every K-th held-out frame")
    p.add_argument("--parallel", type=int, default=1, metavar="N",
                   help="runs at a time, each a one-thread process (0: in this process, one after another)")
    p.add_argument("--ray", default=None, metavar="auto|ADDRESS|local",
                   help="run each run as a Ray task on that cluster (local: one started here for the command)")
    p.add_argument("--cpus-per-run", type=int, default=1, metavar="C",
                   help="CPUs (torch threads) of one run: a --parallel process or a --ray task")
    p.add_argument("--ray-cpus", type=int, default=None, metavar="N",
                   help="with --ray local: the CPUs of the local cluster (default all of this machine's)")


def _positive(name: str, v: int | None, low: int = 1) -> None:
    if v is not None and v < low:
        raise DataError(f"{name} must be at least {low}, got {v}")


def build_plan(args: argparse.Namespace):
    """The core.ablate.Plan of the command line (DataError for bad input)."""
    from core.ablate import Plan, parse_variants
    from core.config import Config
    from core.sources import parse_spec

    cfg = Config.load(args.config)
    _positive("--steps", args.steps)
    _positive("--seeds", args.seeds)
    _positive("--frame-stride", args.frame_stride)
    _positive("--val-stride", args.val_stride)
    _positive("--parallel", args.parallel, 0)
    _positive("--cpus-per-run", args.cpus_per_run)
    _positive("--ray-cpus", args.ray_cpus)
    from core.cluster.connect import parse_spec as parse_cluster

    cluster = parse_cluster(args.ray, args.ray_cpus)
    if args.ray_cpus is not None and (cluster is None or cluster.address is not None):
        raise DataError("--ray-cpus caps the cluster of --ray local only")
    if args.crop is not None and (args.crop % 16 or not 16 <= args.crop <= cfg.grid.size_px):
        raise DataError(f"--crop {args.crop} must be a multiple of 16 between 16 and grid.size_px = {cfg.grid.size_px}")
    variants = parse_variants(args.variants)
    data, val = args.data, args.val
    steps, seeds, parallel, crop = args.steps or cfg.train.steps, args.seeds, args.parallel, args.crop
    frame_stride, val_stride = args.frame_stride, args.val_stride
    if args.quick:
        data, val = data or QUICK_DATA, val or QUICK_VAL
        steps, seeds, parallel, crop = args.steps or 2, 1, 0, None
        frame_stride, val_stride = max(frame_stride, 5), max(val_stride, 5)
        cfg = cfg.replace(
            grid=dataclasses.replace(cfg.grid, size_px=64, extent_m=16.0),
            model=dataclasses.replace(cfg.model, width=0.125, input_size=64),
            train=dataclasses.replace(cfg.train, batch_size=1, precision="fp32", workers=0, warmup_steps=1,
                                      ckpt_every=1, log_every=1, channels_last=False)).validate(args.config)
    if not data:
        raise DataError("--data: give at least one training source (or --quick)")
    if not val:
        raise DataError("--val: give at least one held-out source (or --quick)")
    return Plan(config=cfg, variants=variants, seeds=seeds, steps=steps,
                data=[parse_spec(s) for s in data], val=[parse_spec(s) for s in val],
                data_text=list(data), val_text=list(val), crop=crop, flip=not args.no_flip,
                frame_stride=frame_stride, val_stride=val_stride, parallel=parallel, cluster=cluster,
                cpus_per_run=args.cpus_per_run,
                command="radarviz ablate " + " ".join(shlex.quote(a) for a in sys.argv[2:])
                if sys.argv[1:2] == ["ablate"] else "radarviz ablate " + " ".join(sys.argv[1:]),
                config_text=str(args.config))


def _progress(bars: PhaseProgress, rec: dict) -> None:
    """core.ablate's progress record: a bar per phase (preparing frames, training steps) and the record
    itself, ``PROGRESS {json}``, on stdout for the app (core.progress: not at a terminal)."""
    from core.ablate.runner import PROGRESS_PREFIX

    if rec.get("event") == "prepare":
        bars.set("prepare", int(rec.get("prepared", 0)), rec.get("frames"))
    elif isinstance(rec.get("step"), int):
        bars.set("run", rec["step"], rec.get("steps"))
    bars.emit(PROGRESS_PREFIX + json.dumps(rec))


def run(args: argparse.Namespace) -> int:
    from core.ablate import Stopped, run_study
    from core.train import STOPPED_EXIT_CODE

    plan = build_plan(args)
    if args.report_only:
        from core.ablate import report_finished

        if not args.resume:
            raise DataError("--report-only reports on an existing study: pass --resume with it")
        summary = report_finished(plan, args.out)
        done = sum(summary[v]["map"]["n"] for v in plan.variants)
        print(f"ablate: report of {done} finished runs of {len(plan.variants) * plan.seeds}: {args.out}/report.md")
        return 0
    bars = PhaseProgress("ablate", units={"prepare": "frame", "run": "step"})
    try:
        n_runs = len(plan.variants) * plan.seeds
        summary = run_study(plan, args.out, resume=args.resume, emit=lambda rec: _progress(bars, rec),
                            log=lambda line: bars.write(line, sys.stderr),
                            tick=lambda done: bars.bar.postfix({"runs": f"{done}/{n_runs}"}))
    except Stopped:
        bars.close()
        print(f"ablate: stopped by SIGTERM; the report lists what finished; continue with --resume "
              f"(--out {args.out})", file=sys.stderr)
        return STOPPED_EXIT_CODE
    finally:
        bars.close()
    base = summary["baseline"]["map"]
    print(f"ablate: baseline mAP {base['mean']:.3f} over {base['n']} seeds; report: {args.out}/report.md")
    failed = [v for v in plan.variants if summary[v]["map"]["n"] < plan.seeds]
    if failed:
        print(f"ablate: runs missing or failed for {', '.join(failed)} (listed in the report)", file=sys.stderr)
    return 0
