"""The review queue over a whole sequence: pure functions of per-frame evidence and class thresholds.

Per frame the queue needs the labels as propagation saw them (rig frame at the frame time, with their
reason codes and radar counts), the network's candidate boxes with scores (every class above a low
floor, as :func:`core.inference.outputs.reduce` gives them), the radar detections' BEV positions (to
count the support of a prediction) and the frame's pose (to follow tracks in the world frame).

Labels and predictions are paired first, by their bird's-eye footprints: confident predictions (score >=
the class threshold, weaker ones within ``suppress_m`` of a stronger one dropped) are matched to labels
of their class, highest score first, each prediction at most once, where the prediction's centre lies
inside the label's footprint (a car-sized piece of a 12 m bus is the bus), their BEV IoU reaches
``match_iou``, or their centres are within ``match_m`` (small objects); "within x m" below is this
footprint gap (0 for overlapping footprints, else the centre distance, :func:`footprint_gap`). Then each
kind scores its evidence in
[0, 1], "how strongly this says the label is wrong or missing"; one list sorted by score ranks all kinds.
Evidence from the network (n = radar detections in the box, support(n, h) = n / (n + h)):

* ``dropped_detected``: a label propagation dropped (too few detections) with a confident prediction
  within ``near_m`` not matched to another label: the prediction's score (x 0.8 when its class differs).
* ``kept_missed``: a kept label without a matched prediction: a prediction of its class ``match_m`` to
  ``near_m`` away (the label may be misplaced) gives 0.5 x its score; none gives
  ``support(n, 10) * (1 - best score of any class within match_m)``. x 0.5 beyond the clean-up range.
* ``unlabelled_prediction``: a confident unmatched prediction with no label of any state within
  ``match_m``: ``score * (0.4 + 0.6 * support(n, 4))``; x 0.7 beyond the clean-up range.
* ``class_disagreement``: a kept label whose only unmatched confident prediction within ``match_m`` is
  of another class: that score ``* (1 - the label class's own score there)``.

Evidence from the labels alone (a human's slip is one frame on a track the neighbours get right):

* ``implausible_size``: length or width outside the class's range: ``min(1, 0.5 + 0.5 * r)``, r the
  relative excess (a 3 m pedestrian: r = 1 -> 1.0).
* ``implausible_speed``: the track's centre (world frame) is more than ``jump_m`` off the line between
  its boxes in the previous and next frame, which needs an acceleration above ``max_accel``:
  ``min(1, 0.3 * jump / jump_m)`` (3 m: 0.9); or its labelled velocity is above the class's maximum: 0.6.
* ``track_gap``: the track has labels in the previous and next frame but none here, and no label is
  within ``match_m`` of where it would be: ``0.9 * support(n, 4)`` of the detections there.
* ``track_class``: the track has one class in the previous and next frame and another here: 0.8.
* ``track_flip``: kept in both neighbouring frames but dropped here (or the other way round):
  ``0.4 * min(1, neighbours' mean detections / 20)`` (radar noise near the cut-off is common).

Rows about the same label in a frame merge into one (its strongest kind; the others in ``also``), and
a confident unmatched prediction of the same class within ``near_m`` of a label's row or a track gap
joins it (it is where the label should probably be). A merged row scores the noisy-or of its parts,
``1 - prod(1 - s_k)``: independent evidence adds up (a prediction another part of the row already
rests on is not counted twice). Finally the rows of one object become one group, ranked by its worst
finding (:func:`core.review.merge.group_objects`): every finding on one track, over all frames, and
predictions without a label associated over frames by footprint overlap in the world frame (ego motion
removed). A group lists its frames and findings; a systematic disagreement between model and labels is
one thing to look at, not twenty.

* ``track_split``: a track starts within ``split_m`` (world frame) of where another track of its class,
  last labelled one or two frames before, would be: ``0.9 * (1 - 0.5 * gap / split_m)``.
"""

from __future__ import annotations

from collections import defaultdict
from typing import Any, SupportsFloat

import numpy as np
import numpy.typing as npt

from core.labels.propagate import Reason
from core.review.config import ReviewConfig
from core.review.items import FrameEvidence, Kind, ReviewItem, class_name
from core.review.merge import group_objects, merge_items
from core.review.splits import split_items
from core.types import Boxes

