"""``track_split`` rows: one object labelled as two tracks, the second starting where the first would be.

Pure function of the per-frame evidence the queue has already gathered (labels in the world frame per
frame position, each track's rows); see :mod:`core.review.queue` for the kinds and their scores.
"""

from __future__ import annotations

from collections import defaultdict

import numpy as np

from core.review.config import ReviewConfig
from core.review.items import FrameEvidence, Kind, ReviewItem, class_name

__all__ = ["split_items"]


def split_items(frames: list[FrameEvidence], world: list[np.ndarray], rows_of: dict[int, dict[int, int]],
                 by_index: dict[int, int], cfg: ReviewConfig) -> list[ReviewItem]:
    """track_split rows: a track B whose first label (frame f) lies within ``split_m`` (world frame) of
    where a track A of its class would be, A's last label being in frame f-1 or f-2 (A moved on by its
    last step's velocity). The row is on B's first label; the nearest such A names it."""
    first: dict[int, tuple[int, int]] = {}  # track -> (frame index, frame position) of its first / last label
    last: dict[int, tuple[int, int]] = {}
    for tid, rows in rows_of.items():
        ps = sorted(rows, key=lambda p: frames[p].index)
        first[tid] = (frames[ps[0]].index, ps[0])
        last[tid] = (frames[ps[-1]].index, ps[-1])
    ends_at: dict[int, list[int]] = defaultdict(list)
    for tid, (f, _) in last.items():
        ends_at[f].append(tid)
    out: list[ReviewItem] = []
    for tb, (fb, pb) in first.items():
        if fb - 1 not in by_index:  # B starts with the data: nothing can have ended before it
            continue
        jb = rows_of[tb][pb]
        ev = frames[pb]
        cb = int(ev.labels.label[jb])
        wb = world[pb][jb]
        best: tuple[float, int, int] | None = None
        for fa in (fb - 1, fb - 2):
            for ta in ends_at.get(fa, ()):
                pa = last[ta][1]
                ja = rows_of[ta][pa]
                if ta == tb or int(frames[pa].labels.label[ja]) != cb:
                    continue
                wa = world[pa][ja]
                pprev = by_index.get(fa - 1)
                if pprev is not None and pprev in rows_of[ta]:
                    dt0 = frames[pa].t - frames[pprev].t
                    vel = (wa - world[pprev][rows_of[ta][pprev]]) / dt0 if dt0 > 0 else np.zeros(2)
                else:
                    vel = np.zeros(2)
                gap = float(np.hypot(*(wb - (wa + vel * (ev.t - frames[pa].t)))))
                if gap <= cfg.split_m and (best is None or gap < best[0]):
                    best = (gap, ta, fa)
        if best is None:
            continue
        gap, ta, fa = best
        out.append(ReviewItem(kind=Kind.TRACK_SPLIT, frame=ev.index, key=ev.keys[jb],
                              center=(float(ev.labels.center[jb, 0]), float(ev.labels.center[jb, 1])), cls=class_name(cb),
                              score=0.9 * (1.0 - 0.5 * gap / cfg.split_m), radar_count=int(ev.radar_count[jb]), track=tb,
                              reason=(f"track {tb} starts here {gap:.1f} m from where track {ta} ({class_name(cb)}), last "
                                      f"labelled in frame {fa}, would be: one object split into two tracks?")))
    return out
