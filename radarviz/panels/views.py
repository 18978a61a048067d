"""Views: top-down on the ego at a chosen range (default ±50 m, "Fit range"), chase camera behind the
ego, free orbit; export the current view as a PNG figure with the legend and a frame / time stamp
(radarviz.view_figure).

Camera positions are in the rig frame (x forward, y left, z up, metres). The top-down camera looks
straight down with +x up on the screen; its height is chosen so that ±range fits the shorter side of
the canvas at the browser's vertical field of view.
"""

from __future__ import annotations

import math
import time
from pathlib import Path

import numpy as np

from radarviz.panels import keep_in_reports
from radarviz.panels.legend import shown_entries
from radarviz.view_figure import ViewStamp, view_png

__all__ = ["ViewsPanel", "VIEWS", "FIT_RANGES_M", "DEFAULT_RANGE_M", "DEFAULT_FOV_RAD", "topdown_camera"]

FIT_RANGES_M = (25, 50, 75, 100)
DEFAULT_RANGE_M = 50
DEFAULT_FOV_RAD = math.radians(75.0)  # viser's initial vertical field of view


def topdown_camera(range_m: float, fov_rad: float = DEFAULT_FOV_RAD, aspect: float = 1.0
                   ) -> tuple[tuple[float, float, float], tuple[float, float, float], tuple[float, float, float]]:
    """(position, look_at, up) of a top-down camera over the ego that shows ±range_m on the canvas's
    shorter side (aspect = width / height)."""
    height = float(range_m) / (math.tan(fov_rad / 2) * min(1.0, aspect))
    return (-0.005 * height, 0.0, height), (0.0, 0.0, 0.0), (0.0, 0.0, 1.0)


VIEWS = {
    "Top-down": topdown_camera(DEFAULT_RANGE_M)[:2],
    "Chase": ((-18.0, 0.0, 8.0), (15.0, 0.0, 0.0)),
    "Orbit": ((-45.0, -45.0, 40.0), (0.0, 0.0, 0.0)),
}


class ViewsPanel:
    def __init__(self, app) -> None:
        self.app = app
        gui = app.server.gui
        with gui.add_folder("View"):
            self.gui_view = gui.add_button_group("Camera", tuple(VIEWS))
            self.gui_range = gui.add_button_group("Fit range", tuple(f"±{r} m" for r in FIT_RANGES_M))
            self.gui_export = gui.add_button("Export view PNG")
            self.gui_status = gui.add_markdown("")

        @self.gui_view.on_click
        def _(e) -> None:
            self.set_view(e.client, str(self.gui_view.value))

        @self.gui_range.on_click
        def _(e) -> None:
            self.fit_range(e.client, float(str(self.gui_range.value).strip("±m ")))

        @self.gui_export.on_click
        def _(e) -> None:
            self.export(e.client)

    @staticmethod
    def set_view(client, name: str) -> None:
        pos, look = VIEWS[name]
        with client.atomic():
            client.camera.up_direction = (0.0, 0.0, 1.0)
            client.camera.position = pos
            client.camera.look_at = look

    @staticmethod
    def fit_range(client, range_m: float) -> None:
        """Top-down over the ego showing ±range_m in this tab's canvas."""
        cam = client.camera
        fov = float(cam.fov) if cam.fov else DEFAULT_FOV_RAD
        aspect = (cam.image_width / cam.image_height) if cam.image_height else 1.0
        pos, look, up = topdown_camera(range_m, fov, aspect)
        with client.atomic():
            cam.up_direction = up
            cam.position = pos
            cam.look_at = look

    def export(self, client, size: int = 1024) -> Path | None:
        """The tab's current view as rendered by its browser, as a figure with the legend of the layers
        shown and a stamp (radarviz.view_figure) -> PNG under the session's reports/, and offered as a
        download."""
        img = client.get_render(size, size, transport_format="png")  # RGBA, transparent background
        r = self.app.last_result
        data = view_png(img, shown_entries(self.app.layers), self.stamp(r))
        name = f"view_frame{r.index if r else 0:04d}_{time.strftime('%Y%m%d-%H%M%S')}.png"
        out = keep_in_reports(self.app.session, name, data)
        if out is not None:
            self.gui_status.content = f"saved {out}"
        client.send_file_download(name, data)
        return out

    def stamp(self, r) -> ViewStamp:
        """The stamp of the figure of result ``r`` (the frame drawn; None before the first draw)."""
        app = self.app
        seq = app.pipeline.seq if app.pipeline is not None else None
        times = np.asarray(seq.times, np.float64) if seq is not None else np.zeros(0)
        t0 = float(times[0]) if len(times) else 0.0
        t = (float(r.t) if r is not None else t0) - t0  # s since the sequence's first frame
        ckpt = r.params.checkpoint if r is not None and r.params.inference else None
        session = app.session.name if app.session is not None else ""
        return ViewStamp(session, r.index if r is not None else 0, len(times), t,
                         Path(str(ckpt)).name if ckpt else "", time.time())
