"""``radarviz bench`` (default target): one frame end to end at 800x800 -- accumulate, rasterize,
network (fp32, bf16, INT8), decode, radial distance map -- with medians and spread over repeats.

The frame is a real one: the last frame of a 2 s synthetic urban drive with the paper's 8-radar rig
(``--quick``: the tiny fake drive, no world generation). The network is a full-width NVRadarNet (the
targets are for full width; latency does not depend on the weights); the bundled demo model, when
present, is timed as extra rows.
INT8 is :func:`core.export.quantize_int8` (torch.ao FX, x86 kernels, heads fp32) calibrated on the
drive's frames. The INT8 network and the whole frame are also timed with one thread: on this shared
2-core machine two OpenMP threads lose most of their time in barrier waits when the other core is
busy; the targets are checked against the better thread count. The reference timed in the same run is the fp32 network; every line also shows the
achieved GFLOP/s and its share of the 4096^2 fp32 matmul throughput measured in the same run (taken
before and after; the mean is used). The whole frame with INT8 is timed as one call.

On a CUDA machine it also times the GPU path (fp16 and bf16, channels-last, a CUDA graph of the
forward when capture works, else eager) with CUDA events, against the paper's 1.5 ms on DRIVE AGX.
"""

from __future__ import annotations

import argparse
from typing import Any, Callable

import numpy as np
import torch

from core.bench.common import Timing, matmul_gflops, print_table, time_fn, write_json, run_standalone

__all__ = ["main", "FRAME_TARGET_MS", "INT8_TARGET_MS", "PAPER_GPU_MS"]

INT8_TARGET_MS = 60.0
FRAME_TARGET_MS = 80.0
PAPER_GPU_MS = 1.5


def _frame_source(quick: bool):
    if quick:
        from core.sources.fake import tiny_sequence

        return tiny_sequence(1.0, seed=0, radar_points=400), "fake tiny drive (5 radars)"
    from core.sources.synthetic import make_sequence

    return make_sequence("urban", seed=0, duration_s=2.0, rig="paper8"), "synthetic urban seed 0, paper8 rig"


def _model(size: int, width: float | None = None):
    """The full-width network of the targets (fresh weights: latency does not depend on them)."""
    from core.config import Config, Grid, ModelConfig
    from core.model import NVRadarNet

    cfg = Config(grid=Grid(size_px=size), model=ModelConfig(input_size=size, width=width or 1.0))
    torch.manual_seed(0)
    return NVRadarNet(cfg.model).eval(), cfg, f"NVRadarNet width {cfg.model.width}"


def _bundled(size: int):
    """The bundled demo model when it exists at this size (timed as extra rows), else None."""
    from core.model import bundled_checkpoint, load_checkpoint

    path = bundled_checkpoint()
    if not path.is_file():
        return None
    try:
        model, cfg = load_checkpoint(path)
    except Exception:  # a broken bundled file must not stop the benchmark
        return None
    return (model, cfg) if cfg.grid.size_px == size else None


def _cuda_rows(model, x: torch.Tensor, repeats: int, flops: float) -> list[dict[str, Any]]:
    """GPU path timed with CUDA events (guarded: only called when CUDA is available)."""
    import copy

    rows = []
    dev = torch.device("cuda")
    for dtype in (torch.float16, torch.bfloat16):
        m = copy.deepcopy(model).to(dev, dtype=dtype).to(memory_format=torch.channels_last).eval()
        xi = x.to(dev, dtype=dtype).contiguous(memory_format=torch.channels_last)
        call: Callable[[], Any] = lambda: m(xi)  # noqa: E731
        mode = "eager"
        try:  # CUDA graph of the forward: removes launch overhead for this small batch
            s = torch.cuda.Stream()
            s.wait_stream(torch.cuda.current_stream())
            with torch.cuda.stream(s), torch.inference_mode():
                for _ in range(3):
                    m(xi)
            torch.cuda.current_stream().wait_stream(s)
            g = torch.cuda.CUDAGraph()
            with torch.inference_mode(), torch.cuda.graph(g):
                static_out = m(xi)  # noqa: F841
            call, mode = g.replay, "cuda graph"
        except Exception:
            pass
        with torch.inference_mode():
            for _ in range(10):
                call()
            torch.cuda.synchronize()
            ms = []
            for _ in range(max(repeats, 20)):
                a, b = torch.cuda.Event(enable_timing=True), torch.cuda.Event(enable_timing=True)
                a.record()
                call()
                b.record()
                torch.cuda.synchronize()
                ms.append(a.elapsed_time(b))
        med = float(np.median(ms))
        rows.append({"stage": f"network {str(dtype).split('.')[-1]} GPU ({mode})", "median ms": med,
                     "p10 ms": float(np.percentile(ms, 10)), "p90 ms": float(np.percentile(ms, 90)),
                     "GFLOP/s": flops / med / 1e6, "vs paper 1.5 ms": med / PAPER_GPU_MS,
                     "device": torch.cuda.get_device_name(0)})
    return rows


