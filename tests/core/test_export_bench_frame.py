"""Smoke run of the frame benchmark's code path on a tiny grid (no timing assertions)."""

import argparse
import json

import pytest

from core.bench import frame
from core.inference import available


@pytest.mark.slow  # ~20-60 s on the shared 2-core machine
def test_frame_bench_runs_and_writes_json(tmp_path, capsys):
    out = tmp_path / "f.json"  # quick: the GEMM references are measured at 1024^3
    assert frame.main(argparse.Namespace(quick=True, repeats=1, json=str(out)), size=64, width=0.125) == 0
    data = json.loads(out.read_text())
    names = [r["stage"] for r in data["rows"]]
    assert names[:3] == ["accumulate", "rasterize", "network torch fp32 eager (reference)"]
    for b, p in available():
        if p != "fp32" or b == "openvino":
            assert f"network {b} {p}" in names
    whole = [n for n in names if n.startswith("whole frame, ")]
    sessions = {r["stage"][len("network "):]: r["median ms"] for r in data["rows"]
                if r["stage"].startswith("network ") and "eager" not in r["stage"]}
    fastest = min(sessions, key=sessions.__getitem__)
    assert whole == [f"whole frame, {fastest} network"]  # the fastest session of the run, any precision
    mm = data["matmul_gflops"]  # measured in this run, before and after the stages; the peak is the higher
    peaks = mm["peak"]
    assert set(peaks) == {"fp32", "bf16", "int8"} and all(0.1 < v < 1e6 for v in peaks.values())
    assert all(peaks[d] == max(mm["before"][d], mm["after"][d]) for d in peaks)
    net = [r for r in data["rows"] if r["stage"].startswith("network")]
    assert all(r["GFLOP/s"] > 0 and r["share of matmul"] > 0 and r["x floor"] > 0 for r in net)
    assert all(abs(r["share of matmul"] - r["GFLOP/s"] / peaks[r["floor of"]]) < 1e-9 for r in net)
    text = capsys.readouterr().out
    assert "target <= 35 ms" in text and "target <= 45 ms" in text and "GFLOP/s" in text
