"""Smoke test of `radarviz bench preprocess` plumbing (tiny sizes; no timing assertions)."""

import argparse
import json

from core.bench import common, preprocess


def test_run_benchmark_rows_and_json(tmp_path, monkeypatch, capsys):
    def tiny(**kw):
        return _orig(sizes=(300,), repeats=1, ref_repeats=1, synthetic=False, beams=(32,))

    _orig = preprocess.run_benchmark
    monkeypatch.setattr(preprocess, "run_benchmark", tiny)
    monkeypatch.setattr(preprocess, "matmul_gflops", lambda: common.matmul_gflops(n=256, repeats=1))
    out = tmp_path / "b.json"
    assert preprocess.main(argparse.Namespace(json=str(out), repeats=None, quick=True)) == 0
    data = json.loads(out.read_text())
    stages = [r["stage"] for r in data["rows"]]
    assert stages[:3] == ["accumulate", "rasterize", "propagate (200 boxes)"]
    assert any(s.startswith("freespace_target 32-beam") for s in stages) and stages[-1].startswith("RDM")
    for r in data["rows"]:
        assert r["fast_ms"] > 0 and r["ref_ms"] > 0 and r["ratio"] > 0
    assert data["matmul_gflops"] > 0
    assert "bench preprocess" in capsys.readouterr().out
