"""Label editing in the browser: select, move / rotate, resize, set class, add, delete, ignore, undo / redo.

Scene: every label of the frame shown gets a translucent box (``/edit/pick/<row>``, viser
``add_box``). One scene click handler (``scene.on_click``) picks the box under the click: the click
ray meets each box's mid-height plane, and the box whose footprint, grown by ``PICK_MARGIN_M``,
holds that point is selected (the nearest centre wins), so small boxes at the default zoom are easy to
hit; a click that meets no box says so in a short notification. The selected box gets a transform
gizmo (``/edit/gizmo``, ``add_transform_controls``). Dragging moves the box at once; releasing the
gizmo commits the move (the yaw is taken from the gizmo's heading, roll / pitch are dropped). With
"Add box on click" on, a click on the ground (ray meets z = 0) adds a box of the chosen class there.

Panel: the box list (class, distance from the ego, radar detections, propagation result; sorted by
distance, filtered by class and by result) to select without the mouse, class, length / width / height, x / y / yaw,
"Apply to" (this frame or the whole track), Apply, Delete, Ignore / Unignore, Undo / Redo, the
status line. Values typed into the panel are validated (NaN, size <= 0 -> refused with a
notification, nothing written).

Every edit goes through :class:`radarviz.journal.LabelStore`: appended to labels.journal with fsync,
then applied; only then does the status line say "saved". State is server-side and the GUI is the
server's shared GUI, so every tab shows the same labels and selection; concurrent edits are serialised
by the store (the later one wins, both tabs show it, each is in the journal).

Keyboard shortcuts: viser 1.1.1 has no key-event API. A small script in an ``add_html`` element
(run through an ``<img onerror>`` because viser inserts the HTML without running <script> tags) maps
keys to the panel's buttons in the browser: Delete = Delete, Ctrl+Z = Undo, Ctrl+Y / Ctrl+Shift+Z =
Redo, I = Ignore, U = Unignore, N = toggle "Add box on click", Esc = Deselect. Keys typed into an
input field are left alone.
"""

from __future__ import annotations

import logging
import threading
import time
from typing import TYPE_CHECKING, Any

import numpy as np
import viser
import viser.transforms as vtf

from core import geometry
from core.types import CLASS_NAMES, Boxes
from radarviz.colors import REASON_NAMES
from radarviz.edits import EditError, parse_key
from radarviz.journal import LabelStore

if TYPE_CHECKING:
    from radarviz.app import App

__all__ = ["LabelsPanel", "SHORTCUTS_HTML", "DEFAULT_SIZE"]

log = logging.getLogger(__name__)

DEFAULT_SIZE = {0: (4.5, 1.9, 1.6), 1: (0.8, 0.8, 1.8), 2: (1.8, 0.7, 1.6)}  # l, w, h per class (m)
SCOPES = ("this frame", "whole track")
PICK_COLOR = (90, 160, 255)
REDRAW_DELAY_S = 0.08  # after an edit: the status line is shown first, then the frame is redrawn
SEL_COLOR = (255, 0, 255)
PICK_MARGIN_M = 1.0  # a click this close to a box's footprint (m) still selects it
ANY = "any"

_KEYMAP = {"Delete": "Delete", "z": "Undo", "y": "Redo", "Z": "Redo", "i": "Ignore", "u": "Unignore",
           "n": "Add box on click", "Escape": "Deselect"}
