"""Line of sight of the radar model: occlusion of returns by boxes, and the angle helpers it shares with
the sweep simulation (:mod:`core.sources.synthetic.radar`). World frame, metres, radians.
"""

from __future__ import annotations

import numpy as np

from core import geometry
from core.sources.synthetic.objects import KINDS, BoxTable


def _wrap(a: np.ndarray) -> np.ndarray:
    """Differences of two angles in [-pi, pi] (so within [-2 pi, 2 pi]) back into [-pi, pi)."""
    a = np.where(a >= np.pi, a - 2 * np.pi, a)
    return np.where(a < -np.pi, a + 2 * np.pi, a)


def _atan2(y: np.ndarray, x: np.ndarray) -> np.ndarray:
    """arctan2 in float32 (SIMD) returned as float64: ~1e-7 rad, far below the sensor noise."""
    return np.arctan2(y.astype(np.float32), x.astype(np.float32)).astype(np.float64)


def _occluded(boxes: BoxTable, bsw: np.ndarray, o: np.ndarray, p: np.ndarray, psw: np.ndarray, own: np.ndarray,
              tol: float) -> np.ndarray:
    """Transmission (N,) in (0, 1] of the line of sight from the sensor (o[sweep]) to each point p:
    the smallest ``transmit`` of the boxes of the same sweep (other than the point's own, own: oid
    per point) that it crosses, entering at least tol closer than the point, at a height inside them.

    A ray from outside a convex footprint crosses it exactly when its bearing lies inside the
    footprint's angular interval, so point-box pairs of a sweep get a cheap interval test first;
    only those pairs get the slab test for entry / exit distances and line-of-sight heights.
    Boxes must be sorted by sweep (bsw ascending).
    """
    N, M = len(p), len(boxes)
    if N == 0 or M == 0:
        return np.ones(N)
    ob = o[bsw]
    corners = geometry.box_corners_bev(boxes.center, boxes.size, boxes.yaw) - ob[:, None, :2]  # (M,4,2)
    ac = _atan2(boxes.center[:, 1] - ob[:, 1], boxes.center[:, 0] - ob[:, 0])
    rel = _wrap(_atan2(corners[..., 1], corners[..., 0]) - ac[:, None])
    lo, hi = rel.min(1), rel.max(1)
    cyaw, syaw = np.cos(boxes.yaw.astype(np.float32)).astype(np.float64), np.sin(boxes.yaw.astype(np.float32)).astype(np.float64)
    ox, oy = ob[:, 0] - boxes.center[:, 0], ob[:, 1] - boxes.center[:, 1]
    olx, oly = cyaw * ox + syaw * oy, -syaw * ox + cyaw * oy  # sensor in each box frame
    hl, hw = boxes.size[:, 0] / 2, boxes.size[:, 1] / 2
    outside = (np.abs(olx) > hl) | (np.abs(oly) > hw)
    dmin = np.hypot(np.maximum(np.abs(olx) - hl, 0), np.maximum(np.abs(oly) - hw, 0))
    op = o[psw]
    dxy = p[:, :2] - op[:, :2]
    rxy = np.sqrt(np.sum(dxy * dxy, 1))
    bearing = _atan2(dxy[:, 1], dxy[:, 0])
    # candidate pairs: points of the box's sweep whose bearing falls in the box's angular interval,
    # found by searchsorted on points sorted by (sweep, bearing); intervals crossing +-pi are split
    key = psw * 8.0 + bearing  # bearing in [-pi, pi]: sweeps never overlap
    order = np.argsort(key, kind="stable")
    ks = key[order]
    a_lo, a_hi = ac + lo, ac + hi
    base = bsw * 8.0
    lo1, hi1 = np.maximum(a_lo, -np.pi), np.minimum(a_hi, np.pi)
    lo2 = np.where(a_lo < -np.pi, a_lo + 2 * np.pi, np.where(a_hi > np.pi, -np.pi, 1.0))
    hi2 = np.where(a_lo < -np.pi, np.pi, np.where(a_hi > np.pi, a_hi - 2 * np.pi, 0.0))
    box_ids, starts, counts = [], [], []
    for l_, h_ in ((lo1, hi1), (lo2, hi2)):
        s0 = np.searchsorted(ks, base + l_, side="left")
        s1 = np.searchsorted(ks, base + h_, side="right")
        c_ = np.where(outside & (h_ >= l_), np.maximum(s1 - s0, 0), 0)
        box_ids.append(np.arange(M))
        starts.append(s0)
        counts.append(c_)
    bid, st, cn = np.concatenate(box_ids), np.concatenate(starts), np.concatenate(counts)
    mi = np.repeat(bid, cn)
    pos = np.repeat(st - np.cumsum(cn) + cn, cn) + np.arange(len(mi))
    ni = order[pos]
    keep = (dmin[mi] < rxy[ni] - tol) & (own[ni] != boxes.oid[mi])
    ni, mi = ni[keep], mi[keep]
    if len(ni) == 0:
        return np.ones(N)
    ux, uy = dxy[ni, 0] / np.maximum(rxy[ni], 1e-6), dxy[ni, 1] / np.maximum(rxy[ni], 1e-6)
    ulx = ux * cyaw[mi] + uy * syaw[mi]
    uly = -ux * syaw[mi] + uy * cyaw[mi]
    ulx = np.where(np.abs(ulx) < 1e-9, 1e-9, ulx)
    uly = np.where(np.abs(uly) < 1e-9, 1e-9, uly)
    tx1, tx2 = (-hl[mi] - olx[mi]) / ulx, (hl[mi] - olx[mi]) / ulx
    ty1, ty2 = (-hw[mi] - oly[mi]) / uly, (hw[mi] - oly[mi]) / uly
    tn = np.maximum(np.minimum(tx1, tx2), np.minimum(ty1, ty2))
    tf = np.minimum(np.maximum(tx1, tx2), np.maximum(ty1, ty2))
    ok = (tn < tf) & (tn < rxy[ni] - tol)
    slope = (p[ni, 2] - op[ni, 2]) / np.maximum(rxy[ni], 1e-6)
    z_in = op[ni, 2] + slope * np.maximum(tn, 0.0)
    z_out = op[ni, 2] + slope * np.minimum(tf, rxy[ni])
    top = boxes.center[mi, 2] + boxes.size[mi, 2] / 2
    bot = boxes.center[mi, 2] - boxes.size[mi, 2] / 2
    ok &= (np.minimum(z_in, z_out) <= top) & (np.maximum(z_in, z_out) >= bot)
    out = np.ones(N)
    np.minimum.at(out, ni[ok], KINDS.transmit[boxes.kind[mi[ok]].astype(np.int64)])
    return out
