"""One run of an ablation study: train a variant for one seed, then evaluate it on the held-out drives.

``python -m core.ablate.worker RUN_DIR`` reads ``RUN_DIR/run.json`` (written by
:mod:`core.ablate.runner`) and writes ``RUN_DIR/result.json`` when done:

    train/       a core.train run folder (checkpoint.pt every train.ckpt_every steps, model.pt at the end)
    result.json  {"status": "done", "metrics": {...}, "train_s", "eval_s", "wall_s", "train_cpu_s",
                  "eval_cpu_s", "cpu_s", "steps", ...}

Times: ``*_s`` are wall-clock seconds, ``*_cpu_s`` this process's CPU seconds (``time.process_time``:
user + system of every thread; the loader has no workers in a study). CPU time is the budget figure
that does not grow when the machine is shared or the study is paused (SIGSTOP / SIGCONT). A resumed
run counts only the time of its last start.

Resume: a run whose ``train/model.pt`` exists is only evaluated again; one with only
``train/checkpoint.pt`` (killed while training) continues from that checkpoint's step.

On a Ray cluster (``radarviz ablate --ray``) a run is one task, :func:`run_task`. A task whose worker
dies is run again by Ray; that retry starts the run's training from step 0 (its ``train/`` folder
cleared), not from the checkpoint, so the result is the one an uninterrupted run gives: resuming is
not bit-identical (the sampler's order restarts at the checkpoint). A new start of the study
(``--resume``) still continues from the checkpoint. ``attempt.json`` tells the two apart: the token of
the submission that last started the run.

Evaluation is ``radarviz eval``'s: frames from ``core.data.prepare_frame`` (read from the shared frame
cache) through ``core.evaluate.evaluate_frames`` with the PyTorch fp32 session of
``core.evaluate.make_forward``. The network input and free-space target of a frame come from the
variant's config; the labels and their ignore marks from the reference (baseline) config, so every
variant is scored against the same labels (a clean-up variant would otherwise change what counts as
a miss).
"""

from __future__ import annotations

import json
import sys
import time
from pathlib import Path
from typing import Any, Iterator

import numpy as np

from core.ablate.metrics import run_metrics
from core.config import Config, from_dict
from core.errors import DataError
from core.fsio import atomic_write

__all__ = ["run_one", "run_task", "reference_frames", "read_run"]


def read_run(run_dir: Path) -> dict[str, Any]:
    """The run.json of a run folder; DataError naming it when missing or damaged."""
    path = Path(run_dir) / "run.json"
    try:
        spec = json.loads(path.read_text())
    except FileNotFoundError:
        raise DataError("run.json not found", path=path) from None
    except (OSError, ValueError) as e:
        raise DataError(f"cannot read the run description ({e})", path=path) from None
    if not isinstance(spec, dict):
        raise DataError("run.json is not an object", path=path)
    return spec


def reference_frames(val_specs: list[dict], cfg: Config, ref_cfg: Config, cache_dir: Path | None,
                     stride: int) -> Iterator:
    """PreparedFrames of the held-out drives: input and target from ``cfg``, labels (with the ignore
    marks of propagation) from ``ref_cfg``; both prepared by ``core.data.prepare_frame`` through the
    frame cache."""
    from core.data import FrameDataset
    from core.runio import PreparedFrame
    from core.types import Boxes

    own = FrameDataset(val_specs, cfg, cache_dir=cache_dir, frame_stride=stride)
    ref = FrameDataset(val_specs, ref_cfg, cache_dir=cache_dir, frame_stride=stride)
    fields = ("center", "size", "yaw", "label", "track_id", "velocity", "ignore")
    for i in range(len(own)):
        d, r = own.raw(i), ref.raw(i)
        boxes = Boxes(**{f: r[f"boxes_{f}"] for f in fields})
        boxes.ignore = boxes.ignore | ~np.asarray(r["kept"], bool)
        ok = np.all(np.isfinite(boxes.size) & (boxes.size > 0), axis=1) & np.all(np.isfinite(boxes.center), axis=1)
        si, fi = own.items[i]
        yield PreparedFrame(x=np.asarray(d["features"], np.float32), gts=boxes.select(ok),
                            target=np.asarray(d["occ"], np.uint8), source=str(si), index=int(fi))


