"""Rigid transforms, quaternions and box geometry (numpy, vectorised).

Conventions:
    rig frame: x forward, y left, z up.  Poses are 4x4 ``world_from_rig``; extrinsics
    ``rig_from_sensor``.  Quaternions are stored **w, x, y, z** (nuScenes order).
    Boxes: centre (x, y, z), size (length, width, height) with length along the heading,
    yaw about +z counter-clockwise from +x.

            y (left)
            ^
            |   +-------+      length along heading (yaw from +x, CCW)
            |   |   >   |
            |   +-------+
            +-----------> x (forward)
"""

from __future__ import annotations

import numpy as np
import numpy.typing as npt

__all__ = [
    "se3", "se3_inv", "apply", "apply_rot", "rot_z", "yaw_of", "quat_to_rot", "rot_to_quat",
    "quat_slerp", "interpolate_poses", "points_in_boxes", "box_corners_bev", "wrap_angle",
    "bev_iou",
]


def se3(R: npt.ArrayLike | None = None, t: npt.ArrayLike | None = None) -> np.ndarray:
    """4x4 transform from rotation (3,3) and translation (3,) (defaults: identity, zero)."""
    T = np.eye(4)
    if R is not None:
        T[:3, :3] = R
    if t is not None:
        T[:3, 3] = np.asarray(t, dtype=np.float64).reshape(3)
    return T


def se3_inv(T: np.ndarray) -> np.ndarray:
    """Inverse of one (4,4) or a stack (...,4,4) of rigid transforms."""
    T = np.asarray(T, dtype=np.float64)
    R = T[..., :3, :3]
    t = T[..., :3, 3]
    Rt = np.swapaxes(R, -1, -2)
    out = np.zeros_like(T)
    out[..., :3, :3] = Rt
    out[..., :3, 3] = -np.einsum("...ij,...j->...i", Rt, t)
    out[..., 3, 3] = 1.0
    return out


def apply(T: np.ndarray, pts: np.ndarray) -> np.ndarray:
    """Apply (4,4) to points (N,3), or a stack (N,4,4) to (N,3) row by row. Keeps float dtype of pts."""
    pts = np.asarray(pts)
    dtype = pts.dtype if np.issubdtype(pts.dtype, np.floating) else np.float64
    T = np.asarray(T, dtype=np.float64)
    out: np.ndarray
    if T.ndim == 2:
        out = pts.astype(np.float64) @ T[:3, :3].T + T[:3, 3]
    else:
        out = np.einsum("nij,nj->ni", T[:, :3, :3], pts.astype(np.float64)) + T[:, :3, 3]
    res: np.ndarray = out.astype(dtype, copy=False)
    return res


def apply_rot(T: np.ndarray, vec: np.ndarray) -> np.ndarray:
    """Rotate direction vectors (N,3) by the rotation part of T (no translation)."""
    vec = np.asarray(vec)
    return (vec.astype(np.float64) @ np.asarray(T, dtype=np.float64)[:3, :3].T).astype(
        vec.dtype if np.issubdtype(vec.dtype, np.floating) else np.float64, copy=False
    )


def rot_z(yaw: float | np.ndarray) -> np.ndarray:
    """Rotation about +z by yaw radians (CCW). Scalar -> (3,3); array (N,) -> (N,3,3)."""
    yaw = np.asarray(yaw, dtype=np.float64)
    c, s = np.cos(yaw), np.sin(yaw)
    R = np.zeros(yaw.shape + (3, 3))
    R[..., 0, 0] = c
    R[..., 0, 1] = -s
    R[..., 1, 0] = s
    R[..., 1, 1] = c
    R[..., 2, 2] = 1.0
    return R


def yaw_of(R: np.ndarray) -> np.ndarray:
    """Heading (rad) of rotation(s) (...,3,3) or transform(s) (...,4,4): atan2(R10, R00)."""
    R = np.asarray(R)
    yaw: np.ndarray = np.arctan2(R[..., 1, 0], R[..., 0, 0])
    return yaw


