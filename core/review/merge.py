"""Merging the review queue's rows (pure functions of :class:`core.review.items.ReviewItem` lists;
centres in the rig frame at each row's frame time, m).

Rows about the same label in a frame merge into one (its strongest kind; the others in ``also``), and
a confident unmatched prediction of the same class within ``near_m`` of a label's row or a track gap
joins it. A merged row scores the noisy-or of its parts, ``1 - prod(1 - s_k)`` (a prediction another
part of the row already rests on is not counted twice). Then the rows of one object over the frames
become one group (:func:`group_objects`): by track, and for predictions without a label by overlap in
the world frame; a group ranks by its worst finding.
"""

from __future__ import annotations

from collections import defaultdict
from dataclasses import replace

import numpy as np

from core.review.config import ReviewConfig
from core.review.items import Kind, ReviewItem

__all__ = ["merge_items", "group_objects", "frame_ranges"]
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


def _world(it: ReviewItem, T: np.ndarray | None) -> tuple[np.ndarray, np.ndarray, float]:
    """(centre (3,), size (3,), yaw) of a row's box in the world frame (no box: a 1 m square there)."""
    c, size, yaw = (it.box if it.box is not None else ((it.center[0], it.center[1], 0.0), (1.0, 1.0, 1.0), 0.0))
    c3 = np.asarray(c, np.float64)
    if T is None:
        return c3, np.asarray(size, np.float64), float(yaw)
    T = np.asarray(T, np.float64)
    return T[:3, :3] @ c3 + T[:3, 3], np.asarray(size, np.float64), float(yaw) + float(np.arctan2(T[1, 0], T[0, 0]))


def frame_ranges(frames: list[int]) -> str:
    """``[3, 4, 5, 9]`` -> ``"3-5, 9"``."""
    fs = sorted(set(int(f) for f in frames))
    parts: list[str] = []
    start = 0
    for k in range(1, len(fs) + 1):
        if k == len(fs) or fs[k] != fs[k - 1] + 1:
            a, b = fs[start], fs[k - 1]
            parts.append(f"{a}" if a == b else f"{a}-{b}")
            start = k
    return ", ".join(parts)


def _as_group(chain: list[ReviewItem]) -> ReviewItem:
    """One row for a group of findings: a copy of its worst finding with every finding in ``members``
    (the findings themselves unchanged), ``frames`` and ``also`` the group's."""
    chain = sorted(chain, key=lambda x: (x.frame, -x.score))
    worst = max(chain, key=lambda x: x.score)
    kinds = [k for x in chain for k in (x.kind, *x.also)]
    head = replace(worst, members=chain, frames=tuple(sorted({x.frame for x in chain})),
                   also=list(dict.fromkeys(k for k in kinds if k != worst.kind)))
    if len(chain) > 1:
        counts: dict[str, int] = {}
        for x in chain:
            if x is not worst:
                counts[x.kind.value] = counts.get(x.kind.value, 0) + 1
        head.reason += (f" — and {len(chain) - 1} more finding{'s' if len(chain) > 2 else ''} in frames "
                        f"{frame_ranges([x.frame for x in chain if x is not worst])} ("
                        + ", ".join(f"{k.replace('_', ' ')} x{v}" for k, v in counts.items()) + ")")
    return head


def group_objects(items: list[ReviewItem], world_from_rig: dict[int, np.ndarray],
                  cfg: ReviewConfig = _DEFAULT) -> list[ReviewItem]:
    """One row per object: the findings of one track (any kind, any frame) are one group; a user's box
    without a track is its own; findings without a label or track (unlabelled predictions) join the
    group of the same class whose latest finding, at most ``repeat_frames`` frames before (or in the
    same frame), overlaps it in the world frame (BEV IoU > 0, the ego's motion removed through each
    frame's world_from_rig) or lies within ``repeat_m``. Each group is its worst finding with
    ``members`` and ``frames`` set (:func:`_as_group`)."""
    from core.geometry import bev_iou

    groups: dict[tuple, list[ReviewItem]] = defaultdict(list)
    loose: list[ReviewItem] = []
    for it in items:
        if it.track is not None:
            groups[("track", it.track)].append(it)
        elif it.key is not None:
            groups[("key", it.key, it.frame if not it.key.startswith("n:") else -1)].append(it)
        else:
            loose.append(it)
    chains: list[list[ReviewItem]] = []
    last: list[tuple[int, str, np.ndarray, np.ndarray, float]] = []  # per chain: frame, class, world box
    for it in sorted(loose, key=lambda x: (x.frame, -x.score)):
        c, size, yaw = _world(it, world_from_rig.get(it.frame))
        best, best_v = None, -1.0
        for q, (f, cls, cq, sq, yq) in enumerate(last):
            if cls != it.cls or not 0 <= it.frame - f <= cfg.repeat_frames:
                continue
            d = float(np.hypot(*(c[:2] - cq[:2])))
            iou = float(bev_iou(c[None], size[None], np.array([yaw]), cq[None], sq[None], np.array([yq]))[0, 0])
            v = iou + (1.0 - d / cfg.repeat_m if d <= cfg.repeat_m else 0.0)
            if (iou > 0 or d <= cfg.repeat_m) and v > best_v:
                best, best_v = q, v
        if best is None:
            chains.append([it])
            last.append((it.frame, it.cls, c, size, yaw))
        else:
            chains[best].append(it)
            last[best] = (it.frame, it.cls, c, size, yaw)
    return [_as_group(g) for g in list(groups.values()) + chains]
