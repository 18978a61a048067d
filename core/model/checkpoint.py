"""Checkpoints: weights and the config only, loaded with ``torch.load(weights_only=True)``.

File layout (a torch pickle of plain containers and tensors):
    {"format": "radarviz-nvradarnet-1", "config": core.config.to_dict(Config), "state_dict": {...},
     optional training state: "step": int, "optimizer": ..., "loss_state": ..., "scheduler": ...}
"""

from __future__ import annotations

import pickle
import zipfile
from pathlib import Path
from typing import Any

import torch

from core.config import Config, from_dict, to_dict
from core.errors import DataError
from core.model.net import NVRadarNet

__all__ = ["FORMAT", "save_checkpoint", "load_checkpoint", "read_checkpoint", "bundled_checkpoint"]

FORMAT = "radarviz-nvradarnet-1"
_ROOT = Path(__file__).resolve().parents[2]


def bundled_checkpoint() -> Path:
    """Path of the committed demo model (models/demo.pt)."""
    return _ROOT / "models" / "demo.pt"


def save_checkpoint(path: str | Path, model: torch.nn.Module, cfg: Config, **extra: Any) -> Path:
    """Write {format, config, state_dict, **extra} atomically (temp file, then rename).

    ``model`` may be wrapped (DistributedDataParallel / torch.compile); its inner module is saved.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    inner = getattr(model, "module", model)
    inner = getattr(inner, "_orig_mod", inner)
    state = {k: v.detach().cpu().contiguous() for k, v in inner.state_dict().items()}
    payload = {"format": FORMAT, "config": to_dict(cfg), "state_dict": state, **extra}
    tmp = path.with_name(path.name + ".tmp")
    torch.save(payload, tmp)
    tmp.replace(path)
    return path


def read_checkpoint(path: str | Path) -> dict[str, Any]:
    """The raw checkpoint dict, checked for format; DataError for anything that is not one."""
    path = Path(path)
    if not path.is_file():
        raise DataError("checkpoint file does not exist", path=path)
    try:
        data = torch.load(path, map_location="cpu", weights_only=True)
    except (RuntimeError, EOFError, pickle.UnpicklingError, zipfile.BadZipFile, OSError, ValueError,
            KeyError, AttributeError, TypeError) as e:
        first = str(e).strip().splitlines()[0] if str(e).strip() else type(e).__name__
        if path.stat().st_size == 0:
            raise DataError("not a checkpoint: the file is empty", path=path) from None
        raise DataError(f"not a radarviz checkpoint or truncated (torch could not read it: {first[:160]})",
                        path=path) from None
    if not isinstance(data, dict) or data.get("format") != FORMAT:
        got = data.get("format") if isinstance(data, dict) else type(data).__name__
        raise DataError(f"not a radarviz checkpoint (format {got!r}, expected {FORMAT!r})", path=path)
    for key in ("config", "state_dict"):
        if not isinstance(data.get(key), dict):
            raise DataError(f"checkpoint has no '{key}' table", path=path)
    return data


def load_checkpoint(path: str | Path, *, map_location: str = "cpu") -> tuple[NVRadarNet, Config]:
    """(model in eval mode, its Config). DataError naming the file when it is not a checkpoint,
    truncated, made for another architecture (state dict does not match) or holds a bad config."""
    path = Path(path)
    data = read_checkpoint(path)
    try:
        cfg = from_dict(Config, data["config"], where=path).validate(path)
    except DataError as e:
        raise DataError(f"checkpoint holds a bad config: {e}") from None
    model = NVRadarNet(cfg.model)
    expected = model.state_dict()
    got = data["state_dict"]
    missing = [k for k in expected if k not in got]
    unexpected = [k for k in got if k not in expected]
    shapes = [k for k in expected if k in got and tuple(got[k].shape) != tuple(expected[k].shape)]
    if missing or unexpected or shapes:
        parts = []
        if missing:
            parts.append(f"{len(missing)} missing (e.g. {missing[0]})")
        if unexpected:
            parts.append(f"{len(unexpected)} unexpected (e.g. {unexpected[0]})")
        if shapes:
            k = shapes[0]
            parts.append(f"{len(shapes)} of another shape (e.g. {k}: {tuple(got[k].shape)} vs "
                         f"{tuple(expected[k].shape)} for model.width = {cfg.model.width})")
        raise DataError("checkpoint weights are for another architecture: " + "; ".join(parts), path=path)
    model.load_state_dict({k: v.float() if v.is_floating_point() else v for k, v in got.items()})
    model.to(map_location).eval()
    return model, cfg