__all__ = ["FrameEvidence", "ReviewConfig", "build_queue", "frame_items", "track_items", "merge_items",
           "group_objects", "match", "footprint_gap"]

_KEPT, _TOO_FEW, _KEPT_FAR, _IGNORED, _INVALID = (int(r) for r in (Reason.KEPT, Reason.TOO_FEW, Reason.KEPT_FAR,
                                                                   Reason.IGNORED, Reason.INVALID))
_DEFAULT = ReviewConfig()  # a frozen dataclass: one shared default


def _support(n: SupportsFloat, half: float) -> float:
    return float(n) / (float(n) + half)


def _suppress(b: Boxes, radius: float) -> np.ndarray:
    """Indices of ``b`` kept by greedy suppression: highest score first, none within ``radius`` of a kept one."""
    order = np.argsort(-b.score, kind="stable")
    xy = b.center[order, :2].astype(np.float64)
    d = np.hypot(xy[:, None, 0] - xy[None, :, 0], xy[:, None, 1] - xy[None, :, 1]) <= radius
    taken = np.zeros(len(order), bool)
    keep: list[int] = []
    for k in range(len(order)):
        if not taken[k]:
            keep.append(int(order[k]))
            taken |= d[k]
    return np.asarray(keep, np.int64)


def _count(xy: np.ndarray, center: np.ndarray, size: np.ndarray, yaw: np.ndarray, margin: float) -> np.ndarray:
    """Detections (N, 2) inside each of a few rotated BEV boxes (K) grown by ``margin`` -> (K,) int; dense
    over the points near the boxes (what count_in_boxes does for many boxes, without its sort)."""
    xy = np.asarray(xy, np.float64).reshape(-1, 2)
    center = np.asarray(center, np.float64).reshape(-1, 3)
    out = np.zeros(len(center), np.int64)
    if not len(xy) or not len(center):
        return out
    half = np.asarray(size, np.float64).reshape(-1, 3)[:, :2] / 2 + margin
    r = np.hypot(half[:, 0], half[:, 1])
    lo, hi = center[:, :2].min(0) - r.max(), center[:, :2].max(0) + r.max()
    pts = xy[np.all((xy >= lo) & (xy <= hi), axis=1)]
    for a in range(0, len(center), 64):
        c, h, yw = center[a:a + 64, :2], half[a:a + 64], np.asarray(yaw, np.float64).reshape(-1)[a:a + 64]
        d = pts[None, :, :] - c[:, None, :]  # (k, n, 2)
        cs, sn = np.cos(yw)[:, None], np.sin(yw)[:, None]
        lx = cs * d[..., 0] + sn * d[..., 1]
        ly = -sn * d[..., 0] + cs * d[..., 1]
        out[a:a + 64] = ((np.abs(lx) <= h[:, :1]) & (np.abs(ly) <= h[:, 1:])).sum(1)
    return out


def _pxy(b: Boxes, k: int) -> tuple[float, float]:
    return float(b.center[k, 0]), float(b.center[k, 1])


def _vec3(v: np.ndarray) -> tuple[float, float, float]:
    return float(v[0]), float(v[1]), float(v[2])


def _track(b: Boxes, j: int) -> int | None:
    t = int(b.track_id[j])
    return t if t >= 0 else None


def match(dist: np.ndarray, same: np.ndarray, score: np.ndarray, radius: float,
          tie: np.ndarray | None = None) -> np.ndarray:
    """Greedy one-to-one pairing: (M,) index of the prediction matched to each label (-1 none).

    dist (M, K) BEV distances (0 for overlapping footprints, :func:`footprint_gap`), same (M, K) bool
    allowed pairs, score (K,): predictions by score, each to its nearest free allowed label within
    ``radius``; ``tie`` (M, K) orders labels at the same ``dist`` (the centre distance)."""
    out = np.full(dist.shape[0], -1, np.int64)
    if dist.size == 0:
        return out
    free = np.ones(dist.shape[0], bool)
    for k in np.argsort(-score, kind="stable"):
        ok = np.flatnonzero(same[:, k] & free & (dist[:, k] <= radius))
        if len(ok):
            j = ok[np.lexsort((tie[ok, k], dist[ok, k]))[0]] if tie is not None else ok[np.argmin(dist[ok, k])]
            out[j], free[j] = k, False
    return out


