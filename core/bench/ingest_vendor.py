"""``radarviz bench ingest-vendor``: import throughput of a vendor radar bag (50 s of the ARS430-like
``RadarPacket`` at 60 Hz, ~20 detections a message, written by :mod:`core.sources.ros.vendor_samples`)
in MB/s of radar message bytes and detections/s, beside the reference of reading the same messages raw
and deserializing them with rosbags (no columns, no world transform), timed alternately in the same run.

A third row times an ARS548-like bag (10 s at 20 Hz of 800-slot fixed arrays, ~20 valid each), where
rosbags' per-object deserializer is what a reader without the numpy path pays. Also checks the count:
detections loaded must equal the finite (and not sensor-flagged) detections written (printed, and a
non-zero exit when they differ).
"""

from __future__ import annotations

import argparse
import contextlib
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np

from core.bench.common import QUICK_GEMM_N, matmul_gflops, print_table, run_standalone, write_json
from core.fsio import mark_owned, remove_owned_tree


def run_benchmark(*, duration_s: float = 50.0, rate_hz: float = 60.0, repeats: int = 3, quick: bool = False,
                  storage: str = "ros1", vendor: str = "ars430") -> dict[str, Any]:
    from core.sources import rosbag
    from core.sources.ros.mapping import open_reader
    from core.sources.ros.vendor_samples import write_vendor_bag

    gemm_n = QUICK_GEMM_N if quick else 4096
    res: dict[str, Any] = {"matmul_gflops": matmul_gflops(gemm_n), "rows": []}
    tmp = Path(tempfile.mkdtemp(prefix="radarviz-bench-vendor-"))
    mark_owned(tmp, "bench")
    try:
        bag = tmp / (f"{vendor}.bag" if storage == "ros1" else vendor)
        stats = write_vendor_bag(bag, vendor, storage, duration_s=duration_s, rate_hz=rate_hz)
        array = {"ars430": "Detections", "ars548": "list_detections", "ars408": "clusters"}[vendor]
        mb = stats.bytes / 1e6

        def load() -> int:
            seq = rosbag.load(bag)
            n = len(seq.radar)
            seq.close()
            return n

        def raw() -> int:
            r = open_reader(bag)
            try:
                n = 0
                for conn, _t, data in r.messages():
                    n += len(getattr(r.deserialize(data, conn.msgtype), array))
                return n
            finally:
                r.close()
        loaded = load()
        raw()
        t_load: list[float] = []
        t_raw: list[float] = []
        for _ in range(repeats):
            for fn, out in ((load, t_load), (raw, t_raw)):
                t0 = time.perf_counter()
                fn()
                out.append(time.perf_counter() - t0)
        s, s_ref = float(np.median(t_load)), float(np.median(t_raw))
        res.update(messages=stats.messages, detections=stats.detections, finite=stats.usable, loaded=loaded,
                   radar_mb=mb, storage=storage, vendor=vendor)
        res["rows"].append({"case": f"{storage} {vendor.upper()}-like bag, {duration_s:g} s at {rate_hz:g} Hz "
                                    f"({stats.messages} msgs, {mb:.1f} MB)",
                            "s": s, "spread_s": float(np.percentile(t_load, 90) - np.percentile(t_load, 10)),
                            "MB_s": mb / s, "det_per_s": loaded / s, "ref": "rosbags read + deserialize",
                            "ref_s": s_ref, "ratio": s / s_ref})
    finally:
        with contextlib.suppress(OSError):
            remove_owned_tree(tmp, kind="bench")
    res["matmul_gflops_after"] = matmul_gflops(gemm_n)
    return res


def main(args: argparse.Namespace | None = None) -> int:
    args = args or argparse.Namespace(json=None, repeats=None, quick=False)
    quick = bool(getattr(args, "quick", False))
    repeats = getattr(args, "repeats", None) or (1 if quick else 3)
    rc = 0
    rows, out = [], []
    cases = [("ars430", "ros1", 50.0, 60.0), ("ars430", "mcap", 50.0, 60.0), ("ars548", "mcap", 10.0, 20.0)]
    for vendor, storage, duration, rate in cases:  # ARS548: 800-slot fixed arrays, of which ~20 valid
        res = run_benchmark(duration_s=duration / 10 if quick else duration, rate_hz=rate, repeats=repeats,
                            quick=quick, storage=storage, vendor=vendor)
        rows += res["rows"]
        out.append(res)
        if res["loaded"] != res["finite"]:
            rc = 1
    print_table(f"bench ingest-vendor (matmul {out[0]['matmul_gflops']:.0f} -> {out[-1]['matmul_gflops_after']:.0f} "
                "GFLOP/s)", rows, ["case", "s", "spread_s", "MB_s", "det_per_s", "ref", "ref_s", "ratio"])
    for res in out:
        print(f"{res['vendor']} {res['storage']}: detections written {res['detections']}, finite and not flagged invalid "
              f"{res['finite']}, loaded "
              f"{res['loaded']} ({'equal' if res['loaded'] == res['finite'] else 'DIFFERENT'})")
    print("ratio = import / reference (lower is faster); MB = serialized radar message bytes.")
    write_json(getattr(args, "json", None), {"benchmark": "ingest-vendor", "runs": out})
    return rc


if __name__ == "__main__":
    run_standalone(main, __doc__)
