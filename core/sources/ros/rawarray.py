"""A vendor detection array read straight from a serialized message with numpy, without building one Python
object per detection (rosbags' deserializer does, ~35 ms for ARS548's 800-slot array).

The walk follows the message definition (``typestore.fielddefs``) over the bytes: ROS 1 is packed
little-endian; CDR (ROS 2) aligns each primitive to its size relative to the data after the 4-byte
encapsulation header, whose second byte gives the byte order. The target array's element must be a struct
of fixed-size numeric fields (nested structs allowed) with the same layout for every element; then its
columns are one structured ``np.frombuffer`` view. Anything else (strings or sequences inside the element,
a layout that shifts between elements, a walk that does not end at the message's end) returns None and
the caller falls back to rosbags. The equality of both paths is tested on every vendor fixture.
"""

from __future__ import annotations

import struct
from typing import Any

import numpy as np

__all__ = ["raw_columns", "raw_header"]

_SIZE = {"bool": 1, "byte": 1, "char": 1, "int8": 1, "uint8": 1, "int16": 2, "uint16": 2, "int32": 4, "uint32": 4,
         "float32": 4, "int64": 8, "uint64": 8, "float64": 8}
_NP = {"bool": "u1", "byte": "u1", "char": "u1", "int8": "i1", "uint8": "u1", "int16": "i2", "uint16": "u2",
       "int32": "i4", "uint32": "u4", "float32": "f4", "int64": "i8", "uint64": "u8", "float64": "f8"}
_BASE, _NAME, _ARRAY, _SEQUENCE = 1, 2, 3, 4


class _Unsupported(Exception):
    pass


class _Walk:
    def __init__(self, raw: bytes | memoryview, defs: dict, cdr: bool, target: str, scalars: set[str],
                 cache: dict) -> None:
        self.cache = cache  # (element type, start mod 8, byte order) -> layout / dtype: the same every message
        self.raw = memoryview(raw)
        self.defs = defs
        self.cdr = cdr
        self.base = 4 if cdr else 0
        self.order = "<" if (not cdr or self.raw[1] == 1) else ">"
        self.pos = 0  # relative to self.base
        self.target = target
        self.want = scalars
        self.values: dict[str, int] = {}
        self.array: np.ndarray | None = None

    def align(self, n: int) -> None:
        if self.cdr and n > 1:
            self.pos += (-self.pos) % n

    def u32(self) -> int:
        self.align(4)
        (v,) = struct.unpack_from(self.order + "I", self.raw, self.base + self.pos)
        self.pos += 4
        return int(v)

    def message(self, typ: str, prefix: str) -> None:
        if typ not in self.defs:
            raise _Unsupported(typ)
        for name, (node, desc) in self.defs[typ][1]:
            path = prefix + name
            if node == _BASE:
                self.base_field(desc[0], path)
            elif node == _NAME:
                self.message(desc, path + ".")
            else:
                (sub, sub_desc), length = desc
                n = int(length) if node == _ARRAY else self.u32()
                if path == self.target and sub == _NAME:
                    self.take(sub_desc, n)
                elif sub == _BASE and sub_desc[0] in _SIZE:
                    self.align(_SIZE[sub_desc[0]])
                    self.pos += n * _SIZE[sub_desc[0]]
                elif sub == _BASE:
                    for _ in range(n):
                        self.base_field(sub_desc[0], "")
                else:
                    for _ in range(n):
                        self.message(sub_desc, "")

    def base_field(self, typ: str, path: str) -> None:
        if typ == "string":
            k = self.u32()
            self.pos += k
            return
        if typ not in _SIZE:
            raise _Unsupported(typ)
        self.align(_SIZE[typ])
        if path in self.want:
            (v,) = struct.unpack_from(self.order + _struct(typ), self.raw, self.base + self.pos)
            self.values[path] = int(v)
        self.pos += _SIZE[typ]

    def layout(self, typ: str, start: int) -> tuple[list[tuple[str, str, int]], int]:
        """(name, numpy type, offset from start) of a fixed-size struct placed at ``start``, and its size."""
        key = ("layout", typ, start % 8 if self.cdr else 0)
        if key not in self.cache:
            self.cache[key] = self._layout(typ, start % 8 if self.cdr else 0)
        return self.cache[key]

    def _layout(self, typ: str, start: int) -> tuple[list[tuple[str, str, int]], int]:
        out: list[tuple[str, str, int]] = []
        pos = start

        def walk(t: str, prefix: str) -> None:
            nonlocal pos
            if t not in self.defs:
                raise _Unsupported(t)
            for name, (node, desc) in self.defs[t][1]:
                if node == _BASE and desc[0] in _SIZE:
                    size = _SIZE[desc[0]]
                    if self.cdr:
                        pos += (-pos) % size
                    out.append((prefix + name, _NP[desc[0]], pos - start))
                    pos += size
                elif node == _NAME:
                    walk(desc, f"{prefix}{name}.")
                else:
                    raise _Unsupported(f"{t}.{name}")
        walk(typ, "")
        return out, pos - start

    def take(self, typ: str, n: int) -> None:
        fields, size = self.layout(typ, self.pos)
        if n <= 1 or self.layout(typ, self.pos + size) == (fields, size):  # one layout for every element
            if size == 0 or self.base + self.pos + n * size > len(self.raw):
                raise _Unsupported("short")
            key = ("dtype", typ, self.pos % 8 if self.cdr else 0, self.order)
            if key not in self.cache:
                self.cache[key] = np.dtype({"names": [f for f, _, _ in fields], "formats": [self.order + t for _, t, _ in
                                            fields], "offsets": [o for _, _, o in fields], "itemsize": size})
            dt = self.cache[key]
            self.array = np.frombuffer(self.raw, dtype=dt, count=n, offset=self.base + self.pos)
            self.pos += n * size
            return
        # CDR: the padding inside an element depends on where it starts (mod 8): one layout per phase, each
        # element's start found by stepping, every column gathered at its offsets
        by_phase: dict[int, tuple[list[tuple[str, str, int]], int]] = {}
        starts = np.empty(n, np.int64)
        phases = np.empty(n, np.int64)
        pos = self.pos
        for i in range(n):
            ph = pos % 8
            if ph not in by_phase:
                by_phase[ph] = self.layout(typ, ph)
            starts[i], phases[i] = pos, ph
            pos += by_phase[ph][1]
        if self.base + pos > len(self.raw):
            raise _Unsupported("short")
        buf = np.frombuffer(self.raw, np.uint8)
        cols = {}
        names = [f for f, _, _ in fields]
        for j, (name, typ_np, _) in enumerate(fields):
            off = np.zeros(8, np.int64)
            for ph, (lay, _size) in by_phase.items():
                off[ph] = lay[j][2]
            k = np.dtype(typ_np).itemsize
            idx = (self.base + starts + off[phases])[:, None] + np.arange(k)
            cols[name] = np.ascontiguousarray(buf[idx]).view(self.order + typ_np).reshape(n)
        rec = np.empty(n, dtype=[(nm, cols[nm].dtype) for nm in names])
        for nm in names:
            rec[nm] = cols[nm]
        self.array = rec
        self.pos = pos


