"""Ablation variants: each a named change of a baseline :class:`core.config.Config` with a one-line
description (what the paper chose, what the variant does instead).

A variant is a pure function ``Config -> Config`` (``dataclasses.replace`` of sections, so every new
value is validated like a config file's). ``crop_scale`` scales the training crop with the grid, so a
variant that changes the pixel size trains on the same metric area per step.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Any, Callable

from core.config import Config
from core.errors import DataError

__all__ = ["Variant", "VARIANTS", "BASELINE", "variant_names", "parse_variants", "resized_px"]

BASELINE = "baseline"


@dataclass(frozen=True)
class Variant:
    """name, one-line description, and the change it makes to the baseline config."""

    name: str
    description: str
    change: Callable[[Config], Config]
    crop_scale: float = 1.0  # the training crop (px) is multiplied by this (16-aligned)

    def apply(self, base: Config) -> Config:
        return self.change(base).validate()


def _section(cfg: Config, name: str, **changes: Any) -> Config:
    return cfg.replace(**{name: dataclasses.replace(getattr(cfg, name), **changes)})


def _window(seconds: float) -> Callable[[Config], Config]:
    def change(cfg: Config) -> Config:  # the age channel is normalised over the window it covers
        cfg = _section(cfg, "accum", window_s=seconds)
        return _section(cfg, "norm", age=(0.0, seconds))
    return change


INPUT_1024_SCALE = 1024 / 800  # the paper's "large resolution" over its 800 px input


def resized_px(px: int, scale: float) -> int:
    """``px * scale`` rounded to a multiple of 16 (the encoder's stride), at least 16."""
    return max(16, int(round(px * scale / 16.0)) * 16)


def _input_1024(cfg: Config) -> Config:
    size = resized_px(cfg.grid.size_px, INPUT_1024_SCALE)
    cfg = _section(cfg, "grid", size_px=size)
    return _section(cfg, "model", input_size=size)


def _dense(cfg: Config) -> Config:
    return _section(_section(cfg, "train", positives="dense"), "model", peak_kernel=3)


_ALL = [
    Variant(BASELINE, "the paper's choices: RCS cut -40 dBsm, labels with < 4 detections within 70 m dropped, "
            "OneNet single positive, homoscedastic weighting, 0.5 s window, compensated doppler",
            lambda c: c),
    Variant("no_rcs_cut", "keep every detection (RCS cut at -200 dBsm instead of -40)",
            lambda c: _section(c, "accum", rcs_min_dbsm=-200.0)),
    Variant("rcs_cut_-20", "drop detections below -20 dBsm instead of -40",
            lambda c: _section(c, "accum", rcs_min_dbsm=-20.0)),
    Variant("no_cleanup", "keep every label (minimum 0 detections instead of 4)",
            lambda c: _section(c, "labels", min_radar_points=0)),
    Variant("cleanup_8", "drop labels with fewer than 8 detections within 70 m (instead of 4)",
            lambda c: _section(c, "labels", min_radar_points=8)),
    Variant("dense_positives", "Gaussian-splat target + focal loss instead of the single positive; "
            "decoded by 3x3 peak extraction", _dense),
    Variant("fixed_weights", "equal task weights (plain sum of the three losses)",
            lambda c: _section(c, "train", task_weighting="fixed")),
    Variant("printed_weighting", "the paper's printed weighting: sum L_i w_i + mean w_i (minimum at w -> 0)",
            lambda c: _section(c, "train", task_weighting="paper")),
    Variant("window_0.25", "accumulate 0.25 s of radar instead of 0.5 s", _window(0.25)),
    Variant("window_1.0", "accumulate 1.0 s of radar instead of 0.5 s", _window(1.0)),
    Variant("raw_doppler", "measured doppler as the input channel instead of the ego-motion compensated one",
            lambda c: _section(c, "accum", doppler="raw")),
    Variant("input_1024", "same metric area at 1024/800 of the pixels (0.195 m instead of 0.25 m per pixel)",
            _input_1024, crop_scale=INPUT_1024_SCALE),
]
VARIANTS: dict[str, Variant] = {v.name: v for v in _ALL}


def variant_names() -> list[str]:
    """Every variant but the baseline, in the order of the report."""
    return [n for n in VARIANTS if n != BASELINE]


def parse_variants(text: str | None) -> list[str]:
    """``a,b,c`` (or None / 'all': every variant) -> the baseline first, then the named variants in the
    given order without repeats; an unknown name -> DataError listing the known ones."""
    if text is None or text.strip() in ("", "all"):
        names = variant_names()
    else:
        names = [t.strip() for t in text.split(",") if t.strip()]
    unknown = [n for n in names if n not in VARIANTS]
    if unknown:
        raise DataError(f"--variants: unknown variant {unknown[0]!r} (known: {', '.join(VARIANTS)})")
    return [BASELINE] + [n for n in dict.fromkeys(names) if n != BASELINE]
