"""Label propagation from the LiDAR domain to the radar frame (paper III-B).

Labels are drawn on LiDAR at label time; the radar input is accumulated at a frame time. A
label moves by its own velocity over the gap (``dt = radar frame time - label time``), then the
radar detections inside its BEV footprint (grown by ``LabelConfig.box_margin_m``) are counted.
Clean-up, as the paper: labels within ``filter_range_m`` (BEV distance of the box centre from
the rig origin) with fewer than ``min_radar_points`` detections are dropped; labels beyond
that range are kept whatever their count.

Every label gets one reason code (checked in this order):
    INVALID  (4)  non-finite centre / size / yaw / velocity or length / width <= 0 (not counted)
    IGNORED  (3)  a user's ignore mark (counted, never kept for training)
    KEPT_FAR (2)  beyond filter_range_m: kept
    TOO_FEW  (1)  within range, fewer than min_radar_points detections: dropped
    KEPT     (0)  within range with enough detections

Counting is vectorised with a coarse BEV hash: points are sorted by (x cell, y cell); each box
looks only at the columns of cells that its bounding square touches, each column being one
contiguous run of the sorted points. Work is O(N log N + candidates), never an M x N matrix.
"""

from __future__ import annotations

import enum
from dataclasses import dataclass

import numpy as np

from core.config import LabelConfig
from core.errors import DataError
from core.types import Boxes, RadarPoints, Sequence

__all__ = ["Reason", "Propagation", "propagate", "move_boxes", "count_in_boxes",
           "closest_label_frame", "labels_for", "valid_boxes"]


class Reason(enum.IntEnum):
    """Why a label was kept or dropped (stored as uint8)."""

    KEPT = 0
    TOO_FEW = 1
    KEPT_FAR = 2
    IGNORED = 3
    INVALID = 4


@dataclass
class Propagation:
    """Result of :func:`propagate`, one row per input label.

    kept (M,) bool: use for training. reason (M,) u8: a :class:`Reason`. radar_count (M,) i32:
    detections inside the moved box (BEV, with margin; 0 for INVALID). boxes_moved: the labels
    after moving by velocity * dt (rig frame at the radar frame time). dt: the gap used (s).
    """

    kept: np.ndarray
    reason: np.ndarray
    radar_count: np.ndarray
    boxes_moved: Boxes
    dt: float = 0.0

    def __len__(self) -> int:
        return int(len(self.kept))

    @property
    def kept_boxes(self) -> Boxes:
        """The labels to train on (moved), with num_radar_pts set to the count."""
        b = self.boxes_moved.select(self.kept)
        b.num_radar_pts = self.radar_count[self.kept].astype(np.int32)
        return b

    def summary(self) -> dict[str, int]:
        """Number of labels per reason name."""
        return {r.name: int(np.sum(self.reason == r)) for r in Reason}


def closest_label_frame(label_times: np.ndarray, t: float) -> int:
    """Index of the label time closest to radar time t (ties -> the earlier). -1 if there are none."""
    lt = np.asarray(label_times, dtype=np.float64).reshape(-1)
    if len(lt) == 0:
        return -1
    if not np.isfinite(t):
        raise DataError(f"radar time {t} is not finite")
    return int(np.argmin(np.abs(lt - float(t))))


def labels_for(seq: Sequence, t: float, max_gap_s: float | None = None) -> tuple[Boxes | None, float]:
    """The labels of the labelled frame closest in time to radar time t, and ``dt = t - label time``
    (what :func:`propagate` takes). (None, 0.0) when no frame is labelled or the closest labelled
    frame is more than ``max_gap_s`` away. Frames are loaded nearest first until one has labels."""
    times = np.asarray(seq.times, dtype=np.float64)
    order = np.argsort(np.abs(times - float(t)), kind="stable")
    for i in order:
        if max_gap_s is not None and abs(times[i] - t) > max_gap_s:
            break
        fr = seq[int(i)]
        if fr.boxes is not None:
            return fr.boxes, float(t) - float(fr.t)
    return None, 0.0


def valid_boxes(boxes: Boxes) -> np.ndarray:
    """(M,) bool: finite centre / size / yaw / velocity and positive length and width."""
    with np.errstate(invalid="ignore"):
        ok: np.ndarray = (np.isfinite(boxes.center).all(1) & np.isfinite(boxes.size).all(1) & np.isfinite(boxes.yaw)
              & np.isfinite(boxes.velocity).all(1) & (boxes.size[:, 0] > 0) & (boxes.size[:, 1] > 0))
    return ok


def move_boxes(boxes: Boxes, dt: float) -> Boxes:
    """Boxes after moving their centres by velocity * dt (s); yaw and size unchanged."""
    out = boxes.select(slice(None))
    if dt != 0.0 and len(boxes):
        c = out.center.astype(np.float64)
        c[:, :2] += boxes.velocity.astype(np.float64) * float(dt)
        out.center = c.astype(np.float32)
    return out


def _check_points(points: RadarPoints | np.ndarray) -> np.ndarray:
    xyz = getattr(points, "xyz", points)
    xyz = np.asarray(xyz)
    if xyz.ndim != 2 or xyz.shape[1] not in (2, 3):
        raise DataError(f"radar points must be (N,2) or (N,3), got shape {xyz.shape}")
    return xyz[:, :2].astype(np.float64)


