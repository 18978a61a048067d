"""ROS bags (ROS 1 ``.bag``, ROS 2 sqlite3 / mcap) as a :class:`core.types.Sequence`, via rosbags' AnyReader.

``load(path, mapping=None)``; ``mapping`` is a dict, a TOML file, or None to detect one (see
:func:`detect_mapping`, and ``radarviz inspect-bag BAG`` which prints the proposal). Mapping schema::

    [radar]
    topics = ["/radar/front/points", "/radar/rear/points"]  # PointCloud2 or radar_msgs/RadarScan, one sensor each
    filter_states = true            # nuScenes 18-field layout only: the devkit's state filters
    [radar.fields]                  # optional: our column -> the driver's field name, beside the built-in aliases
    rcs = "snr"
    [lidar]
    topic = "/lidar/points"         # optional; frames are LiDAR times (10 Hz over the radar span without one)
    [ego]
    source = "tf"                   # "tf" (world_frame -> base_frame chain in /tf) | "odometry" | "none" (static)
    world_frame = "odom"
    base_frame = "base_link"
    odometry_topic = "/odom"        # nav_msgs/Odometry, when source = "odometry"
    [extrinsics]
    source = "tf_static"            # or "yaml": file maps a frame id (or topic) to rig_from_sensor:
    file = "extrinsics.yaml"        #   radar_front: {translation: [x, y, z], quaternion_wxyz: [w, x, y, z]}
                                    #   (or quaternion_xyzw: [...], or rpy_deg: [roll, pitch, yaw])
    [labels]
    file = "drive.labels.json"      # optional; default: <bag>.labels.json beside the bag when present

Relative files resolve against the mapping file's folder (or the bag's folder for a dict).

Radar columns: PointCloud2 fields by alias (x y z | range + azimuth [+ elevation]; rcs / RCS / rcs0;
v_r / doppler / doppler_velocity / vel / v; azimuth / az; elevation / el; range / r; doppler_comp when the
driver gives it), the nuScenes 18-field layout (vx, vy, vx_comp, vy_comp -> radial components, devkit
filters), or radar_msgs/RadarScan (range, azimuth, elevation, doppler_velocity, amplitude taken as RCS).
Without a compensated column, doppler_comp = doppler + the sensor's own velocity (from the ego poses
and the extrinsic) along the line of sight. Time = header stamp (ns -> s).
Radar is decoded once on open (all of it); LiDAR messages are indexed on open and decoded per frame.

Bad input, and what happens (never an exception other than DataError, never a non-finite output):

* a message that does not decode (truncated data, a PointCloud2 layout that does not fit its bytes,
  a field of the wrong type or count) is skipped with a :class:`SkippedSweepWarning` counting the skips;
* points with NaN / inf are dropped: silently where the cloud says so (``is_dense = false`` is how
  PointCloud2 announces NaN placeholders, e.g. no-return beams), with a reported skip where it
  claims to be dense and for RadarScan; finite values outside :data:`core.sources.pcd.BOUNDS`
  (positions beyond 10 km, speeds beyond 1000 m/s, |RCS| > 1000 dBsm) are dropped and reported;
  LiDAR rings outside 0..32767 become -1 (unknown);
* a /tf, /tf_static or odometry transform that tf2 ignores (NaN / inf, a quaternion whose norm is
  not 1 within 0.01, a transform of a frame to itself or with an empty frame id) is ignored too,
  and reported; so is a translation beyond 1e7 m;
* with ``on_bad_message="raise"`` every reported skip is a DataError instead;
* everything else (a bag that does not open, a mapping that does not fit the bag, no usable pose
  chain, a label sidecar with bad or non-finite entries, radar stamps spanning more than
  :data:`MAX_SPAN_S` without a LiDAR topic): a DataError naming the bag (and topic).
"""

from __future__ import annotations

import struct
import threading
import warnings
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable, Mapping

import numpy as np

from core import geometry
from core.config import read_toml
from core.errors import DataError
from core.sources import labels_json, ros_msgs
from core.errors import SkippedSweepWarning
from core.sources.pcd import BOUNDS
from core.sources.poses import PoseTrack, transform_points
from core.sources.ros_pointcloud import to_columns
from core.types import Boxes, Frame, LidarSweep, RadarPoints, Sequence, SensorInfo

__all__ = ["load", "write", "detect_mapping", "read_mapping", "probe", "TopicInfo", "BagSequence",
           "mapping_toml", "ALIASES", "SkippedSweepWarning"]

