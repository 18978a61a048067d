"""ROS bags: round trips through ROS 2 mcap / sqlite3 and ROS 1, field aliases, PointCloud2 layouts, bad input."""

import json
import warnings
from pathlib import Path

import numpy as np
import pytest

from core.errors import DataError
from core.sources import rosbag
from core.sources.labelfiles import bag_sidecar
from core.sources.ros import messages as ros_msgs
from core.sources.ros.pointcloud import from_columns, to_columns
from core.sources.synthetic.tiny import tiny_sequence


@pytest.fixture(scope="module")
def seq():
    return tiny_sequence(1.0, seed=5)


def _sorted(p):
    return p.select(np.lexsort((p.xyz[:, 1], p.xyz[:, 0], p.t)))


@pytest.mark.parametrize("storage,fmt", [("mcap", "pointcloud2"), ("sqlite3", "nuscenes"), ("ros1", "pointcloud2"),
                                         ("ros1", "radarscan")])
def test_roundtrip(seq, tmp_path, storage, fmt):
    path = tmp_path / ("drive.bag" if storage == "ros1" else "drive")
    rosbag.write(seq, path, storage, radar_format=fmt)
    assert bag_sidecar.sidecar_path(path).exists()
    r = rosbag.load(path)
    assert len(r) == len(seq) and [s.kind for s in r.sensors] == ["radar"] * 5 + ["lidar"]
    assert [s.name for s in r.sensors][:2] == ["radar_front", "radar_front_left"]
    np.testing.assert_allclose(r.times, seq.times, atol=1e-9)
    np.testing.assert_allclose(r.pose_matrices, seq.pose_matrices, atol=1e-9)
    for a, b in zip(seq.sensors, r.sensors):
        np.testing.assert_allclose(b.rig_from_sensor, a.rig_from_sensor, atol=1e-9)
    a, b = _sorted(seq.radar_between(-1, 99)), _sorted(r.radar_between(-1, 99))
    assert len(a) == len(b) > 0
    np.testing.assert_array_equal(b.sensor, a.sensor)
    np.testing.assert_allclose(b.xyz, a.xyz, atol=2e-5)
    np.testing.assert_allclose(b.t, a.t, atol=1e-9)
    for col in ("doppler", "rcs", "azimuth", "elevation"):
        np.testing.assert_allclose(getattr(b, col), getattr(a, col), atol=2e-5, err_msg=col)
    # RadarScan has no compensated doppler: recomputed from the ego motion (the fake drive computes it the same way)
    np.testing.assert_allclose(b.doppler_comp, a.doppler_comp, atol=2e-5 if fmt != "radarscan" else 1e-3)
    for i in (0, len(seq) - 1):
        fa, fb = seq[i], r[i]
        np.testing.assert_allclose(fb.lidar.xyz, fa.lidar.xyz, atol=1e-5)
        np.testing.assert_array_equal(fb.lidar.ring, fa.lidar.ring)
        np.testing.assert_allclose(fb.world_from_rig, fa.world_from_rig, atol=1e-9)
        np.testing.assert_allclose(fb.boxes.center, fa.boxes.center, atol=1e-5)
        np.testing.assert_allclose(fb.boxes.size, fa.boxes.size)
        np.testing.assert_allclose(fb.boxes.velocity, fa.boxes.velocity, atol=1e-6)
        np.testing.assert_array_equal(fb.boxes.track_id, fa.boxes.track_id)
        np.testing.assert_array_equal(fb.boxes.label, fa.boxes.label)


def _custom_bag(path, topics, ros1=False):
    """topics: list of (topic, msgtype, [(t_ns, msg)]) written as they come."""
    ts = ros_msgs.typestore(ros1=ros1)
    ser = ts.serialize_ros1 if ros1 else ts.serialize_cdr
    if ros1:
        from rosbags.rosbag1 import Writer
        w = Writer(path)
    else:
        from rosbags.rosbag2 import StoragePlugin, Writer
        w = Writer(path, version=9, storage_plugin=StoragePlugin.MCAP)
    with w:
        for topic, typ, msgs in topics:
            c = w.add_connection(topic, typ, typestore=ts)
            for t, m in msgs:
                w.write(c, t, ser(m, typ))
    return path


