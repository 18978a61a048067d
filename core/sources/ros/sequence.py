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
from core.sources.ros.decoding import MSG_INDEX, VendorSpec, header_ns, lidar_points, radar_columns, radar_to_world
from core.sources.ros.mapping import DEFAULT_FRAME_RATE_HZ, STANDARD_TYPES, open_reader, read_mapping
from core.sources.ros.radar_topics import N_SAMPLE_MESSAGES, topic_settings, vendor_spec
from core.sources.ros.sidecar import frame_labels
from core.sources.ros.tf import TfTree, ego_poses, yaml_extrinsics
from core.sources.ros.vendor import extract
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
        self._settings: dict[str, dict[str, Any]] = {}
        self._vendor = self._vendor_specs(topics.radar)
        got = self._read_pass(conns, topics)
        for topic, msgs in got.pending.items():
            got.radar += self._assemble(topic, msgs)
        self._tally_notices()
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

    def _vendor_specs(self, radar_topics: list[str]) -> dict[str, VendorSpec]:
        """The decoding of each radar topic of a vendor type (from the bag's own definition); the angle unit
        is decided from the topic's first messages where the mapping does not declare it."""
        out = {}
        defs = self._reader.typestore.fielddefs
        for topic in radar_topics:
            conns = self._conns(topic)
            msgtype = conns[0].msgtype
            if msgtype in STANDARD_TYPES:
                continue
            settings = topic_settings(self.mapping, topic)
            samples: list[Any] = []
            if settings.get("angles") is None:
                for k, (conn, _t, raw) in enumerate(self._messages(conns, f"topic {topic}")):
                    if k >= N_SAMPLE_MESSAGES:
                        break
                    try:
                        samples.append(self._reader.deserialize(raw, conn.msgtype))
                    except Exception:
                        continue
            out[topic] = vendor_spec(defs, msgtype, settings, topic=topic, samples=samples, path=self.path)
            self.tallies[topic] = {}
        return out

    def _assemble(self, topic: str, msgs: list[tuple[int, int, dict[str, np.ndarray]]]
                  ) -> list[tuple[int, int, dict[str, np.ndarray]]]:
        """A vendor topic's extracted messages -> decoded (sensor, stamp, columns) per message, the columns
        of all messages assembled (units, positions, drops) in one call."""
        if not msgs:
            return []
        counts = np.asarray([len(next(iter(c.values()))) if c else 0 for _, _, c in msgs])
        names = list(msgs[0][2])
        cat = {k: np.concatenate([c[k] for _, _, c in msgs]) for k in names}
        cat[MSG_INDEX] = np.repeat(np.arange(len(msgs)), counts)
        settings = topic_settings(self.mapping, topic)
        conn = self._conns(topic)[0]
        out = radar_columns(None, conn.msgtype, where=f"{self.path}: topic {topic}", fields=settings["fields"],
                            vendor=self._vendor[topic], tally=self.tallies.setdefault(topic, {}), extracted=cat)
        kept = np.bincount(out.pop(MSG_INDEX).astype(np.int64), minlength=len(msgs))
        ends = np.cumsum(kept)
        return [(si, st, {k: v[a:b] for k, v in out.items()})
                for (si, st, _), a, b in zip(msgs, ends - kept, ends)]

    def _tally_notices(self) -> None:
        for topic, n in self.tallies.items():
            dropped = n.get("nan", 0) + n.get("range", 0) + n.get("invalid", 0)
            if dropped:
                self.notices.append(f"topic {topic}: dropped {dropped} of {n.get('detections', 0)} detections "
                                    f"({n.get('nan', 0)} with NaN / inf, {n.get('range', 0)} out of range, "
                                    f"{n.get('invalid', 0)} flagged invalid by the sensor)")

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
        settings = self._settings.get(topic)
        if settings is None:
            settings = self._settings[topic] = topic_settings(self.mapping, topic)
        got.n_radar += 1
        what = f"radar message on {topic} at {bag_t / 1e9:.6f} s"
        where = f"{self.path}: topic {topic} at t={bag_t / 1e9:.6f} s"
        drops: list[str] = []
        vendor = self._vendor.get(topic)
        if vendor is not None:  # columns taken now, assembled per topic after the pass (one vectorised call)
            try:
                msg = self._reader.deserialize(raw, conn.msgtype)
                cols = extract(msg, vendor.layout, vendor.names(), where=where, count_field=vendor.count_field)
            except DataError as e:
                self._skip(what, e)
                return
            except Exception as e:
                self._skip(what, DataError(f"{where}: cannot decode ({type(e).__name__}: {e})"))
                return
            header = getattr(msg, "header", None)
            got.frame_ids.setdefault(si, str(getattr(header, "frame_id", "")).lstrip("/"))
            stamp = ros_msgs.stamp_to_ns(header.stamp) if header is not None else 0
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
        header = getattr(msg, "header", None)
        got.frame_ids.setdefault(si, str(getattr(header, "frame_id", "")).lstrip("/"))
        stamp = ros_msgs.stamp_to_ns(header.stamp) if header is not None else 0
        got.radar.append((si, stamp or bag_t, cols))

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
        frame_id = frame_id.lstrip("/")
        if frame_id == "":  # the driver names no frame: the extrinsics YAML keyed by the topic, else identity
            for key in (topic, topic.lstrip("/")):
                if self._yaml is not None and key in self._yaml:
                    return self._yaml[key]
            self.notices.append(f"topic {topic}: empty header.frame_id and no extrinsic keyed by the topic: the "
                                "sensor is taken to sit at the rig origin (identity); give one in an "
                                f"[extrinsics] YAML file as \"{topic}\": {{translation: [x, y, z], rpy_deg: [r, p, y]}}")
            return np.eye(4)
        if frame_id == self.base_frame:
            return np.eye(4)
        if self._yaml is not None:
            for key in (frame_id, topic, topic.lstrip("/")):
                if key in self._yaml:
                    return self._yaml[key]
            raise DataError(f"extrinsics YAML has no entry for frame {frame_id!r} or topic {topic}",
                            path=self._resolve(self.mapping["extrinsics"]["file"]))
        path = self._tf.path(self.base_frame, frame_id, static_only=True)
        if path is None and not self._tf.static and self.mapping.get("ego", {}).get("source") == "none":
            # a static sensor recorded alone (no /tf_static at all): its frame is the rig frame
            self.notices.append(f"topic {topic}: no /tf_static in the bag for frame {frame_id!r}: the sensor is "
                                "taken to sit at the rig origin (identity); give its extrinsic in an [extrinsics] "
                                "YAML file keyed by the frame id or the topic")
            return np.eye(4)
        if path is None:
            raise DataError(f"topic {topic}: no /tf_static chain {self.base_frame} -> {frame_id} (sensor extrinsic); "
                            "give an [extrinsics] YAML file", path=self.path)
        return self._tf.series(path)[1][0]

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

    @property
    def has_labels(self) -> bool:
        """Whether any frame has labels (False: a recording without labels, labelled from scratch)."""
        return any(b is not None for b in self._labels)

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

