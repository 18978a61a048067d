"""The JSON label sidecar of a ROS bag (our own schema, ``radarviz-bag-labels/1``).

A bag has no standard place for 3-D box labels, so they travel beside it as ``<bag>.labels.json``::

    {
      "schema": "radarviz-bag-labels/1",
      "frame_id": "base_link",        # boxes are in this frame: the rig (base) frame at each frame's
                                      # time, or the world frame named in the mapping (e.g. "odom")
      "time_tolerance_s": 0.02,       # a label frame attaches to the LiDAR frame nearest in time, if this close
      "frames": [
        {"t": 1700000000.05,          # seconds, the same clock as the bag's header stamps
         "boxes": [
           {"center": [x, y, z], "size": [length, width, height], "yaw": 0.1,   # m, m, rad CCW from +x
            "label": "vehicle",                                                 # vehicle | pedestrian | cyclist
            "track_id": 3, "velocity": [vx, vy],                                # optional: -1, [0, 0]
            "num_lidar_pts": 120, "num_radar_pts": 4}                           # optional: -1
         ]}
      ]
    }

A frame listed with ``"boxes": []`` is labelled and empty; a LiDAR frame with no entry is unlabelled
(``frame.boxes is None``).
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np

from core.errors import DataError
from core.fsio import atomic_write
from core.sources.labelfiles import BAG_LABELS_ID, check_format_id
from core.types import CLASS_NAMES, Boxes

__all__ = ["SCHEMA", "read", "write", "sidecar_path"]

SCHEMA = BAG_LABELS_ID
_BOX_KEYS = {"center", "size", "yaw", "label", "track_id", "velocity", "num_lidar_pts", "num_radar_pts"}


def sidecar_path(bag: str | Path) -> Path:
    """``drive.bag`` -> ``drive.labels.json``; a ROS 2 bag folder ``drive/`` -> ``drive.labels.json`` beside it."""
    bag = Path(bag)
    if bag.suffix in (".bag", ".mcap", ".db3"):
        return bag.with_suffix(".labels.json")
    return bag.with_name(bag.name + ".labels.json")


def read(path: str | Path) -> tuple[str, float, list[tuple[float, Boxes]]]:
    """-> (frame_id, time tolerance s, [(t, Boxes)]) sorted by t. DataError naming the file and entry."""
    path = Path(path)
    try:
        doc = json.loads(path.read_text())
    except FileNotFoundError:
        raise DataError("label sidecar not found", path=path) from None
    except OSError as e:  # a folder, no permission, an I/O error
        raise DataError(f"cannot read label sidecar: {e.strerror or e}", path=path) from None
    except (json.JSONDecodeError, UnicodeDecodeError) as e:
        raise DataError(f"label sidecar is not valid JSON: {e}", path=path) from None
    if not isinstance(doc, dict) or not check_format_id(doc.get("schema"), SCHEMA, path):
        raise DataError(f"label sidecar must be a JSON object with \"schema\": \"{SCHEMA}\"", path=path)
    frame_id = doc.get("frame_id", "base_link")
    tol = doc.get("time_tolerance_s", 0.02)
    if isinstance(tol, bool) or not isinstance(tol, (int, float)) or not 0 <= tol < 10:
        raise DataError(f"time_tolerance_s must be a number of seconds in [0, 10), got {tol!r}", path=path)
    tol = float(tol)
    if not isinstance(frame_id, str):
        raise DataError(f"frame_id must be a string, got {frame_id!r}", path=path)
    frames = doc.get("frames")
    if not isinstance(frames, list):
        raise DataError("label sidecar needs a \"frames\" list", path=path)
    out = []
    for i, fr in enumerate(frames):
        try:
            t = float(fr["t"])
            boxes = fr.get("boxes", [])
            for j, b in enumerate(boxes):
                extra = set(b) - _BOX_KEYS
                if extra:
                    raise DataError(f"frames[{i}].boxes[{j}] has unknown keys {sorted(extra)}", path=path)
                if b["label"] not in CLASS_NAMES:
                    raise DataError(f"frames[{i}].boxes[{j}].label {b['label']!r} is not one of {list(CLASS_NAMES)}",
                                    path=path)
            n = len(boxes)
            bx = Boxes(center=np.array([b["center"] for b in boxes], dtype=np.float64).reshape(n, 3),
                       size=np.array([b["size"] for b in boxes], dtype=np.float64).reshape(n, 3),
                       yaw=np.array([b["yaw"] for b in boxes], dtype=np.float64),
                       label=np.array([CLASS_NAMES.index(b["label"]) for b in boxes]),
                       track_id=np.array([b.get("track_id", -1) for b in boxes]),
                       velocity=np.array([b.get("velocity", [0.0, 0.0]) for b in boxes], dtype=np.float64).reshape(n, 2),
                       num_lidar_pts=np.array([b.get("num_lidar_pts", -1) for b in boxes]),
                       num_radar_pts=np.array([b.get("num_radar_pts", -1) for b in boxes]))
        except DataError:
            raise
        except (KeyError, TypeError, ValueError, AttributeError, OverflowError) as e:
            raise DataError(f"frames[{i}] is malformed ({type(e).__name__}: {e})", path=path) from None
        if not np.isfinite(t):
            raise DataError(f"frames[{i}].t is not finite ({t})", path=path)
        for name in ("center", "size", "yaw", "velocity"):
            bad = ~np.isfinite(getattr(bx, name)).reshape(len(bx), -1).all(axis=1)
            if bad.any():
                raise DataError(f"frames[{i}].boxes[{int(np.flatnonzero(bad)[0])}].{name} is not finite", path=path)
        if len(bx) and not np.all(bx.size > 0):
            j = int(np.flatnonzero(~(bx.size > 0).all(axis=1))[0])
            raise DataError(f"frames[{i}].boxes[{j}].size must be positive", path=path)
        out.append((t, bx))
    out.sort(key=lambda x: x[0])
    return str(frame_id), tol, out


def write(path: str | Path, frames: list[tuple[float, Boxes]], *, frame_id: str = "base_link",
          time_tolerance_s: float = 0.02) -> None:
    """Write boxes per frame time (s) in ``frame_id`` (atomic replace; a non-finite number is a DataError)."""
    doc: dict[str, Any] = {"schema": SCHEMA, "frame_id": frame_id, "time_tolerance_s": time_tolerance_s, "frames": []}
    for t, b in frames:
        doc["frames"].append({"t": float(t), "boxes": [
            {"center": [float(v) for v in b.center[j]], "size": [float(v) for v in b.size[j]],
             "yaw": float(b.yaw[j]), "label": CLASS_NAMES[int(b.label[j])], "track_id": int(b.track_id[j]),
             "velocity": [float(v) for v in b.velocity[j]], "num_lidar_pts": int(b.num_lidar_pts[j]),
             "num_radar_pts": int(b.num_radar_pts[j])} for j in range(len(b))]})
    try:
        text = json.dumps(doc, indent=1, allow_nan=False)
    except ValueError as e:
        raise DataError(f"refusing to write a non-finite number ({e})", path=path) from None
    atomic_write(path, text)
