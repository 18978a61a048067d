"""Fuzz the ROS bag reader (ROS 2 mcap / sqlite3, ROS 1) with mutated bags, messages and label sidecars.

Bags are written once with :func:`core.sources.rosbag.write` from a short synthetic drive (LiDAR
thinned). Cases mutate the bag file's bytes (truncation, bit flips, overwritten bytes), one message
(PointCloud2 layout fields, point values set to NaN / inf / huge, header stamps, /tf and /tf_static
transforms with NaN, zero or non-unit quaternions, self transforms, RadarScan returns), or the label
sidecar; the bag is loaded and every frame and all the radar walked. Each case must end in a
DataError, a reported skip (:class:`core.errors.SkippedRecordWarning`) or finite data.
"""

from __future__ import annotations

import copy
import json
import shutil
import tempfile
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from hypothesis import HealthCheck, Phase, given, settings
from hypothesis import strategies as st

from core.errors import DataError, SkippedRecordWarning
from core.sources import rosbag
from core.sources.labelfiles import bag_sidecar
from core.sources.ros import messages as ros_msgs
from core.sources.ros.mapping import open_reader
from core.sources.synthetic import make_sequence
from core.types import Frame, SequenceView
from tests.fuzz.conftest import mutated_bag

HEALTH = [HealthCheck.function_scoped_fixture, HealthCheck.too_slow]
PHASES = [Phase.explicit, Phase.reuse, Phase.generate]  # no shrinking: a failing case is printed as found
VALUES = [float("nan"), float("inf"), -float("inf"), 1e30, -1e30, 3e4]


class _Thin(SequenceView):
    """Every 100th LiDAR point: bags stay small and cases fast."""

    def frame(self, i: int) -> Frame:
        f = self.base[i]
        return Frame(index=f.index, t=f.t, world_from_rig=f.world_from_rig,
                     lidar=f.lidar.select(slice(None, None, 100)), boxes=f.boxes, drivable=f.drivable)


class _Bags(dict):
    """{name: (path, messages)} with a short repr (hypothesis prints the arguments of a failing case)."""

    def __init__(self) -> None:
        super().__init__()
        self.extra: dict[str, Any] = {}  # derived once, on first use

    def __repr__(self) -> str:
        return f"bags({', '.join(self)})"


def _read_all(path: Path) -> list[tuple[str, str, int, bytes]]:
    reader = open_reader(path)
    try:
        return [(c.topic, c.msgtype, t, bytes(raw)) for c, t, raw in reader.messages()]
    finally:
        reader.close()


@pytest.fixture(scope="module")
def bags(tmp_path_factory) -> _Bags:
    seq = _Thin(make_sequence("urban", seed=3, duration_s=0.6, rig="nuscenes5"))
    base = tmp_path_factory.mktemp("fuzz_bags")
    out = _Bags()
    for name, storage, fmt in (("mcap", "mcap", "pointcloud2"), ("sqlite3", "sqlite3", "nuscenes"),
                               ("ros1", "ros1", "pointcloud2"), ("radarscan", "mcap", "radarscan")):
        p = rosbag.write(seq, base / (f"{name}.bag" if storage == "ros1" else name), storage, radar_format=fmt)
        out[name] = (p, _read_all(p))
    # the mcap bag with its /tf poses as nav_msgs/Odometry on /odom (the reader's other ego source)
    ts = ros_msgs.typestore()
    msgs = []
    for topic, msgtype, t_ns, raw in out["mcap"][1]:
        if topic == "/tf":
            tr = ts.deserialize_cdr(raw, msgtype).transforms[0]
            T = ts.types
            pose = T["geometry_msgs/msg/Pose"](
                position=T["geometry_msgs/msg/Point"](x=tr.transform.translation.x, y=tr.transform.translation.y,
                                                      z=tr.transform.translation.z),
                orientation=tr.transform.rotation)
            zero3 = T["geometry_msgs/msg/Vector3"](x=0.0, y=0.0, z=0.0)
            odo = T[ros_msgs.ODOMETRY](
                header=tr.header, child_frame_id=tr.child_frame_id,
                pose=T["geometry_msgs/msg/PoseWithCovariance"](pose=pose, covariance=np.zeros(36)),
                twist=T["geometry_msgs/msg/TwistWithCovariance"](
                    twist=T["geometry_msgs/msg/Twist"](linear=zero3, angular=zero3), covariance=np.zeros(36)))
            msgs.append(("/odom", ros_msgs.ODOMETRY, t_ns, bytes(ts.serialize_cdr(odo, ros_msgs.ODOMETRY))))
        else:
            msgs.append((topic, msgtype, t_ns, raw))
    _rewrite(base / "odometry", msgs, {}, ros1=False, storage="mcap")
    shutil.copy(bag_sidecar.sidecar_path(out["mcap"][0]), bag_sidecar.sidecar_path(base / "odometry"))
    out["odometry"] = (base / "odometry", msgs)
    return out


