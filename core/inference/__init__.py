"""One inference interface for the app, ``radarviz eval``, ``radarviz export`` and every benchmark.

    session = load_session(model, backend="openvino", precision="int8", calib=frames)
    out, ms = session.infer(x)          # x (B,5,H,W) f32 -> {"cls", "reg", "occ"} f32 logits, latency

A backend (:class:`Backend`, registered in :data:`BACKENDS`) turns an eval-mode
:class:`core.model.NVRadarNet` into an :class:`InferenceSession` at one precision. Both backends run
the inference form of the network (:mod:`core.inference.deploy`: batch norm folded, heads as dense
convs + pixel shuffle), each as *one* native call per forward pass, so a forward pass releases
Python's GIL once and other Python threads (the app's drawing) cannot stall it between layers.

- ``torch`` (always there): fp32 and bf16 (weights in bf16, channels-last), TorchScript-frozen;
  int8 by torch.ao FX static post-training quantization of every conv (oneDNN kernels); on a CUDA
  device fp16 / bf16 with a CUDA graph of the forward.
- ``openvino`` (``pip install radarviz[openvino]``): the ONNX export of the inference form, compiled
  by OpenVINO for the CPU at fp32 or bf16 (``INFERENCE_PRECISION_HINT``), int8 by NNCF post-training
  quantization on the same calibration frames.

- ``onnxruntime``: the same ONNX file on ONNX Runtime, fp32 and int8 (QDQ static quantization; the
  QDQ file is what TensorRT takes for explicit int8).

Precisions: "fp32", "bf16", "int8" (CPU), "fp16" / "bf16" (CUDA). Calibration frames are real
rasterised inputs (5,H,W) or (1,5,H,W) f32; int8 refuses to build without them.
"""

from __future__ import annotations

import time
from typing import Protocol, runtime_checkable
from typing import Sequence as Seq

import numpy as np

from core.errors import DataError
from core.inference.deploy import OUTPUTS, DeployNet, deploy_net, write_onnx
from core.model.net import NVRadarNet

__all__ = ["InferenceSession", "Backend", "BACKENDS", "load_session", "available", "backend_names", "checked_backends",
           "precision_names", "OUTPUTS", "DeployNet", "deploy_net", "write_onnx", "SessionBase", "as_calibration"]


@runtime_checkable
class InferenceSession(Protocol):
    """A network loaded on one backend at one precision."""

    backend: str
    precision: str
    device: str

    @property
    def name(self) -> str: ...

    def run(self, x: np.ndarray) -> dict[str, np.ndarray]:
        """x (B,5,H,W) f32 -> {"cls" (B,4,H/4,W/4), "reg" (B,6,H/4,W/4), "occ" (B,2,H/2,W/2)} f32 logits
        (and "prob", "p_occ" when loaded with probs=True)."""
        ...

    def infer(self, x: np.ndarray) -> tuple[dict[str, np.ndarray], float]:
        """run(x) and its wall-clock latency in ms."""
        ...


class SessionBase:
    """What every session shares: its name and ``infer`` (run + latency)."""

    backend = ""
    precision = ""
    device = "cpu"

    @property
    def name(self) -> str:
        return f"{self.backend} {self.precision}" + ("" if self.device == "cpu" else f" ({self.device})")

    def run(self, x: np.ndarray) -> dict[str, np.ndarray]:  # pragma: no cover - every backend defines it
        raise NotImplementedError

    def infer(self, x: np.ndarray) -> tuple[dict[str, np.ndarray], float]:
        t0 = time.perf_counter()
        out = self.run(x)
        return out, (time.perf_counter() - t0) * 1e3

    def __repr__(self) -> str:
        return f"<{type(self).__name__} {self.name}>"


class Backend(Protocol):
    """Builds sessions. ``available()`` says whether it can run here (and why not)."""

    name: str

    def available(self) -> tuple[bool, str]: ...

    def precisions(self) -> tuple[str, ...]: ...

    def load(self, model: NVRadarNet, precision: str, calib: list[np.ndarray] | None, threads: int | None,
             probs: bool = False) -> InferenceSession: ...


def as_calibration(frames: Seq[np.ndarray] | None) -> list[np.ndarray]:
    """Calibration frames as (1,5,H,W) contiguous f32 arrays (accepts (5,H,W), (1,5,H,W) or tensors)."""
    out: list[np.ndarray] = []
    for f in frames or []:
        a = np.asarray(f.detach().cpu().numpy() if hasattr(f, "detach") else f, np.float32)
        if a.ndim == 3:
            a = a[None]
        if a.ndim != 4:
            raise DataError(f"calibration frame of shape {a.shape}: expected (5,H,W) or (1,5,H,W)")
        out.extend(np.ascontiguousarray(a[i:i + 1]) for i in range(a.shape[0]))
    return out


def _registry() -> dict[str, Backend]:
    from core.inference.onnxruntime_backend import OnnxRuntimeBackend
    from core.inference.openvino_backend import OpenVINOBackend
    from core.inference.torch_backend import TorchBackend

    return {"torch": TorchBackend(), "openvino": OpenVINOBackend(), "onnxruntime": OnnxRuntimeBackend()}


BACKENDS: dict[str, Backend] = _registry()


def backend_names() -> list[str]:
    return list(BACKENDS)


def precision_names(backend: str) -> tuple[str, ...]:
    """The precisions ``backend`` offers on this machine (empty when it is not available)."""
    b = BACKENDS.get(backend)
    return b.precisions() if b is not None and b.available()[0] else ()


def checked_backends(text: str) -> list[str]:
    """The backend names of a comma-separated ``--backend`` value, each known and available here;
    DataError naming the first that is not."""
    names = [x.strip().lower() for x in str(text).split(",") if x.strip()]
    for n in names:
        if n not in BACKENDS:
            raise DataError(f"--backend {n!r} is not one of {list(BACKENDS)}")
        ok, why = BACKENDS[n].available()
        if not ok:
            raise DataError(f"--backend {n}: {why}")
    return names


def available() -> list[tuple[str, str]]:
    """Every (backend, precision) this machine can run, torch fp32 first."""
    return [(name, p) for name, b in BACKENDS.items() if b.available()[0] for p in b.precisions()]


def load_session(model: NVRadarNet, *, backend: str = "torch", precision: str = "fp32",
                 calib: Seq[np.ndarray] | None = None, threads: int | None = None,
                 probs: bool = False) -> InferenceSession:
    """``model`` (an eval-mode NVRadarNet) on ``backend`` at ``precision``.

    calib: real input frames for int8 calibration; threads: intra-op threads (None: the backend's
    default); probs: the outputs also hold "prob" (B,C,H/4,W/4) and "p_occ" (B,H/2,W/2), computed
    inside the same native call (:class:`core.inference.deploy.WithProbs`). Unknown or unavailable backend / precision, or
    int8 without calibration frames -> DataError saying which.
    """
    b = BACKENDS.get(backend)
    if b is None:
        raise DataError(f"backend {backend!r} is not one of {backend_names()}")
    ok, why = b.available()
    if not ok:
        raise DataError(f"backend {backend!r} is not available here: {why}")
    if precision not in b.precisions():
        raise DataError(f"precision {precision!r} is not offered by backend {backend!r} here "
                        f"(one of {list(b.precisions())})")
    cal = as_calibration(calib)
    if precision == "int8" and not cal:
        raise DataError("int8 needs calibration frames (none were given)")
    return b.load(model, precision, cal, threads, probs)
