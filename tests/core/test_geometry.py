import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from core import geometry as g


def _rand_pose(rng):
    q = rng.normal(size=4)
    return g.se3(g.quat_to_rot(q), rng.normal(size=3) * 10)


def test_se3_inverse_round_trip():
    rng = np.random.default_rng(0)
    for _ in range(20):
        T = _rand_pose(rng)
        np.testing.assert_allclose(T @ g.se3_inv(T), np.eye(4), atol=1e-12)
        p = rng.normal(size=(50, 3))
        np.testing.assert_allclose(g.apply(g.se3_inv(T), g.apply(T, p)), p, atol=1e-9)


def test_quaternion_round_trip_and_order():
    rng = np.random.default_rng(1)
    for _ in range(50):
        q = rng.normal(size=4)
        q /= np.linalg.norm(q)
        q = q if q[0] >= 0 else -q
        np.testing.assert_allclose(g.rot_to_quat(g.quat_to_rot(q)), q, atol=1e-9)
    # w, x, y, z order: 90 degrees about +z moves +x to +y
    q90 = np.array([np.cos(np.pi / 4), 0, 0, np.sin(np.pi / 4)])
    np.testing.assert_allclose(g.quat_to_rot(q90) @ [1, 0, 0], [0, 1, 0], atol=1e-12)


def test_interpolate_poses_midpoint():
    T0 = g.se3(g.rot_z(0.0), [0, 0, 0])
    T1 = g.se3(g.rot_z(np.pi / 2), [10, 0, 0])
    mid = g.interpolate_poses(np.array([0.0, 1.0]), np.stack([T0, T1]), np.array([0.5]))[0]
    np.testing.assert_allclose(mid[:3, 3], [5, 0, 0], atol=1e-12)
    np.testing.assert_allclose(g.yaw_of(mid), np.pi / 4, atol=1e-12)


@settings(max_examples=200, deadline=None)
@given(
    yaw=st.floats(-np.pi, np.pi), l=st.floats(0.5, 10), w=st.floats(0.5, 5),
    u=st.floats(-1.5, 1.5), v=st.floats(-1.5, 1.5),
)
def test_point_in_rotated_box(yaw, l, w, u, v):
    # a point at fractions (u, v) of the half-sizes along the box axes
    c = np.array([3.0, -2.0, 0.5])
    ax = np.array([np.cos(yaw), np.sin(yaw)])
    ay = np.array([-np.sin(yaw), np.cos(yaw)])
    xy = c[:2] + u * l / 2 * ax + v * w / 2 * ay
    p = np.array([[xy[0], xy[1], 0.5]])
    inside = g.points_in_boxes(p, c[None], np.array([[l, w, 2.0]]), np.array([yaw]))[0, 0]
    expected = abs(u) <= 1 and abs(v) <= 1
    if min(abs(abs(u) - 1), abs(abs(v) - 1)) > 1e-6:  # away from the border, exact
        assert inside == expected


def test_box_corners_ccw():
    corners = g.box_corners_bev(np.zeros((1, 3)), np.array([[4.0, 2.0, 1.5]]), np.array([0.0]))[0]
    np.testing.assert_allclose(corners, [[2, -1], [2, 1], [-2, 1], [-2, -1]])


def test_rot_to_quat_every_branch_and_batch():
    # trace-dominant, and 180-degree turns about x, y, z (each diagonal entry dominant once)
    rots = [np.eye(3), np.diag([1.0, -1, -1]), np.diag([-1.0, 1, -1]), np.diag([-1.0, -1, 1])]
    rng = np.random.default_rng(3)
    rots += [g.quat_to_rot(rng.normal(size=4)) for _ in range(20)]
    R = np.stack(rots)
    q = g.rot_to_quat(R)
    assert q.shape == (len(rots), 4)
    np.testing.assert_allclose(g.quat_to_rot(q), R, atol=1e-12)
    assert np.all(q[:, 0] >= 0)


def test_interpolate_poses_with_known_quaternions_matches():
    rng = np.random.default_rng(4)
    poses = np.stack([g.se3(g.quat_to_rot(rng.normal(size=4)), rng.normal(size=3)) for _ in range(6)])
    times = np.arange(6.0)
    t = rng.uniform(-1, 7, size=40)
    a = g.interpolate_poses(times, poses, t)
    b = g.interpolate_poses(times, poses, t, quats=g.rot_to_quat(poses[:, :3, :3]))
    np.testing.assert_allclose(a, b, atol=1e-12)
