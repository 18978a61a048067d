"""Smoke run of the frame benchmark's code path on a tiny grid (no timing assertions)."""

import argparse
import json

import pytest

from core.bench import frame


@pytest.mark.slow  # ~20-60 s on the shared 2-core machine
def test_frame_bench_runs_and_writes_json(tmp_path, capsys, monkeypatch):
    monkeypatch.setattr(frame, "matmul_gflops", lambda: 50.0)  # the 4096^2 reference is slow; not tested here
    out = tmp_path / "f.json"
    assert frame.main(argparse.Namespace(quick=True, repeats=1, json=str(out)), size=64, width=0.125) == 0
    data = json.loads(out.read_text())
    names = [r["stage"] for r in data["rows"]]
    assert names[0] == "accumulate" and "whole frame, INT8 network" in names
    assert any("INT8" in n for n in names) and any("bf16" in n for n in names)
    net = [r for r in data["rows"] if r["stage"].startswith("network")]
    assert all(r["GFLOP/s"] > 0 and r["share of matmul"] > 0 for r in net)
    assert data["matmul_gflops"]["mean"] > 0
    text = capsys.readouterr().out
    assert "target <= 60 ms" in text and "GFLOP/s" in text
