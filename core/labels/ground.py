"""Ground (drivable surface) removal from a LiDAR sweep (paper III-C, first step).

With ring indices (the normal case) the paper's "surface slope angle estimation of adjacent LiDAR
scan lines": points are binned into azimuth columns (``ground_azimuth_bins``); inside a column the
scan lines (rings, 0 = lowest beam, nearest to the car on the ground) are walked outwards. Each
column carries the last ground point found so far (horizontal range rho_g, height z_g; it starts
at the ego: rho 0, ``ground_z_m``). A point at (rho, z) is ground when, relative to that reference,

    |z - z_g| <= tan(ground_max_slope_deg) * max(rho - rho_g, 0) + ground_noise_m   (slope)
    |z - z_g| <= ground_max_height_m                                                  (height)

The mean point of each (column, ring) cell is tested the same way and, if ground, becomes the
column's new reference for the next ring. Comparing with the last *ground* ring (not simply the
previous ring) lets a higher beam that flies over a car find the road behind it again.

Without ring indices (``ring == -1``, e.g. a merged or re-sampled cloud) a grid fallback is used:
BEV cells of ``ground_fallback_cell_m``; the local ground level is the cell's lowest point when that
is within ``ground_max_height_m`` of ``ground_z_m`` (else ``ground_z_m``); points up to
``ground_fallback_band_m`` above the local level are ground. It is coarser on slopes and kerbs.

Non-finite points are never ground. All coordinates: rig frame, metres.
"""

from __future__ import annotations

import numpy as np

from core.config import FreespaceConfig
from core.errors import DataError
from core.types import LidarSweep

__all__ = ["ground_mask", "ground_segmentation"]


def _check(lidar: LidarSweep) -> np.ndarray:
    if not isinstance(lidar, LidarSweep):
        raise DataError(f"expected a LidarSweep, got {type(lidar).__name__}")
    xyz = lidar.xyz
    if xyz.ndim != 2 or xyz.shape[1] != 3:
        raise DataError(f"LidarSweep.xyz must be (N,3), got shape {xyz.shape}")
    if lidar.ring.shape != (len(xyz),):
        raise DataError(f"LidarSweep.ring has shape {lidar.ring.shape}, expected ({len(xyz)},) like xyz")
    return xyz


def finite_rows(xyz: np.ndarray) -> np.ndarray:
    """(N,) bool: x, y and z all finite (column-wise tests; ``isfinite(xyz).all(1)`` is much slower)."""
    ok: np.ndarray = np.isfinite(xyz[:, 0]) & np.isfinite(xyz[:, 1]) & np.isfinite(xyz[:, 2])
    return ok


def ground_segmentation(lidar: LidarSweep, cfg: FreespaceConfig = FreespaceConfig()) -> tuple[np.ndarray, np.ndarray]:
    """(ground (N,) bool, height (N,) f32 above the local ground level in metres; NaN where unknown)."""
    xyz = _check(lidar)
    n = len(xyz)
    if n == 0:
        return np.zeros(0, bool), np.zeros(0, np.float32)
    finite = finite_rows(xyz)
    if finite.all():  # the usual case: work on views, no copies
        idx, p, ring = None, xyz, lidar.ring
    else:
        idx = np.flatnonzero(finite)
        if len(idx) == 0:
            return np.zeros(n, bool), np.full(n, np.nan, np.float32)
        p, ring = xyz[idx], lidar.ring[idx]
    g, h = _by_rings(p, ring, cfg) if lidar.has_rings else _by_grid(p.astype(np.float64), cfg)
    if idx is None:
        return g, h
    ground = np.zeros(n, bool)
    height = np.full(n, np.nan, np.float32)
    ground[idx] = g
    height[idx] = h
    return ground, height


