"""Checkpoints: weights and the config only, loaded with ``torch.load(weights_only=True)``.

File layout (a torch pickle of plain containers and tensors):
    {"format": "radarviz-nvradarnet-1", "config": core.config.to_dict(Config), "state_dict": {...},
     optional training state: "step": int, "optimizer": ..., "loss_state": ..., "scheduler": ...}

Written durably (core.fsio.atomic_path: temp file fsync'ed, renamed, folder fsync'ed). Read back, the
stored config passes core.config's validation and every weight is a finite tensor, or DataError
naming the file.
"""

from __future__ import annotations

import pickle
import zipfile
from pathlib import Path
from typing import Any

import torch

from core.config import Config, from_dict, to_dict
from core.errors import DataError
from core.fsio import atomic_path
from core.model.net import NVRadarNet

__all__ = ["FORMAT", "save_checkpoint", "load_checkpoint", "read_checkpoint", "read_config", "check_state_dict",
           "bundled_checkpoint"]

FORMAT = "radarviz-nvradarnet-1"
_ROOT = Path(__file__).resolve().parents[2]


def bundled_checkpoint() -> Path:
    """Path of the committed demo model (models/demo.pt)."""
    return _ROOT / "models" / "demo.pt"


def save_checkpoint(path: str | Path, model: torch.nn.Module, cfg: Config, **extra: Any) -> Path:
    """Write {format, config, state_dict, **extra} atomically and durably (core.fsio.atomic_path).

    ``model`` may be wrapped (DistributedDataParallel / torch.compile); its inner module is saved.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    inner = getattr(model, "module", model)
    inner = getattr(inner, "_orig_mod", inner)
    state = {k: v.detach().cpu().contiguous() for k, v in inner.state_dict().items()}
    payload = {"format": FORMAT, "config": to_dict(cfg), "state_dict": state, **extra}
    with atomic_path(path) as tmp:
        torch.save(payload, tmp)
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
    step = data.get("step", 0)
    if isinstance(step, bool) or not isinstance(step, int) or not 0 <= step <= 10**12:
        raise DataError(f"checkpoint 'step' must be a non-negative integer, got {step!r}", path=path)
    return data


def read_config(data: dict[str, Any], path: str | Path) -> Config:
    """The Config stored in a checkpoint dict (from :func:`read_checkpoint`), validated as a config
    file is; DataError naming ``path`` and the key otherwise."""
    try:
        return from_dict(Config, data["config"], where=None).validate()
    except DataError as e:
        raise DataError(f"checkpoint holds a bad config: {e}", path=path) from None


def check_state_dict(state: dict[str, Any], path: str | Path, what: str = "state_dict") -> None:
    """Every entry a tensor with finite values (floating point ones), else DataError naming the first
    bad one: NaN / inf weights would make every prediction NaN and every score silently 0."""
    for k, v in state.items():
        if not isinstance(v, torch.Tensor):
            raise DataError(f"checkpoint {what} entry {k!r} is a {type(v).__name__}, not a tensor", path=path)
        if v.is_floating_point() or v.is_complex():
            finite = torch.isfinite(v)
            if not bool(finite.all()):
                n = int((~finite).sum())
                raise DataError(f"checkpoint weights are not finite: {k} has {n} NaN / inf value"
                                f"{'s' if n > 1 else ''} of {v.numel()}", path=path)


def load_checkpoint(path: str | Path, *, map_location: str = "cpu") -> tuple[NVRadarNet, Config]:
    """(model in eval mode, its Config). DataError naming the file when it is not a checkpoint,
    truncated, made for another architecture (state dict does not match), holds a bad config or
    non-finite weights."""
    path = Path(path)
    data = read_checkpoint(path)
    cfg = read_config(data, path)
    got = data["state_dict"]
    check_state_dict(got, path)
    model = NVRadarNet(cfg.model)
    expected = model.state_dict()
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
