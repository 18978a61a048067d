"""Label editing in the browser: select, move / rotate, resize, set class, add, delete, ignore, undo / redo.

Scene (picking, gizmo, add on click): :mod:`radarviz.panels.label_scene`; box list: ``box_list``; keys:
``label_keys``; fit to points and nudges: ``label_create``; the Tracks folder: ``label_tracks``.
Panel: the box list, class, length / width / height, x / y / yaw, "Apply to" (this frame or the whole
track), Apply, Delete, Ignore / Unignore, Undo / Redo, the status line. Values typed into the panel are
validated (NaN, size <= 0 -> refused with a notification, nothing written); an edit that changes
nothing writes nothing.

Every edit goes through :class:`radarviz.labelling.journal.LabelStore`: appended to labels.journal with fsync,
then applied; only then does the status line say "saved". State is server-side and the GUI is the
server's shared GUI, so every tab shows the same labels and selection; concurrent edits are serialised
by the store (the later one wins, both tabs show it, each is in the journal).
"""

from __future__ import annotations

import logging
import threading
import time

import numpy as np
import viser
import viser.transforms as vtf

from core.types import CLASS_NAMES
from radarviz.colors import REASON_NAMES
from radarviz.context import AppContext
from radarviz.events import LABEL_PICKED
from radarviz.labelling.edits import EditError, parse_key
from radarviz.labelling.journal import NOT_SAVED, LabelStore
from radarviz.layers.draw import SolidBoxMeshes
from radarviz.panels.box_list import ANY, BoxListMixin, fmt_key
from radarviz.panels.label_keys import SHORTCUTS_HTML
from radarviz.panels.label_scene import DEFAULT_SIZE, PICK_MARGIN_M, LabelSceneMixin, pick_row

__all__ = ["LabelsPanel", "SHORTCUTS_HTML", "DEFAULT_SIZE", "PICK_MARGIN_M", "pick_row"]

log = logging.getLogger(__name__)

SCOPES = ("this frame", "whole track")
REDRAW_DELAY_S = 0.08  # after an edit: the status line is shown first, then the frame is redrawn
GIZMO_PX = 150  # the gizmo's size on screen (pixels), whatever the zoom


def _deg2rad(v: float) -> float:
    return float(np.deg2rad(v))


