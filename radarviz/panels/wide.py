"""Wide modals: the evaluation report, its plots and the evidence histograms opened as wide as the
window, where the 380 px side panel wraps a report's columns one word a line and draws a histogram a
few bars wide.

viser 1.1.1's modal is Mantine's 440 px one; the page's own CSS, scoped by ``:has()`` to the modal that
holds a marker class, widens it (as the review queue's modal does, radarviz.panels.review_modal) and
lets its tables use the width. One modal per client: opening another replaces it.
"""

from __future__ import annotations

from typing import Any, Callable

import viser

__all__ = ["WideModal", "wide_css", "WIDE_PX", "WIDE_PLOT_HEIGHT"]

WIDE_PX = 1360  # the modal's width on a large screen (96 % of the window below that)
WIDE_PLOT_HEIGHT = 380  # px: a plot's height in a wide modal (the side panel draws them 220 px high)


def wide_css(marker: str, width_px: int = WIDE_PX) -> str:
    """The page CSS that widens the modal holding ``<div class="{marker}">`` (and that div)."""
    scope = f".mantine-Modal-content:has(.{marker})"
    return (f"<style>{scope}{{flex:0 0 min({width_px}px,96vw)!important;max-width:96vw!important}}"
            f"{scope} table{{width:100%;font-size:0.9em}}{scope} th,{scope} td{{white-space:nowrap;"
            f"padding:2px 8px}}{scope} img{{max-width:100%;height:auto}}</style>"
            f'<div class="{marker}"></div>')


class WideModal:
    """The wide modal of each client (client id -> its open modal), marked with class ``marker``."""

    def __init__(self, marker: str) -> None:
        self.marker = marker
        self.modals: dict[int, Any] = {}

    def open(self, client: Any, title: str, build: Callable[[Any], None]) -> None:
        """A new wide modal ``title`` for ``client`` (replacing one open): ``build(gui)`` adds its
        contents with the client's gui API, a Close button ends it."""
        if client is None:
            return
        self.close(client)
        gui = client.gui
        with gui.add_modal(title) as modal:
            self.modals[client.client_id] = modal
            gui.add_html(wide_css(self.marker))
            build(gui)
            gui.add_button("Close", icon=viser.Icon.X).on_click(lambda e: self.close(e.client))

    def close(self, client: Any) -> None:
        m = self.modals.pop(client.client_id, None) if client is not None else None
        if m is not None:
            m.close()
