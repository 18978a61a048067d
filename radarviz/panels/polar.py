"""Polar view of the occupancy probability with the radial distance maps (the paper's Figs. 6 / 7):
angle across, range up, p_occ in the app's occupancy map, the predicted and the target RDM in the
same colours as the view's RDM layer (radarviz.colors)."""

from __future__ import annotations

import numpy as np

from radarviz import colors
from radarviz.panels import set_content

NOTE = (f'<span style="font-size:0.85em"><b style="color:{colors.css(colors.RDM_PRED)}">━ predicted RDM</b> · '
        f'<b style="color:{colors.css(colors.RDM_TARGET)}">━ target RDM</b> · p_occ 0 '
        f'<span style="display:inline-block;width:60px;height:8px;background:{colors.gradient_css(colors.P_OCC_MAP)}">'
        "</span> 1</span>")


def polar_image(polar: np.ndarray, angles: np.ndarray, bin_m: float, rdm_pred, rdm_target,
                width: int = 360, height: int = 200) -> np.ndarray:
    """(height, width, 3) uint8: columns = angle (-pi..pi, left to right), rows = range (0 at the bottom)."""
    A, B = polar.shape
    ai = (np.arange(width) * A / width).astype(int)
    bi = (np.arange(height) * B / height).astype(int)
    img = colors.colormap(polar[ai][:, bi].T[::-1], colors.P_OCC_MAP, 0, 1).copy()  # (height, width, 3)
    max_r = B * bin_m
    for rdm, rgb in ((rdm_target, colors.RDM_TARGET), (rdm_pred, colors.RDM_PRED)):
        if rdm is None:
            continue
        row = height - 1 - np.clip((np.asarray(rdm)[ai] / max_r * height).astype(int), 0, height - 1)
        cols = np.arange(width)
        for d in (-1, 0, 1):
            img[np.clip(row + d, 0, height - 1), cols] = rgb
    return img


class PolarPanel:
    def __init__(self, app) -> None:
        self.app = app
        gui = app.server.gui
        with gui.add_folder("Polar occupancy + RDM"):
            self.gui_enabled = gui.add_checkbox("Show polar view", True)
            self.gui_image = gui.add_image(np.zeros((200, 360, 3), np.uint8), label="angle -180°…180° · range 0 m (bottom) … top",
                                           format="jpeg")
            self.gui_note = gui.add_html(NOTE)

    def update(self, r) -> None:
        if not self.gui_enabled.value:
            return
        pol = self.app.pipeline.polar(r)
        if pol is None:
            set_content(self.gui_note, "(inference off: no occupancy map)")
            return
        key = (r.index, r.params)
        if key == getattr(self, "_shown", None):
            return
        self._shown = key
        polar, angles, bin_m = pol
        self.gui_image.image = polar_image(polar, angles, bin_m, r.rdm_pred, r.rdm_target)
        set_content(self.gui_note, NOTE)
