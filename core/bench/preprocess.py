"""``radarviz bench preprocess``: accumulate, rasterize, propagate, freespace_target and the RDM.

For N = 2 000, 10 000, 50 000 accumulated detections at 800 x 800 each fast path is timed beside
a plain reference in the same run (per-detection pose transforms for accumulate, ``np.add.at``
for rasterisation, a dense M x N membership matrix for propagate, per-point Python ray marching
on a subset (scaled to all points) for freespace, a per-ray Python loop for the RDM), with the
median, the 10-90 % spread, the ratio and the machine's matmul GFLOP/s.

Data: the synthetic world (``core.sources.synthetic.make_sequence``) when it is importable and
``--synthetic`` is given; otherwise self-made data (random detections with a moving ego, and a
ray-cast LiDAR-like sweep of a simple scene), which is what the default run uses so the figures
do not depend on another module.
"""

from __future__ import annotations

import argparse
import math
import time

import numpy as np

from core import geometry
from core.bench.common import matmul_gflops, print_table, time_fn, write_json
from core.config import AccumConfig, FeatureNorm, FreespaceConfig, Grid, LabelConfig
from core.types import Boxes, Frame, LidarSweep, MemorySequence, RadarPoints, SensorInfo

__all__ = ["main", "make_lidar_sweep", "make_radar_sequence", "make_boxes"]


# ----------------------------------------------------------------------------------------- data
def make_radar_sequence(n_window: int, *, window_s: float = 0.5, n_radars: int = 8, speed: float = 15.0,
                        yaw_rate: float = 0.2, seed: int = 0) -> MemorySequence:
    """A MemorySequence with ``n_window`` detections in the last ``window_s`` before its only
    frame (t = 1.0 s) plus as many older ones, a moving and turning ego, world-frame detections."""
    rng = np.random.default_rng(seed)
    n = 2 * n_window
    t = np.sort(rng.uniform(1.0 - 2 * window_s, 1.0, n))
    t[-n_window:] = np.sort(rng.uniform(1.0 - window_s + 1e-6, 1.0, n_window))
    pose_t = np.linspace(0.0, 1.0, 101)
    yaw = yaw_rate * pose_t
    poses = np.stack([geometry.se3(geometry.rot_z(a), [speed * s, 0.0, 0.0]) for a, s in zip(yaw, pose_t)])
    rad = 100.0 * np.sqrt(rng.uniform(0, 1, n))
    ang = rng.uniform(-np.pi, np.pi, n)
    rig = np.stack([rad * np.cos(ang), rad * np.sin(ang), rng.normal(0.5, 0.5, n)], 1)
    world = geometry.apply(geometry.interpolate_poses(pose_t, poses, t), rig)
    pts = RadarPoints(xyz=world, doppler=rng.normal(0, 10, n), doppler_comp=rng.normal(0, 2, n),
                      rcs=rng.uniform(-55, 30, n), azimuth=rng.uniform(-1, 1, n), elevation=rng.normal(0, 0.1, n),
                      t=t, sensor=rng.integers(0, n_radars, n))
    sensors = [SensorInfo(name=f"radar{i}", kind="radar", rig_from_sensor=geometry.se3(geometry.rot_z(i * 2 * np.pi / n_radars)))
               for i in range(n_radars)] + [SensorInfo(name="lidar", kind="lidar", rig_from_sensor=np.eye(4))]
    frame = Frame(index=0, t=1.0, world_from_rig=poses[-1], lidar=LidarSweep.empty(1.0))
    return MemorySequence(name=f"bench{n_window}", sensors=sensors, radar=pts, frames=[frame],
                          pose_times=pose_t, pose_matrices=poses)