def wrap_angle(a: np.ndarray | float) -> np.ndarray:
    """Wrap angles to [-pi, pi)."""
    w: np.ndarray = (np.asarray(a) + np.pi) % (2 * np.pi) - np.pi
    return w


def quat_to_rot(q: np.ndarray) -> np.ndarray:
    """Quaternion(s) **w, x, y, z** (...,4) -> rotation matrices (...,3,3). Normalises first."""
    q = np.asarray(q, dtype=np.float64)
    q = q / np.linalg.norm(q, axis=-1, keepdims=True)
    w, x, y, z = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
    R = np.empty(q.shape[:-1] + (3, 3))
    R[..., 0, 0] = 1 - 2 * (y * y + z * z)
    R[..., 0, 1] = 2 * (x * y - w * z)
    R[..., 0, 2] = 2 * (x * z + w * y)
    R[..., 1, 0] = 2 * (x * y + w * z)
    R[..., 1, 1] = 1 - 2 * (x * x + z * z)
    R[..., 1, 2] = 2 * (y * z - w * x)
    R[..., 2, 0] = 2 * (x * z - w * y)
    R[..., 2, 1] = 2 * (y * z + w * x)
    R[..., 2, 2] = 1 - 2 * (x * x + y * y)
    return R


def rot_to_quat(R: np.ndarray) -> np.ndarray:
    """Rotation matrix (3,3) or (...,3,3) -> quaternion **w, x, y, z** with w >= 0 (vectorised).

    Shepperd's method: per matrix, the largest of (trace, R00, R11, R22) picks the stable formula.
    """
    R = np.asarray(R, dtype=np.float64)
    m = R.reshape(-1, 3, 3)
    m00, m11, m22 = m[:, 0, 0], m[:, 1, 1], m[:, 2, 2]
    tr = m00 + m11 + m22
    case = np.argmax(np.stack([tr, m00, m11, m22], 1), axis=1)
    d = np.stack([tr, m00 - m11 - m22, m11 - m00 - m22, m22 - m00 - m11], 1)  # 4 q_k^2 - 1 per case
    s = 2.0 * np.sqrt(np.maximum(1.0 + d[np.arange(len(m)), case], 1e-300))  # 4 |q_case|
    a = m[:, 2, 1] - m[:, 1, 2]
    b = m[:, 0, 2] - m[:, 2, 0]
    c = m[:, 1, 0] - m[:, 0, 1]
    xy = m[:, 0, 1] + m[:, 1, 0]
    xz = m[:, 0, 2] + m[:, 2, 0]
    yz = m[:, 1, 2] + m[:, 2, 1]
    cand = np.stack([
        np.stack([0.25 * s, a / s, b / s, c / s], 1),
        np.stack([a / s, 0.25 * s, xy / s, xz / s], 1),
        np.stack([b / s, xy / s, 0.25 * s, yz / s], 1),
        np.stack([c / s, xz / s, yz / s, 0.25 * s], 1),
    ], 1)  # (N, case, 4)
    q: np.ndarray = cand[np.arange(len(m)), case]
    q = np.where(q[:, :1] < 0, -q, q)
    q /= np.linalg.norm(q, axis=-1, keepdims=True)
    return q.reshape(R.shape[:-2] + (4,))


def quat_slerp(q0: np.ndarray, q1: np.ndarray, u: np.ndarray) -> np.ndarray:
    """Spherical interpolation between quaternions (N,4) w,x,y,z at fractions u (N,)."""
    q0 = np.asarray(q0, dtype=np.float64)
    q1 = np.asarray(q1, dtype=np.float64).copy()
    u = np.asarray(u, dtype=np.float64)[..., None]
    dot = np.sum(q0 * q1, axis=-1, keepdims=True)
    q1 = np.where(dot < 0, -q1, q1)
    dot = np.abs(dot).clip(-1.0, 1.0)
    theta = np.arccos(dot)
    sin_t = np.sin(theta)
    small = sin_t < 1e-6
    w0 = np.where(small, 1 - u, np.sin((1 - u) * theta) / np.where(small, 1, sin_t))
    w1 = np.where(small, u, np.sin(u * theta) / np.where(small, 1, sin_t))
    q: np.ndarray = w0 * q0 + w1 * q1
    q /= np.linalg.norm(q, axis=-1, keepdims=True)
    return q


