"""Small drawing helpers shared by layers: box edges as line segments, ground images, polylines."""

from __future__ import annotations

import numpy as np

from core import geometry
from core.types import Boxes

# edges of a box between its 8 corners (0-3 bottom ccw, 4-7 top), plus a heading tick
_EDGES = np.array([(0, 1), (1, 2), (2, 3), (3, 0), (4, 5), (5, 6), (6, 7), (7, 4), (0, 4), (1, 5), (2, 6), (3, 7),
                   (8, 9)])
TOPDOWN_WXYZ = (0.0, 1.0, 0.0, 0.0)  # image rows grow with -y, columns with +x, facing up


def box_segments(boxes: Boxes, colors: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Edges of every box: points (13M,2,3) f32 and colours (13M,2,3) u8 (colors (M,3) per box)."""
    m = len(boxes)
    if m == 0:
        return np.zeros((0, 2, 3), np.float32), np.zeros((0, 2, 3), np.uint8)
    bev = geometry.box_corners_bev(boxes.center, boxes.size, boxes.yaw)  # (M,4,2)
    z0 = (boxes.center[:, 2] - boxes.size[:, 2] / 2)[:, None]
    z1 = (boxes.center[:, 2] + boxes.size[:, 2] / 2)[:, None]
    bottom = np.concatenate([bev, np.repeat(z0[:, :, None], 4, 1)], -1)
    top = np.concatenate([bev, np.repeat(z1[:, :, None], 4, 1)], -1)
    front = (bev[:, 0] + bev[:, 1]) / 2
    tick0 = np.concatenate([boxes.center[:, None, :2], z1[:, :, None]], -1)
    tick1 = np.concatenate([front[:, None], z1[:, :, None]], -1)
    corners = np.concatenate([bottom, top, tick0, tick1], 1)  # (M,10,3)
    seg = corners[:, _EDGES]  # (M,13,2,3)
    col = np.broadcast_to(np.asarray(colors, np.uint8)[:, None, None, :], (m, len(_EDGES), 2, 3))
    return seg.reshape(-1, 2, 3).astype(np.float32), col.reshape(-1, 2, 3).copy()


def polyline_segments(xy: np.ndarray, z: float, closed: bool = True) -> np.ndarray:
    """(K,2) vertices -> (K or K-1, 2, 3) segments at height z."""
    p = np.c_[xy, np.full(len(xy), z)].astype(np.float32)
    q = np.roll(p, -1, 0) if closed else p[1:]
    return np.stack([p if closed else p[:-1], q], 1)


def ground_image(scene, name: str, rgba: np.ndarray, extent_m: float, z: float):
    """A square image covering +-extent_m around the ego on the ground at height z (PNG keeps alpha)."""
    return scene.add_image(name, rgba, 2 * extent_m, 2 * extent_m, format="png", wxyz=TOPDOWN_WXYZ,
                           position=(0.0, 0.0, z), cast_shadow=False, receive_shadow=False)


class LabelPool:
    """Re-used text labels (one scene node each); extras are hidden, never left with stale text."""

    def __init__(self, scene, prefix: str) -> None:
        self.scene, self.prefix, self.handles = scene, prefix, []

    def show(self, texts: list[str], positions: np.ndarray) -> None:
        for k, (text, pos) in enumerate(zip(texts, positions)):
            if k == len(self.handles):
                self.handles.append(self.scene.add_label(f"{self.prefix}/{k}", text, position=tuple(pos),
                                                         font_screen_scale=0.7, anchor="bottom-center"))
            h = self.handles[k]
            if h.text != text:  # text layout is the expensive part in the browser
                h.text = text
            h.position = tuple(float(v) for v in pos)
            if not h.visible:
                h.visible = True
        for h in self.handles[len(texts):]:
            if h.visible:
                h.visible = False

    @property
    def n_visible(self) -> int:
        return sum(1 for h in self.handles if h.visible)


def update_points(scene, handle, name: str, points: np.ndarray, colors: np.ndarray, **kw):
    """Create the point cloud once, then assign its arrays in place (no scene node re-created in the
    browser each frame). Returns the handle."""
    if handle is None:
        return scene.add_point_cloud(name, points, colors, **kw)
    handle.points = points
    handle.colors = colors
    if "point_size" in kw and handle.point_size != kw["point_size"]:
        handle.point_size = kw["point_size"]
    return handle


def update_lines(scene, handle, name: str, points: np.ndarray, colors: np.ndarray, **kw):
    """Line segments, created once and then updated in place."""
    if handle is None:
        return scene.add_line_segments(name, points, colors, **kw)
    handle.points = points
    handle.colors = colors
    return handle
