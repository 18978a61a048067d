"""``radarviz bench model``: NVRadarNet forward and training step on this CPU.

Rows (800x800, full width, batch 1 unless --quick): forward fp32 eager (the reference), forward
fp32 channels-last, forward bf16 channels-last (autocast), and one bf16 channels-last training step
(forward + loss + backward + AdamW). Each row gives the median time, the achieved GFLOP/s (analytic
conv FLOPs from core.model.count_flops; a training step counted as 3x the forward), the speed-up over
fp32 eager, and the fraction of the fp32 4096^2 matmul throughput measured in the same run.
"""

from __future__ import annotations

import argparse

import numpy as np
import torch

from core.bench.common import matmul_gflops, print_table, time_fn, write_json
from core.config import Config, Grid, ModelConfig, TrainConfig
from core.labels.targets import make_targets
from core.model import NVRadarNet, count_flops, count_parameters
from core.model.loss import NVRadarNetLoss, collate_targets
from core.types import Boxes

__all__ = ["main", "run_bench"]


def _batch(size: int, extent: float, seed: int = 0):
    rng = np.random.default_rng(seed)
    x = torch.zeros(1, 5, size, size)
    idx = rng.integers(0, size, (10000, 2))  # about 10 000 occupied pixels, as an accumulated frame
    x[0, :, idx[:, 0], idx[:, 1]] = torch.from_numpy(rng.random((5, len(idx)), dtype=np.float32))
    n = 30
    b = Boxes(center=np.c_[rng.uniform(-0.9 * extent, 0.9 * extent, (n, 2)), np.full(n, 0.8)],
              size=np.tile([4.5, 1.9, 1.6], (n, 1)), yaw=rng.uniform(-3, 3, n), label=rng.integers(0, 3, n))
    grid = Grid(size_px=size, extent_m=extent)
    occ = rng.integers(0, 4, (size // 2, size // 2)).astype(np.uint8)
    return x, collate_targets([make_targets(b, grid, freespace=occ)])


def run_bench(size: int = 800, width: float = 1.0, repeats: int = 5) -> dict:
    torch.manual_seed(0)
    cfg = Config(grid=Grid(size_px=size, extent_m=100.0 * size / 800), model=ModelConfig(width=width, input_size=size))
    flops = count_flops(NVRadarNet(cfg.model), size)
    x, tg = _batch(size, cfg.grid.extent_m)
    gemm = matmul_gflops()
    rows: list[dict] = []

    model = NVRadarNet(cfg.model).eval()
    with torch.no_grad():
        t_ref = time_fn("forward fp32 eager", lambda: model(x), repeats=repeats, warmup=2)
        cl = NVRadarNet(cfg.model).eval().to(memory_format=torch.channels_last)
        xcl = x.contiguous(memory_format=torch.channels_last)
        t_cl = time_fn("forward fp32 channels-last", lambda: cl(xcl), repeats=repeats, warmup=2)

        def fwd_bf16():
            with torch.autocast("cpu", dtype=torch.bfloat16):
                return cl(xcl)
        t_bf = time_fn("forward bf16 channels-last", fwd_bf16, repeats=repeats, warmup=2)

    net = NVRadarNet(cfg.model).train().to(memory_format=torch.channels_last)
    crit = NVRadarNetLoss(TrainConfig(), cfg.freespace)
    opt = torch.optim.AdamW(list(net.parameters()) + list(crit.parameters()), lr=1e-4)

    def step():
        with torch.autocast("cpu", dtype=torch.bfloat16):
            loss, _ = crit(net(xcl), tg)
        opt.zero_grad(set_to_none=True)
        loss.backward()
        opt.step()
    t_tr = time_fn("train step bf16 channels-last", step, repeats=max(3, repeats // 2), warmup=2)

    for t, f in ((t_ref, flops), (t_cl, flops), (t_bf, flops), (t_tr, 3 * flops)):
        g = f / (t.median_ms * 1e-3) / 1e9
        rows.append({"case": t.name, "median_ms": t.median_ms, "p10_ms": t.p10_ms, "p90_ms": t.p90_ms,
                     "GFLOP/s": g, "vs_matmul": g / gemm,
                     "speedup_vs_fp32_eager": (t_ref.median_ms / t.median_ms) if t is not t_tr else float("nan")})
    return {"size": size, "width": width, "batch": 1, "params": count_parameters(model),
            "forward_gflops": flops / 1e9, "matmul_gflops": gemm, "rows": rows,
            "timings": [t_ref, t_cl, t_bf, t_tr], "torch_threads": torch.get_num_threads()}


def main(args: argparse.Namespace) -> int:
    quick = bool(getattr(args, "quick", False))
    repeats = getattr(args, "repeats", None) or (2 if quick else 7)
    size, width = (256, 0.25) if quick else (800, 1.0)
    res = run_bench(size, width, repeats)
    title = (f"NVRadarNet {size}x{size}, width {width}, batch 1: {res['params'] / 1e6:.2f} M params, "
             f"{res['forward_gflops']:.1f} GFLOPs forward; fp32 matmul {res['matmul_gflops']:.0f} GFLOP/s "
             f"this run, {res['torch_threads']} threads")
    print_table(title, res["rows"], ["case", "median_ms", "p10_ms", "p90_ms", "GFLOP/s", "vs_matmul",
                                     "speedup_vs_fp32_eager"])
    write_json(getattr(args, "json", None), {k: v for k, v in res.items()})
    return 0