ALIASES: dict[str, tuple[str, ...]] = {
    "x": ("x",), "y": ("y",), "z": ("z",),
    "rcs": ("rcs", "RCS", "rcs0", "rcs_dbsm"),
    "doppler": ("doppler", "v_r", "doppler_velocity", "vel", "v", "vr", "radial_velocity"),
    "doppler_comp": ("doppler_comp", "v_r_comp", "vr_comp", "doppler_compensated", "v_comp"),
    "azimuth": ("azimuth", "az", "azimuth_angle"),
    "elevation": ("elevation", "el", "elevation_angle"),
    "range": ("range", "r", "distance"),
}
_LIDAR_INTENSITY = ("intensity", "i", "reflectivity")
_LIDAR_RING = ("ring", "channel", "laser_id", "line")
_BASE_CANDIDATES = ("base_link", "base_footprint", "ego_vehicle", "ego", "vehicle")
_WORLD_CANDIDATES = ("map", "world", "odom")
MAX_SPAN_S = 1e5  # a recording longer than ~ 28 h without LiDAR frames is a broken stamp, not a drive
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


def _open_reader(path: Path) -> Any:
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
    reader = _open_reader(path) if own else reader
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
    side = labels_json.sidecar_path(path)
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


def _pick(cols: Mapping[str, np.ndarray], canon: str, override: Mapping[str, str]) -> np.ndarray | None:
    if canon in override:
        return cols.get(override[canon])
    for name in ALIASES.get(canon, (canon,)):
        if name in cols:
            return cols[name]
    return None


def _in_bounds(name: str, v: np.ndarray) -> np.ndarray:
    lo, hi = BOUNDS[name]
    ok = (v >= lo) & (v <= hi)
    return ok.all(axis=1) if v.ndim == 2 else ok


def radar_columns(msg: Any, msgtype: str, *, where: str, fields: Mapping[str, str] | None = None,
                  filter_states: bool = True, report: Callable[[str], None] | None = None) -> dict[str, np.ndarray]:
    """One radar message -> sensor-frame columns xyz (N,3) f64, doppler, rcs, azimuth, elevation and, when the
    driver provides it, doppler_comp.

    Points with NaN / inf or values outside :data:`core.sources.pcd.BOUNDS` are dropped; ``report`` is called
    with a sentence saying how many, unless every dropped point is a NaN placeholder of a PointCloud2 with
    ``is_dense = false`` (see the module docstring)."""
    with np.errstate(invalid="ignore", over="ignore"):  # NaN / inf / huge inputs: those points are dropped
        return _radar_columns(msg, msgtype, where=where, fields=fields, filter_states=filter_states, report=report)


def _radar_columns(msg: Any, msgtype: str, *, where: str, fields: Mapping[str, str] | None,
                   filter_states: bool, report: Callable[[str], None] | None) -> dict[str, np.ndarray]:
    fields = dict(fields or {})
    if msgtype == ros_msgs.RADARSCAN:
        rs = msg.returns
        n = len(rs)
        a = np.array([[r.range, r.azimuth, r.elevation, r.doppler_velocity, r.amplitude] for r in rs],
                     dtype=np.float64).reshape(n, 5)
        rng, az, el, dop, rcs = a.T
        comp = None
        x = y = z = None
    elif msgtype == ros_msgs.POINTCLOUD2:
        cols = to_columns(msg, where=where)
        n = int(msg.width) * int(msg.height)
        nusc = {"vx", "vy", "vx_comp", "vy_comp"} <= set(cols) and _pick(cols, "doppler", fields) is None
        if nusc and filter_states and {"invalid_state", "dyn_prop", "ambig_state"} <= set(cols):
            keep = (cols["invalid_state"] == 0) & (cols["dyn_prop"] >= 0) & (cols["dyn_prop"] <= 6) \
                & (cols["ambig_state"] == 3)
            cols = {k: v[keep] for k, v in cols.items()}
            n = int(keep.sum())
        f64 = {k: np.asarray(v, dtype=np.float64) for k, v in cols.items() if v.ndim == 1}
        x, y, z = (_pick(f64, c, fields) for c in ("x", "y", "z"))
        rng, az, el = (_pick(f64, c, fields) for c in ("range", "azimuth", "elevation"))
        rcs = _pick(f64, "rcs", fields)
        if nusc:
            r2 = np.hypot(f64["x"], f64["y"])
            s = np.where(r2 > 0, r2, 1.0)
            ux, uy = np.where(r2 > 0, f64["x"] / s, 1.0), np.where(r2 > 0, f64["y"] / s, 0.0)
            dop = f64["vx"] * ux + f64["vy"] * uy
            comp = f64["vx_comp"] * ux + f64["vy_comp"] * uy
        else:
            dop = _pick(f64, "doppler", fields)
            comp = _pick(f64, "doppler_comp", fields)
        if dop is None:
            raise DataError(f"{where}: no doppler field (tried {', '.join(ALIASES['doppler'])}; fields: "
                            f"{', '.join(cols)})")
        if rcs is None:
            raise DataError(f"{where}: no RCS field (tried {', '.join(ALIASES['rcs'])}; fields: {', '.join(cols)}); "
                            "name one in the mapping's [radar.fields] rcs = \"...\"")
    else:
        raise DataError(f"{where}: radar topic has type {msgtype}, expected PointCloud2 or radar_msgs/RadarScan")
    if x is not None and y is not None:
        z = np.zeros(n) if z is None else z
        xyz = np.stack([x, y, z], 1)
    elif rng is not None and az is not None:
        e = np.zeros(n) if el is None else el
        xyz = np.stack([rng * np.cos(e) * np.cos(az), rng * np.cos(e) * np.sin(az), rng * np.sin(e)], 1)
    else:
        raise DataError(f"{where}: radar points need x, y[, z] or range + azimuth fields")
    if az is None:
        az = np.arctan2(xyz[:, 1], xyz[:, 0])
    if el is None:
        el = np.arctan2(xyz[:, 2], np.hypot(xyz[:, 0], xyz[:, 1]))
    out = {"xyz": xyz, "doppler": dop, "rcs": rcs, "azimuth": az, "elevation": el}
    if comp is not None:
        out["comp"] = comp
    finite = np.ones(n, bool)
    for v in out.values():
        finite &= np.isfinite(v).all(axis=1) if v.ndim == 2 else np.isfinite(v)
    ok = finite & _in_bounds("x", xyz) & _in_bounds("rcs", rcs) & _in_bounds("vx", dop)
    if comp is not None:
        ok &= _in_bounds("vx_comp", comp)
    if not ok.all():
        out = {k: v[ok] for k, v in out.items()}
        placeholders = msgtype == ros_msgs.POINTCLOUD2 and not bool(msg.is_dense)
        n_range = int((finite & ~ok).sum())
        n_nan = int((~finite).sum())
        if report is not None and (n_range or (n_nan and not placeholders)):
            report(f"{where}: dropped {n_nan} point(s) with NaN / inf and {n_range} with values out of range "
                   f"of {n}")
    return out


