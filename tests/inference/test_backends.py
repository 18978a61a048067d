"""Every backend x precision against PyTorch fp32 eager on real frames; the interface's errors."""

import numpy as np
import pytest

import core.inference as inf
from core.errors import DataError
from core.export import correlation
from core.inference import InferenceSession, available, load_session
from tests.inference.conftest import reference

# (backend, precision) -> the largest max |error| / max |ref| per head allowed on these frames
LIMITS = {"fp32": 1e-4, "bf16": 5e-2}
SETTINGS = [("torch", "fp32"), ("torch", "bf16"), ("torch", "int8"), ("openvino", "fp32"), ("openvino", "bf16"),
            ("openvino", "int8"), ("onnxruntime", "fp32"), ("onnxruntime", "int8")]


@pytest.mark.parametrize("backend,precision", SETTINGS)
def test_session_matches_pytorch_fp32(backend, precision, model, frames):
    if backend == "openvino":
        pytest.importorskip("openvino")
        if precision == "int8":
            pytest.importorskip("nncf")
    calib, held = frames[:6], frames[6:10]
    s = load_session(model, backend=backend, precision=precision, calib=calib if precision == "int8" else None)
    assert isinstance(s, InferenceSession) and s.name == f"{backend} {precision}"
    for x in held:
        ref = reference(model, x)
        out, ms = s.infer(x)
        assert ms > 0
        for k in ref:
            assert out[k].dtype == np.float32 and out[k].shape == ref[k].shape, k
            if precision in LIMITS:
                rel = np.abs(out[k] - ref[k]).max() / np.abs(ref[k]).max()
                assert rel <= LIMITS[precision], (k, rel)
            else:  # int8: same picture, coarser values
                assert correlation(out[k], ref[k]) > 0.98, k
    # a batch of two gives the two frames' outputs
    two = s.run(np.concatenate(held[:2]))
    one = s.run(held[1])
    for k in two:
        assert np.allclose(two[k][1], one[k][0], atol=1e-3 * max(1.0, np.abs(one[k]).max())), k


def test_errors_name_what_is_wrong(model, frames, monkeypatch):
    with pytest.raises(DataError, match="backend 'tensorrt' is not one of"):
        load_session(model, backend="tensorrt")
    with pytest.raises(DataError, match="precision 'fp64' is not offered by backend 'torch'"):
        load_session(model, backend="torch", precision="fp64")
    with pytest.raises(DataError, match="int8 needs calibration frames"):
        load_session(model, backend="torch", precision="int8")
    with pytest.raises(DataError, match=r"calibration frame of shape \(64, 64\)"):
        load_session(model, backend="torch", precision="int8", calib=[np.zeros((64, 64), np.float32)])
    s = load_session(model)
    with pytest.raises(DataError, match=r"must be \(B,5,H,W\)"):
        s.run(frames[0][0])
    # an optional backend that is not installed says how to get it, and is not offered
    ov = inf.BACKENDS["openvino"]
    monkeypatch.setattr(type(ov), "available", lambda self: (False, "openvino is not installed (pip install radarviz[openvino])"))
    with pytest.raises(DataError, match=r"not available here: openvino is not installed \(pip install radarviz\[openvino\]\)"):
        load_session(model, backend="openvino")
    assert all(b != "openvino" for b, _ in available()) and inf.precision_names("openvino") == ()
    assert ("torch", "fp32") == available()[0]


def test_torch_int8_keeps_the_logit_convs_in_fp32(model, frames):
    import torch

    from core.inference.torch_backend import FP32_MODULES, quantize_int8

    q = quantize_int8(model, [torch.from_numpy(x) for x in frames[:4]])
    mods = dict(q.named_modules())
    for name in FP32_MODULES:
        assert type(mods[name]) is torch.nn.Conv2d, name
    assert any("quantized" in type(m).__module__ for m in mods.values())


@pytest.mark.parametrize("backend,precision", [("torch", "fp32"), ("torch", "int8"), ("openvino", "int8"),
                                               ("onnxruntime", "int8")])
def test_probabilities_in_the_graph(backend, precision, model, frames):
    if backend == "openvino":
        pytest.importorskip("openvino")
        pytest.importorskip("nncf")
    from core.inference.outputs import softmax

    s = load_session(model, backend=backend, precision=precision, calib=frames[:4], probs=True)
    out = s.run(frames[8])
    assert set(out) == {"cls", "reg", "occ", "prob", "p_occ"}
    assert out["prob"].shape == (1, 3, 16, 16) and out["p_occ"].shape == (1, 32, 32)
    # the probabilities of the session's own logits
    assert np.allclose(out["prob"], softmax(out["cls"], axis=1)[:, 1:], atol=1e-4)
    assert np.allclose(out["p_occ"], softmax(out["occ"], axis=1)[:, 1], atol=1e-4)
