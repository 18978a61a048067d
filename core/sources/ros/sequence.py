"""A ROS bag as a :class:`core.types.Sequence`: one pass over the bag on open, LiDAR decoded per frame.

What the mapping says and what happens to bad input is described in :mod:`core.sources.ros`.
"""

from __future__ import annotations

import struct
import threading
import warnings
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Iterator, Mapping

import numpy as np

from core.errors import DataError, SkippedSweepWarning
from core.sources.labelfiles import bag_sidecar
from core.sources.poses import PoseTrack, transform_points
from core.sources.ros import messages as ros_msgs
from core.sources.ros.decoding import header_ns, lidar_points, radar_columns, radar_to_world
from core.sources.ros.mapping import DEFAULT_FRAME_RATE_HZ, open_reader, read_mapping
from core.sources.ros.radar_topics import assemble, drop_notices, extract_message, topic_settings, vendor_specs
from core.sources.ros.sidecar import frame_labels
from core.sources.ros.tf import TfTree, ego_poses, sensor_extrinsic, yaml_extrinsics
from core.types import Boxes, Frame, LidarSweep, RadarPoints, SensorInfo, Sequence

__all__ = ["load", "BagSequence", "MAX_SPAN_S"]

MAX_SPAN_S = 1e5  # a recording longer than ~ 28 h without LiDAR frames is a broken stamp, not a drive


@dataclass
class _Topics:
    """The topics the mapping names."""

    radar: list[str]
    lidar: str | None
    odometry: str | None


@dataclass
class _Pass:
    """What the open-time pass over the bag collects."""

    odo: list[tuple[int, np.ndarray]] = field(default_factory=list)  # (stamp ns, world_from_rig)
    radar: list[tuple[int, int, dict[str, np.ndarray]]] = field(default_factory=list)  # (sensor, stamp ns, cols)
    n_radar: int = 0  # radar messages seen, decoded or not
    frame_ids: dict[int, str] = field(default_factory=dict)  # radar sensor -> its header frame id
    lidar_stamps_ns: list[int] = field(default_factory=list)
    lidar_frame: str | None = None
    # vendor topic -> (sensor, stamp ns, extracted columns) per message, assembled after the pass
    pending: dict[str, list[tuple[int, int, dict[str, np.ndarray]]]] = field(default_factory=dict)


def load(path: str | Path, mapping: Mapping[str, Any] | str | Path | None = None,
         on_bad_message: str = "skip") -> "BagSequence":
    """Open a bag as a Sequence (radar decoded now, LiDAR per frame). See the module docstring."""
    return BagSequence(Path(path), mapping, on_bad_message=on_bad_message)


