"""ONNX export parity, INT8 quantization quality and the export command on tiny models and real frames."""

import json

import numpy as np
import onnx
import pytest
import torch

import core.runio as runio
from core.config import Config, Grid, ModelConfig
from core.errors import DataError
from core.export import _ort_session, check_onnx, correlation, export_onnx, onnx_int8, quantize_int8
from core.model import NVRadarNet, save_checkpoint
from core.sources.synthetic.tiny import tiny_sequence
from radarviz.cli import main as cli

CFG = Config(grid=Grid(size_px=64, extent_m=32.0), model=ModelConfig(width=0.25, input_size=64))


@pytest.fixture(scope="module")
def frames():
    seq = tiny_sequence(1.5, seed=7, radar_points=120)
    return [torch.from_numpy(f.x)[None] for f in runio.prepared_frames(seq, CFG, range(len(seq)))]


@pytest.fixture(scope="module")
def model():
    torch.manual_seed(0)
    m = NVRadarNet(CFG.model)
    for head in (m.cls_head, m.reg_head):  # give the heads some spread (fresh ones are near constant)
        torch.nn.init.normal_(head.weight, std=0.05)
    # batch-norm statistics of real inputs, as a trained model has
    m.train()
    with torch.no_grad():
        m(torch.from_numpy(np.stack([f.x for f in runio.prepared_frames(tiny_sequence(1.0, seed=8, radar_points=120), CFG, range(8))])))
    return m.eval()


def test_frames_are_real_inputs(frames):
    assert len(frames) >= 10
    assert all(0 < float((f > 0).float().mean()) < 0.5 for f in frames)  # sparse, non-empty rasters


def test_onnx_matches_pytorch_and_batch_is_dynamic(tmp_path, model, frames):
    p = export_onnx(model, tmp_path / "m.onnx", 64)
    m = onnx.load(str(p))
    assert max(o.version for o in m.opset_import if o.domain in ("", "ai.onnx")) >= 17
    assert [o.name for o in m.graph.output] == ["cls", "reg", "occ"]
    assert m.graph.input[0].type.tensor_type.shape.dim[0].dim_param == "batch"
    res = check_onnx(model, p, frames[:3])
    assert res["ok"], res
    assert max(res["max_rel_err"].values()) <= 1e-4
    # batch of 2 through ONNX Runtime
    x2 = torch.cat(frames[:2])
    got = _ort_session(p).run(["occ"], {"x": x2.numpy()})[0]
    with torch.no_grad():
        ref = model(x2)["occ"].numpy()
    assert got.shape == (2, 2, 32, 32)
    assert np.abs(got - ref).max() <= 1e-4 * np.abs(ref).max()


def test_int8_correlates_with_fp32(model, frames):
    calib, held = frames[:6], frames[6:]
    q = quantize_int8(model, calib)
    with torch.no_grad():
        for x in held[:4]:
            ref, out = model(x), q(x)
            for k in ("cls", "reg", "occ"):
                assert out[k].dtype == torch.float32 and out[k].shape == ref[k].shape
                assert correlation(out[k], ref[k]) > 0.99, k
    # the input model is untouched (still fp32 modules)
    assert isinstance(model.block6[0][0], torch.nn.Conv2d)


def test_onnxruntime_int8_correlates_with_fp32(tmp_path, model, frames):
    p = export_onnx(model, tmp_path / "m.onnx", 64)
    q = onnx_int8(p, tmp_path / "m8.onnx", frames[:6])
    sess = _ort_session(q)
    with torch.no_grad():
        ref = model(frames[8])
    got = dict(zip(("cls", "reg", "occ"), sess.run(None, {"x": frames[8].numpy()})))
    for k in got:
        assert correlation(got[k], ref[k]) > 0.99, k


def test_quantize_needs_calibration(model):
    with pytest.raises(DataError, match="at least one"):
        quantize_int8(model, [])


@pytest.fixture
def drive(monkeypatch):
    seq = tiny_sequence(1.5, seed=9, radar_points=120)
    monkeypatch.setattr(runio, "open_data", lambda spec: (seq, spec))  # export reads its data through core.runio
    return seq


