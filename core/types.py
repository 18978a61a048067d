"""Record types: dataclasses of numpy arrays, one row per detection / point / box.

Frames: rig x forward, y left, z up; world poses are 4x4 ``world_from_rig``.
Units: metres, radians, m/s, RCS in dBsm, time in float64 seconds.
"""

from __future__ import annotations

import abc
import dataclasses
from dataclasses import dataclass, field
from typing import Any, ClassVar, Iterator, Literal, Self

import numpy as np

from core import geometry

__all__ = ["RadarPoints", "LidarSweep", "Boxes", "Frame", "SensorInfo", "Sequence", "SequenceView", "MemorySequence",
           "CLASS_NAMES", "PROVENANCE_NAMES"]

CLASS_NAMES: tuple[str, ...] = ("vehicle", "pedestrian", "cyclist")
"""Label ids 0, 1, 2. The class head has 4 channels: background first, then these."""

PROVENANCE_NAMES: tuple[str, ...] = ("object", "clutter", "ghost", "false_alarm")
"""Codes 0..3 of ``RadarPoints.provenance``: a labelled road user, static structure or surface, a
multipath image, a noise-floor false alarm."""


class _Columns(abc.ABC):
    """Shared behaviour of column records: len, row selection, concatenation."""

    # set by @dataclass on each subclass; declared here so that dataclasses.fields accepts the base
    __dataclass_fields__: ClassVar[dict[str, dataclasses.Field[Any]]]
    _dtypes: ClassVar[dict[str, type]] = {}

    def __len__(self) -> int:
        first = dataclasses.fields(self)[0].name
        return int(len(getattr(self, first)))

    def _array_fields(self) -> list[str]:
        return [f.name for f in dataclasses.fields(self) if isinstance(getattr(self, f.name), np.ndarray)]

    @classmethod
    @abc.abstractmethod
    def empty(cls) -> Self:
        """A record with zero rows."""

    def select(self, idx: np.ndarray | slice) -> Self:
        """Rows by boolean mask, index array or slice (a new record; arrays are copies or views)."""
        kw: dict[str, Any] = {}
        for f in dataclasses.fields(self):
            v = getattr(self, f.name)
            kw[f.name] = v[idx] if isinstance(v, np.ndarray) else v
        return type(self)(**kw)

    @classmethod
    def concat(cls, parts: list[Self]) -> Self:
        """Concatenate records of the same type (empty list -> empty record)."""
        if not parts:
            return cls.empty()
        kw: dict[str, Any] = {}
        for f in dataclasses.fields(cls):
            vals = [getattr(p, f.name) for p in parts]
            if all(isinstance(v, np.ndarray) for v in vals):
                kw[f.name] = np.concatenate(vals, axis=0)
            elif all(v is None for v in vals):
                kw[f.name] = None
            elif any(isinstance(v, np.ndarray) for v in vals):
                raise ValueError(f"cannot concatenate {cls.__name__}.{f.name}: present in some parts only")
            else:
                kw[f.name] = vals[0]
        return cls(**kw)

    def _cast(self) -> None:
        for name, dt in self._dtypes.items():
            v = getattr(self, name)
            if v is not None:
                object.__setattr__(self, name, np.asarray(v, dtype=dt))


