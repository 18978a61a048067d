"""`radarviz bench ingest-vendor` on a tiny bag: the row's fields, and loaded = finite detections."""

from core.bench.ingest_vendor import run_benchmark


def test_ingest_vendor_rows_and_counts():
    for vendor, storage in (("ars430", "ros1"), ("ars548", "mcap")):
        res = run_benchmark(duration_s=1.0, rate_hz=20.0, repeats=1, quick=True, storage=storage, vendor=vendor)
        (row,) = res["rows"]
        assert res["loaded"] == res["finite"] > 0 and res["detections"] > res["finite"]
        assert row["MB_s"] > 0 and row["det_per_s"] > 0 and row["ratio"] == row["s"] / row["ref_s"]
        assert res["matmul_gflops"] > 0 and res["messages"] == 20
