"""Polar view of the occupancy probability with the radial distance maps (the paper's Figs. 6 / 7):
angle across, range up, p_occ in red-to-yellow, the predicted RDM in cyan and the target's in green."""

from __future__ import annotations

import numpy as np

from radarviz.layers import colors
from radarviz.panels import set_content


def polar_image(polar: np.ndarray, angles: np.ndarray, bin_m: float, rdm_pred, rdm_target,
                width: int = 360, height: int = 200) -> np.ndarray:
    """(height, width, 3) uint8: columns = angle (-pi..pi, left to right), rows = range (0 at the bottom)."""
    A, B = polar.shape
    ai = (np.arange(width) * A / width).astype(int)
    bi = (np.arange(height) * B / height).astype(int)
    img = colors.colormap(polar[ai][:, bi].T[::-1], "redyellow", 0, 1).copy()  # (height, width, 3)
    max_r = B * bin_m
    for rdm, rgb in ((rdm_target, (0, 220, 80)), (rdm_pred, (0, 230, 255))):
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
            self.gui_note = gui.add_markdown("cyan: predicted RDM · green: target RDM")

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
        set_content(self.gui_note, "cyan: predicted RDM · green: target RDM")