@pytest.mark.slow  # ~20-60 s on the shared 2-core machine
def test_export_command_writes_folder(tmp_path, model, drive, capsys):
    ck = tmp_path / "tiny.pt"
    save_checkpoint(ck, model, CFG)
    out = tmp_path / "exp"
    rc = cli(["export", "--checkpoint", str(ck), "--out", str(out), "--calib-frames", "4", "--eval-frames", "4",
              "--repeats", "2", "--data", "fake"])
    text = capsys.readouterr().out
    assert rc == 0, text
    assert {"model.onnx", "model_int8.onnx", "export.json"} <= {p.name for p in out.iterdir()}
    rep = json.loads((out / "export.json").read_text())
    assert rep["onnx_parity"]["ok"]
    from core.inference import available

    want = {f"{b} {p}" for b, p in available() if p in ("fp32", "bf16", "int8")}
    assert set(rep["latency_ms"]) == want and set(rep["metrics"]) == want and set(rep["parity"]) == want
    assert rep["parity"]["torch fp32"]["heads"]["cls"]["rel"] < 1e-4  # the inference form is the same function
    assert rep["metrics"]["torch fp32"]["passes"]
    assert rep.get("int8_choice") in {k for k in want if k.endswith("int8")} | {None}
    if "openvino int8" in want:
        assert (out / "model_int8_openvino.xml").is_file()
    assert "vehicle AP" in text and "matmul" in text
    # refuses to overwrite, and a checkpoint that does not load writes nothing
    assert cli(["export", "--checkpoint", str(ck), "--out", str(out), "--data", "fake"]) == 2
    bad = tmp_path / "bad.pt"
    bad.write_bytes(b"\x00" * 10)
    out2 = tmp_path / "exp2"
    assert cli(["export", "--checkpoint", str(bad), "--out", str(out2)]) == 2
    err = capsys.readouterr().err
    assert "bad.pt" in err and not out2.exists()
    assert not [p for p in tmp_path.iterdir() if ".tmp-" in p.name]


@pytest.mark.slow  # the bundled 800x800 model on synthetic-world frames (~30 s)
def test_bundled_model_onnx_parity_and_int8_on_synthetic_frames(tmp_path):
    from core.model import bundled_checkpoint
    from core.sources.synthetic import make_sequence

    if not bundled_checkpoint().is_file():
        pytest.skip("no bundled checkpoint")
    model, cfg, _ = runio.load_model("bundled")
    seq = make_sequence("urban", seed=301, duration_s=1.5, rig="paper8")
    xs = [torch.from_numpy(f.x)[None] for f in runio.prepared_frames(seq, cfg, range(5, len(seq)))]
    assert len(xs) >= 6
    p = export_onnx(model, tmp_path / "m.onnx", cfg.grid.size_px)
    res = check_onnx(model, p, xs[-2:])
    assert res["ok"], res
    q = quantize_int8(model, xs[:4])
    with torch.no_grad():
        for x in xs[-2:]:
            ref, out = model(x), q(x)
            for k in ("cls", "reg", "occ"):
                assert correlation(out[k], ref[k]) > 0.99, k


@pytest.mark.slow  # two exports and a local Ray cluster (~40-70 s on the shared 2-core machine)
def test_export_on_ray_tasks_equals_the_local_export(tmp_path, model, drive, capsys):
    pytest.importorskip("ray")
    ck = tmp_path / "tiny.pt"
    save_checkpoint(ck, model, CFG)
    common = ["--checkpoint", str(ck), "--calib-frames", "4", "--eval-frames", "4", "--repeats", "2", "--data", "fake",
              "--backend", "onnxruntime", "--precision", "int8", "--threads", "1"]
    assert cli(["export", *common, "--out", str(tmp_path / "here")]) == 0
    assert cli(["export", *common, "--out", str(tmp_path / "ray"), "--ray", "local"]) == 0
    assert "2/2 settings measured on ray local" in capsys.readouterr().out
    here, ray = (json.loads((tmp_path / d / "export.json").read_text()) for d in ("here", "ray"))
    assert list(here["metrics"]) == list(ray["metrics"]) == ["torch fp32", "onnxruntime int8"]
    assert here["metrics"] == ray["metrics"] and here["parity"] == ray["parity"]  # the same calibrations
    assert here["cluster"] is None and ray["cluster"] == "local"
    assert (tmp_path / "here" / "model_int8.onnx").read_bytes() == (tmp_path / "ray" / "model_int8.onnx").read_bytes()