def walk(seq: rosbag.BagSequence) -> list[Any]:
    """Everything a consumer reads: every frame, all radar, the poses and extrinsics."""
    try:
        out: list[Any] = [seq[i] for i in range(len(seq))]
        out += [seq.radar, seq.pose_matrices, np.asarray(seq.times)] + [s.rig_from_sensor for s in seq.sensors]
        if len(seq.times):
            out.append(seq.pose_at(np.asarray(seq.times)))
        return out
    finally:
        seq.close()


def _case_dir(bags: _Bags) -> Path:
    return Path(tempfile.mkdtemp(dir=next(iter(bags.values()))[0].parent))


@settings(max_examples=36, deadline=None, derandomize=True, suppress_health_check=HEALTH, phases=PHASES)
@given(name=st.sampled_from(["mcap", "sqlite3", "ros1"]), how=st.sampled_from(["truncate", "flip", "overwrite"]),
       pos=st.floats(0, 1), bit=st.integers(0, 7), n=st.integers(1, 16))
def test_fuzz_bag_bytes(bags, fuzz, name, how, pos, bit, n):
    src, _ = bags[name]
    case = _case_dir(bags)
    try:
        dst = case / src.name
        (shutil.copytree if src.is_dir() else shutil.copy)(src, dst)
        mutated_bag(dst, how, pos, bit, n)
        fuzz("rosbag", lambda: walk(rosbag.load(dst)))
        fuzz("rosbag", lambda: [(t.topic, t.count, t.t_first_s, t.t_last_s) for t in rosbag.probe(dst)])
    finally:
        shutil.rmtree(case)


