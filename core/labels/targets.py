"""Training targets at head resolution, built from labels and free-space states.

All arrays are at the detection head grid (``grid.scaled(4)``, H4 x W4, 1 m per pixel at the paper's
800 px / 100 m) except the free-space states, which stay at ``grid.scaled(2)``.

    cls    (H4, W4) int64   0 background, 1 + label for foreground pixels
    obj    (H4, W4) int64   index of the object (into ``boxes``) a foreground pixel belongs to, -1 elsewhere
    reg    (6, H4, W4) f32  dx, dy (m, pixel centre -> box centre, rig frame), log(width), log(length),
                            sin(yaw), cos(yaw); zero where obj == -1
    ignore (H4, W4) bool    footprints of labels that are not trained on (dropped by propagation or
                            marked ignore) where no kept object claims the pixel: neither background
                            nor foreground in the loss
    occ    (H2, W2) uint8   free-space states (0 free, 1 occupied, 2 unobserved, 3 partial), passed through
    boxes  Boxes            the kept labels, in ``obj`` order

A foreground pixel is a head pixel whose centre lies inside the box footprint (BEV rectangle). Objects
smaller than a head pixel still get the pixel that contains their centre. Where footprints overlap,
the pixel goes to the object whose centre is nearest (distance normalised by the box half-size).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from core.config import Grid
from core.errors import DataError
from core.types import Boxes

__all__ = ["Targets", "make_targets", "footprint_pixels", "HEAD_STRIDE", "OCC_STRIDE", "encode_regression"]

HEAD_STRIDE = 4  # detection heads at 1/4 of the input
OCC_STRIDE = 2  # free-space head at 1/2
_MIN_SIZE_M = 0.05  # log() floor for degenerate sizes


@dataclass
class Targets:
    cls: np.ndarray
    obj: np.ndarray
    reg: np.ndarray
    ignore: np.ndarray
    occ: np.ndarray
    boxes: Boxes

    def foreground_mask(self, i: int) -> np.ndarray:
        """(H4, W4) bool: the foreground pixels of object i."""
        mask: np.ndarray = self.obj == i
        return mask


def footprint_pixels(boxes: Boxes, head: Grid) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Head pixels covered by each box: (box index (K,), row (K,), col (K,), normalised distance (K,)).

    Vectorised over boxes: every box gets the same square window of candidate pixels around its centre
    pixel (big enough for the largest box) and keeps those whose centre is inside its BEV rectangle,
    plus its centre pixel. Pixels outside the grid are dropped.
    """
    m = len(boxes)
    if m == 0:
        e = np.zeros(0, np.int64)
        return e, e, e, np.zeros(0)
    cx, cy = boxes.center[:, 0].astype(np.float64), boxes.center[:, 1].astype(np.float64)
    length = np.maximum(boxes.size[:, 0].astype(np.float64), 0.0)
    width = np.maximum(boxes.size[:, 1].astype(np.float64), 0.0)
    r_f, c_f = head.xy_to_rc(cx, cy)
    r0, c0 = np.floor(r_f).astype(np.int64), np.floor(c_f).astype(np.int64)
    reach = int(np.ceil(0.5 * np.hypot(length, width).max() / head.res)) + 1
    reach = min(reach, head.size_px)
    off = np.arange(-reach, reach + 1)
    rr = r0[:, None, None] + off[None, :, None]  # (M, K, 1)
    cc = c0[:, None, None] + off[None, None, :]  # (M, 1, K)
    rr, cc = np.broadcast_arrays(rr, cc)  # (M, K, K)
    px, py = head.rc_to_xy(rr, cc)
    dx, dy = px - cx[:, None, None], py - cy[:, None, None]
    cos, sin = np.cos(boxes.yaw)[:, None, None], np.sin(boxes.yaw)[:, None, None]
    lx = cos * dx + sin * dy  # along the heading
    ly = -sin * dx + cos * dy
    hl, hw = 0.5 * length[:, None, None], 0.5 * width[:, None, None]
    inside = (np.abs(lx) <= hl) & (np.abs(ly) <= hw)
    inside |= (rr == r0[:, None, None]) & (cc == c0[:, None, None])  # tiny objects: the centre pixel
    inside &= (rr >= 0) & (rr < head.size_px) & (cc >= 0) & (cc < head.size_px)
    dist = np.hypot(lx / np.maximum(hl, 1e-3), ly / np.maximum(hw, 1e-3))
    bi = np.broadcast_to(np.arange(m)[:, None, None], inside.shape)
    return bi[inside], rr[inside], cc[inside], dist[inside]


