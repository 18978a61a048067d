"""nuScenes recordings as a :class:`core.types.Sequence` — numpy and the standard library only (no devkit).

``load(dataroot, version, scene)`` indexes the 13 JSON tables (no point file is read on open) and
returns one scene:

* frames = the LIDAR_TOP sample_data of the scene (key frames *and* sweeps, 20 Hz), t = LiDAR time (s).
  ``frame.lidar``: the ``.pcd.bin`` points moved to the rig (ego) frame with calibrated_sensor, ring kept.
* ``frame.boxes``: at key frames, the sample's annotations in the 3 classes (vehicle: car, truck, bus,
  trailer, construction vehicle; pedestrian: adult, child, construction worker, police officer;
  cyclist: bicycle, motorcycle; all other categories dropped), moved to the rig frame at the LiDAR
  time (ego_pose of that LiDAR record), size [w, l, h] -> (l, w, h), track_id = the instance's row in
  instance.json, velocity = the devkit's box velocity (centre difference of the neighbouring
  annotations of the instance, at most 1.5 s apart; 0 where there is none) rotated into the rig frame.
  At sweeps (non-key LiDAR records) ``frame.boxes`` is **None**: nuScenes has no human label there and
  we do not invent one (interpolated boxes would look like labels to training and evaluation).
* ``radar_between(t0, t1)``: the RADAR_* sweeps with t0 < t <= t1 (per-channel sorted timestamps),
  parsed lazily (LRU cache of parsed sweeps; the conversion is one vectorised pass per call), the devkit's default state filters on by default,
  moved sensor -> world with calibrated_sensor and the ego_pose *of that sweep*. doppler = radial
  component of (vx, vy), doppler_comp of (vx_comp, vy_comp); azimuth = atan2(y, x) and elevation =
  atan2(z, hypot(x, y)) in the sensor frame (0 for real nuScenes, a 2-D sensor); t = sweep time.
* ``sensors``: the radar channels (RADAR_FRONT, _FRONT_LEFT, _FRONT_RIGHT, _BACK_LEFT, _BACK_RIGHT, then
  any other radar channel in table order) and LIDAR_TOP; poses from the scene's ego_pose records.

Bad records. Every record the scene uses (its scene, samples, sample_data of radar and LiDAR
channels, their ego_pose, calibrated_sensor and sensor, the annotations of its samples with their
prev / next neighbours, instances and categories) is checked once on open against
:data:`core.sources.nuscenes_tables.SCHEMA`; records of other scenes are not read. What the official
devkit (1.2.0, checked) does with each problem, and what happens here:

* missing key (``rotation`` of an ego_pose, ``size`` of an annotation, ``timestamp``, ``channel``, ...):
  the devkit raises a bare KeyError; here a DataError naming the table file, the record's token and
  the key. Optional here: ``num_lidar_pts`` / ``num_radar_pts`` (-1 = unknown), ``is_key_frame``
  (false), a scene's ``name`` (its token).
* wrong type (a string translation, a float timestamp, a non-string token or filename): devkit
  TypeErrors or silent garbage; here a DataError (file, token, key, what was expected).
* NaN / inf in a translation, size or rotation: the devkit's eval refuses them in annotations (an
  AssertionError) and passes them through ego poses and extrinsics (NaN points and boxes); here a
  DataError for all of them. Huge values (|translation| > 1e7 m, sizes outside (0, 1000] m,
  |timestamp| >= 2**53 us) likewise: they would overflow float32 frames.
* zero quaternion: the devkit builds a zero rotation matrix for an annotation (yaw 0, silently) and
  raises ZeroDivisionError for an ego pose; here a DataError. A non-unit quaternion is normalised
  by the devkit; here it is accepted (and normalised) when its norm is within 1e-3 of 1 (rounding
  in a writer) and a DataError beyond (a broken record, not rounding).
* dangling token, duplicate token, a table that is not a list, bad JSON or bytes that are not UTF-8:
  DataError on open (:class:`~core.sources.nuscenes_tables.Tables`).
* skipped, as the devkit does: sample_data of camera channels, annotations of categories outside the
  three classes (the devkit's detection eval drops them too) — not problems, nothing is reported.
* a bad point file (missing, truncated, wrong header, NaN / inf or out-of-range values): the devkit
  raises or returns NaN points; here the sweep is skipped with a :class:`SkippedSweepWarning` (a
  :class:`core.errors.SkippedRecordWarning`) that counts how many were skipped so far
  (``on_bad_sweep="raise"`` raises the DataError instead); a bad LiDAR file gives an empty sweep the
  same way. Nothing non-finite reaches a frame, a box or the radar.
"""

