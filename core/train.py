"""Train NVRadarNet: ``radarviz train --config FILE [--resume CKPT] [--out DIR] [--steps N] [--data SRC --labels FILE]``.

Also ``python -m core.train ...`` and, for several processes / machines,
``torchrun --nproc_per_node=N -m core.train ...`` (DistributedDataParallel; gloo on CPU, nccl on GPU;
a DistributedSampler splits the frames; only rank 0 writes files).

Writes into the out folder (rank 0), which is marked as radarviz's (core.fsio.OWNED_MARKER):
    config.toml      the config trained with
    checkpoint.pt    every ``train.ckpt_every`` steps, at the end and when stopped: weights + config +
                     optimiser / scheduler / task-weight state + step (``--resume`` reads it)
    model.pt         at the end: weights + config only (what the app and ``load_checkpoint`` read)
    metrics.jsonl    one JSON object per logged step (see docs/model.md); each step once, also after a
                     resume (lines past the resumed step are dropped)
and prints one ``PROGRESS {json}`` line per logged step on stdout for the app to parse.

Durability: every file is written with core.fsio (temp file fsync'ed, renamed, folder fsync'ed), and the
temp files a killed run left are removed on the next start. SIGTERM (the app's Cancel, a scheduler's
preemption, torchrun passing it on) is taken at the next step boundary: every rank stops at the same
step, rank 0 writes ``checkpoint.pt`` and the process exits with status 143 (128 + SIGTERM) after one
line saying where the checkpoint is; more SIGTERMs change nothing (SIGKILL ends a run at once). SIGTERM
before the first step (while frames are prepared) ends the process at once: there is nothing to save yet.
"""

from __future__ import annotations

import argparse
import json
import math
import signal
import sys
from collections.abc import Sized
from pathlib import Path
from typing import TYPE_CHECKING, Any

import torch
import torch.distributed as dist
from torch import nn
from torch.utils.data import DataLoader, Dataset, DistributedSampler, RandomSampler

from core.cli import run_cli
from core.config import Config
from core.errors import DataError
from core.fsio import RUN_KIND, remove_owned_tree
from core.memory import check_memory
from core.model.checkpoint import check_state_dict, read_checkpoint, save_checkpoint
from core.model.loss import NVRadarNetLoss
from core.model.net import NVRadarNet, to_channels_last
from core.progress import ProgressBar
from core.train_folder import _prepare_out, _truncate_metrics
from core.train_loop import (
    PROGRESS_PREFIX,
    _Dist,
    _flush_denormals,
    _ignore_sigterm,
    _loop,
    _setup_distributed,
    _StopSignal,
    _sync_buffers,
)

if TYPE_CHECKING:
    from core.data import FrameDataset

__all__ = ["add_arguments", "run", "train", "lr_factor", "TrainModule", "PROGRESS_PREFIX", "STOPPED_EXIT_CODE"]

STOPPED_EXIT_CODE = 128 + signal.SIGTERM  # what a shell reports for a process ended by SIGTERM


class TrainModule(nn.Module):
    """Network + loss in one module, so DDP all-reduces the task log-variances with the weights."""

    def __init__(self, cfg: Config) -> None:
        super().__init__()
        self.net = NVRadarNet(cfg.model)
        self.criterion = NVRadarNetLoss(cfg.train, cfg.freespace)
        self.stopped = False  # set by train(): ended early by SIGTERM (checkpoint.pt written)
        self.step = 0  # set by train(): the last step made

    def forward(self, x: torch.Tensor, targets: dict[str, torch.Tensor]
                ) -> tuple[torch.Tensor, dict[str, torch.Tensor]]:
        out = self.net(x)
        return self.criterion(out, targets)


def lr_factor(step: int, total: int, warmup: int, schedule: str = "cosine") -> float:
    """Multiplier of the base learning rate: linear warmup, then cosine to 1 % (or constant)."""
    if warmup > 0 and step < warmup:
        return (step + 1) / warmup
    if schedule == "constant":
        return 1.0
    p = min(1.0, (step - warmup) / max(1, total - warmup))
    return 0.01 + 0.99 * 0.5 * (1.0 + math.cos(math.pi * p))


