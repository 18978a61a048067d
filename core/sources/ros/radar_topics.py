"""How one radar topic is read: its mapping settings, and for a vendor message type the detection array,
the field that feeds each column and the unit of its angles.

Per-topic settings are the ``[radar]`` table overlaid by ``[radar.topic."<topic>"]`` (a bag with radars
of different types): ``array`` (the detection array's path in the message), ``angles`` ("rad" | "deg"),
``fields`` (column -> field name) and ``filter_states``.

Angles: declared by ``angles``, else decided from the values: where the message also has x / y, the unit
in which the azimuth agrees with ``atan2(y, x)``; otherwise degrees when any |azimuth| exceeds pi or any
|elevation| exceeds pi / 2, radians when not (which is what a value range can tell).
"""

from __future__ import annotations

from typing import Any, Callable, Iterable, Iterator, Mapping

import numpy as np

from core.errors import DataError
from core.sources.ros import messages as ros_msgs
from core.sources.ros.columns import ColumnMap
from core.sources.ros.decoding import MSG_INDEX, VendorSpec, radar_columns
from core.sources.ros.rawarray import raw_columns, raw_header
from core.sources.ros.vendor import ArrayLayout, best_layout, extract, layouts

__all__ = ["topic_settings", "vendor_spec", "vendor_specs", "decide_angles", "vendor_layouts", "assemble",
           "drop_notices", "extract_message", "N_SAMPLE_MESSAGES"]

N_SAMPLE_MESSAGES = 50  # messages read to decide an angle unit


def topic_settings(mapping: Mapping[str, Any], topic: str) -> dict[str, Any]:
    """The [radar] settings for one topic: the table's own keys overlaid by [radar.topic."<topic>"]."""
    radar = dict(mapping.get("radar", {}))
    own = dict(dict(radar.get("topic", {})).get(topic, {}))
    out = {k: v for k, v in radar.items() if k in ("array", "angles", "fields", "filter_states")}
    fields = {**dict(out.get("fields", {})), **dict(own.get("fields", {}))}
    out.update({k: v for k, v in own.items() if k != "fields"})
    out["fields"] = fields
    return out


def vendor_layouts(fielddefs: Mapping[str, Any], msgtype: str) -> list[ArrayLayout]:
    return layouts(dict(fielddefs), msgtype)


def decide_angles(cmap: ColumnMap, samples: Iterable[dict[str, np.ndarray]]) -> tuple[str, str]:
    """(unit "rad" | "deg", the reason in words) from sample columns keyed by driver field name."""
    az_f, el_f, x_f, y_f = (cmap.get(c) for c in ("azimuth", "elevation", "x", "y"))
    if az_f is None and el_f is None:
        return "rad", "no angle fields"
    cat: dict[str, list[np.ndarray]] = {}
    for s in samples:
        for k, v in s.items():
            cat.setdefault(k, []).append(v)
    col = {k: np.concatenate(v) for k, v in cat.items()}
    with np.errstate(invalid="ignore"):
        if az_f is not None and x_f is not None and y_f is not None and az_f in col:
            az, ref = col[az_f], np.arctan2(col[y_f], col[x_f])
            ok = np.isfinite(az) & np.isfinite(ref) & (np.hypot(col[x_f], col[y_f]) > 0.1)
            if ok.sum() >= 3:
                def err(a: np.ndarray) -> float:
                    return float(np.median(np.abs(np.angle(np.exp(1j * (a[ok] - ref[ok]))))))
                e_rad, e_deg = err(az), err(np.deg2rad(az))
                unit = "deg" if e_deg < e_rad else "rad"
                return unit, (f"{az_f} agrees with atan2({y_f}, {x_f}) in {'degrees' if unit == 'deg' else 'radians'} "
                              f"(median error {min(e_rad, e_deg):.3g} rad against {max(e_rad, e_deg):.3g})")
        big_az = az_f is not None and az_f in col and bool(np.nanmax(np.abs(col[az_f]), initial=0) > np.pi + 1e-3)
        big_el = el_f is not None and el_f in col and bool(np.nanmax(np.abs(col[el_f]), initial=0) > np.pi / 2 + 1e-3)
    if big_az or big_el:
        return "deg", f"{az_f if big_az else el_f} goes beyond {'pi' if big_az else 'pi / 2'}: degrees"
    return "rad", "angles within +-pi: radians (declare [radar] angles = \"deg\" if they are degrees)"


