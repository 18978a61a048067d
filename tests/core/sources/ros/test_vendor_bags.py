"""Vendor radar messages (ARS430 / ARS408 / ARS548 / TI mmWave-style) in ROS 1 and ROS 2 mcap: found, proposed,
loaded with every finite detection and nothing else, angle units decided, extras kept; radar-only recordings."""

import tomllib
import warnings

import numpy as np
import pytest

from core.errors import DataError
from core.sources import rosbag
from core.sources.ros.mapping import proposal_notes
from core.sources.ros.vendor_samples import TOPICS, TYPES, VENDORS, write_vendor_bag, write_vendor_bags
from core.types import RadarPoints

ARRAY = {"ars430": "Detections", "ars408": "clusters", "ars548": "list_detections", "ti_mmwave": None}
ANGLES = {"ars430": "rad", "ars408": None, "ars548": "deg", "ti_mmwave": None}
EXTRA = {"ars430": "SNR", "ars408": "quality.pdh0", "ars548": "f_rangestd", "ti_mmwave": None}


def _bag(tmp_path, vendor, storage, **kw):
    p = tmp_path / (f"{vendor}.bag" if storage == "ros1" else f"{vendor}_{storage}")
    return p, write_vendor_bag(p, vendor, storage, duration_s=2.0, **kw)


@pytest.mark.parametrize("storage", ["ros1", "mcap"])
@pytest.mark.parametrize("vendor", VENDORS)
def test_vendor_bag_found_proposed_and_loaded(tmp_path, vendor, storage):
    path, stats = _bag(tmp_path, vendor, storage)
    topics = rosbag.probe(path)
    (t,) = topics
    assert t.is_radar and t.topic == TOPICS[vendor] and t.count == stats.messages
    m = rosbag.detect_mapping(path, topics)
    assert m["radar"]["topics"] == [TOPICS[vendor]]
    assert m["radar"].get("array") == ARRAY[vendor] and m["radar"].get("angles") == ANGLES[vendor]
    assert m["ego"] == {"source": "none"} and m["frames"] == {"rate_hz": 10.0} and "lidar" not in m
    if vendor == "ti_mmwave":  # no RCS field: the proposal says which field stands in
        assert m["radar"]["fields"] == {"rcs": "intensity"}
    notes = "\n".join(proposal_notes(topics))
    assert "doppler <- " + {"ars430": "VrelRad", "ars408": "general.vrel_long, general.vrel_lat", "ars548": "f_rangerate", "ti_mmwave": "velocity"}[vendor] \
        in notes
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # drops are counted in the report, not warned per message
        seq = rosbag.load(path, m)
    r = seq.radar
    assert len(r) == stats.usable > 0.9 * stats.detections  # every finite, unflagged detection, nothing else
    assert np.isfinite(r.xyz).all() and np.isfinite(r.doppler).all() and np.isfinite(r.rcs).all()
    if vendor != "ti_mmwave":
        assert -40.5 <= r.rcs.min() and r.rcs.max() <= 60.5 and r.rcs.max() > 40
    assert np.abs(r.azimuth).max() < np.pi / 2 and np.abs(r.elevation).max() < np.pi / 4  # radians whatever the driver
    np.testing.assert_allclose(r.azimuth, np.arctan2(r.xyz[:, 1], r.xyz[:, 0]), atol=1e-3)
    # the person walks across at x = 10 m: moving detections there, with |doppler| up to ~1.3 m/s + limbs
    person = (np.abs(r.xyz[:, 0] - 10) < 0.8) & (np.abs(r.xyz[:, 1]) < 4.5) & ((r.xyz[:, 2] > 0.15) | (vendor == "ars408"))
    assert person.sum() > 2 * stats.messages and np.abs(r.doppler[person]).max() > 0.5
    if EXTRA[vendor]:
        assert EXTRA[vendor] in r.extras and len(r.extras[EXTRA[vendor]]) == len(r)
        assert np.isfinite(r.extras[EXTRA[vendor]]).all()
    dropped = stats.detections - stats.usable
    assert f"dropped {dropped} of {stats.detections} detections" in "\n".join(seq.notices)
    assert any("taken as static" in n for n in seq.notices)
    assert any("frames at 10 Hz" in n for n in seq.notices) and len(seq) == 20
    assert np.allclose(seq.pose_matrices, np.eye(4)) and seq[5].boxes is None and len(seq[5].lidar) == 0


