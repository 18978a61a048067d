"""The training loop and what it needs of the process: distributed setup, SIGTERM at a step boundary,
mixed precision and denormal flushing. :mod:`core.train` builds the run (config, out folder, data,
model, optimiser) and calls :func:`_loop`.

Progress: one ``PROGRESS {json}`` line per logged step on stdout (rank 0), the same record appended to
``metrics.jsonl``.
"""

from __future__ import annotations

import contextlib
import dataclasses
import json
import math
import os
import signal
import sys
import threading
import time
from collections.abc import Iterator
from typing import Any

import torch
import torch.distributed as dist
from torch import nn
from torch.utils.data import DataLoader, DistributedSampler

from core.config import Config
from core.errors import DataError
from core.model.loss import TASKS

PROGRESS_PREFIX = "PROGRESS "


def _autocast(device: torch.device, precision: str) -> contextlib.AbstractContextManager[Any]:
    if precision != "bf16":
        return contextlib.nullcontext()
    if device.type == "cuda" and not torch.cuda.is_bf16_supported():
        return contextlib.nullcontext()
    return torch.autocast(device.type, dtype=torch.bfloat16)


@dataclasses.dataclass
class _Dist:
    rank: int = 0
    world: int = 1
    local_rank: int = 0

    @property
    def main(self) -> bool:
        return self.rank == 0


def _setup_distributed() -> tuple[_Dist, torch.device]:
    """Rank and device. Under torchrun (RANK in the environment) the process group is started, nccl on
    CUDA and gloo on the CPU, even for one process, so a one-GPU run takes the multi-GPU path; rank 0
    says which on stderr. A plain process runs alone on CUDA when there is one, else on the CPU."""
    world = int(os.environ.get("WORLD_SIZE", "1"))
    if "RANK" not in os.environ:
        dev = torch.device("cuda" if torch.cuda.is_available() else "cpu")
        return _Dist(), dev
    rank, local = int(os.environ["RANK"]), int(os.environ.get("LOCAL_RANK", "0"))
    if torch.cuda.is_available():
        torch.cuda.set_device(local)
        dev, backend = torch.device("cuda", local), "nccl"
    else:
        dev, backend = torch.device("cpu"), "gloo"
    if not dist.is_initialized():
        dist.init_process_group(backend)
    if rank == 0:
        print(f"train: distributed: {dist.get_backend()}, {world} rank{'s' if world != 1 else ''} on {dev}",
              file=sys.stderr, flush=True)
    return _Dist(rank, world, local), dev


def _sync_buffers(module: nn.Module, d: _Dist) -> None:
    """Average batch-norm running statistics over ranks so every rank ends with the same model."""
    if d.world <= 1:
        return
    for b in module.buffers():
        if b.is_floating_point():
            dist.all_reduce(b, op=dist.ReduceOp.SUM)
            b /= d.world
        else:
            dist.broadcast(b, 0)


@contextlib.contextmanager
def _flush_denormals() -> Iterator[None]:
    """Denormals flushed to zero while training (tiny activations of sparse inputs must not hit slow
    denormal paths), restored afterwards: the flag is process-wide CPU state and would leak into the
    caller (hypothesis, for one, refuses to run with it set)."""
    torch.set_flush_denormal(True)
    try:
        yield
    finally:
        torch.set_flush_denormal(False)


class _StopSignal:
    """SIGTERM -> ``requested`` (the training loop stops at its next step boundary). Repeated SIGTERMs
    change nothing: under torchrun a worker gets one from the process group and one from the agent, and
    both must let it write the checkpoint (SIGKILL ends a run at once). Installed only in the main thread
    (elsewhere ``signal`` cannot)."""

    def __init__(self) -> None:
        self.requested = False
        self._previous: Any = None
        self._installed = False

    def __enter__(self) -> "_StopSignal":
        if threading.current_thread() is threading.main_thread():
            self._previous = signal.signal(signal.SIGTERM, self._handle)
            self._installed = True
        return self

    def _handle(self, signum: int, frame: Any) -> None:
        self.requested = True

    def __exit__(self, *exc: Any) -> None:
        if self._installed:
            signal.signal(signal.SIGTERM, self._previous if self._previous is not None else signal.SIG_DFL)


