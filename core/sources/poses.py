"""Pose interpolation with the quaternions computed once (recording readers call ``pose_at`` per frame).

Thin holder over :func:`core.geometry.interpolate_poses` (linear translation, slerp rotation, clamped
at the ends) for tracks whose quaternions are known already (ROS /tf messages carry them).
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
        return geometry.interpolate_poses(self.times, self.poses, t, quats=self.quats)


def transform_points(T: np.ndarray, x: np.ndarray, y: np.ndarray, z: np.ndarray) -> np.ndarray:
    """Apply one 4x4 transform to points given as columns -> (N,3) float32, computed in float64 per column
    (several times faster than a (N,3) @ (3,3) matmul for large clouds; same values)."""
    T = np.asarray(T, dtype=np.float64)
    x, y, z = (np.asarray(c, dtype=np.float64) for c in (x, y, z))
    out = np.empty((len(x), 3), np.float32)
    for i in range(3):
        out[:, i] = T[i, 0] * x + T[i, 1] * y + T[i, 2] * z + T[i, 3]
    return out
