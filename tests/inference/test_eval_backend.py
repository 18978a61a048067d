"""radarviz eval --backend: one run per backend x precision, the parity table, the parity record."""

import json

import pytest

import core.evaluate as ev
from core.model import save_checkpoint
from core.sources.synthetic.tiny import tiny_sequence
from radarviz.cli import main as cli
from tests.inference.conftest import CFG


@pytest.fixture
def ckpt(tmp_path, model):
    p = tmp_path / "tiny.pt"
    save_checkpoint(p, model, CFG)
    return p


@pytest.fixture
def drive(monkeypatch):
    seq = tiny_sequence(2.0, seed=9, radar_points=120)
    monkeypatch.setattr(ev, "open_data", lambda spec: (seq, spec))
    return seq


@pytest.mark.slow  # several sessions on the shared 2-core machine
def test_backends_side_by_side_with_parity(tmp_path, ckpt, drive, capsys):
    out, rec = tmp_path / "rep", tmp_path / "tiny.parity.json"
    rc = cli(["eval", "--checkpoint", str(ckpt), "--data", "fake", "--out", str(out), "--frames", "6", "--every", "2",
              "--backend", "torch,onnxruntime", "--precision", "fp32,int8", "--calib-frames", "3",
              "--parity-out", str(rec)])
    text = capsys.readouterr().out
    assert rc == 0, text
    runs = json.loads((out / "report.json").read_text())["runs"]
    assert [(r["backend"], r["precision"]) for r in runs] == [("torch", "fp32"), ("torch", "int8"),
                                                             ("onnxruntime", "fp32"), ("onnxruntime", "int8")]
    assert runs[0]["name"] == "tiny 64x64 torch fp32"
    assert runs[0]["parity"]["heads"]["occ"]["rel"] < 1e-4 and runs[2]["parity"]["heads"]["cls"]["rel"] < 1e-4
    assert runs[1]["parity"]["heads"]["cls"]["rel"] > 0  # int8 differs, and says by how much
    assert all(r["latency_ms"] > 0 for r in runs)
    assert "outside the evaluated ones" in runs[1]["calibration"]  # calibration frames are not evaluated
    assert "parity against PyTorch fp32" in text and "dAP" in text
    data = json.loads(rec.read_text())
    assert data["format"] == "radarviz-parity/1" and len(data["entries"]) == 4
    assert data["entries"][0]["passes"] and data["entries"][2]["passes"]  # fp32 on ONNX Runtime is the same


def test_bad_backend_is_one_line_and_exit_2(tmp_path, ckpt, drive, capsys, monkeypatch):
    assert cli(["eval", "--checkpoint", str(ckpt), "--data", "fake", "--out", str(tmp_path / "r"),
                "--backend", "tensorrt"]) == 2
    assert "--backend 'tensorrt' is not one of" in capsys.readouterr().err
    assert cli(["eval", "--checkpoint", str(ckpt), "--data", "fake", "--out", str(tmp_path / "r"),
                "--backend", "onnxruntime", "--precision", "bf16"]) == 2
    assert "does not offer ['bf16']" in capsys.readouterr().err
    import core.inference as inf

    ov = inf.BACKENDS["openvino"]
    monkeypatch.setattr(type(ov), "available", lambda self: (False, "openvino is not installed"))
    assert cli(["eval", "--checkpoint", str(ckpt), "--data", "fake", "--out", str(tmp_path / "r"),
                "--backend", "openvino"]) == 2
    assert "openvino is not installed" in capsys.readouterr().err
    assert not (tmp_path / "r").exists()
