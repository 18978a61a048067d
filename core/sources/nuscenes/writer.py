"""Export any :class:`core.types.Sequence` as a nuScenes-format scene that the official devkit can open.

``write(seq, dataroot, version)`` adds one scene to ``<dataroot>/<version>/`` (creating the 13 tables
or appending to existing ones), with point files under ``samples/`` (key frames) and ``sweeps/``:

* every frame becomes a LIDAR_TOP sample_data (``.pcd.bin``, points moved rig -> LiDAR frame with the
  sequence's LiDAR extrinsic); key frames every ``key_interval_s`` (0.5 s, nuScenes' 2 Hz) become
  samples carrying the frame's boxes as sample_annotations; the other frames are sweeps whose
  ``sample_token`` is the following sample (the last sample after the last key frame);
* each radar sweep (one per distinct (sensor, time) in ``radar_between``) becomes a RADAR_* sample_data,
  a binary PCD v0.7 with the 18 fields, points in the sensor frame (world -> sensor with the pose at
  the sweep time), vx, vy = doppler * (cos az, sin az) and vx_comp, vy_comp likewise from doppler_comp,
  so the reader's radial components give doppler and doppler_comp back; states that pass the
  devkit's filters (invalid_state 0, ambig_state 3, dyn_prop 0 moving / 1 stationary);
* one ego_pose per sample_data at its time, one calibrated_sensor per sensor of the scene, a log,
  a map record (every log in its log_tokens) with a small PNG mask, the category / attribute /
  visibility vocabularies. Timestamps are integer microseconds: round(t * 1e6) + ``epoch_us``.
"""

from __future__ import annotations

import hashlib
import json
import struct
import zlib
from pathlib import Path
from typing import Any

import numpy as np

from core import geometry
from core.errors import DataError
from core.fsio import atomic_write
from core.sources.nuscenes import pcd
from core.sources.nuscenes.tables import TABLES
from core.types import Sequence

__all__ = ["write", "CATEGORIES", "CLASS_TO_CATEGORY"]

CATEGORIES: tuple[str, ...] = (
    "human.pedestrian.adult", "human.pedestrian.child", "human.pedestrian.wheelchair",
    "human.pedestrian.stroller", "human.pedestrian.personal_mobility", "human.pedestrian.police_officer",
    "human.pedestrian.construction_worker", "animal", "vehicle.car", "vehicle.motorcycle", "vehicle.bicycle",
    "vehicle.bus.bendy", "vehicle.bus.rigid", "vehicle.truck", "vehicle.construction",
    "vehicle.emergency.ambulance", "vehicle.emergency.police", "vehicle.trailer", "movable_object.barrier",
    "movable_object.trafficcone", "movable_object.pushable_pullable", "movable_object.debris",
    "static_object.bicycle_rack",
)
CLASS_TO_CATEGORY = {0: "vehicle.car", 1: "human.pedestrian.adult", 2: "vehicle.bicycle"}
_ATTRIBUTES = ("vehicle.moving", "vehicle.stopped", "vehicle.parked", "cycle.with_rider", "cycle.without_rider",
               "pedestrian.sitting_lying_down", "pedestrian.standing", "pedestrian.moving")
_VISIBILITY = (("1", "v0-40"), ("2", "v40-60"), ("3", "v60-80"), ("4", "v80-100"))


def _tok(*parts: Any) -> str:
    return hashlib.md5("/".join(str(p) for p in parts).encode()).hexdigest()


def _png(width: int = 4, height: int = 4) -> bytes:
    """A tiny valid greyscale PNG (the map mask the devkit expects to exist)."""
    def chunk(kind: bytes, data: bytes) -> bytes:
        return struct.pack(">I", len(data)) + kind + data + struct.pack(">I", zlib.crc32(kind + data) & 0xFFFFFFFF)
    raw = b"".join(b"\x00" + b"\xff" * width for _ in range(height))
    return (b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", struct.pack(">IIBBBBB", width, height, 8, 0, 0, 0, 0))
            + chunk(b"IDAT", zlib.compress(raw)) + chunk(b"IEND", b""))


def _pose_rec(token: str, T: np.ndarray, ts: int) -> dict[str, Any]:
    return {"token": token, "timestamp": int(ts), "rotation": [float(v) for v in geometry.rot_to_quat(T[:3, :3])],
            "translation": [float(v) for v in T[:3, 3]]}


