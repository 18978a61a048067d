"""Labels as an annotator would draw them from the LiDAR, and drivable-area polygons.

Boxes: every vehicle / pedestrian / cyclist at the frame time, in the rig frame, whose centre
lies within the BEV extent (|x|, |y| <= 100 m) and that has at least one LiDAR point inside
(an annotator cannot draw what the LiDAR does not show).

* num_lidar_pts: LiDAR points of the frame inside the 3D box (core.geometry.points_in_boxes).
* num_radar_pts: radar detections captured within +-RADAR_WINDOW_S of the frame time whose
  world position, moved along the object's velocity to the frame time (p + v (t_frame - t)),
  falls inside the box's footprint (BEV; radar elevation is too noisy for a 3D test).
"""

from __future__ import annotations

import numpy as np

from core import geometry
from core.sources.synthetic.objects import BoxTable
from core.sources.synthetic.road import Road
from core.types import Boxes, LidarSweep

RADAR_WINDOW_S = 0.05  # half window around the label time for num_radar_pts
EXTENT_M = 100.0


_CELL_M = 2.0  # bucket size of the point hash used by count_in_boxes


def count_in_boxes(pts: np.ndarray, center: np.ndarray, size: np.ndarray, yaw: np.ndarray, use_z: bool) -> np.ndarray:
    """Points (N,3) inside each box (M,) - the same test as core.geometry.points_in_boxes.

    Points are bucketed into 6 m cells (one radix sort); each box is tested only against the
    points of the cells its bounding circle touches, all (box, point) pairs at once.
    """
    M, N = len(center), len(pts)
    out = np.zeros(M, np.int64)
    if N == 0 or M == 0:
        return out
    pts = np.asarray(pts, dtype=np.float64)
    center = np.asarray(center, dtype=np.float64)
    size = np.asarray(size, dtype=np.float64)
    yaw = np.asarray(yaw, dtype=np.float64)
    x0, y0 = pts[:, 0].min() - 1.0, pts[:, 1].min() - 1.0
    nx = int((pts[:, 0].max() - x0) // _CELL_M) + 2
    ny = int((pts[:, 1].max() - y0) // _CELL_M) + 2
    cx = ((pts[:, 0] - x0) // _CELL_M).astype(np.int64)
    cy = ((pts[:, 1] - y0) // _CELL_M).astype(np.int64)
    cell = cx * ny + cy
    if nx * ny < 65536:
        cell = cell.astype(np.uint16)  # 16-bit keys: numpy's stable argsort is then a radix sort
    order = np.argsort(cell, kind="stable")
    starts = np.searchsorted(cell[order], np.arange(nx * ny + 1))
    rad = np.sqrt(np.sum(size[:, :2] ** 2, 1)) / 2 + 1e-3
    bx0 = np.clip(((center[:, 0] - rad - x0) // _CELL_M).astype(np.int64), 0, nx - 1)
    bx1 = np.clip(((center[:, 0] + rad - x0) // _CELL_M).astype(np.int64), 0, nx - 1)
    by0 = np.clip(((center[:, 1] - rad - y0) // _CELL_M).astype(np.int64), 0, ny - 1)
    by1 = np.clip(((center[:, 1] + rad - y0) // _CELL_M).astype(np.int64), 0, ny - 1)
    wx, wy = bx1 - bx0 + 1, by1 - by0 + 1
    # (box, cell) combinations, then (box, point) pairs
    nb = wx * wy
    bm = np.repeat(np.arange(M), nb)
    k = np.arange(len(bm)) - np.repeat(np.cumsum(nb) - nb, nb)
    c = (bx0[bm] + k // wy[bm]) * ny + by0[bm] + k % wy[bm]
    lo, hi = starts[c], starts[c + 1]  # starts: (nx*ny+1,) first sorted position of each cell
    n = hi - lo
    pm = np.repeat(bm, n)
    pi = order[np.repeat(lo - np.cumsum(n) + n, n) + np.arange(int(n.sum()))]
    cos_y, sin_y = np.cos(yaw), np.sin(yaw)
    dx = pts[pi, 0] - center[pm, 0]
    dy = pts[pi, 1] - center[pm, 1]
    lx = cos_y[pm] * dx + sin_y[pm] * dy
    ly = -sin_y[pm] * dx + cos_y[pm] * dy
    half = size / 2
    inside = (np.abs(lx) <= half[pm, 0]) & (np.abs(ly) <= half[pm, 1])
    if use_z:
        inside &= np.abs(pts[pi, 2] - center[pm, 2]) <= half[pm, 2]
    return np.bincount(pm[inside], minlength=M).astype(np.int64)


def count_radar(boxes: Boxes, xyz_rig: np.ndarray, t_det: np.ndarray, t: float) -> np.ndarray:
    """Per box (rig frame at t): detections (rig frame at t) moved along the box velocity to t,
    inside the footprint (BEV). Same arithmetic as core.geometry.points_in_boxes, all boxes at once."""
    M, N = len(boxes), len(xyz_rig)
    if M == 0 or N == 0:
        return np.zeros(M, np.int64)
    dt = (t - np.asarray(t_det, dtype=np.float64))[None, :]  # (1,N)
    v = boxes.velocity.astype(np.float64)
    qx = xyz_rig[None, :, 0] + v[:, 0:1] * dt  # (M,N)
    qy = xyz_rig[None, :, 1] + v[:, 1:2] * dt
    center = boxes.center.astype(np.float64)
    yaw = boxes.yaw.astype(np.float64)
    c, s = np.cos(yaw)[:, None], np.sin(yaw)[:, None]
    dx = qx - center[:, 0:1]
    dy = qy - center[:, 1:2]
    lx = c * dx + s * dy
    ly = -s * dx + c * dy
    half = boxes.size.astype(np.float64) / 2
    return ((np.abs(lx) <= half[:, 0:1]) & (np.abs(ly) <= half[:, 1:2])).sum(1)


def make_labels(boxes_world: BoxTable, world_from_rig: np.ndarray, lidar: LidarSweep,
                radar_xyz: np.ndarray, radar_t: np.ndarray, t: float) -> Boxes:
    """Label boxes in the rig frame at time t (see module docstring)."""
    lab = boxes_world.select(boxes_world.labelled)
    rig_from_world = geometry.se3_inv(world_from_rig)
    b = Boxes(center=lab.center, size=lab.size, yaw=lab.yaw, label=lab.kind, track_id=lab.track_id,
              velocity=lab.velocity[:, :2]).transformed(rig_from_world)
    inb = (np.abs(b.center[:, 0]) <= EXTENT_M) & (np.abs(b.center[:, 1]) <= EXTENT_M)
    b = b.select(inb)
    n_lidar = count_in_boxes(lidar.xyz, b.center, b.size, b.yaw, use_z=True)
    b.num_lidar_pts = n_lidar.astype(np.int32)
    b = b.select(n_lidar >= 1)
    b.num_radar_pts = count_radar(b, geometry.apply(rig_from_world, radar_xyz), radar_t, t).astype(np.int32)
    return b


def drivable_polygons(road: Road, world_from_rig: np.ndarray, reach: float = 140.0) -> list[np.ndarray]:
    """Drivable area near the ego as (K,2) polygons (x, y metres) in the rig frame."""
    xe = float(world_from_rig[0, 3])
    xs = np.arange(xe - reach, xe + reach + 1e-6, 5.0)
    polys_w: list[np.ndarray] = []
    edge = road.carriage_half

    def strip(d_lo: float, d_hi: float) -> np.ndarray:
        right = np.stack([xs, road.to_world(xs, d_lo)], -1)
        left = np.stack([xs[::-1], road.to_world(xs[::-1], d_hi)], -1)
        return np.concatenate([right, left], 0)

    if road.kind == "urban":
        polys_w.append(strip(-edge, edge))
        for c in road.cross_x:
            if abs(c - xe) < reach + road.cross_half:
                h = road.cross_half
                ye = float(world_from_rig[1, 3])
                polys_w.append(np.array([[c - h, ye - reach], [c + h, ye - reach], [c + h, ye + reach], [c - h, ye + reach]]))
    else:
        polys_w.append(strip(-edge, -road.median_half))
        polys_w.append(strip(road.median_half, edge))
    rig_from_world = geometry.se3_inv(world_from_rig)
    out = []
    for p in polys_w:
        p3 = np.concatenate([p, np.full((len(p), 1), world_from_rig[2, 3])], 1)
        out.append(geometry.apply(rig_from_world, p3)[:, :2].astype(np.float64))
    return out
