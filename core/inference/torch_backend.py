"""The PyTorch backend: the inference form of the network, TorchScript-frozen, at fp32 / bf16 / int8.

- fp32: :class:`core.inference.deploy.DeployNet`, channels-last, traced and frozen.
- bf16: the same with bf16 weights and activations (not autocast: autocast converts the fp32 weights
  to bf16 on every call and leaves them in the NCHW layout oneDNN has to reorder).
- int8: torch.ao FX static post-training quantization of the inference form (every conv but the
  three that write logits, :data:`FP32_MODULES`), per-channel weights, histogram observers on the
  activations calibrated on real frames, oneDNN kernels (AMX / VNNI where the CPU has them).
- CUDA (when a device is there): fp16 / bf16, channels-last, a CUDA graph of the forward when
  capture works (launch overhead dominates at batch 1), else eager.

The frozen TorchScript module runs a forward pass as one native call: Python's GIL is released
once per pass instead of once per layer.
"""

from __future__ import annotations

import copy
import threading
import warnings
from typing import Callable

import numpy as np
import torch
from torch import nn

from core.errors import DataError
from core.inference import SessionBase
from core.inference.deploy import deploy_net, output_names
from core.model.net import NVRadarNet, to_channels_last

__all__ = ["TorchBackend", "TorchSession", "quantize_int8", "cuda_session", "CudaForward", "INT8_ENGINE", "CUDA_DTYPES"]

FP32_MODULES = ("cls_head", "reg_head", "occ_out")  # < 1 % of the FLOPs
CUDA_DTYPES = {"fp32": torch.float32, "fp16": torch.float16, "bf16": torch.bfloat16}
INT8_ENGINE = "onednn"  # oneDNN's int8 kernels use AMX / VNNI; the "x86" engine picks FBGEMM for most shapes


class _Cast(nn.Module):
    """x f32 -> (cls, reg, occ) f32 NCHW-contiguous around a module running in ``dtype`` / channels-last."""

    def __init__(self, inner: nn.Module, dtype: torch.dtype | None, channels_last: bool, probs: bool = False) -> None:
        super().__init__()
        self.inner, self.dtype, self.channels_last, self.probs = inner, dtype, channels_last, probs

    def forward(self, x: torch.Tensor) -> tuple[torch.Tensor, ...]:
        if self.dtype is not None:
            x = x.to(self.dtype)
        if self.channels_last:
            x = x.contiguous(memory_format=torch.channels_last)
        cls, reg, occ = self.inner(x)
        cls, reg, occ = cls.float().contiguous(), reg.float().contiguous(), occ.float().contiguous()
        if not self.probs:
            return cls, reg, occ
        return cls, reg, occ, torch.softmax(cls, dim=1)[:, 1:].contiguous(), torch.softmax(occ, dim=1)[:, 1].contiguous()


def _freeze(module: nn.Module, example: torch.Tensor) -> torch.jit.ScriptModule:
    with torch.inference_mode(False), torch.no_grad(), warnings.catch_warnings():
        warnings.simplefilter("ignore")
        traced = torch.jit.trace(module.eval(), example, check_trace=False)
        frozen = torch.jit.freeze(traced)
        for _ in range(2):  # the profiling executor specialises on the first calls
            frozen(example)
    return frozen


def quantize_int8(model: NVRadarNet, calib_inputs: list[torch.Tensor], engine: str = INT8_ENGINE) -> nn.Module:
    """torch.ao FX static INT8 post-training quantization of ``model``'s inference form, calibrated on
    ``calib_inputs`` (each (1,5,H,W) f32, real rasterised frames). Returns a module x -> (cls, reg, occ)
    float logits (not frozen). The input model is not modified."""
    from torch.ao.quantization import get_default_qconfig_mapping
    from torch.ao.quantization.quantize_fx import convert_fx, prepare_fx

    if not calib_inputs:
        raise DataError("INT8 calibration needs at least one input frame")
    torch.backends.quantized.engine = engine
    dep = deploy_net(model)
    qmap = get_default_qconfig_mapping(engine)
    for name in FP32_MODULES:  # the logits: an 8-bit output grid over their range is too coarse
        qmap = qmap.set_module_name(name, None)
    with torch.inference_mode(False), torch.no_grad(), warnings.catch_warnings():
        warnings.simplefilter("ignore")  # torch.ao deprecation notices; the API is what this torch offers
        prepared = prepare_fx(dep, qmap, (calib_inputs[0],))
        for x in calib_inputs:
            prepared(x)
        return convert_fx(prepared)


class TorchSession(SessionBase):
    backend = "torch"

    def __init__(self, fn: Callable[[torch.Tensor], tuple[torch.Tensor, ...]], precision: str, device: str = "cpu",
                 threads: int | None = None, probs: bool = False) -> None:
        self._fn, self.precision, self.device, self._threads = fn, precision, device, threads
        self.outputs = output_names(probs)

    @property
    def graphed(self) -> bool:
        """Whether the forward replays a captured CUDA graph (False on the CPU and for eager CUDA)."""
        return bool(getattr(self._fn, "captured", False))

    @property
    def runner(self) -> Callable[[torch.Tensor], tuple[torch.Tensor, ...]]:
        """What runs the forward: the frozen module, or on CUDA the :class:`CudaForward` (whose
        ``replay`` runs it on the resident input alone, for timing the device)."""
        return self._fn

    def run(self, x: np.ndarray) -> dict[str, np.ndarray]:
        xt = torch.from_numpy(np.ascontiguousarray(x, np.float32))
        if xt.ndim != 4:
            raise DataError(f"network input must be (B,5,H,W), got {tuple(xt.shape)}")
        if self._threads and torch.get_num_threads() != self._threads:
            torch.set_num_threads(self._threads)
        with torch.inference_mode():
            out = self._fn(xt)
        return {k: v.cpu().numpy() if self.device != "cpu" else v.numpy() for k, v in zip(self.outputs, out)}