def _struct(typ: str) -> str:
    return {"bool": "B", "byte": "B", "char": "B", "int8": "b", "uint8": "B", "int16": "h", "uint16": "H",
            "int32": "i", "uint32": "I", "int64": "q", "uint64": "Q", "float32": "f", "float64": "d"}[typ]


def raw_columns(raw: bytes | memoryview, fielddefs: Any, msgtype: str, array_path: str, names: tuple[str, ...], *,
                cdr: bool, count_field: str | None = None, cache: dict | None = None) -> dict[str, np.ndarray] | None:
    """The columns ``names`` of the struct array at ``array_path`` of one serialized message -> {name: (N,) f64},
    cut to the valid count (``count_field``); None where the fast path does not apply (see the module docstring).
    ``cache``: a dict kept per topic (one message definition) to reuse the element layouts across messages."""
    w = _Walk(raw, fielddefs, cdr, array_path, {count_field} if count_field else set(), {} if cache is None else cache)
    try:
        w.message(msgtype, "")
    except (_Unsupported, struct.error, ValueError, KeyError):
        return None
    rest = len(w.raw) - w.base - w.pos
    if w.array is None or not (0 <= rest <= (7 if cdr else 0)):
        return None
    arr = w.array
    if count_field:
        if count_field not in w.values or not 0 <= w.values[count_field] <= len(arr):
            return None  # the slow path reports it
        arr = arr[: w.values[count_field]]
    if not set(names) <= set(arr.dtype.names or ()):
        return None
    return {n: arr[n].astype(np.float64) for n in names}


def raw_header(raw: bytes | memoryview, fielddefs: Any, msgtype: str, *, cdr: bool) -> tuple[str, int] | None:
    """(frame id, stamp ns) of a serialized message whose first field is std_msgs/Header; None otherwise."""
    fields = fielddefs.get(msgtype, (None, []))[1]
    if not fields or fields[0][1] != (_NAME, "std_msgs/msg/Header"):
        return None
    b = memoryview(raw)
    try:
        if cdr:
            order = "<" if b[1] == 1 else ">"
            sec, nsec, k = struct.unpack_from(order + "iII", b, 4)
            fid = bytes(b[16:16 + k]).rstrip(b"\0")
        else:
            sec, nsec, k = struct.unpack_from("<IIi", b, 4)
            fid = bytes(b[16:16 + k])
        return fid.decode("utf-8", "replace"), int(sec) * 1_000_000_000 + int(nsec)
    except (struct.error, ValueError):
        return None