def _param_groups(module: nn.Module, weight_decay: float) -> list[dict[str, Any]]:
    decay: list[nn.Parameter] = []
    no_decay: list[nn.Parameter] = []
    for name, p in module.named_parameters():
        (no_decay if p.ndim <= 1 or name.endswith("log_vars") else decay).append(p)
    return [{"params": decay, "weight_decay": weight_decay}, {"params": no_decay, "weight_decay": 0.0}]


def default_dataset(cfg: Config, cache_dir: Path | None, data_specs: list[dict] | None = None,
                    frame_stride: int = 1, flip: bool = False,
                    crop: int | None = None, labels: Any = None) -> FrameDataset:
    """The FrameDataset of ``data_specs`` (default: the config's synthetic scenarios x train seeds).

    labels: corrected labels (``core.sources.relabel.CorrectedLabels``) for the single source; more
    than one source with labels -> DataError (the file names one sequence)."""
    from core.data import FrameDataset, synthetic_specs

    specs = data_specs or synthetic_specs(cfg.train.scenarios, cfg.train.train_seeds, cfg.train.duration_s,
                                          cfg.train.rig)
    if labels is not None and len(specs) != 1:
        raise DataError(f"--labels applies to exactly one --data source, got {len(specs)} sources "
                        f"(pass the one sequence the labels were made on)", path=labels.path)
    return FrameDataset(specs, cfg, cache_dir=cache_dir, frame_stride=frame_stride, flip=flip, crop=crop,
                        labels=None if labels is None else {0: labels})


def train(cfg: Config, out_dir: str | Path, *, steps: int | None = None, resume: str | Path | None = None,
          dataset: Dataset | None = None, cache_dir: str | Path | None = None,
          data_specs: list[dict] | None = None, frame_stride: int = 1, flip: bool = False,
          crop: int | None = None, prepare_workers: int = 1, progress: bool = True,
          labels: str | Path | None = None) -> "TrainModule":
    """Run training; returns the trained module (network in ``.net``) on every rank.

    SIGTERM stops it at the next step boundary with ``checkpoint.pt`` written; the module then has
    ``stopped = True`` and ``step`` the step reached (see the module docstring).

    labels: a ``radarviz-label-corrections/1`` file (``core.sources.relabel``) of corrected labels for the one
    data source; its ignored boxes become ignore regions of the targets.
    """
    with _flush_denormals():
        return _train(cfg, out_dir, steps=steps, resume=resume, dataset=dataset, cache_dir=cache_dir,
                      data_specs=data_specs, frame_stride=frame_stride, flip=flip, crop=crop,
                      prepare_workers=prepare_workers, progress=progress, labels=labels)


def _resume(resume: str | Path, module: TrainModule, opt: torch.optim.Optimizer, sched: Any) -> int:
    """Load weights, loss, optimiser and scheduler state of checkpoint ``resume``; returns its step.
    A checkpoint of another config -> DataError naming it."""
    ck = read_checkpoint(resume)
    check_state_dict(ck["state_dict"], resume)
    try:
        module.net.load_state_dict(ck["state_dict"])
        if "loss_state" in ck:
            module.criterion.load_state_dict(ck["loss_state"])
        if "optimizer" in ck:
            opt.load_state_dict(ck["optimizer"])
        if "scheduler" in ck:
            sched.load_state_dict(ck["scheduler"])
    except (RuntimeError, KeyError, ValueError) as e:
        raise DataError(f"cannot resume: checkpoint does not match this config "
                        f"({str(e).splitlines()[0][:200]})", path=resume) from None
    return int(ck.get("step", 0))


def _prepared_dataset(cfg: Config, d: _Dist, cache: Path, data_specs: list[dict] | None, frame_stride: int,
                      flip: bool, crop: int | None, corrected: Any, progress: bool,
                      prepare_workers: int) -> FrameDataset:
    """The default dataset with its frame cache filled once by rank 0; the other ranks wait for it and
    then read the cache (as do the loader's workers)."""
    built = default_dataset(cfg, cache, data_specs, frame_stride, flip, crop, corrected) if d.main else None
    if built is not None:
        built.prepare_all(progress=progress, workers=prepare_workers)
    if d.world > 1:
        dist.barrier()
    return built if built is not None else default_dataset(cfg, cache, data_specs, frame_stride, flip, crop,
                                                           corrected)


