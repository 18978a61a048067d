"""The synthetic drive as a :class:`core.types.MemorySequence`: radar up front, LiDAR frames lazily.

Radar of the whole drive is simulated when the sequence is made (one time-sorted RadarPoints in
the world frame, so ``radar_between`` is a searchsorted slice). Frames (LiDAR sweep, labels,
drivable polygons) are built on first access with a per-frame random stream, so the result does
not depend on the access order, and kept in memory (and in ``cache_dir`` when given).
"""

from __future__ import annotations

import hashlib
import os
import threading
from collections import OrderedDict
from concurrent.futures import ThreadPoolExecutor
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt

from core.errors import DataError
from core.fsio import atomic_path
from core.sources.synthetic.labels import RADAR_WINDOW_S, drivable_polygons, make_labels
from core.sources.synthetic.lidar import PRESETS, LidarPreset, simulate_lidar
from core.sources.synthetic.radar import RIG_MODELS, RadarModel, SweepDetections, simulate_sweeps
from core.sources.synthetic.rigs import RIGS, doppler_interval, make_rig, sweep_times
from core.sources.synthetic.world import RADAR_LEAD_S, SCENARIOS, World, build_world, rng_for
from core.types import Boxes, Frame, LidarSweep, MemorySequence, RadarPoints, SensorInfo

FRAME_RATE_HZ = 10.0
POSE_RATE_HZ = 100.0
CACHE_VERSION = 1
_EPS_T = 1e-3
MAX_FRAMES_IN_MEMORY = 256  # LRU bound (~1 MB per 32-beam frame, ~4 MB per 128-beam frame); settable per sequence
_BATCH = 32  # radar sweeps simulated together (fixed: the random streams depend on it)


def generate_radar(world: World, sensors: list[SensorInfo], model: RadarModel, t_start: float,
                   t_end: float, rig: str | None = None) -> tuple[RadarPoints, np.ndarray, np.ndarray]:
    """All radar sweeps of the drive in (t_start, t_end]: world-frame detections sorted by time (with
    their ``provenance``), the world object id of each detection's source (-1: surface clutter or
    false alarm; a ghost: the mirrored object) and the reflector id of each ghost (-1 otherwise).
    rig: the rig name, for each radar's unambiguous doppler interval (None: the model's)."""
    radars = [i for i, s in enumerate(sensors) if s.kind == "radar"]
    prng = rng_for(world.seed, world.scenario, 5)
    phases = {i: float(prng.uniform(0.0, 1.0 / sensors[i].rate_hz)) for i in radars}
    parts: list[tuple[int, np.ndarray, SweepDetections]] = []
    for si in radars:
        s = sensors[si]
        times = sweep_times(s, t_start, t_end, phases[si])
        if len(times) == 0:
            continue
        m_s = model
        if rig is not None:
            v_min, v_max = doppler_interval(rig, s.name)
            m_s = replace(model, v_min=v_min, v_max=v_max)
        T = world.ego_poses(times) @ s.rig_from_sensor
        Tp = world.ego_poses(times + _EPS_T) @ s.rig_from_sensor
        Tm = world.ego_poses(times - _EPS_T) @ s.rig_from_sensor
        vel = (Tp[:, :3, 3] - Tm[:, :3, 3]) / (2 * _EPS_T)
        model_rng = rng_for(world.seed, world.scenario, 10, si)
        for b0 in range(0, len(times), _BATCH):
            sl = slice(b0, b0 + _BATCH)
            boxes, bsw = world.boxes_batch(times[sl], T[sl, :3, 3], s.max_range_m)
            det = simulate_sweeps(boxes, bsw, T[sl], vel[sl], s, m_s, model_rng, road=world.road)
            parts.append((si, times[sl][det.sweep], det))
    if not parts:
        return RadarPoints.empty(), np.zeros(0, np.int64), np.zeros(0, np.int64)
    t_all = np.concatenate([p[1] for p in parts])
    sensor = np.concatenate([np.full(len(p[2]), p[0], np.uint8) for p in parts])
    cat = {k: np.concatenate([getattr(p[2], k) for p in parts]) for k in
           ("xyz", "doppler", "doppler_comp", "rcs", "azimuth", "elevation", "oid", "provenance", "via")}
    order = np.lexsort((sensor, t_all))
    pts = RadarPoints(xyz=cat["xyz"][order], doppler=cat["doppler"][order], doppler_comp=cat["doppler_comp"][order],
                      rcs=cat["rcs"][order], azimuth=cat["azimuth"][order], elevation=cat["elevation"][order],
                      t=t_all[order], sensor=sensor[order], provenance=cat["provenance"][order])
    return pts, cat["oid"][order], cat["via"][order]


