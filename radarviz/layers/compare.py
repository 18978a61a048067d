"""Checkpoint B (the Model tab's "Compare with (B)"): its boxes above the class thresholds as dashed
edges and, on request, its RDM boundary as a dashed ribbon, both in ``radarviz.colors.COMPARE_B``, so
A (solid, class colours) and B read apart at a glance. Draws ``FrameResult.b`` only (nothing without a
checkpoint B); the legend lists it only while B is chosen (``listed``)."""

from __future__ import annotations

import numpy as np

from radarviz import colors as palette
from radarviz.events import COMPARE_CHOSEN
from radarviz.layers import colors
from radarviz.layers.base import Layer
from radarviz.layers.draw import EdgeMeshes, box_segments, polyline_segments, update_ribbon

__all__ = ["CompareLayer", "dashed"]

DASH_M, GAP_M = 0.5, 0.35  # box edges
RDM_DASH = 4  # the RDM ribbon: 4 segments (of 720 per turn) drawn, 4 left out
RDM_WIDTH_M = 0.5


def dashed(segments: np.ndarray, dash_m: float = DASH_M, gap_m: float = GAP_M) -> np.ndarray:
    """(K,2,3) segments -> (D,2,3) dashes: each segment cut into a whole number of dash + gap periods
    (at least one) of about ``dash_m + gap_m`` metres, the dash part of each kept; metres, any frame."""
    seg = np.asarray(segments, np.float32).reshape(-1, 2, 3)
    if len(seg) == 0:
        return seg
    d = seg[:, 1] - seg[:, 0]
    length = np.linalg.norm(d, axis=1)
    period = dash_m + gap_m
    n = np.maximum(1, np.round(length / period)).astype(np.int64)  # periods per segment
    owner = np.repeat(np.arange(len(seg)), n)
    k = np.arange(n.sum()) - np.repeat(np.cumsum(n) - n, n)  # period index within its segment
    t0 = k / n[owner]
    t1 = t0 + (dash_m / period) / n[owner]
    a = seg[owner, 0] + d[owner] * t0[:, None]
    b = seg[owner, 0] + d[owner] * t1[:, None]
    return np.stack([a, b], 1).astype(np.float32)


class CompareLayer(Layer):
    name, title = "compare", "Checkpoint B"
    color_modes = ()
    extra_settings = {"rdm": bool}  # state.toml keeps the "B's RDM" checkbox
    default_visible = False  # the Model tab shows it when a checkpoint B is picked (and hides it when dropped)

    def build_gui(self, gui) -> None:
        self.gui_rdm = gui.add_checkbox("B's RDM", bool(self.saved.get("rdm", False)),
                                        hint="B's free-space boundary (p_occ at its threshold)")
        self.gui_rdm.on_update(lambda _e: self.changed())  # the legend follows (LAYER_CHANGED)
        self.app.events.subscribe(COMPARE_CHOSEN, self._compare_chosen)
        self.edges = EdgeMeshes(self.scene, f"/{self.name}/boxes", 0.2)
        self.ribbon = None
        self.n_drawn = 0

    def _compare_chosen(self, compare: tuple[str, str] | None) -> None:
        """The Model tab picked a checkpoint B (shown) or dropped it (hidden)."""
        self.gui_visible.value = compare is not None

    @property
    def listed(self) -> bool:
        """The legend lists the layer only while it is shown and a checkpoint B is chosen."""
        return self.visible and self.app.params.compare is not None

    @property
    def color_by(self) -> str | None:
        """What the legend keys (not a colour mode: B has one colour; state.toml keeps ``rdm``)."""
        return "boxes + RDM" if self.gui_rdm.value else "boxes"

    def inputs(self, r) -> tuple:
        b = r.b
        return (None, None) if b is None else (b.preds, b.rdm_pred)

    def render(self, r) -> None:
        b = r.b
        boxes = b.preds if b is not None else None
        rgb = colors.fade(np.array(palette.COMPARE_B, np.uint8), self.opacity)
        if boxes is None or len(boxes) == 0:
            self.n_drawn = 0
            self.edges.show(np.zeros((0, 2, 3), np.float32), np.zeros((0, 3), np.uint8))
        else:
            self.n_drawn = len(boxes)
            seg, _ = box_segments(boxes, np.tile(rgb, (len(boxes), 1)))
            dash = dashed(seg)
            self.edges.show(dash, np.tile(rgb, (len(dash), 1)))
        show_rdm = b is not None and b.rdm_pred is not None and self.gui_rdm.value
        if show_rdm:
            xy = np.c_[np.cos(b.rdm_angles) * b.rdm_pred, np.sin(b.rdm_angles) * b.rdm_pred]
            seg = polyline_segments(xy, 0.25)
            keep = (np.arange(len(seg)) // RDM_DASH) % 2 == 0
            self.ribbon = update_ribbon(self.scene, self.ribbon, f"/{self.name}/rdm", seg[keep], rgb, RDM_WIDTH_M)
        elif self.ribbon is not None:
            self.ribbon.remove()
            self.ribbon = None
