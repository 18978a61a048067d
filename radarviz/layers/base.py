"""Layer base: one overlay with its own GUI folder (visibility, colour-by, opacity) and scene root.

A layer draws only what the pipeline computed (``draw(result)``); its controls just record the
choice and ask the app for a redraw. A layer sees the app as a :class:`radarviz.context.LayerContext`. What a session keeps of a layer (state.toml ``[layers.<name>]``)
is declared once, by :meth:`Layer.setting_types`; :meth:`Layer.settings` writes exactly those keys and
the state check reads them, so what the app writes it reads back. All of a layer's scene nodes live under ``/<name>`` so hiding
the root hides everything it drew.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

from radarviz.context import LayerContext
from radarviz.events import LAYER_CHANGED

if TYPE_CHECKING:
    from radarviz.pipeline import FrameResult

__all__ = ["Layer"]


class Layer:
    name: str = "layer"  # scene root /name
    title: str = "Layer"  # GUI folder title; the checkbox is "Show <title>" (same spelling)
    color_modes: tuple[str, ...] = ()
    default_visible: bool = False  # the default view: radar points, label boxes, predictions, RDM, ego
    default_opacity: float = 1.0
    on_ground: bool = False  # a raster: drawn through app.ground (one composited texture)
    # more kept settings: key -> bool (a checkbox ``gui_<key>`` the layer builds in build_gui)
    extra_settings: dict[str, type] = {}

    def __init__(self, app: LayerContext) -> None:
        self.app = app
        self.server = app.server
        self.scene = app.server.scene
        saved = app.layer_settings(self.name)  # what the session had (state.toml), else the defaults
        self.saved = saved  # build_gui reads its extra settings from here
        visible = bool(saved.get("visible", self.default_visible))
        color = saved.get("color_by") if saved.get("color_by") in self.color_modes else None
        self.root = self.scene.add_frame(f"/{self.name}", show_axes=False, visible=visible)
        gui = app.server.gui
        with gui.add_folder(self.title, expand_by_default=False):
            self.gui_visible = gui.add_checkbox(f"Show {self.title}", visible)
            self.gui_color = (gui.add_dropdown("Colour by", self.color_modes,
                                               initial_value=color or self.color_modes[0])
                              if self.color_modes else None)
            self.gui_opacity = gui.add_slider("Opacity", 0.0, 1.0, 0.05,
                                              float(saved.get("opacity", self.default_opacity)))
            self.build_gui(gui)
        for h in (self.gui_visible, self.gui_color, self.gui_opacity):
            if h is not None:
                h.on_update(lambda _e: self.changed())

    @classmethod
    def modes_of(cls, sequence: Any) -> tuple[str, ...]:
        """The colour modes this layer offers for ``sequence`` (what a saved state may name)."""
        return cls.color_modes

    def changed(self) -> None:
        """This layer's own look changed: redraw only it (from the result on screen); the legend hears
        of it (LAYER_CHANGED)."""
        self.invalidate()
        self.app.request_redraw(layer=self)
        self.app.events.publish(LAYER_CHANGED, self)

    @classmethod
    def setting_types(cls, sequence: Any = None) -> dict[str, Any]:
        """What state.toml keeps of this layer: key -> bool, float (opacity, in [0, 1]) or the tuple of
        allowed strings (the colour modes it offers for ``sequence``, :meth:`modes_of`)."""
        out: dict[str, Any] = {"visible": bool, "opacity": float}
        modes = cls.modes_of(sequence)
        if modes:
            out["color_by"] = tuple(modes)
        out.update(cls.extra_settings)
        return out

    def settings(self) -> dict[str, Any]:
        """This layer's kept settings now (the keys of :meth:`setting_types`)."""
        out: dict[str, Any] = {"visible": self.visible, "opacity": self.opacity}
        if self.color_modes:
            out["color_by"] = str(self.gui_color.value) if self.gui_color is not None else self.color_modes[0]
        for key, tp in self.extra_settings.items():
            out[key] = tp(getattr(self, f"gui_{key}").value)
        return out

    # -- what subclasses provide -------------------------------------------------------------
    def build_gui(self, gui: Any) -> None:
        """Extra controls (inside this layer's folder)."""

    def render(self, r: "FrameResult") -> None:
        """Draw result r (only called while visible, inside server.atomic())."""
        raise NotImplementedError

    # -- used by the app -----------------------------------------------------------------------
    @property
    def visible(self) -> bool:
        return bool(self.gui_visible.value)

    @property
    def color_by(self) -> str | None:
        return None if self.gui_color is None else str(self.gui_color.value)

    @property
    def opacity(self) -> float:
        return float(self.gui_opacity.value)

    def inputs(self, r: "FrameResult") -> tuple:
        """The parts of a result this layer draws (cached pipeline objects, compared by identity);
        when they and the layer's controls are unchanged, the layer sends nothing."""
        return (r,)

    def controls(self) -> tuple:
        return tuple(getattr(self, n).value for n in sorted(vars(self))
                     if n.startswith("gui_") and hasattr(getattr(self, n), "value"))

    def draw(self, r: "FrameResult") -> None:
        vis = self.visible
        if self.root.visible != vis:
            self.root.visible = vis
        if not vis:
            self._drawn_key = None
            if self.on_ground:
                self.app.ground.set(self.name, None)
            return
        key = (self.inputs(r), self.controls())
        if _same(key, getattr(self, "_drawn_key", None)):
            return
        self.render(r)
        self._drawn_key = key

    def invalidate(self) -> None:
        """Draw again on the next draw even if the inputs look the same."""
        self._drawn_key = None

    def show_picture(self, r: "FrameResult", rgba) -> None:
        """A raster layer's picture (H,W,4) on the shared ground texture (None: nothing)."""
        self.app.ground.set(self.name, rgba, r.params.config.grid.extent_m)


def _same(a, b) -> bool:
    """Structural equality where arrays and records compare by identity (they come from caches)."""
    if a is b:
        return True
    if isinstance(a, tuple) and isinstance(b, tuple):
        return len(a) == len(b) and all(_same(x, y) for x, y in zip(a, b))
    if isinstance(a, (int, float, str, bool, type(None), frozenset)) and type(a) is type(b):
        return a == b
    return False