def test_angle_unit_declared_beats_the_guess(tmp_path):
    path, stats = _bag(tmp_path, "ars548", "mcap")
    m = rosbag.detect_mapping(path)
    assert m["radar"]["angles"] == "deg"
    good = rosbag.load(path, m).radar
    m["radar"]["angles"] = "rad"  # declared wrong on purpose: the points swing around the sensor
    bad = rosbag.load(path, m).radar
    assert len(bad) == len(good)
    assert np.abs(bad.azimuth).max() > 10 and np.abs(good.azimuth).max() < 1.1
    m["radar"]["angles"] = "grad"
    with pytest.raises(DataError, match=r"angles must be \"rad\" or \"deg\""):
        rosbag.load(path, m)


def test_empty_frame_id_extrinsic_keyed_by_topic(tmp_path):
    path, _ = _bag(tmp_path, "ars430", "ros1")
    (tmp_path / "ext.yaml").write_text(f'"{TOPICS["ars430"]}":\n  translation: [3.0, 0.5, 1.0]\n  rpy_deg: [0, 0, 0]\n')
    m = rosbag.detect_mapping(path)
    plain = rosbag.load(path, m)
    m["extrinsics"] = {"source": "yaml", "file": str(tmp_path / "ext.yaml")}
    moved = rosbag.load(path, m)
    np.testing.assert_allclose(moved.radar.xyz - plain.radar.xyz, np.tile([3.0, 0.5, 1.0], (len(plain.radar), 1)),
                               atol=1e-4)
    assert any("identity" in n for n in plain.notices) and not any("identity" in n for n in moved.notices)
    np.testing.assert_allclose(moved.sensors[0].rig_from_sensor[:3, 3], [3.0, 0.5, 1.0])


def test_several_radar_topics_of_different_types(tmp_path):
    path = tmp_path / "two.bag"
    stats = write_vendor_bags(path, ("ars430", "ars548", "ti_mmwave"), "ros1", duration_s=1.5)
    m = rosbag.detect_mapping(path)
    assert m["radar"]["topics"] == [TOPICS["ars430"], TOPICS["ars548"], TOPICS["ti_mmwave"]]
    per = m["radar"]["topic"]
    assert per[TOPICS["ars430"]] == {"array": "Detections", "angles": "rad"}
    assert per[TOPICS["ars548"]] == {"array": "list_detections", "angles": "deg"}
    assert per[TOPICS["ti_mmwave"]] == {"fields": {"rcs": "intensity"}}
    text = rosbag.mapping_toml(m)
    assert tomllib.loads(text) == m  # the proposal round-trips through its TOML
    (tmp_path / "m.toml").write_text(text)
    seq = rosbag.load(path, tmp_path / "m.toml")
    assert [s.kind for s in seq.sensors] == ["radar"] * 3
    counts = np.bincount(seq.radar.sensor, minlength=3)
    assert counts.tolist() == [s.usable for s in stats]
    # extras of one vendor are NaN for the others' detections
    snr = seq.radar.extras["SNR"]
    assert np.isfinite(snr[seq.radar.sensor == 0]).all() and np.isnan(snr[seq.radar.sensor == 1]).all()


def _custom(tmp_path, defs, msgtype, make, ros1=True, n=3):
    from rosbags.typesys import Stores, get_types_from_msg, get_typestore

    ts = get_typestore(Stores.ROS1_NOETIC if ros1 else Stores.ROS2_HUMBLE)
    add = {}
    for name, text in defs.items():
        add.update(get_types_from_msg(text, name))
    ts.register(add)
    p = tmp_path / ("c.bag" if ros1 else "c")
    if ros1:
        from rosbags.rosbag1 import Writer
        w, ser = Writer(p), ts.serialize_ros1
    else:
        from rosbags.rosbag2 import StoragePlugin, Writer
        w, ser = Writer(p, version=9, storage_plugin=StoragePlugin.MCAP), ts.serialize_cdr
    with w:
        c = w.add_connection("/acme", msgtype, typestore=ts)
        for k in range(n):
            w.write(c, 10**9 + k * 10**8, ser(make(ts, k), msgtype))
    return p


