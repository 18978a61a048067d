"""Which edits change nothing: a gizmo released where it was picked up, Apply with the values shown,
Ignore on an ignored box. :meth:`radarviz.labelling.journal.LabelStore.commit` writes no journal line
for them (and applies nothing), so the journal holds only edits that changed a label."""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from core import geometry
from radarviz.labelling.records import Edit
from radarviz.labelling.tracks import is_keyframe

if TYPE_CHECKING:
    from radarviz.labelling.edits import EditModel

__all__ = ["changes_nothing", "POS_EPS_M", "YAW_EPS_RAD"]

POS_EPS_M = 1e-4  # a move shorter than this (m) is no move: a gizmo's float round trip
YAW_EPS_RAD = 1e-5
SIZE_EPS_M = 1e-5


def changes_nothing(model: "EditModel", e: Edit) -> bool:
    """True when applying ``e`` now would leave every label as it is (box-scope edits, and track moves
    by a zero offset). Whole-track resizes, class changes and flags always count (other frames of the
    track may differ from this one)."""
    if e.op in ("add", "delete", "merge", "split", "interp"):
        return False
    if e.scope == "track":
        if e.op != "pose" or e.size is not None:
            return False
        d = e.delta or {}
        return bool(np.linalg.norm(d.get("offset", [1.0])) < POS_EPS_M and abs(d.get("yaw", 1.0)) < YAW_EPS_RAD)
    cur = model.corrected(e.frame)
    j = cur.index_of(e.key)
    if j is None:
        return False
    b = cur.boxes
    if e.op in ("keyframe", "unkeyframe"):
        return is_keyframe(model, e.frame, e.key) == (e.op == "keyframe")
    if e.op in ("ignore", "unignore"):
        return bool(b.ignore[j]) == (e.op == "ignore")
    if e.op == "class":
        return int(b.label[j]) == int(e.label)  # type: ignore[arg-type]
    same_size = e.size is None or bool(np.all(np.abs(np.asarray(e.size) - b.size[j]) < SIZE_EPS_M))
    if e.op == "size":
        return same_size
    T = model.world_from_rig(e.frame)  # pose: compare the world pose it sets with the box's
    cw = geometry.apply(T, b.center[j][None].astype(np.float64))[0]
    yw = float(b.yaw[j]) + float(geometry.yaw_of(T))
    w = e.world or {}
    return bool(same_size and np.linalg.norm(np.asarray(w["center"]) - cw) < POS_EPS_M
                and abs(float(geometry.wrap_angle(float(w["yaw"]) - yw))) < YAW_EPS_RAD)