def ground_mask(lidar: LidarSweep, cfg: FreespaceConfig = FreespaceConfig()) -> np.ndarray:
    """(N,) bool: the point lies on the drivable surface. Slope between adjacent scan lines per
    azimuth column; a sweep without ring indices uses the grid fallback (see module docstring)."""
    return ground_segmentation(lidar, cfg)[0]


def _by_rings(p: np.ndarray, ring: np.ndarray, cfg: FreespaceConfig) -> tuple[np.ndarray, np.ndarray]:
    # float32 throughout: centimetres at kilometres are plenty, and half the memory traffic.
    n_az = max(int(cfg.ground_azimuth_bins), 1)
    x, y, z = (np.asarray(p[:, k], dtype=np.float32) for k in range(3))
    rho = np.sqrt(x * x + y * y)  # (np.hypot is several times slower)
    az = ((np.arctan2(y, x) + np.float32(np.pi)) * np.float32(n_az / (2 * np.pi))).astype(np.int64)
    np.clip(az, 0, n_az - 1, out=az)
    r0 = int(ring.min())
    rix = ring.astype(np.int64) - r0  # ring ids are small integers: offsets, ascending (empty rings skipped)
    n_r = int(rix.max()) + 1
    if n_r > 1024:  # sparse or odd ring numbering: compact it (sorting costs more, so only then)
        _, rix = np.unique(rix, return_inverse=True)
        n_r = int(rix.max()) + 1
    cell = rix * n_az + az
    cnt = np.bincount(cell, minlength=n_r * n_az).reshape(n_r, n_az)
    zc = np.bincount(cell, weights=z, minlength=n_r * n_az).reshape(n_r, n_az)
    rc = np.bincount(cell, weights=rho, minlength=n_r * n_az).reshape(n_r, n_az)
    has = cnt > 0
    np.divide(zc, cnt, out=zc, where=has)
    np.divide(rc, cnt, out=rc, where=has)
    tan = np.float32(np.tan(np.deg2rad(cfg.ground_max_slope_deg)))
    noise, hmax = np.float32(cfg.ground_noise_m), np.float32(cfg.ground_max_height_m)
    zg = np.full(n_az, float(cfg.ground_z_m))
    rg = np.zeros(n_az)
    ZG = np.empty((n_r, n_az))
    RG = np.empty((n_r, n_az))
    for k in range(n_r):  # rings outwards; vectorised over azimuth columns
        ZG[k], RG[k] = zg, rg
        if not has[k].any():
            continue
        dz = np.abs(zc[k] - zg)
        ok = has[k] & (dz <= tan * np.maximum(rc[k] - rg, 0.0) + noise) & (dz <= hmax)
        zg = np.where(ok, zc[k], zg)
        rg = np.where(ok, rc[k], rg)
    dz = z - ZG.astype(np.float32).reshape(-1)[cell]
    adz = np.abs(dz)
    g = (adz <= tan * np.maximum(rho - RG.astype(np.float32).reshape(-1)[cell], np.float32(0)) + noise) & (adz <= hmax)
    return g, dz


def _by_grid(p: np.ndarray, cfg: FreespaceConfig) -> tuple[np.ndarray, np.ndarray]:
    cs = max(float(cfg.ground_fallback_cell_m), 1e-3)
    ij = np.floor(p[:, :2] / cs).astype(np.int64)
    ij -= ij.min(0)
    ny = int(ij[:, 1].max()) + 1
    key = ij[:, 0] * ny + ij[:, 1]
    uniq, inv = np.unique(key, return_inverse=True)
    zmin = np.full(len(uniq), np.inf)
    np.minimum.at(zmin, inv, p[:, 2])
    z0 = float(cfg.ground_z_m)
    level = np.where(np.abs(zmin - z0) <= cfg.ground_max_height_m, zmin, z0)
    dz = p[:, 2] - level[inv]
    g = (dz <= cfg.ground_fallback_band_m) & (np.abs(p[:, 2] - z0) <= cfg.ground_max_height_m + cfg.ground_fallback_band_m)
    return g, dz.astype(np.float32)