from __future__ import annotations

import threading
import warnings
from collections import OrderedDict
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal

import numpy as np

from core import geometry
from core.errors import DataError, SkippedSweepWarning
from core.sources import pcd
from core.sources.nuscenes_tables import TABLES, Tables
from core.sources.poses import PoseTrack, transform_points
from core.types import Boxes, Frame, LidarSweep, RadarPoints, Sequence, SensorInfo

__all__ = ["load", "scenes", "write", "NuScenesSequence", "CATEGORY_TO_CLASS", "RADAR_CHANNELS",
           "SkippedSweepWarning", "TABLES"]

RADAR_CHANNELS: tuple[str, ...] = ("RADAR_FRONT", "RADAR_FRONT_LEFT", "RADAR_FRONT_RIGHT", "RADAR_BACK_LEFT",
                                   "RADAR_BACK_RIGHT")
LIDAR_CHANNEL = "LIDAR_TOP"

CATEGORY_TO_CLASS: dict[str, int] = {
    "vehicle.car": 0, "vehicle.truck": 0, "vehicle.bus.bendy": 0, "vehicle.bus.rigid": 0,
    "vehicle.trailer": 0, "vehicle.construction": 0,
    "human.pedestrian.adult": 1, "human.pedestrian.child": 1, "human.pedestrian.construction_worker": 1,
    "human.pedestrian.police_officer": 1,
    "vehicle.bicycle": 2, "vehicle.motorcycle": 2,
}
_MAX_VEL_DT_S = 1.5  # the devkit's box_velocity max_time_diff


def _pose_matrix(rec: dict[str, Any]) -> np.ndarray:
    return geometry.se3(geometry.quat_to_rot(np.asarray(rec["rotation"], dtype=np.float64)),
                        np.asarray(rec["translation"], dtype=np.float64))


def _pose_matrices(recs: list[dict[str, Any]]) -> np.ndarray:
    if not recs:
        return np.zeros((0, 4, 4))
    q = np.asarray([r["rotation"] for r in recs], dtype=np.float64).reshape(-1, 4)
    t = np.asarray([r["translation"] for r in recs], dtype=np.float64).reshape(-1, 3)
    T = np.zeros((len(recs), 4, 4))
    T[:, :3, :3] = geometry.quat_to_rot(q)
    T[:, :3, 3] = t
    T[:, 3, 3] = 1.0
    return T


@dataclass
class _Channel:
    name: str
    sensor_index: int
    tokens: list[str]
    times_us: np.ndarray  # (K,) int64 sorted
    files: list[str]
    key: np.ndarray  # (K,) bool
    world_from_sensor: np.ndarray  # (K,4,4) ego_pose(sweep time) @ calibrated_sensor
    rig_from_sensor: np.ndarray  # (K,4,4)
    ego_pose: np.ndarray  # (K,4,4) world_from_rig at the sweep time
    sample_tokens: list[str]


def scenes(dataroot: str | Path, version: str = "v1.0-mini") -> list[str]:
    """Scene names of a nuScenes folder, in scene.json order."""
    db = Tables(dataroot, version, check=False)
    return [str(s.get("name", s["token"])) for s in db.rows["scene"]]