def main(args: argparse.Namespace, *, size: int = 800, width: float | None = None) -> int:
    """Run the benchmark (args.quick, args.repeats, args.json); size / width only for smoke tests."""
    from core.evaluate import prepared_frames
    from core.export import quantize_int8
    from core.model import count_flops, decode
    from core.preprocess import accumulate, rasterize
    from core.rdm import RadialDistanceMap

    quick = bool(getattr(args, "quick", False))
    repeats = args.repeats or (3 if quick else 10)
    gf_before = matmul_gflops()
    seq, src = _frame_source(quick)
    model, cfg, model_desc = _model(size, width)
    idx = len(seq) - 1
    grid, head = cfg.grid, cfg.grid.scaled(2)
    rdm = RadialDistanceMap(head, cfg.eval.rdm_angles, (0.0, 0.0))
    flops = float(count_flops(model, size))

    pts = accumulate(seq, idx, cfg.accum)
    feats, _ = rasterize(pts, grid, cfg.norm, doppler=cfg.accum.doppler)
    x = torch.from_numpy(np.ascontiguousarray(feats))[None]
    calib_ix = list(range(max(0, idx - 8), idx))
    calib = [torch.from_numpy(f.x)[None] for f in prepared_frames(seq, cfg, calib_ix)] or [x]
    q = quantize_int8(model, calib)

    with torch.inference_mode():
        out = model(x)

    def bf16():
        with torch.autocast("cpu", dtype=torch.bfloat16):
            return model(x)

    def rdm_of(o):
        p = torch.softmax(o["occ"].float(), dim=1)[0, 1].numpy()
        return rdm(p, cfg.eval.rdm_p_occ)

    def whole_frame_int8():
        p = accumulate(seq, idx, cfg.accum)
        f, _ = rasterize(p, grid, cfg.norm, doppler=cfg.accum.doppler)
        o = q(torch.from_numpy(f)[None])
        boxes = decode(o, grid, cfg.model)
        return boxes, rdm_of(o)

    timings: list[tuple[Timing, bool]] = []  # (timing, is a network pass)
    with torch.inference_mode():
        timings.append((time_fn("accumulate", lambda: accumulate(seq, idx, cfg.accum), repeats=repeats), False))
        timings.append((time_fn("rasterize", lambda: rasterize(pts, grid, cfg.norm, doppler=cfg.accum.doppler),
                                repeats=repeats), False))
        timings.append((time_fn("network fp32 (reference)", lambda: model(x), repeats=repeats, warmup=2), True))
        timings.append((time_fn("network bf16 autocast", bf16, repeats=repeats, warmup=2), True))
        timings.append((time_fn("network INT8 (torch.ao, heads fp32)", lambda: q(x), repeats=repeats, warmup=2), True))
        timings.append((time_fn("decode", lambda: decode(out, grid, cfg.model), repeats=repeats), False))
        timings.append((time_fn("RDM (softmax + polar + first crossing)", lambda: rdm_of(out), repeats=repeats), False))
        timings.append((time_fn("whole frame, INT8 network", whole_frame_int8, repeats=repeats, warmup=2), False))
        # On a loaded machine two OpenMP threads fight for the cores (barrier waits): time one thread too.
        n_threads = torch.get_num_threads()
        if n_threads > 1:
            torch.set_num_threads(1)
            try:
                timings.append((time_fn("network INT8, 1 thread", lambda: q(x), repeats=repeats, warmup=2), True))
                timings.append((time_fn("whole frame, INT8 network, 1 thread", whole_frame_int8, repeats=repeats,
                                        warmup=1), False))
            finally:
                torch.set_num_threads(n_threads)
        extra = _bundled(size) if width is None else None
        if extra is not None:
            bm, bcfg = extra
            bq = quantize_int8(bm, calib)
            bflops = float(count_flops(bm, size))
            for name, fn in ((f"bundled demo (width {bcfg.model.width}) fp32", lambda: bm(x)),
                             (f"bundled demo (width {bcfg.model.width}) INT8", lambda: bq(x))):
                timings.append((time_fn(name, fn, repeats=repeats, warmup=2, flops=bflops), True))
    gf_after = matmul_gflops()
    gf = 0.5 * (gf_before + gf_after)
    ref_ms = timings[2][0].median_ms
    rows = []
    for t, is_net in timings:
        r = {"stage": t.name, "median ms": t.median_ms, "p10 ms": t.p10_ms, "p90 ms": t.p90_ms}
        if is_net:
            achieved = t.extra.get("flops", flops) / t.median_ms / 1e6
            r.update({"GFLOP/s": achieved, "share of matmul": achieved / gf})
            if "flops" not in t.extra:
                r["speedup vs fp32"] = ref_ms / t.median_ms
        rows.append(r)
    by_name = {t.name: t.median_ms for t, _ in timings}
    int8_ms = min(v for k, v in by_name.items() if k.startswith("network INT8"))
    frame_ms = min(v for k, v in by_name.items() if k.startswith("whole frame"))
    cuda_rows = []
    if torch.cuda.is_available():
        cuda_rows = _cuda_rows(model, x, repeats, flops)
    print_table(f"one frame at {size}x{size}: {src}; {len(pts)} radar detections; {model_desc}; "
                f"{flops / 1e9:.1f} GFLOP per pass; matmul {gf_before:.0f} / {gf_after:.0f} GFLOP/s (before / after); "
                f"{torch.get_num_threads()} threads", rows + cuda_rows,
                ["stage", "median ms", "p10 ms", "p90 ms", "GFLOP/s", "share of matmul", "speedup vs fp32",
                 "vs paper 1.5 ms"])
    ok8, okf = int8_ms <= INT8_TARGET_MS, frame_ms <= FRAME_TARGET_MS
    print(f"\nbest of the thread counts: INT8 network {int8_ms:.1f} ms (target <= {INT8_TARGET_MS:.0f} ms: {'met' if ok8 else 'NOT met'}); "
          f"whole frame {frame_ms:.1f} ms = {1000 / frame_ms:.1f} Hz (target <= {FRAME_TARGET_MS:.0f} ms: "
          f"{'met' if okf else 'NOT met'}); matmul {gf:.0f} GFLOP/s in this run")
    if not torch.cuda.is_available():
        print("no CUDA device: GPU path (fp16/bf16 with CUDA graphs, CUDA events) not timed")
    write_json(getattr(args, "json", None), {
        "benchmark": "frame", "size": size, "source": src, "model": model_desc, "n_points": len(pts),
        "gflop_per_pass": flops / 1e9, "matmul_gflops": {"before": gf_before, "after": gf_after, "mean": gf},
        "threads": torch.get_num_threads(), "rows": rows, "cuda_rows": cuda_rows,
        "timings": [t for t, _ in timings], "targets": {"int8_ms": INT8_TARGET_MS, "frame_ms": FRAME_TARGET_MS,
                                                         "int8_met": ok8, "frame_met": okf}})
    return 0


if __name__ == "__main__":
    run_standalone(main, __doc__)
