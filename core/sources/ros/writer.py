"""Write any :class:`core.types.Sequence` as a ROS bag that :func:`core.sources.ros.load` reads back.

``write(seq, path, storage)`` with storage "mcap" or "sqlite3" (ROS 2, ``path`` is the bag folder) or
"ros1" (``path`` is the ``.bag`` file). Topics (time order, header stamps = capture times, ns):

* ``/tf_static``: base_link -> one frame per sensor (its rig_from_sensor), once at the start;
* ``/tf``: odom -> base_link at every pose of ``seq.pose_times``;
* ``/radar/<sensor>/points``: one message per radar sweep (distinct sensor and time), points in the
  sensor frame. ``radar_format`` = "pointcloud2" (float32 x y z doppler doppler_comp rcs azimuth
  elevation), "nuscenes" (the 18-field layout, velocities as vx = doppler * cos(az) ...) or
  "radarscan" (radar_msgs/RadarScan: range, azimuth, elevation, doppler_velocity, amplitude = RCS;
  no compensated doppler, the reader recomputes it from the ego motion);
* ``/lidar/points``: one PointCloud2 per frame (float32 x y z intensity, uint16 ring) in the LiDAR frame;
* the labels as the JSON sidecar ``<bag>.labels.json`` (rig frame, one entry per labelled frame).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from core import geometry
from core.errors import DataError
from core.fsio import mark_owned, remove_owned_tree
from core.sources.labelfiles import bag_sidecar
from core.sources.nuscenes.pcd import RADAR_DTYPE
from core.sources.ros import messages as ros_msgs
from core.sources.ros.pointcloud import from_columns
from core.types import Sequence

if TYPE_CHECKING:
    from rosbags.rosbag1 import Writer as Bag1Writer
    from rosbags.rosbag2 import Writer as Bag2Writer

__all__ = ["write", "topic_of", "ros_time_offset_s"]


def _frame_name(name: str) -> str:
    return "".join(ch if ch.isalnum() or ch == "_" else "_" for ch in name.lower())


def topic_of(sensor_name: str, kind: str = "radar") -> str:
    return f"/radar/{_frame_name(sensor_name)}/points" if kind == "radar" else "/lidar/points"


_ROS1_MAGIC = b"#ROSBAG V2.0\n"


def _remove_old_bag(path: Path) -> None:
    """Remove a bag this writer is asked to replace: a ROS 2 bag folder only if radarviz wrote it (its
    core.fsio marker), a file only if it is a ROS 1 bag; anything else -> DataError, nothing touched."""
    if path.is_dir() and not path.is_symlink():
        remove_owned_tree(path, kind="bag")  # DataError naming the folder when the marker is missing
        return
    try:
        with open(path, "rb") as f:
            head = f.read(len(_ROS1_MAGIC))
    except OSError as e:
        raise DataError(f"cannot replace the existing bag ({e.strerror})", path=path) from None
    if path.is_symlink() or head != _ROS1_MAGIC:
        raise DataError("exists and is not a ROS 1 bag or a bag folder radarviz wrote; not replacing it", path=path)
    path.unlink()


@dataclass
class _Bag:
    """An open bag writer with its typestore, serializer and time base."""

    writer: Any
    ts: Any
    ros1: bool
    off_ns: int
    name: str

    def ser(self, msg: Any, msgtype: str) -> bytes:
        return bytes(self.ts.serialize_ros1(msg, msgtype) if self.ros1 else self.ts.serialize_cdr(msg, msgtype))

    def ns(self, t: float) -> int:
        v = int(round(float(t) * 1e9)) + self.off_ns
        if v < 0:
            raise DataError(f"sequence {self.name!r} has a negative time {t} s; ROS times start at 0")
        return v


def ros_time_offset_s(seq: Sequence) -> float:
    """Seconds added to every time of ``seq`` when it is written with ROS-style (non-negative, ns) times:
    0 when its first pose and frame are at t >= 0, else the whole number of seconds that brings the
    earlier of them to t >= 0 (the synthetic world starts its pose history before 0). The bag writer
    and the Foxglove export use this one rule, so the same session lines up in both files."""
    t_min = min(float(np.min(seq.pose_times)), float(seq.times[0]) if len(seq) else np.inf)
    return 0.0 if t_min >= 0 else float(np.ceil(-t_min))


def write(seq: Sequence, path: str | Path, storage: str = "mcap", *, radar_format: str = "pointcloud2",
          labels: bool = True, overwrite: bool = False, world_frame: str = "odom",
          base_frame: str = "base_link", time_offset_s: float | None = None) -> Path:
    """Write ``seq`` to ``path`` and return it. The labels sidecar goes to ``bag_sidecar.sidecar_path(path)``.

    ROS times cannot be negative: every time is shifted by ``time_offset_s`` (default: 0 when the sequence
    starts at t >= 0, else the whole number of seconds that makes its first pose / frame / sweep t >= 0;
    the synthetic world starts its pose history before 0).
    """
    path = Path(path)
    if storage not in ("mcap", "sqlite3", "ros1"):
        raise DataError(f"storage must be 'mcap', 'sqlite3' or 'ros1', got {storage!r}")
    if radar_format not in ("pointcloud2", "nuscenes", "radarscan"):
        raise DataError(f"radar_format must be 'pointcloud2', 'nuscenes' or 'radarscan', got {radar_format!r}")
    if path.exists() or path.is_symlink():
        if not overwrite:
            raise DataError("bag already exists (pass overwrite=True to replace it)", path=path)
        _remove_old_bag(path)
    ros1 = storage == "ros1"
    if time_offset_s is None:
        time_offset_s = ros_time_offset_s(seq)
    writer: Bag1Writer | Bag2Writer
    if ros1:
        from rosbags.rosbag1 import Writer as W1

        writer = W1(path)
    else:
        from rosbags.rosbag2 import StoragePlugin
        from rosbags.rosbag2 import Writer as W2

        writer = W2(path, version=9, storage_plugin=StoragePlugin.MCAP if storage == "mcap" else StoragePlugin.SQLITE3)
    bag = _Bag(writer, ros_msgs.typestore(ros1=ros1), ros1, int(round(time_offset_s * 1e9)), seq.name)
    with writer:
        events = _pose_events(bag, seq, world_frame, base_frame) + _radar_events(bag, seq, radar_format)
        events.sort(key=lambda e: (e[0], e[1]))
        label_frames = _write_lidar(bag, seq, events, base_frame)
    if not ros1:
        mark_owned(path, "bag")  # so overwrite=True may replace this folder later (and no other)
    if labels and label_frames:
        bag_sidecar.write(bag_sidecar.sidecar_path(path), label_frames, frame_id=base_frame, time_tolerance_s=1e-3)
    return path


def _pose_events(bag: _Bag, seq: Sequence, world_frame: str, base_frame: str) -> list[tuple[int, int, Any, bytes]]:
    """/tf_static once at the start (base -> every sensor), /tf at every ego pose: (ns, order, conn, bytes)."""
    ts, ros1 = bag.ts, bag.ros1
    c_static = bag.writer.add_connection("/tf_static", ros_msgs.TFMESSAGE, typestore=ts,
                                         **({"latching": 1} if ros1 else {}))
    c_tf = bag.writer.add_connection("/tf", ros_msgs.TFMESSAGE, typestore=ts)
    t_start = bag.ns(min(float(np.min(seq.pose_times)), float(seq.times[0]) if len(seq) else np.inf))
    TF = ts.types[ros_msgs.TFMESSAGE]
    statics = [ros_msgs.transform_stamped(ts, t_start, base_frame, _frame_name(s.name), s.rig_from_sensor, ros1)
               for s in seq.sensors]
    events = [(t_start, 0, c_static, bag.ser(TF(transforms=statics), ros_msgs.TFMESSAGE))]
    for t, P in zip(seq.pose_times, seq.pose_matrices):
        tr = ros_msgs.transform_stamped(ts, bag.ns(t), world_frame, base_frame, P, ros1)
        events.append((bag.ns(t), 1, c_tf, bag.ser(TF(transforms=[tr]), ros_msgs.TFMESSAGE)))
    return events


def _radar_events(bag: _Bag, seq: Sequence, radar_format: str) -> list[tuple[int, int, Any, bytes]]:
    """One message per radar sweep (distinct sensor and time), points in the sensor frame."""
    radar_type = ros_msgs.RADARSCAN if radar_format == "radarscan" else ros_msgs.POINTCLOUD2
    conns = {i: bag.writer.add_connection(topic_of(s.name), radar_type, typestore=bag.ts)
             for i, s in enumerate(seq.sensors) if s.kind == "radar"}
    lo = min(float(np.min(seq.pose_times)), float(seq.times[0]) if len(seq) else 0.0) - 3600.0
    hi = max(float(np.max(seq.pose_times)), float(seq.times[-1]) if len(seq) else 0.0) + 3600.0
    radar = seq.radar_between(lo, hi)
    if not len(radar):
        return []
    radar = radar.select(np.lexsort((radar.t, radar.sensor)))
    cut = np.flatnonzero(np.r_[True, (np.diff(radar.sensor.astype(int)) != 0) | (np.diff(radar.t) != 0), True])
    starts, ends = cut[:-1], cut[1:]
    sweep_t = radar.t[starts]
    sweep_s = radar.sensor[starts].astype(int)
    rig = np.stack([seq.sensors[s].rig_from_sensor for s in sweep_s])
    S_from_W = geometry.se3_inv(seq.pose_at(sweep_t) @ rig)
    events = []
    for k, (a, b) in enumerate(zip(starts, ends)):
        si = int(sweep_s[k])
        if si not in conns:
            raise DataError(f"radar points name sensor {si}, which is not a radar of sequence {seq.name!r}")
        p = geometry.apply(S_from_W[k], radar.xyz[a:b].astype(np.float64))
        hdr = ros_msgs.header(bag.ts, bag.ns(sweep_t[k]), _frame_name(seq.sensors[si].name), bag.ros1)
        msg = _radar_msg(bag.ts, hdr, radar_format, p, radar, int(a), int(b))
        events.append((bag.ns(sweep_t[k]), 2, conns[si], bag.ser(msg, radar_type)))
    return events


def _write_lidar(bag: _Bag, seq: Sequence, events: list[tuple[int, int, Any, bytes]],
                 base_frame: str) -> list[tuple[float, Any]]:
    """Stream the LiDAR frames in time order with the sorted ``events`` between them; -> the labelled frames."""
    c_lidar = bag.writer.add_connection("/lidar/points", ros_msgs.POINTCLOUD2, typestore=bag.ts) if len(seq) else None
    lidar_i = next((i for i, s in enumerate(seq.sensors) if s.kind == "lidar"), None)
    rig_from_lidar = seq.sensors[lidar_i].rig_from_sensor if lidar_i is not None else np.eye(4)
    lidar_frame = _frame_name(seq.sensors[lidar_i].name) if lidar_i is not None else base_frame
    lidar_from_rig = geometry.se3_inv(rig_from_lidar)
    ei = 0
    label_frames = []
    for i in range(len(seq)):
        fr = seq[i]
        t_ns = bag.ns(fr.t)
        while ei < len(events) and events[ei][0] <= t_ns:
            bag.writer.write(events[ei][2], events[ei][0], events[ei][3])
            ei += 1
        lid = fr.lidar
        xyz = geometry.apply(lidar_from_rig, lid.xyz.astype(np.float64)).astype(np.float32)
        cols: dict[str, np.ndarray] = {"x": xyz[:, 0], "y": xyz[:, 1], "z": xyz[:, 2],
                                       "intensity": lid.intensity.astype(np.float32), "ring": lid.ring.astype(np.uint16)}
        msg = from_columns(bag.ts, ros_msgs.header(bag.ts, t_ns, lidar_frame, bag.ros1), cols, pad_to=32)
        bag.writer.write(c_lidar, t_ns, bag.ser(msg, ros_msgs.POINTCLOUD2))
        if fr.boxes is not None:
            label_frames.append((fr.t + bag.off_ns / 1e9, fr.boxes))
    for e in events[ei:]:
        bag.writer.write(e[2], e[0], e[3])
    return label_frames


def _radar_msg(ts: Any, hdr: Any, fmt: str, p: np.ndarray, radar: Any, a: int, b: int) -> Any:
    az = np.arctan2(p[:, 1], p[:, 0])
    if fmt == "pointcloud2":
        cols: dict[str, np.ndarray] = {"x": p[:, 0].astype(np.float32), "y": p[:, 1].astype(np.float32),
                "z": p[:, 2].astype(np.float32),
                "doppler": radar.doppler[a:b], "doppler_comp": radar.doppler_comp[a:b], "rcs": radar.rcs[a:b],
                "azimuth": radar.azimuth[a:b], "elevation": radar.elevation[a:b]}
        return from_columns(ts, hdr, {k: np.asarray(v, np.float32) for k, v in cols.items()})
    if fmt == "nuscenes":
        d = radar.doppler[a:b].astype(np.float64)
        dc = radar.doppler_comp[a:b].astype(np.float64)
        pf = p.astype(np.float32)
        az = np.arctan2(pf[:, 1].astype(np.float64), pf[:, 0].astype(np.float64))
        cols = {}
        for name in RADAR_DTYPE.names or ():
            cols[name] = np.zeros(b - a, dtype=RADAR_DTYPE[name].newbyteorder("="))
        cols["x"], cols["y"], cols["z"] = pf[:, 0], pf[:, 1], pf[:, 2]
        cols["rcs"] = radar.rcs[a:b].astype(np.float32)
        cols["vx"], cols["vy"] = (d * np.cos(az)).astype(np.float32), (d * np.sin(az)).astype(np.float32)
        cols["vx_comp"], cols["vy_comp"] = (dc * np.cos(az)).astype(np.float32), (dc * np.sin(az)).astype(np.float32)
        cols["ambig_state"] = np.full(b - a, 3, np.int8)
        cols["dyn_prop"] = np.where(np.abs(dc) > 0.5, 0, 1).astype(np.int8)
        return from_columns(ts, hdr, cols)
    Ret = ts.types["radar_msgs/msg/RadarReturn"]
    Scan = ts.types[ros_msgs.RADARSCAN]
    rng = np.linalg.norm(p, axis=1)
    el = np.arctan2(p[:, 2], np.hypot(p[:, 0], p[:, 1]))
    rets = [Ret(range=float(r), azimuth=float(z), elevation=float(e), doppler_velocity=float(d), amplitude=float(c))
            for r, z, e, d, c in zip(rng, az, el, radar.doppler[a:b], radar.rcs[a:b])]
    return Scan(header=hdr, returns=rets)
