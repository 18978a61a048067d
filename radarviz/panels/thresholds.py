"""Thresholds: one slider per tunable of :data:`core.tunables.TUNABLES` (RCS cutoff, accumulation
window, minimum detections per label, filter range, p_occ, the free / occupied split, per-class score
thresholds), in the registry's folders and order; reset to the paper's defaults.

Anything else that sets a tunable publishes THRESHOLDS_CHANGED (radarviz.events) and the sliders
follow. A slider's callback sets its tunable in the app's config (``core.tunables.config_with``); a value the
config refuses (the split's free entry above its occupied one) is put back and said so."""

from __future__ import annotations

from typing import Any

from core.config import Config
from core.errors import DataError
from core.tunables import TUNABLES, config_with, value_of, values_of, with_values
from radarviz.context import AppContext
from radarviz.events import THRESHOLDS_CHANGED


class ThresholdsPanel:
    def __init__(self, app: AppContext) -> None:
        self.app = app
        gui = app.server.gui
        c = app.params.config
        self.sliders: dict[str, Any] = {}
        folders: dict[str, list[str]] = {}
        for name, t in TUNABLES.items():
            folders.setdefault(t.folder, []).append(name)
        for folder, names in folders.items():
            with gui.add_folder(folder):
                for name in names:
                    t = TUNABLES[name]
                    v = min(max(value_of(c, name), t.lo), t.hi)
                    self.sliders[name] = gui.add_slider(t.slider_label(), t.lo, t.hi, t.step, v)
        self.gui_reset = gui.add_button("Reset to paper defaults")
        for name, h in self.sliders.items():
            h.on_update(lambda _e, name=name: self._moved(name))
        self.gui_reset.on_click(lambda _e: self.reset())
        app.events.subscribe(THRESHOLDS_CHANGED, self.show)  # set elsewhere (the sweep's "Apply best")

    def _moved(self, name: str) -> None:
        h = self.sliders[name]
        value = TUNABLES[name].kind(h.value)
        cur = self.app.params.config
        if value_of(cur, name) == value:
            return
        try:
            new = config_with(cur, name, value)
        except DataError as e:
            self.app.notify("Threshold not set", str(e))
            h.value = value_of(cur, name)
            return
        self.app.set_config(new)

    def slider(self, name: str) -> Any | None:
        """The slider of tunable ``name`` ("accum.rcs_min_dbsm", "model.score_thresholds.vehicle", ...),
        or None for a name without one."""
        return self.sliders.get(name)

    def reset(self) -> None:
        """Paper values (core.config defaults) as one config change; the sliders follow."""
        d = Config()
        self.app.set_config(with_values(self.app.params.config, values_of(d)))
        self.show(d)

    def show(self, config: Config) -> None:
        """Move every slider to ``config``'s value (clamped to its range); for a value within the range the
        slider's callback finds the app's config already there and sets nothing."""
        for name, h in self.sliders.items():
            t = TUNABLES[name]
            h.value = min(max(value_of(config, name), t.lo), t.hi)