def load(dataroot: str | Path, version: str = "v1.0-mini", scene: str | None = None, filter_states: bool = True,
         on_bad_sweep: Literal["skip", "raise"] = "skip", cache_sweeps: int = 512) -> "NuScenesSequence":
    """Open one scene (by name or token; None = the first in scene.json) as a Sequence. Reads only the tables."""
    if on_bad_sweep not in ("skip", "raise"):
        raise DataError(f"on_bad_sweep must be 'skip' or 'raise', got {on_bad_sweep!r}")
    db = Tables(dataroot, version)
    return NuScenesSequence(db, scene, filter_states=filter_states, on_bad_sweep=on_bad_sweep,
                            cache_sweeps=cache_sweeps)


class NuScenesSequence(Sequence):
    """One nuScenes scene. See the module docstring for frames, boxes, radar and their frames."""

    def __init__(self, db: Tables, scene: str | None = None, *, filter_states: bool = True,
                 on_bad_sweep: str = "skip", cache_sweeps: int = 512) -> None:
        self.db = db
        self.filter_states = bool(filter_states)
        self.on_bad_sweep = on_bad_sweep
        self._cache: OrderedDict[tuple[int, int], np.ndarray] = OrderedDict()
        self._cache_size = int(cache_sweeps)
        self._lock = threading.Lock()
        self.bad_sweeps: dict[str, str] = {}  # file -> reason

        sc = self._find_scene(scene)
        self.scene_token = sc["token"]
        self.name = str(sc.get("name", sc["token"]))
        self.description = str(sc.get("description", ""))
        self._index_scene()

    # ---- indexing (tables only) ----------------------------------------------------------------

    def _find_scene(self, scene: str | None) -> dict[str, Any]:
        rows = self.db.rows["scene"]
        if not rows:
            raise DataError("scene table is empty", path=self.db.path("scene"))
        if scene is None:
            self.db.check("scene", rows[:1])
            return rows[0]
        for s in rows:
            if s.get("name") == scene or s["token"] == scene:
                self.db.check("scene", [s])
                return s
        names = [str(s.get("name")) for s in rows]
        raise DataError(f"no scene named {scene!r} (scenes: {', '.join(names[:12])}"
                        f"{' ...' if len(names) > 12 else ''})", path=self.db.path("scene"))

    def _index_scene(self) -> None:
        db = self.db
        # foreign keys are checked on open (Tables); every other key used is checked here, per record used
        sample_recs = [s for s in db.rows["sample"] if s["scene_token"] == self.scene_token]
        if not sample_recs:
            raise DataError(f"scene {self.name!r} has no samples", path=db.path("sample"))
        db.check("sample", sample_recs)
        samples = {s["token"] for s in sample_recs}
        self._samples = samples
        calib = db.by_token["calibrated_sensor"]
        sensor = db.by_token["sensor"]
        by_channel: dict[str, list[dict[str, Any]]] = {}
        modality: dict[str, str] = {}
        for sd in db.rows["sample_data"]:
            if sd["sample_token"] not in samples:
                continue
            cs = calib[sd["calibrated_sensor_token"]]
            sen = sensor[cs["sensor_token"]]
            db.check("sensor", [sen])
            ch, mod = sen["channel"], sen["modality"]
            if mod not in ("radar", "lidar"):
                continue
            if modality.setdefault(ch, mod) != mod:
                raise DataError(f"channel {ch!r} is both {modality[ch]} and {mod} (sensor {sen['token']!r})",
                                path=db.path("sensor"))
            db.check("sample_data", [sd])
            db.check("calibrated_sensor", [cs])
            db.check("ego_pose", [db.by_token["ego_pose"][sd["ego_pose_token"]]])
            by_channel.setdefault(ch, []).append(sd)
        radar_names = [c for c in RADAR_CHANNELS if c in by_channel]
        radar_names += [s.get("channel") for s in db.rows["sensor"] if s.get("modality") == "radar"
                        and s.get("channel") in by_channel and s.get("channel") not in radar_names]
        if LIDAR_CHANNEL not in by_channel:
            lidars = [c for c, m in modality.items() if m == "lidar"]
            if not lidars:
                raise DataError(f"scene {self.name!r} has no LiDAR sample_data (frames are LiDAR times)",
                                path=db.path("sample_data"))
            lidar_name = lidars[0]
        else:
            lidar_name = LIDAR_CHANNEL

        self._channels: list[_Channel] = []
        sensors: list[SensorInfo] = []
        for i, ch in enumerate(radar_names + [lidar_name]):
            recs = sorted(by_channel[ch], key=lambda r: r["timestamp"])
            ego = _pose_matrices([db.by_token["ego_pose"][r["ego_pose_token"]] for r in recs])
            rig = _pose_matrices([calib[r["calibrated_sensor_token"]] for r in recs])
            times = np.asarray([r["timestamp"] for r in recs], dtype=np.int64)
            c = _Channel(ch, i, [r["token"] for r in recs], times, [r["filename"] for r in recs],
                         np.asarray([bool(r.get("is_key_frame", False)) for r in recs]), ego @ rig, rig, ego,
                         [r["sample_token"] for r in recs])
            self._channels.append(c)
            rate = float(1e6 / np.median(np.diff(times))) if len(times) > 1 and np.median(np.diff(times)) > 0 else 0.0
            kind = "lidar" if ch == lidar_name else "radar"
            extra = {"max_range_m": 250.0} if kind == "radar" else {"max_range_m": 100.0}
            sensors.append(SensorInfo(ch, kind, rig[0], rate_hz=rate, **extra))
        self.sensors = sensors
        self._lidar = self._channels[-1]
        self._radar = self._channels[:-1]
        self.times = self._lidar.times_us.astype(np.float64) / 1e6
        self.is_key_frame = self._lidar.key.copy()
        self.sample_tokens = list(self._lidar.sample_tokens)

        # ego trajectory: every ego_pose of the indexed records, unique by time
        t_all = np.concatenate([c.times_us for c in self._channels])
        P_all = np.concatenate([c.ego_pose for c in self._channels])
        t_u, first = np.unique(t_all, return_index=True)
        self.pose_times = t_u.astype(np.float64) / 1e6
        self.pose_matrices = P_all[first]

        # annotations by sample; instance row numbers as track ids
        self._ann_by_sample: dict[str, list[dict[str, Any]]] = {}
        anns = [a for a in db.rows["sample_annotation"] if a["sample_token"] in samples]
        db.check("sample_annotation", anns)
        sa = db.by_token["sample_annotation"]
        neighbours = [sa[a[k]] for a in anns for k in ("prev", "next") if a[k]]  # used by the box velocity
        db.check("sample_annotation", neighbours, keys=("sample_token", "translation"))
        db.check("sample", [db.by_token["sample"][a["sample_token"]] for a in neighbours], keys=("timestamp",))
        insts = [db.by_token["instance"][a["instance_token"]] for a in anns]
        db.check("instance", insts)
        db.check("category", [db.by_token["category"][i["category_token"]] for i in insts])
        for a in anns:
            self._ann_by_sample.setdefault(a["sample_token"], []).append(a)
        self._instance_row = {r["token"]: i for i, r in enumerate(db.rows["instance"])}

    # ---- frames --------------------------------------------------------------------------------

    def frame(self, i: int) -> Frame:
        c = self._lidar
        t = float(self.times[i])
        W = c.ego_pose[i]
        lidar = self._read_lidar(i, t)
        boxes = self.boxes_at(i) if c.key[i] else None
        return Frame(index=i, t=t, world_from_rig=W.copy(), lidar=lidar, boxes=boxes, drivable=None)

    def _read_lidar(self, i: int, t: float) -> LidarSweep:
        c = self._lidar
        path = self.db.dataroot / c.files[i]
        try:
            arr = pcd.read_lidar_bin(path)
        except DataError as e:
            self._skip(str(path), e, f"LiDAR frame {i}")
            return LidarSweep.empty(t)
        xyz = transform_points(c.rig_from_sensor[i], arr[:, 0], arr[:, 1], arr[:, 2])
        return LidarSweep(xyz=xyz, intensity=arr[:, 3], ring=arr[:, 4].astype(np.int16), t=t)

    def boxes_at(self, i: int) -> Boxes:
        """Annotations of the sample of LiDAR record i (the 3 classes), in the rig frame at its time."""
        db = self.db
        anns = self._ann_by_sample.get(self._lidar.sample_tokens[i], [])
        keep, labels = [], []
        for a in anns:
            inst = db.by_token["instance"][a["instance_token"]]
            cat = db.by_token["category"][inst["category_token"]].get("name", "")
            if cat in CATEGORY_TO_CLASS:
                keep.append(a)
                labels.append(CATEGORY_TO_CLASS[cat])
        if not keep:
            return Boxes.empty()
        center = np.asarray([a["translation"] for a in keep], dtype=np.float64)  # checked on open
        wlh = np.asarray([a["size"] for a in keep], dtype=np.float64)
        q = np.asarray([a["rotation"] for a in keep], dtype=np.float64)
        yaw = geometry.yaw_of(geometry.quat_to_rot(q))
        vel = np.stack([self._velocity(a) for a in keep])
        world = Boxes(center=center, size=wlh[:, [1, 0, 2]], yaw=yaw, label=np.asarray(labels),
                      track_id=np.asarray([self._instance_row[a["instance_token"]] for a in keep]),
                      velocity=vel,
                      num_lidar_pts=np.asarray([a.get("num_lidar_pts", -1) for a in keep]),
                      num_radar_pts=np.asarray([a.get("num_radar_pts", -1) for a in keep]))
        rig_from_world = geometry.se3_inv(self._lidar.ego_pose[i])
        out = world.transformed(rig_from_world)
        out.center = geometry.apply(rig_from_world, center).astype(np.float32)
        # heading from the full rotation (the ego pose may pitch / roll): yaw of R_rig_from_world @ R_box
        out.yaw = geometry.yaw_of(rig_from_world[:3, :3] @ geometry.quat_to_rot(q)).astype(np.float32)
        return out

    def _velocity(self, a: dict[str, Any]) -> np.ndarray:
        """Devkit box_velocity (x, y in the world, m/s): centre difference over prev/next; 0 when none."""
        db = self.db
        sa, smp = db.by_token["sample_annotation"], db.by_token["sample"]
        prev = sa.get(a.get("prev", "")) if a.get("prev") else None
        nxt = sa.get(a.get("next", "")) if a.get("next") else None
        first = prev if prev is not None else a
        last = nxt if nxt is not None else a
        if first is last:
            return np.zeros(2)
        dt = (smp[last["sample_token"]]["timestamp"] - smp[first["sample_token"]]["timestamp"]) / 1e6
        if dt <= 0 or (prev is not None and nxt is not None and dt > 2 * _MAX_VEL_DT_S) or \
                ((prev is None or nxt is None) and dt > _MAX_VEL_DT_S):
            return np.zeros(2)
        d = np.asarray(last["translation"][:2], dtype=np.float64) - np.asarray(first["translation"][:2], dtype=np.float64)
        return d / dt

    # ---- radar ---------------------------------------------------------------------------------

    def sweeps_between(self, t0: float, t1: float) -> list[tuple[int, int]]:
        """(channel, sweep) indices of the radar sweeps with t0 < t <= t1."""
        out = []
        lo_us, hi_us = t0 * 1e6, t1 * 1e6
        for ci, c in enumerate(self._radar):
            ts = c.times_us.astype(np.float64)
            lo = int(np.searchsorted(ts, lo_us, side="right"))
            hi = int(np.searchsorted(ts, hi_us, side="right"))
            out.extend((ci, k) for k in range(lo, hi))
        return out

    def radar_between(self, t0: float, t1: float) -> RadarPoints:
        idx = self.sweeps_between(t0, t1)
        idx.sort(key=lambda ck: (self._radar[ck[0]].times_us[ck[1]], ck[0]))  # time order: no sort of points
        arrs, used = [], []
        for ci, k in idx:
            a = self._sweep(ci, k)
            if a is not None and len(a):
                arrs.append(a)
                used.append((ci, k))
        if not arrs:
            return RadarPoints.empty()
        return self._convert(np.concatenate(arrs), used, [len(a) for a in arrs])

    def _sweep(self, ci: int, k: int) -> np.ndarray | None:
        """The parsed (and, with filter_states, filtered) records of one sweep, from the LRU cache or the file."""
        key = (ci, k)
        with self._lock:
            hit = self._cache.get(key)
            if hit is not None:
                self._cache.move_to_end(key)
                return hit
        c = self._radar[ci]
        path = self.db.dataroot / c.files[k]
        if str(path) in self.bad_sweeps:
            return None
        try:
            arr = pcd.read_radar_pcd(path)
        except DataError as e:
            self._skip(str(path), e, f"{c.name} sweep {c.tokens[k]}")
            return None
        if self.filter_states:  # devkit defaults: invalid_state == 0, dyn_prop in 0..6, ambig_state == 3
            dp = arr["dyn_prop"]
            arr = arr[(arr["invalid_state"] == 0) & (dp >= 0) & (dp <= 6) & (arr["ambig_state"] == 3)]
        with self._lock:
            self._cache[key] = arr
            while len(self._cache) > self._cache_size:
                self._cache.popitem(last=False)
        return arr

    def _convert(self, arr: np.ndarray, sweeps: list[tuple[int, int]], counts: list[int]) -> RadarPoints:
        """Records of several sweeps (concatenated, ``counts`` each) -> world-frame RadarPoints, vectorised."""
        W = np.stack([self._radar[ci].world_from_sensor[k] for ci, k in sweeps])
        t = np.asarray([self._radar[ci].times_us[k] / 1e6 for ci, k in sweeps])
        sensor = np.asarray([self._radar[ci].sensor_index for ci, _ in sweeps])
        rep = np.repeat(np.arange(len(sweeps)), counts)
        x, y, z = (arr[f].astype(np.float64) for f in ("x", "y", "z"))
        r2 = np.hypot(x, y)
        safe = np.where(r2 > 0, r2, 1.0)
        ux, uy = np.where(r2 > 0, x / safe, 1.0), np.where(r2 > 0, y / safe, 0.0)
        Wr = W[rep]
        xyz = (Wr[:, :3, 0] * x[:, None] + Wr[:, :3, 1] * y[:, None] + Wr[:, :3, 2] * z[:, None] + Wr[:, :3, 3])
        return RadarPoints(
            xyz=xyz, doppler=arr["vx"] * ux + arr["vy"] * uy, doppler_comp=arr["vx_comp"] * ux + arr["vy_comp"] * uy,
            rcs=arr["rcs"], azimuth=np.arctan2(y, x), elevation=np.arctan2(z, r2), t=t[rep], sensor=sensor[rep])

    def _skip(self, file: str, err: DataError, what: str) -> None:
        if self.on_bad_sweep == "raise":
            raise err
        with self._lock:
            self.bad_sweeps[file] = str(err)
            n = len(self.bad_sweeps)
        warnings.warn(f"scene {self.name!r}: skipped {what} ({err}); {n} bad sweep(s) skipped so far",
                      SkippedSweepWarning, stacklevel=3)

    # ---- extras --------------------------------------------------------------------------------

    def pose_at(self, t: np.ndarray | float) -> np.ndarray:
        track = getattr(self, "_track", None)
        if track is None:
            track = self._track = PoseTrack(self.pose_times, self.pose_matrices)
        out = track.at(t)
        return out[0] if np.ndim(t) == 0 else out

    def key_frames(self) -> np.ndarray:
        """Indices of the frames that are nuScenes key frames (have annotations)."""
        return np.flatnonzero(self.is_key_frame)


def write(seq: Sequence, dataroot: str | Path, version: str = "v1.0-mini", **kw: Any) -> str:
    """Export a Sequence as a nuScenes-format scene (see :mod:`core.sources.nuscenes_writer`); returns its name."""
    from core.sources.nuscenes_writer import write as _write

    return _write(seq, dataroot, version, **kw)
