"""The GPU check where there is no GPU: it says so and exits 0; its table reader reads what pytest wrote."""

from __future__ import annotations

import importlib.util
import json
import subprocess
import sys
from pathlib import Path

import pytest
import torch

from core.bench.gpu import no_cuda_reason
from core.errors import DataError

ROOT = Path(__file__).resolve().parents[3]
pytestmark = pytest.mark.skipif(torch.cuda.is_available(), reason="a CUDA device is here: make gpu-check runs")


def _check_module():
    spec = importlib.util.spec_from_file_location("gpu_check", ROOT / "tests" / "gpu" / "check.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def test_without_cuda_the_check_and_the_bench_exit_0_saying_why(tmp_path, capsys):
    assert no_cuda_reason() is not None
    assert _check_module().main(["--out", str(tmp_path / "o")]) == 0
    assert "no GPU here" in capsys.readouterr().out
    res = subprocess.run([sys.executable, "-m", "radarviz.cli", "bench", "gpu", "--json", str(tmp_path / "b.json")],
                         cwd=ROOT, capture_output=True, text=True, timeout=120)
    assert res.returncode == 0 and "nothing to measure" in res.stdout
    assert json.loads((tmp_path / "b.json").read_text())["skipped"] == no_cuda_reason()


def test_a_cuda_session_without_cuda_is_a_data_error():
    from core.config import ModelConfig
    from core.inference.torch_backend import cuda_session
    from core.model import NVRadarNet

    with pytest.raises(DataError, match="no CUDA device"):
        cuda_session(NVRadarNet(ModelConfig(width=0.25, input_size=256)), "fp16")


def test_the_table_reads_each_outcome_from_junit(tmp_path):
    (tmp_path / "test_x.py").write_text("import pytest\n\ndef test_ok():\n    pass\n\n"
                                        "def test_bad():\n    assert 1 == 2, 'one is not two'\n\n"
                                        "@pytest.mark.skip(reason='not here')\ndef test_skip():\n    pass\n")
    subprocess.run([sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider", str(tmp_path / "test_x.py"),
                    f"--junitxml={tmp_path / 'j.xml'}"], cwd=tmp_path, capture_output=True, timeout=120)
    rows = {r["test"].split("::")[1]: r for r in _check_module().test_rows(tmp_path / "j.xml")}
    assert {k: r["outcome"] for k, r in rows.items()} == {"test_ok": "passed", "test_bad": "FAILED",
                                                          "test_skip": "skipped"}
    assert "one is not two" in rows["test_bad"]["note"] and "not here" in rows["test_skip"]["note"]