@dataclass
class RadarPoints(_Columns):
    """Radar peak detections, one row each.

    xyz (N,3) f32 in the frame the producer states (``Sequence.radar_between`` -> world;
    ``accumulate`` -> rig at frame time). doppler: measured radial velocity (m/s, positive =
    moving away from the sensor); doppler_comp: the same with the ego's own motion removed
    (static world ~ 0). rcs in dBsm. azimuth / elevation (rad) in the *sensor* frame.
    t (N,) f64 capture time (s); sensor (N,) u8 index into ``Sequence.sensors``;
    age (N,) f32 = frame time - t, set by accumulation (None before).
    provenance (N,) i8 where the source knows it (the synthetic world): 0 object, 1 clutter,
    2 ghost, 3 false alarm (``PROVENANCE_NAMES``); None for recordings.
    extras: the driver's other numeric fields, ``{name: (N,) f32}`` in the driver's own units (SNR,
    variances, ...; NaN where unknown: a sensor lacks the field or sent NaN / inf), or None; rows
    travel with select / concat.
    """

    xyz: np.ndarray
    doppler: np.ndarray
    doppler_comp: np.ndarray
    rcs: np.ndarray
    azimuth: np.ndarray
    elevation: np.ndarray
    t: np.ndarray
    sensor: np.ndarray
    age: np.ndarray | None = None
    provenance: np.ndarray | None = None
    extras: dict[str, np.ndarray] | None = None

    _dtypes = {"xyz": np.float32, "doppler": np.float32, "doppler_comp": np.float32, "rcs": np.float32,
               "azimuth": np.float32, "elevation": np.float32, "t": np.float64, "sensor": np.uint8,
               "age": np.float32, "provenance": np.int8}

    def __post_init__(self) -> None:
        self._cast()
        self.xyz = self.xyz.reshape(-1, 3)
        if self.extras is not None:
            self.extras = {str(k): np.asarray(v, np.float32).reshape(-1) for k, v in self.extras.items()}

    def select(self, idx: np.ndarray | slice) -> Self:
        out = super().select(idx)
        if self.extras is not None:
            out.extras = {k: v[idx] for k, v in self.extras.items()}
        return out

    @classmethod
    def concat(cls, parts: list[Self]) -> Self:
        """Concatenate; extras are the union of the parts' names, NaN where a part lacks one."""
        names = list(dict.fromkeys(k for p in parts for k in (p.extras or {})))
        out = super().concat([dataclasses.replace(p, extras=None) for p in parts])
        if names:
            out.extras = {k: np.concatenate([(p.extras or {}).get(k, np.full(len(p), np.nan, np.float32))
                                             for p in parts]) for k in names}
        return out

    @classmethod
    def empty(cls) -> Self:
        z = np.zeros(0, np.float32)
        return cls(xyz=np.zeros((0, 3), np.float32), doppler=z, doppler_comp=z, rcs=z, azimuth=z,
                   elevation=z, t=np.zeros(0), sensor=np.zeros(0, np.uint8))


@dataclass
class LidarSweep(_Columns):
    """One LiDAR sweep in the rig frame at time t (s). ring (N,) i16 scan-line index
    (0 = lowest beam), or -1 everywhere when the source has none."""

    xyz: np.ndarray
    intensity: np.ndarray
    ring: np.ndarray
    t: float = 0.0

    _dtypes = {"xyz": np.float32, "intensity": np.float32, "ring": np.int16}

    def __post_init__(self) -> None:
        self._cast()
        self.xyz = self.xyz.reshape(-1, 3)

    @classmethod
    def empty(cls, t: float = 0.0) -> Self:
        return cls(xyz=np.zeros((0, 3), np.float32), intensity=np.zeros(0, np.float32),
                   ring=np.zeros(0, np.int16), t=t)

    @property
    def has_rings(self) -> bool:
        return len(self.ring) > 0 and bool(np.all(self.ring >= 0))


