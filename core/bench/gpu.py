"""``radarviz bench gpu``: the NVRadarNet forward pass on a CUDA device, against the GPU's own floor.

Rows (batch 1): the 800x800 full-width network (random weights; 80.7 GFLOPs) and the bundled demo
model (800x800, width 0.25) through :func:`core.inference.torch_backend.cuda_session` at fp32 (true
fp32 and TF32), fp16 and bf16, each with and without a CUDA graph. Two times per row:

- ``device ms``: the forward alone on the GPU (CUDA events around a graph replay or an eager call on
  the resident input), what the paper's 1.5 ms a frame on a DRIVE AGX counts;
- ``run ms``: ``session.run`` as the app and ``radarviz eval`` call it, host float32 in and out
  (the 12.8 MB input copy and the outputs' copies back included).

The floor of a row is the network's FLOPs (:func:`core.model.count_flops`) over the GPU's GEMM peak
of that precision measured in the same run (:func:`cuda_matmul_peaks`, 8192^3 ``torch.mm``; int8
``torch._int_mm``); ``x floor`` = device ms / floor.

INT8: the QDQ ONNX file of :func:`core.inference.onnxruntime_backend.quantize_qdq` (what TensorRT
takes for explicit int8) on ONNX Runtime's TensorRT execution provider where ``onnxruntime-gpu`` with
TensorRT is installed, else its CUDA provider; a row that cannot run says why instead of a time.

Without a CUDA device it prints why and exits 0.
"""

from __future__ import annotations

import argparse
import tempfile
import warnings
from functools import partial
from pathlib import Path
from typing import Any, Callable

import numpy as np
import torch

from core.bench.common import print_table, run_standalone, write_json
from core.config import ModelConfig
from core.model import NVRadarNet, count_flops

__all__ = ["main", "cuda_matmul_peaks", "cuda_time_ms", "network_rows", "int8_rows", "PAPER_GPU_MS", "no_cuda_reason"]

PAPER_GPU_MS = 1.5  # the paper's latency a frame on an embedded NVIDIA DRIVE AGX GPU
SETTINGS = (("fp32", False), ("tf32", True), ("fp16", False), ("bf16", False))  # (label, tf32)


def no_cuda_reason() -> str | None:
    """Why the GPU checks cannot run here (None when a CUDA device is usable)."""
    if torch.version.cuda is None:
        return f"torch {torch.__version__} is a CPU build (no CUDA runtime)"
    if not torch.cuda.is_available():
        return f"torch {torch.__version__} (CUDA {torch.version.cuda}) sees no CUDA device"
    return None


def cuda_time_ms(fn: Callable[[], object], repeats: int = 50, warmup: int = 5) -> list[float]:
    """Per-call GPU time of ``fn`` in ms (CUDA events around each call, after ``warmup`` calls)."""
    for _ in range(warmup):
        fn()
    torch.cuda.synchronize()
    out = []
    for _ in range(repeats):
        a, b = torch.cuda.Event(enable_timing=True), torch.cuda.Event(enable_timing=True)
        a.record()
        fn()
        b.record()
        b.synchronize()
        out.append(float(a.elapsed_time(b)))
    return out


def cuda_matmul_peaks(n: int = 8192, repeats: int = 10) -> dict[str, float]:
    """GEMM throughput of the current CUDA device now, TFLOP/s (int8: TOP/s): the median of ``repeats``
    n x n x n products per precision (fp32 with TF32 off, tf32, fp16, bf16, int8)."""
    peaks: dict[str, float] = {}
    old = torch.backends.cuda.matmul.allow_tf32
    try:
        for name, dtype, tf32 in (("fp32", torch.float32, False), ("tf32", torch.float32, True),
                                  ("fp16", torch.float16, False), ("bf16", torch.bfloat16, False)):
            torch.backends.cuda.matmul.allow_tf32 = tf32
            a = torch.randn(n, n, device="cuda", dtype=dtype)
            b = torch.randn(n, n, device="cuda", dtype=dtype)
            ms = float(np.median(cuda_time_ms(partial(torch.mm, a, b), repeats, 3)))
            peaks[name] = 2.0 * n**3 / (ms * 1e-3) / 1e12
            del a, b
        ai = torch.randint(-64, 64, (n, n), device="cuda", dtype=torch.int8)
        bi = torch.randint(-64, 64, (n, n), device="cuda", dtype=torch.int8)
        try:
            ms = float(np.median(cuda_time_ms(partial(torch._int_mm, ai, bi), repeats, 3)))
            peaks["int8"] = 2.0 * n**3 / (ms * 1e-3) / 1e12
        except RuntimeError:  # no int8 tensor-core GEMM in this build
            pass
    finally:
        torch.backends.cuda.matmul.allow_tf32 = old
    return peaks


def _inputs(size: int, seed: int = 0) -> np.ndarray:
    """(1,5,size,size) f32 with about 10 000 * (size/800)^2 occupied pixels, as an accumulated frame."""
    rng = np.random.default_rng(seed)
    x = np.zeros((1, 5, size, size), np.float32)
    idx = rng.integers(0, size, (max(200, int(10000 * (size / 800) ** 2)), 2))
    x[0][:, idx[:, 0], idx[:, 1]] = rng.random((5, len(idx)), dtype=np.float32)
    return x


