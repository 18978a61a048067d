"""Merging the review queue's rows (pure functions of :class:`core.review.items.ReviewItem` lists;
centres in the rig frame at each row's frame time, m).

Rows about the same label in a frame merge into one (its strongest kind; the others in ``also``), and
a confident unmatched prediction of the same class within ``near_m`` of a label's row or a track gap
joins it. A merged row scores the noisy-or of its parts, ``1 - prod(1 - s_k)`` (a prediction another
part of the row already rests on is not counted twice). A finding of the network alone that repeats on
one object over consecutive frames (same kind, same track, or for predictions without a label the same
place in the world frame) is one row, the strongest frame, with ``frames`` its first and last frame.
"""

from __future__ import annotations

from collections import defaultdict

import numpy as np

from core.review.config import ReviewConfig
from core.review.items import MODEL_KINDS, Kind, ReviewItem

__all__ = ["merge_items", "group_repeats"]
_DEFAULT = ReviewConfig()  # a frozen dataclass: one shared default


def merge_items(items: list[ReviewItem], cfg: ReviewConfig = _DEFAULT) -> list[ReviewItem]:
    """One row per (frame, label key) and per track gap; unlabelled predictions of the same class within
    ``near_m`` of such a row join it. Score of a merged row: noisy-or of its parts."""
    groups: dict[tuple, list[ReviewItem]] = defaultdict(list)
    loose: list[ReviewItem] = []
    for it in items:
        if it.key is not None:
            groups[(it.frame, "key", it.key)].append(it)
        elif it.kind == Kind.TRACK_GAP:
            groups[(it.frame, "gap", it.track)].append(it)
        else:
            loose.append(it)
    heads = {k: max(g, key=lambda x: x.score) for k, g in groups.items()}
    by_frame: dict[int, list[tuple]] = defaultdict(list)
    for k in heads:
        by_frame[k[0]].append(k)
    out: list[ReviewItem] = []
    for it in loose:
        best, best_d = None, cfg.near_m
        for k in by_frame.get(it.frame, ()):
            h = heads[k]
            dd = float(np.hypot(h.center[0] - it.center[0], h.center[1] - it.center[1]))
            if h.cls == it.cls and dd <= best_d:
                best, best_d = k, dd
        if best is None:
            out.append(it)
        else:
            groups[best].append(it)
    for k, g in groups.items():
        head = heads[k]
        rest = [x for x in g if x is not head]
        if rest:
            used = [x.evidence_xy for x in g if x.evidence_xy is not None]
            # an unlabelled prediction that another part already rests on is the same evidence: said, not counted
            parts = [x for x in g if not (x.kind == Kind.UNLABELLED_PREDICTION and any(
                abs(x.center[0] - u[0]) + abs(x.center[1] - u[1]) < 0.1 for u in used))]
            head.score = 1.0 - float(np.prod([1.0 - x.score for x in parts]))
            head.reason = "; ".join([head.reason] + [x.reason for x in rest])
            head.also = list(dict.fromkeys(x.kind for x in rest if x.kind != head.kind))
            if head.box is None:
                head.box = next((x.box for x in rest if x.box is not None), None)
        out.append(head)
    return out


def group_repeats(items: list[ReviewItem], world_from_rig: dict[int, np.ndarray],
                  cfg: ReviewConfig = _DEFAULT) -> list[ReviewItem]:
    """Rows that only the network's evidence supports and that repeat on one object over consecutive
    frames (same kind and track; for unlabelled predictions within ``repeat_m`` in the world a frame or
    two before) become one row: the strongest, ``frames`` = (first, last)."""
    model_only = [it for it in items if it.kind in MODEL_KINDS and all(k in MODEL_KINDS for k in it.also)]
    rest = [it for it in items if not (it.kind in MODEL_KINDS and all(k in MODEL_KINDS for k in it.also))]
    chains: list[list[ReviewItem]] = []
    open_by: dict[tuple, list[ReviewItem]] = {}
    lone_open: list[tuple[np.ndarray, list[ReviewItem]]] = []
    for it in sorted(model_only, key=lambda x: x.frame):
        if it.track is not None:
            k = (it.kind, it.track)
            ch = open_by.get(k)
            if ch is not None and it.frame - ch[-1].frame <= 2:
                ch.append(it)
            else:
                ch = [it]
                open_by[k] = ch
                chains.append(ch)
            continue
        T = world_from_rig.get(it.frame)
        w = np.asarray(it.center, np.float64) if T is None else np.asarray(T)[:2, :2] @ np.asarray(it.center) + np.asarray(T)[:2, 3]
        hit = None
        for q, (wq, ch) in enumerate(lone_open):
            last = ch[-1]
            if last.kind == it.kind and last.cls == it.cls and 0 < it.frame - last.frame <= 2 \
                    and float(np.hypot(*(w - wq))) <= cfg.repeat_m:
                hit = q
                break
        if hit is None:
            ch = [it]
            chains.append(ch)
            lone_open.append((w, ch))
        else:
            lone_open[hit][1].append(it)
            lone_open[hit] = (w, lone_open[hit][1])
        lone_open = [(wq, ch) for wq, ch in lone_open if it.frame - ch[-1].frame <= 2]
    out = list(rest)
    for ch in chains:
        best = max(ch, key=lambda x: x.score)
        if len(ch) > 1:
            best.frames = (ch[0].frame, ch[-1].frame)
            best.reason += f" (the same in {len(ch)} frames, {ch[0].frame}-{ch[-1].frame})"
        out.append(best)
    return out
