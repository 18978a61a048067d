"""The free-space target in the paper's Fig. 2 colours (free black, occupied white, unobserved light
grey, partially observed dark grey) as a ground plane."""

from __future__ import annotations

from radarviz.layers import colors
from radarviz.layers.base import Layer
from radarviz.layers.draw import ground_image


class FreespaceLayer(Layer):
    name, title = "freespace", "Free-space target"
    default_visible = False
    default_opacity = 0.6

    def build_gui(self, gui) -> None:
        gui.add_markdown("free **black** · occupied **white** · unobserved light grey · partial dark grey")
        self.handle = None

    def render(self, r) -> None:
        img = colors.rgba(colors.FREESPACE_COLORS[r.target], self.opacity)
        if self.handle is None:
            self.handle = ground_image(self.scene, f"/{self.name}/target", img, r.params.config.grid.extent_m, 0.0)
        else:
            self.handle.image = img
