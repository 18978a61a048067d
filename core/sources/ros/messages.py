"""ROS message plumbing for :mod:`core.sources.rosbag`: typestores and message builders.

rosbags ships no radar_msgs and its ROS 1 (Noetic) store has no tf2_msgs; both are registered here
from their ``.msg`` text. Type names are ROS 2 style (``sensor_msgs/msg/PointCloud2``) for both bag
generations, as rosbags' AnyReader reports them. ROS quaternions are **x, y, z, w**; core uses w, x, y, z.
"""

from __future__ import annotations

from functools import lru_cache
from typing import Any

import numpy as np

from core import geometry

__all__ = ["typestore", "POINTCLOUD2", "RADARSCAN", "TFMESSAGE", "ODOMETRY", "header", "transform_stamped",
           "tf_to_matrix", "transform_problem", "stamp_to_ns", "ns_to_stamp", "MAX_ABS_TRANSLATION_M",
           "QUAT_NORM_TOL"]

POINTCLOUD2 = "sensor_msgs/msg/PointCloud2"
RADARSCAN = "radar_msgs/msg/RadarScan"
TFMESSAGE = "tf2_msgs/msg/TFMessage"
ODOMETRY = "nav_msgs/msg/Odometry"

MAX_ABS_TRANSLATION_M = 1e7  # beyond any map frame, well inside float32 after composition
QUAT_NORM_TOL = 0.01  # tf2's own check: it ignores a transform whose |‖q‖ - 1| exceeds this

_RADAR_RETURN = """float32 range
float32 azimuth
float32 elevation
float32 doppler_velocity
float32 amplitude
"""
_RADAR_SCAN = """std_msgs/Header header
radar_msgs/RadarReturn[] returns
"""
_TF_MESSAGE = "geometry_msgs/TransformStamped[] transforms\n"


@lru_cache(maxsize=2)
def typestore(ros1: bool = False) -> Any:
    """A rosbags Typestore (ROS 2 Humble, or ROS 1 Noetic) with radar_msgs (and tf2_msgs for ROS 1)."""
    from rosbags.typesys import Stores, get_types_from_msg, get_typestore

    ts = get_typestore(Stores.ROS1_NOETIC if ros1 else Stores.ROS2_HUMBLE)
    add: dict = {}
    if RADARSCAN not in ts.types:
        add.update(get_types_from_msg(_RADAR_RETURN, "radar_msgs/msg/RadarReturn"))
        add.update(get_types_from_msg(_RADAR_SCAN, RADARSCAN))
    if TFMESSAGE not in ts.types:
        add.update(get_types_from_msg(_TF_MESSAGE, TFMESSAGE))
    if add:
        ts.register(add)
    return ts


def ns_to_stamp(ts: Any, ns: int) -> Any:
    Time = ts.types["builtin_interfaces/msg/Time"]
    return Time(sec=int(ns // 1_000_000_000), nanosec=int(ns % 1_000_000_000))


def stamp_to_ns(stamp: Any) -> int:
    return int(stamp.sec) * 1_000_000_000 + int(stamp.nanosec)


def header(ts: Any, ns: int, frame_id: str, ros1: bool) -> Any:
    Header = ts.types["std_msgs/msg/Header"]
    if ros1:
        return Header(seq=0, stamp=ns_to_stamp(ts, ns), frame_id=frame_id)
    return Header(stamp=ns_to_stamp(ts, ns), frame_id=frame_id)


def transform_stamped(ts: Any, ns: int, parent: str, child: str, T: np.ndarray, ros1: bool) -> Any:
    """geometry_msgs/TransformStamped for parent_from_child = T (4x4)."""
    q = geometry.rot_to_quat(np.asarray(T)[:3, :3])  # w x y z
    Vec = ts.types["geometry_msgs/msg/Vector3"]
    Quat = ts.types["geometry_msgs/msg/Quaternion"]
    Tr = ts.types["geometry_msgs/msg/Transform"]
    TS = ts.types["geometry_msgs/msg/TransformStamped"]
    t = np.asarray(T)[:3, 3]
    return TS(header=header(ts, ns, parent, ros1), child_frame_id=child,
              transform=Tr(translation=Vec(x=float(t[0]), y=float(t[1]), z=float(t[2])),
                           rotation=Quat(x=float(q[1]), y=float(q[2]), z=float(q[3]), w=float(q[0]))))


def transform_problem(translation: Any, rotation: Any) -> str | None:
    """Why tf2 would ignore this transform (None: usable): NaN / inf (tf2's TF_NAN_INPUT), a quaternion
    whose norm is not 1 within :data:`QUAT_NORM_TOL` (TF_DENORMALIZED_QUATERNION), or, beyond tf2, a
    translation farther than :data:`MAX_ABS_TRANSLATION_M`."""
    t = np.array([translation.x, translation.y, translation.z], dtype=np.float64)
    q = np.array([rotation.w, rotation.x, rotation.y, rotation.z], dtype=np.float64)
    if not (np.isfinite(t).all() and np.isfinite(q).all()):
        return f"NaN or inf in the transform (translation {t.tolist()}, quaternion wxyz {q.tolist()})"
    with np.errstate(over="ignore"):  # a norm of 1e300s is inf: not normalised
        norm = float(np.linalg.norm(q))
    if abs(norm - 1.0) > QUAT_NORM_TOL:
        return f"quaternion wxyz {q.tolist()} is not normalised (norm {norm:.6g})"
    if np.abs(t).max() > MAX_ABS_TRANSLATION_M:
        return f"translation {t.tolist()} is out of range (> {MAX_ABS_TRANSLATION_M:g} m)"
    return None


def tf_to_matrix(translation: Any, rotation: Any) -> np.ndarray:
    """geometry_msgs Vector3 + Quaternion (x, y, z, w) -> 4x4 (the quaternion normalised).

    Callers check the values with :func:`transform_problem` first; a zero or non-finite quaternion
    here is a programming error."""
    q = np.array([rotation.w, rotation.x, rotation.y, rotation.z], dtype=np.float64)
    if not np.all(np.isfinite(q)) or np.linalg.norm(q) < 1e-9:
        raise ValueError(f"unusable quaternion {q.tolist()} (check transform_problem first)")
    return geometry.se3(geometry.quat_to_rot(q), [translation.x, translation.y, translation.z])
