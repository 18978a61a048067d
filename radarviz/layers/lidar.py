"""LiDAR points coloured by height or by ground / not ground."""

from __future__ import annotations

import numpy as np

from radarviz import colors as palette
from radarviz.layers import colors
from radarviz.layers.base import Layer
from radarviz.layers.draw import update_points

DEFAULT_MAX_POINTS = 15000


class LidarLayer(Layer):
    name, title = "lidar", "LiDAR points"
    color_modes = ("height", "ground")
    default_opacity = 0.7

    def build_gui(self, gui) -> None:
        # 15 000 by default (every 4th point of the demo's 55 000): in software WebGL each 1 000 points
        # cost ~1 ms of every frame (30 000: +35 ms, 15 000: +20 ms; viser 1.1.1, SwiftShader)
        self.gui_max = gui.add_slider("Max points shown", 5000, 200000, 5000, DEFAULT_MAX_POINTS)
        self.gui_max.on_update(lambda _e: self.changed())
        self.points = None
        self.n_drawn = 0

    def inputs(self, r) -> tuple:
        return (r.frame, r.ground)

    def render(self, r) -> None:
        xyz = r.frame.lidar.xyz
        if self.color_by == "ground":
            rgb = np.where(r.ground[:, None], np.array(palette.LIDAR_GROUND, np.uint8),
                           np.array(palette.LIDAR_OBJECT, np.uint8))
        else:
            rgb = colors.colormap(xyz[:, 2], "viridis", -1.0, 3.0)
        step = int(np.ceil(len(xyz) / max(int(self.gui_max.value), 1)))
        if step > 1:  # a regular stride keeps every ring's shape; the browser draws a fraction
            xyz, rgb = xyz[::step], rgb[::step]
        self.n_drawn = len(xyz)
        if len(xyz) == 0:
            xyz, rgb = np.zeros((1, 3), np.float32), np.full((1, 3), 255, np.uint8)
        self.points = update_points(self.scene, self.points, f"/{self.name}/points", xyz.astype(np.float32),
                                    colors.fade(rgb, self.opacity), point_size=0.15, point_shape="square",
                                    precision="float16")  # rig frame, |x| <= ~100 m: 6 cm steps at most
