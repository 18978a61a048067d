import argparse
import json

from core.bench import model as bench_model


def test_bench_model_quick_prints_the_table_and_json(tmp_path, capsys, monkeypatch):
    monkeypatch.setattr(bench_model, "matmul_gflops", lambda: 100.0)  # the 4096^2 GEMM is slow under load
    res = bench_model.run_bench(size=64, width=0.125, repeats=1)
    names = [r["case"] for r in res["rows"]]
    assert names == ["forward fp32 eager", "forward fp32 channels-last", "forward bf16 channels-last",
                     "train step bf16 channels-last"]
    for r in res["rows"]:
        assert r["median_ms"] > 0 and r["GFLOP/s"] > 0
        assert abs(r["vs_matmul"] - r["GFLOP/s"] / 100.0) < 1e-9
    monkeypatch.setattr(bench_model, "run_bench", lambda size, width, repeats: res)
    out = tmp_path / "b.json"
    assert bench_model.main(argparse.Namespace(quick=True, repeats=1, json=str(out))) == 0
    assert "forward bf16 channels-last" in capsys.readouterr().out
    data = json.loads(out.read_text())
    assert data["matmul_gflops"] == 100.0 and len(data["rows"]) == 4