SHORTCUTS_HTML = (
    '<div style="font-size:0.8em;opacity:0.8">Keys: Del delete · Ctrl+Z undo · Ctrl+Y redo · I ignore · '
    'U unignore · N add mode · Esc deselect</div>'
    '<img src="data:," style="display:none" onerror="'
    "if(!window.__rvKeys){window.__rvKeys=1;document.addEventListener('keydown',function(e){"
    "var t=e.target;if(t&&(t.tagName==='INPUT'||t.tagName==='TEXTAREA'||t.isContentEditable))return;"
    "var k=e.key,name=null,ctl=e.ctrlKey||e.metaKey;"
    "if(k==='Delete')name='Delete';else if(ctl&&(k==='z'||k==='Z'))name=e.shiftKey?'Redo':'Undo';"
    "else if(ctl&&k==='y')name='Redo';else if(!ctl&&(k==='i'||k==='I'))name='Ignore';"
    "else if(!ctl&&(k==='u'||k==='U'))name='Unignore';else if(k==='Escape')name='Deselect';"
    "else if(!ctl&&(k==='n'||k==='N')){var c=[...document.querySelectorAll('label')].find(l=>l.textContent"
    ".trim()==='Add box on click');if(c){c.click();e.preventDefault();}return;}"
    "if(!name)return;var b=[...document.querySelectorAll('button')].find(b=>b.textContent.trim()===name);"
    "if(b){b.click();e.preventDefault();}});}"
    '">'
)


def _deg2rad(v: float) -> float:
    return float(np.deg2rad(v))


def _fmt_key(key: str, boxes: Boxes, i: int, prop=None) -> str:
    """Box-list entry: "f100:b17 vehicle · 23 m · 5 det · kept" (distance from the ego, rig frame)."""
    dist = float(np.hypot(*boxes.center[i, :2]))
    text = f"{key} {CLASS_NAMES[int(boxes.label[i])]} · {dist:.0f} m"
    if prop is not None:
        text += f" · {int(prop.radar_count[i])} det · {REASON_NAMES[int(prop.reason[i])]}"
    return text


def pick_row(boxes: Boxes, origin, direction, margin_m: float = PICK_MARGIN_M) -> int | None:
    """The row of the box a click ray (rig frame) points at: the ray meets each box's mid-height plane;
    boxes whose footprint grown by ``margin_m`` holds that point qualify, the nearest centre wins."""
    if len(boxes) == 0:
        return None
    o, d = np.asarray(origin, float), np.asarray(direction, float)
    if abs(d[2]) < 1e-9:
        return None
    t = (boxes.center[:, 2] - o[2]) / d[2]  # (M,)
    hit = o[None, :2] + t[:, None] * d[None, :2]  # (M,2) where the ray crosses each box's plane
    rel = hit - boxes.center[:, :2]
    c, s = np.cos(boxes.yaw), np.sin(boxes.yaw)
    along, across = rel[:, 0] * c + rel[:, 1] * s, -rel[:, 0] * s + rel[:, 1] * c
    inside = (t > 0) & (np.abs(along) <= boxes.size[:, 0] / 2 + margin_m) & \
        (np.abs(across) <= boxes.size[:, 1] / 2 + margin_m)
    if not inside.any():
        return None
    dist = np.where(inside, np.hypot(rel[:, 0], rel[:, 1]), np.inf)
    return int(np.argmin(dist))


