"""Views: top-down (default), chase camera behind the ego, free orbit; export the current view as PNG."""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np

VIEWS = {
    "Top-down": ((-0.5, 0.0, 140.0), (0.0, 0.0, 0.0)),
    "Chase": ((-18.0, 0.0, 8.0), (15.0, 0.0, 0.0)),
    "Orbit": ((-45.0, -45.0, 40.0), (0.0, 0.0, 0.0)),
}


def encode_png(img: np.ndarray) -> bytes:
    import cv2

    ok, buf = cv2.imencode(".png", np.ascontiguousarray(img[..., ::-1]))
    return buf.tobytes()


class ViewsPanel:
    def __init__(self, app) -> None:
        self.app = app
        gui = app.server.gui
        with gui.add_folder("View"):
            self.gui_view = gui.add_button_group("Camera", tuple(VIEWS))
            self.gui_export = gui.add_button("Export BEV PNG")
            self.gui_status = gui.add_markdown("")

        @self.gui_view.on_click
        def _(e) -> None:
            self.set_view(e.client, str(self.gui_view.value))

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

    def export(self, client, size: int = 1024) -> Path | None:
        """The tab's current view as rendered by its browser -> PNG under the session's reports/, and
        offered as a download."""
        img = client.get_render(size, size, transport_format="png")
        data = encode_png(img[..., :3])
        r = self.app.last_result
        name = f"bev_frame{r.index if r else 0:04d}_{time.strftime('%Y%m%d-%H%M%S')}.png"
        out = None
        if self.app.session is not None:
            out = self.app.session.reports_dir / name
            out.parent.mkdir(parents=True, exist_ok=True)
            out.write_bytes(data)
            self.gui_status.content = f"saved {out}"
        client.send_file_download(name, data)
        return out
