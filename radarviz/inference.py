"""Running the network for the app: checkpoint loading with a grid check, fp32 / bf16 / INT8.

The heavy outputs (logits) are reduced right away to what the app shows and what decoding
needs: the class heat map, the occupancy probability map and the candidate boxes above a low
score floor (per-class thresholds then only filter candidates, see radarviz.pipeline).
"""

from __future__ import annotations

import importlib
import threading
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

import numpy as np

from core.config import Config, Grid
from core.errors import DataError
from core.types import Boxes

__all__ = ["ModelRunner", "NetResult", "available_precisions", "SCORE_FLOOR", "MAX_CANDIDATES"]

SCORE_FLOOR = 0.05  # candidates are decoded once at this class probability; sliders start here
MAX_CANDIDATES = 4000  # an untrained network can pass the floor everywhere; keep the best


@dataclass(frozen=True)
class NetResult:
    """What one forward pass leaves behind.

    heat (H/4,W/4) f32: highest foreground class probability per pixel; heat_cls (H/4,W/4) u8: its
    class (0 vehicle, 1 pedestrian, 2 cyclist); p_occ (H/2,W/2) f32: occupied probability;
    candidates: decoded boxes (rig frame) with score >= SCORE_FLOOR; latency_ms: the forward pass.
    """

    heat: np.ndarray
    heat_cls: np.ndarray
    p_occ: np.ndarray
    candidates: Boxes
    latency_ms: float
    decode_ms: float


def available_precisions() -> list[str]:
    out = ["fp32", "bf16"]
    try:
        if hasattr(importlib.import_module("core.export"), "quantize_int8"):
            out.append("INT8")
    except ImportError:
        pass
    return out


class ModelRunner:
    """A loaded checkpoint at one precision. ``run`` is thread safe (one forward at a time)."""

    def __init__(self, path: str | Path, grid: Grid, precision: str = "fp32",
                 calib: Callable[[], list[np.ndarray]] | None = None) -> None:
        """calib: returns a few real input rasters (5,H,W) for INT8 calibration."""
        import torch

        try:
            from core.model import decode, load_checkpoint
        except ImportError as e:
            raise DataError(f"the model code (core.model) is not available: {e}", path=path) from e
        self.path, self.grid, self.precision = Path(path), grid, precision
        self._decode = decode
        model, cfg = load_checkpoint(path)
        ccfg: Config = cfg
        if ccfg.grid != grid or ccfg.model.input_size != grid.size_px:
            raise DataError(
                f"checkpoint grid {ccfg.grid.size_px} px / +-{ccfg.grid.extent_m:g} m (input_size "
                f"{ccfg.model.input_size}) does not match the session grid {grid.size_px} px / "
                f"+-{grid.extent_m:g} m; inference switched off", path=path)
        self.config = ccfg
        model.eval()
        if precision == "INT8":
            try:
                quantize = importlib.import_module("core.export").quantize_int8
                frames = calib() if calib is not None else []
                if not frames:
                    frames = [np.zeros((5, grid.size_px, grid.size_px), np.float32)]
                model = quantize(model, [torch.from_numpy(np.ascontiguousarray(f))[None] for f in frames])
            except (ImportError, AttributeError) as e:
                raise DataError(f"INT8 is not available here: {e}", path=path) from e
        self.model = model
        self._lock = threading.Lock()
        self._torch = torch

    def run(self, features: np.ndarray) -> NetResult:
        """features (5,H,W) f32 -> NetResult."""
        torch = self._torch
        x = torch.from_numpy(np.ascontiguousarray(features, np.float32))[None]  # (1,5,H,W)
        with self._lock, torch.inference_mode():
            t0 = time.perf_counter()
            if self.precision == "bf16":
                with torch.autocast("cpu", dtype=torch.bfloat16):
                    out = self.model(x)
            else:
                out = self.model(x)
            out = {k: v.float() for k, v in out.items()}
            t1 = time.perf_counter()
            prob = torch.softmax(out["cls"][0], 0)  # (4,H/4,W/4)
            heat, heat_cls = prob[1:].max(0)
            p_occ = torch.softmax(out["occ"][0], 0)[1]  # (H/2,W/2)
            boxes = self._decode(out, self.grid, thresholds=(SCORE_FLOOR,) * 3, max_boxes=MAX_CANDIDATES)[0]
            if len(boxes) > MAX_CANDIDATES:
                boxes = boxes.select(np.argsort(-boxes.score, kind="stable")[:MAX_CANDIDATES])
            t2 = time.perf_counter()
        return NetResult(heat=heat.numpy().astype(np.float32), heat_cls=heat_cls.numpy().astype(np.uint8),
                         p_occ=p_occ.numpy().astype(np.float32), candidates=boxes,
                         latency_ms=(t1 - t0) * 1e3, decode_ms=(t2 - t1) * 1e3)
