"""Running the network for the app: a checkpoint on one inference setting (backend + precision) of
:mod:`core.inference`, with a grid check, and the outputs reduced to what the app shows.

A *setting* is a label "BACKEND PRECISION" (``"openvino int8"``, ``"torch fp32"``); a bare precision
(``"fp32"``, ``"bf16"``, ``"INT8"``) means the PyTorch backend. :func:`default_setting` is the
checkpoint's one default on this machine (:func:`core.inference.choice.default_for`): the fastest
setting that passes parity (its ``<stem>.parity.json`` record) among those this CPU runs natively,
timed here with a margin, decided once and kept (or as the user picked); PyTorch fp32 without a record.

The session computes the class probabilities and p_occ inside its forward pass (``probs=True``), and
the rest is reduced right away in a few NumPy calls (:func:`core.inference.outputs.reduce`) to the
class heat map and the candidate boxes above a low score floor (per-class thresholds then only
filter candidates, see radarviz.pipeline). Why: the network stage runs on the prefetch thread while
the draw thread builds scene messages in Python; every torch op (and every large NumPy op) releases
and re-takes the GIL and so waits behind the drawing (up to the interpreter's 5 ms switch interval
each time), which made a dozen small post-processing ops cost tens of ms. The forward pass is one
native call on every backend for the same reason.
"""

from __future__ import annotations

import threading
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

import numpy as np

from core.config import Config, Grid
from core.errors import DataError
from core.types import Boxes

__all__ = ["ModelRunner", "NetResult", "available_precisions", "parse_setting", "default_setting", "keep_setting",
           "SCORE_FLOOR", "MAX_CANDIDATES"]

SCORE_FLOOR = 0.05  # candidates are decoded once at this class probability; sliders start here
MAX_CANDIDATES = 4000  # an untrained network can pass the floor everywhere; keep the best


@dataclass(frozen=True)
class NetResult:
    """What one forward pass leaves behind.

    heat (H/4,W/4) f32: highest foreground class probability per pixel; heat_cls (H/4,W/4) u8: its
    class (0 vehicle, 1 pedestrian, 2 cyclist); p_occ (H/2,W/2) f32: occupied probability;
    candidates: decoded boxes (rig frame) with score >= SCORE_FLOOR; latency_ms: the forward pass;
    decode_ms: the reduction (probabilities, occupancy, candidates); setting: "backend precision".
    """

    heat: np.ndarray
    heat_cls: np.ndarray
    p_occ: np.ndarray
    candidates: Boxes
    latency_ms: float
    decode_ms: float
    setting: str = "torch fp32"


def parse_setting(setting: str) -> tuple[str, str]:
    """"openvino int8" -> ("openvino", "int8"); a bare precision ("fp32", "INT8") -> torch."""
    parts = str(setting).split()
    if len(parts) == 1:
        return "torch", parts[0].lower()
    if len(parts) == 2:
        return parts[0].lower(), parts[1].lower()
    raise DataError(f"inference setting {setting!r} is not 'BACKEND PRECISION'")


def available_precisions() -> list[str]:
    """The settings the app offers here, as "backend precision" labels: PyTorch first, OpenVINO
    int8 (the fastest where it is installed) last."""
    from core.inference import available
    from core.inference.choice import DEFAULT_BACKENDS  # ONNX Runtime: an export / benchmark backend only

    return [f"{b} {p}" for b, p in available() if b in DEFAULT_BACKENDS and p in ("fp32", "bf16", "int8")]


def default_setting(checkpoint: str | Path | None, measure: bool = True) -> tuple[str, str]:
    """(setting label, why) for a checkpoint: its one default on this machine
    (:func:`core.inference.choice.default_for`, which review, sweep, export-demo and eval use too):
    kept once decided, from timings here with a margin, or as the user picked it.
    ``measure=False`` never times (the app's start): the kept decision, else the record's order."""
    from core.inference.choice import default_for

    if checkpoint is None:
        return "torch fp32", "no checkpoint"
    try:
        backend, precision, why = default_for(checkpoint, measure=measure)
    except (DataError, OSError) as e:
        return "torch fp32", f"parity record unreadable ({e})"
    return f"{backend} {precision}", why


def keep_setting(checkpoint: str | Path | None, setting: str) -> None:
    """The user picked ``setting`` for ``checkpoint`` in the app: it is the default from now on
    (:func:`core.inference.choice.keep_default`)."""
    from core.inference.choice import keep_default

    if checkpoint is None or not Path(checkpoint).is_file():
        return
    backend, precision = parse_setting(setting)
    try:
        keep_default(checkpoint, backend, precision)
    except OSError:
        pass


class ModelRunner:
    """A loaded checkpoint on one setting. ``run`` is thread safe (one forward at a time)."""

    def __init__(self, path: str | Path, grid: Grid, precision: str = "torch fp32",
                 calib: Callable[[], list[np.ndarray]] | None = None) -> None:
        """precision: a setting label (see :func:`parse_setting`); calib: returns a few real input
        rasters (5,H,W) for int8 calibration."""
        from core.inference import load_session
        from core.model import load_checkpoint

        self.path, self.grid = Path(path), grid
        self.backend, self.precision = parse_setting(precision)
        model, cfg = load_checkpoint(path)
        ccfg: Config = cfg
        if ccfg.grid != grid or ccfg.model.input_size != grid.size_px:
            raise DataError(
                f"checkpoint grid {ccfg.grid.size_px} px / +-{ccfg.grid.extent_m:g} m (input_size "
                f"{ccfg.model.input_size}) does not match the session grid {grid.size_px} px / "
                f"+-{grid.extent_m:g} m; inference switched off", path=path)
        self.config = ccfg
        model.eval()
        frames = None
        if self.precision == "int8":
            frames = calib() if calib is not None else []
            if not frames:
                raise DataError("int8 needs calibration frames from the session; none were available", path=path)
        try:
            self.session = load_session(model, backend=self.backend, precision=self.precision, calib=frames,
                                        probs=True)
        except DataError as e:
            raise DataError(str(e), path=path) from None
        self.setting = f"{self.backend} {self.precision}"
        self._lock = threading.Lock()

    def run(self, features: np.ndarray) -> NetResult:
        """features (5,H,W) f32 -> NetResult."""
        from core.inference.outputs import reduce

        x = np.ascontiguousarray(features, np.float32)[None]  # (1,5,H,W)
        with self._lock:
            out, fwd_ms = self.session.infer(x)
        t0 = time.perf_counter()
        red = reduce(out, self.grid, SCORE_FLOOR, MAX_CANDIDATES)
        dec_ms = (time.perf_counter() - t0) * 1e3
        return NetResult(heat=red.heat, heat_cls=red.heat_cls, p_occ=red.p_occ, candidates=red.candidates,
                         latency_ms=fwd_ms, decode_ms=dec_ms, setting=self.setting)