class LabelsPanel(BoxListMixin, LabelSceneMixin):
    """The labelling panel of an :class:`radarviz.app.App`; ``store`` holds the durable edits."""

    def __init__(self, app: AppContext, store: LabelStore) -> None:
        self.app, self.store = app, store
        self.server: viser.ViserServer = app.server
        self.scene = self.server.scene
        gui = self.server.gui
        self._lock = threading.RLock()
        self._syncing = False
        self.selected: str | None = None
        self.shown_frame = -1
        self.shown_version = -1
        self.pick_meshes = SolidBoxMeshes(self.scene, "/edit/pick")  # the frame's unselected labels
        self.pick_sel = None  # the selected label's box
        self.gizmo = None
        self.last_confirm_ms: float | None = None  # action -> durable + status shown
        self.add_mode_handler = None
        self.editing_disabled = False
        self.select_hooks: list = []  # fn(frame, selected key or None, Corrected) after every refresh

        self.md_sel = gui.add_markdown("No label selected. Click a box or pick one below.")
        self.dd_filter_class = gui.add_dropdown("List class", (ANY,) + tuple(CLASS_NAMES), initial_value=ANY)
        self.dd_filter_reason = gui.add_dropdown("List result", (ANY,) + tuple(REASON_NAMES), initial_value=ANY)
        self.dd_label = gui.add_dropdown("Selected label", ("(none)",), initial_value="(none)",
                                         hint="the frame's labels, nearest first")
        self.dd_class = gui.add_dropdown("Class", CLASS_NAMES, initial_value=CLASS_NAMES[0])
        self.num_l = gui.add_number("Length (m)", 4.5, step=0.05)
        self.num_w = gui.add_number("Width (m)", 1.9, step=0.05)
        self.num_h = gui.add_number("Height (m)", 1.6, step=0.05)
        self.num_x = gui.add_number("x (m)", 0.0, step=0.05)
        self.num_y = gui.add_number("y (m)", 0.0, step=0.05)
        self.num_yaw = gui.add_number("Yaw (deg)", 0.0, step=1.0)
        self.dd_scope = gui.add_dropdown("Apply to", SCOPES, initial_value=SCOPES[0])
        self.btn_apply = gui.add_button("Apply", icon=viser.Icon.CHECK)
        self.btn_delete = gui.add_button("Delete", icon=viser.Icon.TRASH, color="red")
        self.btn_ignore = gui.add_button("Ignore", icon=viser.Icon.EYE_OFF)
        self.btn_unignore = gui.add_button("Unignore", icon=viser.Icon.EYE)
        self.btn_undo = gui.add_button("Undo", icon=viser.Icon.ARROW_BACK_UP)
        self.btn_redo = gui.add_button("Redo", icon=viser.Icon.ARROW_FORWARD_UP)
        self.btn_deselect = gui.add_button("Deselect", icon=viser.Icon.X)
        self.cb_add = gui.add_checkbox("Add box on click", False,
                                       hint="Click on the ground to add a box of the chosen class")
        self.md_status = gui.add_markdown(self._status_text())
        self.html_keys = gui.add_html(SHORTCUTS_HTML)

        self.dd_label.on_update(self._on_label_dropdown)
        for h in (self.dd_filter_class, self.dd_filter_reason):
            h.on_update(lambda _e: self.refresh(force=True))
        self.last_pick: tuple[str, str | None] | None = None  # (what happened, key) of the last scene click
        self.scene.on_click()(self._on_scene_click)
        app.events.subscribe(LABEL_PICKED, self.select)  # the review queue picked a label
        self.btn_apply.on_click(self._on_apply)
        self.btn_delete.on_click(lambda e: self._flag("delete", e))
        self.btn_ignore.on_click(lambda e: self._flag("ignore", e))
        self.btn_unignore.on_click(lambda e: self._flag("unignore", e))
        self.btn_undo.on_click(lambda e: self._undo_redo("undo", e))
        self.btn_redo.on_click(lambda e: self._undo_redo("redo", e))
        self.btn_deselect.on_click(lambda e: self.select(None))
        self.cb_add.on_update(self._on_add_mode)
        self._refresh_wanted = threading.Event()
        self._closed = threading.Event()
        app.workers.start(self._refresh_loop, name="radarviz-labels-refresh", cancel=self._closed)
        store.on_change(self._on_store_change)
        if store.warnings:
            self.md_status.content = "**Journal problems (lines skipped):**\n\n" + "\n\n".join(
                f"- {w}" for w in store.warnings[:10])
        if store.readonly:
            self.disable_editing(store.readonly)

    @property
    def edit_handles(self) -> list:
        """The controls that change labels (disabled when the journal cannot be written)."""
        return [self.btn_apply, self.btn_delete, self.btn_ignore, self.btn_unignore, self.btn_undo,
                self.btn_redo, self.cb_add]

    def disable_editing(self, reason: str, refused: str | None = None) -> None:
        """Grey out every control that edits labels and say why (selection and viewing still work)."""
        self.editing_disabled = True
        if self.cb_add.value:
            self.cb_add.value = False
            self._on_add_mode(None)
        for h in self.edit_handles:
            h.disabled = True
        self.md_status.content = (f"**Refused:** {refused}\n\n" if refused else "") + f"**{reason}**"

    # ---- helpers ----------------------------------------------------------------------------------
    @property
    def frame(self) -> int:
        return int(self.app.frame)

    def scope(self) -> str:
        return "track" if self.dd_scope.value == SCOPES[1] else "box"

    def _status_text(self, extra: str = "") -> str:
        m = self.store.model
        text = f"{len(m.applied)} edits applied, {len(m.redo_stack)} to redo"
        return text + (f" · {extra}" if extra else "")

    def _error(self, event, message: str) -> None:
        self.md_status.content = f"**Refused:** {message}"
        clients = [event.client] if event is not None and getattr(event, "client", None) is not None \
            else list(self.server.get_clients().values())
        for c in clients:
            try:
                title = "Not saved" if message.startswith(NOT_SAVED) else "Edit refused"
                c.add_notification(title, message, color="red", auto_close_seconds=8.0)
            except Exception:
                pass

    def _commit(self, event, build) -> None:
        t0 = time.perf_counter()

        def confirm(e) -> None:  # runs once the edit is fsync'ed and applied, before any redraw
            self.last_confirm_ms = (time.perf_counter() - t0) * 1e3
            self.md_status.content = self._status_text(
                f"saved {e.op} of {e.key} (journal #{self.store.journal.next_seq - 1}, durable) "
                f"in {self.last_confirm_ms:.1f} ms")

        try:
            if self.store.commit(build, on_durable=confirm) is None:  # radarviz.labelling.noop
                self.md_status.content = self._status_text("nothing changed: nothing written")
        except EditError as err:
            self._error(event, str(err))
            if self.store.readonly and not self.editing_disabled:
                self.disable_editing(self.store.readonly, refused=str(err))
            return
        except Exception as err:  # the journal could not be written: say so, keep the app alive
            log.exception("edit failed")
            self._error(event, f"{type(err).__name__}: {err}")
            return

    # ---- store -> GUI -----------------------------------------------------------------------------
    def _on_store_change(self, kind: str, edit) -> None:
        """Any tab's edit (or undo / redo): the app redraws (propagation of that frame re-runs) and the
        pick boxes / fields are rebuilt on the refresher thread, so the confirmation is not held up."""
        # let the confirmation reach the browser before the (heavy) redraw messages queue up behind it
        try:
            self.server.flush()
        except Exception:
            pass
        t = threading.Timer(REDRAW_DELAY_S, self.app.request_redraw)
        t.daemon = True
        t.start()
        self._refresh_wanted.set()

    def _refresh_loop(self) -> None:
        while not self._closed.is_set():
            if not self._refresh_wanted.wait(0.5):
                continue
            time.sleep(REDRAW_DELAY_S)
            self._refresh_wanted.clear()
            if self._closed.is_set():
                return
            try:
                self.refresh(force=True)
            except Exception:
                log.exception("label refresh failed")

    def close(self) -> None:
        self._closed.set()

    def refresh(self, force: bool = False) -> None:
        """Rebuild pick boxes, the label dropdown and the selection fields for the frame shown."""
        with self._lock:
            i = self.frame
            ver = self.store.model.version
            if not force and i == self.shown_frame and ver == self.shown_version:
                return
            cur = self.store.corrected(i)
            prev, (self.shown_frame, self.shown_version) = self.shown_frame, (i, ver)
            keys = list(cur.keys)
            with self.server.atomic():
                if self.selected not in keys:  # on another frame: the same track's box, if it has one
                    self.selected = self._same_track(self.selected, prev, i) if prev != i else None
                self._draw_picks(keys, cur.boxes)
                options = ["(none)"] + self._list_options(i, cur)
                self._syncing = True
                try:
                    self.dd_label.options = tuple(options)
                    self._sync_fields(cur)
                finally:
                    self._syncing = False
            for fn in list(self.select_hooks):  # e.g. the Tracks folder follows the selected label's track
                fn(i, self.selected, cur)

    def _sync_fields(self, cur) -> None:
        """Panel fields and gizmo from the selected label (called with _syncing set)."""
        j = None if self.selected is None else cur.index_of(self.selected)
        if j is None:
            self.dd_label.value = "(none)"
            self.md_sel.content = "No label selected. Click a box or pick one below."
            if self.gizmo is not None:
                self.gizmo.visible = False
            self._highlight([])
            return
        b = cur.boxes
        self.dd_label.value = fmt_key(self.selected, b, j, self._prop_for(self.frame, len(b)))
        vals = {"class": CLASS_NAMES[int(b.label[j])], "l": round(float(b.size[j, 0]), 3),
                "w": round(float(b.size[j, 1]), 3), "h": round(float(b.size[j, 2]), 3),
                "x": round(float(b.center[j, 0]), 3), "y": round(float(b.center[j, 1]), 3),
                "yaw": round(float(np.rad2deg(b.yaw[j])), 2)}
        # only fields whose value changed are written, so a late refresh never overwrites what the
        # user is typing into another field (or the same field, when the label did not change)
        prev = self.shown if getattr(self, "_shown_key", None) == self.selected else {}
        for k, h in self._field_handles().items():
            if prev.get(k) != vals[k]:
                h.value = vals[k]
        self.shown, self._shown_key = vals, self.selected
        tid = int(b.track_id[j])
        self.md_sel.content = (f"**{self.selected}** · {CLASS_NAMES[int(b.label[j])]}"
                               + (f" · track {tid}" if tid >= 0 else " · no track")
                               + (" · **ignored**" if b.ignore[j] else ""))
        pos = tuple(float(v) for v in b.center[j])
        wxyz = vtf.SO3.from_z_radians(float(b.yaw[j])).wxyz
        if self.gizmo is None:
            # sized in screen pixels (``fixed``), drawn over points and boxes, moves in x / y, turns about z
            self.gizmo = self.scene.add_transform_controls("/edit/gizmo", scale=GIZMO_PX, fixed=True, position=pos,
                                                           wxyz=wxyz, active_axes=(True, True, False), depth_test=False)
            self.gizmo.on_update(self._on_gizmo_event)
        else:
            self.gizmo.position, self.gizmo.wxyz = pos, wxyz
            self.gizmo.visible = True
        self._highlight([j])

    # ---- GUI -> store -----------------------------------------------------------------------------
    def select(self, key: str | None, event=None) -> None:
        """Select label ``key`` (e.g. "f12:b3"), the same as a click on its box; None deselects. A
        source key of another frame than the one shown moves the app to that frame first."""
        with self._lock:
            if key is not None:
                try:
                    kind, where = parse_key(key)
                except EditError:
                    kind, where = "bad", None
                if kind == "source" and where[0] != self.frame:
                    self.selected = key
                    self.shown_frame = where[0]  # update() must not map the key onto a track
                    self.app.set_frame(where[0])
                    self.refresh(force=True)
                    return
            self.selected = key
            self.refresh(force=True)

    def _on_apply(self, event) -> None:
        key, i = self.selected, self.frame
        if key is None:
            self._error(event, "select a label first")
            return
        cur = self.store.corrected(i)
        j = cur.index_of(key)
        if j is None:
            self._error(event, f"label {key} is gone (deleted in another tab?)")
            return
        b, scope = cur.boxes, self.scope()
        now, shown = self._field_values(), getattr(self, "shown", {})
        changed = {k for k, v in now.items() if shown.get(k) != v}
        did = False
        if changed & {"l", "w", "h"}:
            size = [b.size[j, n] if k not in changed else now[k] for n, k in enumerate("lwh")]
            self._commit(event, lambda m: m.make_size(i, key, size, scope))
            did = True
        if "class" in changed:
            label = CLASS_NAMES.index(now["class"])
            self._commit(event, lambda m: m.make_class(i, key, label, scope))
            did = True
        if changed & {"x", "y", "yaw"}:
            x = now["x"] if "x" in changed else float(b.center[j, 0])
            y = now["y"] if "y" in changed else float(b.center[j, 1])
            yaw = _deg2rad(now["yaw"]) if "yaw" in changed else float(b.yaw[j])
            pose = [x, y, float(b.center[j, 2])]
            self._commit(event, lambda m: m.make_pose(i, key, pose, yaw, scope))
            did = True
        if not did:
            self.md_status.content = self._status_text("nothing changed")
        else:  # what the fields show now is what was saved: a late refresh must not rewrite them
            with self._lock:
                self.shown = {**getattr(self, "shown", {}), **{k: now[k] for k in changed}}

    def _field_handles(self) -> dict:
        return {"class": self.dd_class, "l": self.num_l, "w": self.num_w, "h": self.num_h, "x": self.num_x,
                "y": self.num_y, "yaw": self.num_yaw}

    def _field_values(self) -> dict:
        def num(h):
            v = h.value
            return float("nan") if v is None else float(v)
        return {"l": num(self.num_l), "w": num(self.num_w), "h": num(self.num_h), "x": num(self.num_x),
                "y": num(self.num_y), "yaw": num(self.num_yaw), "class": str(self.dd_class.value)}

    def _flag(self, op: str, event) -> None:
        key, i = self.selected, self.frame
        if key is None:
            self._error(event, "select a label first")
            return
        self._commit(event, lambda m: m.make_flag(op, i, key, self.scope()))

    def _undo_redo(self, kind: str, event) -> None:
        t0 = time.perf_counter()

        def confirm(e) -> None:
            self.last_confirm_ms = (time.perf_counter() - t0) * 1e3
            self.md_status.content = self._status_text(f"{kind} of {e.op} {e.key} saved (durable) "
                                                       f"in {self.last_confirm_ms:.1f} ms")

        try:
            e = self.store.undo(confirm) if kind == "undo" else self.store.redo(confirm)
        except EditError as err:
            self._error(event, str(err))
            if self.store.readonly and not self.editing_disabled:
                self.disable_editing(self.store.readonly, refused=str(err))
            return
        except Exception as err:
            self._error(event, f"{type(err).__name__}: {err}")
            return
        if e is None:
            self.md_status.content = self._status_text(f"nothing to {kind}")

    # ---- app hooks -------------------------------------------------------------------------------
    def update(self, r) -> None:
        """Called by the app on every draw: follow frame changes (and new propagation results)."""
        prop_changed = r.prop is not getattr(self, "_prop_listed", None)
        self._result, self._prop_listed = r, r.prop
        if r.index != self.shown_frame:
            if self.selected is not None and self.store.corrected(r.index).index_of(self.selected) is None:
                # keep a tracked object selected across frames: the same track's box in the new frame
                self.selected = self._same_track(self.selected, self.shown_frame, r.index)
            self.refresh()
        elif prop_changed:
            self.refresh(force=True)

    def _same_track(self, key: str, old: int, new: int) -> str | None:
        try:
            a = self.store.corrected(old)
            j = a.index_of(key)
            if j is None or int(a.boxes.track_id[j]) < 0:
                return None
            b = self.store.corrected(new)
            hit = np.flatnonzero(b.boxes.track_id == a.boxes.track_id[j])
            return b.keys[int(hit[0])] if len(hit) else None
        except Exception:
            return None

    commit, error, field_handles = _commit, _error, _field_handles  # used by label_create, label_tracks