class LabelsPanel:
    """The labelling panel of an :class:`radarviz.app.App`; ``store`` holds the durable edits."""

    def __init__(self, app: "App", store: LabelStore) -> None:
        self.app, self.store = app, store
        self.server: viser.ViserServer = app.server
        self.scene = self.server.scene
        gui = self.server.gui
        self._lock = threading.RLock()
        self._syncing = False
        self.selected: str | None = None
        self.shown_frame = -1
        self.shown_version = -1
        self.pick: dict[str, Any] = {}  # key -> box handle
        self.gizmo = None
        self.last_confirm_ms: float | None = None  # action -> durable + status shown
        self.add_mode_handler = None
        self.editing_disabled = False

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
        try:
            app.layer("labels").edited_rows = self.edited_rows
        except StopIteration:
            pass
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
        threading.Thread(target=self._refresh_loop, name="radarviz-labels-refresh", daemon=True).start()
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
                c.add_notification("Edit refused", message, color="red", auto_close_seconds=8.0)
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
            self.store.commit(build, on_durable=confirm)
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
            self.shown_frame, self.shown_version = i, ver
            keys = list(cur.keys)
            with self.server.atomic():
                for k in [k for k in self.pick if k not in keys]:
                    self.pick.pop(k).remove()
                for j, k in enumerate(keys):
                    self._draw_pick(k, cur.boxes, j)
                options = ["(none)"] + self._list_options(i, cur)
                self._syncing = True
                try:
                    self.dd_label.options = tuple(options)
                    if self.selected not in keys:
                        self.selected = None
                    self._sync_fields(cur)
                finally:
                    self._syncing = False

    def _prop_for(self, frame: int, n: int):
        """Propagation of the frame shown when it matches the corrected labels' rows (else None)."""
        r = getattr(self, "_result", None)
        if r is None or r.index != frame:
            r = self.app.last_result
        if r is None or r.index != frame or r.prop is None or len(r.prop.reason) != n:
            return None
        return r.prop

    def _list_options(self, frame: int, cur) -> list[str]:
        """Box-list entries of the frame, nearest first, through the class / result filters; the
        selected label stays listed."""
        b = cur.boxes
        prop = self._prop_for(frame, len(b))
        want_cls, want_reason = str(self.dd_filter_class.value), str(self.dd_filter_reason.value)
        order = np.argsort(np.hypot(b.center[:, 0], b.center[:, 1]), kind="stable") if len(b) else []
        out = []
        for j in order:
            j = int(j)
            keep = (want_cls == ANY or CLASS_NAMES[int(b.label[j])] == want_cls) and (
                want_reason == ANY or (prop is not None and REASON_NAMES[int(prop.reason[j])] == want_reason))
            if keep or cur.keys[j] == self.selected:
                out.append(_fmt_key(cur.keys[j], b, j, prop))
        return out

    def edited_rows(self, r) -> np.ndarray:
        """(M,) bool over result r's labels: rows changed by an applied edit (drawn as "edited")."""
        n = len(r.labels)
        try:
            cur = self.store.corrected(r.index)
        except Exception:
            return np.zeros(n, bool)
        if len(cur.keys) != n:
            return np.zeros(n, bool)
        keys, tracks = set(), set()
        for e in list(self.store.model.applied):
            if e.scope == "track" and e.track is not None:
                tracks.add(int(e.track))
            elif e.frame == r.index:
                keys.add(e.key)
        out = np.array([k in keys for k in cur.keys], bool)
        if tracks:
            out |= np.isin(np.asarray(cur.boxes.track_id), list(tracks))
        return out

    def _on_scene_click(self, ev) -> None:
        if self.cb_add.value:
            self.add_at_ray(ev.ray_origin, ev.ray_direction, ev)
        else:
            self.pick_at_ray(ev.ray_origin, ev.ray_direction, ev)

    def pick_at_ray(self, origin, direction, event=None) -> str | None:
        """Select the label box a click ray (rig frame) points at (see :func:`pick_row`); a miss
        notifies the clicking tab briefly. Returns the key selected (None on a miss)."""
        cur = self.store.corrected(self.frame)
        j = None if origin is None or direction is None else pick_row(cur.boxes, origin, direction)
        if j is None:
            self.last_pick = ("miss", None)
            client = getattr(event, "client", None)
            if client is not None:
                try:
                    client.add_notification("No box there", "That click did not meet a label box.",
                                            color="gray", auto_close_seconds=2.0)
                except Exception:
                    pass
            return None
        key = cur.keys[j]
        self.last_pick = ("hit", key)
        self.select(key, event)
        return key

    def _draw_pick(self, key: str, boxes: Boxes, j: int) -> None:
        c = boxes.center[j]
        wxyz = vtf.SO3.from_z_radians(float(boxes.yaw[j])).wxyz
        sel = key == self.selected
        color = SEL_COLOR if sel else ((150, 150, 150) if boxes.ignore[j] else PICK_COLOR)
        h = self.pick.get(key)
        dims = tuple(float(v) for v in boxes.size[j])
        if h is None:
            # toon, not the default PBR material: 47 translucent standard boxes cost 3-9 ms a frame in
            # software WebGL, toon ones ~0 (radarviz/layers/draw.py says why)
            h = self.scene.add_box(f"/edit/pick/{key.replace(':', '_')}", color=color, dimensions=dims,
                                   opacity=0.35 if sel else 0.18, position=tuple(float(v) for v in c), wxyz=wxyz,
                                   material="toon3", cast_shadow=False, receive_shadow=False)
            self.pick[key] = h
        else:
            h.dimensions, h.position, h.wxyz = dims, tuple(float(v) for v in c), wxyz
            h.color, h.opacity = color, 0.35 if sel else 0.18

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
        self.dd_label.value = _fmt_key(self.selected, b, j, self._prop_for(self.frame, len(b)))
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
            self.gizmo = self.scene.add_transform_controls("/edit/gizmo", scale=2.5, position=pos, wxyz=wxyz,
                                                           depth_test=False)
            self.gizmo.on_update(self._on_gizmo_event)
        else:
            self.gizmo.position, self.gizmo.wxyz = pos, wxyz
            self.gizmo.visible = True
        self._highlight([j])

    def _highlight(self, rows: list[int]) -> None:
        try:
            layer = self.app.layer("labels")
        except StopIteration:
            return
        if set(rows) != getattr(layer, "selected", set()):
            layer.set_selection(rows)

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

    def _on_label_dropdown(self, event) -> None:
        if self._syncing:
            return
        value = self.dd_label.value
        self.select(None if value == "(none)" else value.split(" ", 1)[0], event)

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

    def _on_gizmo_event(self, event) -> None:
        """viser 1.1.1: one callback per drag phase (start / update / end)."""
        if getattr(event, "phase", "update") == "end":
            self._on_gizmo_release(event)
        else:
            self._on_gizmo_move(event)

    def _on_gizmo_move(self, handle) -> None:
        """While dragging: move the picked box with the gizmo (no edit yet)."""
        key = self.selected
        if key is None or key not in self.pick or self._syncing:
            return
        g = self.gizmo
        self.pick[key].position = g.position
        self.pick[key].wxyz = g.wxyz

    def _on_gizmo_release(self, handle) -> None:
        key, i = self.selected, self.frame
        if key is None or self._syncing:
            return
        g = self.gizmo
        yaw = float(geometry.yaw_of(vtf.SO3(np.asarray(g.wxyz)).as_matrix()))
        pos = np.asarray(g.position, np.float64)
        self._commit(None, lambda m: m.make_pose(i, key, pos, yaw, self.scope()))
        self.refresh(force=True)  # snap the gizmo back to yaw-only

    def _on_add_mode(self, event) -> None:
        """The scene click handler adds boxes while "Add box on click" is on (it selects otherwise)."""
        self.add_mode_handler = self._on_scene_click if self.cb_add.value else None

    def add_at_ray(self, origin, direction, event=None) -> None:
        """Add a box of the chosen class where the ray meets the ground plane z = 0 (rig frame)."""
        if origin is None or direction is None:
            return
        o, d = np.asarray(origin, float), np.asarray(direction, float)
        if abs(d[2]) < 1e-6 or -o[2] / d[2] <= 0:
            self._error(event, "that click does not hit the ground")
            return
        p = o + d * (-o[2] / d[2])
        label = CLASS_NAMES.index(self.dd_class.value)
        size = DEFAULT_SIZE[label]
        i = self.frame
        center = [p[0], p[1], size[2] / 2]
        self._commit(event, lambda m: m.make_add(i, center, 0.0, size, label))
        added = self.store.model.applied[-1] if self.store.model.applied else None
        if added is not None and added.op == "add":
            self.select(added.key)

    # ---- app hooks -------------------------------------------------------------------------------
    def update(self, r) -> None:
        """Called by the app on every draw: follow frame changes (and new propagation results)."""
        prop_changed = r.prop is not getattr(self, "_prop_listed", None)
        self._result, self._prop_listed = r, r.prop
        if r.index != self.shown_frame:
            if self.selected is not None and not self.selected.startswith("n:") \
                    and self.store.corrected(r.index).index_of(self.selected) is None:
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