def vendor_spec(fielddefs: Mapping[str, Any], msgtype: str, settings: Mapping[str, Any], *, topic: str,
                samples: Iterable[tuple[Any, bytes]] = (), reader: Any = None, path: Any = None) -> VendorSpec:
    """The decoding of a vendor topic from the bag's own message definition and the topic's settings.

    A type with no detection array, or whose array has no recognisable position and radial velocity, is a
    DataError naming the topic, the type and its fields. ``samples`` ((connection, serialized message) of the topic, read through ``reader``) decide the
    angle unit unless ``settings`` declares it."""
    if msgtype not in fielddefs:
        raise DataError(f"topic {topic}: the bag carries no definition of its type {msgtype} (ROS 2 sqlite3 bags "
                        "before format 8 store none; re-record, or convert the bag with the driver's messages "
                        "installed)", path=path)
    found = vendor_layouts(fielddefs, msgtype)
    fields = {str(k): str(v) for k, v in dict(settings.get("fields", {})).items()}
    array = settings.get("array")
    lay = best_layout(found, array, fields)
    own = [n for n, _ in dict(fielddefs)[msgtype][1]]
    if lay is None:
        what = (f"has no array {array!r} (arrays: {', '.join(x.name for x in found) or 'none'})" if array else
                "has no array of detections (a sequence of structs with numeric fields, or parallel numeric arrays)")
        raise DataError(f"topic {topic}: type {msgtype} {what}; fields: {', '.join(own)}", path=path)
    cmap = lay.column_map(fields)
    bad = [f for c, f in fields.items() if c != "count" and f not in lay.columns]
    if bad:
        raise DataError(f"topic {topic}: [radar.fields] names {', '.join(bad)}, not fields of {lay.name} "
                        f"(fields: {', '.join(lay.columns)})", path=path)
    lacks = [m for m in cmap.missing() if not m.startswith("an RCS")]
    if lacks:
        raise DataError(f"topic {topic}: type {msgtype}, array {lay.name}: no recognisable {' or '.join(lacks)}; "
                        f"fields: {', '.join(lay.columns)}", path=path)
    count_field = fields.get("count") or lay.count_field
    angles, why = settings.get("angles"), "declared in the mapping"
    if angles is None:
        names = tuple(f for f in (cmap.get(c) for c in ("azimuth", "elevation", "x", "y")) if f is not None)
        cols = []
        for k, (conn, raw) in enumerate(samples):
            if k >= N_SAMPLE_MESSAGES:
                break
            got = raw_columns(raw, fielddefs, msgtype, lay.path, names, cdr=bool(reader.is2),
                              count_field=count_field) if lay.kind == "structs" else None
            if got is None:
                try:
                    got = extract(reader.deserialize(raw, conn.msgtype), lay, names, where=topic,
                                  count_field=count_field)
                except Exception:  # a message that does not decode is skipped (and reported) by the main pass
                    continue
            cols.append(got)
        angles, why = decide_angles(cmap, cols)
    if angles not in ("rad", "deg"):
        raise DataError(f"topic {topic}: [radar] angles must be \"rad\" or \"deg\", got {angles!r}", path=path)
    return VendorSpec(lay, cmap, str(angles), count_field, why)