def _tf(ts, t_ns, parent, child, T):
    return ts.types[ros_msgs.TFMESSAGE](transforms=[ros_msgs.transform_stamped(ts, t_ns, parent, child, T, False)])


def test_aliases_odometry_yaml_and_world_labels(tmp_path):
    """Driver-style fields (range, az, el, v_r, RCS), ego from nav_msgs/Odometry, extrinsics from YAML,
    labels in the world frame, a mapping TOML with relative paths."""
    ts = ros_msgs.typestore()
    rng = np.array([10.0, 20.0], np.float32)
    az = np.array([0.0, np.pi / 2], np.float32)
    cols = {"range": rng, "az": az, "el": np.zeros(2, np.float32), "v_r": np.array([-5.0, 0.0], np.float32),
            "RCS": np.array([3.0, -7.0], np.float32)}
    radar = [(int(1e9 * (1 + 0.1 * k)), from_columns(ts, ros_msgs.header(ts, int(1e9 * (1 + 0.1 * k)), "radar_a", False),
                                                     cols)) for k in range(3)]
    Odo = ts.types[ros_msgs.ODOMETRY]
    PoseWC = ts.types["geometry_msgs/msg/PoseWithCovariance"]
    TwistWC = ts.types["geometry_msgs/msg/TwistWithCovariance"]
    Pose, Point, Quat = (ts.types[f"geometry_msgs/msg/{n}"] for n in ("Pose", "Point", "Quaternion"))
    Twist, Vec = ts.types["geometry_msgs/msg/Twist"], ts.types["geometry_msgs/msg/Vector3"]
    odo = []
    for k in range(5):  # driving +x at 5 m/s, heading +x
        t = int(1e9 * (0.9 + 0.1 * k))
        odo.append((t, Odo(header=ros_msgs.header(ts, t, "odom", False), child_frame_id="base_link",
                           pose=PoseWC(pose=Pose(position=Point(x=5.0 * (0.9 + 0.1 * k), y=0.0, z=0.0),
                                                 orientation=Quat(x=0.0, y=0.0, z=0.0, w=1.0)), covariance=np.zeros(36)),
                           twist=TwistWC(twist=Twist(linear=Vec(x=5.0, y=0.0, z=0.0), angular=Vec(x=0.0, y=0.0, z=0.0)),
                                         covariance=np.zeros(36)))))
    bag = _custom_bag(tmp_path / "drv", [("/odom", ros_msgs.ODOMETRY, odo), ("/sensors/radar_a", ros_msgs.POINTCLOUD2, radar)])
    (tmp_path / "cfg").mkdir()
    (tmp_path / "cfg" / "ext.yaml").write_text("radar_a:\n  translation: [2.0, 0.0, 0.5]\n  rpy_deg: [0, 0, 90]\n")
    bag_sidecar.write(tmp_path / "cfg" / "lab.json", [(1.1, _box_world())], frame_id="odom", time_tolerance_s=0.06)
    (tmp_path / "cfg" / "m.toml").write_text(
        '[radar]\ntopics = ["/sensors/radar_a"]\n[ego]\nsource = "odometry"\nodometry_topic = "/odom"\n'
        '[extrinsics]\nsource = "yaml"\nfile = "ext.yaml"\n[labels]\nfile = "lab.json"\n')
    seq = rosbag.load(bag, tmp_path / "cfg" / "m.toml")
    pts = seq.radar_between(0.95, 1.05)
    # sensor yawed 90 deg at (2, 0, 0.5): sensor +x -> rig +y; ego at x = 5 m at t = 1 s
    np.testing.assert_allclose(pts.xyz, [[7.0, 10.0, 0.5], [-13.0, 0.0, 0.5]], atol=1e-4)
    np.testing.assert_allclose(pts.rcs, [3.0, -7.0])
    np.testing.assert_allclose(pts.azimuth, [0.0, np.pi / 2], atol=1e-6)
    # comp = v_r + v_sensor . u (sensor moves +x at 5 m/s): point 1 lies along world +y -> comp = v_r = -5;
    # point 2 lies behind (world -x) with v_r = 0, so it must itself move at -5 m/s along that line of sight
    np.testing.assert_allclose(pts.doppler_comp, [-5.0, -5.0], atol=1e-3)
    # no LiDAR topic: 10 Hz frames over the radar span; the world-frame label moved into the rig frame
    assert len(seq) == 3 and len(seq[0].lidar) == 0
    b = seq[1].boxes
    np.testing.assert_allclose(b.center, [[20.0 - 5.5, 3.0, 1.0]], atol=1e-4)
    assert seq[0].boxes is None and seq[2].boxes is None


