"""The radar BEV raster (the network's input) as a textured ground plane, one channel at a time."""

from __future__ import annotations

import numpy as np

from radarviz.colors import DOPPLER_MAP
from radarviz.handles import set_content
from radarviz.layers import colors
from radarviz.layers.base import Layer

CHANNELS = ("doppler", "elevation", "rcs", "azimuth", "age", "count")
_CMAP = {"doppler": DOPPLER_MAP, "elevation": "viridis", "rcs": "turbo", "azimuth": "turbo", "age": "magma",
         "count": "viridis"}


class BevLayer(Layer):
    name, title = "bev", "BEV raster"
    color_modes = CHANNELS
    default_opacity = 0.9
    on_ground = True

    def build_gui(self, gui) -> None:
        self.gui_bar = gui.add_image(colors.colorbar(DOPPLER_MAP), label="colour bar", format="png")
        self.gui_range = gui.add_markdown("")
        self.handle = None

    def inputs(self, r) -> tuple:
        return (r.features, r.count, r.params.config.norm)

    def image(self, r) -> np.ndarray:
        """(H,W,4) RGBA of the chosen channel; empty pixels transparent (only occupied pixels coloured:
        the raster is sparse)."""
        ch = self.color_by or "doppler"
        rr, cc = np.nonzero(r.count > 0)
        if ch == "count":
            v, lo, hi = r.count[rr, cc].astype(np.float32), 0.0, max(4.0, float(r.count.max(initial=0)))
        else:
            v, lo, hi = r.features[CHANNELS.index(ch)][rr, cc], 0.0, 1.0
        img = np.zeros(r.count.shape + (4,), np.uint8)
        img[rr, cc, :3] = colors.colormap(v, _CMAP[ch], lo, hi)
        img[rr, cc, 3] = int(255 * self.opacity)
        return img

    def render(self, r) -> None:
        ch = self.color_by or "doppler"
        self.show_picture(r, self.image(r))
        if getattr(self, "_bar_ch", None) != ch:
            self.gui_bar.image = colors.colorbar(_CMAP[ch])
            self._bar_ch = ch
        norm = r.params.config.norm
        span = {"doppler": norm.doppler, "elevation": norm.elevation, "rcs": norm.rcs, "azimuth": norm.azimuth,
                "age": norm.age}.get(ch, (0, max(4, int(r.count.max()))))
        unit = {"doppler": "m/s", "elevation": "rad", "rcs": "dBsm", "azimuth": "rad", "age": "s", "count": "detections"}
        set_content(self.gui_range, f"{ch}: {span[0]:g} … {span[1]:g} {unit[ch]}")
