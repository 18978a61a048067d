"""The Review tab: the ranked queue of labels worth a look, and model-assisted labelling.

"Compute review queue" builds :func:`core.review.review_sequence` over every frame on a background
thread (progress bar; the network stage of each frame is cached in the panel's
:class:`core.review.StageCache` under the key of the config sections that feed it and the checkpoint's
SHA-256). Afterwards the queue follows the app: a changed class threshold or clean-up rule, or a label
edit (any tab, undo / redo too), rebuilds it from the cached stages without the network; a change that
alters the network's input or weights marks it out of date until the next Compute.

Rows (rank, kind, frame, class, distance, score, radar count, reason) are picked in the "Review row"
dropdown, filtered by kind, stepped with Previous / Next row (keys ``[`` and ``]``: viser 1.1.1 has no
key-event API, so a small script in an ``add_html`` element clicks those buttons, as the Labels tab
does for its keys). Picking a row shows its frame, puts every tab's camera above the object (top-down,
45 m up), marks it in the scene (``/review/marker``) and selects its label in the Labels tab
(a LABEL_PICKED event, radarviz.events).

Accepting predictions (each an ordinary journaled add edit, :mod:`radarviz.labelling.accept`): the
row's prediction ("Accept row's prediction": rows without a label that carry a box), every unlabelled
prediction of the frame shown above a score, or the row's prediction followed along its track over
the next N frames (negative: back). "Open queue (full width)" lists the groups in a modal as wide as the
window (one row per object: what, which track, its frames, distance, radar detections, score, the reason
in words); a row's button shows the group's worst frame. "Export queue" writes the queue (``radarviz-review/2``, as
``radarviz review``) into the session's reports folder and offers it as a download.
"""

from __future__ import annotations

import json
import logging
import threading
import time
from pathlib import Path
from typing import Any

import viser

from core.errors import DataError
from core.review import Kind, ReviewItem, StageCache, review_sequence, stage_key, to_document
from radarviz.context import AppContext
from radarviz.events import LABEL_PICKED
from radarviz.panels import keep_in_reports
from radarviz.panels.review_accept import AcceptingMixin
from radarviz.panels.review_modal import QueueModal, frames_text

__all__ = ["ReviewPanel", "row_label", "KEYS_HTML"]

log = logging.getLogger(__name__)

ALL = "all kinds"
NONE = "(none)"
TABLE_ROWS = 10
MAX_DROPDOWN = 500  # rows offered in the dropdown (the best ones; filter by kind for the rest)
CAMERA_HEIGHT_M = 45.0
MARKER_COLOR = (255, 0, 255)
REBUILD_DELAY_S = 0.3  # edits and slider moves come in bursts: rebuild once they settle

KEYS_HTML = (
    '<div style="font-size:0.8em;opacity:0.8">Keys: [ previous row · ] next row</div>'
    '<img src="data:," style="display:none" onerror="'
    "if(!window.__rvReviewKeys){window.__rvReviewKeys=1;document.addEventListener('keydown',function(e){"
    "var t=e.target;if(t&&(t.tagName==='INPUT'||t.tagName==='TEXTAREA'||t.isContentEditable))return;"
    "var name=e.key==='['?'Previous row':(e.key===']'?'Next row':null);if(!name)return;"
    "var b=[...document.querySelectorAll('button')].find(b=>b.textContent.trim()===name);"
    "if(b){b.click();e.preventDefault();}});}"
    '">'
)


def row_label(it: ReviewItem) -> str:
    """The dropdown text of a row (starts with its rank, unique)."""
    return (f"#{it.rank} {it.kind.value} f{it.frame} {it.cls} {it.distance_m:.0f} m "
            f"s{it.score:.2f} n{it.radar_count}")


def _table(items: list[ReviewItem], selected: ReviewItem | None) -> str:
    if not items:
        return ""
    start = 0
    if selected is not None and selected in items:
        start = max(0, items.index(selected) - 2)
    rows = ["| # | finding | frames | dist. (m) | score | radar det. |", "|---|---|---|---|---|---|"]
    for it in items[start:start + TABLE_ROWS]:
        mark = "**" if it is selected else ""
        fs = list(it.frames or (it.frame,))
        rows.append(f"| {mark}{it.rank}{mark} | {it.kind.value.replace('_', ' ')}, {it.cls} | "
                    f"{fs[0] if len(fs) == 1 else f'{len(fs)}: {fs[0]}-{fs[-1]}'} | {it.distance_m:.0f} | "
                    f"{it.score:.2f} | {it.radar_count} |")
    return "\n".join(rows)