def _channel_name(name: str, kind: str) -> str:
    up = name.upper()
    if kind == "lidar":
        return "LIDAR_TOP"
    return up if up.startswith("RADAR_") else f"RADAR_{up}"


def _key_frames(times: np.ndarray, interval: float) -> np.ndarray:
    """Frame indices nearest to t0, t0 + interval, ... (unique, ascending)."""
    if len(times) == 0:
        return np.zeros(0, int)
    targets = np.arange(times[0], times[-1] + 1e-6, interval)
    idx = np.abs(times[None, :] - targets[:, None]).argmin(1)
    return np.unique(idx)


def _load_existing(folder: Path) -> dict[str, list[dict[str, Any]]]:
    tables: dict[str, list[dict[str, Any]]] = {}
    for name in TABLES:
        p = folder / f"{name}.json"
        if p.exists():
            try:
                tables[name] = json.loads(p.read_text())
            except (json.JSONDecodeError, OSError) as e:
                raise DataError(f"cannot append to an unreadable table: {e}", path=p) from None
        else:
            tables[name] = []
    return tables


def write(seq: Sequence, dataroot: str | Path, version: str = "v1.0-mini", *, scene_name: str | None = None,
          key_interval_s: float = 0.5, epoch_us: int = 0, location: str = "synthetic",
          vehicle: str = "radarviz") -> str:
    """Add ``seq`` as one scene to the nuScenes folder ``dataroot`` (created if needed). Returns the scene name.

    The scene is named ``scene_name`` or ``seq.name``; a scene of that name already there is a DataError.
    Point files are written first (atomic, not fsync'ed one by one); the 13 tables, which make the scene
    exist, are written last and durably.
    """
    root = Path(dataroot)
    folder = root / version
    folder.mkdir(parents=True, exist_ok=True)
    tb = _load_existing(folder)
    name = str(scene_name or seq.name)
    if any(s.get("name") == name for s in tb["scene"]):
        raise DataError(f"scene {name!r} already exists; pick another scene_name", path=folder / "scene.json")
    w = _SceneWriter(seq, root, folder, tb, name, int(epoch_us))
    have_cat = _vocabularies(tb)
    w.sensors()
    log_tok = w.log_and_map(location, vehicle)
    keys = _key_frames(np.asarray(seq.times, dtype=np.float64), key_interval_s)
    if len(keys) == 0:
        raise DataError(f"sequence {seq.name!r} has no frames to export")
    w.samples(keys)
    pending = w.lidar_frames(keys, have_cat)
    w.radar_sweeps()
    w.chain_sample_data()
    tb["scene"].append({"token": w.scene_tok, "log_token": log_tok, "nbr_samples": len(keys),
                        "first_sample_token": w.sample_tok[0], "last_sample_token": w.sample_tok[-1], "name": name,
                        "description": f"exported by radarviz from sequence {seq.name!r}"})
    _finish_instances(tb, pending)
    texts = {}
    for t in TABLES:  # all serialised before any is replaced: a refused table leaves the folder as it was
        try:
            texts[t] = json.dumps(tb[t], separators=(",", ":"), allow_nan=False)
        except ValueError:
            raise DataError(f"sequence {seq.name!r} has NaN or inf values that would go into {t}.json (nothing "
                            "written to the tables)", path=folder) from None
    for t in TABLES:
        atomic_write(folder / f"{t}.json", texts[t])
    return name


def _vocabularies(tb: dict[str, list[dict[str, Any]]]) -> dict[str, str]:
    """Add the category / attribute / visibility records not there yet (shared across scenes); -> category tokens."""
    have_cat = {c["name"]: c["token"] for c in tb["category"]}
    for c in CATEGORIES:
        if c not in have_cat:
            tok = _tok("category", c)
            tb["category"].append({"token": tok, "name": c, "description": c})
            have_cat[c] = tok
    have_attr = {a["name"] for a in tb["attribute"]}
    for a in _ATTRIBUTES:
        if a not in have_attr:
            tb["attribute"].append({"token": _tok("attribute", a), "name": a, "description": a})
    have_vis = {v["token"] for v in tb["visibility"]}
    for tok, level in _VISIBILITY:
        if tok not in have_vis:
            tb["visibility"].append({"token": tok, "level": level, "description": f"visibility {level}"})
    return have_cat