def _corrected_labels(cfg: Config, labels: str | Path, dataset: Dataset | None,
                      data_specs: list[dict] | None) -> Any:
    """The corrected labels of file ``labels`` for the one data source; DataError when they cannot apply
    (a ready-made dataset, or other than one source)."""
    from core.sources.relabel import load_corrected_labels

    corrected = load_corrected_labels(labels)
    n_src = len(data_specs) if data_specs else len(cfg.train.scenarios) * len(cfg.train.train_seeds)
    if dataset is not None:
        raise DataError("labels cannot be applied to a ready-made dataset (pass data_specs)", path=labels)
    if n_src != 1:
        raise DataError(f"--labels applies to exactly one --data source, got {n_src} sources "
                        f"(pass the one sequence the labels were made on)", path=labels)
    return corrected


def _loader(cfg: Config, d: _Dist, device: torch.device, dataset: Dataset) -> tuple[DataLoader, Any, int]:
    """(loader, sampler, number of frames) over ``dataset``: shuffled with the config's seed, split over
    the ranks; DataError for a dataset without a length or without frames."""
    from core.data import collate

    if not isinstance(dataset, Sized):
        raise DataError(f"the training set must be a map-style dataset with a length, got {type(dataset).__name__}")
    n_frames = len(dataset)
    if n_frames == 0:
        raise DataError("the training set has no frames")
    sampler = (DistributedSampler(dataset, d.world, d.rank, shuffle=True, seed=cfg.train.seed, drop_last=True)
               if d.world > 1 else RandomSampler(dataset, generator=torch.Generator().manual_seed(cfg.train.seed)))
    workers = int(cfg.train.workers)
    loader = DataLoader(dataset, batch_size=cfg.train.batch_size, sampler=sampler, num_workers=workers,
                        collate_fn=collate, drop_last=n_frames // d.world >= cfg.train.batch_size,
                        persistent_workers=workers > 0, pin_memory=device.type == "cuda",
                        worker_init_fn=_ignore_sigterm if workers > 0 else None)
    return loader, sampler, n_frames