def run_one(run_dir: str | Path, *, progress: bool = False) -> dict[str, Any]:
    """Train (or resume) and evaluate the run described by ``run_dir/run.json``; write result.json.

    Returns the result dict. Raises what training or evaluation raises (the runner records it)."""
    from core.runio import evaluate_frames, load_model, make_forward
    from core.train import train

    run_dir = Path(run_dir)
    spec = read_run(run_dir)
    t_start, c_start = time.perf_counter(), time.process_time()
    cfg = from_dict(Config, spec["config"], where=run_dir / "run.json").validate()
    ref_cfg = from_dict(Config, spec["reference_config"], where=run_dir / "run.json").validate()
    cache = Path(spec["cache"]) if spec.get("cache") else None
    out = run_dir / "train"
    model_path = out / "model.pt"
    resumed_from = None
    t0, c0 = time.perf_counter(), time.process_time()
    if not model_path.is_file():
        ckpt = out / "checkpoint.pt"
        resume = ckpt if ckpt.is_file() else None
        if resume is not None:
            import torch

            resumed_from = int(torch.load(resume, map_location="cpu", weights_only=True).get("step", 0))
        module = train(cfg, out, steps=int(spec["steps"]), resume=resume, cache_dir=cache,
                       data_specs=spec["data"], frame_stride=int(spec["frame_stride"]), flip=bool(spec["flip"]),
                       crop=spec.get("crop"), progress=progress)
        if module.stopped:
            raise DataError(f"training stopped at step {module.step} (SIGTERM); --resume continues it",
                            path=out)
    train_s, train_cpu_s = time.perf_counter() - t0, time.process_time() - c0
    t1, c1 = time.perf_counter(), time.process_time()
    model, model_cfg, _ = load_model(str(model_path))
    forward = make_forward(model, "fp32", backend="torch")
    frames = reference_frames(spec["val"], model_cfg, ref_cfg, cache, int(spec["val_stride"]))
    result = evaluate_frames(forward, frames, model_cfg)
    eval_s, eval_cpu_s = time.perf_counter() - t1, time.process_time() - c1
    if result["n_frames"] == 0:
        raise DataError("the held-out drives gave no frames to evaluate")
    record = {"status": "done", "variant": spec["variant"], "seed": int(spec["seed"]),
              "metrics": run_metrics(result), "n_frames": int(result["n_frames"]), "steps": int(spec["steps"]),
              "train_s": round(train_s, 2), "eval_s": round(eval_s, 2),
              "wall_s": round(time.perf_counter() - t_start, 2), "train_cpu_s": round(train_cpu_s, 2),
              "eval_cpu_s": round(eval_cpu_s, 2), "cpu_s": round(time.process_time() - c_start, 2),
              "resumed_from_step": resumed_from,
              "n_labels": result["detection"].get("n_labels", {})}
    atomic_write(run_dir / "result.json", json.dumps(record, indent=1))
    return record


def run_task(run_dir: str, threads: int, token: str) -> dict[str, Any]:
    """The Ray task of one run: ``threads`` torch threads, output appended to ``run.log``; returns the
    result record, or ``{"status": "failed", "error": line}`` when the run raised (its traceback is in
    run.log), with ``task_started`` (``time.time()`` when the task began: the driver tells the time the
    task waited for a CPU from the time it cost). ``token`` names the submission: a second attempt of the same submission (Ray's retry
    after the worker died) restarts training from step 0."""
    import contextlib
    import os
    import shutil
    import traceback

    import torch

    t_start = time.time()  # wall clock (not perf_counter): the driver compares it with its hand-over time
    rd = Path(run_dir)
    torch.set_num_threads(max(1, int(threads)))
    attempt = rd / "attempt.json"
    try:
        before = json.loads(attempt.read_text())
    except (OSError, ValueError):
        before = {}
    retry = isinstance(before, dict) and before.get("token") == token
    if retry and not (rd / "train" / "model.pt").is_file():
        shutil.rmtree(rd / "train", ignore_errors=True)
    atomic_write(attempt, json.dumps({"token": token, "pid": os.getpid(), "retry": retry}))
    with open(rd / "run.log", "a") as logf, contextlib.redirect_stdout(logf), contextlib.redirect_stderr(logf):
        if retry:
            print(f"ablate run: attempt after a worker died: training restarts from step 0 (pid {os.getpid()})")
        try:
            return dict(run_one(rd), task_started=t_start)
        except Exception as e:  # the runner records it; the other runs go on
            traceback.print_exc()
            first = str(e).splitlines()[0][:300] if str(e) else ""
            return {"status": "failed", "error": f"{type(e).__name__}: {first}", "task_started": t_start}


def main(argv: list[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    if len(argv) != 2 or argv[0] in ("-h", "--help"):
        print("usage: python -m core.ablate.worker RUN_DIR THREADS", file=sys.stderr)
        return 2
    import torch

    torch.set_num_threads(max(1, int(argv[1])))
    try:
        run_one(argv[0])
    except DataError as e:
        print(f"ablate run: error: {e}", file=sys.stderr, flush=True)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
