"""The ONNX Runtime backend: the ONNX export of the inference form on ONNX Runtime's CPU provider.

- fp32: the graph as exported.
- int8: ONNX Runtime static quantization (QDQ format, per-channel int8 weights, int8 activations
  calibrated on the calibration frames; the three convs that write logits stay fp32). A QDQ graph
  is also what TensorRT takes for explicit int8 (see docs/evaluation.md).
"""

from __future__ import annotations

import tempfile
import threading
from pathlib import Path
from typing import Any
from typing import Sequence as Seq

import numpy as np

from core.errors import DataError
from core.inference import SessionBase
from core.inference.deploy import output_names
from core.inference.onnx_cache import onnx_file
from core.model.net import NVRadarNet

__all__ = ["OnnxRuntimeBackend", "OnnxRuntimeSession", "quantize_qdq", "ort_session"]

LOGIT_CONVS = ("/cls_head/Conv", "/reg_head/Conv", "/occ_out/Conv")  # node names in write_onnx's graph


def ort_session(path: str | Path, threads: int | None = None) -> Any:
    """An ONNX Runtime CPU InferenceSession of the file (quiet logging)."""
    import onnxruntime as ort

    so = ort.SessionOptions()
    so.log_severity_level = 3
    if threads:
        so.intra_op_num_threads = int(threads)
    return ort.InferenceSession(str(path), so, providers=["CPUExecutionProvider"])


def quantize_qdq(fp32_path: str | Path, out_path: str | Path, calib: Seq[np.ndarray],
                 exclude: Seq[str] = LOGIT_CONVS) -> Path:
    """ONNX Runtime static INT8 quantization (QDQ, per-channel weights) calibrated on (1,5,H,W) frames;
    nodes named in ``exclude`` (those present) stay fp32."""
    import onnx
    from onnxruntime.quantization import CalibrationDataReader, QuantFormat, QuantType, quantize_static

    if not calib:
        raise DataError("INT8 calibration needs at least one input frame")

    class Reader(CalibrationDataReader):
        def __init__(self) -> None:
            self._it = iter([{"x": np.ascontiguousarray(x, np.float32)} for x in calib])

        def get_next(self) -> dict[str, np.ndarray] | None:
            return next(self._it, None)

    nodes = onnx.load(str(fp32_path)).graph.node
    skip = [n.name for n in nodes if any(n.name == e or n.name.startswith(e + "_") for e in exclude)
            or n.op_type in ("Softmax", "Gather", "Slice")]  # probabilities stay fp32
    quantize_static(str(fp32_path), str(out_path), Reader(), quant_format=QuantFormat.QDQ, per_channel=True,
                    activation_type=QuantType.QInt8, weight_type=QuantType.QInt8, nodes_to_exclude=skip)
    return Path(out_path)


class OnnxRuntimeSession(SessionBase):
    backend = "onnxruntime"

    def __init__(self, onnx_bytes: bytes, precision: str, threads: int | None = None, probs: bool = False) -> None:
        self.precision, self.onnx_bytes, self.outputs = precision, onnx_bytes, output_names(probs)
        with tempfile.TemporaryDirectory(prefix="radarviz-ort-") as tmp:
            p = Path(tmp) / "model.onnx"
            p.write_bytes(onnx_bytes)
            self._sess = ort_session(p, threads)
        self._lock = threading.Lock()

    def run(self, x: np.ndarray) -> dict[str, np.ndarray]:
        x = np.ascontiguousarray(x, np.float32)
        if x.ndim != 4:
            raise DataError(f"network input must be (B,5,H,W), got {x.shape}")
        with self._lock:
            out = self._sess.run(list(self.outputs), {"x": x})
        return dict(zip(self.outputs, out))


class OnnxRuntimeBackend:
    name = "onnxruntime"

    def available(self) -> tuple[bool, str]:
        import importlib.util

        if importlib.util.find_spec("onnxruntime") is None:
            return False, "onnxruntime is not installed"
        return True, ""

    def precisions(self) -> tuple[str, ...]:
        return ("fp32", "int8")

    def load(self, model: NVRadarNet, precision: str, calib: list[np.ndarray] | None, threads: int | None,
             probs: bool = False) -> OnnxRuntimeSession:
        size = calib[0].shape[-1] if calib else getattr(getattr(model, "cfg", None), "input_size", None)
        if size is None:
            raise DataError("the ONNX Runtime backend needs the model's input size (model.cfg.input_size)")
        with tempfile.TemporaryDirectory(prefix="radarviz-ort-") as tmp:
            p = onnx_file(model, int(size), probs=probs)  # once per weights digest, shared
            if precision == "int8":
                p = quantize_qdq(p, Path(tmp) / "model_int8.onnx", calib or [])
            return OnnxRuntimeSession(p.read_bytes(), precision, threads, probs)
