"""One nuScenes scene as a :class:`core.types.Sequence` (what it holds is described in :mod:`core.sources.nuscenes`)."""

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
from core.sources.nuscenes import pcd
from core.sources.nuscenes.tables import Tables
from core.sources.poses import PoseTrack, transform_points
from core.types import Boxes, Frame, LidarSweep, RadarPoints, SensorInfo, Sequence

__all__ = ["load", "scenes", "NuScenesSequence", "CATEGORY_TO_CLASS", "RADAR_CHANNELS", "LIDAR_CHANNEL"]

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
        """Index the scene's samples, radar and LiDAR channels, ego poses and annotations (tables only)."""
        sample_recs = [s for s in self.db.rows["sample"] if s["scene_token"] == self.scene_token]
        if not sample_recs:
            raise DataError(f"scene {self.name!r} has no samples", path=self.db.path("sample"))
        self.db.check("sample", sample_recs)
        self._samples = {s["token"] for s in sample_recs}
        by_channel, modality = self._records_by_channel()
        radar_names = [c for c in RADAR_CHANNELS if c in by_channel]
        radar_names += [s["channel"] for s in self.db.rows["sensor"] if s.get("modality") == "radar"
                        and s.get("channel") in by_channel and s.get("channel") not in radar_names]
        if LIDAR_CHANNEL not in by_channel:
            lidars = [c for c, m in modality.items() if m == "lidar"]
            if not lidars:
                raise DataError(f"scene {self.name!r} has no LiDAR sample_data (frames are LiDAR times)",
                                path=self.db.path("sample_data"))
            lidar_name = lidars[0]
        else:
            lidar_name = LIDAR_CHANNEL
        self._index_channels(radar_names, lidar_name, by_channel)
        self._index_annotations()

    def _records_by_channel(self) -> tuple[dict[str, list[dict[str, Any]]], dict[str, str]]:
        """The scene's radar and LiDAR sample_data by channel (each record used is checked), channel -> modality.

        Foreign keys are checked on open (Tables); every other key used is checked here, per record used."""
        db = self.db
        calib, sensor = db.by_token["calibrated_sensor"], db.by_token["sensor"]
        by_channel: dict[str, list[dict[str, Any]]] = {}
        modality: dict[str, str] = {}
        for sd in db.rows["sample_data"]:
            if sd["sample_token"] not in self._samples:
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
        return by_channel, modality

    def _index_channels(self, radar_names: list[str], lidar_name: str,
                        by_channel: dict[str, list[dict[str, Any]]]) -> None:
        db = self.db
        calib = db.by_token["calibrated_sensor"]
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
            kind: Literal["radar", "lidar"] = "lidar" if ch == lidar_name else "radar"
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

    def _index_annotations(self) -> None:
        """Annotations by sample (with what the box velocity reads of their neighbours); instance rows as track ids."""
        db = self.db
        self._ann_by_sample: dict[str, list[dict[str, Any]]] = {}
        anns = [a for a in db.rows["sample_annotation"] if a["sample_token"] in self._samples]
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
        out: list[tuple[int, int]] = []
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

