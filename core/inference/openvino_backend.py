"""The OpenVINO backend (optional: ``pip install radarviz[openvino]``): the ONNX export of the
inference form, compiled for the CPU.

- fp32 / bf16: ``INFERENCE_PRECISION_HINT`` f32 / bf16 (AMX bf16 where the CPU has it; without the
  hint OpenVINO already picks bf16 on such CPUs, so fp32 has to be asked for).
- int8: NNCF post-training quantization (``nncf.quantize``: per-channel symmetric weights, activation
  ranges from the calibration frames, fast bias correction) of the same graph, on the same
  calibration frames as the PyTorch int8; what NNCF leaves unquantized runs in f32.

Latency hint, one inference request per session, static input shape (B,5,H,W) of the first call
(re-compiled when a call brings another shape). ``infer`` releases the GIL for the whole pass.
"""

from __future__ import annotations

import importlib.util
import os
import threading
from typing import Any

import numpy as np

from core.errors import DataError

# OpenVINO's converter and NNCF start a telemetry thread that sends usage events to the internet; the app
# never asked for that, and the thread outlives every session (nobody owns it). Opted out before import.
os.environ.setdefault("OPENVINO_TELEMETRY_OPTOUT", "1")
from core.inference import SessionBase
from core.inference.deploy import output_names
from core.inference.onnx_cache import onnx_file
from core.inference.signal_stack import own_signal_stack
from core.model.net import NVRadarNet

__all__ = ["OpenVINOBackend", "OpenVINOSession", "quantize_int8", "HINTS"]

HINTS = {"fp32": "f32", "bf16": "bf16", "int8": "f32"}


class OpenVINOSession(SessionBase):
    backend = "openvino"

    def __init__(self, ov_model: Any, precision: str, threads: int | None = None, probs: bool = False) -> None:
        import openvino as ov

        self.outputs = output_names(probs)
        self._core, self.ov_model, self.precision, self._threads = ov.Core(), ov_model, precision, threads
        self._shape: tuple[int, ...] | None = None
        self._lock = threading.Lock()

    def _compile(self, shape: tuple[int, ...]) -> None:
        m = self.ov_model.clone()
        m.reshape({m.inputs[0].any_name: list(shape)})
        cfg: dict[str, str | int] = {"INFERENCE_PRECISION_HINT": HINTS[self.precision], "PERFORMANCE_HINT": "LATENCY"}
        if self._threads:
            cfg["INFERENCE_NUM_THREADS"] = int(self._threads)
        compiled = self._core.compile_model(m, "CPU", cfg)
        self._compiled = compiled
        self._request = compiled.create_infer_request()
        self._outs = [compiled.output(k) for k in self.outputs]
        self._shape = shape

    def run(self, x: np.ndarray) -> dict[str, np.ndarray]:
        x = np.ascontiguousarray(x, np.float32)
        if x.ndim != 4:
            raise DataError(f"network input must be (B,5,H,W), got {x.shape}")
        with self._lock, own_signal_stack():  # the CPU plugin's own stack must not stay on this thread
            if self._shape != x.shape:
                self._compile(x.shape)
            res = self._request.infer({0: x})
            return {k: np.array(res[o], np.float32) for k, o in zip(self.outputs, self._outs)}


    def conv_precisions(self) -> dict[str, int]:
        """How many convolutions of the compiled model run at which precision, as OpenVINO's runtime
        model reports them ({"bf16": 22} or {"u8": 22}); empty before the first ``run`` (compiled on
        its shape). What the precision hint became on this CPU: bf16 on one without native bf16 may
        run emulated (bf16 convs on AVX-512) or as f32."""
        if self._shape is None:
            return {}
        out: dict[str, int] = {}
        for op in self._compiled.get_runtime_model().get_ordered_ops():
            info = op.get_rt_info()
            if "layerType" in info and info["layerType"].astype(str) == "Convolution" and "runtimePrecision" in info:
                p = info["runtimePrecision"].astype(str)
                out[p] = out.get(p, 0) + 1
        return out


class OpenVINOBackend:
    name = "openvino"

    def available(self) -> tuple[bool, str]:
        if importlib.util.find_spec("openvino") is None:
            return False, "openvino is not installed (pip install radarviz[openvino])"
        return True, ""

    def precisions(self) -> tuple[str, ...]:
        p = ("fp32", "bf16")
        return p + (("int8",) if importlib.util.find_spec("nncf") is not None else ())

    def load(self, model: NVRadarNet, precision: str, calib: list[np.ndarray] | None, threads: int | None,
             probs: bool = False) -> OpenVINOSession:
        import openvino as ov

        size = getattr(getattr(model, "cfg", None), "input_size", None)
        if calib:
            size = calib[0].shape[-1]
        if size is None:
            raise DataError("the OpenVINO backend needs the model's input size (model.cfg.input_size)")
        # the ONNX export once per weights digest, shared (the app's load and its timing thread at once)
        ov_model = ov.Core().read_model(str(onnx_file(model, int(size), probs=probs)))
        if precision == "int8":
            with own_signal_stack():  # NNCF's calibration runs the CPU plugin on this thread
                ov_model = quantize_int8(ov_model, calib or [])
        return OpenVINOSession(ov_model, precision, threads, probs)


def quantize_int8(ov_model: Any, calib: list[np.ndarray]) -> Any:
    """NNCF post-training INT8 quantization of an OpenVINO model (``openvino.Model``, untyped: Any) on (1,5,H,W) f32 calibration frames."""
    import logging

    import nncf

    if not calib:
        raise DataError("INT8 calibration needs at least one input frame")
    nncf_log = logging.getLogger("nncf")
    level = nncf_log.level
    nncf_log.setLevel(logging.ERROR)  # progress bars and notices: the caller reports what it built
    try:
        m = ov_model.clone()
        m.reshape({m.inputs[0].any_name: list(calib[0].shape)})
        return nncf.quantize(m, nncf.Dataset(list(calib)), subset_size=len(calib))
    finally:
        nncf_log.setLevel(level)