def count_in_boxes(xy: np.ndarray, center: np.ndarray, size: np.ndarray, yaw: np.ndarray,
                   margin: float = 0.0, cell_m: float = 2.0) -> np.ndarray:
    """Points (N,2) inside each rotated BEV box (M) grown by ``margin`` (m) -> (M,) int64.

    Boxes must be valid (see :func:`valid_boxes`); non-finite points are ignored. Boundary
    points (on the grown edge) count, as in ``core.geometry.points_in_boxes``.
    """
    xy = np.asarray(xy, dtype=np.float64).reshape(-1, 2)
    center = np.asarray(center, dtype=np.float64).reshape(-1, 3)
    size = np.asarray(size, dtype=np.float64).reshape(-1, 3)
    yaw = np.asarray(yaw, dtype=np.float64).reshape(-1)
    m = len(center)
    counts = np.zeros(m, dtype=np.int64)
    xy = xy[np.isfinite(xy).all(1)]
    if m == 0 or len(xy) == 0:
        return counts
    # Coarse hash: cell (ix, iy) -> key ix * ny + iy; sorted keys make each x-column of cells
    # [iy0, iy1] one contiguous slice.
    lo = xy.min(0)
    ij = np.floor((xy - lo) / cell_m).astype(np.int64)
    nx, ny = int(ij[:, 0].max()) + 1, int(ij[:, 1].max()) + 1
    key = ij[:, 0] * ny + ij[:, 1]
    order = np.argsort(key)
    skey, sxy = key[order], xy[order]
    half = size[:, :2] / 2 + margin  # (M,2)
    rad = np.hypot(half[:, 0], half[:, 1])  # bounding circle radius
    ix0 = np.clip(np.floor((center[:, 0] - rad - lo[0]) / cell_m).astype(np.int64), 0, nx)
    ix1 = np.clip(np.floor((center[:, 0] + rad - lo[0]) / cell_m).astype(np.int64), -1, nx - 1)
    iy0 = np.clip(np.floor((center[:, 1] - rad - lo[1]) / cell_m).astype(np.int64), 0, ny)
    iy1 = np.clip(np.floor((center[:, 1] + rad - lo[1]) / cell_m).astype(np.int64), -1, ny - 1)
    ncol = np.where((ix1 >= ix0) & (iy1 >= iy0), ix1 - ix0 + 1, 0)
    if ncol.sum() == 0:
        return counts
    box_of_col = np.repeat(np.arange(m), ncol)  # one row per (box, x column)
    col = ix0[box_of_col] + (np.arange(len(box_of_col)) - np.repeat(np.cumsum(ncol) - ncol, ncol))
    s = np.searchsorted(skey, col * ny + iy0[box_of_col], side="left")
    e = np.searchsorted(skey, col * ny + iy1[box_of_col], side="right")
    run = e - s
    tot = int(run.sum())
    if tot == 0:
        return counts
    # Expand the runs to candidate (box, point) pairs.
    box_of_pair = np.repeat(box_of_col, run)
    pt = np.repeat(s - (np.cumsum(run) - run), run) + np.arange(tot)
    d = sxy[pt] - center[box_of_pair, :2]
    c, sn = np.cos(yaw)[box_of_pair], np.sin(yaw)[box_of_pair]
    lx = c * d[:, 0] + sn * d[:, 1]
    ly = -sn * d[:, 0] + c * d[:, 1]
    inside = (np.abs(lx) <= half[box_of_pair, 0]) & (np.abs(ly) <= half[box_of_pair, 1])
    return np.bincount(box_of_pair[inside], minlength=m).astype(np.int64)


def propagate(boxes: Boxes | None, points: RadarPoints | np.ndarray, cfg: LabelConfig = LabelConfig(),
              dt: float = 0.0) -> Propagation:
    """Move labels to the radar frame, count detections inside, apply the paper's clean-up.

    boxes: labels in the rig frame at label time (velocity in m/s, rig frame; None = unlabelled
    frame, gives an empty result). points:
    RadarPoints (or an (N,2|3) array) in the rig frame at the radar frame time, usually the
    output of ``accumulate`` (RCS cut already applied). dt (s) = radar frame time - label time;
    ``|dt| > cfg.max_time_gap_s`` raises DataError (the labels are too far from that frame).
    """
    if boxes is None:  # an unlabelled frame: nothing to propagate
        boxes = Boxes.empty()
    if not isinstance(boxes, Boxes):
        raise DataError(f"propagate expects Boxes, got {type(boxes).__name__}")
    dt = float(dt)
    if not np.isfinite(dt):
        raise DataError(f"label propagation time gap dt = {dt} is not finite")
    if abs(dt) > cfg.max_time_gap_s:
        raise DataError(f"label time is {dt:+.3f} s from the radar frame, more than "
                        f"labels.max_time_gap_s = {cfg.max_time_gap_s} s")
    xy = _check_points(points)
    m = len(boxes)
    moved = move_boxes(boxes, dt)
    valid = valid_boxes(moved)
    count = np.zeros(m, dtype=np.int32)
    if valid.any():
        count[valid] = count_in_boxes(xy, moved.center[valid], moved.size[valid], moved.yaw[valid],
                                      margin=cfg.box_margin_m)
    dist = np.hypot(moved.center[:, 0].astype(np.float64), moved.center[:, 1].astype(np.float64))
    reason = np.full(m, Reason.KEPT, dtype=np.uint8)
    with np.errstate(invalid="ignore"):
        far = dist > cfg.filter_range_m
    reason[~far & (count < cfg.min_radar_points)] = Reason.TOO_FEW
    reason[far] = Reason.KEPT_FAR
    reason[moved.ignore.astype(bool)] = Reason.IGNORED
    reason[~valid] = Reason.INVALID
    kept = (reason == Reason.KEPT) | (reason == Reason.KEPT_FAR)
    return Propagation(kept=kept, reason=reason, radar_count=count, boxes_moved=moved, dt=dt)
