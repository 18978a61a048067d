"""The bench rows say what a precision really ran as on this CPU (emulated, or the hint dropped)."""

import numpy as np
import pytest

from core.bench.model import precision_note
from core.inference.machine import CpuInfo

AMX = CpuInfo("AMX CPU", frozenset({"avx512f", "avx512_vnni", "avx512_bf16", "amx_bf16", "amx_int8"}))
AVX512 = CpuInfo("AVX-512 CPU", frozenset({"avx512f", "avx512bw"}))


class Fake:
    def __init__(self, backend, precision, convs=None, device="cpu"):
        self.backend, self.precision, self.device = backend, precision, device
        if convs is not None:
            self.conv_precisions = lambda: convs


def test_notes():
    assert precision_note(Fake("torch", "fp32"), AVX512) == ""
    assert precision_note(Fake("torch", "bf16"), AMX) == ""
    assert precision_note(Fake("torch", "bf16"), AVX512) == "emulated: no AVX512_BF16 / AMX"
    assert precision_note(Fake("torch", "bf16", device="cuda"), AVX512) == ""
    assert precision_note(Fake("torch", "int8"), AVX512) == "no VNNI / AMX: 16-bit pair sums"
    assert precision_note(Fake("openvino", "bf16", {"f32": 22}), AVX512) == "bf16 requested, ran f32"
    assert precision_note(Fake("openvino", "bf16", {"bf16": 22}), AVX512) == "emulated: no AVX512_BF16 / AMX"
    assert precision_note(Fake("openvino", "bf16", {"bf16": 20, "f32": 2}), AMX) == "20 of 22 convs bf16"
    assert precision_note(Fake("openvino", "int8", {"u8": 22}), AMX) == ""
    assert precision_note(Fake("openvino", "int8", {"u8": 21, "f32": 1}), AVX512) == \
        "21 of 22 convs u8; no VNNI / AMX: 16-bit pair sums"
    assert precision_note(Fake("openvino", "fp32", {"f32": 22}), AVX512) == ""


def test_openvino_reports_what_its_convolutions_run_at(model, frames):
    pytest.importorskip("openvino")
    from core.inference import load_session

    s = load_session(model, backend="openvino", precision="fp32")
    assert s.conv_precisions() == {}  # compiled on the first call's shape
    s.run(np.asarray(frames[0]))
    convs = s.conv_precisions()
    assert set(convs) == {"f32"} and convs["f32"] >= 10
