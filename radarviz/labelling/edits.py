"""Label edits: a pure model of the user's corrections to a sequence's labels.

An edit is a plain record (radarviz.labelling.records.Edit, JSON-serialisable) addressed to a label by a stable key:

* ``"f{frame}:b{box}"`` — box ``box`` of the source labels of frame ``frame`` (the source order);
* ``"n:{edit_id}"``     — a box the user added (the id of its ``add`` edit).

``scope="track"`` makes a pose / size / class / delete / ignore edit apply to every frame's box with
the same ``track_id`` as the clicked one (track id -1 = unknown: refused).

Frames: the GUI works in the rig frame of the frame shown; edits are **stored in the world frame**
(``world`` = centre (m) and yaw (rad) in world, from ``frame.world_from_rig``). A pose edit also stores
its ``delta``: the motion relative to the object's own pose before the edit (offset in the object's
frame: x along its heading, y to its left, z up; yaw change). A box-scope pose edit puts the box at the
absolute world pose; a track-scope pose edit applies ``delta`` to the object's pose in every frame of
the track, so a correction follows the object as it moves.

Every label has a track id: an ``add`` carries the new box's (radarviz.labelling.tracks); the track
records (copy = an ``add`` with the source's track, keyframe marks, ``interp``, ``merge``, ``split``) are
defined and applied there. An edit that would change nothing is not journalled
(radarviz.labelling.noop).

Edits apply in their order; later edits see earlier ones (last write wins). Undo / redo move edits
between the applied list and a redo stack; a new edit clears the redo stack.

Physical bounds (an edit outside them is refused, and skipped with a warning when a journal holds it):
every number finite; length, width and height in (0, :data:`MAX_SIZE_M`] m; world centres within
:data:`MAX_WORLD_M` of the world origin (UTM-like map frames fit) and, checked against the frame's pose
by :meth:`EditModel.check_applicable`, within :data:`MAX_RANGE_M` of the ego; yaws and yaw changes
within +-2 pi; pose offsets within :data:`MAX_RANGE_M`. Edits carry no velocities (label files do, and
their readers bound speeds). An edit must address a frame that exists and a label that exists on it at
that point of the history (a source box not deleted, a box added earlier), and a track edit the track
of that label.
"""

from __future__ import annotations

import math
import threading
import uuid
from dataclasses import dataclass
from typing import Any, Callable

import numpy as np

from core import geometry
from core.types import CLASS_NAMES, Boxes
from radarviz.labelling import tracks as trk
from radarviz.labelling.records import (
    MAX_RANGE_M,
    MAX_SIZE_M,
    MAX_WORLD_M,
    OPS,
    Edit,
    EditError,
    finite,
    parse_key,
    source_key,
    validate_edit,
)

__all__ = ["Edit", "EditError", "EditModel", "OPS", "source_key", "parse_key", "validate_edit",
           "Corrected", "MAX_SIZE_M", "MAX_RANGE_M", "MAX_WORLD_M"]

@dataclass
class Corrected:
    """A frame's labels after the edits: boxes (rig frame), their keys (one per row) and what was deleted."""

    boxes: Boxes
    keys: list[str]
    deleted: list[str]
    fingerprint: tuple[str, ...] = ()  # ids of the edits that touched this frame (a cache key)

    def index_of(self, key: str) -> int | None:
        try:
            return self.keys.index(key)
        except ValueError:
            return None


FrameSource = Callable[[int], "tuple[Boxes | None, np.ndarray]"]
"""frame index -> (source labels in the rig frame or None, world_from_rig (4,4))."""


def _yaw_wrap(a: float) -> float:
    return float(geometry.wrap_angle(a))