def interpolate_poses(times: np.ndarray, poses: np.ndarray, t: npt.ArrayLike,
                      quats: np.ndarray | None = None) -> np.ndarray:
    """Poses (K,4,4) at sorted times (K,) evaluated at t (N,) or a scalar -> (N,4,4) or (1,4,4).

    Linear in translation, slerp in rotation; clamps outside [times[0], times[-1]].
    ``quats`` (K,4) w,x,y,z may be given when known; otherwise only the two poses bracketing
    each query are converted, so a call costs O(N), not O(K).
    """
    times = np.asarray(times, dtype=np.float64)
    poses = np.asarray(poses, dtype=np.float64)
    t = np.atleast_1d(np.asarray(t, dtype=np.float64))
    if len(times) == 1:
        return np.repeat(poses[:1], len(t), axis=0)
    tc = np.clip(t, times[0], times[-1])
    i1 = np.clip(np.searchsorted(times, tc, side="right"), 1, len(times) - 1)
    i0 = i1 - 1
    span = times[i1] - times[i0]
    u = np.where(span > 0, (tc - times[i0]) / np.where(span > 0, span, 1), 0.0)
    if quats is None:
        q0, q1 = rot_to_quat(poses[i0, :3, :3]), rot_to_quat(poses[i1, :3, :3])
    else:
        q0, q1 = np.asarray(quats)[i0], np.asarray(quats)[i1]
    qi = quat_slerp(q0, q1, u)
    out = np.zeros((len(t), 4, 4))
    out[:, :3, :3] = quat_to_rot(qi)
    out[:, :3, 3] = poses[i0, :3, 3] * (1 - u[:, None]) + poses[i1, :3, 3] * u[:, None]
    out[:, 3, 3] = 1.0
    return out


def points_in_boxes(
    pts: np.ndarray, center: np.ndarray, size: np.ndarray, yaw: np.ndarray, *, use_z: bool = True,
    margin: float = 0.0,
) -> np.ndarray:
    """Membership matrix (M boxes, N points) bool: point inside the rotated box.

    pts (N,3) and boxes (centre (M,3), size (M,3) = l,w,h, yaw (M,)) in the same frame.
    ``use_z=False`` tests the BEV footprint only (radar elevation is unreliable).
    ``margin`` (m) grows every box side. Memory is M*N booleans; callers chunk large inputs.
    """
    pts = np.asarray(pts, dtype=np.float64).reshape(-1, 3)
    center = np.asarray(center, dtype=np.float64).reshape(-1, 3)
    size = np.asarray(size, dtype=np.float64).reshape(-1, 3)
    yaw = np.asarray(yaw, dtype=np.float64).reshape(-1)
    if len(center) == 0 or len(pts) == 0:
        return np.zeros((len(center), len(pts)), dtype=bool)
    c, s = np.cos(yaw)[:, None], np.sin(yaw)[:, None]
    dx = pts[None, :, 0] - center[:, None, 0]
    dy = pts[None, :, 1] - center[:, None, 1]
    lx = c * dx + s * dy  # along the heading
    ly = -s * dx + c * dy
    half = size / 2 + margin
    inside = (np.abs(lx) <= half[:, 0:1]) & (np.abs(ly) <= half[:, 1:2])
    if use_z:
        inside &= np.abs(pts[None, :, 2] - center[:, None, 2]) <= half[:, 2:3]
    return inside


