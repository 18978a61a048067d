"""Transforms of a bag: the /tf and /tf_static tree, and sensor extrinsics from a YAML file.

Matrices are 4x4 ``parent_from_child``; times are seconds. What tf2 would ignore is left out and reported.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any, Callable, Mapping

import numpy as np

from core import geometry
from core.errors import DataError
from core.sources.poses import PoseTrack
from core.sources.ros import messages as ros_msgs

__all__ = ["TfTree", "yaml_extrinsics", "ego_poses", "sensor_extrinsic"]

_BASE_CANDIDATES = ("base_link", "base_footprint", "ego_vehicle", "ego", "vehicle")
_WORLD_CANDIDATES = ("map", "world", "odom")


class TfTree:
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
        while (step := prev[f]) is not None:
            g, e = step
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


def yaml_extrinsics(path: Path) -> dict[str, np.ndarray]:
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


def ego_poses(tf: TfTree, ego: Mapping[str, Any], odo: list[tuple[int, np.ndarray]], *, where: str,
              path: Path) -> tuple[np.ndarray, np.ndarray, str, str]:
    """The ego track as the mapping's [ego] section says -> (times s (K,), world_from_rig (K,4,4), world frame,
    base frame). ``odo`` holds (stamp ns, world_from_rig) of the odometry topic."""
    source = ego.get("source", "tf")
    if source == "odometry":
        if not odo:
            raise DataError(f"odometry topic {ego.get('odometry_topic')} has no messages", path=path)
        order = np.argsort([t for t, _ in odo], kind="stable")
        times = np.asarray([odo[i][0] for i in order], np.float64) / 1e9
        matrices = np.stack([odo[i][1] for i in order])
    elif source == "tf":
        frames = tf.frames()
        base = ego.get("base_frame") or next((b for b in _BASE_CANDIDATES if b in frames), None)
        worlds = [ego["world_frame"]] if ego.get("world_frame") else [w for w in _WORLD_CANDIDATES if w in frames]
        chain = None
        for w in worlds:
            if base is not None:
                chain = tf.path(w, base)
                if chain is not None:
                    break
        if chain is None or base is None:
            raise DataError(f"/tf has no chain from {worlds or list(_WORLD_CANDIDATES)} to "
                            f"{base or list(_BASE_CANDIDATES)} (frames in /tf: {sorted(frames) or 'none'}); set "
                            "[ego] world_frame / base_frame, or source = 'odometry' / 'none'", path=path)
        times, matrices = tf.series(chain)
        return times, matrices, w, base
    elif source == "none":
        times, matrices = np.zeros(1), np.eye(4)[None]
    else:
        raise DataError(f"{where}: [ego] source must be 'tf', 'odometry' or 'none', got {source!r}")
    return times, matrices, ego.get("world_frame", "odom"), ego.get("base_frame", "base_link")


def sensor_extrinsic(tf: TfTree, yaml: Mapping[str, np.ndarray] | None, topic: str, frame_id: str, base_frame: str, *,
                     path: Path, yaml_path: Path | None, static: bool) -> tuple[np.ndarray, str | None]:
    """rig_from_sensor of one topic -> (4x4, a notice when it was assumed rather than read).

    An empty frame id (the driver names none): the YAML entry keyed by the topic, else identity with a
    notice. A frame id: the YAML entry for it (or the topic), else the /tf_static chain from the base
    frame; a static recording (``static``: no ego motion) with no /tf_static at all gets identity with
    a notice, anything else without a chain is a DataError."""
    frame_id = frame_id.lstrip("/")
    if frame_id == "":
        for key in (topic, topic.lstrip("/")):
            if yaml is not None and key in yaml:
                return yaml[key], None
        return np.eye(4), (f"topic {topic}: empty header.frame_id and no extrinsic keyed by the topic: the sensor "
                           "is taken to sit at the rig origin (identity); give one in an [extrinsics] YAML file as "
                           f"\"{topic}\": {{translation: [x, y, z], rpy_deg: [r, p, y]}}")
    if frame_id == base_frame:
        return np.eye(4), None
    if yaml is not None:
        for key in (frame_id, topic, topic.lstrip("/")):
            if key in yaml:
                return yaml[key], None
        raise DataError(f"extrinsics YAML has no entry for frame {frame_id!r} or topic {topic}", path=yaml_path)
    chain = tf.path(base_frame, frame_id, static_only=True)
    if chain is None and not tf.static and static:  # a static sensor recorded alone: its frame is the rig frame
        return np.eye(4), (f"topic {topic}: no /tf_static in the bag for frame {frame_id!r}: the sensor is taken to "
                           "sit at the rig origin (identity); give its extrinsic in an [extrinsics] YAML file keyed "
                           "by the frame id or the topic")
    if chain is None:
        raise DataError(f"topic {topic}: no /tf_static chain {base_frame} -> {frame_id} (sensor extrinsic); "
                        "give an [extrinsics] YAML file", path=path)
    return tf.series(chain)[1][0], None
