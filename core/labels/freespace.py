"""Free-space training target from a LiDAR sweep (paper III-C).

States (uint8): 0 observed free, 1 observed occupied, 2 unobserved, 3 partially observed.

Steps, all in the rig frame (metres) on the grid the caller passes (the free-space head grid,
``grid.scaled(2)`` = 400 x 400 at 0.5 m for the paper's input):

1. Ground removal (:mod:`core.labels.ground`). Obstacle points are the finite non-ground points
   whose height above the local ground lies in [obstacle_min_height_m, obstacle_max_height_m] and
   that are at least ``min_range_m`` from the origin (closer ones are the ego's own body).
2. Polar rays from the ego origin: ``n_rays`` equal azimuth sectors over 360 degrees. Per ray,
   ``hit`` = horizontal range of the nearest obstacle point, ``reach`` = range of the farthest
   return of any kind (how far the LiDAR saw along it). A ray with no return at all borrows hit and
   reach from the nearest ray with returns if that is at most ``ray_fill_max`` rays away (a LiDAR's
   azimuth step can be coarser than the rays); otherwise it saw nothing.
   Along a ray, ranges below ``min(hit, reach)`` were seen through; ranges beyond were not.
3. Cells: each cell is probed at ``subsamples x subsamples`` points spread evenly inside it (a
   precomputed polar -> cartesian table: sector and range per probe). With f = fraction of probes
   seen through and p = ``partial_min_fraction``:
       occupied (1)   the cell contains an obstacle point (observed directly), else
       free (0)       1 - f < p          (hardly any probe blocked / out of reach)
       unobserved (2) f < p              (hardly any probe seen through)
       partial (3)    otherwise: both kinds of rays cover at least a fraction p of the cell.
   So cells before the first obstacle are free, cells behind it unobserved, cells beyond the
   LiDAR's reach unobserved, and the shadow edges partial.
4. Label boxes (BEV footprint; valid boxes only, ignored ones included: the object is there) are
   stamped occupied: every cell whose centre lies inside a box.
5. Drivable-area polygons (rig frame), when given and ``use_drivable``: they play the paper's
   "manually obtained LiDAR free space labels". Outside the drivable area observed-free becomes
   occupied (not drivable). Inside it, unobserved and partial cells whose centre is closer than
   the ``reach`` of their ray (the LiDAR saw past them on that bearing) become free, unless a box
   or an obstacle point occupies them. Observed-occupied cells are never changed.
"""

from __future__ import annotations

import functools
from typing import Sequence as Seq

import numpy as np

from core.config import FreespaceConfig, Grid
from core.errors import DataError
from core.labels.ground import finite_rows, ground_segmentation
from core.labels.propagate import valid_boxes
from core.types import Boxes, LidarSweep

__all__ = ["FREE", "OCCUPIED", "UNOBSERVED", "PARTIAL", "freespace_target", "polygon_mask", "box_mask",
           "ray_profile"]

FREE, OCCUPIED, UNOBSERVED, PARTIAL = 0, 1, 2, 3


