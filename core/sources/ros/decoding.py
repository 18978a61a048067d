"""Radar and LiDAR messages -> numpy columns in the sensor frame, with the bad points dropped and counted.

Field names are matched by :data:`core.sources.ros.columns.ALIASES`; bounds are
:data:`core.sources.bounds.BOUNDS`. Nothing here reads a bag: the functions take one deserialized message.
"""

from __future__ import annotations

import struct
from dataclasses import dataclass, field
from typing import Any, Callable, Mapping

import numpy as np

from core import geometry
from core.errors import DataError
from core.sources.bounds import BOUNDS
from core.sources.ros import messages as ros_msgs
from core.sources.ros.columns import ALIASES, ColumnMap, resolve
from core.sources.ros.pointcloud import to_columns
from core.sources.ros.vendor import ArrayLayout, extract
from core.types import RadarPoints

__all__ = ["radar_columns", "VendorSpec", "EXTRA", "MSG_INDEX", "lidar_points", "radar_to_world", "header_ns", "in_bounds"]

_LIDAR_INTENSITY = ("intensity", "i", "reflectivity")
_LIDAR_RING = ("ring", "channel", "laser_id", "line")


def _pick(cols: Mapping[str, np.ndarray], canon: str, override: Mapping[str, str]) -> np.ndarray | None:
    if canon in override:
        return cols.get(override[canon])
    name = resolve(list(cols), override).get(canon)
    return None if name is None else cols[name]


def in_bounds(name: str, v: np.ndarray) -> np.ndarray:
    lo, hi = BOUNDS[name]
    ok = (v >= lo) & (v <= hi)
    return np.asarray(ok.all(axis=1)) if v.ndim == 2 else ok


@dataclass(frozen=True)
class VendorSpec:
    """How one vendor topic is decoded: the detection array, which field feeds which column, the angle unit."""

    layout: ArrayLayout
    columns: ColumnMap
    angles: str = "rad"  # "rad" | "deg": the unit of the azimuth / elevation fields
    count_field: str | None = None
    angles_why: str = ""  # how the unit was decided, for the proposal
    cache: dict = field(default_factory=dict, compare=False, repr=False)  # rawarray's layouts of this topic

    def names(self) -> tuple[str, ...]:
        return tuple(dict.fromkeys([f for c, f in self.columns.fed.items() if c != "count"]
                                   + list(self.columns.extras)))


def radar_columns(msg: Any, msgtype: str, *, where: str, fields: Mapping[str, str] | None = None,
                  filter_states: bool = True, report: Callable[[str], None] | None = None,
                  vendor: VendorSpec | None = None, tally: dict[str, int] | None = None,
                  extracted: dict[str, np.ndarray] | None = None) -> dict[str, np.ndarray]:
    """One radar message -> sensor-frame columns xyz (N,3) f64, doppler, rcs, azimuth, elevation and, when the
    driver provides it, doppler_comp (key ``comp``); a vendor message's other numeric fields as
    ``extra.<field>``.

    Points with NaN / inf or values outside :data:`core.sources.bounds.BOUNDS` are dropped; ``report`` is called
    with a sentence saying how many, unless every dropped point is a NaN placeholder of a PointCloud2 with
    ``is_dense = false`` (see the module docstring). ``tally`` counts every message's detections and drops
    (keys ``detections``, ``nan``, ``range``, ``invalid``); a vendor message's drops go only there.
    ``extracted``: a vendor topic's columns already taken from its messages (:func:`extract`, many messages
    concatenated, with a :data:`MSG_INDEX` column that is returned filtered like the rest), so the
    columns of a whole topic are assembled in one vectorised call."""
    with np.errstate(invalid="ignore", over="ignore"):  # NaN / inf / huge inputs: those points are dropped
        return _radar_columns(msg, msgtype, where=where, fields=fields, filter_states=filter_states, report=report,
                              vendor=vendor, tally=tally, extracted=extracted)


Cols = dict  # canonical column ("x", "range", "doppler", "doppler_comp", "invalid", ...) -> (N,) f64


def _scan_columns(msg: Any) -> tuple[int, Cols, Cols]:
    rs = msg.returns
    n = len(rs)
    a = np.array([[r.range, r.azimuth, r.elevation, r.doppler_velocity, r.amplitude] for r in rs],
                 dtype=np.float64).reshape(n, 5)
    return n, dict(zip(("range", "azimuth", "elevation", "doppler", "rcs"), a.T)), {}