class ReviewPanel(AcceptingMixin):
    """The Review tab of the app; ``store`` holds the label edits. A picked row's label key goes out as a
    LABEL_PICKED event (the Labels tab selects it)."""

    def __init__(self, app: AppContext, store) -> None:
        self.app, self.store = app, store
        self.server: viser.ViserServer = app.server
        gui = self.server.gui
        self.cache = StageCache()
        self.items: list[ReviewItem] | None = None
        self.shown: list[ReviewItem] = []
        self.selected: ReviewItem | None = None
        self.builds = 0  # finished builds (tests wait on it)
        self.network_runs = 0  # network stages computed by this panel
        self._lock = threading.RLock()
        self._thread: threading.Thread | None = None
        self._cancel = threading.Event()
        self._built: tuple | None = None  # (key, thresholds, labels config, store version) of self.items
        self._key: str | None = None
        self._rebuild_timer: threading.Timer | None = None
        self._syncing = False
        self.marker = None
        self._closed = False

        self.md_status = gui.add_markdown("The queue is not computed yet.")
        self.btn_compute = gui.add_button("Compute review queue", icon=viser.Icon.LIST_SEARCH)
        self.progress = gui.add_progress_bar(0.0, animated=False)
        self.dd_kind = gui.add_dropdown("Kind", (ALL,) + tuple(k.value for k in Kind), initial_value=ALL)
        self.dd_row = gui.add_dropdown("Review row", (NONE,), initial_value=NONE)
        self.btn_prev = gui.add_button("Previous row", icon=viser.Icon.ARROW_UP)
        self.btn_next = gui.add_button("Next row", icon=viser.Icon.ARROW_DOWN)
        self.md_row = gui.add_markdown("")
        self.md_table = gui.add_markdown("")
        with gui.add_folder("Accept predictions"):
            self.btn_accept = gui.add_button("Accept row's prediction", icon=viser.Icon.CHECK)
            self.num_min_score = gui.add_number("Min score", 0.7, min=0.05, max=1.0, step=0.05)
            self.btn_accept_all = gui.add_button("Accept all in frame above score", icon=viser.Icon.CHECKS)
            self.num_track = gui.add_number("Frames to follow", 10, step=1)
            self.btn_accept_track = gui.add_button("Accept along track", icon=viser.Icon.ROUTE)
            self.md_accept = gui.add_markdown("")
        self.btn_open = gui.add_button("Open queue (full width)", icon=viser.Icon.LAYOUT_LIST)
        self.btn_export = gui.add_button("Export queue", icon=viser.Icon.DOWNLOAD)
        self.html_keys = gui.add_html(KEYS_HTML)

        self.btn_compute.on_click(lambda e: self.compute())
        self.dd_kind.on_update(lambda e: self._refilter())
        self.dd_row.on_update(self._on_row)
        self.btn_prev.on_click(lambda e: self.step(-1, e))
        self.btn_next.on_click(lambda e: self.step(+1, e))
        self.btn_accept.on_click(lambda e: self.accept_row(e))
        self.btn_accept_all.on_click(lambda e: self.accept_all(e))
        self.btn_accept_track.on_click(lambda e: self.accept_track(e))
        self.btn_export.on_click(lambda e: self.export(getattr(e, "client", None)))
        self.btn_open.on_click(lambda e: self.open_queue(getattr(e, "client", None)))
        self.modal = QueueModal(self._pick_from_modal)  # the full-width queue, one modal per client
        store.on_change(lambda kind, edit: self._schedule_rebuild())

    # ---- building -------------------------------------------------------------------------------
    def _wanted(self) -> tuple:
        p = self.app.params
        return (p.config.model.score_thresholds, p.config.labels, self.store.model.version)

    def _network_key(self, params, runner) -> str:
        from core.inference.choice import checkpoint_digest

        setting = getattr(runner, "setting", params.precision)
        return stage_key(params.config, checkpoint_digest(params.checkpoint), setting, self.app.pipeline.seq.name)

    def compute(self) -> None:
        """Build the queue in the background (a build under way is cancelled first)."""
        self._start(network=True)

    def _start(self, network: bool) -> None:
        with self._lock:
            if self._closed:
                return
            if self._thread is not None and self._thread.is_alive():
                self._cancel.set()
                self._thread.join(timeout=30)
            self._cancel = threading.Event()
            self._thread = self.app.workers.start(self._run, self._cancel, network, name="radarviz-review",
                                                  cancel=self._cancel).thread

    def wait(self, timeout: float = 600.0) -> None:
        """Block until the build under way (if any) ends (tests)."""
        t = self._thread
        if t is not None:
            t.join(timeout)

    def _run(self, cancel: threading.Event, network: bool) -> None:
        app = self.app
        p = app.params
        if not (p.inference and p.checkpoint):
            self.md_status.content = "**No model in use**: the queue needs the network's predictions."
            return
        try:
            runner = app.pipeline.runner(p)
            key = self._network_key(p, runner)
        except (DataError, OSError) as e:
            self.md_status.content = f"**Cannot compute the queue:** {e}"
            return
        if not network and key != self._key:
            self.md_status.content = ("**Out of date:** the network's input or weights changed; press "
                                      "Compute review queue.")
            return
        self.cache.drop_other_keys(key)
        wanted = self._wanted()
        seq = app.pipeline.seq
        t0 = time.perf_counter()
        self.progress.value = 0.0
        self.progress.animated = True

        def forward(features):
            self.network_runs += 1
            return runner.run(features).candidates

        from_scratch = getattr(seq, "has_labels", True) is False  # a recording with no labels at all

        def labels_for(i, st):
            cur = self.store.corrected(i)
            if st.labels is None and not cur.fingerprint and not from_scratch:
                return None, None  # a frame nobody labelled (a nuScenes sweep): nothing to review
            return cur.boxes, list(cur.keys)

        def progress(i: int, n: int) -> None:
            if i == n or i % 5 == 0:
                self.progress.value = round(100.0 * i / n, 1)
                self.md_status.content = f"Computing: frame {i} of {n}..."

        try:
            items = review_sequence(seq, p.config, forward, key=key, cache=self.cache, labels_for=labels_for,
                                    thresholds=wanted[0], progress=progress, cancel=cancel)
        except Exception as e:  # keep the app alive; say what happened
            log.exception("review build failed")
            self.md_status.content = f"**The queue could not be built:** {type(e).__name__}: {e}"
            self.progress.animated = False
            return
        self.progress.animated = False
        if items is None:
            return
        with self._lock:
            self.items, self._key, self._built = items, key, (key,) + wanted
            self.builds += 1
        self.progress.value = 100.0
        kinds: dict[str, int] = {}
        for it in items:
            kinds[it.kind.value] = kinds.get(it.kind.value, 0) + 1
        self.md_status.content = (f"{len(items)} rows over {len(seq)} frames in {time.perf_counter() - t0:.1f} s "
                                  f"({getattr(runner, 'setting', p.precision)}; " + ", ".join(f"{k} {v}" for k, v in sorted(kinds.items()))
                                  + ")")
        self._refilter()

    def _schedule_rebuild(self) -> None:
        """Rebuild from the cached stages shortly (edits and threshold moves come in bursts)."""
        if self.items is None or self._closed:
            return
        with self._lock:
            if self._rebuild_timer is not None:
                self._rebuild_timer.cancel()
            self._rebuild_timer = threading.Timer(REBUILD_DELAY_S, lambda: self._start(network=False))
            self._rebuild_timer.daemon = True
            self._rebuild_timer.start()

    def close(self) -> None:
        """Stop a pending rebuild and the build under way (the app is stopping)."""
        with self._lock:
            self._closed = True
            if self._rebuild_timer is not None:
                self._rebuild_timer.cancel()
            self._cancel.set()
        self.wait(10.0)

    def update(self, r) -> None:
        """Called on every draw: thresholds or clean-up rules changed -> rebuild from the cache."""
        built = self._built
        if built is None or self.items is None:
            return
        if (self._thread is None or not self._thread.is_alive()) and tuple(built[1:3]) != self._wanted()[:2]:
            self._schedule_rebuild()

    # ---- rows -------------------------------------------------------------------------------------
    def _refilter(self) -> None:
        items = self.items or []
        kind = self.dd_kind.value
        shown = items if kind == ALL else [it for it in items if it.kind.value == kind]
        shown = shown[:MAX_DROPDOWN]
        with self._lock:
            self.shown = shown
            sel = self.selected
            if sel is not None:  # the same finding in the new queue, if it is still there
                sel = next((it for it in shown if (it.frame, it.key, it.kind) == (sel.frame, sel.key, sel.kind)
                            and (sel.key is not None or abs(it.center[0] - sel.center[0]) + abs(it.center[1]
                                                                                                 - sel.center[1]) < 0.5)),
                           None)
            self.selected = sel
            self._syncing = True
            try:
                self.dd_row.options = (NONE,) + tuple(row_label(it) for it in shown)
                self.dd_row.value = row_label(sel) if sel is not None else NONE
            finally:
                self._syncing = False
        self._show_row_text()

    def _show_row_text(self) -> None:
        sel = self.selected
        self.md_row.content = "" if sel is None else (
            f"**#{sel.rank} {sel.kind.value}** · {frames_text(sel)}, shown: {sel.frame} · {sel.cls} · "
            f"{sel.distance_m:.1f} m from the ego · "
            f"score {sel.score:.2f} · {sel.radar_count} radar detections"
            + (f" · label {sel.key}" if sel.key else " · no label") + f"\n\n{sel.reason}")
        self.md_table.content = _table(self.shown, sel)

    def _on_row(self, event) -> None:
        if self._syncing:
            return
        value = str(self.dd_row.value)
        if value == NONE:
            return
        rank = int(value.split(" ", 1)[0][1:])
        it = next((x for x in self.shown if x.rank == rank), None)
        if it is not None:
            self.go_to(it, getattr(event, "client", None))

    def step(self, delta: int, event=None) -> None:
        """Previous (-1) / next (+1) row of the filtered list."""
        shown = self.shown
        if not shown:
            return
        k = shown.index(self.selected) + delta if self.selected in shown else (0 if delta > 0 else len(shown) - 1)
        self.go_to(shown[max(0, min(len(shown) - 1, k))], getattr(event, "client", None))

    def go_to(self, it: ReviewItem, client=None) -> None:
        """Show a row: its frame, the camera of every tab above it, the marker, its label selected."""
        with self._lock:
            self.selected = it
            self._syncing = True
            try:
                self.dd_row.value = row_label(it)
            finally:
                self._syncing = False
        self.app.set_frame(it.frame)
        x, y = float(it.center[0]), float(it.center[1])
        for c in self.server.get_clients().values():
            try:
                with c.atomic():
                    c.camera.up_direction = (0.0, 0.0, 1.0)
                    c.camera.position = (x - 0.5, y, CAMERA_HEIGHT_M)
                    c.camera.look_at = (x, y, 0.0)
            except Exception:  # a tab that just closed
                pass
        size = it.box[1] if it.box is not None else (4.0, 4.0, 2.0)
        dims = (float(size[0]) + 1.0, float(size[1]) + 1.0, float(size[2]))
        if self.marker is None:
            self.marker = self.server.scene.add_box("/review/marker", color=MARKER_COLOR, dimensions=dims,
                                                    wireframe=True, position=(x, y, dims[2] / 2))
        else:
            self.marker.dimensions, self.marker.position, self.marker.visible = dims, (x, y, dims[2] / 2), True
        self.app.events.publish(LABEL_PICKED, it.key)
        self._show_row_text()

    # ---- the full-width queue -----------------------------------------------------------------------
    def open_queue(self, client=None, page: int = 0) -> None:
        """The filtered queue in a modal as wide as the window (:class:`QueueModal`)."""
        clients = [client] if client is not None else list(self.server.get_clients().values())
        self.modal.open(clients, list(self.shown), self.selected, str(self.dd_kind.value), page)

    def _pick_from_modal(self, it: ReviewItem, client) -> None:
        self.modal.close(client)
        self.go_to(it, client)

    # ---- export -----------------------------------------------------------------------------------
    def export(self, client=None) -> Path | None:
        """The queue as ``radarviz-review/2`` JSON in the session's reports folder (and a download)."""
        items = self.items
        if items is None:
            self._notify(client, "Nothing to export", "compute the review queue first")
            return None
        p = self.app.params
        meta: dict[str, Any] = {"checkpoint": p.checkpoint, "setting": p.precision, "frames": len(self.app.pipeline),
                                "score_thresholds": list(p.config.model.score_thresholds),
                                "created_utc": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime())}
        data = json.dumps(to_document(items, meta), indent=1, allow_nan=False) + "\n"
        name = f"review-{time.strftime('%Y%m%d-%H%M%S')}.json"
        out = keep_in_reports(self.app.session, name, data)
        if out is not None:
            self.md_accept.content = f"exported {len(items)} rows to {out}"
        if client is not None:
            client.send_file_download(name, data.encode())
        return out
