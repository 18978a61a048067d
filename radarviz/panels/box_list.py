"""The box list of the labelling panel: the frame's labels as dropdown entries, nearest first.

Each entry reads "f100:b17 vehicle · 23 m · 5 det · kept": the key, the class, the distance from the
ego (rig frame), and, when the propagation of the frame shown matches the labels' rows, the radar
detections inside the box and the propagation result. The "List class" and "List result" dropdowns
filter the list; the selected label stays listed. Picking an entry selects that label, as a click on
its box does. ``edited_rows`` tells the labels layer which rows an applied edit changed.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from core.types import CLASS_NAMES, Boxes
from radarviz.colors import REASON_NAMES

__all__ = ["ANY", "BoxListMixin", "fmt_key"]

ANY = "any"


def fmt_key(key: str, boxes: Boxes, i: int, prop=None) -> str:
    """Box-list entry: "f100:b17 vehicle · 23 m · 5 det · kept" (distance from the ego, rig frame)."""
    dist = float(np.hypot(*boxes.center[i, :2]))
    text = f"{key} {CLASS_NAMES[int(boxes.label[i])]} · {dist:.0f} m"
    if prop is not None:
        text += f" · {int(prop.radar_count[i])} det · {REASON_NAMES[int(prop.reason[i])]}"
    return text


class BoxListMixin:
    """The box list of :class:`radarviz.panels.labels.LabelsPanel` (which builds the dropdowns
    ``dd_label``, ``dd_filter_class``, ``dd_filter_reason`` and holds ``app``, ``store``, ``selected``)."""

    app: Any
    store: Any
    selected: str | None
    _syncing: bool
    dd_label: Any
    dd_filter_class: Any
    dd_filter_reason: Any

    def _on_label_dropdown(self, event) -> None:
        if self._syncing:
            return
        value = self.dd_label.value
        self.select(None if value == "(none)" else value.split(" ", 1)[0], event)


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
                out.append(fmt_key(cur.keys[j], b, j, prop))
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
