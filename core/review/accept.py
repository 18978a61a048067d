"""Which predictions to turn into labels: pure functions behind "accept" in the app.

A prediction is accepted as a label box (rig frame of its frame: centre (x, y, z) m, size (l, w, h) m,
yaw rad CCW from +x, class id). These functions only choose boxes; the app makes each one an ordinary
journaled "add" edit (radarviz.labelling.accept).
"""

from __future__ import annotations

from typing import Callable, NamedTuple

import numpy as np
import numpy.typing as npt

from core.review.queue import ReviewConfig, _suppress, _vec3, footprint_gap
from core.types import Boxes

__all__ = ["Accepted", "unlabelled_predictions", "follow_prediction"]

_DEFAULT = ReviewConfig()


class Accepted(NamedTuple):
    """One box to add: frame index, centre (3,), size (3,), yaw (rad), class id, its score."""

    frame: int
    center: tuple[float, float, float]
    size: tuple[float, float, float]
    yaw: float
    label: int
    score: float


def _rows(frame: int, b: Boxes) -> list[Accepted]:
    return [Accepted(int(frame), _vec3(b.center[k]), _vec3(b.size[k]),
                     float(b.yaw[k]), int(b.label[k]), float(b.score[k])) for k in range(len(b))]


def unlabelled_predictions(frame: int, candidates: Boxes, labels: Boxes | None, min_score: float | tuple,
                           cfg: ReviewConfig = _DEFAULT) -> list[Accepted]:
    """Predictions of one frame with score >= ``min_score`` (one number, or one per class), weaker ones
    within ``suppress_m`` of a stronger one dropped, and no label the queue would match it to (its
    centre inside a label's footprint, BEV IoU >= ``match_iou`` or within ``match_m``:
    :func:`core.review.queue.footprint_gap`): the boxes "accept all above a score" adds, highest score
    first (so no car is added on a piece of a labelled bus)."""
    th = np.broadcast_to(np.asarray(min_score, np.float64), (3,)) if np.ndim(min_score) == 0 \
        else np.asarray(min_score, np.float64)
    lab = np.clip(candidates.label.astype(int), 0, len(th) - 1)
    c = candidates.select(np.flatnonzero(candidates.score >= th[lab]))
    if not len(c):
        return []
    c = c.select(_suppress(c, cfg.suppress_m))
    if labels is not None and len(labels):
        _, gap = footprint_gap(labels, c, cfg)
        c = c.select(np.flatnonzero(gap.min(axis=0) > cfg.match_m))
    return _rows(frame, c)


Stage = Callable[[int], "tuple[Boxes, Boxes | None, np.ndarray] | None"]
"""frame index -> (candidates, labels, world_from_rig (4, 4)) of that frame, or None (not available)."""


def follow_prediction(start: Accepted, stop: int, stage: Stage, thresholds: npt.ArrayLike, radius_m: float = 2.5,
                      cfg: ReviewConfig = _DEFAULT) -> list[Accepted]:
    """The prediction ``start`` followed frame by frame to ``stop`` (inclusive; either direction): in each
    next frame the confident prediction of the same class nearest to where it was (world frame, moved
    by its last step) within ``radius_m``; it ends where there is none or a label already covers it
    (as :func:`core.review.queue.footprint_gap` matches). Returns the boxes to add, ``start`` first."""
    out = [start]
    step = 1 if stop >= start.frame else -1
    first = stage(start.frame)
    if first is None:
        return out
    T = np.asarray(first[2], np.float64)
    w = T[:2, :2] @ np.asarray(start.center[:2]) + T[:2, 3]
    v = np.zeros(2)
    th = np.asarray(thresholds, np.float64)
    for i in range(start.frame + step, stop + step, step):
        st = stage(i)
        if st is None:
            break
        cands, labels, T = st[0], st[1], np.asarray(st[2], np.float64)
        lab = np.clip(cands.label.astype(int), 0, len(th) - 1)
        ok = np.flatnonzero((cands.label == start.label) & (cands.score >= th[lab]))
        if not len(ok):
            break
        guess = w + v
        cw = cands.center[ok, :2].astype(np.float64) @ T[:2, :2].T + T[:2, 3]
        d = np.hypot(cw[:, 0] - guess[0], cw[:, 1] - guess[1])
        k = int(np.argmin(d))
        if d[k] > radius_m:
            break
        b = cands.select(ok[k:k + 1])
        if labels is not None and len(labels) and np.any(footprint_gap(labels, b, cfg)[1] <= cfg.match_m):
            break
        v = cw[k] - w
        w = cw[k]
        out += _rows(i, b)
    return out