def test_vendor_type_without_position_or_velocity_names_topic_type_and_fields(tmp_path):
    defs = {"acme/msg/Object": "uint32 id\nfloat32 age\nfloat32 width\nfloat32 rcs\n",
            "acme/msg/ObjectList": "std_msgs/Header header\nObject[] objects\n"}

    def make(ts, k):
        O = ts.types["acme/msg/Object"]
        return ts.types["acme/msg/ObjectList"](header=ts.types["std_msgs/msg/Header"](
            seq=0, stamp=ts.types["builtin_interfaces/msg/Time"](sec=1, nanosec=k), frame_id=""),
            objects=[O(id=1, age=2.0, width=1.0, rcs=3.0)])
    p = _custom(tmp_path, defs, "acme/msg/ObjectList", make)
    with pytest.raises(DataError, match=r"no radar topic found.*topic /acme: type acme/msg/ObjectList, array objects: "
                                        r"no recognisable a position .* or a radial velocity .*fields: id, age, width, rcs"):
        rosbag.detect_mapping(p)
    with pytest.raises(DataError, match=r"topic /acme: type acme/msg/ObjectList.*fields: id, age, width, rcs"):
        rosbag.load(p, {"radar": {"topics": ["/acme"]}, "ego": {"source": "none"}})
    with pytest.raises(DataError, match=r"topic /acme: type acme/msg/ObjectList has no array 'dets' \(arrays: objects\)"):
        rosbag.load(p, {"radar": {"topics": ["/acme"], "array": "dets"}, "ego": {"source": "none"}})


def test_parallel_arrays_and_field_override(tmp_path):
    defs = {"acme/msg/Scan": "std_msgs/Header header\nfloat32[] range\nfloat32[] azimuth\nfloat32[] speed\n"
                             "float32[] power\n"}

    def make(ts, k):
        return ts.types["acme/msg/Scan"](header=ts.types["std_msgs/msg/Header"](
            stamp=ts.types["builtin_interfaces/msg/Time"](sec=1, nanosec=k), frame_id=""),
            range=np.array([10.0, 20.0, np.nan], np.float32), azimuth=np.array([0.0, 0.5, 0.1], np.float32),
            speed=np.array([1.0, -1.0, 0.0], np.float32), power=np.array([5.0, 6.0, 7.0], np.float32))
    p = _custom(tmp_path, defs, "acme/msg/Scan", make, ros1=False)
    with pytest.raises(DataError, match="no recognisable .*radial velocity"):  # "speed" is no known spelling
        rosbag.detect_mapping(p)
    m = {"radar": {"topics": ["/acme"], "fields": {"doppler": "speed", "rcs": "power"}}, "ego": {"source": "none"}}
    seq = rosbag.load(p, m)
    r = seq.radar
    assert len(r) == 6 and np.allclose(r.xyz[:2, 0], [10.0, 20 * np.cos(0.5)], atol=1e-4)
    np.testing.assert_allclose(r.doppler[:2], [1.0, -1.0])
    assert "dropped 3 of 9 detections (3 with NaN / inf" in "\n".join(seq.notices)


def test_radar_points_extras_follow_rows():
    def pts(n, extras):
        z = np.zeros(n)
        return RadarPoints(xyz=np.zeros((n, 3)), doppler=z, doppler_comp=z, rcs=z, azimuth=z, elevation=z,
                           t=np.arange(n, dtype=float), sensor=np.zeros(n, np.uint8), extras=extras)
    a = pts(3, {"SNR": [1, 2, 3]})
    b = pts(2, None)
    c = RadarPoints.concat([a, b])
    assert c.extras is not None and np.allclose(c.extras["SNR"][:3], [1, 2, 3]) and np.isnan(c.extras["SNR"][3:]).all()
    assert c.select(np.array([2, 0])).extras["SNR"].tolist() == [3.0, 1.0]
    assert RadarPoints.concat([b, b]).extras is None and len(c.select(slice(1, 2)).extras["SNR"]) == 1


def test_types_are_the_bags_own(tmp_path):
    """The vendor types are in no typestore radarviz ships: they come from the bag's definitions."""
    from core.sources.ros import messages as ros_msgs

    for store in (ros_msgs.typestore(ros1=False), ros_msgs.typestore(ros1=True)):
        assert not set(TYPES.values()) - {ros_msgs.POINTCLOUD2} & set(store.types)


