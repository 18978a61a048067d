"""The free-space target in the paper's Fig. 2 colours (free black, occupied white, unobserved light
grey, partially observed dark grey) as a ground plane."""

from __future__ import annotations

from radarviz.layers import colors
from radarviz.layers.base import Layer


class FreespaceLayer(Layer):
    name, title = "freespace", "Free-space target"
    default_visible = False
    default_opacity = 0.3  # under the points: a wash, not a cover (the ground is drawn below everything)
    on_ground = True

    def build_gui(self, gui) -> None:
        self.handle = None

    def inputs(self, r) -> tuple:
        return (r.target,)

    def render(self, r) -> None:
        self.show_picture(r, colors.rgba(colors.FREESPACE_COLORS[r.target], self.opacity))