def _ignore_sigterm(_worker_id: int) -> None:
    """DataLoader worker init: the app's Cancel signals the whole process group; workers leave it to the
    main process, which stops at a step boundary and shuts them down (a worker killed mid-batch would
    make the loader raise instead)."""
    signal.signal(signal.SIGTERM, signal.SIG_IGN)


def _stop_agreed(stop: _StopSignal, d: _Dist, device: torch.device) -> bool:
    """True on every rank when any rank was asked to stop (so all stop at the same step)."""
    if d.world <= 1:
        return stop.requested
    flag = torch.tensor([1.0 if stop.requested else 0.0], device=device)
    dist.all_reduce(flag, op=dist.ReduceOp.MAX)
    return bool(flag.item() > 0)


def _loop(cfg: Config, d: _Dist, device: torch.device, model: nn.Module, module: nn.Module, loader: DataLoader,
          sampler: Any, n_frames: int, opt: torch.optim.Optimizer, sched: Any, stop: _StopSignal,
          metrics_file: Any, bar: Any, start: int, total: int, checkpoint: Any) -> int:
    """The optimiser steps from ``start`` to ``total``; returns the step reached (less when stopped)."""
    model.train()
    step, epoch = start, start * cfg.train.batch_size * d.world // max(1, n_frames)
    t0 = time.perf_counter()
    t_log, n_log = t0, 0
    while step < total:
        if isinstance(sampler, DistributedSampler):
            sampler.set_epoch(epoch)
        for batch in loader:
            if step >= total:
                break
            x = batch["features"].to(device, non_blocking=True)
            if cfg.train.channels_last:
                x = x.contiguous(memory_format=torch.channels_last)
            tg = {k: v.to(device, non_blocking=True) for k, v in batch["targets"].items()}
            with _autocast(device, cfg.train.precision):
                loss, info = model(x, tg)
            opt.zero_grad(set_to_none=True)
            loss.backward()
            opt.step()
            sched.step()
            step += 1
            n_log += x.shape[0] * d.world
            loss_value = float(loss.detach())
            if not math.isfinite(loss_value):
                raise DataError(f"training diverged at step {step}: loss is {loss_value}")
            if bar is not None:
                bar.update(1)
            if d.main and (step % cfg.train.log_every == 0 or step == total or step == start + 1):
                now = time.perf_counter()
                rec: dict[str, Any] = {"step": step, "steps": total, "time": round(now - t0, 3), "epoch": epoch,
                                       "loss": loss_value}
                rec.update({k: float(info[k]) for k in TASKS})
                rec.update({f"w_{k}": float(info[f"w_{k}"]) for k in TASKS})
                rec.update({"n_pos": float(info["n_pos"]), "lr": sched.get_last_lr()[0],
                            "samples_per_s": n_log / max(now - t_log, 1e-9)})
                t_log, n_log = now, 0
                metrics_file.write(json.dumps(rec) + "\n")
                metrics_file.flush()
                line = dict(rec, eta_s=round((total - step) * (now - t0) / max(1, step - start), 1))
                if bar is not None:
                    bar.postfix({k: f"{rec[k]:.3g}" for k in ("loss", *TASKS, *(f"w_{t}" for t in TASKS))})
                    bar.emit(PROGRESS_PREFIX + json.dumps(line))
                else:
                    print(PROGRESS_PREFIX + json.dumps(line), flush=True)
            if step % cfg.train.ckpt_every == 0 and step < total:
                checkpoint(step)
            if step < total and _stop_agreed(stop, d, device):
                return step
        epoch += 1
    return step