def _box_world():
    from core.types import Boxes
    return Boxes(center=np.array([[20.0, 3.0, 1.0]]), size=np.array([[4.0, 2.0, 1.5]]), yaw=np.array([0.3]),
                 label=np.array([0]), track_id=np.array([9]))


def _lidar_only_bag(tmp_path):
    ts = ros_msgs.typestore()
    cols = {"x": np.ones(4, np.float32), "y": np.zeros(4, np.float32), "z": np.zeros(4, np.float32)}
    msgs = [(int(1e9), from_columns(ts, ros_msgs.header(ts, int(1e9), "lidar", False), cols))]
    tf = [(int(1e9), _tf(ts, int(1e9), "odom", "base_link", np.eye(4)))]
    return _custom_bag(tmp_path / "nolidar", [("/points", ros_msgs.POINTCLOUD2, msgs), ("/tf", ros_msgs.TFMESSAGE, tf)])


def test_bag_with_no_radar_topic(tmp_path):
    bag = _lidar_only_bag(tmp_path)
    with pytest.raises(DataError, match=r"nolidar: no radar topic found.*/points \[sensor_msgs/msg/PointCloud2\]"):
        rosbag.load(bag)
    with pytest.raises(DataError, match=r"topic /radar is not in the bag \(topics: /points"):
        rosbag.load(bag, {"radar": {"topics": ["/radar"]}})


