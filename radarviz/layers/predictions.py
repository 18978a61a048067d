"""Network outputs: class heat map, predicted boxes with scores, occupancy probability (red to yellow),
predicted RDM boundary against the target's RDM (colours: radarviz.colors). Each is its own layer (own toggle)."""

from __future__ import annotations

import numpy as np

from radarviz import colors as palette
from radarviz.layers import colors
from radarviz.layers.base import Layer
from radarviz.layers.draw import EdgeMeshes, LabelPool, box_segments, polyline_segments, update_ribbon

MAX_SCORE_LABELS = 30


class _ImageLayer(Layer):
    on_ground = True

    def picture(self, r) -> np.ndarray:
        raise NotImplementedError

    def inputs(self, r) -> tuple:
        return (r.net, r.params.config.model.free_split)

    def render(self, r) -> None:
        self.show_picture(r, None if r.net is None else self.picture(r))


class HeatmapLayer(_ImageLayer):
    name, title = "heatmap", "Class heat map"
    color_modes = ("probability", "class")
    default_visible = False
    default_opacity = 0.7

    def picture(self, r) -> np.ndarray:
        h = r.net.heat
        if self.color_by == "class":
            rgb = colors.CLASS_COLORS[np.clip(r.net.heat_cls, 0, 2)]
        else:
            rgb = colors.colormap(h, "magma", 0, 1)
        return colors.rgba(rgb, np.clip(h * 2, 0, 1) * self.opacity)


class OccupancyLayer(_ImageLayer):
    name, title = "occupancy", "Occupancy probability"
    color_modes = ("probability", "3-class split")
    default_visible = False
    default_opacity = 0.45

    def picture(self, r) -> np.ndarray:
        p = r.net.p_occ
        if self.color_by == "3-class split":
            lo, hi = r.params.config.model.free_split
            state = np.where(p < lo, 0, np.where(p > hi, 1, 2))  # free, occupied, don't know
            rgb = colors.FREESPACE_COLORS[state]
        else:
            rgb = colors.colormap(p, "redyellow", 0, 1)
        return colors.rgba(rgb, self.opacity)


class PredBoxLayer(Layer):
    """Boxes above each class's score threshold, coloured by class (radarviz.colors.PRED_CLASSES)."""

    name, title = "pred_boxes", "Predicted boxes"
    color_modes = ("class", "score")
    default_visible = True

    def build_gui(self, gui) -> None:
        self.gui_scores = gui.add_checkbox("Scores", False, hint="the score of each box shown (all pass the "
                                           "class's threshold), the best 30")
        self.gui_scores.on_update(lambda _e: self.changed())
        self.pool = LabelPool(self.scene, f"/{self.name}/scores")
        self.edges = EdgeMeshes(self.scene, f"/{self.name}/boxes", 0.2)
        self.n_drawn = 0

    def inputs(self, r) -> tuple:
        return (r.preds,)

    def render(self, r) -> None:
        boxes = r.preds
        if boxes is None or len(boxes) == 0:
            self.n_drawn = 0
            self.edges.show(np.zeros((0, 2, 3), np.float32), np.zeros((0, 3), np.uint8))
            self.pool.show([], np.zeros((0, 3)))
            return
        self.n_drawn = len(boxes)
        if self.color_by == "score":  # one mesh per colour: the colour map in 10 steps
            c = colors.colormap(np.round(boxes.score * 10) / 10, "turbo", 0, 1)
        else:
            c = colors.CLASS_COLORS[np.clip(boxes.label, 0, 2)]
        seg, col = box_segments(boxes, colors.fade(c, self.opacity))
        self.edges.show(seg, col[:, 0])
        if self.gui_scores.value:  # text is costly in the browser: the best MAX_SCORE_LABELS only
            top = np.argsort(-boxes.score, kind="stable")[:MAX_SCORE_LABELS]
            pos = boxes.center[top].copy()
            pos[:, 2] += boxes.size[top, 2] / 2 + 0.6
            self.pool.show([f"{s:.2f}" for s in boxes.score[top]], pos)
        else:
            self.pool.show([], np.zeros((0, 3)))


RDM_WIDTH_M = 0.6  # ~3 px in the default top-down view (0.23 m per pixel at 1280x860)


class RdmLayer(Layer):
    """The free space boundary per angle: from the free-space target (``RDM_TARGET``) and from p_occ
    at its threshold (``RDM_PRED``)."""

    name, title = "rdm", "Radial distance map"
    color_modes = ()
    default_visible = True

    def build_gui(self, gui) -> None:
        self.pred = None
        self.target = None
        self.last_pred: np.ndarray | None = None
        self.segments: dict[str, np.ndarray] = {}  # "pred" / "target": (K,2,3) what the ribbons show

    def _line(self, angles, dist, name, rgb):
        """The boundary as a flat ribbon (see layers/draw.py: fat lines are slow in software WebGL);
        ``self.segments[name]`` keeps its (K,2,3) segments for tests and tools."""
        xy = np.c_[np.cos(angles) * dist, np.sin(angles) * dist]
        seg = polyline_segments(xy, 0.2 if name == "pred" else 0.15)
        self.segments[name] = seg
        return update_ribbon(self.scene, getattr(self, name), f"/{self.name}/{name}", seg, rgb, RDM_WIDTH_M)

    def inputs(self, r) -> tuple:
        return (r.rdm_pred, r.rdm_target)

    def render(self, r) -> None:
        self.target = self._line(r.rdm_angles, r.rdm_target, "target",
                                 colors.fade(np.array(palette.RDM_TARGET), self.opacity))
        if r.rdm_pred is not None:
            self.last_pred = r.rdm_pred
            self.pred = self._line(r.rdm_angles, r.rdm_pred, "pred", colors.fade(np.array(palette.RDM_PRED), self.opacity))
        elif self.pred is not None:
            self.pred.remove()
            self.pred = None
            self.last_pred = None
            self.segments.pop("pred", None)
