"""Track interpolation (core.labels.interpolate): linear position and size, yaw on the shorter arc,
ego motion removed (a parked car seen from a moving, turning ego stays put in the world)."""

import numpy as np
import pytest

from core import geometry
from core.errors import DataError
from core.labels.interpolate import TrackBoxes, interpolate_rig, interpolate_world, to_rig


def tb(c, y, s):
    return TrackBoxes(center=np.asarray(c, float), yaw=np.asarray(y, float), size=np.asarray(s, float))


def test_linear_position_and_size():
    k = tb([[0, 0, 1], [10, 4, 1]], [0.0, 0.0], [[4, 2, 1.5], [5, 2, 1.5]])
    out = interpolate_world([0.0, 2.0], k, [0.5, 1.0, 2.0])
    np.testing.assert_allclose(out.center, [[2.5, 1, 1], [5, 2, 1], [10, 4, 1]])
    np.testing.assert_allclose(out.size[:, 0], [4.25, 4.5, 5.0])


def test_yaw_across_pi_takes_the_short_arc():
    k = tb([[0, 0, 0], [1, 0, 0]], [np.deg2rad(170), np.deg2rad(-170)], [[1, 1, 1]] * 2)
    out = interpolate_world([0.0, 1.0], k, [0.25, 0.5, 0.75])
    deg = np.rad2deg(out.yaw)
    np.testing.assert_allclose(np.abs(deg), [175, 180, 175], atol=1e-6)  # through 180, not through 0
    assert np.all(np.abs(deg) > 170)


def test_three_keyframes_piecewise_and_unsorted():
    k = tb([[10, 0, 0], [0, 0, 0], [10, 10, 0]], [0, 0, 0], [[1, 1, 1]] * 3)
    out = interpolate_world([1.0, 0.0, 2.0], k, [0.5, 1.5])
    np.testing.assert_allclose(out.center[:, :2], [[5, 0], [10, 5]])


def test_parked_car_from_a_moving_ego_stays_put():
    """The ego drives and turns; a parked car's keyframes at t=0 and t=2 are given in each frame's rig
    frame. Every interpolated box is at the same world pose; interpolating in the rig frame would not."""
    car_w, car_yaw_w = np.array([30.0, 8.0, 0.8]), 0.7
    times = np.linspace(0.0, 2.0, 11)
    poses = np.stack([geometry.se3(geometry.rot_z(0.3 * t), [8.0 * t, 1.5 * t * t, 0.0]) for t in times])
    c_rig, y_rig = to_rig(np.repeat(car_w[None], len(times), 0), np.full(len(times), car_yaw_w), poses)
    key = tb(c_rig[[0, -1]], y_rig[[0, -1]], [[4.5, 1.9, 1.6]] * 2)
    out = interpolate_rig(times[[0, -1]], key, poses[[0, -1]], times[1:-1], poses[1:-1])
    np.testing.assert_allclose(out.center, c_rig[1:-1], atol=1e-9)
    np.testing.assert_allclose(geometry.wrap_angle(out.yaw - y_rig[1:-1]), 0.0, atol=1e-9)
    naive = c_rig[0] + (c_rig[-1] - c_rig[0]) * 0.5  # rig-frame interpolation at the middle frame
    assert np.linalg.norm(naive - c_rig[5]) > 1.0  # the check above is not trivially true


def test_refusals():
    k = tb([[0, 0, 0], [1, 0, 0]], [0, 0], [[1, 1, 1]] * 2)
    with pytest.raises(DataError, match="at least two keyframes"):
        interpolate_world([0.0], tb([[0, 0, 0]], [0], [[1, 1, 1]]), [0.0])
    with pytest.raises(DataError, match="same time"):
        interpolate_world([1.0, 1.0], k, [1.0])
    with pytest.raises(DataError, match="between the first and last"):
        interpolate_world([0.0, 1.0], k, [1.5])