def world_fingerprint() -> str:
    """A digest of this package's code (every module of the synthetic world): caches of generated or
    prepared data keyed by it are not reused once the world changes."""
    global _FINGERPRINT
    if _FINGERPRINT is None:
        h = hashlib.sha1()
        for f in sorted(Path(__file__).resolve().parent.glob("*.py")):
            h.update(f.name.encode())
            h.update(f.read_bytes())
        _FINGERPRINT = h.hexdigest()[:12]
    return _FINGERPRINT


_FINGERPRINT: str | None = None


def _atomic_savez(path: Path, **arrays: npt.ArrayLike) -> None:
    with atomic_path(path) as tmp, open(tmp, "wb") as f:  # a file object: no ".npz" appended
        # allow_pickle: the default, named so that no array of the mapping can be taken for it
        np.savez(f, allow_pickle=True, **arrays)


def _load_npz(path: Path) -> dict[str, np.ndarray] | None:
    try:
        with np.load(path, allow_pickle=False) as z:
            return {k: z[k] for k in z.files}
    except (OSError, ValueError, KeyError, EOFError):  # corrupt / partial cache: regenerate
        return None


class SyntheticSequence(MemorySequence):
    """A MemorySequence whose frames are simulated on first access (thread-safe) and cached.

    Extra attributes: ``world`` (the generating World), ``radar_oid`` (N,) source object id of
    each detection (-1 surface clutter and false alarms; a ghost: the object it mirrors),
    ``radar_via`` (N,) the reflector's object id of each ghost (-1 otherwise; provenance is
    ``radar.provenance``), ``lidar_preset``, ``cache_path`` (or None),
    ``max_frames_in_memory`` (LRU bound on built frames kept in memory; evicted frames come back
    from ``cache_path`` or are rebuilt identically).
    """

    def __init__(self, *, name: str, sensors: list[SensorInfo], radar: RadarPoints, radar_oid: np.ndarray,
                 radar_via: np.ndarray, world: World, frame_times: np.ndarray, pose_times: np.ndarray, pose_matrices: np.ndarray,
                 lidar_preset: LidarPreset, cache_path: Path | None = None) -> None:
        self.world = world
        self.radar_oid = radar_oid
        self.radar_via = radar_via
        self.lidar_preset = lidar_preset
        self.cache_path = cache_path
        self._frame_times = np.asarray(frame_times, dtype=np.float64)
        self._frames: OrderedDict[int, Frame] = OrderedDict()
        self.max_frames_in_memory = MAX_FRAMES_IN_MEMORY
        self._lock = threading.Lock()
        self._frame_locks = [threading.Lock() for _ in range(len(self._frame_times))]
        super().__init__(name=name, sensors=sensors, radar=radar, frames=[], pose_times=pose_times,
                         pose_matrices=pose_matrices)

    def __post_init__(self) -> None:
        self.times = self._frame_times

    def __getstate__(self) -> dict:  # picklable for worker processes (locks are recreated)
        state = self.__dict__.copy()
        state.pop("_lock", None)
        state.pop("_frame_locks", None)
        return state

    def __setstate__(self, state: dict) -> None:
        self.__dict__.update(state)
        self._lock = threading.Lock()
        self._frame_locks = [threading.Lock() for _ in range(len(self._frame_times))]

    def __repr__(self) -> str:
        return f"SyntheticSequence({self.name!r}, frames={len(self)}, detections={len(self.radar)})"

    def __eq__(self, other: object) -> bool:
        return self is other

    __hash__ = object.__hash__

    @property
    def lidar_sensor(self) -> SensorInfo:
        return next(s for s in self.sensors if s.kind == "lidar")

    def frame(self, i: int) -> Frame:
        with self._lock:
            f = self._frames.get(i)
            if f is not None:
                self._frames.move_to_end(i)
                return f
        with self._frame_locks[i]:
            with self._lock:
                f = self._frames.get(i)
            if f is None:
                f = self._load_frame(i) or self._build_frame(i)
                with self._lock:
                    self._frames[i] = f
                    while len(self._frames) > max(1, int(self.max_frames_in_memory)):
                        self._frames.popitem(last=False)  # least recently used; reloaded or rebuilt on demand
        return f

    def materialize(self, workers: int | None = None) -> "SyntheticSequence":
        """Build (or load) every frame now, on ``workers`` threads (default: up to 2; numpy releases
        the GIL in the heavy array work). Frames have their own random streams, so the result does
        not depend on the number of workers. Returns self."""
        n = workers if workers is not None else min(2, os.cpu_count() or 1)
        if n <= 1 or len(self) < 4:
            for i in range(len(self)):
                self.frame(i)
        else:
            with ThreadPoolExecutor(max_workers=n) as pool:
                list(pool.map(self.frame, range(len(self))))
        return self

    # ----- building ---------------------------------------------------------------------------
    def _build_frame(self, i: int) -> Frame:
        t = float(self.times[i])
        pose = self.world.ego_poses(np.array([t]))[0]
        boxes = self.world.boxes_at(t, near_xy=pose[:3, 3], radius=self.lidar_preset.max_range_m + 10.0)
        lidar, _ = simulate_lidar(self.world.road, boxes, pose, self.lidar_sensor, self.lidar_preset,
                                  rng_for(self.world.seed, self.world.scenario, 20, i), t)
        win = self.radar_between(t - RADAR_WINDOW_S, t + RADAR_WINDOW_S)
        labels = make_labels(boxes, pose, lidar, win.xyz.astype(np.float64), win.t, t)
        drivable = drivable_polygons(self.world.road, pose)
        frame = Frame(index=i, t=t, world_from_rig=pose, lidar=lidar, boxes=labels, drivable=drivable)
        self._save_frame(frame)
        return frame

    def _frame_path(self, i: int) -> Path | None:
        return None if self.cache_path is None else self.cache_path / f"frame_{i:05d}.npz"

    def _save_frame(self, f: Frame) -> None:
        path = self._frame_path(f.index)
        if path is None:
            return
        b, drivable = f.boxes, f.drivable
        assert b is not None and drivable is not None  # every synthetic frame is labelled and has its road
        lens = np.array([len(p) for p in drivable], np.int64)
        poly = np.concatenate(drivable, 0) if drivable else np.zeros((0, 2))
        try:
            _atomic_savez(path, t=np.float64(f.t), pose=f.world_from_rig, xyz=f.lidar.xyz, intensity=f.lidar.intensity,
                          ring=f.lidar.ring, center=b.center, size=b.size, yaw=b.yaw, label=b.label,
                          track_id=b.track_id, velocity=b.velocity, num_lidar_pts=b.num_lidar_pts,
                          num_radar_pts=b.num_radar_pts, poly=poly, poly_len=lens)
        except OSError:
            pass  # a read-only cache is not fatal: the frame stays in memory

    def _load_frame(self, i: int) -> Frame | None:
        path = self._frame_path(i)
        if path is None or not path.exists():
            return None
        z = _load_npz(path)
        if z is None:
            return None
        lidar = LidarSweep(xyz=z["xyz"], intensity=z["intensity"], ring=z["ring"], t=float(z["t"]))
        boxes = Boxes(center=z["center"], size=z["size"], yaw=z["yaw"], label=z["label"], track_id=z["track_id"],
                      velocity=z["velocity"], num_lidar_pts=z["num_lidar_pts"], num_radar_pts=z["num_radar_pts"])
        cuts = np.cumsum(z["poly_len"])[:-1]
        drivable = [p for p in np.split(z["poly"], cuts)] if len(z["poly_len"]) else []
        return Frame(index=i, t=float(z["t"]), world_from_rig=z["pose"], lidar=lidar, boxes=boxes, drivable=drivable)


