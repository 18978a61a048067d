"""A label edit as a record: its key scheme, its fields, its JSON form and its validation against
the physical bounds (see radarviz.labelling.edits for what edits mean and how they apply)."""

from __future__ import annotations

import dataclasses
import math
import uuid
from dataclasses import dataclass, field
from typing import Any, Literal

import numpy as np

from core.errors import DataError
from core.types import CLASS_NAMES

__all__ = ["Edit", "EditError", "OPS", "source_key", "parse_key", "validate_edit", "MAX_SIZE_M", "MAX_RANGE_M",
           "MAX_WORLD_M", "MAX_YAW", "finite"]

MAX_SIZE_M = 50.0  # longest box side: a road train is ~50 m; anything larger is a typo
MAX_RANGE_M = 1000.0  # a label farther than this from the ego is beyond any radar or LiDAR
MAX_WORLD_M = 1.0e7  # |world coordinate|: fits UTM-like map frames, far below float32 trouble
MAX_YAW = 2.0 * math.pi  # stored yaws are wrapped to [-pi, pi); a little slack for rounding

OPS = ("add", "pose", "size", "class", "delete", "ignore", "unignore", "keyframe", "unkeyframe", "merge", "split",
       "interp")
Op = Literal["add", "pose", "size", "class", "delete", "ignore", "unignore", "keyframe", "unkeyframe", "merge", "split",
             "interp"]
TRACK_OPS = ("merge", "split", "interp")  # whole-track records (scope "track", see radarviz.labelling.tracks)
MAX_ITEMS = 100_000  # boxes one interpolation record may place (a long drive at 20 Hz)


class EditError(DataError):
    """An edit that cannot be applied (NaN, negative size, unknown label, ...); the GUI shows the message."""


def source_key(frame: int, box: int) -> str:
    """Key of box ``box`` (source order) of frame ``frame``'s labels."""
    return f"f{int(frame)}:b{int(box)}"


def parse_key(key: str) -> tuple[str, Any]:
    """``"f3:b1"`` -> ("source", (3, 1)); ``"n:abc"`` -> ("added", "abc"). EditError otherwise."""
    if isinstance(key, str):
        if key.startswith("n:") and len(key) > 2:
            return "added", key[2:]
        if key.startswith("f") and ":b" in key:
            a, b = key[1:].split(":b", 1)
            if a.isdigit() and b.isdigit():
                return "source", (int(a), int(b))
    raise EditError(f"bad label key {key!r} (expected 'f<frame>:b<box>' or 'n:<id>')")


@dataclass(frozen=True)
class Edit:
    """One label edit. Units: metres, radians; ``world`` / ``size`` / ``delta`` as in the module doc.

    op: add | pose | size | class | delete | ignore | unignore | keyframe | unkeyframe | merge | split |
    interp. frame: the frame the user edited on.
    key: the label's key (for ``add``: ``"n:" + id``). scope: "box" or "track" (track: ``track`` set).
    world: {"center": [x, y, z], "yaw": a} in the world frame (add, pose).
    delta: {"offset": [dx, dy, dz], "yaw": da} relative to the object's pose before the edit (pose).
    size: [length, width, height] (add, size; pose: optional, a fit sets pose and size in one record).
    label: class id (add, class, interp). track: the label's track (track scope; add: the new box's track,
    a copy's source track). other: the track merged into ``track`` (merge), the new id of the part from
    ``frame`` on (split). items: [{frame, center, yaw, size}] world poses the interpolation puts (interp).
    """

    op: str
    frame: int
    key: str
    id: str = field(default_factory=lambda: uuid.uuid4().hex[:12])
    scope: str = "box"
    track: int | None = None
    world: dict | None = None
    delta: dict | None = None
    size: tuple[float, float, float] | None = None
    label: int | None = None
    other: int | None = None
    items: list | None = None

    def to_dict(self) -> dict[str, Any]:
        d = {k: v for k, v in dataclasses.asdict(self).items() if v is not None}
        if self.size is not None:
            d["size"] = [float(v) for v in self.size]
        return d

    @classmethod
    def from_dict(cls, d: Any) -> "Edit":
        """Build and validate; EditError names the problem."""
        if not isinstance(d, dict):
            raise EditError(f"edit must be a JSON object, got {type(d).__name__}")
        names = {f.name for f in dataclasses.fields(cls)}
        unknown = set(d) - names
        if unknown:
            raise EditError(f"edit has unknown keys {sorted(unknown)}")
        for k in ("op", "frame", "key"):
            if k not in d:
                raise EditError(f"edit lacks '{k}'")
        kw = dict(d)
        if kw.get("size") is not None:
            if not isinstance(kw["size"], (list, tuple)) or len(kw["size"]) != 3:
                raise EditError(f"size must be [length, width, height], got {kw['size']!r}")
            kw["size"] = tuple(_num(v, "size") for v in kw["size"])
        if not isinstance(kw["frame"], int) or isinstance(kw["frame"], bool):
            raise EditError(f"frame must be an integer, got {kw['frame']!r}")
        if not isinstance(kw.get("id", ""), str):
            raise EditError("id must be a string")
        e = cls(**kw)
        validate_edit(e)
        return e


