"""The synthetic world through the recording formats: nuScenes folder, ROS 2 mcap / sqlite3, ROS 1."""

import numpy as np
import pytest

from core import geometry
from core.sources import nuscenes, rosbag


@pytest.fixture(scope="module")
def seq():
    from core.sources.synthetic import make_sequence

    s = make_sequence("urban", seed=2, duration_s=1.0, rig="nuscenes5")
    for i in range(len(s)):  # build (and cache) the frames once for all the writers
        s[i]
    return s


def _sorted(p):
    return p.select(np.lexsort((p.xyz[:, 1], p.xyz[:, 0], p.t)))


def _same_radar(a, b, sensor_map, dt=0.0):
    a, b = _sorted(a), _sorted(b)
    assert len(a) == len(b) > 100
    np.testing.assert_allclose(b.xyz, a.xyz, atol=5e-5)
    np.testing.assert_allclose(b.t - dt, a.t, atol=1e-6)
    for col in ("doppler", "doppler_comp", "rcs", "azimuth", "elevation"):
        np.testing.assert_allclose(getattr(b, col), getattr(a, col), atol=5e-5, err_msg=col)
    np.testing.assert_array_equal(b.sensor, sensor_map[a.sensor])


def _same_frame(fa, fb):
    np.testing.assert_allclose(fb.lidar.xyz, fa.lidar.xyz, atol=2e-5)
    np.testing.assert_array_equal(fb.lidar.ring, fa.lidar.ring)
    np.testing.assert_allclose(fb.world_from_rig, fa.world_from_rig, atol=1e-9)
    ba, bb = fa.boxes, fb.boxes
    assert len(ba) == len(bb) > 0
    np.testing.assert_allclose(bb.center, ba.center, atol=1e-4)
    np.testing.assert_allclose(bb.size, ba.size, atol=1e-6)
    np.testing.assert_allclose(geometry.wrap_angle(bb.yaw - ba.yaw), 0, atol=1e-5)
    np.testing.assert_array_equal(bb.label, ba.label)
    np.testing.assert_array_equal(bb.num_lidar_pts, ba.num_lidar_pts)
    np.testing.assert_array_equal(bb.num_radar_pts, ba.num_radar_pts)


def test_synthetic_nuscenes_roundtrip(seq, tmp_path):
    nuscenes.write(seq, tmp_path, scene_name="synthetic-0")
    r = nuscenes.load(tmp_path)
    assert len(r) == len(seq) and r.key_frames().tolist() == [0, 5]
    idx = {s.name: i for i, s in enumerate(r.sensors)}
    smap = np.array([idx[s.name] for s in seq.sensors])
    _same_radar(seq.radar_between(-1e9, 1e9), r.radar_between(-1e9, 1e9), smap)
    np.testing.assert_allclose(r.pose_at(seq.times), seq.pose_at(seq.times), atol=1e-9)
    for k in r.key_frames():
        _same_frame(seq[k], r[k])
    assert r[1].boxes is None


@pytest.mark.parametrize("storage", ["mcap", "sqlite3", "ros1"])
def test_synthetic_bag_roundtrip(seq, tmp_path, storage):
    path = tmp_path / ("d.bag" if storage == "ros1" else "d")
    rosbag.write(seq, path, storage)
    r = rosbag.load(path)
    t_min = min(seq.pose_times.min(), seq.times[0])
    dt = float(np.ceil(-t_min)) if t_min < 0 else 0.0  # ROS times are >= 0: the writer shifts by whole seconds
    assert len(r) == len(seq)
    np.testing.assert_allclose(r.times - dt, seq.times, atol=1e-9)
    _same_radar(seq.radar_between(-1e9, 1e9), r.radar_between(-1e9, 1e9), np.arange(len(seq.sensors)), dt)
    np.testing.assert_allclose(r.pose_matrices, seq.pose_matrices, atol=1e-9)
    for k in (0, len(seq) - 1):
        _same_frame(seq[k], r[k])
