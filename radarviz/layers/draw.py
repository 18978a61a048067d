"""Small drawing helpers shared by layers: box edges, ground images, polylines, flat ribbons and
crossed edge quads.

Why ribbons: viser's line segments are "fat lines" (three's LineSegments2, a heavy vertex shader per
segment instance). In software WebGL (SwiftShader, what the headless browser and GPU-less laptops
use) one 720-segment line node cost ~12 ms of every rendered frame, the same polyline as a flat
triangle ribbon with the "toon3" material ~0 ms (measured with viser 1.1.1, 1280x860; the default
"standard" PBR material is the expensive part of a mesh there: a full-view quad took 127 ms a frame
with it, 36 ms with toon3). Lines that lie on the ground (the RDM boundaries, range rings, the scale
bar) are therefore drawn as toon-shaded ribbon meshes, and box edges as two crossed toon-shaded
quads each (``edge_quads``, ``EdgeMeshes``), all with a width in metres.
"""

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


def ribbon(segments: np.ndarray, width_m: float) -> tuple[np.ndarray, np.ndarray]:
    """Flat quads along (K,2,3) segments (rig frame, metres), ``width_m`` wide across each segment in
    the ground plane: vertices (4K,3) f32 and faces (2K,3) u32, wound to face +z. Zero-length
    segments give degenerate (invisible) quads. K = 0 gives one degenerate quad (viser needs a mesh)."""
    seg = np.asarray(segments, np.float32).reshape(-1, 2, 3)
    if len(seg) == 0:
        seg = np.zeros((1, 2, 3), np.float32)
    d = seg[:, 1, :2] - seg[:, 0, :2]
    n = np.stack([-d[:, 1], d[:, 0]], 1) / np.maximum(np.linalg.norm(d, axis=1, keepdims=True), 1e-9)
    off = np.zeros((len(seg), 3), np.float32)
    off[:, :2] = n * (width_m / 2)
    v = np.stack([seg[:, 0] - off, seg[:, 1] - off, seg[:, 1] + off, seg[:, 0] + off], 1).reshape(-1, 3)
    base = 4 * np.arange(len(seg), dtype=np.uint32)[:, None]
    f = np.concatenate([base + np.array([0, 1, 2], np.uint32), base + np.array([0, 2, 3], np.uint32)], 1)
    return v.astype(np.float32), f.reshape(-1, 3)


def update_ribbon(scene, handle, name: str, segments: np.ndarray, color, width_m: float):
    """A ground-plane polyline as one flat mesh of one colour, created once and then updated in
    place (vertices, faces, colour). Returns the handle."""
    v, f = ribbon(segments, width_m)
    rgb = tuple(int(c) for c in np.asarray(color).reshape(3))
    if handle is None:
        return scene.add_mesh_simple(name, v, f, color=rgb, side="double", material="toon3",
                                     cast_shadow=False, receive_shadow=False)
    handle.vertices = v
    handle.faces = f
    if tuple(handle.color) != rgb:
        handle.color = rgb
    return handle


def edge_quads(segments: np.ndarray, width_m: float) -> tuple[np.ndarray, np.ndarray]:
    """Two crossed quads along each of (K,2,3) segments, ``width_m`` wide, in the planes through the
    axis spanned by two perpendicular directions (the first horizontal where the segment is not
    vertical): a 3D line with a width from any view, for 4 triangles a segment (software WebGL pays
    per triangle: ~6 us each on this 2-core machine). Vertices (8K,3) f32, faces (4K,3) u32; draw
    them double-sided."""
    seg = np.asarray(segments, np.float32).reshape(-1, 2, 3)
    if len(seg) == 0:
        seg = np.zeros((1, 2, 3), np.float32)
    d = seg[:, 1] - seg[:, 0]
    d = d / np.maximum(np.linalg.norm(d, axis=1, keepdims=True), 1e-9)
    ref = np.where(np.abs(d[:, 2:3]) < 0.9, np.array([[0.0, 0.0, 1.0]]), np.array([[1.0, 0.0, 0.0]]))
    a = np.cross(d, ref)
    a /= np.maximum(np.linalg.norm(a, axis=1, keepdims=True), 1e-9)
    b = np.cross(d, a)
    h = width_m / 2
    across = np.stack([a, -a, b, -b], 1) * h  # (K,4,3): quad A's two sides, then quad B's
    v = np.concatenate([seg[:, :1] + across, seg[:, 1:] + across], 1).reshape(-1, 3)  # 0-3 at p0, 4-7 at p1
    quad = np.array([[0, 1, 5], [0, 5, 4], [2, 3, 7], [2, 7, 6]], np.uint32)
    f = quad[None] + 8 * np.arange(len(seg), dtype=np.uint32)[:, None, None]
    return v.astype(np.float32), f.reshape(-1, 3)


