"""The ego vehicle (a trimesh mesh), range rings at the paper's range-bin edges and a scale bar."""

from __future__ import annotations

import numpy as np

from radarviz.assets.ego import ego_mesh
from radarviz.layers.base import Layer
from radarviz.layers.draw import polyline_segments, update_ribbon

RING_RADII_M = (10.0, 25.0, 40.0, 70.0, 100.0)  # the evaluation's range bins


class EgoLayer(Layer):
    name, title = "ego", "Ego vehicle"
    default_visible = True

    def build_gui(self, gui) -> None:
        self.mesh = self.scene.add_mesh_trimesh(f"/{self.name}/mesh", ego_mesh())

    def inputs(self, r) -> tuple:
        return ()

    def render(self, r) -> None:
        pass  # static in the rig frame


class RingsLayer(Layer):
    name, title = "rings", "Range rings"
    color_modes = ()

    def build_gui(self, gui) -> None:
        t = np.linspace(0, 2 * np.pi, 121)[:-1]
        segs = [polyline_segments(np.c_[np.cos(t), np.sin(t)] * rad, 0.05) for rad in RING_RADII_M]
        # flat ribbons, not fat lines: see layers/draw.py (software WebGL pays per line segment)
        self.rings = update_ribbon(self.scene, None, f"/{self.name}/rings", np.concatenate(segs), (110, 110, 110),
                                   0.3)
        for rad in RING_RADII_M:
            self.scene.add_label(f"/{self.name}/label_{int(rad)}", f"{rad:g} m",
                                 position=(rad * 0.7071, -rad * 0.7071, 0.1), font_screen_scale=0.6)
        # scale bar: 10 m across the screen (along -y), bottom left of the top-down view
        x0, y0 = -92.0, 95.0
        bar = np.array([[[x0, y0, 0.1], [x0, y0 - 10, 0.1]], [[x0 - 1, y0, 0.1], [x0 + 1, y0, 0.1]],
                        [[x0 - 1, y0 - 10, 0.1], [x0 + 1, y0 - 10, 0.1]]], np.float32)
        self.bar = update_ribbon(self.scene, None, f"/{self.name}/scale_bar", bar, (0, 0, 0), 0.6)
        self.scene.add_label(f"/{self.name}/scale_label", "10 m", position=(x0 + 1.5, y0 - 5, 0.1),
                             font_screen_scale=0.7, anchor="bottom-center")

    def inputs(self, r) -> tuple:
        return ()

    def render(self, r) -> None:
        pass
