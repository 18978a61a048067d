"""Frozen configuration dataclasses, one per pipeline stage, with TOML load / save.

Every default is the paper's value where the paper gives one (comment says so), otherwise
ours with a one-line reason. ``Config`` is the root with sections
``grid, norm, accum, labels, freespace, model, train, eval``.

Validation (:mod:`core.config_checks`): each field declares its type and bounds next to its default
(``_f(default, ge=..., ...)``); constructing a section (directly, by ``dataclasses.replace``, or from
TOML through :func:`from_dict`) checks every field in ``__post_init__`` and raises
:class:`core.errors.DataError` whose message starts with the dotted key, e.g. ``accum.window_s: must
be finite and > 0 (got -1.0)``. Every float must be finite. :meth:`Config.validate` adds what the
network needs of the sections together (the grid a multiple of 16 and equal to the model's input);
:meth:`Config.load` and the checkpoint loader call it and prefix the file.
"""

from __future__ import annotations

import dataclasses
import math
import typing
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any, ClassVar, Literal, TypeVar

import numpy as np
import tomli_w

from core.config_checks import FieldError, _f, _Section
from core.config_compat import upgrade
from core.errors import DataError
from core.parsers import read_toml  # the one TOML reader (depth-limited); re-exported here

if TYPE_CHECKING:
    from _typeshed import DataclassInstance

__all__ = ["read_toml", "FieldError", "Grid", "FeatureNorm", "AccumConfig", "LabelConfig", "FreespaceConfig", "ModelConfig",
           "TrainConfig", "EvalConfig", "Config", "from_dict", "to_dict"]

_T = TypeVar("_T", bound="DataclassInstance")
# Grid coordinate conversions take scalars or arrays, each axis on its own (rc_to_xy(0, cols) -> (xs, y))
_A = TypeVar("_A", float, np.ndarray)
_B = TypeVar("_B", float, np.ndarray)


# -------------------------------------------------------------------------------------------- sections

