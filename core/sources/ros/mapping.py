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

__all__ = ["ALIASES", "TopicInfo", "open_reader", "probe", "detect_mapping", "mapping_toml", "read_mapping"]

ALIASES: dict[str, tuple[str, ...]] = {
    "x": ("x",), "y": ("y",), "z": ("z",),
    "rcs": ("rcs", "RCS", "rcs0", "rcs_dbsm"),
    "doppler": ("doppler", "v_r", "doppler_velocity", "vel", "v", "vr", "radial_velocity"),
    "doppler_comp": ("doppler_comp", "v_r_comp", "vr_comp", "doppler_compensated", "v_comp"),
    "azimuth": ("azimuth", "az", "azimuth_angle"),
    "elevation": ("elevation", "el", "elevation_angle"),
    "range": ("range", "r", "distance"),
}
_MAPPING_KEYS: dict[str, set[str]] = {
    "radar": {"topics", "filter_states", "fields"}, "lidar": {"topic"},
    "ego": {"source", "world_frame", "base_frame", "odometry_topic"}, "extrinsics": {"source", "file"},
    "labels": {"file"},
}
_MAPPING_TYPES: dict[tuple[str, str], tuple[type, str]] = {  # everything else is a string
    ("radar", "topics"): (list, "a list of topic names"), ("radar", "filter_states"): (bool, "true or false"),
    ("radar", "fields"): (Mapping, "a table of column = \"driver field name\""),
}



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

    @property
    def rate_hz(self) -> float:
        span = self.t_last_s - self.t_first_s
        return (self.count - 1) / span if self.count > 1 and span > 0 else 0.0

    @property
    def is_radar(self) -> bool:
        if self.msgtype == ros_msgs.RADARSCAN:
            return True
        if self.msgtype != ros_msgs.POINTCLOUD2:
            return False
        f = set(self.fields)
        return bool(f & set(ALIASES["doppler"])) or {"vx", "vy"} <= f


def probe(path: str | Path, *, count_messages: bool = True, reader: Any = None) -> list[TopicInfo]:
    """Topics of a bag with type, message count, first/last time and (point clouds) the first message's fields.

    ``count_messages=False`` reads only each topic's first message (counts from the bag's index; no rates)."""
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
                    if not count_messages and k > 0:
                        break
            except Exception as e:
                raise DataError(f"topic {topic}: cannot read messages ({type(e).__name__}: {e})", path=path) from None
            cnt = len(times) if count_messages else sum(int(getattr(c, "msgcount", 0)) for c in conns)
            out.append(TopicInfo(topic, msgtype, cnt, times[0] / 1e9 if times else 0.0,
                                 times[-1] / 1e9 if times else 0.0, fields, points, frame_id))
        return out
    finally:
        if own:
            reader.close()


def detect_mapping(path: str | Path, topics: list[TopicInfo] | None = None, *, reader: Any = None) -> dict[str, Any]:
    """Propose a mapping from what the bag holds: radar = RadarScan topics and PointCloud2 topics with a
    doppler-like field; LiDAR = the other PointCloud2 topic with the most points; ego from /tf when it
    has a world -> base chain, else the first nav_msgs/Odometry topic, else static."""
    topics = probe(path, count_messages=False, reader=reader) if topics is None else topics
    radar = [t.topic for t in topics if t.is_radar]
    if not radar:
        raise DataError("no radar topic found (looked for radar_msgs/RadarScan and PointCloud2 with a doppler "
                        f"field); topics: {', '.join(f'{t.topic} [{t.msgtype}]' for t in topics) or 'none'}",
                        path=path)
    mapping: dict[str, Any] = {"radar": {"topics": radar}}
    lidar = [t for t in topics if t.msgtype == ros_msgs.POINTCLOUD2 and not t.is_radar]
    if lidar:
        mapping["lidar"] = {"topic": max(lidar, key=lambda t: t.points).topic}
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


def mapping_toml(mapping: Mapping[str, Any]) -> str:
    """The mapping as TOML text (for inspect-bag / import)."""
    import tomli_w

    return tomli_w.dumps({k: dict(v) for k, v in mapping.items()})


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
    topics = m.get("radar", {}).get("topics")
    if not topics or not isinstance(topics, list) or not all(isinstance(t, str) for t in topics):
        raise DataError(f"{where}: [radar] topics must be a non-empty list of topic names")
    return m, base, where


# ---------------------------------------------------------------------------------------------------
# decoding
