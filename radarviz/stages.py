"""The per-frame stage functions the Pipeline calls: core's, with small stand-ins only while a core
module is not there yet (the project is built in parallel). Each stand-in is marked FALLBACK.

Everything here is a pure function of numpy records and frozen config sections.
"""

from __future__ import annotations

import importlib
from dataclasses import dataclass

import numpy as np

from core import geometry
from core.config import AccumConfig, FeatureNorm, FreespaceConfig, Grid, LabelConfig
from core.types import Boxes, LidarSweep, RadarPoints, Sequence

__all__ = ["accumulate_all", "rasterize", "propagate", "ground_mask", "freespace_target", "rdm_for",
           "using_fallbacks", "Propagation"]


def _core(module: str, name: str):
    try:
        return getattr(importlib.import_module(module), name)
    except (ImportError, AttributeError):
        return None


def using_fallbacks() -> list[str]:
    """Names of the stages that currently run a stand-in instead of core's function."""
    want = [("core.preprocess", "accumulate_all"), ("core.preprocess", "rasterize"),
            ("core.labels", "propagate"), ("core.labels", "ground_mask"), ("core.labels", "freespace_target"),
            ("core.rdm", "RadialDistanceMap")]
    return [n for m, n in want if _core(m, n) is None]


def accumulate_all(seq: Sequence, index: int, cfg: AccumConfig) -> tuple[RadarPoints, np.ndarray]:
    """Detections of the window before frame ``index`` in the rig frame at frame time, before the RCS
    cut, and the kept mask (N,) bool of the cut."""
    fn = _core("core.preprocess", "accumulate_all")
    if fn is not None:
        pts, kept = fn(seq, index, cfg)
        return pts, np.asarray(kept, bool)
    # FALLBACK: world -> rig at the frame time, age = frame time - capture time
    frame = seq[index]
    pts = seq.radar_between(frame.t - cfg.window_s, frame.t)
    rig_from_world = geometry.se3_inv(frame.world_from_rig)
    out = pts.select(slice(None))
    out.xyz = geometry.apply(rig_from_world, pts.xyz.astype(np.float64)).astype(np.float32)
    out.age = (frame.t - pts.t).astype(np.float32)
    return out, pts.rcs >= cfg.rcs_min_dbsm


def rasterize(points: RadarPoints, grid: Grid, norm: FeatureNorm, doppler: str = "comp"):
    """(features (5,H,W) f32 in [0,1], count (H,W) i32)."""
    fn = _core("core.preprocess", "rasterize")
    if fn is not None:
        return fn(points, grid, norm, doppler=doppler)
    # FALLBACK: mean of min/max-normalised features per pixel
    H = W = grid.size_px
    r, c = grid.xy_to_rc(points.xyz[:, 0], points.xyz[:, 1])
    r, c = np.floor(r).astype(int), np.floor(c).astype(int)
    ok = (r >= 0) & (r < H) & (c >= 0) & (c < W)
    flat = r[ok] * W + c[ok]
    count = np.bincount(flat, minlength=H * W)
    feats = np.zeros((5, H * W), np.float32)
    dop = points.doppler_comp if doppler == "comp" else points.doppler
    age = points.age if points.age is not None else np.zeros(len(points), np.float32)
    for k, (v, (lo, hi)) in enumerate(zip((dop, points.elevation, points.rcs, points.azimuth, age),
                                          (norm.doppler, norm.elevation, norm.rcs, norm.azimuth, norm.age))):
        vn = np.clip((v[ok] - lo) / (hi - lo), 0, 1)
        s = np.bincount(flat, weights=vn, minlength=H * W)
        feats[k] = np.where(count > 0, s / np.maximum(count, 1), 0)
    return feats.reshape(5, H, W), count.reshape(H, W).astype(np.int32)


@dataclass
class Propagation:
    """FALLBACK stand-in of core.labels.propagate.Propagation (same fields)."""

    kept: np.ndarray
    reason: np.ndarray
    radar_count: np.ndarray


