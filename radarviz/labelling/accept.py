"""Model-assisted labelling: accepted predictions become ordinary journaled "add" edits.

Which boxes to accept is :mod:`core.review.accept` (one prediction, all above a score in a frame, one
followed along its track over frames); this module commits each as one ``add`` edit through the
session's :class:`radarviz.labelling.journal.LabelStore` (journal line with fsync, then applied; undo / redo as
any edit). Boxes are in the rig frame of their frame; the box is put on the ground (z = height / 2).
"""

from __future__ import annotations

from typing import Iterable

from core.review.accept import Accepted
from radarviz.labelling.edits import Edit, EditError
from radarviz.labelling.journal import LabelStore

__all__ = ["accept", "accept_one"]


def accept_one(store: LabelStore, a: Accepted) -> Edit | None:
    """Commit one accepted prediction as an add edit on a new track (EditError when it cannot be applied)."""
    size = tuple(float(v) for v in a.size)
    center = (float(a.center[0]), float(a.center[1]), size[2] / 2.0)
    return store.commit(lambda m: m.make_add(int(a.frame), center, float(a.yaw), size, int(a.label)))


def accept(store: LabelStore, boxes: Iterable[Accepted]) -> tuple[list[Edit], list[str]]:
    """Commit each box as its own add edit, in order. Returns (the edits made, why the others were
    refused); a refused box does not stop the rest."""
    done: list[Edit] = []
    refused: list[str] = []
    for a in boxes:
        try:
            done.append(accept_one(store, a))
        except EditError as e:
            refused.append(f"frame {a.frame}: {e}")
    return done, refused
