"""Vendor-style radar recordings written from ``.msg`` text with rosbags' typestore: a person walking in front
of a static sensor, as the drivers of four radars publish it. For tests, the ingest benchmark and trying
the import as a new user would (no real recording can be downloaded here).

The scene (sensor frame: x ahead, y left, z up): a person walking across at x = 10 m between y = -4 and
+4 m at 1.3 m/s with limbs (micro-doppler, RCS -15..0 dBsm), static structure (a wall 25 m ahead, poles,
a parked car: RCS 5..60 dBsm), and noise-floor false alarms (RCS -40..-20 dBsm); about 20 detections a
message. A share of the detections carries NaN or inf in a position or velocity field (the drops an
importer must count). No /tf, no odometry, no LiDAR, an empty ``header.frame_id`` unless the driver
sets one.

Vendors (``VENDORS``), each with the field names of its public driver:

* ``ars430``: ``ars430_ros_publisher/RadarPacket`` with ``RadarDetection[] Detections`` (posX posY posZ
  VrelRad AzAng ElAng RCS RangeVar VrelRadVar AzAngVar ElAngVar SNR; radians), ~58 Hz;
* ``ars408``: ``ars408_msgs/ClusterList`` with ``Cluster[] clusters``, each a nested ``ClusterGeneral``
  (dist_long dist_lat vrel_long vrel_lat dyn_prop rcs) and ``ClusterQuality``; 2-D, ~14 Hz;
* ``ars548``: ``ars548_messages/DetectionList`` with a fixed ``Detection[800] list_detections`` of which
  ``list_numofdetections`` are valid (f_range f_azimuthangle f_elevationangle f_rangerate s_rcs and their
  std, u_invalidflags: a few set), polar only, angles in **degrees** here, ~20 Hz;
* ``ti_mmwave``: ``sensor_msgs/PointCloud2`` with x y z intensity velocity (intensity is an SNR in dB, no
  RCS field), frame ``ti_mmwave_0``, ~10 Hz.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from core.sources.ros import messages as ros_msgs
from core.sources.ros.pointcloud import from_columns

__all__ = ["VENDORS", "SampleStats", "write_vendor_bag", "write_vendor_bags", "MSG_TEXT", "DEFAULT_RATE_HZ", "TOPICS"]

VENDORS = ("ars430", "ars408", "ars548", "ti_mmwave")
DEFAULT_RATE_HZ = {"ars430": 58.0, "ars408": 14.0, "ars548": 20.0, "ti_mmwave": 10.0}
TOPICS = {"ars430": "/unfiltered_radar_packet_1", "ars408": "/ars408/clusters", "ars548": "/ars548/detections",
          "ti_mmwave": "/ti_mmwave/radar_scan_pcl_0"}
TYPES = {"ars430": "ars430_ros_publisher/msg/RadarPacket", "ars408": "ars408_msgs/msg/ClusterList",
         "ars548": "ars548_messages/msg/DetectionList", "ti_mmwave": ros_msgs.POINTCLOUD2}
ARS548_SLOTS = 800

MSG_TEXT: dict[str, str] = {
    "ars430_ros_publisher/msg/RadarDetection": "\n".join(
        f"float32 {n}" for n in ("posX", "posY", "posZ", "VrelRad", "AzAng", "ElAng", "RCS", "RangeVar",
                                 "VrelRadVar", "AzAngVar", "ElAngVar", "SNR")) + "\n",
    "ars430_ros_publisher/msg/RadarPacket": "std_msgs/Header header\nuint8 EventID\nuint32 TimeStamp\n"
        "uint32 MeasurementCounter\nfloat32 Vambig\nfloat32 CenterFrequency\nRadarDetection[] Detections\n",
    "ars408_msgs/msg/ClusterGeneral": "float32 dist_long\nfloat32 dist_lat\nfloat32 vrel_long\nfloat32 vrel_lat\n"
        "uint8 dyn_prop\nfloat32 rcs\n",
    "ars408_msgs/msg/ClusterQuality": "float32 dist_long_rms\nfloat32 dist_lat_rms\nfloat32 vrel_long_rms\n"
        "float32 vrel_lat_rms\nuint8 pdh0\nuint8 ambig_state\nuint8 invalid_state\n",
    "ars408_msgs/msg/Cluster": "uint8 id\nClusterGeneral general\nClusterQuality quality\n",
    "ars408_msgs/msg/ClusterList": "std_msgs/Header header\nuint16 cycle_counter\nCluster[] clusters\n",
    "ars548_messages/msg/Detection": "float32 f_azimuthangle\nfloat32 f_azimuthanglestd\nuint8 u_invalidflags\n"
        "float32 f_elevationangle\nfloat32 f_elevationanglestd\nfloat32 f_range\nfloat32 f_rangestd\n"
        "float32 f_rangerate\nfloat32 f_rangeratestd\nint8 s_rcs\nuint16 u_measurementid\n"
        "uint8 u_positivepredictivevalue\nuint8 u_classification\nuint8 u_multitargetprobability\n"
        "uint16 u_objectid\nuint8 u_ambiguityflag\nuint16 u_sortindex\n",
    "ars548_messages/msg/DetectionList": "std_msgs/Header header\nuint64 crc\nuint32 length\nuint32 sqc\n"
        "uint32 dataid\nuint32 timestamp_nanoseconds\nuint32 timestamp_seconds\nuint8 timestamp_syncstatus\n"
        "uint32 eventdataqualifier\nuint8 extendedqualifier\nuint16 origin_invalidflags\nfloat32 origin_xpos\n"
        "float32 origin_xposstd\nfloat32 origin_ypos\nfloat32 origin_yposstd\nfloat32 origin_zpos\n"
        "float32 origin_zposstd\nfloat32 origin_roll\nfloat32 origin_rollstd\nfloat32 origin_pitch\n"
        "float32 origin_pitchstd\nfloat32 origin_yaw\nfloat32 origin_yawstd\nuint8 list_invalidflags\n"
        f"Detection[{ARS548_SLOTS}] list_detections\nfloat32 list_radveldomain_min\n"
        "float32 list_radveldomain_max\nuint32 list_numofdetections\nfloat32 aln_azimuthcorrection\n"
        "float32 aln_elevationcorrection\nuint8 aln_status\n",
}
_ORDER = ("ars430_ros_publisher/msg/RadarDetection", "ars430_ros_publisher/msg/RadarPacket",
          "ars408_msgs/msg/ClusterGeneral", "ars408_msgs/msg/ClusterQuality", "ars408_msgs/msg/Cluster",
          "ars408_msgs/msg/ClusterList", "ars548_messages/msg/Detection", "ars548_messages/msg/DetectionList")


@dataclass(frozen=True)
class SampleStats:
    """What was written: messages, detections (valid entries), how many of them are finite in every field
    the importer reads, and how many the sensor flagged invalid (ARS548)."""

    topic: str
    msgtype: str
    messages: int
    detections: int
    finite: int
    flagged: int
    bytes: int  # serialized radar message bytes

    @property
    def usable(self) -> int:
        """Detections an importer must keep: finite and not flagged invalid."""
        return self.finite - self.flagged


def _typestore(ros1: bool) -> Any:
    from rosbags.typesys import Stores, get_types_from_msg, get_typestore

    ts = get_typestore(Stores.ROS1_NOETIC if ros1 else Stores.ROS2_HUMBLE)
    add: dict = {}
    for name in _ORDER:
        add.update(get_types_from_msg(MSG_TEXT[name], name))
    ts.register(add)
    return ts


def _scene(rng: np.random.Generator, t: float, _unused: float, nan_share: float) -> dict[str, np.ndarray]:
    """One sweep's detections in the sensor frame: x y z (m), vr (m/s), rcs (dBsm), snr (dB)."""
    period = 2 * 8.0 / 1.3
    ph = (t % period) / period
    py = -4.0 + 8.0 * (2 * ph if ph < 0.5 else 2 - 2 * ph)
    vy = 1.3 if ph < 0.5 else -1.3
    k = int(rng.integers(3, 7))  # person: torso and limbs
    px = 10.0 + rng.normal(0, 0.15, k)
    pyy = py + rng.normal(0, 0.2, k)
    pz = rng.uniform(0.2, 1.6, k)
    r = np.hypot(px, pyy)
    vr_p = (vy * pyy) / r + rng.normal(0, 0.6, k)  # micro-doppler of the limbs
    rcs_p = rng.uniform(-15, 0, k)
    statics = np.array([[25.0, -8.0, 1.0, 35.0], [25.0, -3.0, 1.0, 40.0], [25.0, 2.0, 1.0, 38.0],
                        [25.0, 7.0, 1.0, 42.0], [6.0, -6.0, 1.5, 12.0], [14.0, 9.0, 2.0, 15.0],
                        [18.0, -5.0, 0.6, 55.0], [19.5, -5.2, 0.5, 48.0], [40.0, 0.5, 3.0, 60.0],
                        [9.0, 5.0, 0.3, 5.0], [30.0, 12.0, 1.0, 20.0], [12.0, -2.0, 0.1, 8.0]])
    seen = rng.random(len(statics)) < 0.8
    s = statics[seen]
    sx, sy, sz = (s[:, j] + rng.normal(0, 0.1, len(s)) for j in range(3))
    rcs_s = s[:, 3] + rng.normal(0, 2.0, len(s))
    vr_s = rng.normal(0, 0.05, len(s))
    m = int(rng.poisson(6))  # noise-floor false alarms
    fr, fa = rng.uniform(2, 60, m), rng.uniform(-1.0, 1.0, m)
    fx, fy, fz = fr * np.cos(fa), fr * np.sin(fa), rng.uniform(-0.5, 2.0, m)
    vr_f = rng.uniform(-5, 5, m)
    rcs_f = rng.uniform(-40, -20, m)
    out = {"x": np.r_[px, sx, fx], "y": np.r_[pyy, sy, fy], "z": np.r_[pz, sz, fz], "vr": np.r_[vr_p, vr_s, vr_f],
           "rcs": np.clip(np.r_[rcs_p, rcs_s, rcs_f], -40, 60)}
    n = len(out["x"])
    out["snr"] = np.clip(out["rcs"] + 30 - 20 * np.log10(np.maximum(np.hypot(out["x"], out["y"]), 1) / 10), 3, 60)
    bad = rng.random(n) < nan_share
    which = rng.integers(0, 3, n)
    for j, col in enumerate(("x", "vr", "rcs")):
        sel = bad & (which == j)
        out[col] = np.where(sel, rng.choice([np.nan, np.inf, -np.inf], n), out[col])
    return out


