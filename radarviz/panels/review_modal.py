"""The Review tab's full-width queue: one row per group in a modal as wide as the window.

viser's modal is Mantine's 440 px one, so the page's own CSS, scoped by ``:has()`` to the modal that
holds the marker class, widens it; a row's button (the group's worst frame) calls ``on_pick`` with the
row and the client, which shows that frame and closes the modal.
"""

from __future__ import annotations

from typing import Any, Callable

import viser

from core.review import ReviewItem

__all__ = ["QueueModal", "MODAL_PAGE", "frames_text", "group_text"]

MODAL_PAGE = 20  # groups per page of the full-width queue
# the queue's modal spans the window (viser's modal is Mantine's 440 px "md" one): the page's own CSS,
# scoped by :has() to the modal that holds the marker class
MODAL_CSS = ('<style>.mantine-Modal-content:has(.rv-queue){flex:0 0 min(1360px,96vw)!important;'
             'max-width:96vw!important}.mantine-Modal-content:has(.rv-queue) button{height:auto;min-height:2.2em}'
             '.mantine-Modal-content:has(.rv-queue) button span{white-space:normal;text-align:left}'
             '.mantine-Modal-content:has(.rv-queue) .mantine-Button-inner{justify-content:flex-start}</style>'
             '<div class="rv-queue"></div>')


def frames_text(it: ReviewItem) -> str:
    """``frame 12`` or ``frames 3-9, 15 (8 frames)`` of a group."""
    from core.review.merge import frame_ranges

    fs = list(it.frames or (it.frame,))
    return f"frame {fs[0]}" if len(fs) == 1 else f"frames {frame_ranges(fs)} ({len(fs)} frames)"


def group_text(it: ReviewItem) -> str:
    """One line of the full-width queue: what, which object, where, evidence."""
    who = f"track {it.track}" if it.track is not None else ("label " + it.key if it.key else "no label")
    return (f"#{it.rank} · {it.kind.value.replace('_', ' ')} · {it.cls}, {who} · {frames_text(it)}, worst "
            f"{it.frame} · {it.distance_m:.1f} m from the ego · {it.radar_count} radar detections · "
            f"score {it.score:.2f}")


class QueueModal:
    """The queue modal of each client (client id -> its open modal); ``on_pick(row, client)``."""

    def __init__(self, on_pick: Callable[[ReviewItem, Any], None]) -> None:
        self.on_pick = on_pick
        self.modals: dict[int, Any] = {}

    def open(self, clients: list[Any], shown: list[ReviewItem], selected: ReviewItem | None, kind: str,
             page: int = 0) -> None:
        """``shown`` (the filtered queue, best first; ``kind`` its filter) on page ``page`` (MODAL_PAGE
        rows a page) in a new modal for each of ``clients``, replacing one already open."""
        pages = max(1, -(-len(shown) // MODAL_PAGE))
        page = max(0, min(pages - 1, page))
        for c in clients:
            self.close(c)
            with c.gui.add_modal("Review queue") as modal:
                self.modals[c.client_id] = modal
                c.gui.add_html(MODAL_CSS)
                if not shown:
                    c.gui.add_markdown("The queue is empty or not computed yet (Compute review queue).")
                else:
                    c.gui.add_markdown(f"**{len(shown)} objects** ({kind}), best first; page "
                                       f"{page + 1} of {pages}. A row shows its worst frame.")
                for it in shown[page * MODAL_PAGE:(page + 1) * MODAL_PAGE]:
                    b = c.gui.add_button(group_text(it), color="gray" if it is not selected else "pink")
                    b.on_click(lambda e, it=it: self.on_pick(it, getattr(e, "client", None)))
                    c.gui.add_markdown(f"<small>{it.reason}</small>")
                turn = (("Previous page", viser.Icon.ARROW_LEFT, page - 1, page > 0),
                        ("Next page", viser.Icon.ARROW_RIGHT, page + 1, page < pages - 1))
                for label, icon, to, ok in turn:
                    if ok:
                        c.gui.add_button(label, icon=icon).on_click(
                            lambda e, to=to: self.open([e.client], shown, selected, kind, to))
                c.gui.add_button("Close", icon=viser.Icon.X).on_click(lambda e: self.close(e.client))

    def close(self, client: Any) -> None:
        m = self.modals.pop(client.client_id, None) if client is not None else None
        if m is not None:
            m.close()