def _mutate_cloud(msg: Any, op: str, k: int, value: float) -> None:
    f = msg.fields[k % len(msg.fields)] if msg.fields else None
    if op == "width":
        msg.width = [0, 1, msg.width + 1, 2 ** 31, 2 ** 32 - 1][k % 5]
    elif op == "height":
        msg.height = [0, 2, 3, 2 ** 20][k % 4]
    elif op == "point_step":
        msg.point_step = [0, 1, msg.point_step - 1, msg.point_step + 4, 2 ** 31][k % 5]
    elif op == "row_step":
        msg.row_step = [0, 1, msg.row_step - 1, msg.row_step * 2][k % 4]
    elif op == "bigendian":
        msg.is_bigendian = not msg.is_bigendian
    elif op == "dense":
        msg.is_dense = not msg.is_dense
    elif op == "datatype" and f is not None:
        f.datatype = [0, 1, 2, 6, 8, 9, 255][k % 7]
    elif op == "offset" and f is not None:
        f.offset = [0, 1, 3, msg.point_step, 2 ** 31][k % 5]
    elif op == "count" and f is not None:
        f.count = [0, 2, 3, 2 ** 16][k % 4]
    elif op == "name" and f is not None:
        f.name = ["x", "y", "", "doppler", "rcs", "ring", "intensity"][k % 7]
    elif op == "drop_field" and msg.fields:
        msg.fields = [g for j, g in enumerate(msg.fields) if j != k % len(msg.fields)]
    elif op == "truncate":
        msg.data = msg.data[: (len(msg.data) * (k % 8)) // 8]
    elif op == "value" and f is not None and msg.width:
        a = msg.data.copy()
        j = (k * 7919) % max(int(msg.width), 1)
        off = j * int(msg.point_step) + int(f.offset)
        dt = ros_msgs_dtype(f.datatype, msg.is_bigendian)
        if dt is not None and off + dt.itemsize <= len(a):
            with np.errstate(invalid="ignore", over="ignore"):
                a[off:off + dt.itemsize] = np.frombuffer(np.asarray([value]).astype(dt).tobytes(), np.uint8)
        msg.data = a


def ros_msgs_dtype(datatype: int, big: bool) -> np.dtype | None:
    from core.sources.ros.pointcloud import DATATYPES

    dt = DATATYPES.get(int(datatype))
    return None if dt is None else np.dtype((">" if big else "<") + dt)


def _mutate_tf(msg: Any, op: str, k: int, value: float) -> None:
    if not msg.transforms:
        return
    tr = msg.transforms[k % len(msg.transforms)]
    t, q = tr.transform.translation, tr.transform.rotation
    if op == "translation":
        setattr(t, "xyz"[k % 3], value)
    elif op == "zero_q":
        q.x = q.y = q.z = q.w = 0.0
    elif op == "nan_q":
        setattr(q, "xyzw"[k % 4], value)
    elif op == "scale_q":
        s = [0.5, 1.005, 2.0, 1e-12][k % 4]
        q.x, q.y, q.z, q.w = q.x * s, q.y * s, q.z * s, q.w * s
    elif op == "self":
        tr.child_frame_id = tr.header.frame_id
    elif op == "empty":
        tr.child_frame_id = ""
    elif op == "empty_list":
        msg.transforms = []


def _mutate_scan(msg: Any, op: str, k: int, value: float) -> None:
    if msg.returns:
        r = msg.returns[k % len(msg.returns)]
        setattr(r, ["range", "azimuth", "elevation", "doppler_velocity", "amplitude"][k % 5], value)
    if op == "empty_list":
        msg.returns = []


CLOUD_OPS = ["width", "height", "point_step", "row_step", "bigendian", "dense", "datatype", "offset", "count", "name",
             "drop_field", "truncate", "value", "value", "value", "stamp"]
TF_OPS = ["translation", "zero_q", "nan_q", "scale_q", "self", "empty", "empty_list", "stamp"]


@settings(max_examples=64, deadline=None, derandomize=True, suppress_health_check=HEALTH, phases=PHASES)
@given(name=st.sampled_from(["mcap", "ros1", "radarscan", "odometry"]),
       topic=st.sampled_from(["radar", "lidar", "/tf", "/tf_static"]), pick=st.floats(0, 1),
       op_pick=st.integers(0, 1000), k=st.integers(0, 1000), value=st.sampled_from(VALUES),
       stamp=st.sampled_from([0, 1, 2 ** 31 - 1, -(2 ** 31)]))
def test_fuzz_bag_messages(bags, fuzz, name, topic, pick, op_pick, k, value, stamp):
    src, msgs = bags[name]
    ros1 = name == "ros1"
    ts = ros_msgs.typestore(ros1=ros1)
    if name == "odometry" and topic == "/tf":
        topic = "/odom"
    want = (lambda m: m[0].startswith("/radar")) if topic == "radar" else \
        (lambda m: m[0] == "/lidar/points") if topic == "lidar" else (lambda m: m[0] == topic)
    idx = [j for j, m in enumerate(msgs) if want(m)]
    j = idx[min(int(pick * len(idx)), len(idx) - 1)]
    tp, msgtype, t_ns, raw = msgs[j]
    de = ts.deserialize_ros1 if ros1 else ts.deserialize_cdr
    se = ts.serialize_ros1 if ros1 else ts.serialize_cdr
    msg = copy.deepcopy(de(raw, msgtype))
    if msgtype == ros_msgs.ODOMETRY:
        op = TF_OPS[op_pick % 4]
        pose = msg.pose.pose
        fake = type("Tr", (), {})()  # the transform mutations, applied to the odometry pose
        fake.header, fake.child_frame_id = msg.header, msg.child_frame_id
        fake.transform = type("T", (), {"translation": pose.position, "rotation": pose.orientation})()
        _mutate_tf(type("M", (), {"transforms": [fake]})(), op, k, value)
    elif msgtype == ros_msgs.TFMESSAGE:
        op = TF_OPS[op_pick % len(TF_OPS)]
        if op == "stamp" and msg.transforms:
            msg.transforms[0].header.stamp.sec = stamp
        else:
            _mutate_tf(msg, op, k, value)
    else:
        op = CLOUD_OPS[op_pick % len(CLOUD_OPS)]
        if op == "stamp":
            msg.header.stamp.sec = stamp
        elif msgtype == ros_msgs.RADARSCAN:
            _mutate_scan(msg, op, k, value)
        else:
            _mutate_cloud(msg, op, k, value)
    new_raw = se(msg, msgtype)

    case = _case_dir(bags)
    try:
        dst = case / src.name
        _rewrite(dst, msgs, {j: new_raw}, ros1=ros1, storage=name)
        side = bag_sidecar.sidecar_path(src)
        if side.exists():
            shutil.copy(side, bag_sidecar.sidecar_path(dst))
        fuzz("rosbag", lambda: walk(rosbag.load(dst)))
    finally:
        shutil.rmtree(case)


def _rewrite(dst: Path, msgs: list[tuple[str, str, int, bytes]], replace: dict[int, bytes], *, ros1: bool,
             storage: str) -> None:
    ts = ros_msgs.typestore(ros1=ros1)
    if ros1:
        from rosbags.rosbag1 import Writer as W1

        writer = W1(dst)
    else:
        from rosbags.rosbag2 import StoragePlugin
        from rosbags.rosbag2 import Writer as W2

        plugin = StoragePlugin.SQLITE3 if storage == "sqlite3" else StoragePlugin.MCAP
        writer = W2(dst, version=9, storage_plugin=plugin)
    with writer:
        conns: dict[str, Any] = {}
        for j, (topic, msgtype, t_ns, raw) in enumerate(msgs):
            if topic not in conns:
                kw = {"latching": 1} if ros1 and topic == "/tf_static" else {}
                conns[topic] = writer.add_connection(topic, msgtype, typestore=ts, **kw)
            writer.write(conns[topic], t_ns, replace.get(j, raw))


@settings(max_examples=12, deadline=None, derandomize=True, suppress_health_check=HEALTH, phases=PHASES)
@given(op=st.sampled_from(["drop", "set", "frame_set", "doc_set", "truncate"]), pick=st.integers(0, 1000),
       value=st.sampled_from([None, "x", float("nan"), float("inf"), 1e300, -1.0, [], {}, [1.0, 2.0], True, 0]))
def test_fuzz_label_sidecar(bags, fuzz, op, pick, value):
    src, _ = bags["mcap"]
    case = _case_dir(bags)
    try:
        dst = case / src.name
        shutil.copytree(src, dst)
        text = bag_sidecar.sidecar_path(src).read_text()
        doc = json.loads(text)
        frames = [f for f in doc["frames"] if f["boxes"]]
        fr = frames[pick % len(frames)]
        box = fr["boxes"][pick % len(fr["boxes"])]
        keys = sorted(box)
        if op == "drop":
            box.pop(keys[pick % len(keys)])
        elif op == "set":
            box[keys[pick % len(keys)]] = value
        elif op == "frame_set":
            fr["t"] = value
        elif op == "doc_set":
            doc[["frame_id", "time_tolerance_s", "frames", "schema"][pick % 4]] = value
        out = json.dumps(doc)
        if op == "truncate":
            out = out[: pick % len(out)]
        bag_sidecar.sidecar_path(dst).write_text(out)
        fuzz("rosbag", lambda: walk(rosbag.load(dst)))
    finally:
        shutil.rmtree(case)


def test_tf2_rules_ignore_and_report_bad_transforms(bags, tmp_path):
    """A /tf transform with a zero quaternion is ignored and reported (tf2 ignores it too), not made identity."""
    src, msgs = bags["mcap"]
    ts = ros_msgs.typestore()
    j = next(i for i, m in enumerate(msgs) if m[0] == "/tf")
    msg = copy.deepcopy(ts.deserialize_cdr(msgs[j][3], ros_msgs.TFMESSAGE))
    q = msg.transforms[0].transform.rotation
    q.x = q.y = q.z = q.w = 0.0
    _rewrite(tmp_path / "b", msgs, {j: ts.serialize_cdr(msg, ros_msgs.TFMESSAGE)}, ros1=False, storage="mcap")
    with pytest.warns(SkippedRecordWarning, match=r"transform 'odom' -> 'base_link' ignored: quaternion wxyz "
                                                  r"\[0\.0, 0\.0, 0\.0, 0\.0\] is not normalised"):
        seq = rosbag.load(tmp_path / "b")
    assert len(seq.pose_times) == sum(m[0] == "/tf" for m in msgs) - 1
    with pytest.raises(DataError, match="is not normalised"):
        rosbag.load(tmp_path / "b", on_bad_message="raise")


def _extrinsics_yaml(seq_sensors: list[Any]) -> str:
    from core import geometry
    from core.sources.ros.writer import _frame_name

    lines = []
    for s in seq_sensors:
        q = [float(v) for v in geometry.rot_to_quat(s.rig_from_sensor[:3, :3])]
        t = [float(v) for v in s.rig_from_sensor[:3, 3]]
        lines.append(f"{_frame_name(s.name)}: {{translation: [{t[0]!r}, {t[1]!r}, {t[2]!r}], "
                     f"quaternion_wxyz: [{q[0]!r}, {q[1]!r}, {q[2]!r}, {q[3]!r}]}}")
    return "\n".join(lines) + "\n"


@settings(max_examples=30, deadline=None, derandomize=True, suppress_health_check=HEALTH, phases=PHASES)
@given(section=st.sampled_from(["radar", "lidar", "ego", "extrinsics", "labels", "new"]), pick=st.integers(0, 1000),
       op=st.sampled_from(["drop", "set", "yaml_value", "yaml_bytes"]),
       value=st.sampled_from([None, 5, 1.5, True, "", "/nope", "odometry", "none", "yaml", [], ["/nope"], {},
                              {"rcs": 3}, float("nan"), ".nan", "[0, 0, 0, 0]", "[1e300, 0, 0]"]))
def test_fuzz_mapping_and_extrinsics(bags, fuzz, section, pick, op, value):
    """The mapping (as a dict) and an extrinsics YAML file, mutated; the bag itself is intact."""
    src, _ = bags["ros1"]
    case = _case_dir(bags)
    try:
        if "yaml" not in bags.extra:
            seq0 = rosbag.load(src)
            bags.extra["yaml"] = _extrinsics_yaml(seq0.sensors)
            bags.extra["mapping"] = rosbag.detect_mapping(src)
            seq0.close()
        yaml_path = case / "extrinsics.yaml"
        text = bags.extra["yaml"]
        mapping: dict[str, Any] = {k: dict(v) for k, v in bags.extra["mapping"].items()}
        mapping["extrinsics"] = {"source": "yaml", "file": str(yaml_path)}
        if op == "yaml_value":
            lines = text.splitlines()
            line = lines[pick % len(lines)]
            nums = line.split("[", 2)
            target = 1 + pick % 2  # translation or quaternion
            head, rest = nums[target].split("]", 1)
            nums[target] = (str(value) if isinstance(value, str) and value.startswith("[") else
                            ".nan, 0, 0" if value in (".nan", float("nan")) else head) + "]" + rest
            lines[pick % len(lines)] = "[".join(nums)
            text = "\n".join(lines)
        elif op == "yaml_bytes":
            b = bytearray(text.encode())
            b[pick % len(b)] ^= 1 << (pick % 8)
            text = bytes(b).decode("utf-8", errors="surrogateescape")
        else:
            sec = mapping.setdefault(section, {}) if section != "new" else mapping
            keys = sorted(sec) or ["topic"]
            key = keys[pick % len(keys)]
            if op == "drop":
                sec.pop(key, None)
            else:
                sec[key] = value
        yaml_path.write_bytes(text.encode("utf-8", errors="surrogateescape"))
        fuzz("rosbag", lambda: walk(rosbag.load(src, mapping)))
    finally:
        shutil.rmtree(case)
