"""The Tracks folder of the labelling panel: copy a box to the next / previous frame or to the frame
shown, keyframes, interpolation between them, merge, split (radarviz.labelling.tracks).

The *active track* is the track of the last selected label: it stays active when the frame shown has
no box of it, so "Copy track here" can bring it to a frame it is not on yet (the box of the track
nearest in time is copied, at its world pose). Every button is one journal record, undone by Undo
like any edit. A whole track's class is *Class* with *Apply to: whole track* (the panel above).

The panel takes the app and the :class:`radarviz.panels.labels.LabelsPanel` as parameters and uses
``app.server``, ``app.set_frame`` and the labels panel's public methods only.
"""

from __future__ import annotations

import threading
from typing import Any

import numpy as np
import viser

from radarviz.labelling import tracks as trk
from radarviz.labelling.edits import EditError
from radarviz.labelling.journal import LabelStore

__all__ = ["LabelTracksPanel", "nearest_frame_of_track"]


def nearest_frame_of_track(store: LabelStore, track: int, frame: int, n_frames: int) -> tuple[int, str] | None:
    """(frame, key) of ``track``'s box nearest in frames to ``frame`` (earlier one on a tie), or None."""
    for d in range(1, n_frames):
        for f in (frame - d, frame + d):
            if 0 <= f < n_frames:
                cur = store.corrected(f)
                hit = np.flatnonzero(np.asarray(cur.boxes.track_id) == track)
                if len(hit):
                    return f, cur.keys[int(hit[0])]
    return None


