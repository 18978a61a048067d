"""Which topics of a bag hold what: opening a bag, probing its topics, proposing and validating a mapping.

The mapping schema is described in :mod:`core.sources.ros`.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any, Mapping

from core.config import read_toml
from core.errors import DataError
from core.sources.labelfiles import bag_sidecar
from core.sources.ros import messages as ros_msgs
from core.sources.ros.columns import ALIASES, resolve
from core.sources.ros.decoding import VendorSpec
from core.sources.ros.radar_topics import (
    N_SAMPLE_MESSAGES,
    extract_message,
    topic_settings,
    vendor_layouts,
    vendor_spec,
)

__all__ = ["ALIASES", "TopicInfo", "open_reader", "probe", "detect_mapping", "mapping_toml", "read_mapping",
           "proposal_notes", "DEFAULT_FRAME_RATE_HZ", "STANDARD_TYPES"]

_MAPPING_KEYS: dict[str, set[str]] = {
    "radar": {"topics", "filter_states", "fields", "array", "angles", "topic"}, "lidar": {"topic"},
    "frames": {"rate_hz"},
    "ego": {"source", "world_frame", "base_frame", "odometry_topic"}, "extrinsics": {"source", "file"},
    "labels": {"file"},
}
_MAPPING_TYPES: dict[tuple[str, str], tuple[type | tuple[type, ...], str]] = {  # everything else is a string
    ("radar", "topics"): (list, "a list of topic names"), ("radar", "filter_states"): (bool, "true or false"),
    ("radar", "fields"): (Mapping, "a table of column = \"driver field name\""),
    ("radar", "topic"): (Mapping, "a table of per-topic tables ([radar.topic.\"/name\"])"),
    ("frames", "rate_hz"): ((int, float), "a number of frames per second"),
}
_TOPIC_KEYS = {"array", "angles", "fields", "filter_states"}
DEFAULT_FRAME_RATE_HZ = 10.0  # frames over the radar span when the bag has no LiDAR



# ---------------------------------------------------------------------------------------------------
# opening and probing


def open_reader(path: Path) -> Any:
    from rosbags.highlevel import AnyReader

    if not path.exists():
        raise DataError("bag not found", path=path)
    reader = None
    try:
        reader = AnyReader([path], default_typestore=ros_msgs.typestore(ros1=False))
        reader.open()
    except Exception as e:  # rosbags raises its own error types for every kind of corruption
        if reader is not None:
            try:
                reader.close()
            except Exception:
                pass
        raise DataError(f"cannot open bag ({type(e).__name__}: {e})", path=path) from None
    return reader


@dataclass
class TopicInfo:
    topic: str
    msgtype: str
    count: int
    t_first_s: float
    t_last_s: float
    fields: tuple[str, ...] = ()
    points: int = 0  # in the first message
    frame_id: str = ""
    vendor: VendorSpec | None = None  # a vendor type whose detection array was understood
    problem: str = ""  # a vendor type with arrays radarviz could not use: why (names the type and its fields)

    @property
    def rate_hz(self) -> float:
        span = self.t_last_s - self.t_first_s
        return (self.count - 1) / span if self.count > 1 and span > 0 else 0.0

    @property
    def is_radar(self) -> bool:
        if self.msgtype == ros_msgs.RADARSCAN or self.vendor is not None:
            return True
        if self.msgtype != ros_msgs.POINTCLOUD2:
            return False
        f = set(self.fields)
        return resolve(self.fields).get("doppler") is not None or {"vx", "vy"} <= f

    def fed(self) -> dict[str, str]:
        """radarviz column -> the field that feeds it (radar topics; RadarScan's fixed layout included)."""
        if self.vendor is not None:
            return {c: f for c, f in self.vendor.columns.fed.items()}
        if self.msgtype == ros_msgs.RADARSCAN:
            return {"range": "range", "azimuth": "azimuth", "elevation": "elevation",
                    "doppler": "doppler_velocity", "rcs": "amplitude"}
        return dict(resolve(self.fields).fed) if self.msgtype == ros_msgs.POINTCLOUD2 else {}


STANDARD_TYPES = frozenset({ros_msgs.POINTCLOUD2, ros_msgs.RADARSCAN, ros_msgs.TFMESSAGE, ros_msgs.ODOMETRY})


def probe(path: str | Path, *, count_messages: bool = True, reader: Any = None,
          settings: Mapping[str, Any] | None = None) -> list[TopicInfo]:
    """Topics of a bag with type, message count, first/last time and (point clouds) the first message's fields.

    A topic of any other type whose definition (from the bag) holds an array of detections gets its
    :class:`~core.sources.ros.decoding.VendorSpec` (array, columns, angle unit from its first
    :data:`~core.sources.ros.radar_topics.N_SAMPLE_MESSAGES` messages), or the reason it cannot be used.
    ``settings``: a mapping whose [radar] settings (array, angles, fields) apply.
    ``count_messages=False`` reads only each topic's first messages (counts from the bag's index; no rates)."""
    path = Path(path)
    own = reader is None
    reader = open_reader(path) if own else reader
    try:
        out = []
        for topic in dict.fromkeys(c.topic for c in reader.connections):  # bag order
            conns = [c for c in reader.connections if c.topic == topic]
            msgtype = conns[0].msgtype
            times: list[int] = []
            fields: tuple[str, ...] = ()
            points = 0
            frame_id = ""
            defs = reader.typestore.fielddefs
            vendor = msgtype not in STANDARD_TYPES and msgtype in defs and bool(vendor_layouts(defs, msgtype))
            samples: list[Any] = []
            problem = "" if msgtype in STANDARD_TYPES or msgtype in defs else \
                f"no definition of type {msgtype} in the bag (ROS 2 sqlite3 bags before format 8 store none)"
            try:
                for k, (conn, t, raw) in enumerate(reader.messages(connections=conns)):
                    times.append(t)
                    if k == 0 and msgtype in (ros_msgs.POINTCLOUD2, ros_msgs.RADARSCAN):
                        msg = reader.deserialize(raw, conn.msgtype)
                        frame_id = str(msg.header.frame_id)
                        if msgtype == ros_msgs.POINTCLOUD2:
                            fields = tuple(str(f.name) for f in msg.fields)
                            points = int(msg.width) * int(msg.height)
                        else:
                            points = len(msg.returns)
                    elif vendor and k < N_SAMPLE_MESSAGES:
                        samples.append((conn, raw))
                    if not count_messages and k > (N_SAMPLE_MESSAGES if vendor else 0):
                        break
            except Exception as e:
                raise DataError(f"topic {topic}: cannot read messages ({type(e).__name__}: {e})", path=path) from None
            spec = None
            if vendor:
                try:
                    spec = vendor_spec(defs, msgtype, topic_settings(settings or {}, topic), topic=topic,
                                       samples=samples, reader=reader)
                    fields = spec.layout.columns
                    if samples:
                        c0, raw0 = samples[0]
                        frame_id, _, first = extract_message(reader, c0, raw0, spec, where=f"topic {topic}")
                        points = len(next(iter(first.values()))) if first else 0
                except DataError as e:
                    problem = str(e)
            cnt = len(times) if count_messages else sum(int(getattr(c, "msgcount", 0)) for c in conns)
            out.append(TopicInfo(topic, msgtype, cnt, times[0] / 1e9 if times else 0.0,
                                 times[-1] / 1e9 if times else 0.0, fields, points, frame_id, spec, problem))
        return out
    finally:
        if own:
            reader.close()


def _radar_settings(t: TopicInfo) -> dict[str, Any]:
    """What a radar topic's proposal must say beyond its name: the array, the angle unit, a proxied RCS."""
    out: dict[str, Any] = {}
    if t.vendor is not None:
        out["array"] = t.vendor.layout.path if t.vendor.layout.kind == "structs" else t.vendor.layout.name
        if t.vendor.columns.get("azimuth") or t.vendor.columns.get("elevation"):
            out["angles"] = t.vendor.angles
        proxy = t.vendor.columns.proxy
    else:
        proxy = resolve(t.fields).proxy if t.msgtype == ros_msgs.POINTCLOUD2 else None
    if proxy:
        out["fields"] = {"rcs": proxy}
    return out


def detect_mapping(path: str | Path, topics: list[TopicInfo] | None = None, *, reader: Any = None) -> dict[str, Any]:
    """Propose a mapping from what the bag holds: radar = RadarScan topics, PointCloud2 topics with a
    doppler-like field and topics of vendor types with an array of detections (each one a sensor);
    LiDAR = the other PointCloud2 topic with the most points (none: frames at
    :data:`DEFAULT_FRAME_RATE_HZ`); ego from /tf when it has a world -> base chain, else the first
    nav_msgs/Odometry topic, else static."""
    topics = probe(path, count_messages=False, reader=reader) if topics is None else topics
    radar = [t for t in topics if t.is_radar]
    if not radar:
        tried = "; ".join(t.problem for t in topics if t.problem)
        raise DataError("no radar topic found (looked for radar_msgs/RadarScan, PointCloud2 with a doppler "
                        "field and messages with an array of detections); "
                        + (f"{tried}; " if tried else "")
                        + f"topics: {', '.join(f'{t.topic} [{t.msgtype}]' for t in topics) or 'none'}", path=path)
    mapping: dict[str, Any] = {"radar": {"topics": [t.topic for t in radar]}}
    own = [_radar_settings(t) for t in radar]
    if all(o == own[0] for o in own):
        mapping["radar"].update(own[0])
    else:  # radars of different types: one table each
        mapping["radar"]["topic"] = {t.topic: o for t, o in zip(radar, own) if o}
    lidar = [t for t in topics if t.msgtype == ros_msgs.POINTCLOUD2 and not t.is_radar]
    if lidar:
        mapping["lidar"] = {"topic": max(lidar, key=lambda t: t.points).topic}
    else:
        mapping["frames"] = {"rate_hz": DEFAULT_FRAME_RATE_HZ}
    has_tf = any(t.topic == "/tf" and t.msgtype == ros_msgs.TFMESSAGE for t in topics)
    odo = [t.topic for t in topics if t.msgtype == ros_msgs.ODOMETRY]
    if has_tf:
        mapping["ego"] = {"source": "tf"}
    elif odo:
        mapping["ego"] = {"source": "odometry", "odometry_topic": odo[0]}
    else:
        mapping["ego"] = {"source": "none"}
    mapping["extrinsics"] = {"source": "tf_static"}
    side = bag_sidecar.sidecar_path(path)
    if side.exists():
        mapping["labels"] = {"file": str(side.resolve())}
    return mapping


def proposal_notes(topics: list[TopicInfo]) -> list[str]:
    """For people: per radar topic, the field that fed each radarviz column (and the extras); the topics
    of vendor types that could not be used, with why."""
    lines = []
    for t in topics:
        if t.is_radar:
            fed = t.fed()
            unit = f" ({t.vendor.angles}: {t.vendor.angles_why})" if t.vendor is not None and \
                (fed.get("azimuth") or fed.get("elevation")) else ""
            src = f", array {t.vendor.layout.name}" + (f" cut to {t.vendor.count_field}" if t.vendor.count_field
                                                        else "") if t.vendor is not None else ""
            items = [f"{c} <- {f}" for c, f in fed.items() if c not in ("count", "vrel_long", "vrel_lat")]
            if "doppler" not in fed and "vrel_long" in fed:
                items.append(f"doppler <- {fed['vrel_long']}, {fed.get('vrel_lat')} (on the line of sight)")
            lines.append(f"{t.topic} [{t.msgtype.replace('/msg/', '/')}{src}]: " + ", ".join(items) + unit)
            proxy = t.vendor.columns.proxy if t.vendor is not None else (
                resolve(t.fields).proxy if t.msgtype == ros_msgs.POINTCLOUD2 else None)
            if proxy:
                lines.append(f"  no RCS field: {fed['rcs']} is taken as RCS ([radar.fields] rcs names another)")
            extras = t.vendor.columns.extras if t.vendor is not None else tuple(
                f for f in t.fields if f not in fed.values())
            if extras:
                lines.append(f"  kept per detection: {', '.join(extras)}")
        elif t.problem:
            lines.append(f"not used: {t.problem}")
    return lines


def mapping_toml(mapping: Mapping[str, Any]) -> str:
    """The mapping as TOML text (for inspect-bag / import)."""
    import tomli_w

    return tomli_w.dumps({k: dict(v) for k, v in mapping.items()})


def _check_topic_tables(where: str, radar: Mapping[str, Any]) -> None:
    for topic, own in dict(radar.get("topic", {})).items():
        if not isinstance(own, Mapping):
            raise DataError(f"{where}: [radar.topic.\"{topic}\"] must be a table")
        extra = set(own) - _TOPIC_KEYS
        if extra:
            raise DataError(f"{where}: unknown key(s) {sorted(extra)} in [radar.topic.\"{topic}\"] "
                            f"(known: {sorted(_TOPIC_KEYS)})")
        f = own.get("fields", {})
        if not isinstance(f, Mapping) or not all(isinstance(k, str) and isinstance(v, str) for k, v in f.items()):
            raise DataError(f"{where}: [radar.topic.\"{topic}\".fields] maps column names to driver field names")
        for key in ("array", "angles"):
            if key in own and not isinstance(own[key], str):
                raise DataError(f"{where}: [radar.topic.\"{topic}\"] {key} must be a string, got {own[key]!r}"[:300])


def read_mapping(mapping: Mapping[str, Any] | str | Path | None, bag: Path, *,
                 reader: Any = None) -> tuple[dict[str, Any], Path, str]:
    """-> (validated mapping dict, folder relative files resolve against, where-name for errors)."""
    if mapping is None:
        return detect_mapping(bag, reader=reader), bag.parent, "detected mapping"
    if isinstance(mapping, (str, Path)):
        p = Path(mapping)
        m = read_toml(p, "mapping")
        base, where = p.parent, str(p)
    else:
        m, base, where = dict(mapping), bag.parent, "mapping"
    for sec, val in m.items():
        if sec not in _MAPPING_KEYS:
            raise DataError(f"{where}: unknown section [{sec}] (known: {', '.join(_MAPPING_KEYS)})")
        if not isinstance(val, Mapping):
            raise DataError(f"{where}: [{sec}] must be a table")
        extra = set(val) - _MAPPING_KEYS[sec]
        if extra:
            raise DataError(f"{where}: unknown key(s) {sorted(extra)} in [{sec}] (known: {sorted(_MAPPING_KEYS[sec])})")
        for key, v in val.items():
            typ, what = _MAPPING_TYPES.get((sec, key), (str, "a string"))
            if not isinstance(v, typ):
                raise DataError(f"{where}: [{sec}] {key} must be {what}, got {v!r}"[:300])
        fields = val.get("fields", {}) if sec == "radar" else {}
        if not all(isinstance(k, str) and isinstance(v, str) for k, v in fields.items()):
            raise DataError(f"{where}: [radar.fields] maps column names to driver field names (strings)")
    _check_topic_tables(where, m.get("radar", {}))
    rate = m.get("frames", {}).get("rate_hz")
    if rate is not None and not (isinstance(rate, (int, float)) and not isinstance(rate, bool) and 0 < rate <= 1000):
        raise DataError(f"{where}: [frames] rate_hz must be a number in (0, 1000], got {rate!r}"[:300])
    topics = m.get("radar", {}).get("topics")
    if not topics or not isinstance(topics, list) or not all(isinstance(t, str) for t in topics):
        raise DataError(f"{where}: [radar] topics must be a non-empty list of topic names")
    return m, base, where


# ---------------------------------------------------------------------------------------------------
# decoding
