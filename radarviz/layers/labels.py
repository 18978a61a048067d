"""Label boxes coloured by label propagation (kept / too few detections / beyond range / ignored /
invalid) or by class, with the radar detection count as a text label.

API for the labelling tools (radarviz.edits and panels/labels.py call these; see docs/app.md):
  ``layer.selected``            set of selected label indices (into ``result.frame.boxes``)
  ``layer.set_selection(idx)``  select (drawn in the selection colour) and redraw
  ``layer.box_colors(r)``       (M,3) uint8 colours used in the last draw mode
  ``layer.renderers``           list of ``fn(layer, result)`` called after each draw (extra nodes)
  ``layer.last_boxes``          the Boxes drawn last (None before the first draw)
"""

from __future__ import annotations

from typing import Callable

import numpy as np

from radarviz.layers import colors
from radarviz.layers.base import Layer
from radarviz.layers.draw import EdgeMeshes, LabelPool, box_segments

SELECTED_COLOR = np.array([255, 0, 255], np.uint8)
EDGE_WIDTH_M = 0.25  # ~1 px in the default top-down view; prisms, not fat lines (layers/draw.py)


class LabelLayer(Layer):
    name, title = "labels", "Label boxes"
    color_modes = ("propagation", "class")

    def build_gui(self, gui) -> None:
        self.gui_counts = gui.add_checkbox("Detection counts", True)
        self.gui_counts.on_update(lambda _e: self.changed())
        gui.add_markdown("green kept · red too few · orange beyond range · grey ignored · purple invalid")
        self.pool = LabelPool(self.scene, f"/{self.name}/counts")
        self.selected: set[int] = set()
        self.renderers: list[Callable] = []
        self.last_boxes = None
        self.edges = EdgeMeshes(self.scene, f"/{self.name}/boxes", EDGE_WIDTH_M)
        self.n_drawn = 0

    def inputs(self, r) -> tuple:
        return (r.frame, r.prop, frozenset(self.selected), len(self.renderers))

    def set_selection(self, indices) -> None:
        self.selected = {int(i) for i in indices}
        self.changed()

    def box_colors(self, r) -> np.ndarray:
        boxes = r.labels
        if self.color_by == "class":
            c = colors.CLASS_COLORS[np.clip(boxes.label, 0, 2)]
        elif r.prop is not None:
            c = colors.REASON_COLORS[np.clip(np.asarray(r.prop.reason, int), 0, len(colors.REASON_COLORS) - 1)]
        else:
            c = np.tile(colors.REASON_COLORS[0], (len(boxes), 1))
        c = c.copy()
        sel = [i for i in self.selected if i < len(boxes)]
        if sel:
            c[sel] = SELECTED_COLOR
        return c

    def render(self, r) -> None:
        boxes = r.labels
        self.last_boxes = boxes
        self.n_drawn = len(boxes)
        seg, col = box_segments(boxes, colors.fade(self.box_colors(r), self.opacity))
        self.edges.show(seg, col[:, 0])
        if self.gui_counts.value and r.prop is not None and len(boxes):
            top = boxes.center.copy()
            top[:, 2] += boxes.size[:, 2] / 2 + 0.2
            self.pool.show([f"{int(n)} det" for n in r.prop.radar_count], top)
        else:
            self.pool.show([], np.zeros((0, 3)))
        for fn in self.renderers:
            fn(self, r)