def _num(v: Any, what: str) -> float:
    if isinstance(v, bool) or not isinstance(v, (int, float)):
        raise EditError(f"{what}: expected a number, got {v!r}")
    return float(v)


def finite(values: Any, what: str) -> None:
    arr = np.asarray(values, dtype=np.float64)
    if not np.all(np.isfinite(arr)):
        raise EditError(f"{what} must be finite numbers, got {np.asarray(values).tolist()}")


def _bounded(values: Any, limit: float, what: str, unit: str) -> None:
    arr = np.abs(np.asarray(values, dtype=np.float64))
    if np.any(arr > limit):
        raise EditError(f"{what} must be within +-{limit:g} {unit}, got {np.asarray(values).tolist()}")


def _check_size(size: Any, what: str) -> None:
    if not isinstance(size, (list, tuple)) or len(size) != 3:
        raise EditError(f"{what} needs size = [length, width, height]")
    for v in size:
        _num(v, "length, width and height")
    finite(size, "length, width and height")
    if min(size) <= 0 or max(size) > MAX_SIZE_M:
        raise EditError(f"length, width and height must be positive and at most {MAX_SIZE_M:g} m, got {list(size)}")


def _check_pose(center: Any, yaw: Any, what: str) -> None:
    if not isinstance(center, (list, tuple)) or len(center) != 3:
        raise EditError(f"{what}.center must have 3 values")
    for v in list(center) + [yaw]:
        _num(v, "position and yaw")
    finite(list(center) + [yaw], "position and yaw")
    _bounded(center, MAX_WORLD_M, "world position", "m")
    _bounded([yaw], MAX_YAW, "yaw", "rad")


def _is_track_id(v: Any) -> bool:
    return v is not None and not isinstance(v, bool) and isinstance(v, (int, np.integer)) and int(v) >= 0


def _validate_track_op(e: Edit) -> None:
    """merge / split / interp and the keyframe marks (see radarviz.labelling.tracks)."""
    if e.op in ("keyframe", "unkeyframe") and e.scope != "box":
        raise EditError(f"{e.op} marks one box; scope must be 'box'")
    if e.op not in TRACK_OPS:
        return
    if e.scope != "track" or not _is_track_id(e.track):
        raise EditError(f"{e.op} is a whole-track edit: it needs scope 'track' and the label's track id")
    if e.op in ("merge", "split") and (not _is_track_id(e.other) or int(e.other) == int(e.track)):  # type: ignore[arg-type]
        raise EditError(f"{e.op} needs another track id (other >= 0, not {e.track}), got {e.other!r}")
    if e.op == "interp":
        items = e.items
        if not isinstance(items, list) or not 0 < len(items) <= MAX_ITEMS:
            raise EditError(f"interp needs 1..{MAX_ITEMS} items [{{frame, center, yaw, size}}]")
        for it in items:
            if not isinstance(it, dict) or set(it) != {"frame", "center", "yaw", "size"}:
                raise EditError("each interp item is {frame, center, yaw, size}")
            if isinstance(it["frame"], bool) or not isinstance(it["frame"], int) or it["frame"] < 0:
                raise EditError(f"interp item frame must be an integer >= 0, got {it['frame']!r}")
            _check_pose(it["center"], it["yaw"], "interp item")
            _check_size(it["size"], "interp item")


