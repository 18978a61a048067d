"""Shared benchmark machinery: timing with medians and spread, the matmul reference, tables, JSON.

Timing, the matmul reference and tables live in :mod:`core.timing` (production commands use them too)
and are re-exported here.

The machine's speed drifts (up to 1.5x within a session), so every benchmark reports the
4096^2 fp32 matmul throughput measured in the same run, and compares a fast path against a
reference timed in the same run (ratios, not only absolute times).
"""

from __future__ import annotations

import argparse
import json
from dataclasses import asdict
from pathlib import Path
from typing import Any, Callable

import numpy as np

from core.fsio import atomic_write
from core.timing import Timing, matmul_gflops, matmul_peaks, print_table, time_fn

__all__ = ["QUICK_GEMM_N", "Timing", "time_fn", "matmul_gflops", "matmul_peaks", "print_table", "write_json", "add_bench_arguments",
           "run_standalone"]

QUICK_GEMM_N = 1024  # --quick (a smoke run) measures the GEMM reference at this size instead of 4096


def write_json(path: str | Path | None, payload: dict[str, Any]) -> None:
    """Write benchmark figures (Timing objects become dicts)."""
    if not path:
        return

    def default(o: Any) -> Any:
        if isinstance(o, Timing):
            return asdict(o)
        if isinstance(o, (np.floating, np.integer)):
            return o.item()
        raise TypeError(type(o))

    atomic_write(Path(path), json.dumps(payload, indent=2, default=default))


def add_bench_arguments(p: argparse.ArgumentParser) -> None:
    """The options every benchmark's ``main(args)`` reads (shared by ``radarviz bench`` and ``python -m``)."""
    p.add_argument("--json", metavar="FILE", help="also write the figures as JSON")
    p.add_argument("--repeats", type=int, default=None, help="timed repetitions (default: per benchmark)")
    p.add_argument("--quick", action="store_true", help="fewer sizes / repeats (smoke run)")


def run_standalone(main: Callable[[argparse.Namespace], int], description: str | None = None) -> None:
    """``python -m core.bench.X``: parse the shared options and exit with ``main``'s code."""
    p = argparse.ArgumentParser(description=(description or "").strip().splitlines()[0] if description else None)
    add_bench_arguments(p)
    raise SystemExit(main(p.parse_args()))
