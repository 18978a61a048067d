"""LiDAR sweeps by ray casting: boxes (objects, buildings, poles, rails, walls) and a height-field ground.

Presets: 32 beams like a VLP-32C (-25..+15 deg, dense near the horizon, 1800 azimuth steps)
and 128 beams like an OS-128 (-22.5..+22.5 deg uniform, 2048 steps). The sweep is taken at one
instant (no rolling shutter). Ring 0 is the lowest beam.

Ground: for every azimuth column the ground profile is sampled along the ray's ground track at
geometric distances; the elevation angle of the ground seen from the sensor, accumulated with a
running maximum, is monotonic, so the first ground hit of every beam is one ``searchsorted``
(then linear interpolation between the samples). Kerbs, camber, bumps and slopes come from
``Road.height``.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

import numpy as np

from core import geometry
from core.sources.synthetic.objects import BoxTable
from core.sources.synthetic.raycast import cast_grid, grid_dirs
from core.sources.synthetic.road import SURFACE_INTENSITY, Road
from core.types import LidarSweep, SensorInfo

_VLP32 = np.array([-25.0, -15.639, -11.31, -8.843, -7.254, -6.148, -5.333, -4.667, -4.0, -3.667, -3.333, -3.0,
                   -2.667, -2.333, -2.0, -1.667, -1.333, -1.0, -0.667, -0.333, 0.0, 0.333, 0.667, 1.0, 1.333,
                   1.667, 2.333, 3.333, 4.667, 7.0, 10.333, 15.0])


@dataclass(frozen=True, eq=False)  # hashed by identity (the presets are singletons)
class LidarPreset:
    name: str
    elevations_deg: np.ndarray  # (B,) ascending
    n_azimuth: int
    max_range_m: float = 120.0
    range_sigma_m: float = 0.02
    dropout: float = 0.02  # fraction of returns lost at random

    @property
    def beams(self) -> int:
        return len(self.elevations_deg)

    @property
    def elevations(self) -> np.ndarray:
        return np.deg2rad(self.elevations_deg)

    @property
    def azimuths(self) -> np.ndarray:
        step = 2 * np.pi / self.n_azimuth
        return -np.pi + (np.arange(self.n_azimuth) + 0.5) * step


PRESETS = {
    32: LidarPreset("vlp32", _VLP32, 1800),
    128: LidarPreset("os128", np.linspace(-22.5, 22.5, 128), 2048),
}

_N_GROUND = 128
_SHARE = 2  # azimuth columns per ground profile
_GROUND_R = np.geomspace(0.5, 130.0, _N_GROUND)


def _ground_hits(road: Road, o: np.ndarray, R: np.ndarray, az: np.ndarray, dirs_w: np.ndarray,
                 share: int = _SHARE) -> np.ndarray:
    """Range along every ray (B, C) to the ground (inf: no hit). o sensor origin (world), R world_from_sensor.

    One ground profile serves ``share`` neighbouring azimuth columns (0.4 deg apart for 32 beams);
    the hit point itself is always on the ray's own line.
    """
    B, C = dirs_w.shape[:2]
    P = C // share
    az_p = az[: P * share].reshape(P, share).mean(1)
    hz = np.stack([np.cos(az_p), np.sin(az_p), np.zeros_like(az_p)], -1) @ R.T  # profile dirs in world
    alpha = np.arctan2(hz[:, 1], hz[:, 0])  # (P,)
    r32 = _GROUND_R.astype(np.float32)
    # (J, P) layout: the running maximum along distance is then one vectorised pass per sample
    px = np.float32(o[0]) + r32[:, None] * np.cos(alpha).astype(np.float32)[None, :]
    py = np.float32(o[1]) + r32[:, None] * np.sin(alpha).astype(np.float32)[None, :]
    # float32 throughout (SIMD transcendental functions); angles good to ~1e-7 rad
    phi_t = np.arctan2(road.height(px, py) - np.float32(o[2]), r32[:, None])  # (J, P) ground elevation angle
    cm = np.maximum.accumulate(phi_t, axis=0).T.astype(np.float64)  # (P, J), non-decreasing per row
    phi = phi_t.T.astype(np.float64)
    eps = np.arcsin(np.clip(dirs_w[..., 2], -1, 1).astype(np.float32)).astype(np.float64)  # (B, C) world elevation
    prof = np.minimum(np.arange(C) // share, P - 1)  # (C,) profile of each column
    keys = (cm + 4.0 * np.arange(P)[:, None]).reshape(-1)
    # queries column by column (beams ascending): nearly sorted, so the search walks the keys in order
    q = (eps.T + 4.0 * prof[:, None]).reshape(-1)
    j = np.searchsorted(keys, q, side="left").reshape(C, B).T - prof[None, :] * _N_GROUND
    hit = j < _N_GROUND
    jj = np.clip(j, 1, _N_GROUND - 1)
    flat = phi.reshape(-1)
    base = prof[None, :] * _N_GROUND
    pa, pb = flat[base + jj - 1], flat[base + jj]
    f = np.clip((eps - pa) / np.where(pb - pa > 1e-12, pb - pa, 1e-12), 0.0, 1.0)
    r = _GROUND_R[jj - 1] + f * (_GROUND_R[jj] - _GROUND_R[jj - 1])
    r = np.where(j <= 0, _GROUND_R[0], r)
    return np.where(hit, r / np.maximum(np.sqrt(1.0 - dirs_w[..., 2] ** 2), 1e-6), np.inf)


@functools.lru_cache(maxsize=4)
def _preset_dirs(preset: LidarPreset) -> np.ndarray:
    d = grid_dirs(preset.azimuths, preset.elevations)
    d.setflags(write=False)
    return d


def simulate_lidar(road: Road, boxes: BoxTable, world_from_rig: np.ndarray, sensor: SensorInfo,
                   preset: LidarPreset, rng: np.random.Generator, t: float) -> tuple[LidarSweep, np.ndarray]:
    """One sweep in the rig frame at time t, plus the world object id hit by each point (-1: ground)."""
    T_ws = np.asarray(world_from_rig) @ sensor.rig_from_sensor
    R, o = T_ws[:3, :3], T_ws[:3, 3]
    az, el = preset.azimuths, preset.elevations
    B, C = len(el), len(az)
    # boxes within range, into the sensor frame
    diag = np.linalg.norm(boxes.size[:, :2], axis=1) / 2
    near = np.hypot(boxes.center[:, 0] - o[0], boxes.center[:, 1] - o[1]) - diag < preset.max_range_m
    bx = boxes.select(near)
    dirs = _preset_dirs(preset)  # (B, C, 3) sensor frame
    dirs_w = dirs @ R.T
    t_box, id_box = cast_grid(az, el, R, bx.center - o, bx.yaw, bx.size / 2, preset.max_range_m,
                              dirs_w=dirs_w.reshape(-1, 3).astype(np.float32))
    t_gnd = _ground_hits(road, o, R, az, dirs_w).reshape(-1)
    use_box = t_box < t_gnd
    rng_t = np.where(use_box, t_box, t_gnd)
    keep = np.isfinite(rng_t) & (rng_t < preset.max_range_m) & (rng.uniform(size=B * C) >= preset.dropout)
    noise = preset.range_sigma_m * rng.standard_normal(size=B * C, dtype=np.float32)
    idx = np.nonzero(keep)[0]
    d_w = dirs_w.reshape(-1, 3)[idx]
    p_w = o + d_w * rng_t[idx][:, None]
    ib = use_box[idx]
    # ground hits come from sampled profiles: put them exactly on the surface (a few cm at most)
    g = ~ib
    p_w[g, 2] = road.height(p_w[g, 0], p_w[g, 1])
    p_w += d_w * noise[idx][:, None]
    p_s = (p_w - o) @ R
    inten = np.empty(len(idx))
    hit_oid = np.full(len(idx), -1, np.int64)
    hit_oid[ib] = bx.oid[id_box[idx[ib]]]
    inten[ib] = bx.intensity[id_box[idx[ib]]]
    surf = road.surface(p_w[~ib, 0], p_w[~ib, 1])
    inten[~ib] = SURFACE_INTENSITY[surf]
    inten = np.clip(inten * rng.uniform(0.8, 1.2, size=len(idx)), 0.0, 1.0)
    p_rig = geometry.apply(sensor.rig_from_sensor, p_s)
    ring = (idx // C).astype(np.int16)
    return LidarSweep(xyz=p_rig.astype(np.float32), intensity=inten.astype(np.float32), ring=ring, t=float(t)), hit_oid