def vendor_specs(reader: Any, mapping: Mapping[str, Any], conns: Mapping[str, list[Any]],
                 messages: Callable[..., Iterator[tuple[Any, int, bytes]]], *, path: Any = None) -> dict[str, VendorSpec]:
    """The decoding of each radar topic (``conns``: topic -> its connections) of a vendor type, from the bag's
    own definitions; the angle unit from the topic's first messages where the mapping does not declare it."""
    standard = {ros_msgs.POINTCLOUD2, ros_msgs.RADARSCAN, ros_msgs.TFMESSAGE, ros_msgs.ODOMETRY}
    out = {}
    for topic, cs in conns.items():
        msgtype = cs[0].msgtype
        if msgtype in standard:
            continue
        settings = topic_settings(mapping, topic)
        samples: list[tuple[Any, bytes]] = []
        if settings.get("angles") is None:
            for k, (conn, _t, raw) in enumerate(messages(cs, f"topic {topic}")):
                if k >= N_SAMPLE_MESSAGES:
                    break
                samples.append((conn, raw))
        out[topic] = vendor_spec(reader.typestore.fielddefs, msgtype, settings, topic=topic, samples=samples,
                                 reader=reader, path=path)
    return out


def assemble(msgs: list[tuple[int, int, dict[str, np.ndarray]]], msgtype: str, spec: VendorSpec,
             fields: Mapping[str, str], tally: dict[str, int], *, where: str
             ) -> list[tuple[int, int, dict[str, np.ndarray]]]:
    """A vendor topic's extracted messages ``(sensor, stamp ns, columns)`` -> the same with decoded columns:
    the columns of all messages assembled (units, positions, drops) in one vectorised call."""
    if not msgs:
        return []
    counts = np.asarray([len(next(iter(c.values()))) if c else 0 for _, _, c in msgs])
    cat = {k: np.concatenate([c[k] for _, _, c in msgs]) for k in msgs[0][2]}
    cat[MSG_INDEX] = np.repeat(np.arange(len(msgs)), counts)
    out = radar_columns(None, msgtype, where=where, fields=fields, vendor=spec, tally=tally, extracted=cat)
    kept = np.bincount(out.pop(MSG_INDEX).astype(np.int64), minlength=len(msgs))
    ends = np.cumsum(kept)
    return [(si, st, {k: v[a:b] for k, v in out.items()}) for (si, st, _), a, b in zip(msgs, ends - kept, ends)]


def drop_notices(tallies: Mapping[str, Mapping[str, int]]) -> list[str]:
    """One line per radar topic that lost detections: how many of how many, and why."""
    out = []
    for topic, n in tallies.items():
        dropped = n.get("nan", 0) + n.get("range", 0) + n.get("invalid", 0)
        if dropped:
            out.append(f"topic {topic}: dropped {dropped} of {n.get('detections', 0)} detections "
                       f"({n.get('nan', 0)} with NaN / inf, {n.get('range', 0)} out of range, "
                       f"{n.get('invalid', 0)} flagged invalid by the sensor)")
    return out


def extract_message(reader: Any, conn: Any, raw: bytes, spec: VendorSpec, *, where: str
                    ) -> tuple[str, int, dict[str, np.ndarray]]:
    """One serialized vendor message -> (header frame id, header stamp ns or 0, its detection columns): read with
    numpy straight from the bytes where :mod:`core.sources.ros.rawarray` applies, else through rosbags."""
    defs = reader.typestore.fielddefs
    if spec.layout.kind == "structs":
        head = raw_header(raw, defs, conn.msgtype, cdr=bool(reader.is2))
        cols = raw_columns(raw, defs, conn.msgtype, spec.layout.path, spec.names(), cdr=bool(reader.is2),
                           count_field=spec.count_field, cache=spec.cache) if head is not None else None
        if head is not None and cols is not None:
            return head[0].lstrip("/"), head[1], cols
    try:
        msg = reader.deserialize(raw, conn.msgtype)
        cols = extract(msg, spec.layout, spec.names(), where=where, count_field=spec.count_field)
    except DataError:
        raise
    except Exception as e:
        raise DataError(f"{where}: cannot decode ({type(e).__name__}: {e})") from None
    header = getattr(msg, "header", None)
    fid = str(getattr(header, "frame_id", "")).lstrip("/")
    return fid, (ros_msgs.stamp_to_ns(header.stamp) if header is not None else 0), cols