def test_sqlite3_with_and_without_definitions(tmp_path):
    """ROS 2 sqlite3 bags of format 8+ carry the definitions (read like mcap); an older bag carries none, and
    the vendor topic is reported as such, not guessed."""
    import sqlite3

    path, stats = _bag(tmp_path, "ars430", "sqlite3")
    assert len(rosbag.load(path).radar) == stats.usable
    db = next(path.glob("*.db3"))
    with sqlite3.connect(db) as con:
        con.execute("DELETE FROM message_definitions")
    (t,) = rosbag.probe(path)
    assert not t.is_radar and "no definition of type ars430_ros_publisher/msg/RadarPacket in the bag" in t.problem
    with pytest.raises(DataError, match=r"no radar topic found .*no definition of type ars430_ros_publisher"):
        rosbag.detect_mapping(path)
    with pytest.raises(DataError, match=r"topic /unfiltered_radar_packet_1: the bag carries no definition of its type"):
        rosbag.load(path, {"radar": {"topics": [TOPICS["ars430"]]}, "ego": {"source": "none"}})


@pytest.mark.parametrize("storage", ["ros1", "mcap", "sqlite3"])
@pytest.mark.parametrize("vendor", ["ars430", "ars408", "ars548"])
def test_numpy_fast_path_equals_rosbags(tmp_path, vendor, storage):
    """Detection arrays read straight from the bytes (core.sources.ros.rawarray) equal rosbags' deserialized
    messages, header included, for every message (CDR's per-element padding shifts for ARS408 / ARS548)."""
    from core.sources.ros.mapping import open_reader
    from core.sources.ros.rawarray import raw_columns, raw_header
    from core.sources.ros.vendor import extract

    path, _ = _bag(tmp_path, vendor, storage, nan_share=0.1)
    (t,) = rosbag.probe(path)
    spec = t.vendor
    r = open_reader(path)
    try:
        n = 0
        for conn, _t, raw in r.messages():
            msg = r.deserialize(raw, conn.msgtype)
            slow = extract(msg, spec.layout, spec.names(), where="w", count_field=spec.count_field)
            fast = raw_columns(raw, r.typestore.fielddefs, conn.msgtype, spec.layout.path, spec.names(), cdr=r.is2,
                               count_field=spec.count_field)
            assert fast is not None and fast.keys() == slow.keys()
            for k in slow:
                np.testing.assert_array_equal(fast[k], slow[k], err_msg=k)
            stamp = msg.header.stamp.sec * 10**9 + msg.header.stamp.nanosec
            assert raw_header(raw, r.typestore.fielddefs, conn.msgtype, cdr=r.is2) == (msg.header.frame_id, stamp)
            n += 1
        assert n > 5
    finally:
        r.close()


def test_fast_path_declines_what_it_cannot_view(tmp_path):
    """An element with a string inside: the numpy path says None and rosbags decodes it (same result)."""
    defs = {"acme/msg/Det": "float32 x\nfloat32 y\nstring tag\nfloat32 vrel\nfloat32 rcs\n",
            "acme/msg/Dets": "std_msgs/Header header\nDet[] dets\n"}

    def make(ts, k):
        D = ts.types["acme/msg/Det"]
        return ts.types["acme/msg/Dets"](header=ts.types["std_msgs/msg/Header"](
            seq=0, stamp=ts.types["builtin_interfaces/msg/Time"](sec=1, nanosec=k), frame_id=""),
            dets=[D(x=5.0, y=1.0, tag="a" * k, vrel=-1.0, rcs=3.0), D(x=7.0, y=-1.0, tag="", vrel=0.5, rcs=9.0)])
    p = _custom(tmp_path, defs, "acme/msg/Dets", make)
    from core.sources.ros.mapping import open_reader
    from core.sources.ros.rawarray import raw_columns

    r = open_reader(p)
    try:
        conn, _t, raw = next(iter(r.messages()))
        assert raw_columns(raw, r.typestore.fielddefs, conn.msgtype, "dets", ("x", "y"), cdr=False) is None
    finally:
        r.close()
    seq = rosbag.load(p)
    assert len(seq.radar) == 6 and np.allclose(sorted(set(seq.radar.rcs.tolist())), [3.0, 9.0])
