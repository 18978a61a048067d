"""The ONNX export once per weights digest, shared: two loads at once (the app's own and its timing
thread's) both work and export once; another size or other weights get their own file; the backends
read the shared file."""

from __future__ import annotations

import threading

import numpy as np
import pytest

import core.inference.onnx_cache as oc
from core.inference import load_session
from tests.core.inference.conftest import reference


@pytest.fixture
def exports(monkeypatch, tmp_path):
    monkeypatch.setenv("RADARVIZ_CACHE_DIR", str(tmp_path / "cache"))
    calls = []
    real = oc.write_onnx

    def counted(*a, **kw):
        calls.append(a[2])
        return real(*a, **kw)

    monkeypatch.setattr(oc, "write_onnx", counted)
    return calls


def test_concurrent_loads_export_once_and_both_run(model, frames, exports, tmp_path):
    pytest.importorskip("openvino")
    out, errors = {}, []

    def load(name: str, backend: str) -> None:
        try:
            out[name] = load_session(model, backend=backend, precision="fp32")
        except Exception as e:  # noqa: BLE001 - the test reports it
            errors.append(f"{name}: {type(e).__name__}: {e}")

    threads = [threading.Thread(target=load, args=(f"ov{k}", "openvino")) for k in range(3)]
    threads.append(threading.Thread(target=load, args=("ort", "onnxruntime")))
    for t in threads:
        t.start()
    for t in threads:
        t.join(120)
    assert errors == [] and len(out) == 4
    assert exports == [64]  # one export for four loads
    assert len(list((tmp_path / "cache" / "onnx").glob("*.onnx"))) == 1
    ref = reference(model, frames[0])
    for s in out.values():
        np.testing.assert_allclose(s.run(frames[0])["occ"], ref["occ"], atol=1e-3)


def test_other_weights_or_outputs_get_their_own_file(model, exports, tmp_path):
    import copy

    import torch

    a = oc.onnx_file(model, 64)
    assert oc.onnx_file(model, 64) == a and exports == [64]
    b = oc.onnx_file(model, 64, probs=True)
    other = copy.deepcopy(model)
    with torch.no_grad():
        other.cls_head.bias.add_(1.0)
    c = oc.onnx_file(other, 64)
    assert len({a, b, c}) == 3 and exports == [64, 64, 64]
    assert not list((tmp_path / "cache" / "onnx").glob(".*"))  # no temp folder left behind


def test_write_onnx_exports_one_at_a_time(model, tmp_path):
    """Without the cache too: torch's exporter is not re-entrant, write_onnx takes EXPORT_LOCK."""
    from core.inference.deploy import write_onnx

    errors = []

    def run(k: int) -> None:
        try:
            write_onnx(model, tmp_path / f"m{k}.onnx", 64)
        except Exception as e:  # noqa: BLE001
            errors.append(repr(e))

    ts = [threading.Thread(target=run, args=(k,)) for k in range(3)]
    for t in ts:
        t.start()
    for t in ts:
        t.join(120)
    assert errors == [] and all((tmp_path / f"m{k}.onnx").stat().st_size > 0 for k in range(3))
