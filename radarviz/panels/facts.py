"""Frame facts: detections before and after the RCS cut, labels kept and dropped by reason, predicted boxes."""

from __future__ import annotations

import numpy as np

from core.types import CLASS_NAMES
from radarviz.layers.colors import REASON_NAMES
from radarviz.panels import set_content


class FactsPanel:
    def __init__(self, app) -> None:
        self.app = app
        with app.server.gui.add_folder("Frame facts"):
            self.gui_md = app.server.gui.add_markdown("")

    @staticmethod
    def text(r) -> str:
        n_all, n_kept = len(r.radar_all), int(np.count_nonzero(r.kept))
        lines = [f"Detections before cutoff: **{n_all}**", f"Detections after cutoff: **{n_kept}**",
                 f"LiDAR points: {len(r.frame.lidar)}"]
        boxes = r.labels
        lines.append(f"Labels: **{len(boxes)}**")
        if r.prop is not None and len(boxes):
            reason = np.asarray(r.prop.reason, int)
            for code, name in enumerate(REASON_NAMES):
                k = int(np.count_nonzero(reason == code))
                if k:
                    lines.append(f"- {name}: {k}")
        if r.preds is None:
            lines.append("Predicted boxes: (inference off)")
        else:
            per = ", ".join(f"{n} {int(np.count_nonzero(r.preds.label == k))}" for k, n in enumerate(CLASS_NAMES))
            lines.append(f"Predicted boxes: **{len(r.preds)}** ({per})")
        return "  \n".join(lines)

    def update(self, r) -> None:
        set_content(self.gui_md, self.text(r))
