"""The tiny world: a short, deterministic in-memory drive on the ``nuscenes5`` rig, for tests and benchmarks.

Not the simulated world (:func:`core.sources.synthetic.make_sequence`): random points and boxes with the
right structure, on the same sensors (:func:`core.sources.synthetic.rigs.make_rig`) - per-sensor radar
sweeps at their own rates, a curving ego path, moving labelled boxes, radar columns consistent with the
sensor geometry (azimuth = atan2(y, x) in the sensor frame, doppler_comp = doppler + the sensor's own
radial speed). Generated in well under a second.
"""

from __future__ import annotations

import numpy as np

from core import geometry
from core.sources.synthetic.rigs import make_rig
from core.types import Boxes, Frame, LidarSweep, MemorySequence, RadarPoints

__all__ = ["tiny_sequence"]


def _ego(t: np.ndarray, speed: float, yaw_rate: float) -> np.ndarray:
    yaw = yaw_rate * t
    if abs(yaw_rate) < 1e-9:
        x, y = speed * t, np.zeros_like(t)
    else:
        x = speed / yaw_rate * np.sin(yaw)
        y = speed / yaw_rate * (1 - np.cos(yaw))
    T = np.zeros((len(t), 4, 4))
    T[:, :3, :3] = geometry.rot_z(yaw)
    T[:, 0, 3], T[:, 1, 3], T[:, 2, 3] = x + 100.0, y - 50.0, 0.0
    T[:, 3, 3] = 1
    return T


def tiny_sequence(duration_s: float = 2.0, *, seed: int = 0, lidar_hz: float = 10.0, lidar_points: int = 500,
                  radar_points: int = 40, n_boxes: int = 4, speed: float = 8.0, yaw_rate: float = 0.15,
                  name: str = "tiny", t0: float = 0.0) -> MemorySequence:
    """A short drive: the 5 radars of the nuscenes5 rig (13-14 Hz, staggered), its LiDAR sampled at ``lidar_hz``
    with rings, labelled boxes at every LiDAR frame (3 classes, tracks moving at constant velocity in the world)."""
    rng = np.random.default_rng(seed)
    sensors = make_rig("nuscenes5", beams=32)
    pose_t = t0 + np.arange(0.0, duration_s + 0.05, 0.02)
    poses = _ego(pose_t - t0, speed, yaw_rate)
    seq_stub = MemorySequence("stub", sensors, RadarPoints.empty(), [], pose_t, poses)

    # Radar sweeps.
    parts = []
    for si, s in enumerate(sensors[:5]):
        ts = t0 + 0.013 * si + np.arange(0.0, duration_s, 1 / s.rate_hz)
        for t in ts:
            n = int(rng.integers(radar_points // 2, radar_points + 1))
            rng_m = rng.uniform(2, 80, n)
            az = rng.uniform(-1.0, 1.0, n)
            el = rng.uniform(-0.1, 0.1, n)
            p_s = np.stack([rng_m * np.cos(el) * np.cos(az), rng_m * np.cos(el) * np.sin(az), rng_m * np.sin(el)], 1)
            T = seq_stub.pose_at(t) @ s.rig_from_sensor
            p_w = geometry.apply(T, p_s)
            comp = rng.normal(0, 3, n) * (rng.random(n) < 0.3)
            # sensor velocity (world) -> its radial component along each line of sight
            dt = 1e-3
            v_w = (geometry.apply(seq_stub.pose_at(t + dt) @ s.rig_from_sensor, p_s * 0)[0]
                   - geometry.apply(seq_stub.pose_at(t - dt) @ s.rig_from_sensor, p_s * 0)[0]) / (2 * dt)
            u_w = geometry.apply_rot(T, p_s / np.linalg.norm(p_s, axis=1, keepdims=True))
            doppler = comp - u_w @ v_w
            # keep azimuth/elevation exactly consistent with the float32 sensor-frame point
            parts.append(RadarPoints(xyz=p_w, doppler=doppler, doppler_comp=comp, rcs=rng.uniform(-20, 30, n),
                                     azimuth=np.arctan2(p_s[:, 1], p_s[:, 0]),
                                     elevation=np.arctan2(p_s[:, 2], np.hypot(p_s[:, 0], p_s[:, 1])),
                                     t=np.full(n, t), sensor=np.full(n, si)))
    radar = RadarPoints.concat(parts)

    # Tracks in the world: start positions around the path, constant velocities.
    start = geometry.apply(poses[0], np.stack([rng.uniform(5, 40, n_boxes), rng.uniform(-10, 10, n_boxes),
                                               np.full(n_boxes, 0.8)], 1))
    vel = rng.normal(0, 3, (n_boxes, 2))
    label = np.arange(n_boxes) % 3
    size = np.array([[4.5, 1.9, 1.6], [0.7, 0.7, 1.8], [1.8, 0.6, 1.7]])[label]
    yaw_w = np.arctan2(vel[:, 1], vel[:, 0])

    frames = []
    lidar_t = t0 + np.arange(0.0, duration_s, 1 / lidar_hz)
    lidar_T = sensors[5].rig_from_sensor
    for i, t in enumerate(lidar_t):
        W = seq_stub.pose_at(t)
        n = lidar_points
        p_l = rng.normal(0, 15, (n, 3)) * [1, 1, 0.1]
        xyz = geometry.apply(lidar_T, p_l)
        c = start.copy()
        c[:, :2] += vel * (t - t0)
        b_world = Boxes(center=c, size=size, yaw=yaw_w, label=label, track_id=np.arange(n_boxes) * 7 + 3,
                        velocity=vel, num_lidar_pts=rng.integers(0, 200, n_boxes),
                        num_radar_pts=rng.integers(0, 20, n_boxes))
        boxes = b_world.transformed(geometry.se3_inv(W))
        frames.append(Frame(index=i, t=float(t), world_from_rig=W,
                            lidar=LidarSweep(xyz=xyz, intensity=rng.uniform(0, 100, n),
                                             ring=rng.integers(0, 32, n), t=float(t)),
                            boxes=boxes))
    return MemorySequence(name, sensors, radar, frames, pose_t, poses)