@dataclass(init=False)
class Boxes(_Columns):
    """Oriented 3D boxes in the rig frame.

    center (N,3) m; size (N,3) = length (along heading), width, height; yaw (N,) rad CCW from +x;
    label (N,) i8 in CLASS_NAMES order; track_id (N,) i64 (-1 unknown); velocity (N,2) m/s in the
    rig frame (over ground, not relative to the ego); score (N,) f32 (1 for labels).
    num_lidar_pts / num_radar_pts (N,) i32: points inside, as annotated (-1 unknown).
    ignore (N,) bool: kept out of training and evaluation (a user's mark).
    The optional columns given as None are filled with those defaults, so every column is an array.
    """

    center: np.ndarray
    size: np.ndarray
    yaw: np.ndarray
    label: np.ndarray
    track_id: np.ndarray
    velocity: np.ndarray
    score: np.ndarray
    num_lidar_pts: np.ndarray
    num_radar_pts: np.ndarray
    ignore: np.ndarray

    _dtypes = {"center": np.float32, "size": np.float32, "yaw": np.float32, "label": np.int8,
               "track_id": np.int64, "velocity": np.float32, "score": np.float32,
               "num_lidar_pts": np.int32, "num_radar_pts": np.int32, "ignore": bool}

    def __init__(self, center: np.ndarray, size: np.ndarray, yaw: np.ndarray, label: np.ndarray,
                 track_id: np.ndarray | None = None, velocity: np.ndarray | None = None,
                 score: np.ndarray | None = None, num_lidar_pts: np.ndarray | None = None,
                 num_radar_pts: np.ndarray | None = None, ignore: np.ndarray | None = None) -> None:
        n = len(np.asarray(yaw).reshape(-1))
        self.center, self.size, self.yaw, self.label = center, size, yaw, label
        self.track_id = np.full(n, -1) if track_id is None else track_id
        self.velocity = np.zeros((n, 2)) if velocity is None else velocity
        self.score = np.ones(n) if score is None else score
        self.num_lidar_pts = np.full(n, -1) if num_lidar_pts is None else num_lidar_pts
        self.num_radar_pts = np.full(n, -1) if num_radar_pts is None else num_radar_pts
        self.ignore = np.zeros(n, bool) if ignore is None else ignore
        self._cast()
        self.center = self.center.reshape(-1, 3)
        self.size = self.size.reshape(-1, 3)
        self.yaw = self.yaw.reshape(-1)
        self.velocity = self.velocity.reshape(-1, 2)

    def __len__(self) -> int:
        return int(len(self.yaw))

    @classmethod
    def empty(cls) -> Self:
        return cls(center=np.zeros((0, 3)), size=np.zeros((0, 3)), yaw=np.zeros(0), label=np.zeros(0))

    def transformed(self, dst_from_src: np.ndarray) -> "Boxes":
        """The same boxes in another frame (rigid transform 4x4; yaw changes by the transform's yaw)."""
        T = np.asarray(dst_from_src, dtype=np.float64)
        out = self.select(slice(None))
        out.center = geometry.apply(T, self.center.astype(np.float64)).astype(np.float32)
        out.yaw = geometry.wrap_angle(self.yaw + geometry.yaw_of(T)).astype(np.float32)
        v3 = np.concatenate([self.velocity, np.zeros((len(self), 1), np.float32)], 1)
        out.velocity = geometry.apply_rot(T, v3)[:, :2].astype(np.float32)
        return out


@dataclass(frozen=True)
class SensorInfo:
    """One sensor of the rig. rig_from_sensor (4,4): sensor x is its boresight, z up.

    Radar spec (used for normalisation, field of view and simulation): horizontal / vertical
    field of view (rad, full angle), max range (m), sweep rate (Hz).
    """

    name: str
    kind: Literal["radar", "lidar"]
    rig_from_sensor: np.ndarray
    rate_hz: float = 13.0
    fov_az: float = np.deg2rad(120.0)
    fov_el: float = np.deg2rad(20.0)
    max_range_m: float = 100.0

    def __hash__(self) -> int:  # ndarray fields are unhashable; name is unique in a rig
        return hash((self.name, self.kind))

    def __eq__(self, other: object) -> bool:
        return (isinstance(other, SensorInfo) and self.name == other.name and self.kind == other.kind
                and np.allclose(self.rig_from_sensor, other.rig_from_sensor))


