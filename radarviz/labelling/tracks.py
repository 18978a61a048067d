"""Track edits: copy a box to another frame, keyframes, interpolation between them, merge, split.

Every label has a track id. Source labels carry theirs; a box the user adds gets a new one (an ``add``
record's ``track``: :data:`NEW_TRACK_BASE` and up, above any source's ids); an ``add`` of an older
journal without ``track`` gets :func:`added_track` of its id, so old journals read with the same ids.

Each action below is ONE journal record (undo takes it back whole):

* copy to another frame: an ``add`` on the target frame with the source box's track, class, size and
  world pose (a parked car stays where it is); a copy to the next / previous frame of a track that
  also has a box on the frame beyond the source (the one before it, going forward) carries the
  track's motion on: constant velocity in the world frame from those two boxes (:func:`copy_center`);
* keyframes: a box placed, copied, moved, resized or fitted by hand (box scope) is a keyframe of its
  track, as in CVAT; ``keyframe`` / ``unkeyframe`` records mark or unmark one explicitly;
* ``interp`` (scope track): the boxes between the track's keyframes, interpolated in the world frame by
  :mod:`core.labels.interpolate` (position and size linear in time, yaw along the shorter arc), stored
  as world poses per frame (``items``); a frame where the track has a box gets it moved there, a frame
  without one gets a new box keyed ``n:<record id>@<frame>``;
* ``merge`` (scope track): the boxes of track ``other`` join track ``track``;
* ``split`` (scope track): the boxes of track ``track`` from ``frame`` on get the new track ``other``.

A whole track's class is a ``class`` record with scope track (radarviz.labelling.edits).
"""

from __future__ import annotations

import uuid
import zlib
from typing import TYPE_CHECKING

import numpy as np

from core.errors import DataError
from core.labels.interpolate import TrackBoxes, interpolate_world, to_rig, to_world
from core.types import Boxes
from radarviz.labelling.records import TRACK_OPS, Edit, EditError, validate_edit

if TYPE_CHECKING:
    from radarviz.labelling.edits import EditModel

__all__ = ["NEW_TRACK_BASE", "added_track", "new_track_id", "touches", "apply_track_op", "keyframes",
           "is_keyframe", "track_frames", "make_copy", "copy_center", "make_keyframe", "make_interpolate", "make_merge",
           "make_split", "HAND_OPS", "TRACK_OPS"]

NEW_TRACK_BASE = 1_000_000_000  # tracks the user starts (source ids are far below: nuScenes / synthetic)
LEGACY_TRACK_BASE = 3_000_000_000  # adds of journals written before adds carried a track id
HAND_OPS = ("add", "pose", "size", "keyframe")  # box-scope records that make their box a keyframe


def added_track(e: Edit) -> int:
    """The track id of the box an ``add`` record places."""
    if e.track is not None:
        return int(e.track)
    return LEGACY_TRACK_BASE + zlib.crc32(str(e.id).encode())


def new_track_id(model: "EditModel") -> int:
    """A track id no applied edit uses yet (above NEW_TRACK_BASE)."""
    used = [int(v) for e in model.applied for v in (e.track, e.other)
            if v is not None and NEW_TRACK_BASE <= int(v) < LEGACY_TRACK_BASE]
    return max(used, default=NEW_TRACK_BASE) + 1


def _item_frames(e: Edit) -> set[int]:
    return {int(it["frame"]) for it in (e.items or [])}


def touches(e: Edit, frame: int, track_ids: set[int]) -> bool:
    """Whether edit ``e`` can change frame ``frame`` whose boxes have ``track_ids`` now."""
    if e.frame == frame:
        return True
    if e.scope != "track":
        return False
    if e.op == "interp":
        return frame in _item_frames(e)
    return int(e.track) in track_ids or (e.op == "merge" and int(e.other) in track_ids)  # type: ignore[arg-type]


def apply_track_op(e: Edit, boxes: Boxes, keys: list[str], frame: int,
                   world_from_rig: np.ndarray) -> tuple[Boxes, list[str]]:
    """Apply a merge / split / interp record to one frame's boxes (rig frame); new boxes and keys."""
    tid = np.asarray(boxes.track_id)
    if e.op == "merge":
        rows = np.flatnonzero(tid == int(e.other))  # type: ignore[arg-type]
        new_id = int(e.track)  # type: ignore[arg-type]
    elif e.op == "split":
        rows = np.flatnonzero(tid == int(e.track)) if frame >= e.frame else np.zeros(0, int)  # type: ignore[arg-type]
        new_id = int(e.other)  # type: ignore[arg-type]
    else:
        return _apply_interp(e, boxes, keys, frame, world_from_rig)
    if len(rows) == 0:
        return boxes, keys
    out = boxes.select(slice(None))
    out.track_id = out.track_id.copy()
    out.track_id[rows] = new_id
    return out, keys


