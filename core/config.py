"""Frozen configuration dataclasses, one per pipeline stage, with TOML load / save.

Every default is the paper's value where the paper gives one (comment says so), otherwise
ours with a one-line reason. ``Config`` is the root with sections
``grid, norm, accum, labels, freespace, model, train, eval``.
"""

from __future__ import annotations

import dataclasses
import math
import tomllib
import typing
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

import tomli_w

from core.errors import DataError

__all__ = ["read_toml", "Grid", "FeatureNorm", "AccumConfig", "LabelConfig", "FreespaceConfig", "ModelConfig",
           "TrainConfig", "EvalConfig", "Config", "from_dict", "to_dict"]


def read_toml(path: str | Path, what: str = "") -> dict[str, Any]:
    """Parse a TOML file; a missing, unreadable or malformed file raises DataError naming it.

    ``what`` names the file's role in the messages ("mapping" -> "mapping is not valid TOML: ...").
    """
    path = Path(path)
    label = f"{what} " if what else ""
    try:
        return tomllib.loads(path.read_text())
    except FileNotFoundError as e:
        raise DataError(f"{label}file not found", path=path) from e
    except OSError as e:
        raise DataError(f"cannot read {label or 'file '}({e.strerror})", path=path) from e
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as e:
        raise DataError(f"{label}is not valid TOML: {e}" if what else f"not valid TOML: {e}", path=path) from e


