"""Vendor radar messages: arrays of detection structs (or parallel arrays of numbers) found from the
message definition the bag carries, and decoded into numeric columns.

rosbags' AnyReader registers the definitions stored in the bag (ROS 1 connection records, ROS 2 mcap
schemas, ROS 2 sqlite3 bags of format 8 and later); :func:`layouts` walks one such definition
(``typestore.fielddefs``) and lists every candidate array: a sequence or fixed-size array of a struct
with numeric fields (nested structs flattened as dotted names, ``general.dist_long``), or two or more
numeric sequences side by side (one per column). A fixed-size array comes with the field that says how
many entries are valid when the message has one (ARS548's ``list_numofdetections``).

Nothing here reads a bag; :func:`extract` takes one deserialized message.
"""

from __future__ import annotations

from dataclasses import dataclass
from operator import attrgetter
from typing import Any, Callable

import numpy as np

from core.errors import DataError
from core.sources.ros.columns import ColumnMap, norm, resolve

__all__ = ["ArrayLayout", "layouts", "best_layout", "extract", "NUMERIC"]

NUMERIC = frozenset({"bool", "byte", "char", "int8", "uint8", "int16", "uint16", "int32", "uint32", "int64",
                     "uint64", "float32", "float64"})
_BASE, _NAME, _ARRAY, _SEQUENCE = 1, 2, 3, 4  # rosbags.typesys.base.Nodetype
_MAX_DEPTH = 4  # sub-messages followed when looking for arrays / flattening a struct
_COUNT_KEYS = frozenset(k for a in ("numofdetections", "num_detections", "numdetections", "n_detections",
                                    "num_of_detections", "numberofdetections", "detection_count",
                                    "num_clusters", "numofclusters", "n_clusters", "num_points",
                                    "numofobjects", "num_objects") for k in norm(a))


@dataclass(frozen=True)
class ArrayLayout:
    """One candidate detection array of a message type.

    path: dotted attribute path from the message to the array (``Detections``, ``list_detections``) or,
    for parallel arrays, to the struct that holds them ("" = the message itself). columns: numeric
    fields of one element (dotted inside nested structs), or the parallel arrays' names. fixed: a
    fixed-size array (``Detection[800]``); count_field: the message field (dotted) holding the valid count."""

    path: str
    kind: str  # "structs" | "parallel"
    columns: tuple[str, ...]
    fixed: bool = False
    count_field: str | None = None

    @property
    def name(self) -> str:
        return self.path if self.kind == "structs" else (self.path + ".*" if self.path else "*")

    def column_map(self, overrides: dict[str, str] | None = None) -> ColumnMap:
        return resolve(self.columns, {k: v for k, v in (overrides or {}).items() if k != "count"})


def _struct_leaves(fielddefs: dict, msgtype: str, prefix: str, depth: int) -> list[str]:
    """Numeric scalar fields of a struct, nested structs flattened (dotted)."""
    if msgtype not in fielddefs or depth > _MAX_DEPTH:
        return []
    out = []
    for name, (node, desc) in fielddefs[msgtype][1]:
        if node == _BASE and desc[0] in NUMERIC:
            out.append(prefix + name)
        elif node == _NAME and not desc.startswith(("std_msgs/msg/Header", "builtin_interfaces/")):
            out += _struct_leaves(fielddefs, desc, f"{prefix}{name}.", depth + 1)
    return out


def layouts(fielddefs: dict, msgtype: str) -> list[ArrayLayout]:
    """Every candidate detection array of ``msgtype`` (see the module docstring), in definition order."""
    out: list[ArrayLayout] = []

    def walk(typ: str, prefix: str, depth: int) -> None:
        if typ not in fielddefs or depth > _MAX_DEPTH:
            return
        parallel = []
        scalars = []
        for name, (node, desc) in fielddefs[typ][1]:
            if node in (_ARRAY, _SEQUENCE):
                (sub_node, sub_desc), length = desc
                if sub_node == _NAME:
                    cols = _struct_leaves(fielddefs, sub_desc, "", depth + 1)
                    if len(cols) >= 2:
                        out.append(ArrayLayout(prefix + name, "structs", tuple(cols), fixed=node == _ARRAY))
                elif sub_node == _BASE and sub_desc[0] in NUMERIC and sub_desc[0] not in ("byte", "char") \
                        and node == _SEQUENCE:
                    parallel.append(name)
            elif node == _BASE and desc[0] in NUMERIC:
                scalars.append(prefix + name)
            elif node == _NAME and not desc.startswith(("std_msgs/msg/Header", "builtin_interfaces/")):
                walk(desc, f"{prefix}{name}.", depth + 1)
        if len(parallel) >= 2:
            out.append(ArrayLayout(prefix.rstrip("."), "parallel", tuple(parallel)))
        counts = [s for s in scalars if any(k.endswith(c) for k in norm(s) for c in _COUNT_KEYS)]
        if counts:  # the valid count of the fixed-size arrays found at this level
            for i, lay in enumerate(out):
                if lay.fixed and lay.count_field is None and lay.path.startswith(prefix):
                    out[i] = ArrayLayout(lay.path, lay.kind, lay.columns, True, counts[0])

    walk(msgtype, "", 0)
    return out


def best_layout(found: list[ArrayLayout], array: str | None = None,
                overrides: dict[str, str] | None = None) -> ArrayLayout | None:
    """The layout named ``array`` (its path), else the first whose columns give a position and a radial
    velocity, else the first with the most columns (None: no candidate, or ``array`` not among them)."""
    if array is not None:
        return next((lay for lay in found if array in (lay.path, lay.name)), None)
    usable = [lay for lay in found if (cm := lay.column_map(overrides)).has_position and cm.has_velocity]
    pool = usable or found
    return max(pool, key=lambda lay: len(lay.columns)) if pool else None


def _getter(names: tuple[str, ...]) -> Callable[[Any], Any]:
    g = attrgetter(*names)
    return (lambda o: (g(o),)) if len(names) == 1 else g


def extract(msg: Any, layout: ArrayLayout, names: tuple[str, ...], *, where: str,
            count_field: str | None = None) -> dict[str, np.ndarray]:
    """The columns ``names`` of one message's detection array -> {name: (N,) float64}.

    A fixed-size array is cut to the message's valid count (``count_field``, default the layout's)."""
    parent = attrgetter(layout.path)(msg) if layout.path else msg
    if layout.kind == "parallel":
        cols = {n: np.asarray(getattr(parent, n), dtype=np.float64).reshape(-1) for n in names}
        lens = {len(v) for v in cols.values()}
        if len(lens) > 1:
            raise DataError(f"{where}: the arrays {', '.join(names)} have different lengths "
                            f"({', '.join(str(len(v)) for v in cols.values())})")
        return cols
    items = parent
    cf = count_field or layout.count_field
    if cf is not None:
        k = attrgetter(cf)(msg)
        if not 0 <= int(k) <= len(items):
            raise DataError(f"{where}: {cf} = {int(k)} but {layout.path} holds {len(items)} entries")
        items = items[: int(k)]
    g = _getter(names)
    a = np.array([g(d) for d in items], dtype=np.float64).reshape(len(items), len(names))
    return {n: a[:, j] for j, n in enumerate(names)}
