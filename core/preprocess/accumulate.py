"""Temporal accumulation of radar peaks with ego-motion compensation (paper III-A).

All radars of the rig are gathered over the last ``AccumConfig.window_s`` seconds
(``frame.t - window_s < t <= frame.t``). Sources deliver each detection in the WORLD frame,
already placed with the ego pose at its own capture time (``Sequence.radar_between``), so
ego-motion compensation is one rigid transform for every detection: world -> rig at the frame
time, ``rig_from_world = inv(seq.pose_at(frame.t))`` (evaluated by :func:`pose_at`). A static
world point therefore lands at the same rig position whatever its capture time; moving objects
keep the smear of their own motion (the paper does not extrapolate them, neither do we).

``age = frame.t - t`` (s, >= 0). The RCS cut drops detections below ``rcs_min_dbsm``; the
dropped ones stay available through :func:`accumulate_all` so the app can show what the
cutoff removed.
"""

from __future__ import annotations

import numpy as np

from core import geometry
from core.config import AccumConfig
from core.errors import DataError
from core.types import RadarPoints, Sequence

__all__ = ["accumulate", "accumulate_all", "to_rig", "pose_at"]


def to_rig(points: RadarPoints, rig_from_world: np.ndarray, t_frame: float) -> RadarPoints:
    """World-frame detections -> rig frame of one instant (4x4 ``rig_from_world``), age set.

    Returns a new record; xyz (N,3) f32 rig frame, age (N,) f32 = t_frame - t (s).
    """
    T = np.asarray(rig_from_world, dtype=np.float64)
    if T.shape != (4, 4) or not np.all(np.isfinite(T)):
        raise DataError(f"rig_from_world must be a finite 4x4 matrix, got shape {T.shape}")
    out = points.select(slice(None))
    # (N,3) @ (3,3)^T in float64: world coordinates can be kilometres from the origin.
    out.xyz = (points.xyz.astype(np.float64) @ T[:3, :3].T + T[:3, 3]).astype(np.float32)
    out.age = (float(t_frame) - points.t).astype(np.float32)
    return out


def pose_at(seq: Sequence, t: float) -> np.ndarray:
    """``seq.pose_at(t)`` as a float64 (4,4) world_from_rig; DataError when the drive has no poses."""
    if len(getattr(seq, "pose_times", ())) == 0 and type(seq).pose_at is Sequence.pose_at:
        raise DataError(f"sequence {getattr(seq, 'name', '?')!r} has no ego poses")
    return np.asarray(seq.pose_at(t), dtype=np.float64)


def _frame_time(seq: Sequence, index: int) -> float:
    n = len(seq)
    if not isinstance(index, (int, np.integer)) or not -n <= int(index) < n:
        raise DataError(f"frame index {index!r} out of range for sequence {getattr(seq, 'name', '?')!r} "
                        f"with {n} frames")
    t = float(seq.times[int(index)])
    if not np.isfinite(t):
        raise DataError(f"frame {index} of sequence {getattr(seq, 'name', '?')!r} has time {t}")
    return t


def accumulate_all(seq: Sequence, index: int, cfg: AccumConfig = AccumConfig()) -> tuple[RadarPoints, np.ndarray]:
    """All detections of the window in the rig frame at ``seq[index].t`` (age set), before the RCS cut.

    Returns ``(points, kept)``: kept (N,) bool is True where ``rcs >= cfg.rcs_min_dbsm`` and the
    coordinates are finite (NaN RCS counts as below the cut). ``points.select(kept)`` is what
    :func:`accumulate` returns.
    """
    if not (cfg.window_s > 0 and np.isfinite(cfg.window_s)):
        raise DataError(f"accum.window_s must be a positive number of seconds, got {cfg.window_s}")
    t = _frame_time(seq, index)
    pts = seq.radar_between(t - cfg.window_s, t)
    if len(pts) == 0:
        empty = RadarPoints.empty()
        empty.age = np.zeros(0, np.float32)
        return empty, np.zeros(0, bool)
    rig_from_world = geometry.se3_inv(pose_at(seq, t))
    out = to_rig(pts, rig_from_world, t)
    with np.errstate(invalid="ignore"):
        kept = (out.rcs >= np.float32(cfg.rcs_min_dbsm)) & np.isfinite(out.xyz).all(axis=1)
    return out, kept


def accumulate(seq: Sequence, index: int, cfg: AccumConfig = AccumConfig()) -> RadarPoints:
    """Detections of all radars over the window, rig frame at ``seq[index].t``, age set, RCS cut applied.

    xyz (N,3) f32 metres in the rig frame at the frame time; age (N,) f32 seconds; the other
    columns as the source gave them (doppler and doppler_comp both travel).
    """
    pts, kept = accumulate_all(seq, index, cfg)
    if kept.all():
        return pts
    return pts.select(kept)
