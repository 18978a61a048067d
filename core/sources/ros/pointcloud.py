"""sensor_msgs/PointCloud2 <-> numpy columns, vectorised (no per-point Python).

A structured dtype is built from the message's ``fields`` (datatype 1..8 -> i1 u1 i2 u2 i4 u4 f4 f8,
byte offsets, ``point_step`` as itemsize so padding between fields and at the end of each point
is skipped, ``is_bigendian`` for the byte order, ``row_step`` padding at the end of each row
dropped). Layout errors (a field past point_step, rows shorter than width * point_step, too few
bytes, unknown datatypes, duplicate names) are DataErrors naming the bag and topic.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from core.errors import DataError

__all__ = ["DATATYPES", "to_columns", "from_columns"]

DATATYPES: dict[int, str] = {1: "i1", 2: "u1", 3: "i2", 4: "u2", 5: "i4", 6: "u4", 7: "f4", 8: "f8"}
_CODES: dict[str, int] = {v: k for k, v in DATATYPES.items()}


def to_columns(msg: Any, *, where: str = "PointCloud2") -> dict[str, np.ndarray]:
    """Decode a PointCloud2 into ``{field name: (N,) native-endian array}`` (N = width * height).

    Fields with count > 1 give (N, count) arrays. ``where`` names the bag/topic in error messages.
    """
    width, height = int(msg.width), int(msg.height)
    point_step, row_step = int(msg.point_step), int(msg.row_step)
    n = width * height
    order = ">" if bool(msg.is_bigendian) else "<"
    names, formats, offsets = [], [], []
    for f in msg.fields:
        dt = DATATYPES.get(int(f.datatype))
        if dt is None:
            raise DataError(f"{where}: field {f.name!r} has unknown PointField datatype {f.datatype} (1..8 known)")
        if f.name in names:
            raise DataError(f"{where}: field {f.name!r} appears twice")
        count = max(int(f.count), 1)
        size = np.dtype(dt).itemsize * count
        if int(f.offset) + size > point_step:
            raise DataError(f"{where}: field {f.name!r} (offset {f.offset}, {size} bytes) runs past point_step "
                            f"{point_step}")
        names.append(f.name)
        formats.append((order + dt, (count,)) if count > 1 else order + dt)
        offsets.append(int(f.offset))
    if n == 0:
        return {nm: np.zeros(0, np.dtype(fm if isinstance(fm, str) else fm[0]).newbyteorder("=")) for nm, fm in
                zip(names, formats)}
    if point_step <= 0:
        raise DataError(f"{where}: point_step is {point_step}")
    if row_step < width * point_step:
        raise DataError(f"{where}: row_step {row_step} < width {width} x point_step {point_step}")
    data = np.frombuffer(memoryview(msg.data), dtype=np.uint8) if not isinstance(msg.data, np.ndarray) else msg.data
    need = (height - 1) * row_step + width * point_step
    if data.size < need:
        raise DataError(f"{where}: data has {data.size} bytes, the layout needs {need} "
                        f"({height} rows x {row_step} bytes): truncated message")
    if row_step != width * point_step and height > 1:
        rows = np.lib.stride_tricks.as_strided(data, shape=(height, width * point_step), strides=(row_step, 1))
        data = np.ascontiguousarray(rows).reshape(-1)
    else:
        data = np.ascontiguousarray(data[: n * point_step])
    dtype = np.dtype({"names": names, "formats": formats, "offsets": offsets, "itemsize": point_step})
    rec = data.view(dtype)
    out: dict[str, np.ndarray] = {}
    for nm in names:
        col = rec[nm]
        out[nm] = col.astype(col.dtype.newbyteorder("="), copy=True)
    return out


def from_columns(ts: Any, header: Any, columns: dict[str, np.ndarray], *, is_bigendian: bool = False,
                 pad_to: int = 0) -> Any:
    """Build a PointCloud2 (height 1, packed, optional trailing padding per point up to ``pad_to`` bytes)
    from ``{name: (N,) array}``; each array's dtype (i1..f8) sets the datatype."""
    PointField = ts.types["sensor_msgs/msg/PointField"]
    PC2 = ts.types["sensor_msgs/msg/PointCloud2"]
    order = ">" if is_bigendian else "<"
    names = list(columns)
    n = len(next(iter(columns.values()))) if columns else 0
    fields, fmts, offsets, off = [], [], [], 0
    for nm in names:
        base = np.dtype(columns[nm].dtype).str[1:]
        if base not in _CODES:
            raise DataError(f"PointCloud2 field {nm!r}: dtype {columns[nm].dtype} has no PointField datatype")
        fields.append(PointField(name=nm, offset=off, datatype=_CODES[base], count=1))
        fmts.append(order + base)
        offsets.append(off)
        off += np.dtype(base).itemsize
    step = max(off, pad_to)
    dtype = np.dtype({"names": names, "formats": fmts, "offsets": offsets, "itemsize": step})
    rec = np.zeros(n, dtype=dtype)
    for nm in names:
        rec[nm] = columns[nm]
    return PC2(header=header, height=1, width=n, fields=fields, is_bigendian=is_bigendian, point_step=step,
               row_step=step * n, data=rec.view(np.uint8).reshape(-1).copy(), is_dense=True)
