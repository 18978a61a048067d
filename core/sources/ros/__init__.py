"""ROS bags (ROS 1 ``.bag``, ROS 2 sqlite3 / mcap) as a :class:`core.types.Sequence`, via rosbags' AnyReader.

``load(path, mapping=None)``; ``mapping`` is a dict, a TOML file, or None to detect one (see
:func:`core.sources.ros.mapping.detect_mapping`, and ``radarviz inspect-bag BAG`` which prints the proposal). Mapping schema::

    [radar]
    topics = ["/radar/front/points", "/radar/rear/points"]  # PointCloud2 or radar_msgs/RadarScan, one sensor each
    filter_states = true            # nuScenes 18-field layout only: the devkit's state filters
    array = "Detections"            # vendor message types: the detection array (detected when absent)
    angles = "rad"                  # vendor message types: "rad" | "deg" (decided from the values when absent)
    [radar.fields]                  # optional: our column -> the driver's field name, beside the built-in aliases
    rcs = "snr"                     # also count (valid entries of a fixed array), invalid, vrel_long / vrel_lat
    [radar.topic."/radar/rear/points"]  # optional: array / angles / fields / filter_states of one topic
    array = "clusters"
    [lidar]
    topic = "/lidar/points"         # optional; frames are LiDAR times, else [frames] rate_hz over the radar span
    [frames]
    rate_hz = 10.0                  # without a LiDAR topic (default 10)
    [ego]
    source = "tf"                   # "tf" (world_frame -> base_frame chain in /tf) | "odometry" | "none" (static)
    world_frame = "odom"
    base_frame = "base_link"
    odometry_topic = "/odom"        # nav_msgs/Odometry, when source = "odometry"
    [extrinsics]
    source = "tf_static"            # or "yaml": file maps a frame id (or topic) to rig_from_sensor:
    file = "extrinsics.yaml"        #   radar_front: {translation: [x, y, z], quaternion_wxyz: [w, x, y, z]}
                                    #   (or quaternion_xyzw: [...], or rpy_deg: [roll, pitch, yaw])
    [labels]
    file = "drive.labels.json"      # optional; default: <bag>.labels.json beside the bag when present

Relative files resolve against the mapping file's folder (or the bag's folder for a dict).

Vendor message types (any type whose definition, taken from the bag, holds an array of detection structs
or parallel numeric arrays; :mod:`~core.sources.ros.vendor`, :mod:`~core.sources.ros.radar_topics`,
:mod:`~core.sources.ros.rawarray`): columns by :data:`core.sources.ros.columns.ALIASES` (posX / dist_long /
f_range, VrelRad / vrel_long + vrel_lat / f_rangerate, RCS / s_rcs, ...), the other numeric fields kept as
``RadarPoints.extras``. ``BagSequence.notices`` says what was assumed (static ego, identity extrinsic,
frame rate) and how many detections each topic lost.

Radar columns: PointCloud2 fields by alias (x y z | range + azimuth [+ elevation]; rcs / RCS / rcs0;
v_r / doppler / doppler_velocity / vel / v; azimuth / az; elevation / el; range / r; doppler_comp when the
driver gives it), the nuScenes 18-field layout (vx, vy, vx_comp, vy_comp -> radial components, devkit
filters), or radar_msgs/RadarScan (range, azimuth, elevation, doppler_velocity, amplitude taken as RCS).
Without a compensated column, doppler_comp = doppler + the sensor's own velocity (from the ego poses
and the extrinsic) along the line of sight. Time = header stamp (ns -> s).
Radar is decoded once on open (all of it); LiDAR messages are indexed on open and decoded per frame.

Bad input, and what happens (never an exception other than DataError, never a non-finite output):

* a message that does not decode (truncated data, a PointCloud2 layout that does not fit its bytes,
  a field of the wrong type or count) is skipped with a :class:`SkippedSweepWarning` counting the skips;
* points with NaN / inf are dropped: silently where the cloud says so (``is_dense = false`` is how
  PointCloud2 announces NaN placeholders, e.g. no-return beams), with a reported skip where it
  claims to be dense and for RadarScan; finite values outside :data:`core.sources.bounds.BOUNDS`
  (positions beyond 10 km, speeds beyond 1000 m/s, |RCS| > 1000 dBsm) are dropped and reported;
  LiDAR rings outside 0..32767 become -1 (unknown);
* a /tf, /tf_static or odometry transform that tf2 ignores (NaN / inf, a quaternion whose norm is
  not 1 within 0.01, a transform of a frame to itself or with an empty frame id) is ignored too,
  and reported; so is a translation beyond 1e7 m;
* with ``on_bad_message="raise"`` every reported skip is a DataError instead;
* everything else (a bag that does not open, a mapping that does not fit the bag, no usable pose
  chain, a label sidecar with bad or non-finite entries, radar stamps spanning more than
  :data:`core.sources.ros.sequence.MAX_SPAN_S` without a LiDAR topic): a DataError naming the bag (and topic).

Modules: :mod:`~core.sources.ros.mapping` (opening, probing, the mapping), :mod:`~core.sources.ros.decoding`
(messages -> columns), :mod:`~core.sources.ros.tf` (the transform tree, extrinsics, ego poses),
:mod:`~core.sources.ros.sequence` (the Sequence), :mod:`~core.sources.ros.sidecar` (labels matched to frames),
:mod:`~core.sources.ros.writer` (Sequence -> bag), :mod:`~core.sources.ros.messages` and
:mod:`~core.sources.ros.pointcloud` (message types, PointCloud2 <-> columns).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from core.errors import SkippedSweepWarning
from core.sources.ros.decoding import radar_columns
from core.sources.ros.mapping import ALIASES, TopicInfo, detect_mapping, mapping_toml, probe, read_mapping
from core.sources.ros.sequence import MAX_SPAN_S, BagSequence, load
from core.types import Sequence

__all__ = ["load", "write", "detect_mapping", "read_mapping", "probe", "TopicInfo", "BagSequence",
           "mapping_toml", "radar_columns", "ALIASES", "MAX_SPAN_S", "SkippedSweepWarning"]


def write(seq: Sequence, path: str | Path, storage: str = "mcap", **kw: Any) -> Path:
    """Write a Sequence as a ROS bag (see :mod:`core.sources.ros.writer`)."""
    from core.sources.ros.writer import write as _write

    return _write(seq, path, storage, **kw)