def _header_ns(raw: bytes | memoryview, cdr: bool) -> int:
    """Header stamp of a serialized message whose first field is std_msgs/Header: ROS 1 (seq, sec, nsec) and
    CDR (4-byte encapsulation, sec, nanosec) both have sec, nanosec at byte 4."""
    big = cdr and raw[1] == 0
    sec, nsec = struct.unpack_from(">iI" if big else "<iI", raw, 4)
    return sec * 1_000_000_000 + nsec


# ---------------------------------------------------------------------------------------------------
# transforms


class _TfTree:
    """Transforms from /tf (time series per edge) and /tf_static (constant), parent_from_child."""

    def __init__(self, report: Callable[[str], None] | None = None) -> None:
        # raw (t_ns, tx, ty, tz, qw, qx, qy, qz) per edge; matrices are built vectorised in series()
        self.dynamic: dict[tuple[str, str], list[tuple[float, ...]]] = {}
        self.static: dict[tuple[str, str], np.ndarray] = {}
        self.report = report

    def add(self, msg: Any, static: bool, where: str = "/tf") -> None:
        """Add the transforms of one TFMessage; those tf2 would ignore are left out and reported."""
        for tr in msg.transforms:
            parent = str(tr.header.frame_id).lstrip("/")
            child = str(tr.child_frame_id).lstrip("/")
            why = ros_msgs.transform_problem(tr.transform.translation, tr.transform.rotation)
            if why is None and (not parent or not child):
                why = "empty frame id"
            elif why is None and parent == child:
                why = f"transform of frame {parent!r} to itself"
            if why is not None:
                if self.report is not None:
                    self.report(f"{where}: transform {parent!r} -> {child!r} ignored: {why}")
                continue
            if static:
                self.static[(parent, child)] = ros_msgs.tf_to_matrix(tr.transform.translation, tr.transform.rotation)
            else:
                a, q = tr.transform.translation, tr.transform.rotation
                self.dynamic.setdefault((parent, child), []).append(
                    (ros_msgs.stamp_to_ns(tr.header.stamp), a.x, a.y, a.z, q.w, q.x, q.y, q.z))

    def _edge(self, key: tuple[str, str]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(times s, quaternions w x y z (K,4), (K,4,4)) of a dynamic edge, sorted by time."""
        a = np.asarray(self.dynamic[key], dtype=np.float64)
        t_ns = np.asarray([r[0] for r in self.dynamic[key]], dtype=np.int64)
        order = np.argsort(t_ns, kind="stable")
        a, t_ns = a[order], t_ns[order]
        q = a[:, 4:8]
        nrm = np.linalg.norm(q, axis=1)
        bad = ~np.isfinite(nrm) | (nrm < 1e-9)
        q = np.where(bad[:, None], [1.0, 0.0, 0.0, 0.0], q) / np.where(bad, 1.0, nrm)[:, None]
        T = np.zeros((len(a), 4, 4))
        T[:, :3, :3] = geometry.quat_to_rot(q)
        T[:, :3, 3] = a[:, 1:4]
        T[:, 3, 3] = 1.0
        return t_ns.astype(np.float64) / 1e9, q, T

    def frames(self) -> set[str]:
        return {f for e in list(self.dynamic) + list(self.static) for f in e}

    def path(self, src: str, dst: str, *, static_only: bool = False) -> list[tuple[str, str, bool]] | None:
        """Edges (parent, child, forward) leading src -> dst (composition gives src_from_dst)."""
        edges = list(self.static) + ([] if static_only else list(self.dynamic))
        adj: dict[str, list[tuple[str, tuple[str, str, bool]]]] = {}
        for p, c in edges:
            adj.setdefault(p, []).append((c, (p, c, True)))
            adj.setdefault(c, []).append((p, (p, c, False)))
        prev: dict[str, tuple[str, tuple[str, str, bool]] | None] = {src: None}
        todo = [src]
        while todo:
            f = todo.pop(0)
            if f == dst:
                break
            for g, e in adj.get(f, []):
                if g not in prev:
                    prev[g] = (f, e)
                    todo.append(g)
        if dst not in prev:
            return None
        out = []
        f = dst
        while prev[f] is not None:
            g, e = prev[f]  # type: ignore[misc]
            out.append(e)
            f = g
        return out[::-1]

    def series(self, path: list[tuple[str, str, bool]]) -> tuple[np.ndarray, np.ndarray]:
        """Compose a path into (times s, (K,4,4)) at the union of its dynamic edges' times."""
        dyn = [e for e in path if (e[0], e[1]) in self.dynamic]
        edges = {(p, c): self._edge((p, c)) for p, c, _ in dyn}
        if dyn:
            t = np.unique(np.concatenate([edges[(p, c)][0] for p, c, _ in dyn]))
        else:
            t = np.zeros(1)
        out = np.repeat(np.eye(4)[None], len(t), 0)
        for p, c, fwd in path:
            if (p, c) in edges:
                ts, q, Ts = edges[(p, c)]
                if len(ts) == len(t) and np.array_equal(ts, t):
                    E = Ts
                else:
                    E = PoseTrack(ts, Ts, quats=q).at(t)
            else:
                E = np.repeat(self.static[(p, c)][None], len(t), 0)
            out = out @ (E if fwd else geometry.se3_inv(E))
        return t, out


def _yaml_extrinsics(path: Path) -> dict[str, np.ndarray]:
    from ruamel.yaml import YAML, YAMLError

    try:
        doc = YAML(typ="safe").load(path.read_text())
    except FileNotFoundError:
        raise DataError("extrinsics YAML not found", path=path) from None
    except YAMLError as e:
        raise DataError(f"extrinsics YAML does not parse: {e}", path=path) from None
    except UnicodeDecodeError:
        raise DataError("extrinsics YAML is not UTF-8 text", path=path) from None
    except OSError as e:
        raise DataError(f"cannot read extrinsics YAML: {e.strerror or e}", path=path) from None
    if not isinstance(doc, dict):
        raise DataError("extrinsics YAML must map frame ids (or topics) to {translation, quaternion_*|rpy_deg}",
                        path=path)
    out = {}
    for name, v in doc.items():
        try:
            t = np.asarray(v.get("translation", [0, 0, 0]), dtype=np.float64).reshape(3)
            why = None
            if "quaternion_wxyz" in v or "quaternion_xyzw" in v:
                key = "quaternion_wxyz" if "quaternion_wxyz" in v else "quaternion_xyzw"
                q = np.asarray(v[key], dtype=np.float64).reshape(4)
                q = q if key == "quaternion_wxyz" else q[[3, 0, 1, 2]]  # w x y z
                with np.errstate(over="ignore", invalid="ignore"):
                    norm = float(np.linalg.norm(q))
                if not np.isfinite(norm) or abs(norm - 1.0) > ros_msgs.QUAT_NORM_TOL:
                    why = f"{key} {v[key]} is not a unit quaternion (norm {norm:.6g})"
                    R = np.eye(3)
                else:
                    R = geometry.quat_to_rot(q)
            elif "rpy_deg" in v:
                r, p, y = np.deg2rad(np.asarray(v["rpy_deg"], dtype=np.float64).reshape(3))
                if not np.isfinite([r, p, y]).all():
                    raise ValueError(f"rpy_deg {v['rpy_deg']} has NaN or inf")
                Rx = np.array([[1, 0, 0], [0, np.cos(r), -np.sin(r)], [0, np.sin(r), np.cos(r)]])
                Ry = np.array([[np.cos(p), 0, np.sin(p)], [0, 1, 0], [-np.sin(p), 0, np.cos(p)]])
                R = geometry.rot_z(y) @ Ry @ Rx
            else:
                R = np.eye(3)
        except (AttributeError, ValueError, TypeError) as e:
            raise DataError(f"entry {name!r}: expected translation [x, y, z] and quaternion_wxyz / quaternion_xyzw / "
                            f"rpy_deg ({e})", path=path) from None
        if why is not None or not np.isfinite(t).all() or not np.isfinite(R).all():
            raise DataError(f"entry {name!r}: {why or 'NaN or inf in the translation or angles'}", path=path)
        if np.abs(t).max() > ros_msgs.MAX_ABS_TRANSLATION_M:
            raise DataError(f"entry {name!r}: translation {t.tolist()} is out of range", path=path)
        out[str(name).lstrip("/") if not str(name).startswith("/") else str(name)] = geometry.se3(R, t)
    return out


# ---------------------------------------------------------------------------------------------------
# the sequence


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
        self._lock = threading.Lock()
        self._raw_cache: dict[int, tuple[Any, bytes]] = {}
        self._reader = _open_reader(self.path)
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

    def _messages(self, conns: list[Any], what: str, **kw: Any):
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
        radar_cfg = m["radar"]
        fields = dict(radar_cfg.get("fields", {}))
        filt = bool(radar_cfg.get("filter_states", True))
        radar_topics = list(radar_cfg["topics"])
        lidar_topic = m.get("lidar", {}).get("topic")
        odo_topic = ego.get("odometry_topic") if ego.get("source") == "odometry" else None
        if ego.get("source") == "odometry" and not odo_topic:
            raise DataError(f"{self._where}: [ego] source = 'odometry' needs odometry_topic")
        conns: list[Any] = []
        for t in radar_topics + [x for x in (lidar_topic, odo_topic) if x]:
            conns += self._conns(t)
        for t in ("/tf", "/tf_static"):
            conns += [c for c in self._conns(t, required=False) if c.msgtype == ros_msgs.TFMESSAGE]
        radar_si = {t: i for i, t in enumerate(radar_topics)}

        self._tf = _TfTree(report=lambda text: self._skip("transform", DataError(text, path=self.path)))
        odo: list[tuple[int, np.ndarray]] = []
        raw_parts: list[tuple[int, int, dict[str, np.ndarray]]] = []  # (sensor, t_ns, cols)
        n_radar = 0
        drops: list[str] = []
        frame_ids: dict[int, str] = {}
        self._lidar_conns = [c for c in conns if c.topic == lidar_topic] if lidar_topic else []
        for c in self._lidar_conns:
            if c.msgtype != ros_msgs.POINTCLOUD2:
                raise DataError(f"LiDAR topic {c.topic} has type {c.msgtype}, expected {ros_msgs.POINTCLOUD2}",
                                path=self.path)
        self._lidar_index: list[tuple[int, int]] = []  # (bag time ns, occurrence among equal bag times)
        stamps_ns: list[int] = []
        lidar_frame: str | None = None
        last_t, occ = None, 0
        for conn, bag_t, raw in self._messages(conns, "messages"):
            topic = conn.topic
            if topic == lidar_topic:
                occ = occ + 1 if bag_t == last_t else 0
                last_t = bag_t
                if lidar_frame is None:
                    try:
                        lidar_frame = str(self._reader.deserialize(raw, conn.msgtype).header.frame_id)
                    except Exception as e:
                        raise DataError(f"topic {topic}: cannot decode the first LiDAR message "
                                        f"({type(e).__name__}: {e})", path=self.path) from None
                try:
                    st = _header_ns(raw, cdr=not self._ros1)
                except (struct.error, IndexError):
                    st = bag_t
                stamps_ns.append(st or bag_t)
                self._lidar_index.append((bag_t, occ))
            elif topic in radar_si:
                si = radar_si[topic]
                n_radar += 1
                what = f"radar message on {topic} at {bag_t / 1e9:.6f} s"
                where = f"{self.path}: topic {topic} at t={bag_t / 1e9:.6f} s"
                try:
                    msg = self._reader.deserialize(raw, conn.msgtype)
                    cols = radar_columns(msg, conn.msgtype, where=where, fields=fields, filter_states=filt,
                                         report=lambda text: drops.append(text))
                except DataError as e:
                    self._skip(what, e)
                    continue
                except Exception as e:
                    self._skip(what, DataError(f"{where}: cannot decode ({type(e).__name__}: {e})"))
                    continue
                for text in drops:
                    self._skip(f"points of a radar message on {topic}", DataError(text))
                drops.clear()
                frame_ids.setdefault(si, str(msg.header.frame_id).lstrip("/"))
                raw_parts.append((si, ros_msgs.stamp_to_ns(msg.header.stamp) or bag_t, cols))
            else:
                try:
                    msg = self._reader.deserialize(raw, conn.msgtype)
                    if topic == odo_topic:
                        p = msg.pose.pose
                        why = ros_msgs.transform_problem(p.position, p.orientation)
                        if why is None:
                            odo.append((ros_msgs.stamp_to_ns(msg.header.stamp) or bag_t,
                                        ros_msgs.tf_to_matrix(p.position, p.orientation)))
                    else:
                        why = None
                        self._tf.add(msg, topic == "/tf_static", where=f"topic {topic} at t={bag_t / 1e9:.6f} s")
                except DataError:
                    raise
                except Exception as e:
                    raise DataError(f"topic {topic} at t={bag_t / 1e9:.6f} s: cannot decode the message "
                                    f"({type(e).__name__}: {e})", path=self.path) from None
                if why is not None:
                    self._skip(f"odometry message on {topic} at {bag_t / 1e9:.6f} s",
                               DataError(f"topic {topic}: pose ignored: {why}", path=self.path))
        self._ego_poses(ego, odo)

        ext = dict(m.get("extrinsics", {"source": "tf_static"}))
        src = ext.get("source", "tf_static")
        if src not in ("tf_static", "yaml"):
            raise DataError(f"{self._where}: [extrinsics] source must be 'tf_static' or 'yaml', got {src!r}")
        if src == "yaml" and "file" not in ext:
            raise DataError(f"{self._where}: [extrinsics] source = 'yaml' needs file")
        self._yaml = _yaml_extrinsics(self._resolve(ext["file"])) if "file" in ext else None

        sensors: list[SensorInfo] = []
        for si, topic in enumerate(radar_topics):
            rig_from_sensor = self._extrinsic(topic, frame_ids[si]) if si in frame_ids else np.eye(4)
            st = np.sort([t for s_, t, _ in raw_parts if s_ == si])
            d = np.median(np.diff(st)) if len(st) > 1 else 0
            name = frame_ids.get(si) or topic.strip("/").replace("/", "_") or f"radar{si}"
            sensors.append(SensorInfo(name, "radar", rig_from_sensor, rate_hz=float(1e9 / d) if d > 0 else 0.0))
        if n_radar and not raw_parts:
            raise DataError(f"none of the {n_radar} radar messages could be decoded ({self.skipped[0]})",
                            path=self.path)
        self.radar = self._radar_to_world(raw_parts, sensors)

        self._rig_from_lidar = np.eye(4)
        if lidar_topic:
            if lidar_frame is not None:
                self._rig_from_lidar = self._extrinsic(lidar_topic, lidar_frame)
            rate = 0.0
            if len(stamps_ns) > 1:
                d = float(np.median(np.diff(np.sort(stamps_ns))))
                rate = 1e9 / d if d > 0 else 0.0
            sensors.append(SensorInfo(lidar_frame or lidar_topic.strip("/").replace("/", "_"), "lidar",
                                      self._rig_from_lidar, rate_hz=rate))
        self.sensors = sensors
        if stamps_ns:
            order = np.argsort(np.asarray(stamps_ns), kind="stable")
            self._lidar_index = [self._lidar_index[i] for i in order]
            self.times = np.asarray(stamps_ns, dtype=np.float64)[order] / 1e9
        else:
            t = self.radar.t
            if len(t) and t[-1] - t[0] > MAX_SPAN_S:
                raise DataError(f"radar stamps span {t[-1] - t[0]:.6g} s ({t[0]:.6f} to {t[-1]:.6f} s) and there is no "
                                f"LiDAR topic to take frame times from: a header stamp is wrong", path=self.path)
            self.times = np.arange(t[0], t[-1] + 1e-9, 0.1) if len(t) else np.zeros(0)
        self._labels = self._read_labels()

    def _resolve(self, f: str) -> Path:
        p = Path(f)
        return p if p.is_absolute() else self._base / p

    def _ego_poses(self, ego: dict[str, Any], odo: list[tuple[int, np.ndarray]]) -> None:
        source = ego.get("source", "tf")
        if source == "odometry":
            if not odo:
                raise DataError(f"odometry topic {ego.get('odometry_topic')} has no messages", path=self.path)
            order = np.argsort([t for t, _ in odo], kind="stable")
            self.pose_times = np.asarray([odo[i][0] for i in order], np.float64) / 1e9
            self.pose_matrices = np.stack([odo[i][1] for i in order])
        elif source == "tf":
            frames = self._tf.frames()
            base = ego.get("base_frame") or next((b for b in _BASE_CANDIDATES if b in frames), None)
            worlds = [ego["world_frame"]] if ego.get("world_frame") else [w for w in _WORLD_CANDIDATES if w in frames]
            path = None
            for w in worlds:
                if base is not None:
                    path = self._tf.path(w, base)
                    if path is not None:
                        break
            if path is None:
                raise DataError(f"/tf has no chain from {worlds or list(_WORLD_CANDIDATES)} to "
                                f"{base or list(_BASE_CANDIDATES)} (frames in /tf: {sorted(frames) or 'none'}); set "
                                "[ego] world_frame / base_frame, or source = 'odometry' / 'none'", path=self.path)
            self.world_frame, self.base_frame = w, base
            self.pose_times, self.pose_matrices = self._tf.series(path)
            return
        elif source == "none":
            self.pose_times, self.pose_matrices = np.zeros(1), np.eye(4)[None]
        else:
            raise DataError(f"{self._where}: [ego] source must be 'tf', 'odometry' or 'none', got {source!r}")
        self.world_frame = ego.get("world_frame", "odom")
        self.base_frame = ego.get("base_frame", "base_link")

    def _extrinsic(self, topic: str, frame_id: str) -> np.ndarray:
        frame_id = frame_id.lstrip("/")
        if frame_id in ("", self.base_frame):
            return np.eye(4)
        if self._yaml is not None:
            for key in (frame_id, topic, topic.lstrip("/")):
                if key in self._yaml:
                    return self._yaml[key]
            raise DataError(f"extrinsics YAML has no entry for frame {frame_id!r} or topic {topic}",
                            path=self._resolve(self.mapping["extrinsics"]["file"]))
        path = self._tf.path(self.base_frame, frame_id, static_only=True)
        if path is None:
            raise DataError(f"topic {topic}: no /tf_static chain {self.base_frame} -> {frame_id} (sensor extrinsic); "
                            "give an [extrinsics] YAML file", path=self.path)
        return self._tf.series(path)[1][0]

    def _radar_to_world(self, parts: list[tuple[int, int, dict[str, np.ndarray]]],
                        sensors: list[SensorInfo]) -> RadarPoints:
        if not parts:
            return RadarPoints.empty()
        counts = np.asarray([len(c["doppler"]) for _, _, c in parts])
        msg_t = np.asarray([t for _, t, _ in parts], np.float64) / 1e9
        msg_s = np.asarray([s for s, _, _ in parts])
        rig = np.stack([s.rig_from_sensor for s in sensors])[msg_s]
        W = self.pose_at(msg_t) @ rig  # world_from_sensor per message
        dt = 1e-3
        v = ((self.pose_at(msg_t + dt) @ rig)[:, :3, 3] - (self.pose_at(msg_t - dt) @ rig)[:, :3, 3]) / (2 * dt)
        rep = np.repeat(np.arange(len(parts)), counts)
        xyz_s = np.concatenate([c["xyz"] for _, _, c in parts])
        xyz_w = geometry.apply(W[rep], xyz_s)
        dop = np.concatenate([c["doppler"] for _, _, c in parts])
        rng = np.linalg.norm(xyz_s, axis=1)
        u_s = xyz_s / np.where(rng > 0, rng, 1.0)[:, None]
        u_w = np.einsum("nij,nj->ni", W[rep, :3, :3], u_s)
        comp_est = dop + np.einsum("ni,ni->n", u_w, v[rep])
        comp = np.concatenate([c["comp"] if "comp" in c else comp_est[a:b] for (_, _, c), a, b in
                               zip(parts, np.r_[0, np.cumsum(counts)[:-1]], np.cumsum(counts))])
        pts = RadarPoints(xyz=xyz_w, doppler=dop, doppler_comp=comp,
                          rcs=np.concatenate([c["rcs"] for _, _, c in parts]),
                          azimuth=np.concatenate([c["azimuth"] for _, _, c in parts]),
                          elevation=np.concatenate([c["elevation"] for _, _, c in parts]),
                          t=msg_t[rep], sensor=msg_s[rep])
        order = np.argsort(pts.t, kind="stable")
        return pts.select(order)

    def _read_labels(self) -> list[Boxes | None]:
        lab = self.mapping.get("labels", {})
        if "file" in lab:
            p = self._resolve(lab["file"])
        else:
            p = labels_json.sidecar_path(self.path)
            if not p.exists():
                return [None] * len(self.times)
        try:
            with np.errstate(all="raise"):  # a number that does not fit its column is an error, not a warning
                frame_id, tol, entries = labels_json.read(p)
        except DataError:
            raise
        except (TypeError, ValueError, AttributeError, FloatingPointError, OverflowError) as e:
            raise DataError(f"label sidecar is malformed ({type(e).__name__}: {e})", path=p) from None
        if not (isinstance(tol, float) and np.isfinite(tol) and tol >= 0):
            raise DataError(f"time_tolerance_s must be a finite number >= 0, got {tol!r}", path=p)
        for k, (t, b) in enumerate(entries):
            if not np.isfinite(t):
                raise DataError(f"a labelled frame has time {t!r}", path=p)
            bad = [f for f in ("center", "size", "yaw", "velocity") if not np.isfinite(getattr(b, f)).all()]
            if bad or (b.size <= 0).any() or (np.abs(b.center) > BOUNDS["x"][1]).any():
                why = "non-finite " + ", ".join(bad) if bad else "a size <= 0 or a centre beyond 10 km"
                raise DataError(f"the labelled frame at t={t} has a box with {why}", path=p)
        out: list[Boxes | None] = [None] * len(self.times)
        if not len(self.times):
            return out
        unmatched = 0
        for t, b in entries:
            i = int(np.clip(np.searchsorted(self.times, t), 1, len(self.times) - 1)) if len(self.times) > 1 else 0
            if len(self.times) > 1 and abs(self.times[i - 1] - t) <= abs(self.times[i] - t):
                i -= 1
            if abs(self.times[i] - t) > tol:
                unmatched += 1
                continue
            if frame_id.lstrip("/") not in (self.base_frame, ""):
                if frame_id.lstrip("/") != self.world_frame:
                    raise DataError(f"labels are in frame {frame_id!r}, which is neither the base frame "
                                    f"{self.base_frame!r} nor the world frame {self.world_frame!r}", path=p)
                W = self.pose_at(self.times[i])
                c64 = geometry.apply(geometry.se3_inv(W), b.center.astype(np.float64))
                b = b.transformed(geometry.se3_inv(W))
                b.center = c64.astype(np.float32)
            out[i] = b
        if unmatched:
            warnings.warn(f"{p}: {unmatched} labelled frame(s) have no LiDAR frame within {tol} s; ignored",
                          SkippedSweepWarning, stacklevel=2)
        return out

    # ---- Sequence API -----------------------------------------------------------------------------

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
        try:
            try:
                msg = self._reader.deserialize(got[1], got[0].msgtype)
            except Exception as e:
                raise DataError(f"{where}: cannot decode ({type(e).__name__}: {e})") from None
            if getattr(msg, "fields", None) is None:
                raise DataError(f"{where}: not a PointCloud2")
            cols = to_columns(msg, where=where)
            if not {"x", "y", "z"} <= set(cols) or any(cols[k].ndim != 1 for k in "xyz"):
                raise DataError(f"{where}: LiDAR cloud needs x, y, z fields of count 1 (has {', '.join(cols)})")
        except DataError as e:
            self._skip(f"LiDAR frame {i}", e)
            return LidarSweep.empty(t)
        with np.errstate(invalid="ignore"):  # signalling NaNs in the message: dropped below
            x, y, z = (cols[k].astype(np.float64) for k in "xyz")
            n = len(x)
            inten = next((cols[k] for k in _LIDAR_INTENSITY if k in cols and cols[k].ndim == 1), np.zeros(n))
            inten = inten.astype(np.float64)
        ring = next((cols[k] for k in _LIDAR_RING if k in cols and cols[k].ndim == 1), np.full(n, -1))
        ring = np.where((ring >= 0) & (ring <= 32767), ring, -1).astype(np.int16)  # NaN / out of range: unknown
        finite = np.isfinite(x) & np.isfinite(y) & np.isfinite(z) & np.isfinite(inten)
        ok = finite & _in_bounds("x", x) & _in_bounds("y", y) & _in_bounds("z", z) & _in_bounds("intensity", inten)
        if not ok.all():
            n_range, n_nan = int((finite & ~ok).sum()), int((~finite).sum())
            if n_range or (n_nan and bool(msg.is_dense)):
                self._skip(f"points of LiDAR frame {i}", DataError(
                    f"{where}: dropped {n_nan} point(s) with NaN / inf and {n_range} with values out of range of {n}"))
            x, y, z, inten, ring = x[ok], y[ok], z[ok], inten[ok], ring[ok]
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
                self._reader = _open_reader(self.path)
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


def write(seq: Sequence, path: str | Path, storage: str = "mcap", **kw: Any) -> Path:
    """Write a Sequence as a ROS bag (see :mod:`core.sources.rosbag_writer`)."""
    from core.sources.rosbag_writer import write as _write

    return _write(seq, path, storage, **kw)