def _apply_interp(e: Edit, boxes: Boxes, keys: list[str], frame: int,
                  world_from_rig: np.ndarray) -> tuple[Boxes, list[str]]:
    item = next((it for it in e.items or [] if int(it["frame"]) == frame), None)
    if item is None:
        return boxes, keys
    c, y = to_rig([item["center"]], [item["yaw"]], np.asarray(world_from_rig, np.float64)[None])
    rows = np.flatnonzero(np.asarray(boxes.track_id) == int(e.track))  # type: ignore[arg-type]
    size = np.asarray(item["size"], np.float32)
    if len(rows):
        out = boxes.select(slice(None))
        out.center, out.yaw, out.size = out.center.copy(), out.yaw.copy(), out.size.copy()
        out.center[rows], out.yaw[rows], out.size[rows] = c[0], y[0], size
        return out, keys
    new = Boxes(center=c, size=size[None], yaw=y, label=np.asarray([e.label]), track_id=np.asarray([e.track]),
                num_lidar_pts=np.asarray([-1]), num_radar_pts=np.asarray([-1]))
    return Boxes.concat([boxes, new]), keys + [f"n:{e.id}@{frame}"]


def is_keyframe(model: "EditModel", frame: int, key: str) -> bool:
    """Whether label ``key`` of ``frame`` is a keyframe (placed or edited by hand, or marked)."""
    mark = False
    for e in model.applied:
        if e.frame == frame and e.key == key and e.scope == "box":
            if e.op in HAND_OPS:
                mark = True
            elif e.op == "unkeyframe":
                mark = False
    return mark


def keyframes(model: "EditModel", track: int) -> list[tuple[int, str]]:
    """(frame, key) of the keyframes of ``track`` that exist now, in frame order."""
    seen: dict[tuple[int, str], bool] = {}
    for e in model.applied:
        if e.scope == "box" and (e.op in HAND_OPS or e.op == "unkeyframe"):
            seen[(int(e.frame), e.key)] = e.op != "unkeyframe"
    out = []
    for (frame, key), on in sorted(seen.items()):
        if not on or not model.frame_exists(frame):
            continue
        cur = model.corrected(frame)
        j = cur.index_of(key)
        if j is not None and int(cur.boxes.track_id[j]) == int(track):
            out.append((frame, key))
    return out


def track_frames(model: "EditModel", track: int, frames=None) -> list[int]:
    """Frames (of ``frames``, default all) where ``track`` has a box."""
    if frames is None:
        frames = range(model.n_frames or 0)
    return [i for i in frames if int(track) in set(np.asarray(model.corrected(i).boxes.track_id).tolist())]


def _box(model: "EditModel", frame: int, key: str):
    cur, j, T = model.current(frame, key)
    b = cur.boxes
    return b, j, T, int(b.track_id[j])


def _need_track(track: int, key: str) -> None:
    if track < 0:
        raise EditError(f"label {key} has no track id")


def make_copy(model: "EditModel", frame: int, key: str, to_frame: int) -> Edit:
    """An ``add`` on ``to_frame``: label ``key`` of ``frame`` at the same world yaw and, for a copy to the
    adjacent frame of a moving track, moved on at its velocity (:func:`copy_center`), same track."""
    b, j, T, track = _box(model, frame, key)
    _need_track(track, key)
    if to_frame == frame:
        raise EditError("copy to another frame than the one the box is on")
    if not model.frame_exists(to_frame):
        raise EditError(f"frame {to_frame} does not exist")
    if track_frames(model, track, [to_frame]):
        raise EditError(f"track {track} already has a box on frame {to_frame}")
    cw, yw = to_world(b.center[j][None], [b.yaw[j]], T[None])
    cw = copy_center(model, track, frame, to_frame, cw[0])[None]
    eid = uuid.uuid4().hex[:12]
    e = Edit(op="add", frame=int(to_frame), key=f"n:{eid}", id=eid, track=track,
             world={"center": [float(v) for v in cw[0]], "yaw": float(yw[0])},
             size=tuple(float(v) for v in b.size[j]), label=int(b.label[j]))
    validate_edit(e)
    return e