def _vendor_columns(msg: Any, vendor: VendorSpec, where: str, extracted: Cols | None) -> tuple[int, Cols, Cols]:
    cols = extracted if extracted is not None else \
        extract(msg, vendor.layout, vendor.names(), where=where, count_field=vendor.count_field)
    n = len(next(iter(cols.values()))) if cols else 0
    got = {c: cols[f] for c, f in vendor.columns.fed.items() if f in cols}
    if vendor.angles == "deg":
        got.update({c: np.deg2rad(got[c]) for c in ("azimuth", "elevation") if c in got})
    if vendor.columns.proxy:  # a proxy (intensity, SNR) is RCS only where the mapping says so
        got.pop("rcs", None)
    if "rcs" not in got:
        raise DataError(f"{where}: no RCS field (tried {', '.join(ALIASES['rcs'])}; fields: "
                        f"{', '.join(vendor.layout.columns)}); name one in the mapping's [radar.fields] rcs = \"...\"")
    extras = {f: cols[f] for f in vendor.columns.extras}
    if MSG_INDEX in cols:
        extras[MSG_INDEX] = cols[MSG_INDEX]
    return n, got, extras


def _cloud_columns(msg: Any, fields: dict[str, str], filter_states: bool, where: str) -> tuple[int, Cols, Cols]:
    cols = to_columns(msg, where=where)
    n = int(msg.width) * int(msg.height)
    nusc = {"vx", "vy", "vx_comp", "vy_comp"} <= set(cols) and _pick(cols, "doppler", fields) is None
    if nusc and filter_states and {"invalid_state", "dyn_prop", "ambig_state"} <= set(cols):
        keep = (cols["invalid_state"] == 0) & (cols["dyn_prop"] >= 0) & (cols["dyn_prop"] <= 6) \
            & (cols["ambig_state"] == 3)
        cols = {k: v[keep] for k, v in cols.items()}
        n = int(keep.sum())
    f64 = {k: np.asarray(v, dtype=np.float64) for k, v in cols.items() if v.ndim == 1}
    cmap = resolve(list(f64), fields)
    got = {c: f64[cmap.fed[c]] for c in ("x", "y", "z", "range", "azimuth", "elevation", "doppler", "doppler_comp",
                                         "rcs") if c in cmap.fed}
    if cmap.proxy and "rcs" not in fields:
        got.pop("rcs", None)
    extras: Cols = {}
    if nusc:
        r2 = np.hypot(f64["x"], f64["y"])
        s = np.where(r2 > 0, r2, 1.0)
        ux, uy = np.where(r2 > 0, f64["x"] / s, 1.0), np.where(r2 > 0, f64["y"] / s, 0.0)
        got["doppler"] = f64["vx"] * ux + f64["vy"] * uy
        got["doppler_comp"] = f64["vx_comp"] * ux + f64["vy_comp"] * uy
    else:  # the driver's other fields, kept per detection
        extras = {f: f64[f] for f in cmap.extras if f in f64}
    if "doppler" not in got:
        raise DataError(f"{where}: no doppler field (tried {', '.join(ALIASES['doppler'])}; fields: "
                        f"{', '.join(cols)})")
    if "rcs" not in got:
        raise DataError(f"{where}: no RCS field (tried {', '.join(ALIASES['rcs'])}; fields: {', '.join(cols)}); "
                        "name one in the mapping's [radar.fields] rcs = \"...\"")
    return n, got, extras


def _radar_columns(msg: Any, msgtype: str, *, where: str, fields: Mapping[str, str] | None,
                   filter_states: bool, report: Callable[[str], None] | None, vendor: VendorSpec | None,
                   tally: dict[str, int] | None, extracted: dict[str, np.ndarray] | None) -> dict[str, np.ndarray]:
    if msgtype == ros_msgs.RADARSCAN:
        n, got, extras = _scan_columns(msg)
    elif vendor is not None:
        n, got, extras = _vendor_columns(msg, vendor, where, extracted)
    elif msgtype == ros_msgs.POINTCLOUD2:
        n, got, extras = _cloud_columns(msg, dict(fields or {}), filter_states, where)
    else:
        raise DataError(f"{where}: radar topic has type {msgtype}, expected PointCloud2, radar_msgs/RadarScan or "
                        "a message with an array of detections")
    x, y, z, rng, az, el = (got.get(c) for c in ("x", "y", "z", "range", "azimuth", "elevation"))
    if x is not None and y is not None:
        xyz = np.stack([x, y, np.zeros(n) if z is None else z], 1)
    elif rng is not None and az is not None:
        e = np.zeros(n) if el is None else el
        xyz = np.stack([rng * np.cos(e) * np.cos(az), rng * np.cos(e) * np.sin(az), rng * np.sin(e)], 1)
    else:
        raise DataError(f"{where}: radar points need x, y[, z] or range + azimuth fields")
    dop = got.get("doppler")
    if dop is None:  # a vendor's vrel_long / vrel_lat on the line of sight
        vl, vt = got.get("vrel_long"), got.get("vrel_lat")
        if vl is None or vt is None:
            raise DataError(f"{where}: no radial velocity field (fields: "
                            f"{', '.join(vendor.layout.columns) if vendor else ', '.join(got)})")
        r3 = np.linalg.norm(xyz, axis=1)
        dop = (vl * xyz[:, 0] + vt * xyz[:, 1]) / np.where(r3 > 0, r3, 1.0)
    out = {"xyz": xyz, "doppler": dop, "rcs": got["rcs"],
           "azimuth": np.arctan2(xyz[:, 1], xyz[:, 0]) if az is None else az,
           "elevation": np.arctan2(xyz[:, 2], np.hypot(xyz[:, 0], xyz[:, 1])) if el is None else el}
    comp = got.get("doppler_comp")
    if comp is not None:
        out["comp"] = comp
    return _drop_bad(out, n, got.get("invalid"), extras, msg=msg, msgtype=msgtype, where=where,
                     report=None if vendor is not None else report, tally=tally)


