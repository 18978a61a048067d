"""The ego vehicle's trajectory: lane following with a smooth speed profile, posed on the ground.

The rig origin sits on the ground under the rear axle (as nuScenes' ego frame); x forward,
y left, z up. Pitch and roll follow the ground sampled under the wheels (so bumps are smoothed).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from core.sources.synthetic.road import Road

WHEELBASE_HALF = 1.5  # m, half the distance between the ground samples along the heading
TRACK_HALF = 0.8  # m, half the distance across


@dataclass(frozen=True)
class SpeedProfile:
    """Along-road position x(t) = x0 + dir * (u0 t + amp/omega (cos phase - cos(omega t + phase))).

    Speed u0 + amp sin(omega t + phase) (m/s along x) never drops below u0 - amp > 0.
    """

    x0: float
    u0: float
    amp: float
    omega: float
    phase: float

    def x(self, t: np.ndarray) -> np.ndarray:
        t = np.asarray(t, dtype=np.float64)
        return self.x0 + self.u0 * t + self.amp / self.omega * (np.cos(self.phase) - np.cos(self.omega * t + self.phase))


@dataclass(frozen=True)
class Ego:
    profile: SpeedProfile
    lane_d: float  # lateral offset of the ego lane (m, road coordinates)


def make_ego(road: Road, rng: np.random.Generator) -> Ego:
    if road.kind == "urban":
        u0, amp = rng.uniform(8.0, 11.0), rng.uniform(0.8, 2.0)
        lane = road.lane_center(0, +1)
    else:
        u0, amp = rng.uniform(24.0, 28.0), rng.uniform(1.0, 2.5)
        lane = road.lane_center(1, +1)
    prof = SpeedProfile(x0=0.0, u0=float(u0), amp=float(amp), omega=float(2 * np.pi / rng.uniform(12.0, 20.0)),
                        phase=float(rng.uniform(0, 2 * np.pi)))
    return Ego(profile=prof, lane_d=float(lane))


def frame_on_ground(road: Road, x: np.ndarray, y: np.ndarray, yaw: np.ndarray) -> np.ndarray:
    """Poses (N,4,4) world_from_body for bodies at (x, y) heading yaw resting on the ground."""
    x, y, yaw = (np.asarray(a, dtype=np.float64).reshape(-1) for a in (x, y, yaw))
    c, s = np.cos(yaw), np.sin(yaw)
    fx, fy = x + WHEELBASE_HALF * c, y + WHEELBASE_HALF * s
    bx, by = x - WHEELBASE_HALF * c, y - WHEELBASE_HALF * s
    lx, ly = x - TRACK_HALF * s, y + TRACK_HALF * c
    rx, ry = x + TRACK_HALF * s, y - TRACK_HALF * c
    h = road.height(np.concatenate([fx, bx, lx, rx]), np.concatenate([fy, by, ly, ry])).reshape(4, -1)
    fwd = np.stack([c, s, (h[0] - h[1]) / (2 * WHEELBASE_HALF)], -1)
    left = np.stack([-s, c, (h[2] - h[3]) / (2 * TRACK_HALF)], -1)
    fwd /= np.linalg.norm(fwd, axis=-1, keepdims=True)
    up = np.cross(fwd, left)
    up /= np.linalg.norm(up, axis=-1, keepdims=True)
    left = np.cross(up, fwd)
    T = np.zeros((len(x), 4, 4))
    T[:, :3, 0], T[:, :3, 1], T[:, :3, 2] = fwd, left, up
    T[:, 0, 3], T[:, 1, 3], T[:, 2, 3] = x, y, h.mean(0)
    T[:, 3, 3] = 1.0
    return T


def ego_poses(road: Road, ego: Ego, t: np.ndarray) -> np.ndarray:
    """world_from_rig (N,4,4) at times t (s), evaluated analytically (no interpolation)."""
    x = ego.profile.x(np.atleast_1d(t))
    y = road.to_world(x, ego.lane_d)
    return frame_on_ground(road, x, y, road.heading(x))


def ego_x_span(ego: Ego, t0: float, t1: float) -> tuple[float, float]:
    ts = np.linspace(t0, t1, 64)
    xs = ego.profile.x(ts)
    return float(xs.min()), float(xs.max())
