"""nuScenes recordings as a :class:`core.types.Sequence` — numpy and the standard library only (no devkit).

``load(dataroot, version, scene)`` indexes the 13 JSON tables (no point file is read on open) and
returns one scene:

* frames = the LIDAR_TOP sample_data of the scene (key frames *and* sweeps, 20 Hz), t = LiDAR time (s).
  ``frame.lidar``: the ``.pcd.bin`` points moved to the rig (ego) frame with calibrated_sensor, ring kept.
* ``frame.boxes``: at key frames, the sample's annotations in the 3 classes (vehicle: car, truck, bus,
  trailer, construction vehicle; pedestrian: adult, child, construction worker, police officer;
  cyclist: bicycle, motorcycle; all other categories dropped), moved to the rig frame at the LiDAR
  time (ego_pose of that LiDAR record), size [w, l, h] -> (l, w, h), track_id = the instance's row in
  instance.json, velocity = the devkit's box velocity (centre difference of the neighbouring
  annotations of the instance, at most 1.5 s apart; 0 where there is none) rotated into the rig frame.
  At sweeps (non-key LiDAR records) ``frame.boxes`` is **None**: nuScenes has no human label there and
  we do not invent one (interpolated boxes would look like labels to training and evaluation).
* ``radar_between(t0, t1)``: the RADAR_* sweeps with t0 < t <= t1 (per-channel sorted timestamps),
  parsed lazily (LRU cache of parsed sweeps; the conversion is one vectorised pass per call), the devkit's default state filters on by default,
  moved sensor -> world with calibrated_sensor and the ego_pose *of that sweep*. doppler = radial
  component of (vx, vy), doppler_comp of (vx_comp, vy_comp); azimuth = atan2(y, x) and elevation =
  atan2(z, hypot(x, y)) in the sensor frame (0 for real nuScenes, a 2-D sensor); t = sweep time.
* ``sensors``: the radar channels (RADAR_FRONT, _FRONT_LEFT, _FRONT_RIGHT, _BACK_LEFT, _BACK_RIGHT, then
  any other radar channel in table order) and LIDAR_TOP; poses from the scene's ego_pose records.

Bad records. Every record the scene uses (its scene, samples, sample_data of radar and LiDAR
channels, their ego_pose, calibrated_sensor and sensor, the annotations of its samples with their
prev / next neighbours, instances and categories) is checked once on open against
:data:`core.sources.nuscenes.tables.SCHEMA`; records of other scenes are not read. What the official
devkit (1.2.0, checked) does with each problem, and what happens here:

* missing key (``rotation`` of an ego_pose, ``size`` of an annotation, ``timestamp``, ``channel``, ...):
  the devkit raises a bare KeyError; here a DataError naming the table file, the record's token and
  the key. Optional here: ``num_lidar_pts`` / ``num_radar_pts`` (-1 = unknown), ``is_key_frame``
  (false), a scene's ``name`` (its token).
* wrong type (a string translation, a float timestamp, a non-string token or filename): devkit
  TypeErrors or silent garbage; here a DataError (file, token, key, what was expected).
* NaN / inf in a translation, size or rotation: the devkit's eval refuses them in annotations (an
  AssertionError) and passes them through ego poses and extrinsics (NaN points and boxes); here a
  DataError for all of them. Huge values (|translation| > 1e7 m, sizes outside (0, 1000] m,
  |timestamp| >= 2**53 us) likewise: they would overflow float32 frames.
* zero quaternion: the devkit builds a zero rotation matrix for an annotation (yaw 0, silently) and
  raises ZeroDivisionError for an ego pose; here a DataError. A non-unit quaternion is normalised
  by the devkit; here it is accepted (and normalised) when its norm is within 1e-3 of 1 (rounding
  in a writer) and a DataError beyond (a broken record, not rounding).
* dangling token, duplicate token, a table that is not a list, bad JSON or bytes that are not UTF-8:
  DataError on open (:class:`~core.sources.nuscenes.tables.Tables`).
* skipped, as the devkit does: sample_data of camera channels, annotations of categories outside the
  three classes (the devkit's detection eval drops them too) — not problems, nothing is reported.
* a bad point file (missing, truncated, wrong header, NaN / inf or out-of-range values): the devkit
  raises or returns NaN points; here the sweep is skipped with a :class:`SkippedSweepWarning` (a
  :class:`core.errors.SkippedRecordWarning`) that counts how many were skipped so far
  (``on_bad_sweep="raise"`` raises the DataError instead); a bad LiDAR file gives an empty sweep the
  same way. Nothing non-finite reaches a frame, a box or the radar.

Modules: :mod:`~core.sources.nuscenes.reader` (the Sequence), :mod:`~core.sources.nuscenes.writer`
(Sequence -> a scene), :mod:`~core.sources.nuscenes.tables` (the 13 JSON tables, checked),
:mod:`~core.sources.nuscenes.pcd` (radar PCD and LiDAR ``.pcd.bin`` point files).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from core.errors import SkippedSweepWarning
from core.sources.nuscenes.reader import (
    CATEGORY_TO_CLASS,
    LIDAR_CHANNEL,
    RADAR_CHANNELS,
    NuScenesSequence,
    load,
    scenes,
)
from core.sources.nuscenes.tables import TABLES
from core.types import Sequence

__all__ = ["load", "scenes", "write", "NuScenesSequence", "CATEGORY_TO_CLASS", "RADAR_CHANNELS", "LIDAR_CHANNEL",
           "SkippedSweepWarning", "TABLES"]


def write(seq: Sequence, dataroot: str | Path, version: str = "v1.0-mini", **kw: Any) -> str:
    """Export a Sequence as a nuScenes-format scene (see :mod:`core.sources.nuscenes.writer`); returns its name."""
    from core.sources.nuscenes.writer import write as _write

    return _write(seq, dataroot, version, **kw)
