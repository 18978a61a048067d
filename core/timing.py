"""Wall-clock timing with medians and spread, the GEMM throughput reference, and plain tables.

Used by the commands that report latencies (``radarviz export``, ``radarviz eval``) and by the benchmarks
(:mod:`core.bench`). Times are milliseconds of ``time.perf_counter``.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Any, Callable

import numpy as np

__all__ = ["Timing", "time_fn", "matmul_gflops", "matmul_peaks", "print_table"]


@dataclass
class Timing:
    name: str
    median_ms: float
    p10_ms: float
    p90_ms: float
    repeats: int
    extra: dict[str, Any] = field(default_factory=dict)

    @property
    def spread_ms(self) -> float:
        return self.p90_ms - self.p10_ms


def time_fn(name: str, fn: Callable[[], Any], *, repeats: int = 10, warmup: int = 1,
            min_time_s: float = 0.0, **extra: Any) -> Timing:
    """Run ``fn`` warmup + repeats times; wall-clock per call in ms (median, 10th/90th percentile)."""
    for _ in range(warmup):
        fn()
    samples: list[float] = []
    t_start = time.perf_counter()
    while len(samples) < repeats or (time.perf_counter() - t_start) < min_time_s:
        t0 = time.perf_counter()
        fn()
        samples.append((time.perf_counter() - t0) * 1e3)
        if len(samples) > 10 * max(repeats, 1) and len(samples) >= repeats:
            break
    a = np.asarray(samples)
    return Timing(name, float(np.median(a)), float(np.percentile(a, 10)), float(np.percentile(a, 90)),
                  len(a), dict(extra))


def matmul_gflops(n: int = 4096, repeats: int = 3, dtype: str = "fp32") -> float:
    """Measured GEMM throughput of this machine right now (GFLOP/s; int8: GOP/s), n x n x n, all threads.

    fp32 / bf16: ``torch.mm``. int8: a quantized linear layer on oneDNN (u8 activations x s8
    weights, AMX / VNNI where the CPU has them), the kernel family int8 convolutions run on.
    The best of ``repeats`` calls after one warm-up call.
    """
    import warnings

    import torch

    fn: Callable[[], object]
    if dtype in ("fp32", "bf16"):
        t = torch.float32 if dtype == "fp32" else torch.bfloat16
        a, b = torch.randn(n, n, dtype=t), torch.randn(n, n, dtype=t)
        fn = lambda: torch.mm(a, b)  # noqa: E731
    elif dtype == "int8":
        engine = torch.backends.quantized.engine
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # torch.ao deprecation notices
            torch.backends.quantized.engine = "onednn"
            x = torch.quantize_per_tensor(torch.randn(n, n), 0.05, 64, torch.quint8)
            lin = torch.ao.nn.quantized.Linear(n, n)
            lin.set_weight_bias(torch.quantize_per_tensor(torch.randn(n, n), 0.01, 0, torch.qint8), None)

        def fn() -> object:
            torch.backends.quantized.engine = "onednn"
            try:
                return lin(x)
            finally:
                torch.backends.quantized.engine = engine
    else:
        raise ValueError(f"dtype {dtype!r} is not fp32, bf16 or int8")
    with torch.inference_mode():
        fn()
        best = float("inf")
        for _ in range(repeats):
            t0 = time.perf_counter()
            fn()
            best = min(best, time.perf_counter() - t0)
    return 2.0 * n**3 / best / 1e9


def matmul_peaks(repeats: int = 3, n: int = 4096) -> dict[str, float]:
    """{"fp32", "bf16", "int8"}: :func:`matmul_gflops` of each (n x n x n), measured now."""
    return {d: matmul_gflops(n, repeats=repeats, dtype=d) for d in ("fp32", "bf16", "int8")}


def print_table(title: str, rows: list[dict[str, Any]], columns: list[str]) -> None:
    """A plain fixed-width table for people."""
    def fmt(v: Any) -> str:
        if isinstance(v, float):
            return f"{v:.3g}" if abs(v) < 1000 else f"{v:.0f}"
        return str(v)

    cells = [[fmt(r.get(c, "")) for c in columns] for r in rows]
    widths = [max(len(c), *(len(row[i]) for row in cells)) if cells else len(c) for i, c in enumerate(columns)]
    print(f"\n{title}")
    print("  ".join(c.ljust(w) for c, w in zip(columns, widths)))
    print("  ".join("-" * w for w in widths))
    for row in cells:
        print("  ".join(v.ljust(w) for v, w in zip(row, widths)))