def _drop_bad(out: dict[str, np.ndarray], n: int, invalid: np.ndarray | None, extras: Cols, *, msg: Any, msgtype: str,
              where: str, report: Callable[[str], None] | None, tally: dict[str, int] | None) -> dict[str, np.ndarray]:
    """Drop detections with NaN / inf, values beyond BOUNDS or the sensor's invalid flag; count or report them."""
    finite = np.ones(n, bool)
    for v in out.values():
        finite &= np.isfinite(v).all(axis=1) if v.ndim == 2 else np.isfinite(v)
    ok = finite & in_bounds("x", out["xyz"]) & in_bounds("rcs", out["rcs"]) & in_bounds("vx", out["doppler"])
    if "comp" in out:
        ok &= in_bounds("vx_comp", out["comp"])
    flagged = np.zeros(n, bool) if invalid is None else (invalid != 0) & ok
    out.update({(k if k == MSG_INDEX else EXTRA + k): v for k, v in extras.items()})
    if tally is not None:
        tally["detections"] = tally.get("detections", 0) + n
        tally["nan"] = tally.get("nan", 0) + int((~finite).sum())
        tally["range"] = tally.get("range", 0) + int((finite & ~ok).sum())
        tally["invalid"] = tally.get("invalid", 0) + int(flagged.sum())
    ok &= ~flagged
    if not ok.all():
        out = {k: v[ok] for k, v in out.items()}
        placeholders = msgtype == ros_msgs.POINTCLOUD2 and not bool(msg.is_dense)
        n_range = int((finite & ~ok & ~flagged).sum())
        n_nan = int((~finite).sum())
        if report is not None and (n_range or (n_nan and not placeholders)):
            report(f"{where}: dropped {n_nan} point(s) with NaN / inf and {n_range} with values out of range "
                   f"of {n}")
    return out


EXTRA = "extra."
"""Prefix of a vendor field kept per detection in :func:`radar_columns`' output (``extra.SNR``)."""
MSG_INDEX = "_message"
"""Column of :func:`radar_columns`' ``extracted`` input: each detection's message number."""




def header_ns(raw: bytes | memoryview, cdr: bool) -> int:
    """Header stamp of a serialized message whose first field is std_msgs/Header: ROS 1 (seq, sec, nsec) and
    CDR (4-byte encapsulation, sec, nanosec) both have sec, nanosec at byte 4."""
    big = cdr and raw[1] == 0
    sec, nsec = struct.unpack_from(">iI" if big else "<iI", raw, 4)
    return sec * 1_000_000_000 + nsec


# ---------------------------------------------------------------------------------------------------