def _apply_one(e: Edit, boxes: Boxes, keys: list[str], deleted: list[str], frame: int,
               world_from_rig: np.ndarray) -> tuple[Boxes, list[str]]:
    """Apply one edit to a frame's (already partly corrected) boxes; returns new boxes and keys."""
    if e.op == "add":
        if e.frame != frame:
            return boxes, keys
        rig_from_world = geometry.se3_inv(world_from_rig)
        c = geometry.apply(rig_from_world, np.asarray([e.world["center"]], np.float64))[0]
        yaw = _yaw_wrap(e.world["yaw"] + geometry.yaw_of(rig_from_world))
        new = Boxes(center=c[None], size=np.asarray([e.size]), yaw=np.asarray([yaw]), label=np.asarray([e.label]),
                    track_id=np.asarray([trk.added_track(e)]), num_lidar_pts=np.asarray([-1]),
                    num_radar_pts=np.asarray([-1]))
        return Boxes.concat([boxes, new]), keys + [e.key]
    if e.op in ("keyframe", "unkeyframe"):
        return boxes, keys
    if e.op in trk.TRACK_OPS:
        return trk.apply_track_op(e, boxes, keys, frame, world_from_rig)
    if e.scope == "track":
        rows = np.flatnonzero(boxes.track_id == int(e.track))
    else:
        if e.frame != frame or e.key not in keys:
            return boxes, keys
        rows = np.asarray([keys.index(e.key)])
    if len(rows) == 0:
        return boxes, keys
    out = boxes.select(slice(None))
    out.center = out.center.copy()
    out.yaw = out.yaw.copy()
    out.size = out.size.copy()
    out.label = out.label.copy()
    out.ignore = out.ignore.copy()
    if e.op == "delete":
        keep = np.ones(len(boxes), bool)
        keep[rows] = False
        deleted.extend(keys[i] for i in rows)
        return out.select(keep), [k for k, m in zip(keys, keep) if m]
    if e.op == "pose":
        if e.scope == "box":
            rig_from_world = geometry.se3_inv(world_from_rig)
            c = geometry.apply(rig_from_world, np.asarray([e.world["center"]], np.float64))[0]
            out.center[rows] = c
            out.yaw[rows] = _yaw_wrap(e.world["yaw"] + geometry.yaw_of(rig_from_world))
        else:
            off = np.asarray(e.delta["offset"], np.float64)
            yaw0 = out.yaw[rows].astype(np.float64)
            R = geometry.rot_z(yaw0)  # (n,3,3): object -> rig rotation
            out.center[rows] = out.center[rows] + np.einsum("nij,j->ni", R, off)
            out.yaw[rows] = geometry.wrap_angle(yaw0 + float(e.delta["yaw"]))
        if e.size is not None:  # a fit: pose and size in one record
            out.size[rows] = np.asarray(e.size, np.float32)
    elif e.op == "size":
        out.size[rows] = np.asarray(e.size, np.float32)
    elif e.op == "class":
        out.label[rows] = int(e.label)
    elif e.op in ("ignore", "unignore"):
        out.ignore[rows] = e.op == "ignore"
    return out, keys


