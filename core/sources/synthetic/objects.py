"""Object kinds of the synthetic world and the box table both sensors see (world frame).

Kinds 0..2 are the labelled classes (core.types.CLASS_NAMES order); the rest is static clutter.
Every object is an upright box (yaw only) standing on the ground.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

VEHICLE, PEDESTRIAN, CYCLIST, BUILDING, POLE, RAIL, TREE, WALL = range(8)
KIND_NAMES = ("vehicle", "pedestrian", "cyclist", "building", "pole", "guard_rail", "tree", "wall")
N_KINDS = len(KIND_NAMES)


@dataclass(frozen=True)
class KindParams:
    """Per-kind radar / LiDAR reflectivity (arrays indexed by kind)."""

    rcs_lo: np.ndarray  # per-object mean RCS (dBsm) drawn uniformly in [lo, hi]
    rcs_hi: np.ndarray
    rcs_sigma: np.ndarray  # per-scatterer lognormal spread (dB) of the scatterer means around the object's (mean kept)
    spacing: np.ndarray  # metres between scattering points along a visible face
    max_per_face: np.ndarray  # cap of scattering points per face
    z_lo: np.ndarray  # scatterer height above the box bottom (m): uniform in [z_lo, min(z_hi, height)]
    z_hi: np.ndarray
    aspect: np.ndarray  # RCS loss exponent: + aspect * 10 log10(cos incidence)
    intensity_lo: np.ndarray  # LiDAR reflectivity per object
    intensity_hi: np.ndarray
    transmit: np.ndarray  # radar detection-probability factor for what lies behind this kind
    swerling_dof: np.ndarray  # chi-square degrees of freedom of the per-sweep power fluctuation (2: Swerling 1, 4: Swerling 3)


KINDS = KindParams(
    #                    veh    ped    cyc    bldg   pole   rail   tree   wall
    rcs_lo=np.array([5.0, -10.0, -5.0, 0.0, -2.0, -4.0, -15.0, -2.0]),
    rcs_hi=np.array([20.0, 0.0, 5.0, 15.0, 8.0, 6.0, -3.0, 12.0]),
    rcs_sigma=np.array([2.0, 1.5, 1.5, 4.0, 2.0, 3.0, 3.0, 4.0]),
    spacing=np.array([1.0, 1.0, 1.2, 2.0, 1.0, 2.5, 2.0, 2.5]),
    max_per_face=np.array([12, 1, 2, 25, 1, 6, 2, 20]),
    z_lo=np.array([0.25, 0.6, 0.4, 0.3, 0.3, 0.3, 0.5, 0.3]),
    z_hi=np.array([1.1, 1.5, 1.2, 3.0, 3.0, 0.75, 2.5, 3.0]),
    aspect=np.array([1.0, 0.0, 0.5, 2.0, 0.0, 1.5, 0.0, 2.0]),
    intensity_lo=np.array([0.3, 0.2, 0.25, 0.15, 0.35, 0.5, 0.1, 0.2]),
    intensity_hi=np.array([0.8, 0.4, 0.5, 0.45, 0.6, 0.8, 0.25, 0.4]),
    transmit=np.array([0.03, 0.3, 0.3, 0.03, 0.5, 0.3, 0.4, 0.03]),
    swerling_dof=np.array([4, 2, 2, 2, 4, 4, 2, 2]),
)


@dataclass
class BoxTable:
    """Boxes in the world frame at one instant.

    center (M,3) m (box centre, z = ground + height/2), size (M,3) l,w,h, yaw (M,) rad,
    velocity (M,3) m/s over ground, kind (M,) int8 (this module's codes), rcs (M,) dBsm
    per-object mean, intensity (M,) LiDAR reflectivity, track_id (M,) i64 (-1 for clutter),
    oid (M,) i32 stable object index in the world (radar truth refers to it).
    """

    center: np.ndarray
    size: np.ndarray
    yaw: np.ndarray
    velocity: np.ndarray
    kind: np.ndarray
    rcs: np.ndarray
    intensity: np.ndarray
    track_id: np.ndarray
    oid: np.ndarray

    def __len__(self) -> int:
        return int(len(self.yaw))

    def select(self, idx: np.ndarray | slice) -> "BoxTable":
        return BoxTable(**{k: getattr(self, k)[idx] for k in self.__dataclass_fields__})

    @staticmethod
    def concat(parts: list["BoxTable"]) -> "BoxTable":
        return BoxTable(**{k: np.concatenate([getattr(p, k) for p in parts], 0) for k in BoxTable.__dataclass_fields__})

    @property
    def labelled(self) -> np.ndarray:
        return self.kind <= CYCLIST


def draw_object_props(kind: np.ndarray, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """Per-object mean RCS (dBsm) and LiDAR intensity for an array of kinds."""
    u = rng.uniform(size=(2, len(kind)))
    rcs = KINDS.rcs_lo[kind] + u[0] * (KINDS.rcs_hi[kind] - KINDS.rcs_lo[kind])
    inten = KINDS.intensity_lo[kind] + u[1] * (KINDS.intensity_hi[kind] - KINDS.intensity_lo[kind])
    return rcs, inten