def validate_edit(e: Edit) -> None:
    """Refuse edits that cannot make a valid box: NaN / inf, values outside the physical bounds of the
    module doc, unknown class, bad scope, frame or key. Needs no frame data (see check_applicable)."""
    if e.op not in OPS:
        raise EditError(f"unknown edit op {e.op!r} (one of {', '.join(OPS)})")
    if isinstance(e.frame, bool) or not isinstance(e.frame, (int, np.integer)) or e.frame < 0:
        raise EditError(f"frame must be an integer >= 0, got {e.frame!r}")
    if not isinstance(e.key, str):
        raise EditError(f"bad label key {e.key!r} (expected 'f<frame>:b<box>' or 'n:<id>')")
    kind, where = parse_key(e.key)
    if kind == "source" and where[0] != e.frame:
        raise EditError(f"label {e.key} belongs to frame {where[0]}, not to the edited frame {e.frame}")
    if e.op == "add" and e.key != f"n:{e.id}":
        raise EditError(f"an added box's key must be 'n:' + its edit id, got {e.key!r} for id {e.id!r}")
    if e.track is not None and (isinstance(e.track, bool) or not isinstance(e.track, (int, np.integer))):
        raise EditError(f"track must be an integer, got {e.track!r}")
    if e.scope not in ("box", "track"):
        raise EditError(f"scope must be 'box' or 'track', got {e.scope!r}")
    if e.scope == "track":
        if e.op == "add":
            raise EditError("'add' is box scope only (the new box's track id goes in 'track')")
        if e.track is None or int(e.track) < 0:
            raise EditError(f"label {e.key} has no track id; cannot apply to its track")
    if e.op == "add" and kind != "added":
        raise EditError(f"an added box needs an 'n:' key, got {e.key!r}")
    if e.op == "add" and e.track is not None and int(e.track) < 0:
        raise EditError(f"an added box's track must be >= 0, got {e.track!r}")
    if e.other is not None and not _is_track_id(e.other):
        raise EditError(f"other must be a track id >= 0, got {e.other!r}")
    if e.items is not None and e.op != "interp":
        raise EditError(f"only interp edits carry items, not {e.op}")
    _validate_track_op(e)
    if e.op in ("add", "pose"):
        w = e.world
        if not isinstance(w, dict) or "center" not in w or "yaw" not in w:
            raise EditError(f"{e.op} edit needs world = {{center, yaw}}")
        _check_pose(w["center"], w["yaw"], "world")
    if e.op == "pose":
        d = e.delta
        if not isinstance(d, dict) or "offset" not in d or "yaw" not in d \
                or not isinstance(d["offset"], (list, tuple)) or len(d["offset"]) != 3:
            raise EditError("pose edit needs delta = {offset: [dx, dy, dz], yaw}")
        for v in list(d["offset"]) + [d["yaw"]]:
            _num(v, "pose change")
        finite(list(d["offset"]) + [d["yaw"]], "pose change")
        _bounded(d["offset"], MAX_RANGE_M, "pose offset", "m")
        _bounded([d["yaw"]], MAX_YAW, "yaw change", "rad")
    if e.op in ("add", "size") or (e.op == "pose" and e.size is not None):
        _check_size(e.size, f"{e.op} edit")
    if e.op in ("add", "class", "interp"):
        if e.label is None or isinstance(e.label, bool) or not isinstance(e.label, (int, np.integer)) \
                or not 0 <= int(e.label) < len(CLASS_NAMES):
            raise EditError(f"class must be 0..{len(CLASS_NAMES) - 1} ({', '.join(CLASS_NAMES)}), got {e.label!r}")
