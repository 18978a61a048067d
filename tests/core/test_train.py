import json
import math
import os
import socket

import numpy as np
import pytest
import torch
import torch.multiprocessing as mp
from torch.utils.data import Dataset

from core.config import Config, EvalConfig, Grid, ModelConfig, TrainConfig
from core.labels.targets import make_targets
from core.model import decode, load_checkpoint
from core.train import lr_factor, train
from core.types import Boxes

RCS_BY_CLASS = (0.85, 0.35, 0.6)


class FakeScenes(Dataset):
    """Scenes drawn by hand: each object lights the input pixels of its footprint with a class signature."""

    def __init__(self, grid: Grid, n: int = 4, seed: int = 0, per_frame: int = 4):
        self.grid, self.items = grid, []
        rng = np.random.default_rng(seed)
        ext = grid.extent_m * 0.8
        for _ in range(n):
            m = per_frame
            label = rng.integers(0, 3, m)
            size = np.array([(4.5, 2.0, 1.6), (1.0, 1.0, 1.75), (2.0, 1.0, 1.7)])[label]
            # keep objects apart so every one is a separate, clean target
            xy = np.stack([np.linspace(-ext, ext, m) + rng.uniform(-2, 2, m), rng.uniform(-ext, ext, m)], 1)
            b = Boxes(center=np.c_[xy, size[:, 2] / 2], size=size, yaw=rng.uniform(-np.pi, np.pi, m), label=label)
            x = np.zeros((5, grid.size_px, grid.size_px), np.float32)
            clutter = rng.integers(0, grid.size_px, (40, 2))
            x[2, clutter[:, 0], clutter[:, 1]] = 0.1
            x[4, clutter[:, 0], clutter[:, 1]] = 0.5
            rr, cc = np.mgrid[: grid.size_px, : grid.size_px]
            px, py = grid.rc_to_xy(rr, cc)
            for i in range(m):
                dx, dy = px - b.center[i, 0], py - b.center[i, 1]
                lx = np.cos(b.yaw[i]) * dx + np.sin(b.yaw[i]) * dy
                ly = -np.sin(b.yaw[i]) * dx + np.cos(b.yaw[i]) * dy
                inside = (np.abs(lx) <= b.size[i, 0] / 2) & (np.abs(ly) <= b.size[i, 1] / 2)
                front = inside & (lx > 0)  # heading is visible in the input
                x[0][inside] = 0.5
                x[1][inside] = 0.5
                x[2][inside] = RCS_BY_CLASS[label[i]]
                x[3][front] = 1.0
                x[4][inside] = 0.1
            occ = np.zeros((grid.size_px // 2,) * 2, np.uint8)
            occ[:, : grid.size_px // 8] = 2
            self.items.append((torch.from_numpy(x), make_targets(b, grid, freespace=occ)))

    def __len__(self):
        return len(self.items)

    def __getitem__(self, i):
        x, t = self.items[i]
        return {"features": x, "targets": t, "key": str(i)}


def small_cfg(size=64, width=0.125, **train_kw):
    kw = dict(batch_size=2, workers=0, log_every=1, ckpt_every=1000, warmup_steps=2, lr=2e-3,
              precision="bf16")
    kw.update(train_kw)
    return Config(grid=Grid(size_px=size, extent_m=size / 4), model=ModelConfig(width=width, input_size=size),
                  train=TrainConfig(**kw))


def test_lr_schedule_warms_up_then_decays():
    f = [lr_factor(s, 100, 10) for s in range(100)]
    assert f[0] == pytest.approx(0.1) and f[9] == pytest.approx(1.0)
    assert all(a >= b for a, b in zip(f[10:], f[11:]))
    assert f[-1] < 0.05
    assert lr_factor(50, 100, 10, "constant") == 1.0


def test_checkpoints_metrics_and_resume(tmp_path, capsys):
    cfg = small_cfg(ckpt_every=2)
    ds = FakeScenes(cfg.grid, n=4)
    train(cfg, tmp_path, steps=3, dataset=ds, progress=False)
    assert (tmp_path / "checkpoint.pt").exists() and (tmp_path / "model.pt").exists()
    assert (tmp_path / "config.toml").exists()
    recs = [json.loads(line) for line in (tmp_path / "metrics.jsonl").read_text().splitlines()]
    assert [r["step"] for r in recs] == [1, 2, 3]
    for key in ("time", "loss", "cls", "reg", "occ", "w_cls", "w_reg", "w_occ", "lr", "samples_per_s"):
        assert all(math.isfinite(r[key]) for r in recs), key
    lines = [ln for ln in capsys.readouterr().out.splitlines() if ln.startswith("PROGRESS ")]
    prog = [json.loads(ln[len("PROGRESS "):]) for ln in lines]
    assert prog[0]["steps"] == 3 and prog[-1]["event"] == "done"
    ck = torch.load(tmp_path / "checkpoint.pt", weights_only=True)
    assert ck["step"] == 3 and "optimizer" in ck and "loss_state" in ck
    model, loaded_cfg = load_checkpoint(tmp_path / "model.pt")
    assert loaded_cfg == cfg
    # resume continues the step count and the optimiser
    train(cfg, tmp_path, steps=5, dataset=ds, resume=tmp_path / "checkpoint.pt", progress=False)
    recs = [json.loads(line) for line in (tmp_path / "metrics.jsonl").read_text().splitlines()]
    assert [r["step"] for r in recs] == [1, 2, 3, 4, 5]
    assert torch.load(tmp_path / "checkpoint.pt", weights_only=True)["step"] == 5


def test_resume_with_another_architecture_is_refused(tmp_path):
    from core.errors import DataError

    cfg = small_cfg()
    ds = FakeScenes(cfg.grid, n=2)
    train(cfg, tmp_path, steps=1, dataset=ds, progress=False)
    wide = small_cfg(width=0.25)
    with pytest.raises(DataError, match="cannot resume"):
        train(wide, tmp_path / "b", steps=2, dataset=ds, resume=tmp_path / "checkpoint.pt", progress=False)


def fscore_all(preds, gts):
    from core.metrics.detection import evaluate

    res = evaluate(preds, gts, EvalConfig())
    tp = fp = fn = 0
    for cls in res["counts"].values():
        for c in cls.values():
            tp, fp, fn = tp + c["tp"], fp + c["fp"], fn + c["fn"]
    return 2 * tp / max(1, 2 * tp + fp + fn), res


@pytest.mark.slow
def test_overfitting_four_frames_gives_high_fscore(tmp_path):
    cfg = small_cfg(size=128, width=0.25, batch_size=4, lr=3e-3, warmup_steps=20, log_every=50,
                    task_weighting="uncertainty")
    ds = FakeScenes(cfg.grid, n=4, seed=3)
    module = train(cfg, tmp_path, steps=300, dataset=ds, progress=False)
    net = module.net.eval()
    x = torch.stack([ds[i]["features"] for i in range(4)])
    with torch.no_grad():
        preds = decode(net(x), cfg.grid, cfg.model)
    f, res = fscore_all(preds, [ds[i]["targets"].boxes for i in range(4)])
    print(f"\noverfit F-score {f:.3f}; AP {res['ap']}")
    assert f > 0.9


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _ddp_worker(rank: int, world: int, port: int, out: str) -> None:
    os.environ.update(MASTER_ADDR="127.0.0.1", MASTER_PORT=str(port), RANK=str(rank), WORLD_SIZE=str(world),
                      LOCAL_RANK=str(rank))
    torch.set_num_threads(1)
    cfg = small_cfg(batch_size=1, ckpt_every=2)
    ds = FakeScenes(cfg.grid, n=4)
    module = train(cfg, out, steps=4, dataset=ds, progress=False)
    torch.save({k: v.clone() for k, v in module.state_dict().items()}, os.path.join(out, f"rank{rank}.pt"))
    torch.distributed.destroy_process_group()


def test_ddp_two_cpu_ranks_end_with_identical_weights(tmp_path):
    mp.spawn(_ddp_worker, args=(2, _free_port(), str(tmp_path)), nprocs=2, join=True)
    a = torch.load(tmp_path / "rank0.pt", weights_only=True)
    b = torch.load(tmp_path / "rank1.pt", weights_only=True)
    assert a.keys() == b.keys()
    for k in a:
        assert torch.equal(a[k], b[k]), k
    # it trained: the weights moved away from the shared initialisation
    torch.manual_seed(0)
    from core.train import TrainModule
    init = TrainModule(small_cfg(batch_size=1)).state_dict()
    assert not torch.equal(init["net.stem.0.weight"], a["net.stem.0.weight"])
    recs = (tmp_path / "metrics.jsonl").read_text().splitlines()
    assert len(recs) == 4  # only rank 0 wrote
    assert (tmp_path / "model.pt").exists()


def test_cli_refuses_a_config_not_divisible_by_16(tmp_path, capsys):
    from radarviz.cli import main

    (tmp_path / "bad.toml").write_text("[grid]\nsize_px = 100\nextent_m = 25.0\n[model]\ninput_size = 100\n")
    assert main(["train", "--config", str(tmp_path / "bad.toml"), "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err
    assert "not divisible by 16" in err and "Traceback" not in err and len(err.strip().splitlines()) == 1
    (tmp_path / "typo.toml").write_text("[train]\nstepz = 3\n")
    assert main(["train", "--config", str(tmp_path / "typo.toml")]) == 2
    assert "unknown key 'train.stepz'" in capsys.readouterr().err


def test_python_m_core_train_help():
    import subprocess
    import sys

    r = subprocess.run([sys.executable, "-m", "core.train", "--help"], capture_output=True, text=True, timeout=120)
    assert r.returncode == 0 and "--resume" in r.stdout and "--steps" in r.stdout


def test_train_leaves_denormals_as_they_were(tmp_path):
    """Flushing denormals is process-wide CPU state: training may use it, callers must not inherit it."""
    import numpy as np

    from core.train import _flush_denormals

    tiny = np.float32(1e-40)  # a float32 subnormal
    with _flush_denormals():
        pass
    assert np.float32(tiny * np.float32(1.0)) != 0.0


@pytest.mark.parametrize("text, key", [
    ("[grid]\nsize_px = -16\n", "grid.size_px"), ("[grid]\nsize_px = 0\n", "grid.size_px"),
    ("[train]\nlr = nan\n", "train.lr"), ("[train]\nbatch_size = 0\n", "train.batch_size"),
    ("[train]\nlog_every = 0\n", "train.log_every"), ("[train]\nckpt_every = 0\n", "train.ckpt_every"),
    ("[model]\nwidth = nan\n", "model.width"), ("[model]\nwidth = -1.0\n", "model.width"),
    ("[grid]\nextent_m = nan\n", "grid.extent_m"),
])
def test_cli_refuses_out_of_bounds_config_before_any_data_preparation(tmp_path, capsys, text, key):
    from radarviz.cli import main

    (tmp_path / "bad.toml").write_text(text)
    out = tmp_path / "o"
    assert main(["train", "--config", str(tmp_path / "bad.toml"), "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert f"bad.toml: {key}: must be " in err and "Traceback" not in err and len(err.strip().splitlines()) == 1
    assert not out.exists()  # refused before the run folder or any frame cache was made