class BagSequence(Sequence):
    """A ROS bag as a Sequence. ``sensors``: one radar per radar topic (mapping order), then the LiDAR."""

    _READ_AHEAD = 8

    def __init__(self, path: Path, mapping: Mapping[str, Any] | str | Path | None = None, *,
                 on_bad_message: str = "skip") -> None:
        self.path = Path(path)
        self.name = self.path.stem if self.path.is_file() else self.path.name
        if on_bad_message not in ("skip", "raise"):
            raise DataError(f"on_bad_message must be 'skip' or 'raise', got {on_bad_message!r}")
        self.on_bad_message = on_bad_message
        self.skipped: list[str] = []
        self.notices: list[str] = []  # what was assumed (static ego, identity extrinsic, frame rate), dropped detections
        self.tallies: dict[str, dict[str, int]] = {}  # vendor radar topic -> detections seen / dropped (by reason)
        self._lock = threading.Lock()
        self._raw_cache: dict[int, tuple[Any, bytes]] = {}
        self._reader = open_reader(self.path)
        self._ros1 = bool(getattr(self._reader, "is2", True)) is False
        try:
            self.mapping, self._base, self._where = read_mapping(mapping, self.path, reader=self._reader)
            self._index()
        except BaseException:
            self._reader.close()
            raise

    def close(self) -> None:
        with self._lock:
            if self._reader is not None:
                self._reader.close()
                self._reader = None

    def __del__(self) -> None:  # pragma: no cover - best effort
        try:
            self.close()
        except Exception:
            pass

    # ---- open-time passes -------------------------------------------------------------------------

    def _conns(self, topic: str, *, required: bool = True) -> list[Any]:
        conns = [c for c in self._reader.connections if c.topic == topic]
        if not conns and required:
            have = ", ".join(sorted({f"{c.topic} [{c.msgtype}]" for c in self._reader.connections}))
            raise DataError(f"topic {topic} is not in the bag (topics: {have})", path=self.path)
        return conns

    def _messages(self, conns: list[Any], what: str, **kw: Any) -> Iterator[tuple[Any, int, bytes]]:
        if not conns:  # AnyReader reads *every* topic when given no connections
            return
        try:
            yield from self._reader.messages(connections=conns, **kw)
        except DataError:
            raise
        except Exception as e:
            raise DataError(f"{what}: the bag is corrupt or unreadable ({type(e).__name__}: {e})", path=self.path) \
                from None

    def _skip(self, what: str, err: Exception) -> None:
        if self.on_bad_message == "raise":
            raise err
        self.skipped.append(f"{what}: {err}")
        warnings.warn(f"{self.path}: skipped {what} ({err}); {len(self.skipped)} bad message(s) skipped so far",
                      SkippedSweepWarning, stacklevel=3)

    def _index(self) -> None:
        """One pass over the bag: /tf, /tf_static, odometry, radar (decoded), LiDAR (indexed only)."""
        m = self.mapping
        ego = dict(m.get("ego", {}))
        odo_topic = ego.get("odometry_topic") if ego.get("source") == "odometry" else None
        if ego.get("source") == "odometry" and not odo_topic:
            raise DataError(f"{self._where}: [ego] source = 'odometry' needs odometry_topic")
        topics = _Topics(list(m["radar"]["topics"]), m.get("lidar", {}).get("topic"), odo_topic)
        conns: list[Any] = []
        for t in topics.radar + [x for x in (topics.lidar, topics.odometry) if x]:
            conns += self._conns(t)
        for t in ("/tf", "/tf_static"):
            conns += [c for c in self._conns(t, required=False) if c.msgtype == ros_msgs.TFMESSAGE]
        self._tf = TfTree(report=lambda text: self._skip("transform", DataError(text, path=self.path)))
        self._lidar_conns = [c for c in conns if c.topic == topics.lidar] if topics.lidar else []
        for c in self._lidar_conns:
            if c.msgtype != ros_msgs.POINTCLOUD2:
                raise DataError(f"LiDAR topic {c.topic} has type {c.msgtype}, expected {ros_msgs.POINTCLOUD2}",
                                path=self.path)
        self._settings = {t: topic_settings(self.mapping, t) for t in topics.radar}  # [radar] of each topic
        self._vendor = vendor_specs(self._reader, self.mapping, {t: self._conns(t) for t in topics.radar},
                                    self._messages, path=self.path)
        got = self._read_pass(conns, topics)
        for topic, msgs in got.pending.items():
            got.radar += assemble(msgs, self._conns(topic)[0].msgtype, self._vendor[topic],
                                  self._settings[topic]["fields"], self.tallies.setdefault(topic, {}),
                                  where=f"{self.path}: topic {topic}")
        self.notices += drop_notices(self.tallies)
        self._ego_poses(ego, got.odo)
        if ego.get("source") == "none":
            self.notices.append("no /tf and no odometry used ([ego] source = \"none\"): the sensor is taken as "
                                "static, the ego at the origin for the whole recording")
        self._yaml = self._extrinsics_file()
        sensors = self._radar_sensors(topics.radar, got)
        if got.n_radar and not got.radar:
            raise DataError(f"none of the {got.n_radar} radar messages could be decoded ({self.skipped[0]})",
                            path=self.path)
        self.radar = radar_to_world(got.radar, np.stack([s.rig_from_sensor for s in sensors]), self.pose_at) \
            if got.radar else RadarPoints.empty()
        self._rig_from_lidar = np.eye(4)
        if topics.lidar:
            sensors.append(self._lidar_sensor(topics.lidar, got))
        self.sensors = sensors
        self._frame_times(got.lidar_stamps_ns)
        self._labels = self._read_labels()

    def _read_pass(self, conns: list[Any], topics: _Topics) -> _Pass:
        got = _Pass()
        radar_si = {t: i for i, t in enumerate(topics.radar)}
        self._lidar_index: list[tuple[int, int]] = []  # (bag time ns, occurrence among equal bag times)
        last_t, occ = None, 0
        for conn, bag_t, raw in self._messages(conns, "messages"):
            if conn.topic == topics.lidar:
                occ = occ + 1 if bag_t == last_t else 0
                last_t = bag_t
                self._on_lidar(conn, bag_t, raw, got)
                self._lidar_index.append((bag_t, occ))
            elif conn.topic in radar_si:
                self._on_radar(conn, bag_t, raw, radar_si[conn.topic], got)
            else:
                self._on_pose(conn, bag_t, raw, conn.topic == topics.odometry, got)
        return got

    def _on_lidar(self, conn: Any, bag_t: int, raw: bytes, got: _Pass) -> None:
        if got.lidar_frame is None:
            try:
                got.lidar_frame = str(self._reader.deserialize(raw, conn.msgtype).header.frame_id)
            except Exception as e:
                raise DataError(f"topic {conn.topic}: cannot decode the first LiDAR message "
                                f"({type(e).__name__}: {e})", path=self.path) from None
        try:
            st = header_ns(raw, cdr=not self._ros1)
        except (struct.error, IndexError):
            st = bag_t
        got.lidar_stamps_ns.append(st or bag_t)

    def _on_radar(self, conn: Any, bag_t: int, raw: bytes, si: int, got: _Pass) -> None:
        topic = conn.topic
        settings = self._settings[topic]
        got.n_radar += 1
        what = f"radar message on {topic} at {bag_t / 1e9:.6f} s"
        where = f"{self.path}: topic {topic} at t={bag_t / 1e9:.6f} s"
        drops: list[str] = []
        vendor = self._vendor.get(topic)
        if vendor is not None:  # columns taken now, assembled per topic after the pass (one vectorised call)
            try:
                fid, stamp, cols = extract_message(self._reader, conn, raw, vendor, where=where)
            except DataError as e:
                self._skip(what, e)
                return
            got.frame_ids.setdefault(si, fid)
            got.pending.setdefault(topic, []).append((si, stamp or bag_t, cols))
            return
        try:
            msg = self._reader.deserialize(raw, conn.msgtype)
            cols = radar_columns(msg, conn.msgtype, where=where, fields=settings["fields"],
                                 filter_states=bool(settings.get("filter_states", True)), report=drops.append,
                                 tally=self.tallies.setdefault(topic, {}))
        except DataError as e:
            self._skip(what, e)
            return
        except Exception as e:
            self._skip(what, DataError(f"{where}: cannot decode ({type(e).__name__}: {e})"))
            return
        for text in drops:
            self._skip(f"points of a radar message on {topic}", DataError(text))
        got.frame_ids.setdefault(si, str(msg.header.frame_id).lstrip("/"))  # PointCloud2 / RadarScan: a header
        got.radar.append((si, ros_msgs.stamp_to_ns(msg.header.stamp) or bag_t, cols))

    def _on_pose(self, conn: Any, bag_t: int, raw: bytes, odometry: bool, got: _Pass) -> None:
        topic = conn.topic
        why = None
        try:
            msg = self._reader.deserialize(raw, conn.msgtype)
            if odometry:
                p = msg.pose.pose
                why = ros_msgs.transform_problem(p.position, p.orientation)
                if why is None:
                    got.odo.append((ros_msgs.stamp_to_ns(msg.header.stamp) or bag_t,
                                    ros_msgs.tf_to_matrix(p.position, p.orientation)))
            else:
                self._tf.add(msg, topic == "/tf_static", where=f"topic {topic} at t={bag_t / 1e9:.6f} s")
        except DataError:
            raise
        except Exception as e:
            raise DataError(f"topic {topic} at t={bag_t / 1e9:.6f} s: cannot decode the message "
                            f"({type(e).__name__}: {e})", path=self.path) from None
        if why is not None:
            self._skip(f"odometry message on {topic} at {bag_t / 1e9:.6f} s",
                       DataError(f"topic {topic}: pose ignored: {why}", path=self.path))

    def _extrinsics_file(self) -> dict[str, np.ndarray] | None:
        ext = dict(self.mapping.get("extrinsics", {"source": "tf_static"}))
        src = ext.get("source", "tf_static")
        if src not in ("tf_static", "yaml"):
            raise DataError(f"{self._where}: [extrinsics] source must be 'tf_static' or 'yaml', got {src!r}")
        if src == "yaml" and "file" not in ext:
            raise DataError(f"{self._where}: [extrinsics] source = 'yaml' needs file")
        return yaml_extrinsics(self._resolve(ext["file"])) if "file" in ext else None

    def _radar_sensors(self, radar_topics: list[str], got: _Pass) -> list[SensorInfo]:
        sensors: list[SensorInfo] = []
        for si, topic in enumerate(radar_topics):
            rig_from_sensor = self._extrinsic(topic, got.frame_ids[si]) if si in got.frame_ids else np.eye(4)
            st = np.sort([t for s_, t, _ in got.radar if s_ == si])
            d = np.median(np.diff(st)) if len(st) > 1 else 0
            name = got.frame_ids.get(si) or topic.strip("/").replace("/", "_") or f"radar{si}"
            sensors.append(SensorInfo(name, "radar", rig_from_sensor, rate_hz=float(1e9 / d) if d > 0 else 0.0))
        return sensors

    def _lidar_sensor(self, lidar_topic: str, got: _Pass) -> SensorInfo:
        if got.lidar_frame is not None:
            self._rig_from_lidar = self._extrinsic(lidar_topic, got.lidar_frame)
        rate = 0.0
        if len(got.lidar_stamps_ns) > 1:
            d = float(np.median(np.diff(np.sort(got.lidar_stamps_ns))))
            rate = 1e9 / d if d > 0 else 0.0
        return SensorInfo(got.lidar_frame or lidar_topic.strip("/").replace("/", "_"), "lidar",
                          self._rig_from_lidar, rate_hz=rate)

    def _frame_times(self, stamps_ns: list[int]) -> None:
        """Frame times: the LiDAR stamps, else [frames] rate_hz (default 10 Hz) over the radar span."""
        if stamps_ns:
            order = np.argsort(np.asarray(stamps_ns), kind="stable")
            self._lidar_index = [self._lidar_index[i] for i in order]
            self.times = np.asarray(stamps_ns, dtype=np.float64)[order] / 1e9
            return
        t = self.radar.t
        if len(t) and t[-1] - t[0] > MAX_SPAN_S:
            raise DataError(f"radar stamps span {t[-1] - t[0]:.6g} s ({t[0]:.6f} to {t[-1]:.6f} s) and there is no "
                            f"LiDAR topic to take frame times from: a header stamp is wrong", path=self.path)
        rate = float(self.mapping.get("frames", {}).get("rate_hz", DEFAULT_FRAME_RATE_HZ))
        self.times = np.arange(t[0], t[-1] + 1e-9, 1.0 / rate) if len(t) else np.zeros(0)
        self.notices.append(f"no LiDAR topic: {len(self.times)} frames at {rate:g} Hz over the radar span "
                            f"({t[-1] - t[0] if len(t) else 0.0:.1f} s; [frames] rate_hz sets the rate)")

    def _resolve(self, f: str) -> Path:
        p = Path(f)
        return p if p.is_absolute() else self._base / p

    def _ego_poses(self, ego: dict[str, Any], odo: list[tuple[int, np.ndarray]]) -> None:
        (self.pose_times, self.pose_matrices, self.world_frame,
         self.base_frame) = ego_poses(self._tf, ego, odo, where=self._where, path=self.path)

    def _extrinsic(self, topic: str, frame_id: str) -> np.ndarray:
        yaml_path = self._resolve(self.mapping["extrinsics"]["file"]) if self._yaml is not None else None
        T, notice = sensor_extrinsic(self._tf, self._yaml, topic, frame_id, self.base_frame, path=self.path,
                                     yaml_path=yaml_path, static=self.mapping.get("ego", {}).get("source") == "none")
        self.notices += [notice] if notice else []
        return T

    def _read_labels(self) -> list[Boxes | None]:
        lab = self.mapping.get("labels", {})
        if "file" in lab:
            p = self._resolve(lab["file"])
        else:
            p = bag_sidecar.sidecar_path(self.path)
            if not p.exists():
                return [None] * len(self.times)
        return frame_labels(p, self.times, base_frame=self.base_frame, world_frame=self.world_frame,
                            pose_at=self.pose_at)

    # ---- Sequence API -----------------------------------------------------------------------------

    has_labels = property(lambda self: any(b is not None for b in self._labels), doc="Any frame labelled?")

    def pose_at(self, t: np.ndarray | float) -> np.ndarray:
        track = getattr(self, "_track", None)
        if track is None or track.times is not self.pose_times:
            track = self._track = PoseTrack(self.pose_times, self.pose_matrices)
        out = track.at(t)
        return out[0] if np.ndim(t) == 0 else out

    def frame(self, i: int) -> Frame:
        t = float(self.times[i])
        W = self.pose_at(t)
        lidar = LidarSweep.empty(t)
        if self._lidar_conns:
            lidar = self._read_lidar(i, t)
        b = self._labels[i]
        return Frame(index=i, t=t, world_from_rig=W, lidar=lidar,
                     boxes=None if b is None else b.select(slice(None)), drivable=None)

    def _read_lidar(self, i: int, t: float) -> LidarSweep:
        topic = self._lidar_conns[0].topic
        got = self._lidar_raw(i)
        if got is None:
            self._skip(f"LiDAR frame {i}", DataError(f"topic {topic}: message {i} vanished", path=self.path))
            return LidarSweep.empty(t)
        where = f"{self.path}: topic {topic} frame {i}"
        drops: list[str] = []
        try:
            try:
                msg = self._reader.deserialize(got[1], got[0].msgtype)
            except Exception as e:
                raise DataError(f"{where}: cannot decode ({type(e).__name__}: {e})") from None
            x, y, z, inten, ring = lidar_points(msg, where=where, report=drops.append)
        except DataError as e:
            self._skip(f"LiDAR frame {i}", e)
            return LidarSweep.empty(t)
        for text in drops:
            self._skip(f"points of LiDAR frame {i}", DataError(text))
        return LidarSweep(xyz=transform_points(self._rig_from_lidar, x, y, z),
                          intensity=inten.astype(np.float32), ring=ring, t=t)

    def _lidar_raw(self, i: int) -> tuple[Any, bytes] | None:
        """Serialized LiDAR message i. Reads ahead (frames i..i+7 in one pass over the bag's chunks) and keeps
        them, so sequential playback touches each chunk about once."""
        with self._lock:
            hit = self._raw_cache.pop(i, None)
            if hit is not None:
                return hit
            if self._reader is None:
                self._reader = open_reader(self.path)
            topic = self._lidar_conns[0].topic
            j_end = min(i + self._READ_AHEAD, len(self._lidar_index))
            want = {self._lidar_index[j]: j for j in range(i, j_end)}
            start = min(b for b, _ in want)
            stop = max(b for b, _ in want) + 1
            self._raw_cache.clear()
            last_t, occ = None, 0
            for conn, bt, raw in self._messages(self._lidar_conns, topic, start=start, stop=stop):
                occ = occ + 1 if bt == last_t else 0
                last_t = bt
                j = want.get((bt, occ))
                if j is not None:
                    self._raw_cache[j] = (conn, raw)
            return self._raw_cache.pop(i, None)

    def radar_between(self, t0: float, t1: float) -> RadarPoints:
        lo = np.searchsorted(self.radar.t, t0, side="right")
        hi = np.searchsorted(self.radar.t, t1, side="right")
        return self.radar.select(slice(lo, hi))