@dataclass
class Frame:
    """One labelled instant: the LiDAR sweep at time t and what was annotated on it.

    world_from_rig (4,4) at time t. boxes in the rig frame at t (None: unlabelled).
    drivable: list of (K,2) polygons (x, y metres, rig frame at t) or None when the source has none.
    """

    index: int
    t: float
    world_from_rig: np.ndarray
    lidar: LidarSweep
    boxes: Boxes | None = None
    drivable: list[np.ndarray] | None = None


class Sequence(abc.ABC):
    """A drive: frames at LiDAR times, radar detections at their own times, and ego poses.

    Subclasses provide ``frame(i)`` and ``radar_between(t0, t1)``; ``pose_times`` /
    ``pose_matrices`` give the ego trajectory (world_from_rig), interpolated by ``pose_at``.
    """

    name: str
    sensors: list[SensorInfo]
    times: np.ndarray  # (F,) f64 frame times, ascending
    pose_times: np.ndarray  # (K,) f64
    pose_matrices: np.ndarray  # (K,4,4) world_from_rig

    def __len__(self) -> int:
        return int(len(self.times))

    def __getitem__(self, i: int) -> Frame:
        n = len(self)
        if not -n <= i < n:
            raise IndexError(f"frame {i} out of range for sequence {self.name!r} with {n} frames")
        return self.frame(i % n)

    def __iter__(self) -> Iterator[Frame]:
        for i in range(len(self)):
            yield self.frame(i)

    @abc.abstractmethod
    def frame(self, i: int) -> Frame:
        """Frame i (0 <= i < len)."""

    @abc.abstractmethod
    def radar_between(self, t0: float, t1: float) -> RadarPoints:
        """All radar detections with t0 < t <= t1, xyz in the WORLD frame (moved with the pose at capture)."""

    def pose_at(self, t: np.ndarray | float) -> np.ndarray:
        """world_from_rig at time(s) t: (4,4) for a scalar, (N,4,4) for an array."""
        scalar = np.ndim(t) == 0
        out = geometry.interpolate_poses(self.pose_times, self.pose_matrices, np.atleast_1d(t))
        return out[0] if scalar else out

    @property
    def radar_sensors(self) -> list[int]:
        return [i for i, s in enumerate(self.sensors) if s.kind == "radar"]


class SequenceView(Sequence):
    """A Sequence over ``base`` that changes only ``frame(i)``: name, sensors, times, poses,
    ``radar_between`` and ``pose_at`` are the base's. Subclasses override ``frame``."""

    def __init__(self, base: Sequence) -> None:
        self.base = base
        self.name, self.sensors, self.times = base.name, base.sensors, base.times
        self.pose_times, self.pose_matrices = base.pose_times, base.pose_matrices

    def frame(self, i: int) -> Frame:
        return self.base[i]

    def radar_between(self, t0: float, t1: float) -> RadarPoints:
        return self.base.radar_between(t0, t1)

    def pose_at(self, t: np.ndarray | float) -> np.ndarray:
        return self.base.pose_at(t)


@dataclass
class MemorySequence(Sequence):
    """A Sequence held in memory: radar as one time-sorted RadarPoints (world frame), frames as a list.

    ``frames`` may also be a callable ``i -> Frame`` for lazily built frames (``n_frames`` then required).
    """

    name: str
    sensors: list[SensorInfo]
    radar: RadarPoints
    frames: list[Frame]
    pose_times: np.ndarray
    pose_matrices: np.ndarray
    times: np.ndarray = field(init=False)

    def __post_init__(self) -> None:
        order = np.argsort(self.radar.t, kind="stable")
        if np.any(order != np.arange(len(order))):
            self.radar = self.radar.select(order)
        self.times = np.array([f.t for f in self.frames], dtype=np.float64)

    def frame(self, i: int) -> Frame:
        return self.frames[i]

    def radar_between(self, t0: float, t1: float) -> RadarPoints:
        lo = np.searchsorted(self.radar.t, t0, side="right")
        hi = np.searchsorted(self.radar.t, t1, side="right")
        return self.radar.select(slice(lo, hi))
