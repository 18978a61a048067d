"""Interpolate a track's boxes between its keyframes, in the world frame.

A keyframe is a box a person placed or checked: its centre (m) and yaw (rad) in the rig frame of its
frame and that frame's ``world_from_rig`` (4,4). The boxes between two keyframes are interpolated in
the WORLD frame, so the ego's own motion is removed: a parked car seen from a moving ego stays where
it is, a car driving beside the ego moves as it drove. Position and size are linear in time, the yaw
turns along the shorter arc (from 179 degrees to -179 degrees is 2 degrees, not 358). The results are
put back into each target frame's rig frame with that frame's ``world_from_rig``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from core import geometry
from core.errors import DataError

__all__ = ["TrackBoxes", "interpolate_world", "interpolate_rig", "to_world", "to_rig"]


@dataclass(frozen=True)
class TrackBoxes:
    """Boxes of one track in one frame of reference: center (M,3) m, yaw (M,) rad, size (M,3) m."""

    center: np.ndarray
    yaw: np.ndarray
    size: np.ndarray


def to_world(center_rig: npt.ArrayLike, yaw_rig: npt.ArrayLike,
             world_from_rig: npt.ArrayLike) -> tuple[np.ndarray, np.ndarray]:
    """Rig-frame centres (M,3) and yaws (M,) -> world, with per-box poses (M,4,4)."""
    T = np.asarray(world_from_rig, np.float64).reshape(-1, 4, 4)
    c = np.asarray(center_rig, np.float64).reshape(-1, 3)
    cw = np.einsum("mij,mj->mi", T[:, :3, :3], c) + T[:, :3, 3]
    yw = geometry.wrap_angle(np.asarray(yaw_rig, np.float64).reshape(-1) + geometry.yaw_of(T))
    return cw, yw


def to_rig(center_world: npt.ArrayLike, yaw_world: npt.ArrayLike,
           world_from_rig: npt.ArrayLike) -> tuple[np.ndarray, np.ndarray]:
    """World centres (M,3) and yaws (M,) -> the rig frames of poses (M,4,4)."""
    T = np.linalg.inv(np.asarray(world_from_rig, np.float64).reshape(-1, 4, 4))  # rig_from_world
    c = np.asarray(center_world, np.float64).reshape(-1, 3)
    cr = np.einsum("mij,mj->mi", T[:, :3, :3], c) + T[:, :3, 3]
    yr = geometry.wrap_angle(np.asarray(yaw_world, np.float64).reshape(-1) + geometry.yaw_of(T))
    return cr, yr


def interpolate_world(key_t: npt.ArrayLike, key: TrackBoxes, t: npt.ArrayLike) -> TrackBoxes:
    """Boxes at times ``t`` (M,) s from keyframes at ``key_t`` (K,) s (K >= 2, any order) in one frame.

    Each time falls between two consecutive keyframes (in time order) and is interpolated between
    them; DataError for fewer than two keyframes, two keyframes at the same time, or a time outside
    [first keyframe, last keyframe]."""
    kt = np.asarray(key_t, np.float64).reshape(-1)
    tq = np.asarray(t, np.float64).reshape(-1)
    if len(kt) < 2:
        raise DataError(f"interpolation needs at least two keyframes, got {len(kt)}")
    order = np.argsort(kt, kind="stable")
    kt = kt[order]
    if np.any(np.diff(kt) <= 0):
        raise DataError("two keyframes of the track are at the same time")
    if len(tq) and (tq.min() < kt[0] or tq.max() > kt[-1]):
        raise DataError(f"times must lie between the first and last keyframe ({kt[0]:g}..{kt[-1]:g} s)")
    c = np.asarray(key.center, np.float64).reshape(-1, 3)[order]
    s = np.asarray(key.size, np.float64).reshape(-1, 3)[order]
    y = np.asarray(key.yaw, np.float64).reshape(-1)[order]
    j = np.clip(np.searchsorted(kt, tq, side="right") - 1, 0, len(kt) - 2)  # (M,) segment index
    u = ((tq - kt[j]) / (kt[j + 1] - kt[j]))[:, None]  # (M,1) in [0, 1]
    dyaw = geometry.wrap_angle(y[j + 1] - y[j])  # the shorter arc, in [-pi, pi)
    return TrackBoxes(center=c[j] + u * (c[j + 1] - c[j]),
                      yaw=geometry.wrap_angle(y[j] + u[:, 0] * dyaw),
                      size=s[j] + u * (s[j + 1] - s[j]))


def interpolate_rig(key_t: npt.ArrayLike, key_rig: TrackBoxes, key_world_from_rig: npt.ArrayLike,
                    t: npt.ArrayLike, world_from_rig: npt.ArrayLike) -> TrackBoxes:
    """Keyframes given in their own rig frames (poses (K,4,4)) -> boxes at times ``t`` in the rig
    frames of poses ``world_from_rig`` (M,4,4), interpolated in the world frame (ego motion removed)."""
    cw, yw = to_world(key_rig.center, key_rig.yaw, key_world_from_rig)
    out = interpolate_world(key_t, TrackBoxes(center=cw, yaw=yw, size=np.asarray(key_rig.size)), t)
    cr, yr = to_rig(out.center, out.yaw, world_from_rig)
    return TrackBoxes(center=cr, yaw=yr, size=out.size)
