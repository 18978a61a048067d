"""Training on CUDA: one step, 50 steps of the demo preset with the loss going down, torchrun with nccl."""

from __future__ import annotations

import json
import math
import os
import subprocess
import sys
from pathlib import Path

import torch

from core.config import Config

ROOT = Path(__file__).resolve().parents[2]


def _preset(tmp_path: Path, steps: int) -> Path:
    """The demo model's config (models/demo.toml), trained on one short urban drive, logging every step."""
    cfg = Config.load(ROOT / "models" / "demo.toml")
    text = (ROOT / "models" / "demo.toml").read_text()
    assert cfg.train.batch_size >= 1
    path = tmp_path / "preset.toml"
    path.write_text(text.replace("log_every = 20", "log_every = 1").replace(f"steps = {cfg.train.steps}",
                                                                           f"steps = {steps}"))
    return path


def _losses(run: Path) -> list[float]:
    rows = [json.loads(line) for line in (run / "metrics.jsonl").read_text().splitlines() if line.strip()]
    return [float(r["loss"]) for r in rows if "loss" in r]


def test_one_training_step_on_cuda(tmp_path):
    from core.train import train

    module = train(Config.load(_preset(tmp_path, 1)), tmp_path / "run", steps=1, progress=False,
                   data_specs=[{"kind": "synthetic", "scenario": "urban", "seed": 1, "duration_s": 2.0}])
    assert next(module.parameters()).device.type == "cuda"
    assert all(math.isfinite(v) for v in _losses(tmp_path / "run"))
    assert (tmp_path / "run" / "model.pt").is_file()


def test_fifty_steps_of_the_demo_preset_lower_the_loss(tmp_path):
    from core.train import train

    train(Config.load(_preset(tmp_path, 50)), tmp_path / "run", steps=50, progress=False, crop=400,
          data_specs=[{"kind": "synthetic", "scenario": "urban", "seed": 1, "duration_s": 4.0}])
    loss = _losses(tmp_path / "run")
    assert len(loss) >= 40 and all(math.isfinite(v) for v in loss)
    first, last = sum(loss[:10]) / 10, sum(loss[-10:]) / 10
    assert last < first, f"mean loss of the first 10 steps {first:.3f}, of the last 10 {last:.3f}"


def test_torchrun_one_process_with_nccl(tmp_path):
    torchrun = Path(sys.executable).with_name("torchrun")
    cmd = ([str(torchrun)] if torchrun.exists() else [sys.executable, "-m", "torch.distributed.run"])
    cmd += ["--standalone", "--nproc_per_node=1", "-m", "core.train", "--config", str(_preset(tmp_path, 5)),
            "--out", str(tmp_path / "run"), "--steps", "5", "--no-progress",
            "--data", "synthetic:urban:seed=1,duration_s=2"]
    res = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True, timeout=600,
                         env={**os.environ, "PYTHONPATH": os.pathsep.join([str(ROOT), os.environ.get("PYTHONPATH", "")])})
    assert res.returncode == 0, res.stderr[-3000:]
    assert "distributed: nccl, 1 rank on cuda:0" in res.stderr, res.stderr[-3000:]
    assert (tmp_path / "run" / "model.pt").is_file() and torch.cuda.is_available()
