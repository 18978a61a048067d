"""KITTI object labels (``label_2/NNNNNN.txt``) of rig-frame boxes, written and read back.

One line per box, the 15 fields of the KITTI object format::

    type truncated occluded alpha  bbox(left top right bottom)  h w l  x y z  rotation_y

Radar and LiDAR sessions have no camera, so the conventions are radarviz's own (README, "KITTI export"):

* the camera frame is a virtual camera at the rig origin looking along the rig's +x:
  ``x_cam = -y_rig, y_cam = -z_rig, z_cam = x_rig`` (x right, y down, z forward, KITTI's rectified
  camera); ``calib/NNNNNN.txt`` writes that mapping as ``Tr_velo_to_cam`` with ``R0_rect`` = I and
  ``P0``-``P3`` = [I | 0], so KITTI loaders that go from camera to "velodyne" recover the rig frame;
* ``x y z`` is the box's bottom centre in that frame (KITTI's convention), ``h w l`` its height, width
  and length (m); ``rotation_y = -yaw - pi/2`` wrapped to [-pi, pi) (yaw 0 = along rig +x);
  ``alpha = rotation_y - atan2(x, z)``, wrapped;
* ``bbox`` is ``-1 -1 -1 -1`` (no image), ``truncated`` 0 and ``occluded`` 0 (not estimated);
* types ``Car`` (vehicle), ``Pedestrian``, ``Cyclist``; a label marked ignore is written ``DontCare``
  with its 3-D box kept (KITTI's evaluation skips DontCare regions), so it reads back as ignored;
* numbers with 2 decimals (KITTI's own precision: 1 cm, 0.01 rad);
* every label is written, all around the rig (boxes behind it have z < 0).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from core.errors import DataError
from core.types import Boxes

__all__ = ["KITTI_TYPES", "RIG_TO_CAM", "kitti_lines", "read_kitti_labels", "calib_text"]

KITTI_TYPES = ("Car", "Pedestrian", "Cyclist")  # by class id
DONT_CARE = "DontCare"
RIG_TO_CAM = np.array([[0.0, -1.0, 0.0], [0.0, 0.0, -1.0], [1.0, 0.0, 0.0]])  # cam = RIG_TO_CAM @ rig


def _wrap(a: np.ndarray) -> np.ndarray:
    return (np.asarray(a, np.float64) + np.pi) % (2 * np.pi) - np.pi


def kitti_lines(boxes: Boxes) -> str:
    """The label_2 text of one frame's rig-frame boxes (one line each, in row order; "" when empty)."""
    if len(boxes) == 0:
        return ""
    c = np.asarray(boxes.center, np.float64)
    size = np.asarray(boxes.size, np.float64)
    bottom = c.copy()
    bottom[:, 2] -= size[:, 2] / 2
    cam = bottom @ RIG_TO_CAM.T  # (N, 3)
    ry = _wrap(-np.asarray(boxes.yaw, np.float64) - np.pi / 2)
    alpha = _wrap(ry - np.arctan2(cam[:, 0], cam[:, 2]))
    lines = []
    for j in range(len(boxes)):
        lab = int(boxes.label[j])
        if not 0 <= lab < len(KITTI_TYPES):
            raise DataError(f"label row {j}: class id {lab} has no KITTI type")
        kind = DONT_CARE if bool(boxes.ignore[j]) else KITTI_TYPES[lab]
        h, w, length = size[j, 2], size[j, 1], size[j, 0]
        lines.append(f"{kind} 0.00 0 {alpha[j]:.2f} -1 -1 -1 -1 {h:.2f} {w:.2f} {length:.2f} "
                     f"{cam[j, 0]:.2f} {cam[j, 1]:.2f} {cam[j, 2]:.2f} {ry[j]:.2f}")
    return "\n".join(lines) + "\n"


def calib_text() -> str:
    """``calib/NNNNNN.txt``: P0-P3 = [I | 0], R0_rect = I, Tr_velo_to_cam = the rig-to-camera mapping."""
    p = " ".join(f"{v:.1f}" for v in np.hstack([np.eye(3), np.zeros((3, 1))]).ravel())
    tr = " ".join(f"{v:.1f}" for v in np.hstack([RIG_TO_CAM, np.zeros((3, 1))]).ravel())
    r0 = " ".join(f"{v:.1f}" for v in np.eye(3).ravel())
    return "".join(f"P{k}: {p}\n" for k in range(4)) + f"R0_rect: {r0}\nTr_velo_to_cam: {tr}\nTr_imu_to_velo: {tr}\n"


def read_kitti_labels(path: str | Path, class_of: dict[str, int] | None = None) -> tuple[Boxes, list[str]]:
    """(rig-frame Boxes, types) of one label_2 file written by :func:`kitti_lines` (or any KITTI file
    whose boxes use these conventions). ``DontCare`` lines come back with ``ignore`` set; their class is
    vehicle unless ``class_of`` maps the type. DataError naming the file and line on bad input."""
    path = Path(path)
    try:
        text = path.read_text()
    except (OSError, UnicodeDecodeError) as e:
        raise DataError(f"cannot read: {e}", path=path) from None
    class_of = {t: k for k, t in enumerate(KITTI_TYPES)} | (class_of or {})
    rows, types = [], []
    for n, line in enumerate(text.splitlines(), 1):
        f = line.split()
        if not f:
            continue
        if len(f) not in (15, 16):
            raise DataError(f"line {n}: {len(f)} fields (KITTI has 15, 16 with a score)", path=path)
        try:
            v = np.array([float(x) for x in f[1:]], np.float64)
        except ValueError:
            raise DataError(f"line {n}: a field is not a number", path=path) from None
        if not np.all(np.isfinite(v)):
            raise DataError(f"line {n}: a non-finite number", path=path)
        if f[0] != DONT_CARE and f[0] not in class_of:
            raise DataError(f"line {n}: unknown type {f[0]!r} (known: {', '.join(class_of)})", path=path)
        rows.append(v)
        types.append(f[0])
    if not rows:
        return Boxes.empty(), []
    a = np.stack(rows)  # (N, 14 or 15): truncated occluded alpha bbox(4) h w l x y z ry [score]
    h, w, length = a[:, 7], a[:, 8], a[:, 9]
    rig = a[:, 10:13] @ RIG_TO_CAM  # RIG_TO_CAM is orthonormal: rig = R^T cam
    rig[:, 2] += h / 2  # bottom centre -> centre
    yaw = _wrap(-a[:, 13] - np.pi / 2)
    ignore = np.array([t == DONT_CARE for t in types])
    label = np.array([class_of.get(t, 0) for t in types], np.int8)
    score = a[:, 14] if a.shape[1] == 15 else None
    return Boxes(center=rig, size=np.stack([length, w, h], 1), yaw=yaw, label=label, score=score,
                 ignore=ignore), types
