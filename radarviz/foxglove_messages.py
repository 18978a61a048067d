"""One pipeline result as Foxglove messages (the published ``foxglove.*`` protobuf schemas).

:func:`frame_messages` turns a :class:`radarviz.pipeline.FrameResult` into ``(topic, message)`` pairs; it
computes nothing the pipeline has not (detections, labels, predictions, p_occ, the free-space target and
both radial distance maps are read off the result) and only converts units and layouts:

==========================  ===========================  ===================================================
topic                       schema                       content (frame ``rig`` unless said)
==========================  ===========================  ===================================================
``/tf``                     ``foxglove.FrameTransform``  ``world`` -> ``rig``: the ego pose ``world_from_rig``
``/tf_sensors``             ``foxglove.FrameTransforms`` ``rig`` -> each sensor (its ``rig_from_sensor``)
``/radar/points``           ``foxglove.PointCloud``      the accumulated detections the network saw (after the
                                                         RCS cut): x y z, rcs (dBsm), doppler (measured radial
                                                         velocity, m/s), doppler_comp (ego-motion compensated),
                                                         age (s), azimuth / elevation (rad, sensor frame),
                                                         sensor (index), and every other per-detection column
``/lidar/points``           ``foxglove.PointCloud``      x y z, intensity, ring, ground (1: the ground mask)
``/labels``                 ``foxglove.SceneUpdate``     one cube entity per label (``label/...`` ids)
``/predictions``            ``foxglove.SceneUpdate``     one cube entity per predicted box (``pred/...`` ids)
``/rdm``                    ``foxglove.SceneUpdate``     the radial distance maps as closed lines: ``rdm/pred``
                                                         (p_occ at the threshold), ``rdm/target``
``/occupancy``              ``foxglove.Grid``            p_occ (float32 rounded to 1/256, the free-space head,
                                                         1/2 resolution; only frames the network ran on)
``/freespace_target``       ``foxglove.Grid``            the free-space target states (uint8: 0 free,
                                                         1 occupied, 2 unobserved, 3 partially observed)
==========================  ===========================  ===================================================

Cubes: pose = box centre and yaw about +z, size = (length, width, height), colour = the app's class
colour (``radarviz.colors.CLASS_COLORS``; labels fainter than predictions), metadata = class, track id,
score (and for labels the propagation result and detection counts). Every SceneUpdate first deletes all
entities of its topic older than the frame, so each frame shows exactly its own boxes.

Grids: BEV row r grows with -y, a Foxglove grid's rows grow with +y, so the rows are written flipped and
the grid's pose is its (-extent, -extent) corner in the rig frame.

Needs the optional extra ``radarviz[foxglove]`` (imported only by ``radarviz export-foxglove``).
"""

from __future__ import annotations

import dataclasses
from typing import Any, Iterator, Mapping

import numpy as np
from foxglove_schemas_protobuf.Color_pb2 import Color
from foxglove_schemas_protobuf.CubePrimitive_pb2 import CubePrimitive
from foxglove_schemas_protobuf.FrameTransform_pb2 import FrameTransform
from foxglove_schemas_protobuf.FrameTransforms_pb2 import FrameTransforms
from foxglove_schemas_protobuf.Grid_pb2 import Grid
from foxglove_schemas_protobuf.KeyValuePair_pb2 import KeyValuePair
from foxglove_schemas_protobuf.LinePrimitive_pb2 import LinePrimitive
from foxglove_schemas_protobuf.PackedElementField_pb2 import PackedElementField
from foxglove_schemas_protobuf.Point3_pb2 import Point3
from foxglove_schemas_protobuf.PointCloud_pb2 import PointCloud
from foxglove_schemas_protobuf.Pose_pb2 import Pose
from foxglove_schemas_protobuf.Quaternion_pb2 import Quaternion
from foxglove_schemas_protobuf.SceneEntity_pb2 import SceneEntity
from foxglove_schemas_protobuf.SceneEntityDeletion_pb2 import SceneEntityDeletion
from foxglove_schemas_protobuf.SceneUpdate_pb2 import SceneUpdate
from foxglove_schemas_protobuf.Vector2_pb2 import Vector2
from foxglove_schemas_protobuf.Vector3_pb2 import Vector3
from google.protobuf.timestamp_pb2 import Timestamp

from core import geometry
from core.types import CLASS_NAMES, Boxes, LidarSweep, RadarPoints
from radarviz import colors

