"""Slow, obvious implementations of the library's vectorised hot paths, for tests and benchmarks only.

Each one computes what its fast counterpart computes (the tests compare them, the benchmarks time them)
with plain Python loops, ``np.add.at`` or a dense brute force. Production code never imports this module.

=============================  ===========================================================
reference                      fast counterpart
=============================  ===========================================================
accumulate_reference           :func:`core.preprocess.accumulate`
rasterize_reference            :func:`core.preprocess.rasterize`
count_in_boxes_reference       :func:`core.labels.propagate.count_in_boxes`
freespace_reference            :func:`core.labels.freespace.freespace_target` (rays only)
rdm_reference                  :class:`core.rdm.RadialDistanceMap`
cast_reference                 :func:`core.sources.synthetic.raycast.cast_grid`
read_radar_pcd_naive           :func:`core.sources.nuscenes.pcd.read_radar_pcd`
=============================  ===========================================================
"""

from __future__ import annotations

import math
import struct
from pathlib import Path
from typing import Literal

import numpy as np

from core import geometry
from core.config import AccumConfig, FeatureNorm, FreespaceConfig, Grid
from core.labels.freespace import FREE, OCCUPIED, UNOBSERVED, ray_profile
from core.preprocess.bev import _check as _check_points
from core.preprocess.bev import normalized_features, pixel_index
from core.sources.nuscenes.pcd import _split_header
from core.types import LidarSweep, RadarPoints, Sequence

__all__ = ["accumulate_reference", "rasterize_reference", "count_in_boxes_reference", "freespace_reference",
           "rdm_reference", "cast_reference", "read_radar_pcd_naive"]


def accumulate_reference(seq: Sequence, index: int, cfg: AccumConfig) -> RadarPoints:
    """Plain version: one 4x4 product per detection in a Python loop."""
    t = float(seq.times[index])
    pts = seq.radar_between(t - cfg.window_s, t)
    T = geometry.se3_inv(seq.pose_at(t))
    xyz = np.empty((len(pts), 3), np.float32)
    for i in range(len(pts)):
        xyz[i] = (T @ np.append(pts.xyz[i].astype(np.float64), 1.0))[:3]
    out = pts.select(slice(None))
    out.xyz = xyz
    out.age = (t - pts.t).astype(np.float32)
    return out.select(out.rcs >= cfg.rcs_min_dbsm)


def rasterize_reference(points: RadarPoints, grid: Grid, norm: FeatureNorm = FeatureNorm(),
                        doppler: Literal["comp", "raw"] = "comp") -> tuple[np.ndarray, np.ndarray]:
    """The same result as rasterize with ``np.add.at`` (the plain scatter)."""
    _check_points(points, doppler)
    n = grid.size_px
    sums = np.zeros((5, n * n), dtype=np.float64)
    count = np.zeros(n * n, dtype=np.int64)
    if len(points.xyz):
        flat, valid = pixel_index(points.xyz[:, :2], grid)
        feats = normalized_features(points, norm, doppler)[:, valid]
        flat = flat[valid]
        np.add.at(count, flat, 1)
        for k in range(5):
            np.add.at(sums[k], flat, feats[k])
    mean = np.divide(sums, count, out=np.zeros_like(sums), where=count > 0)
    return mean.astype(np.float32).reshape(5, n, n), count.astype(np.int32).reshape(n, n)


def count_in_boxes_reference(xy: np.ndarray, center: np.ndarray, size: np.ndarray, yaw: np.ndarray,
                             margin: float = 0.0) -> np.ndarray:
    """Dense brute force: the full (M, N) membership matrix of core.geometry.points_in_boxes, summed."""
    xy = np.asarray(xy, dtype=np.float64).reshape(-1, 2)
    xy = xy[np.isfinite(xy).all(1)]
    pts = np.concatenate([xy, np.zeros((len(xy), 1))], 1)
    return geometry.points_in_boxes(pts, center, size, yaw, use_z=False, margin=margin).sum(1)