class LabelTracksPanel:
    """Track tools; ``labels`` is the LabelsPanel (selection, commit, status)."""

    def __init__(self, app: Any, store: LabelStore, labels: Any) -> None:
        self.app, self.store, self.labels = app, store, labels
        self._lock = threading.Lock()
        self.active: tuple[int, str, int] | None = None  # (frame, key, track) of the last selected label
        gui = app.server.gui
        with gui.add_folder("Tracks"):
            self.md = gui.add_markdown("No track: select a label.")
            self.btn_prev = gui.add_button("Copy to previous frame", icon=viser.Icon.ARROW_LEFT)
            self.btn_next = gui.add_button("Copy to next frame", icon=viser.Icon.ARROW_RIGHT)
            self.btn_here = gui.add_button("Copy track here", icon=viser.Icon.COPY,
                                           hint="the active track's nearest box, copied to the frame shown")
            self.btn_key = gui.add_button("Keyframe on / off", icon=viser.Icon.KEYFRAME,
                                          hint="placed, copied, moved or fitted boxes are keyframes already")
            self.btn_interp = gui.add_button("Interpolate track", icon=viser.Icon.TIMELINE,
                                             hint="boxes between the keyframes, in the world frame")
            self.btn_split = gui.add_button("Split track here", icon=viser.Icon.ARROWS_SPLIT,
                                            hint="this frame and later ones become a new track")
            self.num_merge = gui.add_number("Merge track id", 0, step=1, min=0)
            self.btn_merge = gui.add_button("Merge into this track", icon=viser.Icon.ARROW_MERGE)
        self.btn_prev.on_click(lambda e: self.copy_step(-1, e))
        self.btn_next.on_click(lambda e: self.copy_step(1, e))
        self.btn_here.on_click(lambda e: self.copy_here(e))
        self.btn_key.on_click(lambda e: self.toggle_keyframe(e))
        self.btn_interp.on_click(lambda e: self.interpolate(e))
        self.btn_split.on_click(lambda e: self.split(e))
        self.btn_merge.on_click(lambda e: self.merge(e))
        labels.select_hooks.append(self.on_selection)
        if store.readonly:  # the journal cannot be written: no edit buttons (the labels panel says why)
            for h in self.edit_handles:
                h.disabled = True

    @property
    def edit_handles(self) -> list:
        return [self.btn_prev, self.btn_next, self.btn_here, self.btn_key, self.btn_interp, self.btn_split,
                self.btn_merge]

    # ---- the active track ---------------------------------------------------------------------------
    def on_selection(self, frame: int, key: str | None, cur: Any) -> None:
        """The labels panel refreshed (frame ``frame``, selection ``key``): follow the selected label's track."""
        j = None if key is None else cur.index_of(key)
        with self._lock:
            if j is not None and int(cur.boxes.track_id[j]) >= 0:
                self.active = (frame, key, int(cur.boxes.track_id[j]))  # type: ignore[assignment]
            active = self.active
        self.md.content = self._describe(active)

    def _describe(self, active: tuple[int, str, int] | None) -> str:
        if active is None:
            return "No track: select a label."
        track = active[2]
        kf = [f for f, _ in trk.keyframes(self.store.model, track)]
        shown = ", ".join(str(f) for f in kf[:12]) + (" …" if len(kf) > 12 else "")
        return f"Active track **{track}** · keyframes: {shown or 'none'}"

    # ---- actions ------------------------------------------------------------------------------------
    def _selected(self, event: Any) -> tuple[int, str] | None:
        key = self.labels.selected
        if key is None:
            self.labels.error(event, "select a label first")
            return None
        return self.labels.frame, key

    def _on_selected(self, event: Any, build_for) -> None:
        hit = self._selected(event)
        if hit is not None:
            self.labels.commit(event, build_for(*hit))

    def _commit_and_show(self, event: Any, build, to_frame: int) -> None:
        """Commit a copy, then show its frame with the copy selected."""
        before = len(self.store.model.applied)
        self.labels.commit(event, build)
        if len(self.store.model.applied) > before and self.store.model.applied[-1].op == "add":
            new = self.store.model.applied[-1]
            if to_frame != self.labels.frame:
                self.app.set_frame(to_frame)
            self.labels.select(new.key)

    def copy_step(self, step: int, event: Any = None) -> None:
        """Copy the selected box to the next (``step`` = 1) or previous (-1) frame and go there."""
        hit = self._selected(event)
        if hit is None:
            return
        frame, key = hit
        self._commit_and_show(event, lambda m: trk.make_copy(m, frame, key, frame + step), frame + step)

    def copy_here(self, event: Any = None) -> None:
        """Copy the active track's nearest box to the frame shown."""
        with self._lock:
            active = self.active
        if active is None:
            self.labels.error(event, "select a label of the track first")
            return
        here, track = self.labels.frame, active[2]
        n = self.store.model.n_frames or (here + 1)
        src = nearest_frame_of_track(self.store, track, here, n)
        if src is None:
            self.labels.error(event, f"track {track} has no box on another frame")
            return
        self._commit_and_show(event, lambda m: trk.make_copy(m, src[0], src[1], here), here)

    def interpolate(self, event: Any = None) -> None:
        """Fill the selected box's track between its keyframes (one ``interp`` record)."""
        self._on_selected(event, lambda f, k: lambda m: trk.make_interpolate(m, f, k))

    def split(self, event: Any = None) -> None:
        """The selected box's track from this frame on becomes a new track."""
        self._on_selected(event, lambda f, k: lambda m: trk.make_split(m, f, k))

    def merge(self, event: Any = None) -> None:
        """The track *Merge track id* joins the selected box's track."""
        other = int(self.num_merge.value or 0)
        self._on_selected(event, lambda f, k: lambda m: trk.make_merge(m, f, k, other))

    def toggle_keyframe(self, event: Any = None) -> None:
        hit = self._selected(event)
        if hit is None:
            return
        frame, key = hit
        try:
            on = not trk.is_keyframe(self.store.model, frame, key)
        except EditError as err:
            self.labels.error(event, str(err))
            return
        self.labels.commit(event, lambda m: trk.make_keyframe(m, frame, key, on))

    def update(self, r: Any) -> None:
        """On every draw: the active track's keyframes (they change with edits and undo)."""
        with self._lock:
            active = self.active
        text = self._describe(active)
        if self.md.content != text:
            self.md.content = text