__all__ = ["TOPICS", "P_OCC_STEP", "frame_messages", "packed_cloud", "radar_columns", "label_update",
           "prediction_update", "rdm_update", "bev_grid", "timestamp"]

TOPICS = ("/tf", "/tf_sensors", "/radar/points", "/lidar/points", "/labels", "/predictions", "/rdm", "/occupancy",
          "/freespace_target")
WORLD, RIG = "world", "rig"
LABEL_ALPHA, PRED_ALPHA = 0.35, 0.7  # labels fainter: a prediction on top of its label stays readable
RDM_Z_M = 0.05  # the RDM lines float just above the ground grid
# p_occ is written rounded to 1/256 (still a float32 probability, off by at most 0.002, finer than the app's
# 256-step colour map): the network's full mantissas do not compress, the rounded values do, 4x (the demo's
# file shrinks by a quarter; docs/foxglove.md)
P_OCC_STEP = 1.0 / 256.0

_REASON_NAMES = colors.REASON_NAMES  # by core.labels.Reason code

# numpy dtype -> PackedElementField.NumericType value (UINT8 1 ... FLOAT64 8)
_NUMERIC = {np.dtype(np.uint8): 1, np.dtype(np.int8): 2, np.dtype(np.uint16): 3, np.dtype(np.int16): 4,
            np.dtype(np.uint32): 5, np.dtype(np.int32): 6, np.dtype(np.float32): 7, np.dtype(np.float64): 8}


