"""Sensor rigs: ``paper8`` (8 radars, 360 degrees, as the paper's fleet) and ``nuscenes5``.

Rig frame: origin on the ground under the rear axle, x forward, y left, z up. The ego is a
4.8 m x 1.9 m car whose front bumper is at x = 3.8 m and rear bumper at x = -1.0 m. Radars sit
on the bumpers (z ~ 0.5 m), the LiDAR on the roof (z = 1.8 m). Each radar sweeps at its own rate
(13-20 Hz); the phases are drawn per seed, so no two sensors (nor the LiDAR) are synchronised.
"""

from __future__ import annotations

from typing import Literal

import numpy as np

from core import geometry
from core.errors import DataError
from core.types import SensorInfo

RIGS = ("paper8", "nuscenes5")
LIDAR_HEIGHT = 1.8
LIDAR_X = 0.9

# name, x, y, z, yaw (deg), horizontal fov (deg), vertical fov (deg), max range (m), rate (Hz)
_Row = tuple[str, float, float, float, float, float, float, float, float]
_PAPER8: list[_Row] = [
    ("radar_front", 3.80, 0.00, 0.50, 0.0, 100.0, 20.0, 150.0, 20.0),
    ("radar_front_left", 3.55, 0.85, 0.50, 45.0, 120.0, 20.0, 100.0, 16.0),
    ("radar_front_right", 3.55, -0.85, 0.50, -45.0, 120.0, 20.0, 100.0, 16.5),
    ("radar_left", 1.40, 0.95, 0.55, 90.0, 120.0, 20.0, 80.0, 14.0),
    ("radar_right", 1.40, -0.95, 0.55, -90.0, 120.0, 20.0, 80.0, 14.5),
    ("radar_rear_left", -0.85, 0.85, 0.50, 135.0, 120.0, 20.0, 100.0, 15.0),
    ("radar_rear_right", -0.85, -0.85, 0.50, -135.0, 120.0, 20.0, 100.0, 15.5),
    ("radar_rear", -1.00, 0.00, 0.50, 180.0, 100.0, 20.0, 120.0, 18.0),
]
# the five nuScenes radars (front bumper, front corners looking sideways, rear corners looking back)
_NUSCENES5: list[_Row] = [
    ("RADAR_FRONT", 3.41, 0.00, 0.50, 0.0, 120.0, 20.0, 100.0, 13.0),
    ("RADAR_FRONT_LEFT", 2.42, 0.80, 0.50, 90.0, 120.0, 20.0, 100.0, 13.2),
    ("RADAR_FRONT_RIGHT", 2.42, -0.80, 0.50, -90.0, 120.0, 20.0, 100.0, 13.4),
    ("RADAR_BACK_LEFT", -0.56, 0.63, 0.50, 170.0, 120.0, 20.0, 100.0, 13.6),
    ("RADAR_BACK_RIGHT", -0.56, -0.63, 0.50, -170.0, 120.0, 20.0, 100.0, 13.8),
]


# unambiguous doppler interval [v_min, v_max) (m/s, positive = moving away) per radar. paper8: long-range
# front / rear radars +-60 m/s, corner and side radars (shorter chirps traded for range resolution)
# +-35 m/s, so oncoming highway traffic wraps in the corners. nuscenes5: the ARS 408-21 datasheet's
# -400..+200 km/h with "+" approaching, i.e. -55.6..+111.1 m/s here.
DOPPLER_INTERVAL = {
    "paper8": {"radar_front": (-60.0, 60.0), "radar_rear": (-60.0, 60.0)},
    "nuscenes5": {},
}
DEFAULT_INTERVAL = {"paper8": (-35.0, 35.0), "nuscenes5": (-55.6, 111.1)}


def doppler_interval(rig: str, sensor_name: str) -> tuple[float, float]:
    """The unambiguous doppler interval (m/s) of one radar of a rig."""
    return DOPPLER_INTERVAL[rig].get(sensor_name, DEFAULT_INTERVAL[rig])


def _info(row: _Row, kind: Literal["radar", "lidar"] = "radar") -> SensorInfo:
    name, x, y, z, yaw, fa, fe, rng, rate = row
    T = geometry.se3(geometry.rot_z(np.deg2rad(yaw)), [x, y, z])
    return SensorInfo(name=name, kind=kind, rig_from_sensor=T, rate_hz=float(rate), fov_az=float(np.deg2rad(fa)),
                      fov_el=float(np.deg2rad(fe)), max_range_m=float(rng))


def lidar_info(beams: int) -> SensorInfo:
    """The roof LiDAR (10 Hz, 360 degrees)."""
    fe = 40.0 if beams == 32 else 45.0
    return _info(("LIDAR_TOP", LIDAR_X, 0.0, LIDAR_HEIGHT, 0.0, 360.0, fe, 120.0, 10.0), kind="lidar")


def make_rig(rig: str, beams: int) -> list[SensorInfo]:
    """Radars (in rig order) then the LiDAR. Unknown rig -> DataError."""
    if rig not in RIGS:
        raise DataError(f"synthetic source: rig {rig!r} is not one of {list(RIGS)}")
    rows = _PAPER8 if rig == "paper8" else _NUSCENES5
    return [_info(r) for r in rows] + [lidar_info(beams)]


def sweep_times(sensor: SensorInfo, t0: float, t1: float, phase: float) -> np.ndarray:
    """Capture times (s) of one radar in (t0, t1]: phase + k / rate, with a little jitter-free clock."""
    period = 1.0 / sensor.rate_hz
    k0 = int(np.floor((t0 - phase) / period)) + 1
    k1 = int(np.floor((t1 - phase) / period))
    return phase + np.arange(k0, k1 + 1, dtype=np.float64) * period
