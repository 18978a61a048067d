"""Pose interpolation with the quaternions computed once (recording readers call ``pose_at`` per frame).

Same maths as :func:`core.geometry.interpolate_poses` (linear translation, slerp rotation, clamped at
the ends), which recomputes the quaternions of the whole trajectory on every call.
"""

from __future__ import annotations

import numpy as np

from core import geometry

__all__ = ["PoseTrack"]


class PoseTrack:
    """world_from_rig (K,4,4) at sorted times (K,) s; ``at(t)`` -> (N,4,4)."""

    def __init__(self, times: np.ndarray, poses: np.ndarray, quats: np.ndarray | None = None) -> None:
        self.times = np.asarray(times, dtype=np.float64)
        self.poses = np.asarray(poses, dtype=np.float64)
        if quats is not None:
            self.quats = np.asarray(quats, dtype=np.float64)
        else:
            self.quats = geometry.rot_to_quat(self.poses[:, :3, :3]) if len(self.poses) else np.zeros((0, 4))

    def at(self, t: np.ndarray | float) -> np.ndarray:
        t = np.atleast_1d(np.asarray(t, dtype=np.float64))
        times, poses = self.times, self.poses
        if len(times) == 1:
            return np.repeat(poses[:1], len(t), axis=0)
        tc = np.clip(t, times[0], times[-1])
        i1 = np.clip(np.searchsorted(times, tc, side="right"), 1, len(times) - 1)
        i0 = i1 - 1
        span = times[i1] - times[i0]
        u = np.where(span > 0, (tc - times[i0]) / np.where(span > 0, span, 1), 0.0)
        qi = geometry.quat_slerp(self.quats[i0], self.quats[i1], u)
        out = np.zeros((len(t), 4, 4))
        out[:, :3, :3] = geometry.quat_to_rot(qi)
        out[:, :3, 3] = poses[i0, :3, 3] * (1 - u[:, None]) + poses[i1, :3, 3] * u[:, None]
        out[:, 3, 3] = 1.0
        return out


def transform_points(T: np.ndarray, x: np.ndarray, y: np.ndarray, z: np.ndarray) -> np.ndarray:
    """Apply one 4x4 transform to points given as columns -> (N,3) float32, computed in float64 per column
    (several times faster than a (N,3) @ (3,3) matmul for large clouds; same values)."""
    T = np.asarray(T, dtype=np.float64)
    x, y, z = (np.asarray(c, dtype=np.float64) for c in (x, y, z))
    out = np.empty((len(x), 3), np.float32)
    for i in range(3):
        out[:, i] = T[i, 0] * x + T[i, 1] * y + T[i, 2] * z + T[i, 3]
    return out