def footprint_gap(L: Boxes, P: Boxes, cfg: ReviewConfig = _DEFAULT, iou: bool = True) -> tuple[np.ndarray, np.ndarray]:
    """(centre distance, gap) (M labels, K predictions) in m, BEV, one rig frame. The gap is 0 where the
    two are one object by their footprints: the prediction's centre inside the label's footprint (a
    piece of a long vehicle), or (``iou``) BEV IoU >= ``match_iou``; elsewhere the centre distance, so
    small objects (a pedestrian's 0.6 m box) still pair within ``match_m``. Invalid labels are far."""
    from core.geometry import bev_iou, points_in_boxes

    lxy = L.center[:, :2].astype(np.float64)
    ok = np.all(np.isfinite(lxy), axis=1) & np.all(np.isfinite(L.size[:, :2]), axis=1) & np.isfinite(L.yaw)
    lxy = np.where(ok[:, None], lxy, 1e9)  # an invalid label is near nothing
    d = np.hypot(lxy[:, None, 0] - P.center[None, :, 0], lxy[:, None, 1] - P.center[None, :, 1])  # (M, K)
    over = np.zeros(d.shape, bool)
    if len(L) and len(P) and np.any(ok):
        v = np.flatnonzero(ok)
        over[v] = points_in_boxes(P.center, L.center[v], L.size[v], L.yaw[v], use_z=False)
        if iou:
            over[v] |= bev_iou(L.center[v], L.size[v], L.yaw[v], P.center, P.size, P.yaw) >= cfg.match_iou
    return d, np.where(over, 0.0, d)