_BOX_FACES = np.array([[0, 2, 1], [0, 3, 2], [4, 5, 6], [4, 6, 7], [0, 1, 5], [0, 5, 4], [1, 2, 6], [1, 6, 5],
                       [2, 3, 7], [2, 7, 6], [3, 0, 4], [3, 4, 7]], np.uint32)  # 12 triangles over 8 corners


def box_solids(center: np.ndarray, size: np.ndarray, yaw: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Closed boxes as one triangle mesh: (M,3) centres, (M,3) sizes l,w,h (m), (M,) yaw (rad) in one
    frame give vertices (8M,3) f32 and faces (12M,3) u32 (corners 0-3 bottom ccw, 4-7 top).
    M = 0 gives one degenerate box (viser needs a mesh)."""
    center, size = np.asarray(center, np.float32).reshape(-1, 3), np.asarray(size, np.float32).reshape(-1, 3)
    yaw = np.asarray(yaw, np.float32).reshape(-1)
    if len(center) == 0:
        center, size, yaw = np.zeros((1, 3), np.float32), np.zeros((1, 3), np.float32), np.zeros(1, np.float32)
    bev = geometry.box_corners_bev(center, size, yaw)  # (M,4,2)
    z0 = np.repeat((center[:, 2] - size[:, 2] / 2)[:, None, None], 4, 1)
    z1 = np.repeat((center[:, 2] + size[:, 2] / 2)[:, None, None], 4, 1)
    v = np.concatenate([np.concatenate([bev, z0], -1), np.concatenate([bev, z1], -1)], 1)  # (M,8,3)
    f = _BOX_FACES[None] + 8 * np.arange(len(center), dtype=np.uint32)[:, None, None]
    return v.reshape(-1, 3).astype(np.float32), f.reshape(-1, 3)


class _NodePool:
    """Scene nodes re-used between draws; those a draw does not need are hidden, never left stale."""

    def __init__(self, scene, prefix: str) -> None:
        self.scene, self.prefix, self.handles = scene, prefix, []

    @staticmethod
    def _unhide(h) -> None:
        if not h.visible:
            h.visible = True

    def _hide_from(self, used: int) -> None:
        for h in self.handles[used:]:
            if h.visible:
                h.visible = False

    @property
    def n_visible(self) -> int:
        return sum(1 for h in self.handles if h.visible)


class EdgeMeshes(_NodePool):
    """Box edges (or any 3D segments) as toon-shaded crossed quads, one mesh per colour, re-used between
    draws: a mesh has one colour in viser, and fat lines are slow in software WebGL (module
    docstring).

    ``segments`` / ``colors`` are what the last ``show`` drew, in its input order."""

    def __init__(self, scene, prefix: str, width_m: float) -> None:
        super().__init__(scene, prefix)
        self.width_m = width_m
        self.segments = np.zeros((0, 2, 3), np.float32)
        self.colors = np.zeros((0, 3), np.uint8)

    def show(self, segments: np.ndarray, colors: np.ndarray) -> None:
        """Draw (K,2,3) segments with (K,3) uint8 colours (one per segment)."""
        seg = np.asarray(segments, np.float32).reshape(-1, 2, 3)
        col = np.asarray(colors, np.uint8).reshape(-1, 3)
        # colours grouped through one int per colour: np.unique(axis=0) sorts structured rows, ~10x slower
        code = (col[:, 0].astype(np.int32) << 16) | (col[:, 1].astype(np.int32) << 8) | col[:, 2]
        ucode, inv = np.unique(code, return_inverse=True)
        uniq = np.stack([(ucode >> 16) & 255, (ucode >> 8) & 255, ucode & 255], 1).astype(np.uint8)
        inv = np.asarray(inv).reshape(-1)
        for k, c in enumerate(uniq):
            v, f = edge_quads(seg[inv == k], self.width_m)
            if k == len(self.handles):
                self.handles.append(self.scene.add_mesh_simple(
                    f"{self.prefix}/{k}", v, f, color=tuple(int(x) for x in c), side="double", material="toon3",
                    cast_shadow=False, receive_shadow=False))
                continue
            h = self.handles[k]
            h.vertices, h.faces = v, f
            if tuple(h.color) != tuple(int(x) for x in c):
                h.color = tuple(int(x) for x in c)
            self._unhide(h)
        self._hide_from(len(uniq))
        self.segments, self.colors = seg, col


class SolidBoxMeshes(_NodePool):
    """Translucent boxes as one toon mesh per (colour, opacity) group, re-used between draws: one
    scene node per group instead of one per box (a new viser box node costs ~3 ms of server time,
    its property checks most of it; 50 of them were most of a frame switch)."""

    def show(self, center: np.ndarray, size: np.ndarray, yaw: np.ndarray, groups: np.ndarray,
             looks: list[tuple[tuple[int, int, int], float]]) -> None:
        """Draw box j in ``looks[groups[j]]`` = (rgb, opacity); (M,3) centres, (M,3) sizes, (M,) yaw."""
        groups = np.asarray(groups, int).reshape(-1)
        center, size, yaw = np.asarray(center), np.asarray(size), np.asarray(yaw)
        for k, (rgb, opacity) in enumerate(looks):
            m = groups == k
            v, f = box_solids(center[m], size[m], yaw[m])
            rgb = tuple(int(x) for x in rgb)
            if k == len(self.handles):
                self.handles.append(self.scene.add_mesh_simple(
                    f"{self.prefix}/{k}", v, f, color=rgb, opacity=float(opacity), material="toon3",
                    flat_shading=True, side="front", cast_shadow=False, receive_shadow=False, visible=bool(m.any())))
                continue
            h = self.handles[k]
            if m.any() or h.visible:  # an unused group keeps its old mesh, hidden
                h.vertices, h.faces = v, f
            if tuple(h.color) != rgb:
                h.color = rgb
            if h.opacity != float(opacity):
                h.opacity = float(opacity)
            if h.visible != bool(m.any()):
                h.visible = bool(m.any())
        self._hide_from(len(looks))


def ground_image(scene, name: str, rgba: np.ndarray, extent_m: float, z: float):
    """A square image covering +-extent_m around the ego on the ground at height z (PNG keeps alpha)."""
    return scene.add_image(name, rgba, 2 * extent_m, 2 * extent_m, format="png", wxyz=TOPDOWN_WXYZ,
                           position=(0.0, 0.0, z), cast_shadow=False, receive_shadow=False)


class LabelPool(_NodePool):
    """Re-used text labels (one scene node each); extras are hidden, never left with stale text."""

    def show(self, texts: list[str], positions: np.ndarray) -> None:
        for k, (text, pos) in enumerate(zip(texts, positions)):
            if k == len(self.handles):
                self.handles.append(self.scene.add_label(f"{self.prefix}/{k}", text, position=tuple(pos),
                                                         font_screen_scale=0.7, anchor="bottom-center"))
            h = self.handles[k]
            if h.text != text:  # text layout is the expensive part in the browser
                h.text = text
            h.position = tuple(float(v) for v in pos)
            self._unhide(h)
        self._hide_from(len(texts))


def keep_point_shader(scene, name: str = "/_keep/points"):
    """A two-point cloud that is never updated or removed, so viser's point shader stays compiled.

    viser 1.1.1 builds a new point material whenever a cloud's colours change and disposes the old
    one; three.js deletes a shader program when no material uses it, so every LiDAR / radar update
    recompiled and relinked the point shader (seen in a trace of playback: one link per update; in
    software WebGL a compile costs tens of ms). This cloud's material holds the program. Its points
    sit at the origin, under the ego vehicle, and are far smaller than a pixel."""
    pts = np.zeros((2, 3), np.float32)
    return scene.add_point_cloud(name, pts, np.full((2, 3), 255, np.uint8), point_size=1e-4, point_shape="square")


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

