"""Thresholds: RCS cutoff, accumulation window, minimum detections per label, filter range, p_occ,
the free / occupied split, per-class score thresholds; reset to the paper's defaults."""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

from core.config import Config
from core.types import CLASS_NAMES
from radarviz.inference import SCORE_FLOOR

if TYPE_CHECKING:
    from radarviz.app import App


class ThresholdsPanel:
    def __init__(self, app: App) -> None:
        self.app = app
        gui = app.server.gui
        c = app.params.config
        with gui.add_folder("Radar input"):
            self.gui_rcs = gui.add_slider("RCS cutoff (dBsm)", -60.0, 10.0, 1.0, c.accum.rcs_min_dbsm)
            self.gui_window = gui.add_slider("Accumulation window (s)", 0.1, 1.0, 0.05, c.accum.window_s)
        with gui.add_folder("Label propagation"):
            self.gui_min_det = gui.add_slider("Min detections per label", 0, 20, 1, c.labels.min_radar_points)
            self.gui_range = gui.add_slider("Filter range (m)", 10.0, 100.0, 5.0, c.labels.filter_range_m)
        with gui.add_folder("Free space"):
            self.gui_p_occ = gui.add_slider("p_occ (RDM)", 0.05, 0.95, 0.05, c.model.p_occ)
            self.gui_free = gui.add_slider("Free below", 0.05, 0.5, 0.05, c.model.free_split[0])
            self.gui_occ = gui.add_slider("Occupied above", 0.5, 0.95, 0.05, c.model.free_split[1])
        with gui.add_folder("Detection scores"):
            self.gui_scores = [gui.add_slider(f"{name} score", SCORE_FLOOR, 0.95, 0.05, c.model.score_thresholds[k])
                               for k, name in enumerate(CLASS_NAMES)]
        self.gui_reset = gui.add_button("Reset to paper defaults")

        self.gui_rcs.on_update(lambda _e: app.update_config("accum", rcs_min_dbsm=float(self.gui_rcs.value)))
        self.gui_window.on_update(lambda _e: app.update_config("accum", window_s=float(self.gui_window.value)))
        self.gui_min_det.on_update(lambda _e: app.update_config("labels", min_radar_points=int(self.gui_min_det.value)))
        self.gui_range.on_update(lambda _e: app.update_config("labels", filter_range_m=float(self.gui_range.value)))
        self.gui_p_occ.on_update(lambda _e: app.update_config("model", p_occ=float(self.gui_p_occ.value)))
        split = lambda _e: app.update_config("model", free_split=(float(self.gui_free.value), float(self.gui_occ.value)))
        self.gui_free.on_update(split)
        self.gui_occ.on_update(split)
        scores = lambda _e: app.update_config("model", score_thresholds=tuple(float(s.value) for s in self.gui_scores))
        for s in self.gui_scores:
            s.on_update(scores)
        self.gui_reset.on_click(lambda _e: self.reset())

    def slider(self, name: str) -> Any | None:
        """The slider of config parameter ``name`` ("accum.rcs_min_dbsm", "model.score_thresholds.vehicle",
        ...), or None for a parameter without one."""
        if name.startswith("model.score_thresholds."):
            cls = name.rsplit(".", 1)[1]
            return self.gui_scores[CLASS_NAMES.index(cls)] if cls in CLASS_NAMES else None
        return {"accum.rcs_min_dbsm": self.gui_rcs, "accum.window_s": self.gui_window,
                "labels.min_radar_points": self.gui_min_det, "labels.filter_range_m": self.gui_range,
                "model.p_occ": self.gui_p_occ}.get(name)

    def reset(self) -> None:
        """Paper values (core.config defaults); each assignment goes through its slider callback."""
        d = Config()
        self.gui_rcs.value = d.accum.rcs_min_dbsm
        self.gui_window.value = d.accum.window_s
        self.gui_min_det.value = d.labels.min_radar_points
        self.gui_range.value = d.labels.filter_range_m
        self.gui_p_occ.value = d.model.p_occ
        self.gui_free.value, self.gui_occ.value = d.model.free_split
        for s, v in zip(self.gui_scores, d.model.score_thresholds):
            s.value = max(v, SCORE_FLOOR)