@functools.lru_cache(maxsize=4)
def _probe_table(grid: Grid, n_rays: int, sub: int) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Probe-major tables (sub*sub, H*W): sector index (intp, what np.take is fastest with) and range
    (float32) of every probe; per cell (H*W,) the sector (intp) and range (float32) of its centre.
    Depends only on the grid and the ray count, so it is built once."""
    n = grid.size_px
    off = ((np.arange(sub) + 0.5) / sub - 0.5) * grid.res  # probe offsets inside a cell
    x, y = np.broadcast_arrays(*grid.rc_to_xy(np.arange(n)[:, None], np.arange(n)[None, :]))  # (n,n) centres
    px = x.reshape(1, 1, -1) + off[None, :, None]  # (1, sub, n*n): offsets along x
    py = y.reshape(1, 1, -1) - off[:, None, None]  # (sub, 1, n*n): offsets along -y
    px, py = (a.reshape(sub * sub, n * n) for a in np.broadcast_arrays(px, py))
    sec = _sector(px, py, n_rays).astype(np.intp)
    rng = np.sqrt(px * px + py * py).astype(np.float32)
    centre = _sector(x.reshape(-1), y.reshape(-1), n_rays).astype(np.intp)
    centre_rng = np.sqrt(x * x + y * y).reshape(-1).astype(np.float32)
    for a in (sec, rng, centre, centre_rng):
        a.setflags(write=False)
    return sec, rng, centre, centre_rng


def _sector(x: np.ndarray, y: np.ndarray, n_rays: int) -> np.ndarray:
    s: np.ndarray = ((np.arctan2(y, x) + np.pi) * (n_rays / (2 * np.pi))).astype(np.int32)
    np.clip(s, 0, n_rays - 1, out=s)
    return s


def _fill_gaps(has: np.ndarray, max_gap: int) -> np.ndarray:
    """For every ray, the index of the nearest ray with returns (cyclic), or -1 if none within max_gap."""
    n = len(has)
    src = np.flatnonzero(has)
    if len(src) == 0:
        return np.full(n, -1, np.int64)
    ext = np.concatenate([src - n, src, src + n])
    i = np.arange(n)
    j = np.searchsorted(ext, i)
    left, right = ext[j - 1], ext[np.minimum(j, len(ext) - 1)]
    pick = np.where(i - left <= right - i, left, right)
    out = pick % n
    out[np.minimum(i - left, right - i) > max_gap] = -1
    return out


def _check_inputs(lidar: LidarSweep, grid: Grid, cfg: FreespaceConfig) -> None:
    if not isinstance(grid, Grid) or grid.size_px <= 0 or not grid.extent_m > 0:
        raise DataError(f"freespace_target needs a Grid with positive size and extent, got {grid!r}")
    if cfg.n_rays < 8:
        raise DataError(f"freespace.n_rays = {cfg.n_rays}: need at least 8 rays")
    if cfg.subsamples < 1:
        raise DataError(f"freespace.subsamples = {cfg.subsamples}: need at least 1")
    if not 0.0 < cfg.partial_min_fraction <= 0.5:
        raise DataError(f"freespace.partial_min_fraction = {cfg.partial_min_fraction}: must be in (0, 0.5]")


def ray_profile(lidar: LidarSweep, cfg: FreespaceConfig = FreespaceConfig()) -> dict[str, np.ndarray]:
    """Steps 1-2 of the module docstring: ``{"hit", "reach"}`` (n_rays,) float64 metres (hit = inf
    without an obstacle, reach = 0 where the ray saw nothing) and ``"obstacle"`` (N,) bool.
    Ray k covers azimuths [-pi + k * 2 pi / n_rays, -pi + (k + 1) * 2 pi / n_rays)."""
    xyz = lidar.xyz
    ground, height = ground_segmentation(lidar, cfg)
    x, y = xyz[:, 0], xyz[:, 1]
    rho = np.sqrt(x * x + y * y)  # float32; np.hypot is several times slower
    with np.errstate(invalid="ignore"):
        use = finite_rows(xyz) & (rho >= cfg.min_range_m)  # NaN compares False
        obst = use & ~ground & (height >= cfg.obstacle_min_height_m) & (height <= cfg.obstacle_max_height_m)
    nr = int(cfg.n_rays)
    hit = np.full(nr, np.inf)
    reach = np.zeros(nr)
    has = np.zeros(nr, bool)
    if use.any():
        iu = np.flatnonzero(use)
        sec = _sector(x[iu], y[iu], nr)
        rho_u = rho[iu].astype(np.float64)  # same dtype as the target: ufunc.at is ~50x slower otherwise
        np.maximum.at(reach, sec, rho_u)
        has[sec] = True
        o = obst[iu]
        if o.any():
            np.minimum.at(hit, sec[o], rho_u[o])
    src = _fill_gaps(has, int(cfg.ray_fill_max))
    ok = src >= 0
    hit = np.where(ok, hit[np.maximum(src, 0)], np.inf)
    reach = np.where(ok, reach[np.maximum(src, 0)], 0.0)
    return {"hit": hit, "reach": reach, "obstacle": obst}


def box_mask(boxes: Boxes | None, grid: Grid) -> np.ndarray:
    """(H,W) bool: cell centre inside the BEV footprint of any valid box (rig frame)."""
    n = grid.size_px
    out = np.zeros((n, n), bool)
    if boxes is None or len(boxes) == 0:
        return out
    ok = valid_boxes(boxes)
    c, s, yaw = boxes.center[ok].astype(np.float64), boxes.size[ok].astype(np.float64), boxes.yaw[ok].astype(np.float64)
    for (cx, cy, _), (l, w, _), a in zip(c, s, yaw):  # per box (few), vectorised over its window of cells
        rad = 0.5 * np.hypot(l, w)
        r0, c0 = grid.xy_to_rc(cx - rad, cy + rad)
        r1, c1 = grid.xy_to_rc(cx + rad, cy - rad)
        r0, c0 = max(int(np.floor(r0)), 0), max(int(np.floor(c0)), 0)
        r1, c1 = min(int(np.floor(r1)) + 1, n), min(int(np.floor(c1)) + 1, n)
        if r0 >= r1 or c0 >= c1:
            continue
        x, y = grid.rc_to_xy(np.arange(r0, r1)[:, None], np.arange(c0, c1)[None, :])
        dx, dy = x - cx, y - cy
        ca, sa = np.cos(a), np.sin(a)
        inside = (np.abs(ca * dx + sa * dy) <= l / 2) & (np.abs(-sa * dx + ca * dy) <= w / 2)
        out[r0:r1, c0:c1] |= inside
    return out


def polygon_mask(polygons: Seq[np.ndarray] | None, grid: Grid, where: str = "drivable") -> np.ndarray:
    """(H,W) bool: cell centre inside any polygon ((K,2) x, y metres, rig frame; even-odd rule).

    Scanline fill: per polygon, the crossings of its edges with the centre line of each row it spans,
    sorted, filled pairwise into one difference array. Fewer than 3 finite vertices -> DataError.
    """
    n = grid.size_px
    out = np.zeros((n, n), bool)
    if not polygons:
        return out
    yc = grid.extent_m - (np.arange(n) + 0.5) * grid.res  # row centre y
    diff = np.zeros((n, n + 1), np.int32)  # +1 where a span starts, -1 after it ends; all polygons
    for k, poly in enumerate(polygons):
        P = np.asarray(poly, dtype=np.float64)
        if P.ndim != 2 or P.shape[1] != 2 or len(P) < 3:
            raise DataError(f"{where} polygon {k}: expected (K>=3, 2) vertices, got shape {P.shape}")
        if not np.isfinite(P).all():
            raise DataError(f"{where} polygon {k}: vertices must be finite")
        a, b = P, np.roll(P, -1, axis=0)
        ylo, yhi = np.minimum(a[:, 1], b[:, 1]), np.maximum(a[:, 1], b[:, 1])
        rows_in = np.flatnonzero((yc >= ylo.min()) & (yc < yhi.max()))
        if len(rows_in) == 0:
            continue
        y_r = yc[rows_in]
        cross = (y_r[:, None] >= ylo[None]) & (y_r[:, None] < yhi[None])  # (R, E) half-open: no double count
        dy = b[:, 1] - a[:, 1]
        with np.errstate(divide="ignore", invalid="ignore"):
            xs = a[None, :, 0] + (y_r[:, None] - a[None, :, 1]) * (b[None, :, 0] - a[None, :, 0]) / dy[None]
        xs = np.where(cross, xs, np.inf)
        xs.sort(axis=1)
        m = cross.sum(1) // 2  # pairs per row
        rows, pairs = np.nonzero(np.arange(xs.shape[1] // 2)[None] < m[:, None])
        if len(rows) == 0:
            continue
        x_in, x_out = xs[rows, 2 * pairs], xs[rows, 2 * pairs + 1]
        c_in = np.clip(np.ceil((x_in + grid.extent_m) / grid.res - 0.5), 0, n).astype(np.int64)
        c_out = np.clip(np.floor((x_out + grid.extent_m) / grid.res - 0.5) + 1, 0, n).astype(np.int64)
        good = c_out > c_in
        r = rows_in[rows[good]]
        np.add.at(diff, (r, c_in[good]), 1)
        np.add.at(diff, (r, c_out[good]), -1)
    # spans of one polygon never overlap, so a positive running sum is the union of all polygons
    return np.cumsum(diff[:, :n], axis=1) > 0


def freespace_target(lidar: LidarSweep, boxes: Boxes | None, grid: Grid, cfg: FreespaceConfig = FreespaceConfig(),
                     drivable: Seq[np.ndarray] | None = None) -> np.ndarray:
    """uint8 (H,W) free-space states {0 free, 1 occupied, 2 unobserved, 3 partial} on ``grid``.

    lidar: one sweep in the rig frame; boxes: labels in the rig frame (or None); drivable: list of
    (K,2) polygons in the rig frame (or None). See the module docstring for the exact rules.
    An empty sweep gives all-unobserved (plus stamped boxes).
    """
    if not isinstance(lidar, LidarSweep):
        raise DataError(f"freespace_target expects a LidarSweep, got {type(lidar).__name__}")
    if boxes is not None and not isinstance(boxes, Boxes):
        raise DataError(f"freespace_target expects Boxes or None for the labels, got {type(boxes).__name__}")
    _check_inputs(lidar, grid, cfg)
    n = grid.size_px
    prof = ray_profile(lidar, cfg)
    hit, reach = prof["hit"], prof["reach"]
    sec, rng, centre_sec, centre_rng = _probe_table(grid, int(cfg.n_rays), int(cfg.subsamples))
    lim = np.minimum(hit, reach).astype(np.float32)
    S = int(cfg.subsamples) ** 2
    seen = np.zeros(n * n, np.uint8)  # probes seen through, per cell
    for k in range(S):  # probe-major: S vector passes over the cells
        seen += rng[k] < np.take(lim, sec[k])
    # f = seen / S; free: 1 - f < p, unobserved: f < p (compared in probe counts, exactly)
    pS = float(cfg.partial_min_fraction) * S
    state: np.ndarray = np.full(n * n, PARTIAL, np.uint8)  # flat (n*n,) here, the (n, n) map below
    state[(S - seen.astype(np.int16)) < pS] = FREE
    state[seen < pS] = UNOBSERVED
    # Cells holding obstacle points were observed occupied.
    obst = prof["obstacle"]
    if obst.any():
        from core.preprocess.bev import pixel_index

        flat, valid = pixel_index(lidar.xyz[obst, :2], grid)
        state[flat[valid]] = OCCUPIED
    state = state.reshape(n, n)
    boxed = box_mask(boxes, grid)
    if drivable is not None and cfg.use_drivable:
        inside = polygon_mask(drivable, grid)
        state[(state == FREE) & ~inside] = OCCUPIED
        within = (centre_rng < np.take(reach, centre_sec)).reshape(n, n)
        state[((state == UNOBSERVED) | (state == PARTIAL)) & inside & within & ~boxed] = FREE
    state[boxed] = OCCUPIED
    return state
