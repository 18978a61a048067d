"""The scene side of label editing: pick boxes, click picking, the transform gizmo, add on click.

Every label of the frame shown gets a translucent box: the unselected ones merged into one mesh per
look (``/edit/pick/0`` editable, ``/edit/pick/1`` ignored; ``layers.draw.SolidBoxMeshes``), the
selected one its own ``add_box`` (``/edit/pick/selected``). One
scene click handler (``scene.on_click``) picks the box under the click: the click ray meets each box's
mid-height plane, and the box whose footprint, grown by ``PICK_MARGIN_M``, holds that point is
selected (the nearest centre wins), so small boxes at the default zoom are easy to hit; a click that
meets no box says so in a short notification. The selected box gets a transform gizmo
(``/edit/gizmo``, ``add_transform_controls``). Dragging moves the box at once; releasing the gizmo
commits the move (the yaw is taken from the gizmo's heading, roll / pitch are dropped; a release where it
was picked up writes nothing). With "Add box on click" on, a click on the ground (ray meets z = 0) adds a
box of the chosen class there, on a new track; a click on a box selects it.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import viser.transforms as vtf

from core import geometry
from core.types import CLASS_NAMES, Boxes
from radarviz.events import SELECTION_CHANGED

__all__ = ["DEFAULT_SIZE", "PICK_MARGIN_M", "LabelSceneMixin", "pick_row"]

DEFAULT_SIZE = {0: (4.5, 1.9, 1.6), 1: (0.8, 0.8, 1.8), 2: (1.8, 0.7, 1.6)}  # l, w, h per class (m)
PICK_COLOR = (90, 160, 255)
IGNORED_COLOR = (150, 150, 150)
SEL_COLOR = (255, 0, 255)
PICK_OPACITY, SEL_OPACITY = 0.18, 0.35
PICK_MARGIN_M = 1.0  # a click this close to a box's footprint (m) still selects it


def pick_row(boxes: Boxes, origin, direction, margin_m: float = PICK_MARGIN_M) -> int | None:
    """The row of the box a click ray (rig frame) points at: the ray meets each box's mid-height plane;
    boxes whose footprint grown by ``margin_m`` holds that point qualify, the nearest centre wins."""
    if len(boxes) == 0:
        return None
    o, d = np.asarray(origin, float), np.asarray(direction, float)
    if abs(d[2]) < 1e-9:
        return None
    t = (boxes.center[:, 2] - o[2]) / d[2]  # (M,)
    hit = o[None, :2] + t[:, None] * d[None, :2]  # (M,2) where the ray crosses each box's plane
    rel = hit - boxes.center[:, :2]
    c, s = np.cos(boxes.yaw), np.sin(boxes.yaw)
    along, across = rel[:, 0] * c + rel[:, 1] * s, -rel[:, 0] * s + rel[:, 1] * c
    inside = (t > 0) & (np.abs(along) <= boxes.size[:, 0] / 2 + margin_m) & \
        (np.abs(across) <= boxes.size[:, 1] / 2 + margin_m)
    if not inside.any():
        return None
    dist = np.where(inside, np.hypot(rel[:, 0], rel[:, 1]), np.inf)
    return int(np.argmin(dist))


class LabelSceneMixin:
    """Scene picking and the gizmo of :class:`radarviz.panels.labels.LabelsPanel` (which holds
    ``app``, ``store``, ``scene``, ``selected``, ``pick``, ``gizmo``, ``cb_add``, ``dd_class`` and the
    ``select`` / ``refresh`` / ``scope`` / ``_commit`` / ``_error`` methods)."""

    app: Any
    store: Any
    scene: Any
    selected: str | None
    _syncing: bool
    pick_meshes: Any
    pick_sel: Any
    gizmo: Any
    cb_add: Any
    dd_class: Any
    last_pick: tuple[str, str | None] | None
    add_mode_handler: Any

    def _on_scene_click(self, ev) -> None:
        if self.cb_add.value:
            cur = self.store.corrected(self.frame)  # a click on a box selects it, in add mode too
            j = None if ev.ray_origin is None else pick_row(cur.boxes, ev.ray_origin, ev.ray_direction, 0.0)
            if j is None:
                self.add_at_ray(ev.ray_origin, ev.ray_direction, ev)
            else:
                self.select(cur.keys[j], ev)
        else:
            self.pick_at_ray(ev.ray_origin, ev.ray_direction, ev)

    def pick_at_ray(self, origin, direction, event=None) -> str | None:
        """Select the label box a click ray (rig frame) points at (see :func:`pick_row`); a miss
        notifies the clicking tab briefly. Returns the key selected (None on a miss)."""
        cur = self.store.corrected(self.frame)
        j = None if origin is None or direction is None else pick_row(cur.boxes, origin, direction)
        if j is None:
            self.last_pick = ("miss", None)
            client = getattr(event, "client", None)
            if client is not None:
                try:
                    client.add_notification("No box there", "That click did not meet a label box.",
                                            color="gray", auto_close_seconds=2.0)
                except Exception:
                    pass
            return None
        key = cur.keys[j]
        self.last_pick = ("hit", key)
        self.select(key, event)
        return key

    def _draw_picks(self, keys: list[str], boxes: Boxes) -> None:
        """The translucent boxes of the frame's labels: the unselected ones in two merged meshes
        (editable, ignored), the selected one as its own box, which the gizmo moves while dragging."""
        sel = [j for j, k in enumerate(keys) if k == self.selected]
        rest = np.ones(len(keys), bool)
        rest[sel] = False
        groups = np.where(boxes.ignore[rest], 1, 0)
        self.pick_meshes.show(boxes.center[rest], boxes.size[rest], boxes.yaw[rest], groups,
                              [(PICK_COLOR, PICK_OPACITY), (IGNORED_COLOR, PICK_OPACITY)])
        if not sel:
            if self.pick_sel is not None and self.pick_sel.visible:
                self.pick_sel.visible = False
            return
        j = sel[0]
        c = tuple(float(v) for v in boxes.center[j])
        wxyz = vtf.SO3.from_z_radians(float(boxes.yaw[j])).wxyz
        dims = tuple(float(v) for v in boxes.size[j])
        if self.pick_sel is None:
            # toon, not the default PBR material: translucent standard boxes cost 3-9 ms a frame in
            # software WebGL for ~50 boxes, toon ones ~0 (radarviz/layers/draw.py says why)
            self.pick_sel = self.scene.add_box("/edit/pick/selected", color=SEL_COLOR, dimensions=dims,
                                               opacity=SEL_OPACITY, position=c, wxyz=wxyz, material="toon3",
                                               cast_shadow=False, receive_shadow=False)
        else:
            self.pick_sel.dimensions, self.pick_sel.position, self.pick_sel.wxyz = dims, c, wxyz
            if not self.pick_sel.visible:
                self.pick_sel.visible = True

    def _highlight(self, rows: list[int]) -> None:
        self.app.events.publish(SELECTION_CHANGED, list(rows))  # the labels layer draws them selected

    def _on_gizmo_event(self, event) -> None:
        """viser 1.1.1: one callback per drag phase (start / update / end)."""
        if getattr(event, "phase", "update") == "end":
            self._on_gizmo_release(event)
        else:
            self._on_gizmo_move(event)

    def _on_gizmo_move(self, handle) -> None:
        """While dragging: move the picked box with the gizmo (no edit yet)."""
        key = self.selected
        if key is None or self.pick_sel is None or self._syncing:
            return
        g = self.gizmo
        self.pick_sel.position = g.position
        self.pick_sel.wxyz = g.wxyz

    def _on_gizmo_release(self, handle) -> None:
        key, i = self.selected, self.frame
        if key is None or self._syncing:
            return
        g = self.gizmo
        yaw = float(geometry.yaw_of(vtf.SO3(np.asarray(g.wxyz)).as_matrix()))
        pos = np.asarray(g.position, np.float64)
        self._commit(None, lambda m: m.make_pose(i, key, pos, yaw, self.scope()))
        self.refresh(force=True)  # snap the gizmo back to yaw-only

    def _on_add_mode(self, event) -> None:
        """The scene click handler adds boxes while "Add box on click" is on (it selects otherwise)."""
        self.add_mode_handler = self._on_scene_click if self.cb_add.value else None

    def add_at_ray(self, origin, direction, event=None) -> None:
        """Add a box of the chosen class where the ray meets the ground plane z = 0 (rig frame)."""
        if origin is None or direction is None:
            return
        o, d = np.asarray(origin, float), np.asarray(direction, float)
        if abs(d[2]) < 1e-6 or -o[2] / d[2] <= 0:
            self._error(event, "that click does not hit the ground")
            return
        p = o + d * (-o[2] / d[2])
        label = CLASS_NAMES.index(self.dd_class.value)
        size = DEFAULT_SIZE[label]
        i = self.frame
        center = [p[0], p[1], size[2] / 2]
        self._commit(event, lambda m: m.make_add(i, center, 0.0, size, label))
        added = self.store.model.applied[-1] if self.store.model.applied else None
        if added is not None and added.op == "add":
            self.select(added.key)