def frame_items(ev: FrameEvidence, thresholds: npt.ArrayLike, cfg: ReviewConfig = _DEFAULT) -> list[ReviewItem]:
    """Rows of one frame from the network's evidence (dropped_detected, kept_missed, class_disagreement,
    unlabelled_prediction) and implausible_size; thresholds: per class score thresholds."""
    th = np.asarray(thresholds, np.float64)
    L, P = ev.labels, ev.candidates
    reason = np.asarray(ev.reason).astype(int)
    rc = np.asarray(ev.radar_count)
    lab_p = np.clip(P.label.astype(int), 0, len(th) - 1)
    C = P.select(np.flatnonzero(P.score >= th[lab_p]))
    if len(C):
        C = C.select(_suppress(C, cfg.suppress_m))
    lxy = L.center[:, :2].astype(np.float64)
    lxy = np.where(np.isfinite(lxy), lxy, 1e9)
    dc, d = footprint_gap(L, C, cfg)  # (M, K) centre distance, footprint gap
    _, d_all = footprint_gap(L, P, cfg, iou=False)  # (M, Kall)
    llab, clab = L.label.astype(int), C.label.astype(int)
    same = llab[:, None] == clab[None, :]
    active = np.isin(reason, (_KEPT, _KEPT_FAR, _TOO_FEW))
    m = match(d, same & active[:, None], C.score, cfg.match_m, tie=dc)
    used = np.zeros(len(C), bool)
    used[m[m >= 0]] = True
    items: list[ReviewItem] = []
    for j in map(int, np.flatnonzero(active & (m < 0))):
        cj, name = int(llab[j]), class_name(llab[j])
        base: dict[str, Any] = dict(frame=ev.index, key=ev.keys[j], center=(float(lxy[j, 0]), float(lxy[j, 1])), cls=name,
                    radar_count=int(rc[j]), track=_track(L, j))
        free = ~used
        if reason[j] == _TOO_FEW:
            near = np.flatnonzero(free & (d[j] <= cfg.near_m))
            if len(near):
                pick = near[clab[near] == cj] if np.any(clab[near] == cj) else near
                k = int(pick[np.argmax(C.score[pick])])
                s = float(C.score[k]) * (1.0 if clab[k] == cj else 0.8)
                items.append(ReviewItem(kind=Kind.DROPPED_DETECTED, score=s, **base, evidence_xy=_pxy(C, k), reason=(
                    f"dropped by clean-up ({int(rc[j])} radar detections) but the model sees a {class_name(clab[k])} "
                    f"{dc[j, k]:.1f} m away (score {C.score[k]:.2f})")))
            continue
        far_w = 0.5 if reason[j] == _KEPT_FAR else 1.0
        off = np.flatnonzero(free & same[j] & (d[j] <= cfg.near_m))
        other = np.flatnonzero(free & ~same[j] & (d[j] <= cfg.match_m))
        if len(off):
            k = int(off[np.argmin(d[j, off])])
            items.append(ReviewItem(kind=Kind.KEPT_MISSED, score=0.5 * float(C.score[k]) * far_w, **base,
                                    evidence_xy=_pxy(C, k), reason=(
                f"kept with {int(rc[j])} radar detections; the model puts the {name} {dc[j, k]:.1f} m away "
                f"(score {C.score[k]:.2f})")))
        elif len(other):
            k = int(other[np.argmax(C.score[other])])
            own = P.score[(d_all[j] <= cfg.match_m) & (P.label == cj)]
            p_own = float(own.max()) if len(own) else 0.0
            items.append(ReviewItem(kind=Kind.CLASS_DISAGREEMENT, score=float(C.score[k]) * (1.0 - p_own) * far_w,
                                    **base, evidence_xy=_pxy(C, k), reason=(f"labelled {name}, the model says {class_name(clab[k])} (score "
                                                    f"{C.score[k]:.2f}, {name} {p_own:.2f}) {dc[j, k]:.1f} m away")))
        else:
            around = P.score[d_all[j] <= cfg.match_m]
            best = float(around.max()) if len(around) else 0.0
            items.append(ReviewItem(kind=Kind.KEPT_MISSED, score=_support(rc[j], 10.0) * (1.0 - best) * far_w,
                                    **base, reason=(f"kept with {int(rc[j])} radar detections, no {name} predicted "
                                                    f"within {cfg.match_m:g} m (best score there {best:.2f})")))
    items += _size_items(ev, cfg, active)
    lone = np.flatnonzero(~used & ((d.min(axis=0) if len(L) else np.full(len(C), np.inf)) > cfg.match_m))
    if len(lone):
        n = _count(ev.radar_xy, C.center[lone], C.size[lone], C.yaw[lone], cfg.box_margin_m)
        for q, k in enumerate(map(int, lone)):
            x, y = float(C.center[k, 0]), float(C.center[k, 1])
            w = 0.7 if np.hypot(x, y) > cfg.filter_range_m else 1.0
            nearest = ""
            if len(L):
                j = int(np.argmin(dc[:, k]))
                nearest = f" (nearest label {ev.keys[j]} {dc[j, k]:.1f} m away)"
            items.append(ReviewItem(
                kind=Kind.UNLABELLED_PREDICTION, frame=ev.index, key=None, center=(x, y), cls=class_name(clab[k]),
                score=float(C.score[k]) * (0.4 + 0.6 * _support(n[q], 4.0)) * w, radar_count=int(n[q]),
                reason=(f"{class_name(clab[k])} predicted with score {C.score[k]:.2f} and {int(n[q])} radar detections, "
                        f"no label overlaps it or lies within {cfg.match_m:g} m{nearest}"),
                box=(_vec3(C.center[k]), _vec3(C.size[k]), float(C.yaw[k]))))
    return items


def _size_items(ev: FrameEvidence, cfg: ReviewConfig, active: np.ndarray) -> list[ReviewItem]:
    L = ev.labels
    out = []
    for j in map(int, np.flatnonzero(active)):
        c = int(L.label[j])
        if not 0 <= c < len(cfg.size_range):
            continue
        excess, what = 0.0, ""
        for dim, (lo, hi), name in zip((0, 1), cfg.size_range[c], ("length", "width")):
            v = float(L.size[j, dim])
            r = max(v / hi - 1.0, lo / max(v, 1e-6) - 1.0, 0.0)
            if r > excess:
                excess, what = r, f"{name} {v:.2f} m outside {lo:g}-{hi:g} m for a {class_name(c)}"
        if excess > 0:
            out.append(ReviewItem(kind=Kind.IMPLAUSIBLE_SIZE, frame=ev.index, key=ev.keys[j],
                                  center=(float(L.center[j, 0]), float(L.center[j, 1])), cls=class_name(c),
                                  score=min(1.0, 0.5 + 0.5 * excess), radar_count=int(ev.radar_count[j]),
                                  reason=what, track=_track(L, j)))
    return out