class CudaForward:
    """``module`` on the GPU for one input shape: a CUDA graph of its forward (re-captured when the
    shape changes), or eager on the same static buffer when ``graph`` is False or capture fails."""

    def __init__(self, module: nn.Module, dtype: torch.dtype, graph: bool = True) -> None:
        self.module, self.dtype, self.use_graph = module, dtype, graph
        self._shape: tuple[int, ...] | None = None
        self._graph: torch.cuda.CUDAGraph | None = None
        self.captured = False  # True once a graph replays the forward (False: eager on the static buffer)
        self._lock = threading.Lock()

    def __call__(self, x: torch.Tensor) -> tuple[torch.Tensor, ...]:
        with self._lock:
            if self._shape != tuple(x.shape):
                self._capture(x)
            self._static_in.copy_(x.to(self._static_in.device, self.dtype))
            self.replay()
            torch.cuda.synchronize()
            return tuple(o.float() for o in self._static_out)

    def replay(self) -> None:
        """The forward on the input already on the device (no copies, no synchronisation): a graph
        replay, or the eager module. Call once through ``__call__`` first (that captures)."""
        if self._graph is not None:
            self._graph.replay()
        else:
            with torch.inference_mode():
                self._static_out = self.module(self._static_in)

    def _capture(self, x: torch.Tensor) -> None:
        dev = torch.device("cuda")
        self._static_in = x.to(dev, self.dtype).contiguous(memory_format=torch.channels_last)
        self._shape, self._graph = tuple(x.shape), None
        s = torch.cuda.Stream()
        s.wait_stream(torch.cuda.current_stream())
        with torch.cuda.stream(s):
            for _ in range(3):
                self._static_out = self.module(self._static_in)
        torch.cuda.current_stream().wait_stream(s)
        self.captured = False
        if not self.use_graph:
            return
        try:
            g = torch.cuda.CUDAGraph()
            with torch.cuda.graph(g):
                self._static_out = self.module(self._static_in)
            self._graph, self.captured = g, True
        except Exception:  # capture not possible on this setup: eager on the static buffer
            self._graph = None


def cuda_session(model: NVRadarNet, precision: str = "fp16", *, graph: bool = True, probs: bool = False,
                 tf32: bool = False) -> TorchSession:
    """``model``'s inference form on the current CUDA device at ``precision`` ("fp32", "fp16", "bf16"),
    channels-last, its forward a CUDA graph when ``graph`` and capture works (the session's
    ``graphed`` says which), else eager. fp32 runs true fp32 convolutions unless ``tf32`` (TensorFloat-32,
    10-bit mantissa inputs): cuDNN's TF32 switch is process-wide, so it is set here for the process.
    Inputs and outputs are host float32 arrays, as on every backend. DataError without a CUDA device."""
    if not torch.cuda.is_available():
        raise DataError("no CUDA device: torch.cuda.is_available() is False")
    if precision not in CUDA_DTYPES:
        raise DataError(f"CUDA precision {precision!r} is not one of {list(CUDA_DTYPES)}")
    dtype = CUDA_DTYPES[precision]
    if precision == "fp32":
        torch.backends.cudnn.allow_tf32 = tf32
        torch.backends.cuda.matmul.allow_tf32 = tf32
    gpu_net = to_channels_last(copy.deepcopy(deploy_net(model)).to("cuda", dtype=dtype)).eval()
    runner = CudaForward(_Cast(gpu_net, None, False, probs), dtype, graph=graph)
    return TorchSession(runner, precision, device="cuda", probs=probs)


class TorchBackend:
    name = "torch"

    def available(self) -> tuple[bool, str]:
        return True, ""

    def precisions(self) -> tuple[str, ...]:
        return ("fp32", "bf16", "int8") + (("fp16",) if torch.cuda.is_available() else ())

    def load(self, model: NVRadarNet, precision: str, calib: list[np.ndarray] | None, threads: int | None,
             probs: bool = False) -> TorchSession:
        if threads:
            torch.set_num_threads(threads)
        if precision == "fp16" or (precision == "bf16" and torch.cuda.is_available()):
            return cuda_session(model, precision, probs=probs)
        dep = deploy_net(model)
        c = getattr(getattr(model, "cfg", None), "in_channels", 5)
        size = getattr(getattr(model, "cfg", None), "input_size", 800)
        if calib:
            example = torch.from_numpy(calib[0])
        else:
            example = torch.zeros(1, c, size, size)
        if precision == "fp32":
            m = _Cast(to_channels_last(dep), None, True, probs)
        elif precision == "bf16":
            m = _Cast(to_channels_last(dep.to(torch.bfloat16)), torch.bfloat16, True, probs)
        elif precision == "int8":
            m = _Cast(quantize_int8(model, [torch.from_numpy(a) for a in calib or []]), None, False, probs)
        else:
            raise DataError(f"precision {precision!r} is not one of {list(self.precisions())}")
        return TorchSession(_freeze(m, example), precision, threads=threads, probs=probs)
