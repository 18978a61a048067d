"""Label boxes coloured by label propagation (kept / too few detections / beyond range / ignored /
invalid, and edited in the app) or by class; colours from radarviz.colors.

Scene text stays sparse: the selected box always carries one line (class · distance · radar
detections · propagation result); "Text: dropped within range" adds the detection count to labels
dropped for too few detections; "Text: every box" labels all of them.

API for the labelling tools (see docs/app.md); the Labels panel selects through the SELECTION_CHANGED
event (radarviz.events), the app's composition sets ``edited_rows``:
  ``layer.selected``            set of selected label indices (into ``result.frame.boxes``)
  ``layer.set_selection(idx)``  select (drawn in the selection colour) and redraw
  ``layer.edited_rows``         None or ``fn(result) -> (M,) bool``: rows changed in the app
  ``layer.box_colors(r)``       (M,3) uint8 colours used in the last draw mode
  ``layer.renderers``           list of ``fn(layer, result)`` called after each draw (extra nodes)
  ``layer.last_boxes``          the Boxes drawn last (None before the first draw)
"""

from __future__ import annotations

from typing import Callable

import numpy as np

from core.labels.propagate import Reason
from core.types import CLASS_NAMES
from radarviz import colors as palette
from radarviz.events import SELECTION_CHANGED
from radarviz.layers import colors
from radarviz.layers.base import Layer
from radarviz.layers.draw import EdgeMeshes, LabelPool, box_segments

SELECTED_COLOR = np.array(palette.SELECTED, np.uint8)
EDITED_COLOR = np.array(palette.LABEL_EDITED, np.uint8)
EDGE_WIDTH_M = 0.25  # ~1 px in the default top-down view; crossed quads, not fat lines (layers/draw.py)


def box_line(boxes, prop, j: int) -> str:
    """One line about label row j: "vehicle · 23 m · 5 det · kept" (distance from the ego, rig frame)."""
    dist = float(np.hypot(*boxes.center[j, :2]))
    text = f"{CLASS_NAMES[int(np.clip(boxes.label[j], 0, 2))]} · {dist:.0f} m"
    if prop is not None and j < len(prop.reason):
        text += f" · {int(prop.radar_count[j])} det · {palette.REASON_NAMES[int(prop.reason[j])]}"
    return text


class LabelLayer(Layer):
    name, title = "labels", "Label boxes"
    color_modes = ("propagation", "class")
    default_visible = True

    def build_gui(self, gui) -> None:
        self.gui_text_dropped = gui.add_checkbox("Text: dropped within range", False,
                                                 hint="detection count on labels dropped for too few detections")
        self.gui_text_all = gui.add_checkbox("Text: every box", False)
        for h in (self.gui_text_dropped, self.gui_text_all):
            h.on_update(lambda _e: self.changed())
        self.pool = LabelPool(self.scene, f"/{self.name}/counts")
        self.selected: set[int] = set()
        self.renderers: list[Callable] = []
        self.edited_rows: Callable | None = None  # set by the app's composition (radarviz.app_session_tabs)
        self.app.events.subscribe(SELECTION_CHANGED, self._selection_changed)
        self.last_boxes = None
        self.edges = EdgeMeshes(self.scene, f"/{self.name}/boxes", EDGE_WIDTH_M)
        self.n_drawn = 0
        self.texts: list[str] = []  # the scene text of the last draw

    def inputs(self, r) -> tuple:
        edited = None if self.edited_rows is None else tuple(np.flatnonzero(self.edited_rows(r)).tolist())
        return (r.frame, r.prop, frozenset(self.selected), len(self.renderers), edited)

    def set_selection(self, indices) -> None:
        self.selected = {int(i) for i in indices}
        self.changed()

    def _selection_changed(self, rows: list[int]) -> None:
        """The Labels panel selected these rows of the frame's labels (SELECTION_CHANGED)."""
        if set(rows) != self.selected:
            self.set_selection(rows)

    def box_colors(self, r) -> np.ndarray:
        boxes = r.labels
        if self.color_by == "class":
            c = colors.CLASS_COLORS[np.clip(boxes.label, 0, 2)]
        elif r.prop is not None:
            c = colors.REASON_COLORS[np.clip(np.asarray(r.prop.reason, int), 0, len(colors.REASON_COLORS) - 1)]
            if self.edited_rows is not None:
                ed = np.asarray(self.edited_rows(r), bool)
                if len(ed) == len(c):
                    c = np.where(ed[:, None], EDITED_COLOR, c)
        else:
            c = np.tile(colors.REASON_COLORS[0], (len(boxes), 1))
        c = c.copy()
        sel = [i for i in self.selected if i < len(boxes)]
        if sel:
            c[sel] = SELECTED_COLOR
        return c

    def text_rows(self, r) -> list[tuple[int, str]]:
        """(row, text) of the scene labels for result r under the current text options."""
        boxes, prop = r.labels, r.prop
        n = len(boxes)
        if self.gui_text_all.value and prop is not None:
            rows = [(j, f"{int(prop.radar_count[j])} det") for j in range(n)]
        elif self.gui_text_dropped.value and prop is not None:
            rows = [(j, f"{int(prop.radar_count[j])} det")
                    for j in np.flatnonzero(np.asarray(prop.reason) == Reason.TOO_FEW)]
        else:
            rows = []
        sel = sorted(i for i in self.selected if i < n)
        rows = [(j, t) for j, t in rows if j not in sel]
        return rows + [(j, box_line(boxes, prop, j)) for j in sel]

    def render(self, r) -> None:
        boxes = r.labels
        self.last_boxes = boxes
        self.n_drawn = len(boxes)
        seg, col = box_segments(boxes, colors.fade(self.box_colors(r), self.opacity))
        self.edges.show(seg, col[:, 0])
        rows = self.text_rows(r) if len(boxes) else []
        self.texts = [t for _, t in rows]
        if rows:
            idx = np.array([j for j, _ in rows])
            top = boxes.center[idx].copy()
            top[:, 2] += boxes.size[idx, 2] / 2 + 0.2
            self.pool.show(self.texts, top)
        else:
            self.pool.show([], np.zeros((0, 3)))
        for fn in self.renderers:
            fn(self, r)