def _polar(d: dict[str, np.ndarray]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    with np.errstate(invalid="ignore"):
        r = np.sqrt(d["x"] ** 2 + d["y"] ** 2 + d["z"] ** 2)
        az = np.arctan2(d["y"], d["x"])
        el = np.arcsin(np.clip(d["z"] / np.where(r > 0, r, 1), -1, 1))
    return r, az, el


def write_vendor_bag(path: str | Path, vendor: str = "ars430", storage: str = "ros1", *, duration_s: float = 5.0,
                     rate_hz: float | None = None, seed: int = 0, nan_share: float = 0.03,
                     frame_id: str | None = None) -> SampleStats:
    """Write ``duration_s`` of one vendor's radar topic (see the module docstring) as a ROS 1 ``.bag``
    (``storage="ros1"``) or a ROS 2 bag folder (``"mcap"`` / ``"sqlite3"``); the path must not exist."""
    return write_vendor_bags(path, (vendor,), storage, duration_s=duration_s, rate_hz=rate_hz, seed=seed,
                             nan_share=nan_share, frame_id=frame_id)[0]


def write_vendor_bags(path: str | Path, vendors: tuple[str, ...], storage: str = "ros1", *, duration_s: float = 5.0,
                      rate_hz: float | None = None, seed: int = 0, nan_share: float = 0.03,
                      frame_id: str | None = None) -> list[SampleStats]:
    """Several vendors' topics in one bag (each at its own rate, the same scene), one SampleStats each."""
    for v in vendors:
        if v not in VENDORS:
            raise ValueError(f"vendor must be one of {VENDORS}, got {v!r}")
    ros1 = storage == "ros1"
    ts = _typestore(ros1)
    rng = np.random.default_rng(seed)
    ser = ts.serialize_ros1 if ros1 else ts.serialize_cdr
    if ros1:
        from rosbags.rosbag1 import Writer as W1

        writer: Any = W1(Path(path))
    else:
        from rosbags.rosbag2 import StoragePlugin
        from rosbags.rosbag2 import Writer as W2

        writer = W2(Path(path), version=9, storage_plugin={"mcap": StoragePlugin.MCAP,
                                                           "sqlite3": StoragePlugin.SQLITE3}[storage])
    t0_ns = 1_700_000_000 * 10**9
    out = []
    with writer:
        plan = []
        for v in vendors:
            conn = writer.add_connection(TOPICS[v], TYPES[v], typestore=ts)
            rate = rate_hz or DEFAULT_RATE_HZ[v]
            plan += [(k / rate, v, conn, k) for k in range(int(duration_s * rate))]
        tally = {v: [0, 0, 0, 0, 0] for v in vendors}  # messages, detections, finite, flagged, bytes
        for t, v, conn, k in sorted(plan, key=lambda p: p[0]):
            ns = t0_ns + int(round(t * 1e9))
            d = _scene(rng, t, 0.0, nan_share)
            ok = np.isfinite(d["x"]) & np.isfinite(d["vr"])
            if v != "ti_mmwave":  # TI has no RCS field (its intensity, an SNR, stays finite)
                ok &= np.isfinite(d["rcs"])
            fid = ("ti_mmwave_0" if v == "ti_mmwave" else "") if frame_id is None else frame_id
            msg, flag = _message(ts, v, ros_msgs.header(ts, ns, fid, ros1), d, k, rng)
            raw = ser(msg, TYPES[v])
            writer.write(conn, ns, raw)
            c = tally[v]
            c[0] += 1
            c[1] += len(d["x"])
            c[2] += int(ok.sum())
            c[3] += int((flag & ok).sum())
            c[4] += len(raw)
        for v in vendors:
            out.append(SampleStats(TOPICS[v], TYPES[v], *tally[v]))
    return out


def _message(ts: Any, vendor: str, hdr: Any, d: dict[str, np.ndarray], k: int, rng: np.random.Generator
             ) -> tuple[Any, np.ndarray]:
    n = len(d["x"])
    no_flag = np.zeros(n, bool)
    T = ts.types
    if vendor == "ars430":
        r, az, el = _polar(d)
        D = T["ars430_ros_publisher/msg/RadarDetection"]
        rows = np.stack([d["x"], d["y"], d["z"], d["vr"], az, el, d["rcs"], np.full(n, 0.01), np.full(n, 0.02),
                         np.full(n, 1e-4), np.full(n, 4e-4), d["snr"]], 1).astype(np.float32)
        det = [D(*map(float, row)) for row in rows]
        return T["ars430_ros_publisher/msg/RadarPacket"](header=hdr, EventID=1, TimeStamp=k * 17, MeasurementCounter=k,
                                                          Vambig=40.0, CenterFrequency=76.5e9, Detections=det), no_flag
    if vendor == "ars408":
        G, Q, C = (T[f"ars408_msgs/msg/{n_}"] for n_ in ("ClusterGeneral", "ClusterQuality", "Cluster"))
        r = np.hypot(d["x"], d["y"])
        with np.errstate(invalid="ignore"):
            ux, uy = d["x"] / np.where(r > 0, r, 1), d["y"] / np.where(r > 0, r, 1)
        vl, vt = d["vr"] * ux, d["vr"] * uy  # relative velocity along the line of sight
        cl = [C(id=i % 256, general=G(dist_long=float(d["x"][i]), dist_lat=float(d["y"][i]), vrel_long=float(vl[i]),
                                      vrel_lat=float(vt[i]), dyn_prop=1 if abs(d["vr"][i]) > 0.3 else 0,
                                      rcs=float(d["rcs"][i])),
                quality=Q(dist_long_rms=0.1, dist_lat_rms=0.2, vrel_long_rms=0.1, vrel_lat_rms=0.2, pdh0=1,
                          ambig_state=3, invalid_state=0)) for i in range(n)]
        return T["ars408_msgs/msg/ClusterList"](header=hdr, cycle_counter=k % 65536, clusters=cl), no_flag
    if vendor == "ars548":
        r, az, el = _polar(d)
        r = np.where(np.isfinite(d["x"]), r, d["x"])  # the bad position field is the range here
        flag = rng.random(n) < 0.05
        D = T["ars548_messages/msg/Detection"]
        zero = D(f_azimuthangle=0.0, f_azimuthanglestd=0.0, u_invalidflags=0, f_elevationangle=0.0,
                 f_elevationanglestd=0.0, f_range=0.0, f_rangestd=0.0, f_rangerate=0.0, f_rangeratestd=0.0, s_rcs=0,
                 u_measurementid=0, u_positivepredictivevalue=0, u_classification=0, u_multitargetprobability=0,
                 u_objectid=0, u_ambiguityflag=0, u_sortindex=0)
        rcs = d["rcs"]
        det = [D(f_azimuthangle=float(np.rad2deg(az[i])), f_azimuthanglestd=0.1, u_invalidflags=int(flag[i]),
                 f_elevationangle=float(np.rad2deg(el[i])), f_elevationanglestd=0.3, f_range=float(r[i]),
                 f_rangestd=0.05, f_rangerate=float(d["vr"][i]), f_rangeratestd=0.03,
                 s_rcs=int(np.clip(np.round(rcs[i]), -128, 127)) if np.isfinite(rcs[i]) else 0,
                 u_measurementid=i, u_positivepredictivevalue=90, u_classification=0, u_multitargetprobability=0,
                 u_objectid=0, u_ambiguityflag=100, u_sortindex=i) for i in range(n)]
        # an int8 RCS cannot be NaN: the RCS-bad detections of this vendor carry a NaN range rate instead
        for i in np.flatnonzero(~np.isfinite(rcs)):
            det[i].f_rangerate = float("nan")
        det += [zero] * (ARS548_SLOTS - n)
        f = 0.0
        msg = T["ars548_messages/msg/DetectionList"](
            header=hdr, crc=0, length=0, sqc=k % 256, dataid=0, timestamp_nanoseconds=hdr.stamp.nanosec,
            timestamp_seconds=hdr.stamp.sec, timestamp_syncstatus=1, eventdataqualifier=0, extendedqualifier=0,
            origin_invalidflags=0, origin_xpos=f, origin_xposstd=f, origin_ypos=f, origin_yposstd=f, origin_zpos=f,
            origin_zposstd=f, origin_roll=f, origin_rollstd=f, origin_pitch=f, origin_pitchstd=f, origin_yaw=f,
            origin_yawstd=f, list_invalidflags=0, list_detections=det, list_radveldomain_min=-50.0,
            list_radveldomain_max=50.0, list_numofdetections=n, aln_azimuthcorrection=0.0,
            aln_elevationcorrection=0.0, aln_status=1)
        return msg, flag
    cols = {"x": d["x"].astype(np.float32), "y": d["y"].astype(np.float32), "z": d["z"].astype(np.float32),
            "intensity": d["snr"].astype(np.float32), "velocity": d["vr"].astype(np.float32)}
    cloud = from_columns(ts, hdr, cols)
    cloud.is_dense = False
    return cloud, no_flag