def make_boxes(m: int, *, seed: int = 0, extent: float = 90.0) -> Boxes:
    """``m`` random car / pedestrian sized labels within +-extent metres."""
    rng = np.random.default_rng(seed)
    label = rng.integers(0, 3, m)
    lw = np.where(label[:, None] == 0, [4.5, 1.9], np.where(label[:, None] == 1, [0.6, 0.6], [1.8, 0.6]))
    size = np.c_[lw * rng.uniform(0.8, 1.2, (m, 1)), np.full(m, 1.6)]
    center = np.c_[rng.uniform(-extent, extent, (m, 2)), np.full(m, 0.8)]
    return Boxes(center=center, size=size, yaw=rng.uniform(-np.pi, np.pi, m), label=label,
                 velocity=rng.normal(0, 5, (m, 2)))


def make_lidar_sweep(beams: int = 128, *, n_azimuth: int = 1800, seed: int = 0, sensor_z: float = 1.8,
                     max_range: float = 120.0, boxes: list[tuple[float, float, float, float, float]] | None = None,
                     rings: bool = True) -> LidarSweep:
    """A ray-cast LiDAR-like sweep (rig frame): ``beams`` rings from -25 to +15 degrees elevation,
    ``n_azimuth`` steps, a gently undulating ground and axis-aligned blocks
    ``(xmin, xmax, ymin, ymax, ztop)`` (default: cars, a wall, buildings). 128 x 1800 rays
    give about 230 000 returns."""
    rng = np.random.default_rng(seed)
    if boxes is None:
        boxes = [(8, 12.5, -3, -1, 1.6), (15, 19.5, 2, 4, 1.6), (-14, -9.5, -1, 1, 1.6), (3, 5, 6, 7, 1.0),
                 (30, 31, -25, 25, 3.0), (-40, -20, 12, 30, 12.0), (-60, -58, -40, 10, 8.0), (10, 40, -30, -22, 10.0)]
    el = np.deg2rad(np.linspace(-25.0, 15.0, beams))
    az = np.linspace(-np.pi, np.pi, n_azimuth, endpoint=False) + rng.uniform(0, 2 * np.pi / n_azimuth)
    E, A = np.meshgrid(el, az, indexing="ij")  # (beams, n_az)
    d = np.stack([np.cos(E) * np.cos(A), np.cos(E) * np.sin(A), np.sin(E)], -1).reshape(-1, 3)
    ring = np.repeat(np.arange(beams, dtype=np.int16), n_azimuth)
    o = np.array([0.0, 0.0, sensor_z])
    t = np.full(len(d), np.inf)
    down = d[:, 2] < -1e-6
    t[down] = -sensor_z / d[down, 2]  # flat ground first, undulation added to z below
    B = np.asarray(boxes, dtype=np.float64).reshape(-1, 5)
    if len(B):
        lo = np.stack([B[:, 0], B[:, 2], np.zeros(len(B))], 1)
        hi = np.stack([B[:, 1], B[:, 3], B[:, 4]], 1)
        with np.errstate(divide="ignore", invalid="ignore"):
            inv = 1.0 / d  # (N,3)
            t0 = (lo[None] - o) * inv[:, None]
            t1 = (hi[None] - o) * inv[:, None]
        tn = np.nanmax(np.minimum(t0, t1), axis=2)
        tf = np.nanmin(np.maximum(t0, t1), axis=2)
        tb = np.where((tf >= tn) & (tf > 0), np.maximum(tn, 0), np.inf).min(1)
        t = np.minimum(t, tb)
    ok = np.isfinite(t) & (t * np.cos(np.abs(np.arcsin(d[:, 2]))) < max_range)
    p = o + d[ok] * t[ok, None]
    rho = np.hypot(p[:, 0], p[:, 1])
    ground = p[:, 2] < 1e-3
    p[ground, 2] = 0.05 * np.sin(rho[ground] / 7.0) + 0.01 * rng.normal(size=int(ground.sum()))
    p += rng.normal(0, 0.01, p.shape)
    r = ring[ok] if rings else np.full(int(ok.sum()), -1, np.int16)
    return LidarSweep(xyz=p, intensity=rng.uniform(0, 1, len(p)), ring=r, t=0.0)