@dataclass(frozen=True)
class Grid:
    """Square BEV grid centred on the ego, front facing right (+x -> columns), +y -> up (rows decrease).

    Pixel (r, c) centre: x = -extent + (c + 0.5) * res, y = extent - (r + 0.5) * res.
    """

    size_px: int = 800  # paper: 800 x 800 (1024 is its "large resolution")
    extent_m: float = 100.0  # paper: +-100 m -> 0.25 m per pixel

    @property
    def res(self) -> float:
        """Metres per pixel."""
        return 2.0 * self.extent_m / self.size_px

    def scaled(self, factor: int) -> "Grid":
        """The grid of a head at 1/factor of the input resolution (same extent)."""
        return Grid(size_px=self.size_px // factor, extent_m=self.extent_m)

    def xy_to_rc(self, x, y):
        """Metric x, y (rig frame) -> float (row, col) pixel coordinates (not rounded)."""
        return (self.extent_m - y) / self.res, (x + self.extent_m) / self.res

    def rc_to_xy(self, r, c):
        """Pixel centres (row, col) -> metric x, y."""
        return -self.extent_m + (c + 0.5) * self.res, self.extent_m - (r + 0.5) * self.res


@dataclass(frozen=True)
class FeatureNorm:
    """Min / max per input feature from the sensor spec; features are mapped to [0, 1] and clipped."""

    doppler: tuple[float, float] = (-40.0, 40.0)  # m/s, ARS430-class radial velocity span
    elevation: tuple[float, float] = (-0.35, 0.35)  # rad, about +-20 deg vertical FoV
    rcs: tuple[float, float] = (-60.0, 40.0)  # dBsm
    azimuth: tuple[float, float] = (-math.pi, math.pi)  # rad, sensor frame
    age: tuple[float, float] = (0.0, 0.5)  # s, the accumulation window


@dataclass(frozen=True)
class AccumConfig:
    window_s: float = 0.5  # paper: 0.5 s temporal accumulation
    rcs_min_dbsm: float = -40.0  # paper: detections below -40 dBsm are removed
    doppler: Literal["comp", "raw"] = "comp"  # input channel: ego-motion compensated (default) or measured


@dataclass(frozen=True)
class LabelConfig:
    min_radar_points: int = 4  # paper: drop labels with fewer than 4 detections inside...
    filter_range_m: float = 70.0  # ...among labels within 70 m; farther labels are kept
    box_margin_m: float = 0.25  # detections this close outside a box still count (radar range noise)
    max_time_gap_s: float = 0.2  # label time to frame time beyond which propagation refuses


@dataclass(frozen=True)
class FreespaceConfig:
    ground_max_slope_deg: float = 12.0  # adjacent-ring slope below this is drivable surface
    ground_max_height_m: float = 0.4  # and the point lies this close to the local ground level
    obstacle_min_height_m: float = 0.2  # non-ground points below this over ground are ignored
    obstacle_max_height_m: float = 3.0  # and above this (overhangs, trees) too
    n_rays: int = 1440  # rays traced from the ego origin (0.25 deg)
    partial_min_fraction: float = 0.2  # a cell hit by rays both free and blocked beyond it...
    use_drivable: bool = True  # clean the estimate with drivable-area polygons when available
    partial_weight: float = 0.5  # loss weight of partially observed cells
    ground_azimuth_bins: int = 1024  # azimuth columns in which adjacent rings are compared
    ground_noise_m: float = 0.05  # height jitter allowed between adjacent rings on flat ground
    ground_z_m: float = 0.0  # ground level under the ego in the rig frame (origin on the ground)
    ground_fallback_cell_m: float = 1.0  # no ring indices: BEV cell of the lowest-point ground estimate
    ground_fallback_band_m: float = 0.15  # ...and points this close above the cell's lowest point are ground
    min_range_m: float = 1.0  # returns closer than this to the origin are the ego's own body
    subsamples: int = 3  # per cell side: sub x sub ray samples decide free / partial / unobserved
    ray_fill_max: int = 3  # rays without any return borrow their neighbour's (LiDAR azimuth gaps)


@dataclass(frozen=True)
class ModelConfig:
    width: float = 1.0  # channel multiplier over the paper's 64-128-256-512
    input_size: int = 800  # must equal grid.size_px and be divisible by 16
    in_channels: int = 5  # doppler, elevation, rcs, azimuth, age
    num_classes: int = 3  # vehicle, pedestrian, cyclist (+ background channel)
    score_thresholds: tuple[float, float, float] = (0.5, 0.5, 0.5)  # decode: per class probability
    p_occ: float = 0.5  # RDM threshold on the occupancy probability
    free_split: tuple[float, float] = (0.35, 0.65)  # paper: free < 0.35, occupied > 0.65


@dataclass(frozen=True)
class TrainConfig:
    steps: int = 20000
    batch_size: int = 4
    lr: float = 2e-3
    weight_decay: float = 1e-4
    warmup_steps: int = 200
    schedule: Literal["cosine", "constant"] = "cosine"
    class_weights: tuple[float, float, float, float] = (1.0, 1.0, 4.0, 4.0)  # bg, veh, ped, cyc
    cls_cost_weight: float = 1.0  # ClassWeight in the OneNet positive selection
    hard_negative_ratio: int = 100  # background pixels kept per positive
    min_hard_negatives: int = 256
    task_weighting: Literal["uncertainty", "paper", "fixed"] = "uncertainty"
    precision: Literal["bf16", "fp32"] = "bf16"
    channels_last: bool = True
    workers: int = 2
    ckpt_every: int = 1000
    log_every: int = 10
    seed: int = 0
    scenarios: tuple[str, ...] = ("urban", "highway")
    train_seeds: tuple[int, ...] = (1, 2, 3, 4, 5, 6, 7, 8)
    val_seeds: tuple[int, ...] = (101, 102)
    duration_s: float = 20.0
    rig: str = "paper8"
    out_dir: str = "runs/train"


@dataclass(frozen=True)
class EvalConfig:
    match_thresholds_m: tuple[float, ...] = (0.5, 1.0, 2.0, 4.0)  # nuScenes AP thresholds
    fscore_match_m: float = 2.0  # centre distance for F-score matching
    range_bins_m: tuple[float, ...] = (0.0, 10.0, 25.0, 40.0, 70.0, 100.0)  # paper's table rows
    min_recall: float = 0.1
    min_precision: float = 0.1
    free_threshold: float = 0.4  # paper: free region p_occ < 0.4
    occ_split: tuple[float, float] = (0.35, 0.65)  # OccupancyNet comparison
    occnet_box_m: tuple[float, float] = (86.0, 10.0)  # 0..86 m ahead, +-10 m sideways
    rdm_angles: int = 720
    rdm_p_occ: float = 0.5


@dataclass(frozen=True)
class Config:
    grid: Grid = field(default_factory=Grid)
    norm: FeatureNorm = field(default_factory=FeatureNorm)
    accum: AccumConfig = field(default_factory=AccumConfig)
    labels: LabelConfig = field(default_factory=LabelConfig)
    freespace: FreespaceConfig = field(default_factory=FreespaceConfig)
    model: ModelConfig = field(default_factory=ModelConfig)
    train: TrainConfig = field(default_factory=TrainConfig)
    eval: EvalConfig = field(default_factory=EvalConfig)

    def validate(self, where: str | Path = "config") -> "Config":
        """Cross-section checks; raises DataError naming the key."""
        if self.grid.size_px % 16:
            raise DataError(f"grid.size_px = {self.grid.size_px} is not divisible by 16 "
                            "(the encoder downsamples by 16)", path=where)
        if self.model.input_size != self.grid.size_px:
            raise DataError(f"model.input_size = {self.model.input_size} differs from grid.size_px = "
                            f"{self.grid.size_px}", path=where)
        if self.grid.extent_m <= 0:
            raise DataError("grid.extent_m must be positive", path=where)
        return self

    @classmethod
    def load(cls, path: str | Path) -> "Config":
        """Read a TOML file; unknown keys and wrong types raise DataError naming file and key."""
        path = Path(path)
        return from_dict(cls, read_toml(path), where=path).validate(path)

    def save(self, path: str | Path) -> None:
        """Write as TOML (atomic: temp file then rename)."""
        path = Path(path)
        tmp = path.with_name(path.name + ".tmp")
        tmp.write_text(tomli_w.dumps(to_dict(self)))
        tmp.replace(path)

    def replace(self, **sections: Any) -> "Config":
        return dataclasses.replace(self, **sections)


def to_dict(obj: Any) -> dict[str, Any]:
    """Dataclass (nested) -> plain dict of TOML-able values (tuples become lists)."""
    out: dict[str, Any] = {}
    for f in dataclasses.fields(obj):
        v = getattr(obj, f.name)
        if dataclasses.is_dataclass(v):
            out[f.name] = to_dict(v)
        elif isinstance(v, tuple):
            out[f.name] = list(v)
        else:
            out[f.name] = v
    return out


def _coerce(tp: Any, value: Any, key: str, where: str | Path) -> Any:
    origin = typing.get_origin(tp)
    bad = DataError(f"key '{key}': expected {_type_name(tp)}, got {value!r}", path=where)
    if origin is Literal:
        if value not in typing.get_args(tp):
            raise DataError(f"key '{key}': {value!r} is not one of {list(typing.get_args(tp))}", path=where)
        return value
    if origin is tuple:
        args = typing.get_args(tp)
        if not isinstance(value, (list, tuple)):
            raise bad
        if len(args) == 2 and args[1] is Ellipsis:
            return tuple(_coerce(args[0], v, key, where) for v in value)
        if len(value) != len(args):
            raise DataError(f"key '{key}': expected {len(args)} values, got {len(value)}", path=where)
        return tuple(_coerce(a, v, key, where) for a, v in zip(args, value))
    if tp is bool:
        if not isinstance(value, bool):
            raise bad
        return value
    if tp is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise bad
        return value
    if tp is float:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise bad
        return float(value)
    if tp is str:
        if not isinstance(value, str):
            raise bad
        return value
    if dataclasses.is_dataclass(tp):
        if not isinstance(value, dict):
            raise DataError(f"section '{key}': expected a table, got {value!r}", path=where)
        return from_dict(tp, value, where=where, prefix=f"{key}.")
    return value


def _type_name(tp: Any) -> str:
    origin = typing.get_origin(tp)
    if origin is tuple:
        return "a list"
    return getattr(tp, "__name__", str(tp))


def from_dict(cls: type, data: dict[str, Any], *, where: str | Path = "config", prefix: str = ""):
    """Build dataclass ``cls`` from a dict; unknown keys / wrong types -> DataError naming the key."""
    hints = typing.get_type_hints(cls)
    names = {f.name for f in dataclasses.fields(cls)}
    for k in data:
        if k not in names:
            raise DataError(f"unknown key '{prefix}{k}' (known: {', '.join(sorted(names))})", path=where)
    kw = {k: _coerce(hints[k], v, prefix + k, where) for k, v in data.items()}
    return cls(**kw)