def test_corrupt_bags(tmp_path, seq):
    (tmp_path / "junk.bag").write_bytes(b"#ROSBAG V2.0\n" + b"\x07" * 500)
    with pytest.raises(DataError, match=r"junk\.bag: cannot open bag"):
        rosbag.load(tmp_path / "junk.bag")
    p = rosbag.write(seq, tmp_path / "c", "mcap")
    f = next(p.glob("*.mcap"))
    blob = bytearray(f.read_bytes())
    f.write_bytes(bytes(blob[: len(blob) // 2]))  # cut in half: no summary, chunks cut
    with pytest.raises(DataError, match=r"c\b.*(cannot open bag|corrupt or unreadable)"):
        rosbag.load(p)
    with pytest.raises(DataError, match="bag not found"):
        rosbag.load(tmp_path / "absent.bag")


def test_mapping_validation(tmp_path, seq):
    p = rosbag.write(seq, tmp_path / "m.bag", "ros1")
    with pytest.raises(DataError, match=r"unknown key\(s\) \['topix'\] in \[radar\]"):
        rosbag.load(p, {"radar": {"topix": []}})
    with pytest.raises(DataError, match=r"unknown section \[camera\]"):
        rosbag.load(p, {"radar": {"topics": ["/radar/radar_front/points"]}, "camera": {}})
    (tmp_path / "bad.toml").write_text("[radar\n")
    with pytest.raises(DataError, match=r"bad\.toml: mapping is not valid TOML"):
        rosbag.load(p, tmp_path / "bad.toml")
    with pytest.raises(DataError, match=r"no chain from \['earth'\]"):
        rosbag.load(p, {"radar": {"topics": ["/radar/radar_front/points"]}, "ego": {"world_frame": "earth"}})
    one = rosbag.load(p, {"radar": {"topics": ["/radar/radar_back_left/points"]}, "lidar": {"topic": "/lidar/points"}})
    assert [s.name for s in one.sensors] == ["radar_back_left", "lidar_top"]
    assert (one.radar.sensor == 0).all() and len(one.radar) == int((seq.radar_between(-1, 99).sensor == 3).sum())


def _cloud(ts, cols, **kw):
    return from_columns(ts, ros_msgs.header(ts, 5, "f", False), cols, **kw)


def test_pointcloud2_big_endian_and_padding():
    ts = ros_msgs.typestore()
    cols = {"x": np.array([1.5, -2.0], np.float32), "ring": np.array([3, 258], np.uint16),
            "v": np.array([1e-3, 7.0], np.float64), "c": np.array([-1, 2], np.int8)}
    for big in (False, True):
        msg = _cloud(ts, cols, is_bigendian=big, pad_to=40)
        assert msg.point_step == 40
        out = to_columns(msg, where="t")
        for k, v in cols.items():
            np.testing.assert_array_equal(out[k], v)
            assert out[k].dtype.isnative
    # row_step padding: 2 rows of 2 points with 6 spare bytes per row
    msg = _cloud(ts, {"x": np.arange(4, dtype=np.float32)})
    rows = np.frombuffer(bytes(msg.data), np.uint8).reshape(2, 8)
    msg.data = np.concatenate([rows, np.full((2, 6), 0xEE, np.uint8)], 1).reshape(-1)
    msg.height, msg.width, msg.row_step = 2, 2, 14
    np.testing.assert_array_equal(to_columns(msg, where="t")["x"], [0, 1, 2, 3])


def test_pointcloud2_layout_errors():
    ts = ros_msgs.typestore()
    msg = _cloud(ts, {"x": np.arange(4, dtype=np.float32), "y": np.arange(4, dtype=np.float32)})
    msg.data = msg.data[:-3]
    with pytest.raises(DataError, match=r"bag.bag: topic /r: data has 29 bytes, the layout needs 32"):
        to_columns(msg, where="bag.bag: topic /r")
    msg = _cloud(ts, {"x": np.arange(4, dtype=np.float32)})
    msg.point_step = 2
    msg.row_step = 8
    with pytest.raises(DataError, match=r"field 'x' \(offset 0, 4 bytes\) runs past point_step 2"):
        to_columns(msg, where="t")
    msg = _cloud(ts, {"x": np.arange(4, dtype=np.float32)})
    msg.fields[0].datatype = 9
    with pytest.raises(DataError, match="unknown PointField datatype 9"):
        to_columns(msg, where="t")
    msg = _cloud(ts, {"x": np.arange(4, dtype=np.float32)})
    msg.row_step = 3
    with pytest.raises(DataError, match="row_step 3 < width 4 x point_step 4"):
        to_columns(msg, where="t")


def test_bad_radar_message_skipped_with_count(tmp_path):
    ts = ros_msgs.typestore()
    good = {"x": np.ones(3, np.float32), "y": np.zeros(3, np.float32), "doppler": np.zeros(3, np.float32),
            "rcs": np.zeros(3, np.float32)}
    msgs = [(int(1e9 * (1 + 0.1 * k)), _cloud(ts, good)) for k in range(4)]
    for _, m in msgs:
        m.header = ros_msgs.header(ts, 0, "base_link", False)
    msgs[1][1].data = msgs[1][1].data[:-5]  # one truncated cloud
    msgs[2][1].data = msgs[2][1].data[:-5]
    tf = [(int(1e9), _tf(ts, int(1e9), "odom", "base_link", np.eye(4)))]
    bag = _custom_bag(tmp_path / "skip", [("/tf", ros_msgs.TFMESSAGE, tf), ("/radar", ros_msgs.POINTCLOUD2, msgs)])
    with warnings.catch_warnings(record=True) as w:
        warnings.simplefilter("always")
        seq = rosbag.load(bag)
    msgs_w = [str(x.message) for x in w if issubclass(x.category, rosbag.SkippedSweepWarning)]
    assert len(msgs_w) == 2 and "2 bad message(s) skipped so far" in msgs_w[-1] and "truncated message" in msgs_w[0]
    assert len(seq.radar) == 6
    with pytest.raises(DataError, match=r"skip: topic /radar at t=1.1.*truncated"):
        rosbag.load(bag, on_bad_message="raise")


def test_label_sidecar_errors(tmp_path):
    p = tmp_path / "x.labels.json"
    p.write_text(json.dumps({"schema": bag_sidecar.SCHEMA, "frames": [{"t": 1.0, "boxes": [
        {"center": [0, 0, 0], "size": [1, 1, 1], "yaw": 0, "label": "truck"}]}]}))
    with pytest.raises(DataError, match=r"x\.labels\.json: frames\[0\]\.boxes\[0\]\.label 'truck' is not one of"):
        bag_sidecar.read(p)
    p.write_text(json.dumps({"frames": []}))
    with pytest.raises(DataError, match="schema"):
        bag_sidecar.read(p)
    assert bag_sidecar.sidecar_path(Path("/a/drive.bag")) == Path("/a/drive.labels.json")
    assert bag_sidecar.sidecar_path(Path("/a/drive")) == Path("/a/drive.labels.json")


def test_radar_columns_nan_dropped_and_nuscenes_layout_filters():
    ts = ros_msgs.typestore()
    cols = {"x": np.array([10.0, np.nan, 5.0], np.float32), "y": np.array([0.0, 1.0, 5.0], np.float32),
            "vel": np.array([-1.0, 2.0, 3.0], np.float32), "rcs0": np.array([1.0, 2.0, 3.0], np.float32)}
    out = rosbag.radar_columns(_cloud(ts, cols), ros_msgs.POINTCLOUD2, where="w")
    np.testing.assert_allclose(out["doppler"], [-1.0, 3.0])
    np.testing.assert_allclose(out["azimuth"], [0.0, np.pi / 4], atol=1e-7)
    assert "comp" not in out
    from core.sources.nuscenes.pcd import RADAR_DTYPE
    n = 4
    nus = {name: np.zeros(n, RADAR_DTYPE[name].newbyteorder("=")) for name in RADAR_DTYPE.names}
    nus["x"][:] = 10.0
    nus["vx"][:] = -2.0
    nus["vx_comp"][:] = 0.5
    nus["ambig_state"][:] = 3
    nus["invalid_state"][1] = 1
    nus["dyn_prop"][2] = 7
    nus["ambig_state"][3] = 4
    msg = _cloud(ts, nus)
    kept = rosbag.radar_columns(msg, ros_msgs.POINTCLOUD2, where="w")
    np.testing.assert_allclose(kept["doppler"], [-2.0])
    np.testing.assert_allclose(kept["comp"], [0.5])
    assert len(rosbag.radar_columns(msg, ros_msgs.POINTCLOUD2, where="w", filter_states=False)["doppler"]) == 4
    with pytest.raises(DataError, match=r"w: no RCS field .*fields: x, y, vel"):
        rosbag.radar_columns(_cloud(ts, {k: cols[k] for k in ("x", "y", "vel")}), ros_msgs.POINTCLOUD2, where="w")
    with pytest.raises(DataError, match=r"w: no doppler field"):
        rosbag.radar_columns(_cloud(ts, {k: cols[k] for k in ("x", "y", "rcs0")}), ros_msgs.POINTCLOUD2, where="w")


def _radar_lidar_bag(tmp_path, radar_cols, lidar_cols=None, *, dense=True, name="b", radar_stamps=None):
    ts = ros_msgs.typestore()
    radar = []
    for t in radar_stamps or [int(1e9), int(1.1e9)]:
        m = _cloud(ts, radar_cols)
        m.header = ros_msgs.header(ts, t, "base_link", False)
        m.is_dense = dense
        radar.append((t, m))
    topics = [("/tf", ros_msgs.TFMESSAGE, [(int(1e9), _tf(ts, int(1e9), "odom", "base_link", np.eye(4)))]),
              ("/radar", ros_msgs.POINTCLOUD2, radar)]
    if lidar_cols is not None:
        lid = _cloud(ts, lidar_cols)
        lid.header = ros_msgs.header(ts, int(1e9), "base_link", False)
        lid.is_dense = dense
        topics.append(("/lidar", ros_msgs.POINTCLOUD2, [(int(1e9), lid)]))
    return _custom_bag(tmp_path / name, topics)


def test_nan_and_out_of_range_points_dropped_and_reported(tmp_path):
    cols = {"x": np.array([10.0, np.nan, 5.0, 3e4], np.float32), "y": np.zeros(4, np.float32),
            "doppler": np.zeros(4, np.float32), "rcs": np.zeros(4, np.float32)}
    lid = {"x": np.array([1.0, np.nan, 2.0], np.float32), "y": np.zeros(3, np.float32),
           "z": np.zeros(3, np.float32), "intensity": np.array([1.0, 2.0, np.inf], np.float32)}
    bag = _radar_lidar_bag(tmp_path, cols, lid)
    m = {"radar": {"topics": ["/radar"]}, "lidar": {"topic": "/lidar"}}
    with pytest.warns(rosbag.SkippedSweepWarning) as rec:
        seq = rosbag.load(bag, m)
        frame = seq[0]
    texts = [str(w.message) for w in rec]
    assert sum("dropped 1 point(s) with NaN / inf and 1 with values out of range of 4" in t for t in texts) == 2
    assert any("LiDAR frame 0" in t and "dropped 2 point(s) with NaN / inf and 0" in t for t in texts)
    assert len(seq.radar) == 4 and np.isfinite(seq.radar.xyz).all()
    np.testing.assert_array_equal(frame.lidar.xyz[:, 0], [1.0])
    with pytest.raises(DataError, match=r"topic /radar at t=1\.0.*dropped 1 point\(s\) with NaN"):
        rosbag.load(bag, m, on_bad_message="raise")
    # a cloud that says it is not dense announces NaN placeholders: dropped without a report
    quiet = _radar_lidar_bag(tmp_path, {k: v[:3] for k, v in cols.items()}, lid, dense=False, name="q")
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        seq = rosbag.load(quiet, m)
        assert len(seq.radar) == 4 and len(seq[0].lidar) == 1


def test_lidar_field_with_count_2_is_a_skipped_frame(tmp_path):
    cols = {"x": np.ones(2, np.float32), "y": np.zeros(2, np.float32), "doppler": np.zeros(2, np.float32),
            "rcs": np.zeros(2, np.float32)}
    lid = {"x": np.ones(4, np.float32), "y": np.zeros(4, np.float32), "z": np.zeros(4, np.float32)}
    bag = _radar_lidar_bag(tmp_path, cols, lid)
    from rosbags.highlevel import AnyReader  # rewrite the LiDAR message with x of count 2
    seq = rosbag.load(bag, {"radar": {"topics": ["/radar"]}, "lidar": {"topic": "/lidar"}})
    ts = ros_msgs.typestore()
    with AnyReader([bag], default_typestore=ts) as r:
        msgs = [(c.topic, c.msgtype, t, r.deserialize(raw, c.msgtype)) for c, t, raw in r.messages()]
    for topic, _, _, m in msgs:
        if topic == "/lidar":
            m.fields[0].count = 2
            m.fields = [m.fields[0], m.fields[2]]
            m.fields[1].name = "y"
            m.fields.append(type(m.fields[0])(name="z", offset=8, datatype=7, count=1))
    by_topic: dict = {}
    for topic, typ, t, m in msgs:
        by_topic.setdefault((topic, typ), []).append((t, m))
    bag2 = _custom_bag(tmp_path / "c2", [(tp, typ, ms) for (tp, typ), ms in by_topic.items()])
    seq = rosbag.load(bag2, {"radar": {"topics": ["/radar"]}, "lidar": {"topic": "/lidar"}})
    with pytest.warns(rosbag.SkippedSweepWarning, match=r"LiDAR cloud needs x, y, z fields of count 1"):
        assert len(seq[0].lidar) == 0


def test_radar_only_stamps_spanning_years_refused(tmp_path):
    cols = {"x": np.ones(2, np.float32), "y": np.zeros(2, np.float32), "doppler": np.zeros(2, np.float32),
            "rcs": np.zeros(2, np.float32)}
    bag = _radar_lidar_bag(tmp_path, cols, radar_stamps=[int(1e9), int(2e9) * 10 ** 5])
    with pytest.raises(DataError, match=r"b: radar stamps span 199999 s \(1\.000000 to 200000\.000000 s\) "
                                        r"and there is no LiDAR topic"):
        rosbag.load(bag, {"radar": {"topics": ["/radar"]}})


def test_label_sidecar_with_nan_refused(tmp_path, seq):
    p = rosbag.write(seq, tmp_path / "l", "mcap")
    side = bag_sidecar.sidecar_path(p)
    doc = json.loads(side.read_text())
    i = next(i for i, f in enumerate(doc["frames"]) if f["boxes"])
    doc["frames"][i]["boxes"][0]["center"] = [float("nan"), 0.0, 0.0]
    side.write_text(json.dumps(doc))
    # the label file's own reader (core.sources.labelfiles.bag_sidecar) refuses it, naming the box
    with pytest.raises(DataError, match=rf"l\.labels\.json: frames\[{i}\]\.boxes\[0\]\.center is not finite"):
        rosbag.load(p)
    doc["frames"][i]["boxes"][0]["center"] = [0.0, 0.0, 0.0]
    doc["time_tolerance_s"] = "soon"
    side.write_text(json.dumps(doc))
    with pytest.raises(DataError, match=r"l\.labels\.json: time_tolerance_s must be a number of seconds"):
        rosbag.load(p)


def test_mapping_value_types_and_bad_extrinsics_yaml(tmp_path, seq):
    p = rosbag.write(seq, tmp_path / "y.bag", "ros1")
    topic = "/radar/radar_front/points"
    with pytest.raises(DataError, match=r"mapping: \[radar\] filter_states must be true or false, got 'no'"):
        rosbag.load(p, {"radar": {"topics": [topic], "filter_states": "no"}})
    with pytest.raises(DataError, match=r"mapping: \[radar\] fields must be a table"):
        rosbag.load(p, {"radar": {"topics": [topic], "fields": "rcs"}})
    with pytest.raises(DataError, match=r"mapping: \[lidar\] topic must be a string, got 5"):
        rosbag.load(p, {"radar": {"topics": [topic]}, "lidar": {"topic": 5}})
    y = tmp_path / "ext.yaml"
    m = {"radar": {"topics": [topic]}, "extrinsics": {"source": "yaml", "file": str(y)}}
    y.write_text("radar_front: {translation: [1, 0, 0], quaternion_wxyz: [0, 0, 0, 0]}\n")
    with pytest.raises(DataError, match=r"ext\.yaml: entry 'radar_front': quaternion_wxyz \[0, 0, 0, 0\] is not a unit "
                                        r"quaternion \(norm 0\)"):
        rosbag.load(p, m)
    y.write_text("radar_front: {translation: [.nan, 0, 0], rpy_deg: [0, 0, 90]}\n")
    with pytest.raises(DataError, match=r"entry 'radar_front': NaN or inf in the translation"):
        rosbag.load(p, m)
    y.write_bytes(b"radar_front: {translation: [1, 0, 0]}\n\xff\xfe")
    with pytest.raises(DataError, match=r"ext\.yaml: extrinsics YAML is not UTF-8 text"):
        rosbag.load(p, m)