def _check(scenario: str, seed: Any, duration_s: Any, rig: str, lidar_beams: Any) -> tuple[int, float, int]:
    """The checked seed, duration (s) and beam count of user-given source parameters (DataError otherwise)."""
    if scenario not in SCENARIOS:
        raise DataError(f"synthetic source: scenario {scenario!r} is not one of {list(SCENARIOS)}")
    if rig not in RIGS:
        raise DataError(f"synthetic source: rig {rig!r} is not one of {list(RIGS)}")
    if isinstance(lidar_beams, bool) or not isinstance(lidar_beams, (int, np.integer)) or int(lidar_beams) not in PRESETS:
        raise DataError(f"synthetic source: lidar_beams {lidar_beams!r} is not one of {sorted(PRESETS)}")
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or not 0 <= int(seed) < 2**32:
        raise DataError(f"synthetic source: seed {seed!r} must be an integer in [0, 2**32)")
    try:
        d = float(duration_s)
    except (TypeError, ValueError):
        raise DataError(f"synthetic source: duration_s {duration_s!r} is not a number") from None
    if not np.isfinite(d) or not 0.1 <= d <= 600.0:
        raise DataError(f"synthetic source: duration_s {duration_s!r} must be between 0.1 and 600 seconds")
    return int(seed), d, int(lidar_beams)