def propagate(boxes: Boxes, points: RadarPoints, cfg: LabelConfig):
    """Propagation(kept (M,), reason (M,) u8: 0 kept, 1 too few, 2 kept far, 3 ignored, 4 invalid, radar_count)."""
    fn = _core("core.labels", "propagate")
    if fn is not None:
        return fn(boxes, points, cfg)
    inside = geometry.points_in_boxes(points.xyz, boxes.center, boxes.size, boxes.yaw, use_z=False,
                                      margin=cfg.box_margin_m)
    n = inside.sum(1).astype(np.int32)
    far = np.hypot(boxes.center[:, 0], boxes.center[:, 1]) > cfg.filter_range_m
    reason = np.where(far, 2, np.where(n >= cfg.min_radar_points, 0, 1)).astype(np.uint8)
    return Propagation(kept=reason != 1, reason=reason, radar_count=n)


def ground_mask(lidar: LidarSweep, cfg: FreespaceConfig) -> np.ndarray:
    fn = _core("core.labels", "ground_mask")
    if fn is not None:
        return np.asarray(fn(lidar, cfg), bool)
    return lidar.xyz[:, 2] < cfg.ground_max_height_m  # FALLBACK: flat ground at z = 0


def freespace_target(lidar: LidarSweep, boxes: Boxes | None, grid: Grid, cfg: FreespaceConfig,
                     drivable=None) -> np.ndarray:
    """uint8 (H,W) on the head grid: 0 free, 1 occupied, 2 unobserved, 3 partial."""
    fn = _core("core.labels", "freespace_target")
    if fn is not None:
        return fn(lidar, boxes if boxes is not None else Boxes.empty(), grid, cfg, drivable=drivable)
    # FALLBACK: cells with obstacle LiDAR returns occupied, cells nearer than the nearest hit along
    # 360 coarse rays free, the rest unobserved.
    H = grid.size_px
    out = np.full((H, H), 2, np.uint8)
    obs = lidar.xyz[(lidar.xyz[:, 2] > cfg.obstacle_min_height_m) & (lidar.xyz[:, 2] < cfg.obstacle_max_height_m)]
    yy, xx = grid.rc_to_xy(*np.meshgrid(np.arange(H), np.arange(H), indexing="ij"))
    ang = np.arctan2(yy, xx)
    rng = np.hypot(xx, yy)
    nb = 360
    ray = ((ang + np.pi) / (2 * np.pi) * nb).astype(int) % nb
    hit = np.full(nb, grid.extent_m)
    if len(obs):
        a = ((np.arctan2(obs[:, 1], obs[:, 0]) + np.pi) / (2 * np.pi) * nb).astype(int) % nb
        np.minimum.at(hit, a, np.hypot(obs[:, 0], obs[:, 1]))
    out[rng < hit[ray]] = 0
    r, c = grid.xy_to_rc(obs[:, 0], obs[:, 1])
    r, c = r.astype(int), c.astype(int)
    ok = (r >= 0) & (r < H) & (c >= 0) & (c < H)
    out[r[ok], c[ok]] = 1
    return out


class _FallbackRDM:
    """FALLBACK RadialDistanceMap: nearest-neighbour polar sampling from the grid centre."""

    def __init__(self, grid: Grid, n_angles: int, ref_xy=(0.0, 0.0)):
        self.grid, self.n = grid, n_angles
        self.angles = np.arange(n_angles) * 2 * np.pi / n_angles - np.pi
        self.bin_m = grid.res
        self.max_range = grid.extent_m
        rr = np.arange(int(self.max_range / self.bin_m)) * self.bin_m + self.bin_m / 2
        x = ref_xy[0] + np.cos(self.angles)[:, None] * rr[None]
        y = ref_xy[1] + np.sin(self.angles)[:, None] * rr[None]
        r, c = grid.xy_to_rc(x, y)
        self._r = np.clip(r.astype(int), 0, grid.size_px - 1)
        self._c = np.clip(c.astype(int), 0, grid.size_px - 1)

    def polar(self, p_occ: np.ndarray) -> np.ndarray:
        return p_occ[self._r, self._c]

    def __call__(self, p_occ: np.ndarray, threshold: float) -> np.ndarray:
        pol = self.polar(p_occ) >= threshold
        first = np.where(pol.any(1), pol.argmax(1), pol.shape[1])
        return np.minimum(first * self.bin_m, self.max_range).astype(np.float32)


def rdm_for(grid: Grid, n_angles: int):
    """A RadialDistanceMap over ``grid`` (the free-space head grid) with rays from the ego."""
    cls = _core("core.rdm", "RadialDistanceMap")
    if cls is None:
        return _FallbackRDM(grid, n_angles)
    return cls(grid, n_angles, ref_xy=(0.0, 0.0))
