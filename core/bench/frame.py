"""``radarviz bench`` (default target): one frame end to end at 800x800 -- accumulate, rasterize,
network, decode, radial distance map -- with medians and spread over repeats.

The frame is a real one: the last frame of a 2 s synthetic urban drive with the paper's 8-radar rig
(``--quick``: the tiny fake drive, no world generation). The network is a full-width NVRadarNet (the
targets are for full width; latency does not depend on the weights); the bundled demo model, when
present, is timed as extra rows.

Every network row is a :func:`core.inference.load_session` session (the ones the app, eval and export
run): PyTorch fp32 eager is the reference, then bf16 and int8 on each backend this machine offers,
int8 calibrated on the drive's frames. The whole frame is timed as one call with the fastest
session of the run (int8 where the CPU has VNNI / AMX; a row's note says where a precision is
emulated on this CPU), decode in NumPy (:func:`core.inference.outputs.candidates` at the config's thresholds).
Each network row shows the achieved GFLOP/s, its share of the GEMM peak of its precision and
the floor (FLOPs over that peak), peaks measured before and after in the same run
(:func:`core.bench.common.matmul_peaks`; the higher one is used).

On a CUDA machine the PyTorch backend's GPU path (fp16 and bf16, channels-last, a CUDA graph of the
forward when capture works) is timed too, against the paper's 1.5 ms on DRIVE AGX.
"""

from __future__ import annotations

import argparse
from functools import partial
from typing import TYPE_CHECKING, Any

import numpy as np
import torch

from core.bench.common import QUICK_GEMM_N, Timing, matmul_peaks, print_table, run_standalone, time_fn, write_json

if TYPE_CHECKING:
    from core.config import Config
    from core.inference import InferenceSession
    from core.model.net import NVRadarNet
    from core.types import Sequence

__all__ = ["main", "FRAME_TARGET_MS", "INT8_TARGET_MS", "PAPER_GPU_MS"]

INT8_TARGET_MS = 35.0
FRAME_TARGET_MS = 45.0
PAPER_GPU_MS = 1.5


def _frame_source(quick: bool) -> tuple[Sequence, str]:
    if quick:
        from core.sources.synthetic.tiny import tiny_sequence

        return tiny_sequence(1.0, seed=0, radar_points=400), "fake tiny drive (5 radars)"
    from core.sources.synthetic import make_sequence

    return make_sequence("urban", seed=0, duration_s=2.0, rig="paper8"), "synthetic urban seed 0, paper8 rig"


def _model(size: int, width: float | None = None) -> tuple[NVRadarNet, Config, str]:
    """The full-width network of the targets (fresh weights: latency does not depend on them)."""
    from core.config import Config, Grid, ModelConfig
    from core.model import NVRadarNet

    cfg = Config(grid=Grid(size_px=size), model=ModelConfig(input_size=size, width=width or 1.0))
    torch.manual_seed(0)
    return NVRadarNet(cfg.model).eval(), cfg, f"NVRadarNet width {cfg.model.width}"


def _bundled(size: int) -> tuple[NVRadarNet, Config] | None:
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


def _timed_session(name: str, model: NVRadarNet, backend: str, precision: str, calib: list[np.ndarray],
                   x: np.ndarray, repeats: int, flops: float) -> tuple[Timing, InferenceSession] | None:
    """The session's timing on x and the session; None (with a printed reason) when it does not build."""
    from core.inference import load_session

    try:
        s = load_session(model, backend=backend, precision=precision, calib=calib if precision == "int8" else None)
    except Exception as e:  # noqa: BLE001 - one backend's failure must not hide the others
        print(f"{name}: not timed ({type(e).__name__}: {e})")
        return None
    from core.bench.model import precision_note

    t = time_fn(name, partial(s.run, x), repeats=repeats, warmup=2, flops=flops, precision=precision)
    t.extra["note"] = precision_note(s)
    return t, s