class _SceneWriter:
    """The records of one scene being added to the tables ``tb``; tokens are namespaced by the scene name."""

    def __init__(self, seq: Sequence, root: Path, folder: Path, tb: dict[str, list[dict[str, Any]]], name: str,
                 epoch_us: int) -> None:
        self.seq, self.root, self.folder, self.tb, self.S, self.epoch_us = seq, root, folder, tb, name, epoch_us
        self.file_tag = "".join(ch if ch.isalnum() or ch in "-_" else "_" for ch in name)
        self.scene_tok = _tok(name, "scene")
        self.channels: dict[int, str] = {}  # sensor index (-1: the LiDAR the sequence lacks) -> channel
        self.calib_tok: dict[int, str] = {}
        self.sample_data: list[dict[str, Any]] = []

    def ts_of(self, t: float) -> int:
        return int(round(float(t) * 1e6)) + self.epoch_us

    def sensors(self) -> None:
        """One sensor per channel (shared across scenes) and one calibrated_sensor per sensor of the scene."""
        seq, tb = self.seq, self.tb
        radar_idx = [i for i, s in enumerate(seq.sensors) if s.kind == "radar"]
        lidar_idx = [i for i, s in enumerate(seq.sensors) if s.kind == "lidar"]
        self.rig_from_lidar = seq.sensors[lidar_idx[0]].rig_from_sensor if lidar_idx else np.eye(4)
        self.lidar_sensor = lidar_idx[0] if lidar_idx else -1
        sensor_tok = {s["channel"]: s["token"] for s in tb["sensor"]}
        todo = [(i, seq.sensors[i].name, seq.sensors[i].kind, seq.sensors[i].rig_from_sensor)
                for i in radar_idx + lidar_idx[:1]]
        if not lidar_idx:
            todo.append((-1, "LIDAR_TOP", "lidar", np.eye(4)))
        for i, sname, kind, T in todo:
            ch = _channel_name(sname, kind)
            if ch in self.channels.values():
                raise DataError(f"two sensors map to nuScenes channel {ch!r}; rename one", path=self.folder)
            self.channels[i] = ch
            if ch not in sensor_tok:
                sensor_tok[ch] = _tok("sensor", ch)
                tb["sensor"].append({"token": sensor_tok[ch], "channel": ch, "modality": kind})
            self.calib_tok[i] = _tok(self.S, "calibrated_sensor", ch)
            tb["calibrated_sensor"].append({"token": self.calib_tok[i], "sensor_token": sensor_tok[ch],
                                            "translation": [float(v) for v in T[:3, 3]],
                                            "rotation": [float(v) for v in geometry.rot_to_quat(T[:3, :3])],
                                            "camera_intrinsic": []})

    def log_and_map(self, location: str, vehicle: str) -> str:
        """The scene's log, in the map of its location (a small PNG mask written where it is missing)."""
        tb = self.tb
        log_tok = _tok(self.S, "log")
        tb["log"].append({"token": log_tok, "logfile": self.file_tag, "vehicle": vehicle,
                          "date_captured": "2026-01-01", "location": location})
        maps = [m for m in tb["map"] if location in m.get("filename", "") or m.get("category") == "semantic_prior"]
        if maps:
            maps[0].setdefault("log_tokens", []).append(log_tok)
        else:
            mtok = _tok("map", location)
            tb["map"].append({"token": mtok, "log_tokens": [log_tok], "category": "semantic_prior",
                              "filename": f"maps/{mtok}.png"})
        for m in tb["map"]:
            mp = self.root / m["filename"]
            if not mp.exists():
                mp.parent.mkdir(parents=True, exist_ok=True)
                atomic_write(mp, _png())
        return log_tok

    def samples(self, keys: np.ndarray) -> None:
        times = np.asarray(self.seq.times, dtype=np.float64)
        self.sample_tok = [_tok(self.S, "sample", int(k)) for k in keys]
        self.sample_ts = np.asarray([self.ts_of(float(times[k])) for k in keys], dtype=np.int64)
        for j in range(len(keys)):
            self.tb["sample"].append({"token": self.sample_tok[j], "timestamp": int(self.sample_ts[j]),
                                      "scene_token": self.scene_tok,
                                      "prev": self.sample_tok[j - 1] if j > 0 else "",
                                      "next": self.sample_tok[j + 1] if j + 1 < len(keys) else ""})

    def owning_sample(self, ts: int) -> str:
        """The first sample at or after ``ts`` (us); the last sample after the last key frame."""
        j = int(np.searchsorted(self.sample_ts, ts, side="left"))
        return self.sample_tok[min(j, len(self.sample_tok) - 1)]

    def add_sd(self, ch: str, sensor_i: int, k: int, ts: int, world_from_rig: np.ndarray, is_key: bool,
               filename: str, sample: str) -> None:
        tok = _tok(self.S, "sample_data", ch, k)
        ep = _tok(self.S, "ego_pose", ch, k)
        self.tb["ego_pose"].append(_pose_rec(ep, world_from_rig, ts))
        self.sample_data.append({
            "token": tok, "sample_token": sample, "ego_pose_token": ep,
            "calibrated_sensor_token": self.calib_tok[sensor_i], "timestamp": int(ts),
            "fileformat": filename.rsplit(".", 1)[-1] if not filename.endswith(".pcd.bin") else "pcd",
            "is_key_frame": bool(is_key), "height": 0, "width": 0, "filename": filename,
            "prev": "", "next": "", "_ch": ch})

    def lidar_frames(self, keys: np.ndarray, have_cat: dict[str, str]) -> dict[str, dict[str, Any]]:
        """Every frame as a LIDAR_TOP sample_data with its point file; key frames carry the annotations.

        -> the instances (with their annotations) seen, for :func:`_finish_instances`."""
        seq = self.seq
        key_set = {int(k): j for j, k in enumerate(keys)}
        pending: dict[str, dict[str, Any]] = {}
        lidar_from_rig = geometry.se3_inv(self.rig_from_lidar)
        for i in range(len(seq)):
            fr = seq[i]
            ts = self.ts_of(fr.t)
            is_key = i in key_set
            fname = f"{'samples' if is_key else 'sweeps'}/LIDAR_TOP/{self.file_tag}__LIDAR_TOP__{ts}.pcd.bin"
            lid = fr.lidar
            pcd.write_lidar_bin(self.root / fname, geometry.apply(lidar_from_rig, lid.xyz.astype(np.float64)),
                                lid.intensity, lid.ring, fsync=False)
            sample = self.sample_tok[key_set[i]] if is_key else self.owning_sample(ts)
            self.add_sd("LIDAR_TOP", self.lidar_sensor, i, ts, np.asarray(fr.world_from_rig, np.float64), is_key,
                        fname, sample)
            if is_key and fr.boxes is not None:
                _add_annotations(self.tb, self.S, sample, fr, have_cat, pending)
        return pending

    def radar_sweeps(self) -> None:
        """Each radar sweep (distinct sensor and time) as a RADAR_* sample_data with its PCD file."""
        seq = self.seq
        times = np.asarray(seq.times, dtype=np.float64)
        lo = min(float(times[0]), float(np.min(seq.pose_times))) - 3600.0
        hi = max(float(times[-1]), float(np.max(seq.pose_times))) + 3600.0
        radar = seq.radar_between(lo, hi)
        if not len(radar):
            return
        radar = radar.select(np.lexsort((radar.t, radar.sensor)))
        grp = np.flatnonzero(np.r_[True, (np.diff(radar.sensor.astype(int)) != 0) | (np.diff(radar.t) != 0), True])
        per_channel: dict[int, list[tuple[int, int, float]]] = {}
        for a, b in zip(grp[:-1], grp[1:]):
            per_channel.setdefault(int(radar.sensor[a]), []).append((int(a), int(b), float(radar.t[a])))
        for si, sweeps in per_channel.items():
            if si not in self.channels or seq.sensors[si].kind != "radar":
                raise DataError(f"radar points name sensor {si}, which is not a radar of sequence {seq.name!r}")
            ch = self.channels[si]
            sw_ts = np.asarray([self.ts_of(t) for _, _, t in sweeps], dtype=np.int64)
            # key radar sweep per sample: the one nearest the sample time
            key_sw = set(np.abs(sw_ts[None, :] - self.sample_ts[:, None]).argmin(1).tolist())
            poses = seq.pose_at(np.asarray([t for _, _, t in sweeps]))
            for k, (a, b, _) in enumerate(sweeps):
                sensor_from_world = geometry.se3_inv(poses[k] @ seq.sensors[si].rig_from_sensor)
                rec = _radar_records(radar, a, b, sensor_from_world)
                ts = int(sw_ts[k])
                is_key = k in key_sw
                fname = f"{'samples' if is_key else 'sweeps'}/{ch}/{self.file_tag}__{ch}__{ts}.pcd"
                pcd.write_radar_pcd(self.root / fname, rec, fsync=False)
                self.add_sd(ch, si, k, ts, poses[k], is_key, fname, self.owning_sample(ts))

    def chain_sample_data(self) -> None:
        """prev / next links per channel in time order, then the records go into the table."""
        by_ch: dict[str, list[dict[str, Any]]] = {}
        for sd in self.sample_data:
            by_ch.setdefault(sd.pop("_ch"), []).append(sd)
        for recs in by_ch.values():
            recs.sort(key=lambda r: r["timestamp"])
            for j, r in enumerate(recs):
                r["prev"] = recs[j - 1]["token"] if j > 0 else ""
                r["next"] = recs[j + 1]["token"] if j + 1 < len(recs) else ""
        self.tb["sample_data"].extend(self.sample_data)


