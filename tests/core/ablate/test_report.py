import json
import math

import pytest

from core.ablate.metrics import METRICS
from core.ablate.report import SIGNIFICANCE, summarize, write_report


def _run(variant, seed, value, status="done"):
    m = {k: value for k in METRICS}
    return {"status": status, "variant": variant, "seed": seed, "metrics": m, "train_s": 10.0, "eval_s": 2.0,
            "wall_s": 13.0}


def test_summary_means_spreads_and_the_difference_to_the_baseline():
    runs = [_run("baseline", s, v) for s, v in enumerate((0.50, 0.52, 0.54))]
    runs += [_run("cleanup_8", s, v) for s, v in enumerate((0.40, 0.41, 0.42))]  # far below: significant
    runs += [_run("raw_doppler", s, v) for s, v in enumerate((0.49, 0.53, 0.55))]  # within the spread
    s = summarize(runs, ["baseline", "cleanup_8", "raw_doppler"])
    b = s["baseline"]["map"]
    assert b["mean"] == pytest.approx(0.52) and b["sd"] == pytest.approx(0.02) and b["n"] == 3
    c = s["cleanup_8"]["map"]
    assert c["diff"] == pytest.approx(-0.11)
    assert c["diff_sd"] == pytest.approx(math.sqrt(0.02 ** 2 / 3 + 0.01 ** 2 / 3))
    assert c["significant"] and abs(c["diff"]) > SIGNIFICANCE * c["diff_sd"]
    r = s["raw_doppler"]["map"]
    assert r["diff"] == pytest.approx(0.0033333, abs=1e-6) and not r["significant"]
    assert math.isnan(b["diff"]) and not b["significant"]


def test_failed_runs_are_left_out_of_the_statistics_and_one_seed_has_no_spread():
    runs = [_run("baseline", 0, 0.5), _run("baseline", 1, 0.7, status="failed"), _run("no_cleanup", 0, 0.6)]
    s = summarize(runs, ["baseline", "no_cleanup"])
    assert s["baseline"]["map"]["n"] == 1 and s["baseline"]["map"]["mean"] == 0.5
    assert math.isnan(s["baseline"]["map"]["sd"])
    n = s["no_cleanup"]["map"]
    assert n["diff"] == pytest.approx(0.1) and math.isnan(n["diff_sd"]) and not n["significant"]


def test_write_report_writes_the_table_every_run_the_failures_and_plots(tmp_path):
    runs = [_run("baseline", s, 0.5 + 0.01 * s) for s in range(2)] + [_run("window_1.0", 0, 0.3)]
    runs.append({"status": "failed", "variant": "window_1.0", "seed": 1, "error": "DataError: boom"})
    runs.append({"status": "pending", "variant": "raw_doppler", "seed": 0, "error": "not finished"})
    write_report(tmp_path, {"command": "radarviz ablate --quick", "steps": 2, "seeds": 2}, runs,
                 ["baseline", "window_1.0", "raw_doppler"])
    doc = json.loads((tmp_path / "report.json").read_text())
    assert doc["format"] == "radarviz-ablation/1" and len(doc["runs"]) == 5
    assert doc["summary"]["window_1.0"]["map"]["n"] == 1
    assert doc["summary"]["baseline"]["map"]["diff"] is None  # NaN is written as null
    assert "accumulate 1.0 s" in doc["variants"]["window_1.0"]
    md = (tmp_path / "report.md").read_text()
    assert "| window_1.0 | 0.300 (-0.205)" in md and "window_1.0 seed 1: DataError: boom" in md
    assert "| raw_doppler | no run done |" in md and "raw_doppler seed 0: not finished" in md
    for png in ("metrics.png", "differences.png"):
        assert (tmp_path / png).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
