"""The app's ModelRunner on inference settings, and its default setting from a parity record."""

import numpy as np
import pytest

from core.errors import DataError
from core.inference.choice import write_record
from core.model import save_checkpoint
from radarviz.inference import ModelRunner, available_precisions, default_setting, parse_setting
from tests.core.inference.conftest import CFG


@pytest.fixture
def ckpt(tmp_path, model):
    p = tmp_path / "tiny.pt"
    save_checkpoint(p, model, CFG)
    return p


def test_parse_setting():
    assert parse_setting("openvino int8") == ("openvino", "int8")
    assert parse_setting("INT8") == ("torch", "int8") and parse_setting("fp32") == ("torch", "fp32")
    with pytest.raises(DataError, match="is not 'BACKEND PRECISION'"):
        parse_setting("a b c")
    offered = available_precisions()
    assert offered[0] == "torch fp32" and not any(s.startswith("onnxruntime") for s in offered)


def test_runner_outputs_on_each_setting(ckpt, frames):
    ref = None
    for setting in ("torch fp32", "onnxruntime fp32", "torch int8"):
        r = ModelRunner(ckpt, CFG.grid, setting, calib=lambda: [f[0] for f in frames[:4]])
        res = r.run(frames[8][0])
        assert res.setting == setting and res.latency_ms > 0 and res.decode_ms >= 0
        assert res.heat.shape == (16, 16) and res.p_occ.shape == (32, 32) and res.heat_cls.dtype == np.uint8
        assert len(res.candidates) == 0 or res.candidates.score.min() >= 0.05
        if ref is None:
            ref = res
        elif setting.endswith("fp32"):
            assert np.allclose(res.p_occ, ref.p_occ, atol=1e-5) and np.allclose(res.heat, ref.heat, atol=1e-5)


def test_runner_errors(ckpt, frames):
    with pytest.raises(DataError, match="int8 needs calibration frames"):
        ModelRunner(ckpt, CFG.grid, "torch int8", calib=lambda: [])
    with pytest.raises(DataError, match="does not match the session grid"):
        ModelRunner(ckpt, CFG.grid.scaled(2), "torch fp32")
    with pytest.raises(DataError, match="tiny.pt: backend 'tpu' is not one of"):
        ModelRunner(ckpt, CFG.grid, "tpu fp32")


def test_default_setting_is_the_fastest_passing_one_timed_here(ckpt, tmp_path, monkeypatch):
    import core.inference.choice as choice
    import core.inference.machine as machine

    monkeypatch.setenv("RADARVIZ_CACHE_DIR", str(tmp_path / "cache"))
    fake_ms = {("torch", "fp32"): 50.0, ("torch", "int8"): 20.0, ("onnxruntime", "int8"): 5.0}
    timed = []

    def fake_measure(checkpoint):
        def timer(b, p):
            timed.append((b, p))
            return fake_ms[(b, p)]
        return timer

    monkeypatch.setattr(machine, "measure_forward", fake_measure)
    vnni = machine.CpuInfo("AMX CPU", frozenset({"avx512f", "avx512_vnni", "amx_int8", "amx_bf16"}))
    monkeypatch.setattr(choice, "cpu_info", lambda: vnni)
    assert default_setting(ckpt) == ("torch fp32", "no parity record for this checkpoint")
    ref = {"backend": "torch", "precision": "fp32", "latency_ms": 50.0, "vehicle_ap": 0.5, "vehicle_f": 0.6,
           "freespace_iou": 0.7}
    fast = dict(ref, backend="onnxruntime", precision="int8", latency_ms=5.0, vehicle_ap=0.3)  # fails parity
    ok = dict(ref, backend="torch", precision="int8", latency_ms=20.0, vehicle_ap=0.505)
    write_record(ckpt.with_name("tiny.parity.json"), str(ckpt), [ref, fast, ok])
    setting, why = default_setting(ckpt)
    assert setting == "torch int8" and "fastest of 2 passing settings timed on this CPU" in why
    assert sorted(timed) == [("torch", "fp32"), ("torch", "int8")]  # the failing one is never timed
    assert default_setting(ckpt)[0] == "torch int8" and len(timed) == 2  # the second start reads the cache
    no_vnni = machine.CpuInfo("AVX-512 CPU", frozenset({"avx512f", "avx512bw"}))
    monkeypatch.setattr(choice, "cpu_info", lambda: no_vnni)
    setting, why = default_setting(ckpt)
    assert setting == "torch fp32" and "listed, not chosen: torch int8 (no VNNI" in why
    ckpt.with_name("tiny.parity.json").write_text("garbage")
    setting, why = default_setting(ckpt)
    assert setting == "torch fp32" and "unreadable" in why
