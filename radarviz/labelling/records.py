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

OPS = ("add", "pose", "size", "class", "delete", "ignore", "unignore")
Op = Literal["add", "pose", "size", "class", "delete", "ignore", "unignore"]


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

    op: add | pose | size | class | delete | ignore | unignore. frame: the frame the user edited on.
    key: the label's key (for ``add``: ``"n:" + id``). scope: "box" or "track" (track: ``track`` set).
    world: {"center": [x, y, z], "yaw": a} in the world frame (add, pose).
    delta: {"offset": [dx, dy, dz], "yaw": da} relative to the object's pose before the edit (pose).
    size: [length, width, height] (add, size). label: class id (add, class).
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
            raise EditError("an added box has no track; 'add' is box scope only")
        if e.track is None or int(e.track) < 0:
            raise EditError(f"label {e.key} has no track id; cannot apply to its track")
    if e.op == "add" and kind != "added":
        raise EditError(f"an added box needs an 'n:' key, got {e.key!r}")
    if e.op in ("add", "pose"):
        w = e.world
        if not isinstance(w, dict) or "center" not in w or "yaw" not in w:
            raise EditError(f"{e.op} edit needs world = {{center, yaw}}")
        if not isinstance(w["center"], (list, tuple)) or len(w["center"]) != 3:
            raise EditError("world.center must have 3 values")
        for v in list(w["center"]) + [w["yaw"]]:
            _num(v, "position and yaw")
        finite(list(w["center"]) + [w["yaw"]], "position and yaw")
        _bounded(w["center"], MAX_WORLD_M, "world position", "m")
        _bounded([w["yaw"]], MAX_YAW, "yaw", "rad")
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
    if e.op in ("add", "size"):
        if e.size is None or len(e.size) != 3:
            raise EditError(f"{e.op} edit needs size = [length, width, height]")
        for v in e.size:
            _num(v, "length, width and height")
        finite(e.size, "length, width and height")
        if min(e.size) <= 0 or max(e.size) > MAX_SIZE_M:
            raise EditError(f"length, width and height must be positive and at most {MAX_SIZE_M:g} m, "
                            f"got {list(e.size)}")
    if e.op in ("add", "class"):
        if e.label is None or isinstance(e.label, bool) or not isinstance(e.label, (int, np.integer)) \
                or not 0 <= int(e.label) < len(CLASS_NAMES):
            raise EditError(f"class must be 0..{len(CLASS_NAMES) - 1} ({', '.join(CLASS_NAMES)}), got {e.label!r}")