def copy_center(model: "EditModel", track: int, frame: int, to_frame: int, center_w: np.ndarray) -> np.ndarray:
    """World centre (m) of a copy of ``track``'s box from ``frame`` (at ``center_w``) to ``to_frame``:
    for a copy to the adjacent frame, the box moved on at the velocity the track had between the frame
    behind the source and the source (times: ``model.times`` when set, else the frame index); the same
    centre otherwise (a farther copy, or no box behind the source)."""
    step = to_frame - frame
    behind = frame - step
    if abs(step) != 1 or not model.frame_exists(behind):
        return center_w
    cur = model.corrected(behind)
    hit = np.flatnonzero(np.asarray(cur.boxes.track_id) == int(track))
    if len(hit) != 1:
        return center_w
    (pw,), _ = to_world(cur.boxes.center[hit][:1], [cur.boxes.yaw[hit[0]]], model.world_from_rig(behind)[None])
    t = (lambda f: float(model.times[f])) if model.times is not None else float
    dt_seen, dt_next = t(frame) - t(behind), t(to_frame) - t(frame)
    if dt_seen == 0.0:
        return center_w
    return center_w + (center_w - pw) * (dt_next / dt_seen)


def make_keyframe(model: "EditModel", frame: int, key: str, on: bool = True) -> Edit:
    model.current(frame, key)
    e = Edit(op="keyframe" if on else "unkeyframe", frame=int(frame), key=key)
    validate_edit(e)
    return e


def make_interpolate(model: "EditModel", frame: int, key: str) -> Edit:
    """One ``interp`` record: every frame between the first and last keyframe of ``key``'s track that is
    not a keyframe gets the box interpolated in the world frame (times: ``model.times`` when set, else
    the frame index)."""
    b, j, _, track = _box(model, frame, key)
    _need_track(track, key)
    kf = keyframes(model, track)
    if len(kf) < 2:
        raise EditError(f"track {track} has {len(kf)} keyframe(s); place, fit or mark at least two")
    kf_frames = [f for f, _ in kf]
    centers, yaws, sizes = [], [], []
    for f, k in kf:
        kb, kj, kT, _ = _box(model, f, k)
        cw, yw = to_world(kb.center[kj][None], [kb.yaw[kj]], kT[None])
        centers.append(cw[0]), yaws.append(yw[0]), sizes.append(kb.size[kj].astype(np.float64))
    fill = [f for f in range(kf_frames[0] + 1, kf_frames[-1]) if f not in set(kf_frames)]
    if not fill:
        raise EditError(f"the keyframes of track {track} leave no frame between them to fill")
    times = np.asarray(model.times, np.float64) if model.times is not None else None

    def t_of(fs):
        return np.asarray([times[f] if times is not None else float(f) for f in fs])
    try:
        out = interpolate_world(t_of(kf_frames), TrackBoxes(center=np.asarray(centers), yaw=np.asarray(yaws),
                                                            size=np.asarray(sizes)), t_of(fill))
    except DataError as err:
        raise EditError(str(err)) from err
    items = [{"frame": int(f), "center": [float(v) for v in out.center[n]], "yaw": float(out.yaw[n]),
              "size": [float(v) for v in out.size[n]]} for n, f in enumerate(fill)]
    e = Edit(op="interp", frame=int(frame), key=key, scope="track", track=track, label=int(b.label[j]), items=items)
    validate_edit(e)
    return e


def make_merge(model: "EditModel", frame: int, key: str, other: int) -> Edit:
    """Track ``other`` joins the track of ``key``; refused when both have a box on one frame."""
    _, _, _, track = _box(model, frame, key)
    _need_track(track, key)
    other = int(other)
    if other == track or other < 0:
        raise EditError(f"merge needs another track id than {track}, got {other}")
    have = {i for i in range(model.n_frames or 0)
            if {track, other} <= set(np.asarray(model.corrected(i).boxes.track_id).tolist())}
    if have:
        raise EditError(f"tracks {track} and {other} both have a box on frame {min(have)}; delete one first")
    if model.n_frames is not None and not track_frames(model, other):
        raise EditError(f"track {other} has no box")
    e = Edit(op="merge", frame=int(frame), key=key, scope="track", track=track, other=other)
    validate_edit(e)
    return e


def make_split(model: "EditModel", frame: int, key: str) -> Edit:
    """The boxes of ``key``'s track from ``frame`` on become a new track."""
    _, _, _, track = _box(model, frame, key)
    _need_track(track, key)
    e = Edit(op="split", frame=int(frame), key=key, scope="track", track=track, other=new_track_id(model))
    validate_edit(e)
    return e