def _radar_records(radar: Any, a: int, b: int, sensor_from_world: np.ndarray) -> np.ndarray:
    """World-frame radar points a:b -> (b-a,) records of the 18-field layout in the sensor frame.

    vx, vy = doppler * (cos az, sin az), vx_comp, vy_comp likewise; states pass the devkit's filters."""
    p_s = geometry.apply(sensor_from_world, radar.xyz[a:b].astype(np.float64)).astype(np.float32)
    rec = np.zeros(b - a, dtype=pcd.RADAR_DTYPE)
    rec["x"], rec["y"], rec["z"] = p_s[:, 0], p_s[:, 1], p_s[:, 2]
    az = np.arctan2(p_s[:, 1].astype(np.float64), p_s[:, 0].astype(np.float64))
    ca, sa = np.cos(az), np.sin(az)
    d, dc = radar.doppler[a:b].astype(np.float64), radar.doppler_comp[a:b].astype(np.float64)
    rec["vx"], rec["vy"] = d * ca, d * sa
    rec["vx_comp"], rec["vy_comp"] = dc * ca, dc * sa
    rec["rcs"] = radar.rcs[a:b]
    rec["dyn_prop"] = np.where(np.abs(dc) > 0.5, 0, 1)
    rec["id"] = np.arange(b - a) % 32768
    rec["is_quality_valid"] = 1
    rec["ambig_state"] = 3
    rec["invalid_state"] = 0
    return rec


