"""Vectorised ray casting of a spinning sensor's ray grid against oriented boxes (numpy).

Rays form a grid: row b (elevation el[b], ascending) x column c (azimuth az[c]); all start at the
sensor origin. Boxes are given in the sensor frame (centre (M,3), rotation sensor_from_box (M,3,3),
half extents (M,3)). Instead of testing every ray against every box, each box is bounded by its
azimuth / elevation interval as seen from the sensor, and only the rays inside that window are
slab-tested (pairs are generated with np.repeat, processed in chunks to bound memory).
The straightforward per-ray loop it is compared with is :func:`core.bench.references.cast_reference`.
"""

from __future__ import annotations

import numpy as np

_SIGNS = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)], dtype=np.float64)


def grid_dirs(az: np.ndarray, el: np.ndarray) -> np.ndarray:
    """Unit ray directions (B, C, 3) in the sensor frame for elevations el (B,) and azimuths az (C,)."""
    ce, se = np.cos(el)[:, None], np.sin(el)[:, None]
    return np.stack([ce * np.cos(az)[None, :], ce * np.sin(az)[None, :], np.broadcast_to(se, (len(el), len(az)))], -1)


def _slab(inv: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Entry and exit range of rays (1 / direction component ``inv``) through the slab lo..hi of one axis."""
    t1 = lo * inv
    t2 = hi * inv
    return np.minimum(t1, t2), np.maximum(t1, t2)


def _windows(az: np.ndarray, el: np.ndarray, center: np.ndarray, rot: np.ndarray, half: np.ndarray,
             max_range: float) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Per box: first column, number of columns, first row, number of rows (conservative)."""
    C = len(az)
    step = 2 * np.pi / C
    corners = center[:, None, :] + np.einsum("mij,mkj->mki", rot, _SIGNS[None] * half[:, None, :])  # (M,8,3)
    o_local = -np.einsum("mji,mj->mi", rot, center)  # sensor origin in each box frame
    dx = np.maximum(np.abs(o_local[:, 0]) - half[:, 0], 0.0)
    dy = np.maximum(np.abs(o_local[:, 1]) - half[:, 1], 0.0)
    dmin = np.hypot(dx, dy)
    rh = np.hypot(corners[..., 0], corners[..., 1])
    dmax = rh.max(1)
    zmax, zmin = corners[..., 2].max(1), corners[..., 2].min(1)
    keep = (dmin > 0.05) & (dmin < max_range)
    dmin_s = np.maximum(dmin, 0.05)
    el_hi = np.where(zmax > 0, np.arctan2(zmax, dmin_s), np.arctan2(zmax, dmax))
    el_lo = np.where(zmin < 0, np.arctan2(zmin, dmin_s), np.arctan2(zmin, dmax))
    ac = np.arctan2(center[:, 1], center[:, 0])
    rel = np.arctan2(np.sin(np.arctan2(corners[..., 1], corners[..., 0]) - ac[:, None]),
                     np.cos(np.arctan2(corners[..., 1], corners[..., 0]) - ac[:, None]))
    amin, amax = ac + rel.min(1), ac + rel.max(1)
    c_lo = np.floor((amin - az[0]) / step).astype(np.int64) - 1
    c_hi = np.ceil((amax - az[0]) / step).astype(np.int64) + 1
    ncol = np.minimum(c_hi - c_lo + 1, C)
    m = np.deg2rad(0.2)
    r_lo = np.searchsorted(el, el_lo - m, side="left")
    r_hi = np.searchsorted(el, el_hi + m, side="right")
    nrow = np.maximum(r_hi - r_lo, 0)
    ncol = np.where(keep, ncol, 0)
    return c_lo, ncol, r_lo, nrow, o_local


def cast_grid(az: np.ndarray, el: np.ndarray, R: np.ndarray, rel_center: np.ndarray, yaw: np.ndarray,
              half: np.ndarray, max_range: float = 200.0, chunk: int = 400_000,
              dirs_w: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """First hit of every grid ray against upright boxes.

    az (C,) evenly spaced sensor-frame azimuths (rad, ascending, spacing 2 pi / C); el (B,)
    ascending elevations; R (3,3) world_from_sensor rotation; boxes upright in the world:
    rel_center (M,3) = centre - sensor origin (world axes), yaw (M,), half extents (M,3).
    Returns range t (B*C,) along the ray (inf: no hit) and the hit box index (B*C,) (-1: none),
    ray index = row * C + col. Pair arithmetic runs in float32 (ranges good to ~1e-5 m).
    dirs_w: the grid's ray directions in world axes (B*C,3) float32, if the caller has them.
    """
    B, C = len(el), len(az)
    best = np.full(B * C, np.inf)
    best_id = np.full(B * C, -1, np.int64)
    M = len(rel_center)
    if M == 0:
        return best, best_id
    c_s = rel_center @ R  # sensor frame, for the ray windows
    rot_s = np.einsum("ji,mjk->mik", R, _rot_z(yaw))
    c_lo, ncol, r_lo, nrow, _ = _windows(az, el, c_s, rot_s, half, max_range)
    cnt = ncol * nrow
    boxes = np.nonzero(cnt > 0)[0]
    if len(boxes) == 0:
        return best, best_id
    if dirs_w is None:
        dirs_w = (grid_dirs(az, el).reshape(-1, 3) @ R.T).astype(np.float32)  # (B*C,3) world axes
    cy, sy = np.cos(yaw).astype(np.float32), np.sin(yaw).astype(np.float32)
    # sensor origin in each box frame (box axes: x along yaw, z up)
    ox = (-(cy * rel_center[:, 0] + sy * rel_center[:, 1])).astype(np.float32)
    oy = (-(-sy * rel_center[:, 0] + cy * rel_center[:, 1])).astype(np.float32)
    oz = (-rel_center[:, 2]).astype(np.float32)
    h32 = half.astype(np.float32)
    # slab bounds relative to the sensor, per box and axis: t = bound / direction component
    lo_x, hi_x = -h32[:, 0] - ox, h32[:, 0] - ox
    lo_y, hi_y = -h32[:, 1] - oy, h32[:, 1] - oy
    lo_z, hi_z = -h32[:, 2] - oz, h32[:, 2] - oz
    ncol32, c_lo32, r_lo32 = ncol.astype(np.int32), c_lo.astype(np.int32), r_lo.astype(np.int32)
    hits_rid, hits_t, hits_b = [], [], []
    csum = np.cumsum(cnt[boxes])
    start = 0
    while start < len(boxes):
        base = csum[start - 1] if start > 0 else 0
        stop = max(int(np.searchsorted(csum, base + chunk, side="right")), start + 1)
        bsel = boxes[start:stop]
        n = cnt[bsel]
        b = np.repeat(bsel.astype(np.int32), n)
        k = np.arange(len(b), dtype=np.int32) - np.repeat((np.cumsum(n) - n).astype(np.int32), n)
        nc = ncol32[b]
        q = k // nc
        col = c_lo32[b] + (k - q * nc)
        col += np.int32(C) * ((col < 0).astype(np.int32) - (col >= C).astype(np.int32))
        rid = (r_lo32[b] + q) * np.int32(C) + col
        d = dirs_w[rid]
        cb, sb = cy[b], sy[b]
        dx, dy = d[:, 0], d[:, 1]
        with np.errstate(divide="ignore", invalid="ignore"):  # parallel to a slab: inf, or NaN = miss
            t_near, t_far = _slab(1.0 / (cb * dx + sb * dy), lo_x[b], hi_x[b])
            for inv, lo, hi in ((1.0 / (cb * dy - sb * dx), lo_y, hi_y), (1.0 / d[:, 2], lo_z, hi_z)):
                tmin, tmax = _slab(inv, lo[b], hi[b])
                np.maximum(t_near, tmin, out=t_near)
                np.minimum(t_far, tmax, out=t_far)
            hit = (t_near <= t_far) & (t_near > 1e-3) & (t_near < max_range)
        hits_rid.append(rid[hit])
        hits_t.append(t_near[hit])
        hits_b.append(b[hit])
        start = stop
    rid = np.concatenate(hits_rid)
    t = np.concatenate(hits_t).astype(np.float64)
    bb = np.concatenate(hits_b)
    # nearest hit per ray: sort by (ray, range) with one float key (t < 1000 m; ulp ~1e-7 m)
    order = np.argsort(rid * 1000.0 + t)
    rs = rid[order]
    first = np.ones(len(order), bool)
    first[1:] = rs[1:] != rs[:-1]
    win = order[first]
    best[rid[win]] = t[win]
    best_id[rid[win]] = bb[win]
    return best, best_id


def _rot_z(yaw: np.ndarray) -> np.ndarray:
    c, s = np.cos(yaw), np.sin(yaw)
    R = np.zeros((len(yaw), 3, 3))
    R[:, 0, 0], R[:, 0, 1], R[:, 1, 0], R[:, 1, 1], R[:, 2, 2] = c, -s, s, c, 1.0
    return R