def main(args: argparse.Namespace, *, size: int = 800,
         width: float | None = None) -> int:  # long: the stages in the order of the table
    """Run the benchmark (args.quick, args.repeats, args.json); size / width only for smoke tests."""
    from core.bench.model import floor_dtype
    from core.inference import available
    from core.inference.outputs import candidates, softmax
    from core.model import count_flops
    from core.preprocess import accumulate, rasterize
    from core.rdm import RadialDistanceMap
    from core.runio import prepared_frames

    quick = bool(getattr(args, "quick", False))
    repeats = args.repeats or (3 if quick else 10)
    gemm_n = QUICK_GEMM_N if quick else 4096
    peaks_before = matmul_peaks(n=gemm_n)
    seq, src = _frame_source(quick)
    model, cfg, model_desc = _model(size, width)
    idx = len(seq) - 1
    grid, head = cfg.grid, cfg.grid.scaled(2)
    rdm = RadialDistanceMap(head, cfg.eval.rdm_angles, (0.0, 0.0))
    flops = float(count_flops(model, size))
    thresholds = tuple(cfg.model.score_thresholds)

    pts = accumulate(seq, idx, cfg.accum)
    feats, _ = rasterize(pts, grid, cfg.norm, doppler=cfg.accum.doppler)
    x = np.ascontiguousarray(feats)[None]
    calib_ix = list(range(max(0, idx - 8), idx))
    calib = [f.x[None] for f in prepared_frames(seq, cfg, calib_ix)] or [x]
    with torch.inference_mode():
        out = {k: v.numpy() for k, v in model(torch.from_numpy(x)).items()}

    def decode_np(o: dict[str, np.ndarray]) -> object:
        prob = softmax(o["cls"][0])[1:]
        return candidates(prob, o["reg"][0], grid, thresholds)

    def rdm_of(o: dict[str, np.ndarray]) -> np.ndarray:
        occ = o["occ"][0]
        return rdm(1.0 / (1.0 + np.exp(occ[0] - occ[1])), cfg.model.p_occ)

    timings: list[tuple[Timing, bool]] = []  # (timing, is a network pass)
    timings.append((time_fn("accumulate", lambda: accumulate(seq, idx, cfg.accum), repeats=repeats), False))
    timings.append((time_fn("rasterize", lambda: rasterize(pts, grid, cfg.norm, doppler=cfg.accum.doppler),
                            repeats=repeats), False))
    xt = torch.from_numpy(x)
    with torch.inference_mode():
        timings.append((time_fn("network torch fp32 eager (reference)", lambda: model(xt), repeats=repeats,
                                warmup=2, precision="fp32"), True))
    sessions: dict[tuple[str, str], tuple[float, InferenceSession]] = {}
    for backend, precision in available():
        if precision == "fp32" and backend != "openvino":
            continue  # fp32 is the reference above; OpenVINO fp32 shows the graph compiler's gain
        timed = _timed_session(f"network {backend} {precision}", model, backend, precision, calib, x, repeats, flops)
        if timed is not None:
            t, s = timed
            timings.append((t, True))
            sessions[(backend, precision)] = (t.median_ms, s)
    timings.append((time_fn("decode (NumPy, config thresholds)", lambda: decode_np(out), repeats=repeats), False))
    timings.append((time_fn("RDM (sigmoid + polar + first crossing)", lambda: rdm_of(out), repeats=repeats), False))
    best_key = min(sessions, key=lambda k: sessions[k][0])  # the fastest network of this run, any precision
    best = sessions[best_key][1]

    def whole_frame() -> object:
        p = accumulate(seq, idx, cfg.accum)
        f, _ = rasterize(p, grid, cfg.norm, doppler=cfg.accum.doppler)
        o = best.run(f[None])
        return decode_np(o), rdm_of(o)

    whole_name = f"whole frame, {best_key[0]} {best_key[1]} network"
    timings.append((time_fn(whole_name, whole_frame, repeats=repeats, warmup=2), False))
    extra = _bundled(size) if width is None else None
    if extra is not None:
        bm, bcfg = extra
        bflops = float(count_flops(bm, size))
        with torch.inference_mode():
            timings.append((time_fn(f"bundled demo (width {bcfg.model.width:g}) torch fp32 eager",
                                    lambda: bm(xt), repeats=repeats, warmup=2, flops=bflops, precision="fp32"), True))
        timed = _timed_session(f"bundled demo (width {bcfg.model.width:g}) {best_key[0]} {best_key[1]}", bm,
                               best_key[0], best_key[1], calib, x, repeats, bflops)
        if timed is not None:
            timings.append((timed[0], True))
    peaks_after = matmul_peaks(n=gemm_n)
    peaks = {k: max(peaks_before[k], peaks_after[k]) for k in peaks_before}
    ref_ms = timings[2][0].median_ms
    rows = []
    for t, is_net in timings:
        r = {"stage": t.name, "median ms": t.median_ms, "p10 ms": t.p10_ms, "p90 ms": t.p90_ms,
             "note": t.extra.get("note", "")}
        if is_net:
            f = t.extra.get("flops", flops)
            dt = floor_dtype(t.extra.get("precision", "fp32"))
            achieved = f / t.median_ms / 1e6
            floor_ms = f / (peaks[dt] * 1e9) * 1e3
            r.update({"GFLOP/s": achieved, "share of matmul": achieved / peaks[dt], "floor ms": floor_ms,
                      "x floor": t.median_ms / floor_ms, "floor of": dt})
            if "flops" not in t.extra:
                r["speedup vs fp32"] = ref_ms / t.median_ms
        rows.append(r)
    by_name = {t.name: t.median_ms for t, _ in timings}
    int8_ms = min((v for k, v in by_name.items() if k.startswith("network") and k.endswith("int8")),
                  default=float("nan"))
    frame_ms = by_name[whole_name]
    cuda_rows = []
    if torch.cuda.is_available():
        cuda_rows = _cuda_rows(model, x, repeats, flops)
    mb, ma = peaks_before, peaks_after
    print_table(f"one frame at {size}x{size}: {src}; {len(pts)} radar detections; {model_desc}; "
                f"{flops / 1e9:.1f} GFLOP per pass; matmul GFLOP/s before / after: fp32 {mb['fp32']:.0f}/{ma['fp32']:.0f}, "
                f"bf16 {mb['bf16']:.0f}/{ma['bf16']:.0f}, int8 {mb['int8']:.0f}/{ma['int8']:.0f}; "
                f"{torch.get_num_threads()} threads", rows + cuda_rows,
                ["stage", "median ms", "p10 ms", "p90 ms", "GFLOP/s", "share of matmul", "floor ms", "x floor",
                 "speedup vs fp32", "vs paper 1.5 ms", "note"])
    ok8, okf = int8_ms <= INT8_TARGET_MS, frame_ms <= FRAME_TARGET_MS
    print(f"\nINT8 network {int8_ms:.1f} ms (target <= {INT8_TARGET_MS:.0f} ms: {'met' if ok8 else 'NOT met'}); "
          f"whole frame {frame_ms:.1f} ms = {1000 / frame_ms:.1f} Hz (target <= {FRAME_TARGET_MS:.0f} ms: "
          f"{'met' if okf else 'NOT met'}); matmul fp32 / bf16 / int8 {peaks['fp32']:.0f} / {peaks['bf16']:.0f} / "
          f"{peaks['int8']:.0f} GFLOP/s in this run")
    if not torch.cuda.is_available():
        print("no CUDA device: GPU path (fp16/bf16 with CUDA graphs) not timed")
    write_json(getattr(args, "json", None), {
        "benchmark": "frame", "size": size, "source": src, "model": model_desc, "n_points": len(pts),
        "gflop_per_pass": flops / 1e9, "matmul_gflops": {"before": mb, "after": ma, "peak": peaks},
        "threads": torch.get_num_threads(), "rows": rows, "cuda_rows": cuda_rows,
        "timings": [t for t, _ in timings], "targets": {"int8_ms": INT8_TARGET_MS, "frame_ms": FRAME_TARGET_MS,
                                                         "int8_met": ok8, "frame_met": okf}})
    return 0


def _cuda_rows(model: NVRadarNet, x: np.ndarray, repeats: int, flops: float) -> list[dict[str, Any]]:
    """GPU path through the PyTorch backend (guarded: only called when CUDA is available); wall time
    per call, host-to-device copy of the input and the synchronisation included."""
    from core.inference import load_session

    rows: list[dict[str, Any]] = []
    for precision in ("fp16", "bf16"):
        s = load_session(model, backend="torch", precision=precision)
        t = time_fn(f"network torch {precision} GPU", partial(s.run, x), repeats=max(repeats, 20), warmup=10)
        rows.append({"stage": t.name + " (CUDA graph)", "median ms": t.median_ms, "p10 ms": t.p10_ms,
                     "p90 ms": t.p90_ms, "GFLOP/s": flops / t.median_ms / 1e6,
                     "vs paper 1.5 ms": t.median_ms / PAPER_GPU_MS, "device": torch.cuda.get_device_name(0)})
    return rows


if __name__ == "__main__":
    run_standalone(main, __doc__)