def network_rows(label: str, model: NVRadarNet, size: int, peaks: dict[str, float], repeats: int
                 ) -> list[dict[str, Any]]:
    """One row per (precision, graph) of ``model`` at ``size`` (see the module docstring)."""
    from core.inference.torch_backend import CudaForward, cuda_session

    x = _inputs(size)
    flops = count_flops(model, size)
    rows = []
    for name, tf32 in SETTINGS:
        precision = "fp32" if name == "tf32" else name
        for graph in (True, False):
            s = cuda_session(model, precision, graph=graph, tf32=tf32)
            s.run(x)  # capture (or warm up) on this shape
            runner = s.runner
            assert isinstance(runner, CudaForward)
            dev = cuda_time_ms(runner.replay, repeats)
            host = cuda_time_ms(partial(s.run, x), repeats)
            floor_ms = flops / (peaks[name] * 1e12) * 1e3
            med = float(np.median(dev))
            rows.append({"net": label, "precision": name, "graph": "yes" if s.graphed else "no",
                         "device ms": med, "p90": float(np.percentile(dev, 90)), "run ms": float(np.median(host)),
                         "floor ms": floor_ms, "x floor": med / floor_ms, "vs paper 1.5 ms": med / PAPER_GPU_MS,
                         "GFLOPs": flops / 1e9})
            del s, runner
            torch.cuda.empty_cache()
    return rows


def int8_rows(model: NVRadarNet, size: int, repeats: int) -> list[dict[str, Any]]:
    """The QDQ int8 ONNX file on ONNX Runtime's TensorRT or CUDA provider (a row saying why where
    neither is installed); time per ``session.run`` with host arrays."""
    try:
        import onnxruntime as ort
    except ImportError as e:
        return [{"net": "int8 QDQ", "provider": "-", "note": f"skipped: onnxruntime not importable ({e})"}]
    have = ort.get_available_providers()
    wanted = [p for p in ("TensorrtExecutionProvider", "CUDAExecutionProvider") if p in have]
    if not wanted:
        return [{"net": "int8 QDQ", "provider": "-",
                 "note": f"skipped: onnxruntime {ort.__version__} has no GPU provider ({', '.join(have)}); "
                         "pip install onnxruntime-gpu (TensorRT for the tensorrt provider)"}]
    from core.inference.deploy import write_onnx
    from core.inference.onnxruntime_backend import quantize_qdq

    x = _inputs(size)
    rows = []
    with tempfile.TemporaryDirectory() as tmp, warnings.catch_warnings():
        warnings.simplefilter("ignore")
        fp32 = write_onnx(model, Path(tmp) / "model.onnx", size)
        qdq = quantize_qdq(fp32, Path(tmp) / "model_int8.onnx", [_inputs(size, seed) for seed in range(4)])
        for provider in wanted:
            opts: list[Any] = [(provider, {"trt_int8_enable": True})] if provider.startswith("Tensorrt") else [provider]
            try:
                sess = ort.InferenceSession(str(qdq), providers=opts)
                name = sess.get_inputs()[0].name
                ms = cuda_time_ms(partial(sess.run, None, {name: x}), repeats)
                rows.append({"net": "int8 QDQ", "provider": provider, "run ms": float(np.median(ms)),
                             "note": "host arrays in / out"})
            except Exception as e:  # noqa: BLE001 - one provider's failure must not hide the other
                rows.append({"net": "int8 QDQ", "provider": provider, "note": f"failed: {type(e).__name__}: {e}"})
    return rows


def main(args: argparse.Namespace) -> int:
    why = no_cuda_reason()
    if why is not None:
        print(f"bench gpu: nothing to measure: {why}")
        write_json(args.json, {"skipped": why})
        return 0
    from core.model import load_checkpoint
    from core.model.checkpoint import bundled_checkpoint

    repeats = args.repeats or (10 if args.quick else 50)
    gpu = torch.cuda.get_device_name(0)
    peaks = cuda_matmul_peaks(4096 if args.quick else 8192)
    full = NVRadarNet(ModelConfig(width=1.0, input_size=800)).eval()
    demo, _ = load_checkpoint(bundled_checkpoint())
    rows = network_rows("full 800", full, 800, peaks, repeats) + network_rows("demo 800", demo.eval(), 800, peaks,
                                                                                repeats)
    int8 = int8_rows(full, 800, repeats)
    peaks_after = cuda_matmul_peaks(4096 if args.quick else 8192)
    title = (f"NVRadarNet on {gpu} (torch {torch.__version__}, CUDA {torch.version.cuda}); GEMM peak TFLOP/s "
             + ", ".join(f"{k} {peaks[k]:.0f}->{peaks_after.get(k, float('nan')):.0f}" for k in peaks))
    print_table(title, rows, ["net", "precision", "graph", "device ms", "p90", "run ms", "floor ms", "x floor",
                              "vs paper 1.5 ms"])
    print_table("int8 (ONNX Runtime, QDQ)", int8, ["net", "provider", "run ms", "note"])
    write_json(args.json, {"gpu": gpu, "torch": torch.__version__, "cuda": torch.version.cuda, "peaks_tflops": peaks,
                           "peaks_after_tflops": peaks_after, "rows": rows, "int8": int8})
    return 0


if __name__ == "__main__":
    run_standalone(main, __doc__)