def _world_xy(ev: FrameEvidence) -> np.ndarray:
    T = np.asarray(ev.world_from_rig, np.float64)
    c = ev.labels.center[:, :2].astype(np.float64)
    return c @ T[:2, :2].T + T[:2, 3]


def _rig_xy(ev: FrameEvidence, world_xy: np.ndarray) -> np.ndarray:
    T = np.asarray(ev.world_from_rig, np.float64)
    return (np.asarray(world_xy, np.float64) - T[:2, 3]) @ T[:2, :2]


def track_items(frames: list[FrameEvidence], cfg: ReviewConfig = _DEFAULT) -> list[ReviewItem]:
    """Rows that need neighbouring frames (implausible_speed, track_gap, track_class, track_flip),
    following each track id through the frames (world frame); neighbours are the adjacent frame indices."""
    by_index = {ev.index: p for p, ev in enumerate(frames)}
    world = [_world_xy(ev) for ev in frames]
    rows_of: dict[int, dict[int, int]] = defaultdict(dict)  # track -> {frame position: row}
    for p, ev in enumerate(frames):
        r = np.asarray(ev.reason).astype(int)
        ok = (ev.labels.track_id >= 0) & (r != _IGNORED) & (r != _INVALID)
        for j in map(int, np.flatnonzero(ok)):
            rows_of[int(ev.labels.track_id[j])][p] = j
    items: list[ReviewItem] = []
    for tid, rows in rows_of.items():
        for p, j in rows.items():
            ev = frames[p]
            c = int(ev.labels.label[j])
            vmax = cfg.max_speed[c] if 0 <= c < len(cfg.max_speed) else max(cfg.max_speed)
            base: dict[str, Any] = dict(frame=ev.index, key=ev.keys[j], center=(float(ev.labels.center[j, 0]),
                                                                float(ev.labels.center[j, 1])),
                        cls=class_name(c), radar_count=int(ev.radar_count[j]), track=tid)
            pp, pn = by_index.get(ev.index - 1), by_index.get(ev.index + 1)
            prev = (pp, rows[pp]) if pp is not None and pp in rows else None
            nxt = (pn, rows[pn]) if pn is not None and pn in rows else None
            if prev is None and pp is not None and by_index.get(ev.index - 2) in rows and ev.index - 2 in by_index:
                _gap(items, frames, world, tid, by_index[ev.index - 2], rows[by_index[ev.index - 2]], p, j, pp, cfg)
            speed = None
            if prev is not None and nxt is not None:
                t0, t1 = frames[prev[0]].t, frames[nxt[0]].t
                a, b = world[prev[0]][prev[1]], world[nxt[0]][nxt[1]]
                u = (ev.t - t0) / (t1 - t0) if t1 > t0 else 0.5
                jump = float(np.hypot(*(world[p][j] - (a + u * (b - a)))))
                half = max(min(ev.t - t0, t1 - ev.t), 1e-3)
                accel = 2.0 * jump / half ** 2  # the acceleration that leaves the line by `jump` and comes back
                if jump > cfg.jump_m and accel > cfg.max_accel:
                    speed = ReviewItem(kind=Kind.IMPLAUSIBLE_SPEED, score=min(1.0, 0.3 * jump / cfg.jump_m), **base,
                                       reason=(f"track {tid} jumps {jump:.1f} m off the line between its boxes in "
                                               f"frames {ev.index - 1} and {ev.index + 1} ({jump / half:.0f} m/s "
                                               f"there and back)"))
                cp, cn = int(frames[prev[0]].labels.label[prev[1]]), int(frames[nxt[0]].labels.label[nxt[1]])
                if cp == cn != c:
                    items.append(ReviewItem(kind=Kind.TRACK_CLASS, score=0.8, **base, reason=(
                        f"track {tid} is a {class_name(cp)} in frames {ev.index - 1} and {ev.index + 1}, a {class_name(c)} here")))
                kept = [int(frames[x].reason[r]) != _TOO_FEW for x, r in (prev, (p, j), nxt)]
                if kept[0] == kept[2] != kept[1]:
                    n_nb = 0.5 * (float(frames[prev[0]].radar_count[prev[1]]) + float(frames[nxt[0]].radar_count[nxt[1]]))
                    state = "dropped here, kept" if kept[0] else "kept here, dropped"
                    items.append(ReviewItem(kind=Kind.TRACK_FLIP, score=0.4 * min(1.0, n_nb / 20.0), **base, reason=(
                        f"track {tid} {state} in frames {ev.index - 1} and {ev.index + 1} "
                        f"({int(ev.radar_count[j])} radar detections here, {n_nb:.0f} around)")))
            v = float(np.hypot(*ev.labels.velocity[j]))
            if speed is None and v > vmax:
                speed = ReviewItem(kind=Kind.IMPLAUSIBLE_SPEED, score=0.6, **base,
                                   reason=f"labelled velocity {v:.1f} m/s, a {class_name(c)} reaches {vmax:g}")
            if speed is not None:
                items.append(speed)
    items += split_items(frames, world, rows_of, by_index, cfg)
    return items


