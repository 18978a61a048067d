"""Smoke run of `radarviz bench ingest` on a very short drive (figures present and consistent, not timed)."""

import json

import pytest


def test_bench_ingest_smoke(tmp_path, capsys):
    from core.bench import ingest

    res = ingest.run_benchmark(duration_s=1.0, repeats=1, quick=True)  # quick: the GEMM reference at 1024^3
    cases = [r["case"] for r in res["rows"]]
    assert len(cases) == 3 and cases[0] == "open 10-scene folder"
    for r in res["rows"]:
        assert r["ms"] > 0 and r["ref_ms"] > 0 and r["ratio"] == pytest.approx(r["ms"] / r["ref_ms"])
    assert res["tables"]["scene"] == 10 and res["mcap_pointcloud_mb"] > 1
    assert res["key_frame_points"] > 1000
    # the GEMM reference is measured in this run, before and after: a real, finite throughput
    assert all(0.1 < res[k] < 1e6 for k in ("matmul_gflops", "matmul_gflops_after"))
    json.dumps(res, default=str)