def encode_regression(boxes: Boxes, px: np.ndarray, py: np.ndarray, idx: np.ndarray) -> np.ndarray:
    """(6, K) regression targets of boxes[idx] seen from pixel centres (px, py) (metres, rig frame)."""
    c = boxes.center[idx].astype(np.float64)
    s = boxes.size[idx].astype(np.float64)
    yaw = boxes.yaw[idx].astype(np.float64)
    return np.stack([c[:, 0] - px, c[:, 1] - py,
                     np.log(np.maximum(s[:, 1], _MIN_SIZE_M)), np.log(np.maximum(s[:, 0], _MIN_SIZE_M)),
                     np.sin(yaw), np.cos(yaw)]).astype(np.float32)


def make_targets(boxes: Boxes | None, grid: Grid, freespace: np.ndarray | None = None,
                 kept: np.ndarray | None = None) -> Targets:
    """Targets for one frame.

    boxes: labels in the rig frame at the frame time (after propagation). kept: (M,) bool from
    ``core.labels.propagate`` (None = all kept); labels not kept, or with ``boxes.ignore`` set, or
    with a non-finite / non-positive size, become ignore regions instead of objects.
    grid: the INPUT grid (``Config.grid``); targets are built at ``grid.scaled(4)``.
    freespace: (H2, W2) uint8 states at ``grid.scaled(2)`` (None -> all unobserved).
    """
    if grid.size_px % 16:
        raise DataError(f"grid size {grid.size_px} px is not divisible by 16 (the encoder downsamples by 16)")
    head = grid.scaled(HEAD_STRIDE)
    occ_grid = grid.scaled(OCC_STRIDE)
    n = head.size_px
    if freespace is None:
        freespace = np.full((occ_grid.size_px, occ_grid.size_px), 2, np.uint8)
    freespace = np.asarray(freespace)
    if freespace.shape != (occ_grid.size_px, occ_grid.size_px):
        raise DataError(f"free-space states have shape {freespace.shape}, expected "
                        f"{(occ_grid.size_px, occ_grid.size_px)} (grid.scaled(2))")
    boxes = Boxes.empty() if boxes is None else boxes
    m = len(boxes)
    keep = np.ones(m, bool) if kept is None else np.asarray(kept, bool).reshape(-1)
    if keep.shape != (m,):
        raise DataError(f"kept mask has {keep.shape[0]} entries for {m} labels")
    finite = np.isfinite(boxes.center).all(1) & np.isfinite(boxes.size).all(1) & np.isfinite(boxes.yaw)
    valid = finite & (boxes.size[:, :2] > 0).all(1) if m else np.zeros(0, bool)
    train = keep & ~boxes.ignore & valid
    ign = ~train & finite
    kept_boxes = boxes.select(train)

    cls = np.zeros((n, n), np.int64)
    obj = np.full((n, n), -1, np.int64)
    reg = np.zeros((6, n, n), np.float32)
    ignore = np.zeros((n, n), bool)

    bi, rr, cc, dist = footprint_pixels(kept_boxes, head)
    if len(bi):
        flat = rr * n + cc
        order = np.lexsort((dist, flat))  # by pixel, nearest centre first
        flat, bi = flat[order], bi[order]
        first = np.r_[True, flat[1:] != flat[:-1]]
        flat, bi = flat[first], bi[first]
        r, c = flat // n, flat % n
        obj[r, c] = bi
        cls[r, c] = kept_boxes.label[bi].astype(np.int64) + 1
        px, py = head.rc_to_xy(r.astype(np.float64), c.astype(np.float64))
        reg[:, r, c] = encode_regression(kept_boxes, px, py, bi)
    ib, ir, ic, _ = footprint_pixels(boxes.select(ign), head)
    if len(ib):
        ignore[ir, ic] = True
        ignore &= obj < 0
    return Targets(cls=cls, obj=obj, reg=reg, ignore=ignore, occ=freespace.astype(np.uint8), boxes=kept_boxes)