@dataclass(frozen=True)
class Grid(_Section):
    """Square BEV grid centred on the ego, front facing right (+x -> columns), +y -> up (rows decrease).

    Pixel (r, c) centre: x = -extent + (c + 0.5) * res, y = extent - (r + 0.5) * res.
    Any positive size is a grid (head grids are 1/4 and 1/2 of the input); the network's input grid
    must also be a multiple of 16 (:meth:`Config.validate`).
    """

    SECTION: ClassVar[str] = "grid"
    size_px: int = _f(800, ge=1, le=16384)  # paper: 800 x 800 (1024 is its "large resolution")
    extent_m: float = _f(100.0, gt=0.0, le=100_000.0)  # paper: +-100 m -> 0.25 m per pixel

    @property
    def res(self) -> float:
        """Metres per pixel."""
        return 2.0 * self.extent_m / self.size_px

    def scaled(self, factor: int) -> "Grid":
        """The grid of a head at 1/factor of the input resolution (same extent)."""
        return Grid(size_px=self.size_px // factor, extent_m=self.extent_m)

    def xy_to_rc(self, x: _A, y: _B) -> tuple[_B, _A]:
        """Metric x, y (rig frame) -> float (row, col) pixel coordinates (not rounded)."""
        return (self.extent_m - y) / self.res, (x + self.extent_m) / self.res

    def rc_to_xy(self, r: _A, c: _B) -> tuple[_B, _A]:
        """Pixel centres (row, col) -> metric x, y."""
        return -self.extent_m + (c + 0.5) * self.res, self.extent_m - (r + 0.5) * self.res


_SPAN = dict(ge=-1e6, le=1e6, order="<", why="(min, max) with min < max")


@dataclass(frozen=True)
class FeatureNorm(_Section):
    """Min / max per input feature from the sensor spec; features are mapped to [0, 1] and clipped."""

    SECTION: ClassVar[str] = "norm"
    doppler: tuple[float, float] = _f((-40.0, 40.0), **_SPAN)  # m/s, ARS430-class radial velocity span
    elevation: tuple[float, float] = _f((-0.35, 0.35), **_SPAN)  # rad, about +-20 deg vertical FoV
    rcs: tuple[float, float] = _f((-60.0, 40.0), **_SPAN)  # dBsm
    azimuth: tuple[float, float] = _f((-math.pi, math.pi), **_SPAN)  # rad, sensor frame
    age: tuple[float, float] = _f((0.0, 0.5), **_SPAN)  # s, the accumulation window


@dataclass(frozen=True)
class AccumConfig(_Section):
    SECTION: ClassVar[str] = "accum"
    window_s: float = _f(0.5, gt=0.0, le=60.0)  # paper: 0.5 s temporal accumulation
    rcs_min_dbsm: float = _f(-40.0, ge=-200.0, le=200.0)  # paper: detections below -40 dBsm are removed
    doppler: Literal["comp", "raw"] = "comp"  # input channel: ego-motion compensated (default) or measured


@dataclass(frozen=True)
class LabelConfig(_Section):
    SECTION: ClassVar[str] = "labels"
    min_radar_points: int = _f(4, ge=0, le=1_000_000)  # paper: drop labels with fewer than 4 detections inside...
    filter_range_m: float = _f(70.0, ge=0.0, le=100_000.0)  # ...among labels within 70 m; farther labels are kept
    box_margin_m: float = _f(0.25, ge=0.0, le=100.0)  # detections this close outside a box still count (radar range noise)
    max_time_gap_s: float = _f(0.2, ge=0.0, le=60.0)  # label time to frame time beyond which propagation refuses


@dataclass(frozen=True)
class FreespaceConfig(_Section):
    SECTION: ClassVar[str] = "freespace"
    ground_max_slope_deg: float = _f(12.0, gt=0.0, lt=90.0)  # adjacent-ring slope below this is drivable surface
    ground_max_height_m: float = _f(0.4, gt=0.0, le=100.0)  # and the point lies this close to the local ground level
    obstacle_min_height_m: float = _f(0.2, ge=0.0, le=100.0)  # non-ground points below this over ground are ignored
    obstacle_max_height_m: float = _f(3.0, gt=0.0, le=1000.0)  # and above this (overhangs, trees) too
    n_rays: int = _f(1440, ge=8, le=1 << 20)  # rays traced from the ego origin (0.25 deg)
    partial_min_fraction: float = _f(0.2, gt=0.0, le=0.5)  # a cell hit by rays both free and blocked beyond it...
    use_drivable: bool = True  # clean the estimate with drivable-area polygons when available
    partial_weight: float = _f(0.5, ge=0.0, le=1.0)  # loss weight of partially observed cells (observed: 1)
    ground_azimuth_bins: int = _f(1024, ge=1, le=1 << 20)  # azimuth columns in which adjacent rings are compared
    ground_noise_m: float = _f(0.05, ge=0.0, le=10.0)  # height jitter allowed between adjacent rings on flat ground
    ground_z_m: float = _f(0.0, ge=-100.0, le=100.0)  # ground level under the ego in the rig frame (origin on the ground)
    ground_fallback_cell_m: float = _f(1.0, ge=0.01, le=100.0)  # no ring indices: BEV cell of the lowest-point ground estimate
    ground_fallback_band_m: float = _f(0.15, ge=0.0, le=10.0)  # ...and points this close above the cell's lowest point are ground
    min_range_m: float = _f(1.0, ge=0.0, le=100.0)  # returns closer than this to the origin are the ego's own body
    subsamples: int = _f(3, ge=1, le=16)  # per cell side: sub x sub ray samples decide free / partial / unobserved
    ray_fill_max: int = _f(3, ge=0, le=1 << 20)  # rays without any return borrow their neighbour's (LiDAR azimuth gaps)

    def _check_fields(self) -> None:
        if not self.obstacle_min_height_m < self.obstacle_max_height_m:
            raise FieldError("freespace.obstacle_max_height_m",
                             f"must be greater than obstacle_min_height_m = {self.obstacle_min_height_m} "
                             f"(got {self.obstacle_max_height_m!r})")


_PROB = dict(gt=0.0, lt=1.0)


@dataclass(frozen=True)
class ModelConfig(_Section):
    SECTION: ClassVar[str] = "model"
    width: float = _f(1.0, gt=0.0, le=16.0)  # channel multiplier over the paper's 64-128-256-512
    input_size: int = _f(800, multiple=16, ge=16, le=16384)  # must equal grid.size_px (encoder downsamples by 16)
    in_channels: int = _f(5, ge=1, le=64)  # doppler, elevation, rcs, azimuth, age
    num_classes: int = _f(3, choices=(3,), why="vehicle, pedestrian, cyclist: score_thresholds and "
                          "train.class_weights hold one entry per class")  # (+ background channel)
    score_thresholds: tuple[float, float, float] = _f((0.5, 0.5, 0.5), **_PROB)  # decode: per class probability
    p_occ: float = _f(0.5, **_PROB)  # RDM threshold on the occupancy probability (app, eval, sweep, review)
    # three classes of p_occ (display, the OccupancyNet comparison): paper: free < 0.35, occupied > 0.65
    free_split: tuple[float, float] = _f((0.35, 0.65), **_PROB, order="<=")
    peak_kernel: int = _f(1, choices=(1, 3, 5), why="1 = every pixel above its threshold is a box (paper); "
                          "3 or 5 = only local maxima of that window (for train.positives = 'dense')")


_SEED = dict(ge=0, le=2**32 - 1)


@dataclass(frozen=True)
class TrainConfig(_Section):
    SECTION: ClassVar[str] = "train"
    steps: int = _f(20000, ge=1, le=10**9)
    batch_size: int = _f(4, ge=1, le=4096)
    lr: float = _f(2e-3, gt=0.0, le=10.0)
    weight_decay: float = _f(1e-4, ge=0.0, le=10.0)
    warmup_steps: int = _f(200, ge=0, le=10**9)
    schedule: Literal["cosine", "constant"] = "cosine"
    class_weights: tuple[float, float, float, float] = _f((1.0, 1.0, 4.0, 4.0), ge=0.0, le=1e6)  # bg, veh, ped, cyc
    cls_cost_weight: float = _f(1.0, ge=0.0, le=1e6)  # ClassWeight in the OneNet positive selection
    hard_negative_ratio: int = _f(100, ge=0, le=10**6)  # background pixels kept per positive
    min_hard_negatives: int = _f(256, ge=0, le=10**9)
    task_weighting: Literal["uncertainty", "paper", "fixed"] = "uncertainty"
    # detection target: OneNet single positive per object (paper) or a Gaussian splat with focal loss
    positives: Literal["single", "dense"] = "single"
    precision: Literal["bf16", "fp32"] = "bf16"
    channels_last: bool = True
    workers: int = _f(2, ge=0, le=256)  # DataLoader worker processes
    ckpt_every: int = _f(1000, ge=1, le=10**9)
    log_every: int = _f(10, ge=1, le=10**9)
    seed: int = _f(0, **_SEED)
    scenarios: tuple[str, ...] = _f(("urban", "highway"), min_len=1)
    train_seeds: tuple[int, ...] = _f((1, 2, 3, 4, 5, 6, 7, 8), **_SEED)
    val_seeds: tuple[int, ...] = _f((101, 102), **_SEED)
    duration_s: float = _f(20.0, gt=0.0, le=3600.0)  # length of each synthetic recording
    rig: str = _f("paper8", min_len=1)
    out_dir: str = _f("runs/train", min_len=1)


@dataclass(frozen=True)
class EvalConfig(_Section):
    SECTION: ClassVar[str] = "eval"
    match_thresholds_m: tuple[float, ...] = _f((0.5, 1.0, 2.0, 4.0), gt=0.0, le=1000.0, min_len=1)  # nuScenes AP thresholds
    fscore_match_m: float = _f(2.0, gt=0.0, le=1000.0)  # centre distance for F-score matching
    range_bins_m: tuple[float, ...] = _f((0.0, 10.0, 25.0, 40.0, 70.0, 100.0), ge=0.0, le=100_000.0,
                                         min_len=2, order="<")  # paper's table rows
    min_recall: float = _f(0.1, ge=0.0, lt=1.0)
    min_precision: float = _f(0.1, ge=0.0, lt=1.0)
    free_threshold: float = _f(0.4, **_PROB)  # paper: free region p_occ < 0.4
    occnet_box_m: tuple[float, float] = _f((86.0, 10.0), gt=0.0, le=10_000.0)  # 0..86 m ahead, +-10 m sideways
    rdm_angles: int = _f(720, ge=1, le=1 << 16)
    # the RDM threshold and the three-class split are model.p_occ and model.free_split (one field each)


@dataclass(frozen=True)
class Config(_Section):
    grid: Grid = field(default_factory=Grid)
    norm: FeatureNorm = field(default_factory=FeatureNorm)
    accum: AccumConfig = field(default_factory=AccumConfig)
    labels: LabelConfig = field(default_factory=LabelConfig)
    freespace: FreespaceConfig = field(default_factory=FreespaceConfig)
    model: ModelConfig = field(default_factory=ModelConfig)
    train: TrainConfig = field(default_factory=TrainConfig)
    eval: EvalConfig = field(default_factory=EvalConfig)

    def validate(self, where: str | Path | None = None) -> "Config":
        """What the network needs of the sections together (each field was checked on construction):
        the grid a multiple of 16 and the model's input the grid. DataError naming ``where`` and the key."""
        size = self.grid.size_px
        if size % 16:
            raise DataError(f"grid.size_px: must be a multiple of 16 for the network (got {size}, not "
                            "divisible by 16: the encoder downsamples by 16)", path=where)
        if self.model.input_size != size:
            raise DataError(f"model.input_size: must equal grid.size_px = {size} (got {self.model.input_size})",
                            path=where)
        return self

    @classmethod
    def load(cls, path: str | Path) -> "Config":
        """Read a TOML file; unknown keys, wrong types and values out of bounds raise DataError naming
        file and key."""
        path = Path(path)
        return from_dict(cls, read_toml(path), where=path).validate(path)

    def save(self, path: str | Path) -> None:
        """Write as TOML (atomic and durable: core.fsio.atomic_write)."""
        from core.fsio import atomic_write

        atomic_write(path, tomli_w.dumps(to_dict(self)))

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


def _coerce(tp: Any, value: Any, key: str, where: str | Path | None) -> Any:
    origin = typing.get_origin(tp)
    bad = DataError(f"key '{key}': expected {_type_name(tp)}, got {value!r}", path=where)
    if origin is Literal:
        if not isinstance(value, str) or value not in typing.get_args(tp):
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
    if isinstance(tp, type) and dataclasses.is_dataclass(tp):
        if not isinstance(value, dict):
            raise DataError(f"section '{key}': expected a table, got {value!r}", path=where)
        return from_dict(tp, value, where=where, prefix=f"{key}.")
    return value


def _type_name(tp: Any) -> str:
    origin = typing.get_origin(tp)
    if origin is tuple:
        return "a list"
    return getattr(tp, "__name__", str(tp))


def from_dict(cls: type[_T], data: dict[str, Any], *, where: str | Path | None = "config", prefix: str = "") -> _T:
    """Build dataclass ``cls`` from a dict; unknown keys, wrong types and values out of bounds ->
    DataError naming ``where`` and the key (``prefix`` + field, e.g. ``config.accum.window_s``)."""
    if not isinstance(data, dict):
        raise DataError(f"section '{prefix.rstrip('.') or cls.__name__}': expected a table, got {data!r}",
                        path=where)
    if cls is Config:  # renamed keys of older files (core.config_compat), with a warning
        data = upgrade(data, where, prefix)
    hints = typing.get_type_hints(cls)
    names = {f.name for f in dataclasses.fields(cls)}
    for k in data:
        if k not in names:
            raise DataError(f"unknown key '{prefix}{k}' (known: {', '.join(sorted(names))})", path=where)
    kw = {k: _coerce(hints[k], v, prefix + k, where) for k, v in data.items()}
    try:
        return cls(**kw)
    except FieldError as e:
        name = e.key.rsplit(".", 1)[-1]
        raise DataError(f"{prefix}{name}: {e.reason}", path=where) from None
