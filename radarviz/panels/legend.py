"""The legend: always visible above the tabs, one row per layer shown (exactly those; a layer with a
``listed`` property only while it is true), with its colour
swatches or colour bar (radarviz.colors.legend_entries). It hears of each layer's visibility and
"colour by" changes directly (the LAYER_CHANGED event), so a toggle updates it without a full redraw.

Each row is ``<div data-layer="NAME">``; the whole legend is ``<div data-rv-legend>`` (browser tests
read the layers listed from these attributes).
"""

from __future__ import annotations

import html
import threading
from typing import Any, Iterable

from radarviz.colors import LegendEntry, css, gradient_css, legend_entries
from radarviz.context import AppContext
from radarviz.events import LAYER_CHANGED

__all__ = ["LegendPanel", "legend_html", "shown_entries", "PANEL_CSS"]

# The tab bar is one row: tabs show their names only (no icons), in a compact size, and never wrap;
# with more tabs than fit, the bar scrolls sideways instead of growing rows, so the panel keeps its
# layout whatever the tab (viser 1.1.1 has no API for tab styles; these rules apply to the page).
PANEL_CSS = (
    "<style>"
    "[role=tablist]{flex-wrap:nowrap !important;overflow-x:auto;overflow-y:hidden;scrollbar-width:thin}"
    "[role=tab]{flex-shrink:0;padding-left:5px !important;padding-right:5px !important;font-size:11px !important}"
    "[role=tab]>*:first-child:not(:last-child){display:none !important}"
    "</style>"
)


def _swatch(name: str, rgb) -> str:
    return (f'<span style="white-space:nowrap;margin-right:6px"><span style="display:inline-block;width:10px;'
            f'height:10px;border-radius:2px;vertical-align:-1px;margin-right:3px;background:{css(rgb)}"></span>'
            f"{html.escape(name)}</span>")


def _bar(cmap: str, lo: str, hi: str) -> str:
    return (f'<span style="white-space:nowrap">{html.escape(lo)} <span style="display:inline-block;width:80px;'
            f'height:9px;vertical-align:-1px;background:{gradient_css(cmap)}"></span> {html.escape(hi)}</span>')


def shown_entries(layers: Iterable[Any]) -> list[LegendEntry]:
    """The legend of the app's layers as shown now: one entry per visible layer (a layer may say it has
    nothing to key right now, ``listed`` False: checkpoint B's layer without a B chosen), in their order,
    keyed by each one's "colour by" choice. The legend panel and "Export view" both read it."""
    layers = list(layers)
    shown = [layer.name for layer in layers if layer.visible and getattr(layer, "listed", True)]
    return legend_entries(shown, {layer.name: layer.color_by for layer in layers})


def legend_html(entries: list[LegendEntry]) -> str:
    """The legend's HTML for ``entries`` (one <div data-layer> per entry)."""
    rows = []
    for e in entries:
        key = (_bar(*e.bar) if e.bar is not None else "") + "".join(_swatch(n, c) for n, c in e.swatches)
        rows.append(f'<div data-layer="{html.escape(e.layer)}" style="margin:1px 0"><b>{html.escape(e.title)}</b>'
                    f"{': ' if key else ''}{key}</div>")
    if not rows:
        rows.append('<div style="opacity:0.7">no layer shown</div>')
    return (PANEL_CSS + '<div data-rv-legend style="font-size:0.78em;line-height:1.35;padding:2px 0 4px 0">'
            + "".join(rows) + "</div>")


class LegendPanel:
    """Built where the legend should appear (above the tab group); follows ``app.layers`` (LAYER_CHANGED)."""

    def __init__(self, app: AppContext) -> None:
        self.app = app
        self._lock = threading.Lock()
        self.gui_html = app.server.gui.add_html(legend_html([]))
        self.entries: list[LegendEntry] = []
        app.events.subscribe(LAYER_CHANGED, lambda _layer: self.refresh())
        self.hook_layers()

    def hook_layers(self) -> None:
        """Show the layers there are now (call again after adding layers; their changes arrive as events)."""
        self.refresh()

    def refresh(self) -> None:
        entries = shown_entries(self.app.layers)
        with self._lock:
            if entries == self.entries:
                return
            self.entries = entries
            self.gui_html.content = legend_html(entries)

    @property
    def layers_listed(self) -> list[str]:
        return [e.layer for e in self.entries]

    def update(self, r) -> None:
        self.refresh()