def freespace_reference(lidar: LidarSweep, grid: Grid, cfg: FreespaceConfig = FreespaceConfig(),
                        max_points: int | None = None) -> np.ndarray:
    """Plain per-point ray marching.

    For every obstacle point (the first ``max_points`` only), march from the origin to it in half-cell
    steps marking cells free, then mark its cell occupied. Returns uint8 (H,W) with 0 free,
    1 occupied, 2 never touched.
    """
    n = grid.size_px
    out = np.full((n, n), UNOBSERVED, np.uint8)
    prof = ray_profile(lidar, cfg)
    pts = lidar.xyz[prof["obstacle"], :2].astype(np.float64)
    if max_points is not None:
        pts = pts[:max_points]
    step = grid.res / 2
    for x, y in pts:
        d = float(np.hypot(x, y))
        k = int(d / step)
        for i in range(k):
            u = i * step / d
            r, c = grid.xy_to_rc(x * u, y * u)
            r, c = int(r), int(c)
            if 0 <= r < n and 0 <= c < n and out[r, c] != OCCUPIED:
                out[r, c] = FREE
        r, c = grid.xy_to_rc(x, y)
        if 0 <= r < n and 0 <= c < n:
            out[int(r), int(c)] = OCCUPIED
    return out


def rdm_reference(p_occ: np.ndarray, grid: Grid, threshold: float = 0.5, n_angles: int = 720,
                  ref_xy: tuple[float, float] = (0.0, 0.0), bin_m: float | None = None,
                  oversample: int = 8) -> np.ndarray:
    """Plain per-ray Python loop: march sample by sample until the pixel under the sample reaches the
    threshold or the ray leaves the grid. -> (n_angles,) metres."""
    p = np.asarray(p_occ)
    n = grid.size_px
    E, res = grid.extent_m, grid.res
    step = (grid.res if bin_m is None else float(bin_m)) / oversample
    out = np.zeros(n_angles, np.float32)
    for k in range(n_angles):
        a = 2.0 * np.pi * k / n_angles
        ca, sa = np.cos(a), np.sin(a)
        j = 0
        while True:
            r = j * step
            x, y = ref_xy[0] + ca * r, ref_xy[1] + sa * r
            c, rr = int(np.floor((x + E) / res)), int(np.floor((E - y) / res))
            if not (0 <= c < n and 0 <= rr < n):
                out[k] = max(j - 1, 0) * step
                break
            if p[rr, c] >= threshold:
                out[k] = j * step
                break
            j += 1
    return out


def cast_reference(dirs: np.ndarray, center: np.ndarray, rot: np.ndarray, half: np.ndarray,
                   max_range: float = 200.0) -> np.ndarray:
    """Per-ray, per-box Python loop (slab test): first hit range per ray in metres (inf: none)."""
    out = np.full(len(dirs), np.inf)
    boxes = [(rot[m].T.tolist(), (-rot[m].T @ center[m]).tolist(), half[m].tolist()) for m in range(len(center))]
    for i, d in enumerate(dirs.tolist()):
        best = math.inf
        for Rt, o, h in boxes:
            tn, tf = -math.inf, math.inf
            for a in range(3):
                da = Rt[a][0] * d[0] + Rt[a][1] * d[1] + Rt[a][2] * d[2]
                if abs(da) < 1e-12:
                    da = 1e-12
                t1 = (-h[a] - o[a]) / da
                t2 = (h[a] - o[a]) / da
                if t1 > t2:
                    t1, t2 = t2, t1
                tn = max(tn, t1)
                tf = min(tf, t2)
            if tn <= tf and 1e-3 < tn < max_range and tn < best:
                best = tn
        out[i] = best
    return out


def read_radar_pcd_naive(path: str | Path) -> list[tuple]:
    """Per-record ``struct.unpack`` of a radar PCD (what a first attempt looks like)."""
    blob = Path(path).read_bytes()
    header, offset = _split_header(Path(path), blob)
    n = int(header["POINTS"][0])
    fmt = struct.Struct("<fffbhfffffbbbbbbbb")
    return [fmt.unpack_from(blob, offset + i * 43) for i in range(n)]