def lidar_points(msg: Any, *, where: str, report: Callable[[str], None]
                 ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """One LiDAR PointCloud2 -> (x, y, z) f64, intensity f64 and ring i16, all (N,), in the LiDAR frame.

    Rings outside 0..32767 become -1 (unknown). Points with NaN / inf or values outside BOUNDS are dropped;
    ``report`` gets a sentence saying how many, unless they are the NaN placeholders of a cloud that says
    ``is_dense = false``. A message that is no cloud with x, y, z fields of count 1 is a DataError."""
    if getattr(msg, "fields", None) is None:
        raise DataError(f"{where}: not a PointCloud2")
    cols = to_columns(msg, where=where)
    if not {"x", "y", "z"} <= set(cols) or any(cols[k].ndim != 1 for k in "xyz"):
        raise DataError(f"{where}: LiDAR cloud needs x, y, z fields of count 1 (has {', '.join(cols)})")
    with np.errstate(invalid="ignore"):  # signalling NaNs in the message: dropped below
        x, y, z = (cols[k].astype(np.float64) for k in "xyz")
        n = len(x)
        inten = next((cols[k] for k in _LIDAR_INTENSITY if k in cols and cols[k].ndim == 1), np.zeros(n))
        inten = inten.astype(np.float64)
    ring = next((cols[k] for k in _LIDAR_RING if k in cols and cols[k].ndim == 1), np.full(n, -1))
    ring = np.where((ring >= 0) & (ring <= 32767), ring, -1).astype(np.int16)  # NaN / out of range: unknown
    finite = np.isfinite(x) & np.isfinite(y) & np.isfinite(z) & np.isfinite(inten)
    ok = finite & in_bounds("x", x) & in_bounds("y", y) & in_bounds("z", z) & in_bounds("intensity", inten)
    if not ok.all():
        n_range, n_nan = int((finite & ~ok).sum()), int((~finite).sum())
        if n_range or (n_nan and bool(msg.is_dense)):
            report(f"{where}: dropped {n_nan} point(s) with NaN / inf and {n_range} with values out of range of {n}")
        x, y, z, inten, ring = x[ok], y[ok], z[ok], inten[ok], ring[ok]
    return x, y, z, inten, ring


def radar_to_world(parts: list[tuple[int, int, dict[str, np.ndarray]]], rig_from_sensor: np.ndarray,
                   pose_at: Callable[[np.ndarray], np.ndarray]) -> RadarPoints:
    """Decoded radar messages ``(sensor, stamp ns, columns)`` -> one RadarPoints in the world frame, time order.

    ``rig_from_sensor`` (S,4,4) per sensor; ``pose_at(t (K,))`` -> world_from_rig (K,4,4). Messages without a
    compensated doppler get doppler + the sensor's own velocity (central difference of the poses, 1 ms)
    along the line of sight. Vendor fields (``extra.<name>`` columns) become ``RadarPoints.extras``, NaN
    for the detections of messages that lack one and where the driver sent NaN / inf (an extra is not a
    reason to drop a detection)."""
    if not parts:
        return RadarPoints.empty()
    counts = np.asarray([len(c["doppler"]) for _, _, c in parts])
    msg_t = np.asarray([t for _, t, _ in parts], np.float64) / 1e9
    msg_s = np.asarray([s for s, _, _ in parts])
    rig = rig_from_sensor[msg_s]
    W = pose_at(msg_t) @ rig  # world_from_sensor per message
    dt = 1e-3
    v = ((pose_at(msg_t + dt) @ rig)[:, :3, 3] - (pose_at(msg_t - dt) @ rig)[:, :3, 3]) / (2 * dt)
    rep = np.repeat(np.arange(len(parts)), counts)
    xyz_s = np.concatenate([c["xyz"] for _, _, c in parts])
    xyz_w = geometry.apply(W[rep], xyz_s)
    dop = np.concatenate([c["doppler"] for _, _, c in parts])
    rng = np.linalg.norm(xyz_s, axis=1)
    u_s = xyz_s / np.where(rng > 0, rng, 1.0)[:, None]
    u_w = np.einsum("nij,nj->ni", W[rep, :3, :3], u_s)
    comp_est = dop + np.einsum("ni,ni->n", u_w, v[rep])
    comp = np.concatenate([c["comp"] if "comp" in c else comp_est[a:b] for (_, _, c), a, b in
                           zip(parts, np.r_[0, np.cumsum(counts)[:-1]], np.cumsum(counts))])
    pts = RadarPoints(xyz=xyz_w, doppler=dop, doppler_comp=comp,
                      rcs=np.concatenate([c["rcs"] for _, _, c in parts]),
                      azimuth=np.concatenate([c["azimuth"] for _, _, c in parts]),
                      elevation=np.concatenate([c["elevation"] for _, _, c in parts]),
                      t=msg_t[rep], sensor=msg_s[rep], extras=_extras(parts, counts))
    order = np.argsort(pts.t, kind="stable")
    return pts.select(order)


def _extras(parts: list[tuple[int, int, dict[str, np.ndarray]]], counts: np.ndarray) -> dict[str, np.ndarray] | None:
    names = list(dict.fromkeys(k for _, _, c in parts for k in c if k.startswith(EXTRA)))
    if not names:
        return None
    out = {}
    for k in names:
        v = np.concatenate([c[k] if k in c else np.full(n, np.nan) for (_, _, c), n in zip(parts, counts)])
        with np.errstate(over="ignore", invalid="ignore"):
            v = v.astype(np.float32)  # beyond float32 -> inf
        out[k[len(EXTRA):]] = np.where(np.isfinite(v), v, np.float32(np.nan))  # unknown: NaN, never inf
    return out