def _gap(items: list[ReviewItem], frames: list[FrameEvidence], world: list[np.ndarray], tid: int,
         pa: int, ja: int, pb: int, jb: int, pm: int, cfg: ReviewConfig) -> None:
    """A track_gap row for frame position pm between (pa, ja) and (pb, jb) when nothing is labelled there."""
    a, b, ev = frames[pa], frames[pb], frames[pm]
    u = (ev.t - a.t) / (b.t - a.t) if b.t > a.t else 0.5
    w = world[pa][ja] + u * (world[pb][jb] - world[pa][ja])
    xy = _rig_xy(ev, w)
    if len(ev.labels):
        lxy = ev.labels.center[:, :2].astype(np.float64)
        if np.any(np.hypot(lxy[:, 0] - xy[0], lxy[:, 1] - xy[1]) <= cfg.match_m):
            return
    T = np.asarray(ev.world_from_rig, np.float64)
    Ta = np.asarray(a.world_from_rig, np.float64)
    yaw = float(a.labels.yaw[ja]) + float(np.arctan2(Ta[1, 0], Ta[0, 0]) - np.arctan2(T[1, 0], T[0, 0]))
    size = a.labels.size[ja].astype(np.float64)
    z = float(a.labels.center[ja, 2])
    n = int(_count(ev.radar_xy, np.array([[xy[0], xy[1], z]]), size[None], np.array([yaw]), cfg.box_margin_m)[0])
    c = int(a.labels.label[ja])
    items.append(ReviewItem(kind=Kind.TRACK_GAP, frame=ev.index, key=None, center=(float(xy[0]), float(xy[1])),
                            cls=class_name(c), score=0.9 * _support(n, 4.0), radar_count=n, track=tid,
                            reason=(f"track {tid} ({class_name(c)}) is labelled in frames {a.index} and {b.index} but "
                                    f"not here ({n} radar detections where it would be)"),
                            box=((float(xy[0]), float(xy[1]), z), _vec3(size), yaw)))


def build_queue(frames: list[FrameEvidence], thresholds: npt.ArrayLike, cfg: ReviewConfig = _DEFAULT) -> list[ReviewItem]:
    """The ranked queue (rank 1 first) over frames (any order, each frame once); thresholds per class."""
    frames = sorted(frames, key=lambda ev: ev.index)
    items: list[ReviewItem] = []
    for ev in frames:
        items += frame_items(ev, thresholds, cfg)
    items += track_items(frames, cfg)
    items = merge_items(items, cfg)
    items = group_objects(items, {ev.index: ev.world_from_rig for ev in frames}, cfg)
    items.sort(key=lambda x: (-x.score, x.frame, x.key or "", x.center))
    for r, it in enumerate(items, 1):
        it.rank = r
    return items