def _add_annotations(tb: dict[str, list], S: str, sample: str, fr: Any, have_cat: dict[str, str],
                     pending: dict[str, dict[str, Any]]) -> None:
    b = fr.boxes.transformed(np.asarray(fr.world_from_rig, np.float64))
    center = geometry.apply(np.asarray(fr.world_from_rig, np.float64), fr.boxes.center.astype(np.float64))
    # box rotation in the world: the ego's full rotation (it may pitch / roll) times the yaw in the rig frame
    R_box = np.asarray(fr.world_from_rig, np.float64)[:3, :3] @ geometry.rot_z(fr.boxes.yaw.astype(np.float64))
    for j in range(len(b)):
        tid = int(b.track_id[j])
        inst_key = f"track{tid}" if tid >= 0 else f"frame{fr.index}box{j}"
        itok = _tok(S, "instance", inst_key)
        label = int(b.label[j])
        if label not in CLASS_TO_CATEGORY:
            continue
        inst = pending.setdefault(itok, {"token": itok, "category_token": have_cat[CLASS_TO_CATEGORY[label]],
                                                    "_anns": [], "_order": tid if tid >= 0 else 10**12 + len(pending)})
        l, w, h = (float(v) for v in b.size[j])
        atok = _tok(S, "sample_annotation", fr.index, j)
        ann = {"token": atok, "sample_token": sample, "instance_token": itok, "visibility_token": "4",
               "attribute_tokens": [], "translation": [float(v) for v in center[j]], "size": [w, l, h],
               "rotation": [float(v) for v in geometry.rot_to_quat(R_box[j])],
               "prev": "", "next": "", "num_lidar_pts": int(b.num_lidar_pts[j]),
               "num_radar_pts": int(b.num_radar_pts[j])}
        inst["_anns"].append(ann)


def _finish_instances(tb: dict[str, list], pending: dict[str, dict[str, Any]]) -> None:
    insts = sorted(pending.values(), key=lambda r: r["_order"])
    for inst in insts:
        anns = inst.pop("_anns")
        inst.pop("_order")
        for j, a in enumerate(anns):
            a["prev"] = anns[j - 1]["token"] if j > 0 else ""
            a["next"] = anns[j + 1]["token"] if j + 1 < len(anns) else ""
        inst.update(nbr_annotations=len(anns), first_annotation_token=anns[0]["token"],
                    last_annotation_token=anns[-1]["token"])
        tb["instance"].append(inst)
        tb["sample_annotation"].extend(anns)