def timestamp(ns: int) -> Any:
    """A google.protobuf Timestamp of ``ns`` nanoseconds (non-negative)."""
    return Timestamp(seconds=int(ns) // 1_000_000_000, nanos=int(ns) % 1_000_000_000)


def _pose(xyz: Any = (0.0, 0.0, 0.0), wxyz: Any = (1.0, 0.0, 0.0, 0.0)) -> Any:
    w, x, y, z = (float(v) for v in wxyz)
    return Pose(position=Vector3(x=float(xyz[0]), y=float(xyz[1]), z=float(xyz[2])),
                orientation=Quaternion(x=x, y=y, z=z, w=w))


def _transform(ns: int, parent: str, child: str, T: np.ndarray) -> Any:
    """parent_from_child = T (4x4) as a FrameTransform."""
    T = np.asarray(T, np.float64)
    w, x, y, z = geometry.rot_to_quat(T[:3, :3])
    tr = T[:3, 3]
    return FrameTransform(timestamp=timestamp(ns), parent_frame_id=parent, child_frame_id=child,
                          translation=Vector3(x=float(tr[0]), y=float(tr[1]), z=float(tr[2])),
                          rotation=Quaternion(x=float(x), y=float(y), z=float(z), w=float(w)))


def _cast(a: np.ndarray) -> np.ndarray:
    """A column in a type PackedElementField has (int64 / bool / float16 narrowed or widened)."""
    a = np.asarray(a)
    if a.dtype in _NUMERIC:
        return a
    if a.dtype == np.bool_:
        return a.astype(np.uint8)
    if np.issubdtype(a.dtype, np.floating):
        return a.astype(np.float32)
    return a.astype(np.int32)


def packed_cloud(ns: int, frame_id: str, columns: list[tuple[str, np.ndarray]]) -> Any:
    """A PointCloud of N points from (name, (N,) array) columns, packed in that order (little-endian,
    no padding); the first three must be x, y, z."""
    cols = [(name, _cast(a)) for name, a in columns]
    dtype = np.dtype([(name, a.dtype.newbyteorder("<")) for name, a in cols])
    n = len(cols[0][1]) if cols else 0
    rec = np.empty(n, dtype)
    for name, a in cols:
        rec[name] = a
    fields = [PackedElementField(name=name, offset=int(dtype.fields[name][1]), type=_NUMERIC[a.dtype])
              for name, a in cols]
    return PointCloud(timestamp=timestamp(ns), frame_id=frame_id, pose=_pose(), point_stride=dtype.itemsize,
                      fields=fields, data=rec.tobytes())


def radar_columns(points: RadarPoints) -> list[tuple[str, np.ndarray]]:
    """x, y, z then every per-detection column of ``points`` (1-D, one value per detection; mappings of
    such columns, e.g. vendor extras, by their own names), rcs, doppler and age first; ``t`` is left out
    (age says the same relative to the frame)."""
    n = len(points)
    xyz = np.asarray(points.xyz, np.float32).reshape(n, 3)
    cols: list[tuple[str, np.ndarray]] = [("x", xyz[:, 0]), ("y", xyz[:, 1]), ("z", xyz[:, 2])]
    extra: list[tuple[str, np.ndarray]] = []
    for f in dataclasses.fields(points):
        v = getattr(points, f.name)
        if f.name in ("xyz", "t") or v is None:
            continue
        items = v.items() if isinstance(v, Mapping) else [(f.name, v)]
        for name, a in items:
            a = np.asarray(a)
            if a.shape == (n,) and (np.issubdtype(a.dtype, np.number) or a.dtype == np.bool_):
                extra.append((str(name), a))
    first = {"rcs": 0, "doppler": 1, "age": 2}
    extra.sort(key=lambda c: first.get(c[0], len(first)))  # stable: the rest keep their order
    return cols + extra


def _cube_entity(ns: int, eid: str, boxes: Boxes, k: int, alpha: float, meta: list[tuple[str, str]]) -> Any:
    c, s = np.asarray(boxes.center[k], np.float64), np.asarray(boxes.size[k], np.float64)
    half = 0.5 * float(boxes.yaw[k])
    rgb = colors.CLASS_COLORS[int(np.clip(boxes.label[k], 0, len(colors.CLASS_COLORS) - 1))] / 255.0
    cube = CubePrimitive(pose=_pose(c, (np.cos(half), 0.0, 0.0, np.sin(half))),
                         size=Vector3(x=float(s[0]), y=float(s[1]), z=float(s[2])),
                         color=Color(r=float(rgb[0]), g=float(rgb[1]), b=float(rgb[2]), a=alpha))
    return SceneEntity(timestamp=timestamp(ns), frame_id=RIG, id=eid, cubes=[cube],
                       metadata=[KeyValuePair(key=a, value=b) for a, b in meta])


def _class_name(label: int) -> str:
    return CLASS_NAMES[label] if 0 <= label < len(CLASS_NAMES) else f"class {label}"


def _replace_all(ns: int, entities: list[Any]) -> Any:
    """A SceneUpdate that deletes every entity of its topic older than ``ns``, then adds ``entities``."""
    return SceneUpdate(deletions=[SceneEntityDeletion(timestamp=timestamp(ns), type=1)], entities=entities)


def label_update(ns: int, labels: Boxes, prop: Any) -> Any:
    """The frame's labels (as the app shows them, rig frame at the frame time) as cube entities."""
    reason = None if prop is None else np.asarray(prop.reason)
    ids = np.asarray(labels.track_id)
    unique = len(np.unique(ids)) == len(ids)
    ents = []
    for k in range(len(labels)):
        lab = int(labels.label[k])
        meta = [("kind", "label"), ("class", _class_name(lab)), ("track_id", str(int(ids[k]))),
                ("score", f"{float(labels.score[k]):.4g}"),
                ("num_radar_pts", str(int(labels.num_radar_pts[k]))), ("num_lidar_pts", str(int(labels.num_lidar_pts[k]))),
                ("ignore", str(bool(labels.ignore[k])).lower())]
        if reason is not None and k < len(reason):
            code = int(reason[k])
            meta.append(("result", _REASON_NAMES[code] if 0 <= code < len(_REASON_NAMES) else str(code)))
        eid = f"label/{int(ids[k])}" if unique else f"label/{k}"
        ents.append(_cube_entity(ns, eid, labels, k, LABEL_ALPHA, meta))
    return _replace_all(ns, ents)


def prediction_update(ns: int, preds: Boxes | None) -> Any:
    """The predicted boxes passing the class thresholds as cube entities (none without a network)."""
    ents = []
    if preds is not None:
        for k in range(len(preds)):
            lab = int(preds.label[k])
            meta = [("kind", "prediction"), ("class", _class_name(lab)), ("track_id", str(int(preds.track_id[k]))),
                    ("score", f"{float(preds.score[k]):.4g}")]
            ents.append(_cube_entity(ns, f"pred/{k}", preds, k, PRED_ALPHA, meta))
    return _replace_all(ns, ents)


def _rdm_line(angles: np.ndarray, dist: np.ndarray, rgb: tuple[int, int, int]) -> Any:
    d = np.where(np.isfinite(dist), dist, 0.0).astype(np.float64)
    pts = [Point3(x=float(r * np.cos(a)), y=float(r * np.sin(a)), z=RDM_Z_M) for a, r in zip(angles, d)]
    return LinePrimitive(type=1, pose=_pose(), thickness=0.15, scale_invariant=False, points=pts,
                         color=Color(r=rgb[0] / 255.0, g=rgb[1] / 255.0, b=rgb[2] / 255.0, a=1.0))


def rdm_update(ns: int, angles: np.ndarray, rdm_pred: np.ndarray | None, rdm_target: np.ndarray,
               p_occ_threshold: float) -> Any:
    """The radial distance maps (metres along ``angles``, rad CCW from +x, rays from the rig origin)."""
    ents = [SceneEntity(timestamp=timestamp(ns), frame_id=RIG, id="rdm/target",
                        lines=[_rdm_line(angles, rdm_target, colors.RDM_TARGET)],
                        metadata=[KeyValuePair(key="kind", value="rdm target")])]
    if rdm_pred is not None:
        ents.append(SceneEntity(timestamp=timestamp(ns), frame_id=RIG, id="rdm/pred",
                                lines=[_rdm_line(angles, rdm_pred, colors.RDM_PRED)],
                                metadata=[KeyValuePair(key="kind", value="rdm predicted"),
                                          KeyValuePair(key="p_occ", value=f"{p_occ_threshold:g}")]))
    return _replace_all(ns, ents)


def bev_grid(ns: int, values: np.ndarray, extent_m: float, name: str) -> Any:
    """A (H, W) BEV raster (row 0 at +y, the app's layout) as a Grid in the rig frame, one field ``name``."""
    v = _cast(np.ascontiguousarray(np.asarray(values)[::-1]))  # rows now grow with +y
    h, w = v.shape
    res = 2.0 * float(extent_m) / w
    return Grid(timestamp=timestamp(ns), frame_id=RIG, pose=_pose((-extent_m, -extent_m, 0.0)),
                column_count=w, cell_size=Vector2(x=res, y=2.0 * float(extent_m) / h),
                row_stride=w * v.itemsize, cell_stride=v.itemsize,
                fields=[PackedElementField(name=name, offset=0, type=_NUMERIC[v.dtype])],
                data=v.astype(v.dtype.newbyteorder("<")).tobytes())


def frame_messages(r: Any, ns: int, sensors: list[Any], topics: tuple[str, ...] = TOPICS) -> Iterator[tuple[str, Any]]:
    """(topic, message) for one pipeline result ``r`` (radarviz.pipeline.FrameResult) stamped ``ns``
    (nanoseconds on the export's clock); ``sensors``: the sequence's SensorInfo list; only ``topics``."""
    grid = r.params.config.grid
    if "/tf" in topics:
        yield "/tf", _transform(ns, WORLD, RIG, r.frame.world_from_rig)
    if "/tf_sensors" in topics:
        yield "/tf_sensors", FrameTransforms(transforms=[_transform(ns, RIG, s.name, s.rig_from_sensor)
                                                         for s in sensors])
    if "/radar/points" in topics:
        yield "/radar/points", packed_cloud(ns, RIG, radar_columns(r.radar))
    if "/lidar/points" in topics:
        lid = r.frame.lidar if r.frame.lidar is not None else LidarSweep.empty()  # a radar-only recording: empty
        xyz = np.asarray(lid.xyz, np.float32).reshape(-1, 3)
        yield "/lidar/points", packed_cloud(ns, RIG, [("x", xyz[:, 0]), ("y", xyz[:, 1]), ("z", xyz[:, 2]),
                                                      ("intensity", np.asarray(lid.intensity, np.float32)),
                                                      ("ring", np.asarray(lid.ring, np.int16)),
                                                      ("ground", np.asarray(r.ground, np.uint8).reshape(-1))])
    if "/labels" in topics:
        yield "/labels", label_update(ns, r.labels, r.prop)
    if "/predictions" in topics:
        yield "/predictions", prediction_update(ns, r.preds)
    if "/rdm" in topics:
        yield "/rdm", rdm_update(ns, r.rdm_angles, r.rdm_pred, r.rdm_target, r.params.config.model.p_occ)
    if "/occupancy" in topics and r.net is not None:
        p_occ = np.round(np.asarray(r.net.p_occ, np.float32) / P_OCC_STEP) * P_OCC_STEP  # see P_OCC_STEP
        yield "/occupancy", bev_grid(ns, p_occ.astype(np.float32), grid.extent_m, "p_occ")
    if "/freespace_target" in topics:
        yield "/freespace_target", bev_grid(ns, np.asarray(r.target, np.uint8), grid.extent_m, "state")