def _train(cfg: Config, out_dir: str | Path, *, steps: int | None = None, resume: str | Path | None = None,
          dataset: Dataset | None = None, cache_dir: str | Path | None = None,
          data_specs: list[dict] | None = None, frame_stride: int = 1, flip: bool = False,
          crop: int | None = None, prepare_workers: int = 1, progress: bool = True,
          labels: str | Path | None = None) -> TrainModule:
    cfg.validate()
    corrected = None if labels is None else _corrected_labels(cfg, labels, dataset, data_specs)
    d, device = _setup_distributed()
    out = Path(out_dir)
    total = int(steps if steps is not None else cfg.train.steps)
    if total <= 0:
        raise DataError(f"steps must be positive, got {total}")
    torch.manual_seed(cfg.train.seed)  # same initial weights on every rank
    module = TrainModule(cfg).to(device)
    if cfg.train.channels_last:
        module = to_channels_last(module)
    opt = torch.optim.AdamW(_param_groups(module, cfg.train.weight_decay), lr=cfg.train.lr)
    sched = torch.optim.lr_scheduler.LambdaLR(
        opt, lambda s: lr_factor(s, total, cfg.train.warmup_steps, cfg.train.schedule))
    start = 0 if resume is None else _resume(resume, module, opt, sched)

    if d.main:
        fresh = not out.exists()
        _prepare_out(out)
        _truncate_metrics(out / "metrics.jsonl", start)
        try:
            cfg.save(out / "config.toml")
        except DataError:
            if fresh:  # nothing but our marker in it yet
                remove_owned_tree(out, RUN_KIND)
            raise
    if dataset is None:
        cache = Path(cache_dir) if cache_dir is not None else out / "cache"
        dataset = _prepared_dataset(cfg, d, cache, data_specs, frame_stride, flip, crop, corrected, progress,
                                    prepare_workers)
    loader, sampler, n_frames = _loader(cfg, d, device, dataset)
    model: nn.Module = module
    if d.world > 1:
        model = nn.parallel.DistributedDataParallel(module, device_ids=[d.local_rank] if device.type == "cuda" else None)

    metrics_file = open(out / "metrics.jsonl", "a") if d.main else None
    bar = None  # core.progress: the bar at a terminal, the PROGRESS lines for the app (also without the bar)
    if d.main:
        bar = ProgressBar(total, "train", unit="step", initial=start, mode=None if progress else "lines")

    def checkpoint(step: int) -> Path | None:
        _sync_buffers(module, d)
        if not d.main:
            return None
        return save_checkpoint(out / "checkpoint.pt", module.net, cfg, step=step, optimizer=opt.state_dict(),
                               scheduler=sched.state_dict(), loss_state=module.criterion.state_dict())

    with _StopSignal() as stop:
        step = _loop(cfg, d, device, model, module, loader, sampler, n_frames, opt, sched, stop, metrics_file, bar,
                     start, total, checkpoint)
    module.step, module.stopped = step, step < total
    if module.stopped:
        checkpoint(step)
        if d.main:
            print(PROGRESS_PREFIX + json.dumps({"event": "stopped", "step": step, "steps": total,
                                                "checkpoint": str(out / "checkpoint.pt")}), flush=True)
    else:
        checkpoint(step)
        if d.main:
            final = save_checkpoint(out / "model.pt", module.net, cfg)
            print(PROGRESS_PREFIX + json.dumps({"event": "done", "step": step, "steps": total,
                                                "model": str(final), "checkpoint": str(out / "checkpoint.pt")}),
                  flush=True)
    if bar is not None:
        bar.close()
    if metrics_file is not None:
        metrics_file.close()
    if d.world > 1:
        dist.barrier()
    return module


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--config", required=True, help="TOML config (sections of core.config.Config)")
    p.add_argument("--resume", default=None, help="checkpoint.pt of an earlier run to continue")
    p.add_argument("--out", default=None, help="output folder (default: train.out_dir of the config)")
    p.add_argument("--steps", type=int, default=None, help="total optimiser steps (default: train.steps)")
    p.add_argument("--data", action="append", default=None,
                   help="source spec (repeatable), e.g. synthetic:urban:seed=3 or nuscenes:/data/nuscenes; "
                        "default: the synthetic scenarios x train.train_seeds of the config")
    p.add_argument("--cache", default=None, help="prepared-frame cache folder (default: OUT/cache)")
    p.add_argument("--frame-stride", type=int, default=1, help="use every n-th frame of each source")
    p.add_argument("--flip", action="store_true", help="augment: mirror frames about the x axis (p = 1/2)")
    p.add_argument("--crop", type=int, default=None, metavar="PX",
                   help="train on random PX x PX windows (multiple of 16; e.g. 400 on the 800 grid: 4x cheaper)")
    p.add_argument("--prepare-workers", type=int, default=1, metavar="N",
                   help="processes that fill the frame cache before training (one source each at a time)")
    p.add_argument("--labels", default=None, metavar="FILE",
                   help="corrected labels (radarviz-label-corrections/1 JSON, e.g. from radarviz export-labels) of the one "
                        "--data source; they replace its labels on the frames they list")
    p.add_argument("--no-progress", action="store_true", help="no progress bar (PROGRESS lines still printed)")


def run(args: argparse.Namespace) -> int:
    from core.sources import parse_spec

    cfg = Config.load(args.config)
    check_memory(cfg, "train", args.config, input_px=args.crop)  # core.memory: before any frame is prepared
    out = args.out or cfg.train.out_dir
    specs = [parse_spec(s) for s in args.data] if args.data else None
    module = train(cfg, out, steps=args.steps, resume=args.resume, cache_dir=args.cache, data_specs=specs,
                   frame_stride=args.frame_stride, flip=args.flip, crop=args.crop,
                   prepare_workers=args.prepare_workers, progress=not args.no_progress, labels=args.labels)
    rank = dist.get_rank() if dist.is_initialized() else 0
    if dist.is_initialized():
        dist.destroy_process_group()
    if module.stopped:
        if rank == 0:
            print(f"train: stopped by SIGTERM at step {module.step}; resume with --resume "
                  f"{Path(out) / 'checkpoint.pt'}", file=sys.stderr, flush=True)
        return STOPPED_EXIT_CODE
    return 0


def main(argv: list[str] | None = None) -> int:
    return run_cli("train", add_arguments, run, "train NVRadarNet", argv)


if __name__ == "__main__":
    sys.exit(main())
