import argparse
import json

import pytest

from core.bench import model as bench_model
from core.inference import available

PEAKS = {"fp32": 100.0, "bf16": 400.0, "int8": 800.0}


def test_bench_model_quick_prints_the_table_and_json(tmp_path, capsys, monkeypatch):
    monkeypatch.setattr(bench_model, "matmul_peaks", lambda: dict(PEAKS))  # the 4096^2 GEMMs are slow under load
    res = bench_model.run_bench(size=64, width=0.125, repeats=1)
    names = [r["case"] for r in res["rows"]]
    want = ["full torch fp32 eager (reference)"] + [f"full {b} {p}" for b, p in available()] + \
        ["full train step bf16 channels-last"]
    assert names == want
    flops = res["forward_gflops"] * 1e9
    assert len(res["timings"]) == len(res["rows"])
    for r, t in zip(res["rows"], res["timings"]):
        assert r["case"] == t.name and r["median_ms"] == t.median_ms
        assert r["median_ms"] > 0 and r["GFLOP/s"] > 0
        prec = "int8" if r["case"].endswith("int8") else "bf16" if "bf16" in r["case"] else "fp32"
        f = 3 * flops if "train" in r["case"] else flops
        assert abs(r["floor_ms"] - f / (PEAKS[prec] * 1e9) * 1e3) < 1e-9
        assert abs(r["x_floor"] - r["median_ms"] / r["floor_ms"]) < 1e-9
    if any(n.endswith("openvino bf16") for n in names):
        row = next(r for r in res["rows"] if r["case"] == "full torch bf16")
        ov = next(r for r in res["rows"] if r["case"] == "full openvino bf16")
        assert abs(row["vs_openvino_bf16"] - row["median_ms"] / ov["median_ms"]) < 1e-9
    monkeypatch.setattr(bench_model, "run_bench", lambda size, width, repeats, train: res)
    out = tmp_path / "b.json"
    assert bench_model.main(argparse.Namespace(quick=True, repeats=1, json=str(out))) == 0
    text = capsys.readouterr().out
    assert "full torch bf16" in text and "x_floor" in text and "int8 800/800" in text
    data = json.loads(out.read_text())
    assert data["matmul_gflops"] == PEAKS and len(data["rows"]) == len(want)


def test_matmul_peaks_measure_each_precision():
    from core.bench.common import matmul_gflops

    for d in ("fp32", "bf16", "int8"):
        assert matmul_gflops(n=128, repeats=1, dtype=d) > 0


@pytest.mark.slow  # a busy Python thread beside each timing
def test_contention_rows_time_alone_and_busy(monkeypatch):
    import torch

    from core.config import ModelConfig
    from core.model import NVRadarNet

    torch.manual_seed(0)
    m = NVRadarNet(ModelConfig(width=0.125, input_size=64)).eval()
    frames = bench_model._frames(64, 3)
    rows = bench_model.contention(m, frames[0], frames[1:], repeats=1)
    names = [r["case"] for r in rows]
    assert names[0] == "forward torch fp32 eager" and "forward torch fp32 session" in names
    assert names[-2:] == ["reduce with torch ops", "reduce in NumPy"]
    assert all(r["alone_ms"] > 0 and r["busy_python_ms"] > 0 for r in rows)
