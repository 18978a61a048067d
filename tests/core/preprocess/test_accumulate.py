"""Accumulation: window bounds, age, ego-motion compensation, RCS cut mask, bad input."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from core import geometry
from core.config import AccumConfig
from core.errors import DataError
from core.preprocess import accumulate, accumulate_all
from core.types import Frame, LidarSweep, MemorySequence, RadarPoints, SensorInfo


def _poses(speed: float, yaw_rate: float, t_end: float = 2.0):
    pt = np.linspace(0.0, t_end, 201)
    mats = np.stack([geometry.se3(geometry.rot_z(yaw_rate * t), [speed * t, 0.5 * speed * t * yaw_rate * t, 0.0])
                     for t in pt])
    return pt, mats


def _seq(rig_xyz_at_capture: np.ndarray, t: np.ndarray, speed=10.0, yaw_rate=0.3, frame_t=1.5, rcs=None):
    """Detections measured in the rig at capture time t, put into the world with the pose at t
    (what a source does), plus one frame at frame_t."""
    pt, mats = _poses(speed, yaw_rate)
    n = len(t)
    world = geometry.apply(geometry.interpolate_poses(pt, mats, t), rig_xyz_at_capture) if n else np.zeros((0, 3))
    pts = RadarPoints(xyz=world, doppler=np.arange(n), doppler_comp=np.zeros(n),
                      rcs=np.zeros(n) if rcs is None else rcs, azimuth=np.zeros(n), elevation=np.zeros(n), t=t,
                      sensor=np.arange(n) % 3)
    sensors = [SensorInfo(name=f"r{i}", kind="radar", rig_from_sensor=np.eye(4)) for i in range(3)]
    frame = Frame(index=0, t=frame_t, world_from_rig=geometry.interpolate_poses(pt, mats, [frame_t])[0],
                  lidar=LidarSweep.empty(frame_t))
    return MemorySequence(name="tiny", sensors=sensors, radar=pts, frames=[frame], pose_times=pt, pose_matrices=mats)


@settings(max_examples=40, deadline=None)
@given(speed=st.floats(0.0, 40.0), yaw_rate=st.floats(-1.0, 1.0),
       p=st.tuples(st.floats(-80, 80), st.floats(-80, 80), st.floats(-2, 5)),
       ages=st.lists(st.floats(0.0, 0.49), min_size=1, max_size=12))
def test_static_world_point_lands_at_one_rig_position(speed, yaw_rate, p, ages):
    frame_t = 1.5
    pt, mats = _poses(speed, yaw_rate)
    p_world = np.array(p, dtype=np.float64)
    t = frame_t - np.asarray(ages)
    # The rig saw the static point at different positions because the ego moved ...
    rig_from_world_t = geometry.se3_inv(geometry.interpolate_poses(pt, mats, t))
    measured = geometry.apply(rig_from_world_t, np.repeat(p_world[None], len(t), 0))
    seq = _seq(measured, t, speed, yaw_rate, frame_t)
    out = accumulate(seq, 0, AccumConfig(rcs_min_dbsm=-100))
    # ... after compensation every detection sits where the point is relative to the rig at frame time.
    expect = geometry.apply(geometry.se3_inv(seq.pose_at(frame_t)), p_world[None])[0]
    assert len(out) == len(t)
    np.testing.assert_allclose(out.xyz, np.repeat(expect[None], len(t), 0), atol=2e-3)
    np.testing.assert_allclose(np.sort(out.age), np.sort(frame_t - t).astype(np.float32), atol=1e-6)


def test_window_bounds_and_age():
    frame_t, w = 1.5, 0.5
    t = np.array([0.9, 1.0, 1.0000001, 1.2, 1.5, 1.6])
    seq = _seq(np.zeros((len(t), 3)), t, frame_t=frame_t)
    out = accumulate(seq, 0, AccumConfig(window_s=w, rcs_min_dbsm=-100))
    # frame.t - window < t <= frame.t
    np.testing.assert_array_equal(np.sort(out.t), [1.0000001, 1.2, 1.5])
    np.testing.assert_allclose(out.age, (frame_t - out.t).astype(np.float32))
    assert out.age.dtype == np.float32 and out.xyz.dtype == np.float32


def test_rcs_cut_keeps_dropped_available():
    t = np.linspace(1.1, 1.5, 6)
    rcs = np.array([-50.0, -40.0, -39.0, np.nan, 10.0, -40.1])
    xyz = np.zeros((6, 3))
    xyz[4, 0] = np.nan  # unusable coordinates are never kept either
    seq = _seq(xyz, t, rcs=rcs)
    allp, kept = accumulate_all(seq, 0, AccumConfig(rcs_min_dbsm=-40.0))
    assert len(allp) == 6 and allp.age is not None
    np.testing.assert_array_equal(kept, [False, True, True, False, False, False])
    cut = accumulate(seq, 0, AccumConfig(rcs_min_dbsm=-40.0))
    np.testing.assert_array_equal(cut.rcs, allp.rcs[kept])
    np.testing.assert_array_equal(cut.doppler, allp.doppler[kept])  # columns travel together


def test_empty_window_gives_empty_points_with_age():
    seq = _seq(np.zeros((0, 3)), np.zeros(0))
    out = accumulate(seq, 0)
    assert len(out) == 0 and out.age is not None and out.xyz.shape == (0, 3)
    allp, kept = accumulate_all(seq, 0)
    assert kept.shape == (0,)


def test_bad_frame_index_and_window():
    seq = _seq(np.zeros((1, 3)), np.array([1.4]))
    with pytest.raises(DataError, match="frame index 3 out of range"):
        accumulate(seq, 3)
    with pytest.raises(DataError, match="window_s"):
        accumulate(seq, 0, AccumConfig(window_s=0.0))


@pytest.mark.parametrize("t", [-1.0, 0.0, 1e-4, 0.73, 1.0, 1.9999, 2.0, 3.0])
def test_fast_pose_lookup_equals_sequence_pose_at(t):
    from core.preprocess.accumulate import pose_at

    seq = _seq(np.zeros((1, 3)), np.array([1.4]))
    np.testing.assert_allclose(pose_at(seq, t), seq.pose_at(t), atol=1e-12)


def test_sequence_without_poses():
    seq = _seq(np.zeros((1, 3)), np.array([1.4]))
    seq.pose_times = np.zeros(0)
    seq.pose_matrices = np.zeros((0, 4, 4))
    with pytest.raises(DataError, match="has no ego poses"):
        accumulate(seq, 0)