class EditModel:
    """The applied edits of a session plus the redo stack; thread-safe (one lock).

    ``source(i)`` gives frame i's source labels (rig frame) and world_from_rig. ``make_*`` build a
    validated :class:`Edit` against the current corrected labels without applying it; ``push`` applies
    it (callers journal it first, see radarviz.labelling.journal.LabelStore). ``corrected(i)`` is cached per frame
    and invalidated by every change.
    """

    def __init__(self, source: FrameSource, n_frames: int | None = None) -> None:
        self._source = source
        self.n_frames = n_frames  # None: a frame exists when source(i) gives it
        self._lock = threading.RLock()
        self.applied: list[Edit] = []
        self.redo_stack: list[Edit] = []
        self._cache: dict[int, Corrected] = {}
        self.version = 0  # bumps on every change
        self.times: Any = None  # (n_frames,) s when known: interpolation is linear in time, else in frame index

    # ---- state changes -------------------------------------------------------------------------
    def push(self, e: Edit) -> None:
        validate_edit(e)
        with self._lock:
            self.applied.append(e)
            self.redo_stack.clear()
            self._changed(e)

    def undo(self) -> Edit | None:
        """Take back the last applied edit (None when there is none)."""
        with self._lock:
            if not self.applied:
                return None
            e = self.applied.pop()
            self.redo_stack.append(e)
            self._changed(e)
            return e

    def redo(self) -> Edit | None:
        with self._lock:
            if not self.redo_stack:
                return None
            e = self.redo_stack.pop()
            self.applied.append(e)
            self._changed(e)
            return e

    def _changed(self, e: Edit | None = None) -> None:
        """Forget the corrected labels ``e`` can change: its frame for a box-scope edit, all for a track."""
        if e is not None and e.scope == "box":
            self._cache.pop(e.frame, None)
        else:
            self._cache.clear()
        self.version += 1

    def frame_exists(self, frame: int) -> bool:
        if self.n_frames is not None:
            return 0 <= frame < self.n_frames
        try:
            self._source(frame)
        except (IndexError, KeyError):
            return False
        return True

    def check_applicable(self, e: Edit) -> None:
        """EditError unless ``e`` fits the labels as they are now: its frame exists, its label exists on
        that frame (an added box's key must not), a track edit names that label's track, and the
        box it places (for a track move: where its offset takes the box) is within MAX_RANGE_M of the
        frame's ego. Checked before an edit is journalled
        and for every edit a journal replays."""
        validate_edit(e)
        if not self.frame_exists(e.frame):
            n = "" if self.n_frames is None else f" (the sequence has frames 0..{self.n_frames - 1})"
            raise EditError(f"frame {e.frame} does not exist{n}")
        cur = self.corrected(e.frame)
        i = cur.index_of(e.key)
        if e.op == "add":
            if i is not None:
                raise EditError(f"label {e.key} already exists on frame {e.frame}")
        else:
            if i is None:
                raise EditError(f"label {e.key} does not exist on frame {e.frame} (deleted or never there)")
            if e.scope == "track" and int(cur.boxes.track_id[i]) != int(e.track):
                raise EditError(f"label {e.key} is on track {int(cur.boxes.track_id[i])}, not {e.track}")
        if e.op == "add" and e.track is not None and int(e.track) in set(cur.boxes.track_id.tolist()):
            raise EditError(f"track {e.track} already has a box on frame {e.frame}")
        for it in e.items or []:  # interp: every frame it fills exists, every box within range of its ego
            if not self.frame_exists(int(it["frame"])):
                raise EditError(f"interpolation fills frame {it['frame']}, which does not exist")
            d = float(np.linalg.norm(np.asarray(it["center"]) - self.world_from_rig(int(it["frame"]))[:3, 3]))
            if not d <= MAX_RANGE_M:
                raise EditError(f"interpolation puts a box {d:.0f} m from the ego on frame {it['frame']}")
        if e.op in ("add", "pose") and e.world is not None:
            _, world_from_rig = self._source(e.frame)
            ego = np.asarray(world_from_rig, np.float64)[:3, 3]
            dist = float(np.linalg.norm(np.asarray(e.world["center"], np.float64) - ego))
            if not dist <= MAX_RANGE_M:
                raise EditError(f"the box would be {dist:.0f} m from the ego (at most {MAX_RANGE_M:g} m)")
        if e.op == "pose" and e.scope == "track" and i is not None:
            # a track move applies its offset to the object's pose, not ``world``: check where the box
            # actually ends up on this frame, so repeated moves cannot walk a label past the bound
            off = np.asarray(e.delta["offset"], np.float64)  # type: ignore[index]
            c = cur.boxes.center[i].astype(np.float64) + geometry.rot_z(float(cur.boxes.yaw[i])) @ off
            dist = float(np.linalg.norm(c))  # rig frame: the ego is the origin
            if not dist <= MAX_RANGE_M:
                raise EditError(f"the track move would put the box {dist:.0f} m from the ego on frame {e.frame} "
                                f"(at most {MAX_RANGE_M:g} m)")

    def edits_on(self, frame: int) -> list[Edit]:
        with self._lock:
            return [e for e in self.applied if e.frame == frame]

    # ---- queries --------------------------------------------------------------------------------
    def corrected(self, frame: int) -> Corrected:
        """Frame ``frame``'s labels after all applied edits (rig frame), with row keys."""
        with self._lock:
            hit = self._cache.get(frame)
            if hit is not None:
                return hit
            edits = list(self.applied)
        src, world_from_rig = self._source(frame)
        boxes = Boxes.empty() if src is None else src.select(slice(None))
        keys = [source_key(frame, j) for j in range(len(boxes))]
        deleted: list[str] = []
        touched: list[str] = []
        for e in edits:  # the track ids of the boxes as they are at this point of the history
            if trk.touches(e, frame, set(np.asarray(boxes.track_id).tolist())):
                boxes, keys = _apply_one(e, boxes, keys, deleted, frame, world_from_rig)
                touched.append(e.id)
        out = Corrected(boxes=boxes, keys=keys, deleted=deleted, fingerprint=tuple(touched))
        with self._lock:
            self._cache[frame] = out
        return out

    def _need_frame(self, frame: int) -> None:
        if not self.frame_exists(frame):
            raise EditError(f"frame {frame} does not exist")

    def world_from_rig(self, frame: int) -> np.ndarray:
        """(4,4) pose of frame ``frame``."""
        return np.asarray(self._source(frame)[1], np.float64)

    def current(self, frame: int, key: str) -> tuple[Corrected, int, np.ndarray]:
        """(corrected labels of ``frame``, row of ``key``, world_from_rig); EditError when it is not there."""
        self._need_frame(frame)
        cur = self.corrected(frame)
        i = cur.index_of(key)
        if i is None:
            raise EditError(f"label {key} does not exist on frame {frame} (deleted or never there)")
        _, world_from_rig = self._source(frame)
        return cur, i, np.asarray(world_from_rig, np.float64)

    def _track_of(self, cur: Corrected, i: int, scope: str, key: str) -> int | None:
        if scope == "box":
            return None
        t = int(cur.boxes.track_id[i])
        if t < 0:
            raise EditError(f"label {key} has no track id; cannot apply to its track")
        return t

    # ---- edit builders (validated, not applied) -------------------------------------------------
    def make_add(self, frame: int, center_rig: Any, yaw_rig: float, size: Any, label: int,
                 track: int | None = None) -> Edit:
        """A new box at ``center_rig`` (m, rig frame of ``frame``) with yaw (rad), size (l, w, h), class,
        on ``track`` (None: a new track, radarviz.labelling.tracks.new_track_id)."""
        finite(list(np.ravel(center_rig)) + [yaw_rig], "position and yaw")
        self._need_frame(frame)
        _, world_from_rig = self._source(frame)
        cw = geometry.apply(np.asarray(world_from_rig, np.float64), np.asarray([center_rig], np.float64))[0]
        yw = _yaw_wrap(float(yaw_rig) + float(geometry.yaw_of(np.asarray(world_from_rig))))
        eid = uuid.uuid4().hex[:12]
        e = Edit(op="add", frame=int(frame), key=f"n:{eid}", id=eid,
                 track=trk.new_track_id(self) if track is None else int(track),
                 world={"center": [float(v) for v in cw], "yaw": yw},
                 size=tuple(float(v) for v in np.ravel(size)), label=_as_label(label))
        validate_edit(e)
        return e

    def make_pose(self, frame: int, key: str, center_rig: Any, yaw_rig: float, scope: str = "box",
                  size: Any = None) -> Edit:
        """Move / rotate label ``key`` to ``center_rig`` (m) and ``yaw_rig`` (rad) in frame's rig frame
        (and resize it to ``size`` (l, w, h) m when given: a fit is one record)."""
        finite(list(np.ravel(center_rig)) + [yaw_rig], "position and yaw")
        cur, i, world_from_rig = self.current(frame, key)
        c0 = cur.boxes.center[i].astype(np.float64)
        y0 = float(cur.boxes.yaw[i])
        c1 = np.asarray(center_rig, np.float64).reshape(3)
        off = geometry.rot_z(-y0) @ (c1 - c0)  # in the object's own frame
        cw = geometry.apply(world_from_rig, c1[None])[0]
        yw = _yaw_wrap(float(yaw_rig) + float(geometry.yaw_of(world_from_rig)))
        e = Edit(op="pose", frame=int(frame), key=key, scope=scope, track=self._track_of(cur, i, scope, key),
                 world={"center": [float(v) for v in cw], "yaw": yw},
                 delta={"offset": [float(v) for v in off], "yaw": _yaw_wrap(float(yaw_rig) - y0)},
                 size=None if size is None else tuple(float(v) for v in np.ravel(np.asarray(size, np.float64))))
        validate_edit(e)
        return e

    def make_size(self, frame: int, key: str, size: Any, scope: str = "box") -> Edit:
        cur, i, _ = self.current(frame, key)
        vals = np.ravel(np.asarray(size, dtype=np.float64))
        e = Edit(op="size", frame=int(frame), key=key, scope=scope, track=self._track_of(cur, i, scope, key),
                 size=tuple(float(v) for v in vals))
        validate_edit(e)
        return e

    def make_class(self, frame: int, key: str, label: int, scope: str = "box") -> Edit:
        cur, i, _ = self.current(frame, key)
        e = Edit(op="class", frame=int(frame), key=key, scope=scope, track=self._track_of(cur, i, scope, key),
                 label=_as_label(label))
        validate_edit(e)
        return e

    def make_flag(self, op: str, frame: int, key: str, scope: str = "box") -> Edit:
        """delete / ignore / unignore."""
        if op not in ("delete", "ignore", "unignore"):
            raise EditError(f"not a flag op: {op!r}")
        cur, i, _ = self.current(frame, key)
        e = Edit(op=op, frame=int(frame), key=key, scope=scope, track=self._track_of(cur, i, scope, key))
        validate_edit(e)
        return e


def _as_label(label: Any) -> int:
    if isinstance(label, str):
        if label not in CLASS_NAMES:
            raise EditError(f"unknown class {label!r} (one of {', '.join(CLASS_NAMES)})")
        return CLASS_NAMES.index(label)
    if isinstance(label, float):
        if not math.isfinite(label) or label != int(label):
            raise EditError(f"class must be an integer, got {label!r}")
    try:
        return int(label)
    except (TypeError, ValueError) as e:
        raise EditError(f"class must be an integer, got {label!r}") from e