def cache_key(scenario: str, seed: int, duration_s: float, rig: str, lidar_beams: int) -> str:
    """Folder name of one drive's cache: its parameters and the world's code fingerprint."""
    return f"synthetic_{scenario}_seed{seed}_{duration_s:g}s_{rig}_l{lidar_beams}_v{CACHE_VERSION}_{world_fingerprint()}"


def make_sequence(scenario: str = "urban", seed: int = 0, duration_s: float = 20.0, rig: str = "paper8",
                  lidar_beams: int = 32, cache_dir: str | Path | None = None) -> SyntheticSequence:
    """The seeded synthetic drive (see docs/synthetic.md).

    scenario "urban" | "highway"; seed: same seed, bitwise identical data; duration_s: seconds of
    frames (10 Hz LiDAR frames at t = 0, 0.1, ...; radar starts 0.6 s earlier so the first frame
    has a full accumulation window); rig "paper8" | "nuscenes5"; lidar_beams 32 | 128.
    cache_dir: radar and frames are stored there as npz (keyed by the parameters) and reloaded.
    Bad parameters -> DataError.
    """
    seed, duration_s, lidar_beams = _check(scenario, seed, duration_s, rig, lidar_beams)
    sensors = make_rig(rig, lidar_beams)
    world = build_world(scenario, seed, duration_s)
    n_frames = max(int(round(duration_s * FRAME_RATE_HZ)), 1)
    frame_times = np.arange(n_frames, dtype=np.float64) / FRAME_RATE_HZ
    t_start, t_end = -RADAR_LEAD_S, float(frame_times[-1]) + 0.1
    n_pose = int(round((t_end - t_start + 1.0) * POSE_RATE_HZ)) + 1
    pose_times = np.round(t_start - 0.5 + np.arange(n_pose) / POSE_RATE_HZ, 9)
    pose_matrices = world.ego_poses(pose_times)
    key = cache_key(scenario, seed, duration_s, rig, lidar_beams)
    cache_path = None
    cached: tuple[RadarPoints, np.ndarray, np.ndarray] | None = None
    if cache_dir is not None:
        cache_path = Path(cache_dir) / key
        try:
            cache_path.mkdir(parents=True, exist_ok=True)
        except OSError as e:
            raise DataError(f"cannot create the synthetic cache folder: {e}", path=cache_path) from e
        z = _load_npz(cache_path / "radar.npz") if (cache_path / "radar.npz").exists() else None
        if z is not None:
            cached = (RadarPoints(xyz=z["xyz"], doppler=z["doppler"], doppler_comp=z["doppler_comp"], rcs=z["rcs"],
                                  azimuth=z["azimuth"], elevation=z["elevation"], t=z["t"], sensor=z["sensor"],
                                  provenance=z["provenance"]), z["oid"], z["via"])
    if cached is not None:
        radar, oid, via = cached
    else:
        radar, oid, via = generate_radar(world, sensors, RIG_MODELS[rig], t_start, t_end, rig)
        assert radar.provenance is not None  # the synthetic world knows where every detection comes from
        if cache_path is not None:
            try:
                _atomic_savez(cache_path / "radar.npz", xyz=radar.xyz, doppler=radar.doppler,
                              doppler_comp=radar.doppler_comp, rcs=radar.rcs, azimuth=radar.azimuth,
                              elevation=radar.elevation, t=radar.t, sensor=radar.sensor, oid=oid,
                              provenance=radar.provenance, via=via)
            except OSError:
                pass
    name = f"synthetic-{scenario}-seed{seed}-{rig}-l{lidar_beams}"
    return SyntheticSequence(name=name, sensors=sensors, radar=radar, radar_oid=oid, radar_via=via, world=world,
                             frame_times=frame_times, pose_times=pose_times, pose_matrices=pose_matrices,
                             lidar_preset=PRESETS[lidar_beams], cache_path=cache_path)


__all__ = ["make_sequence", "SyntheticSequence", "generate_radar", "cache_key", "world_fingerprint"]