def box_corners_bev(center: np.ndarray, size: np.ndarray, yaw: np.ndarray) -> np.ndarray:
    """BEV corners (M,4,2), counter-clockwise: front-right, front-left, rear-left, rear-right."""
    center = np.asarray(center, dtype=np.float64).reshape(-1, 3)
    size = np.asarray(size, dtype=np.float64).reshape(-1, 3)
    yaw = np.asarray(yaw, dtype=np.float64).reshape(-1)
    hl, hw = size[:, 0] / 2, size[:, 1] / 2
    local = np.stack(
        [np.stack([hl, -hw], -1), np.stack([hl, hw], -1), np.stack([-hl, hw], -1), np.stack([-hl, -hw], -1)], 1
    )  # (M,4,2)
    c, s = np.cos(yaw)[:, None], np.sin(yaw)[:, None]
    x = c * local[..., 0] - s * local[..., 1] + center[:, None, 0]
    y = s * local[..., 0] + c * local[..., 1] + center[:, None, 1]
    return np.stack([x, y], -1)


def _clip_convex(poly: np.ndarray, clip: np.ndarray) -> np.ndarray:
    """Sutherland-Hodgman: the part of convex polygon ``poly`` (P,2) inside convex ``clip`` (4,2), both
    counter-clockwise -> (Q,2), possibly empty."""
    out = poly
    for a, b in zip(clip, np.roll(clip, -1, axis=0)):
        if not len(out):
            break
        e = b - a
        side = e[0] * (out[:, 1] - a[1]) - e[1] * (out[:, 0] - a[0])  # >= 0: left of a->b, inside
        nxt: list[np.ndarray] = []
        for q in range(len(out)):
            p0, p1, s0, s1 = out[q], out[(q + 1) % len(out)], side[q], side[(q + 1) % len(out)]
            if s0 >= 0:
                nxt.append(p0)
            if (s0 >= 0) != (s1 >= 0):
                nxt.append(p0 + (p1 - p0) * (s0 / (s0 - s1)))
        out = np.asarray(nxt, np.float64).reshape(-1, 2)
    return out


def _area(poly: np.ndarray) -> float:
    if len(poly) < 3:
        return 0.0
    x, y = poly[:, 0], poly[:, 1]
    return 0.5 * abs(float(np.dot(x, np.roll(y, -1)) - np.dot(y, np.roll(x, -1))))


def bev_iou(center_a: np.ndarray, size_a: np.ndarray, yaw_a: np.ndarray,
            center_b: np.ndarray, size_b: np.ndarray, yaw_b: np.ndarray) -> np.ndarray:
    """Bird's-eye IoU of rotated footprints (M, K) in [0, 1]: boxes a (M) against boxes b (K), centres
    (.,3) or (.,2) and sizes (.,3) l, w, h (m) in one frame, yaw (rad) about +z. Only pairs whose
    circumscribed circles meet are clipped (exactly, as convex polygons); the others are 0."""
    ca = np.asarray(center_a, np.float64).reshape(len(np.atleast_1d(yaw_a)), -1)
    cb = np.asarray(center_b, np.float64).reshape(len(np.atleast_1d(yaw_b)), -1)
    sa = np.asarray(size_a, np.float64).reshape(len(ca), -1)
    sb = np.asarray(size_b, np.float64).reshape(len(cb), -1)
    out = np.zeros((len(ca), len(cb)))
    if not len(ca) or not len(cb):
        return out
    pa = box_corners_bev(np.c_[ca[:, :2], np.zeros(len(ca))], np.c_[sa[:, :2], np.ones(len(ca))], yaw_a)
    pb = box_corners_bev(np.c_[cb[:, :2], np.zeros(len(cb))], np.c_[sb[:, :2], np.ones(len(cb))], yaw_b)
    ra, rb = np.hypot(sa[:, 0], sa[:, 1]) / 2, np.hypot(sb[:, 0], sb[:, 1]) / 2
    d = np.hypot(ca[:, None, 0] - cb[None, :, 0], ca[:, None, 1] - cb[None, :, 1])
    area_a, area_b = sa[:, 0] * sa[:, 1], sb[:, 0] * sb[:, 1]
    for i, k in zip(*np.nonzero(d < ra[:, None] + rb[None, :])):
        inter = _area(_clip_convex(pa[i], pb[k]))
        union = area_a[i] + area_b[k] - inter
        out[i, k] = inter / union if union > 0 else 0.0
    return out
