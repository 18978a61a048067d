"""Fit a label box to the points around it (the "Fit to points" of the labelling panel).

All in one frame (the rig frame of the frame shown; any right-handed z-up frame works): metres,
radians, yaw counter-clockwise from +x about +z::

            y
            ^      +--------+   length along the heading (yaw), width across it,
            |      |  box  -|-> heading       height from the ground to the highest point
            +--> x +--------+

Of the points whose bird's-eye distance from ``center_xy`` is at most ``radius_m``, ground returns are
dropped (points within ``clearance_m`` of the local ground height: given, or estimated as the median
of the lowest tenth of the disc's points); of what is left, only the points connected to the one
nearest ``center_xy`` count (bird's-eye gaps under ``gap_m``), so a pole, a wall or the next parked car
inside the radius is not part of the box; the footprint is the minimum-area rectangle around them
(``cv2.minAreaRect``): its long side is the length and gives the yaw (of the two headings that
differ by pi, the one nearer ``yaw_hint``); the height runs from the ground to the highest point
(98th percentile, so a stray return does not stretch it). Radar detections (nuScenes radars have
z = 0) fit with ``ground=None``: no ground cut, and the height is ``default_height``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from core import geometry
from core.errors import DataError

__all__ = ["BoxFit", "FitError", "fit_box", "MIN_POINTS"]

MIN_POINTS = 3  # a rectangle needs three points off one line
GROUND_DECILE = 0.1  # the lowest tenth of a disc's points estimates its ground height


class FitError(DataError):
    """The points cannot give a box (none in the radius, all ground, fewer than MIN_POINTS)."""


@dataclass(frozen=True)
class BoxFit:
    """A fitted box: center (3,) m, size (3,) = length, width, height m, yaw rad, and the points used."""

    center: np.ndarray
    size: np.ndarray
    yaw: float
    n_points: int
    ground_z: float


def _ground_height(z: np.ndarray) -> float:
    low = np.sort(z)[: max(1, int(np.ceil(GROUND_DECILE * len(z))))]
    return float(np.median(low))


def fit_box(xyz: npt.ArrayLike, center_xy: npt.ArrayLike, radius_m: float, *, ground: float | str | None = "estimate",
            clearance_m: float = 0.25, yaw_hint: float = 0.0, min_size: float = 0.2,
            default_height: float = 1.6, gap_m: float | None = 0.6) -> BoxFit:
    """The box around the points of ``xyz`` (N,3) within ``radius_m`` (m, bird's-eye) of ``center_xy``.

    ``ground``: "estimate" (from the disc's points), a height in metres, or None (keep every point; the
    box's height is ``default_height`` and it sits on the lowest point). Sides shorter than
    ``min_size`` m are raised to it; ``gap_m`` None keeps every point, not only the connected ones.
    FitError, saying what was found, when fewer than MIN_POINTS points remain."""
    if not np.isfinite(radius_m) or radius_m <= 0:
        raise FitError(f"the search radius must be a positive number of metres, got {radius_m!r}")
    pts = np.asarray(xyz, np.float64).reshape(-1, 3)
    pts = pts[np.isfinite(pts).all(axis=1)]
    c = np.asarray(center_xy, np.float64).reshape(-1)[:2]
    near = pts[np.hypot(pts[:, 0] - c[0], pts[:, 1] - c[1]) <= radius_m]
    if len(near) == 0:
        raise FitError(f"no points within {radius_m:g} m of ({c[0]:.1f}, {c[1]:.1f}); "
                       "move the box onto the object or widen the search radius")
    if ground is None:
        obj, z0 = near, float(near[:, 2].min())
    else:
        z0 = _ground_height(near[:, 2]) if ground == "estimate" else float(ground)
        obj = near[near[:, 2] > z0 + clearance_m]
    if len(obj) < MIN_POINTS:
        raise FitError(f"{len(near)} points within {radius_m:g} m, {len(obj)} above the ground "
                       f"(at least {MIN_POINTS} needed); widen the search radius")
    if gap_m is not None:
        obj = obj[_connected_to_nearest(obj[:, :2], c, gap_m)]
    if len(obj) < MIN_POINTS:
        raise FitError(f"the object nearest ({c[0]:.1f}, {c[1]:.1f}) has {len(obj)} points "
                       f"(at least {MIN_POINTS} needed); place the box on it")
    length, width, yaw, cxy = _min_area_rect(obj[:, :2], yaw_hint)
    if ground is None:
        height = float(default_height)
    else:
        height = float(np.quantile(obj[:, 2], 0.98)) - z0
    size = np.maximum([length, width, height], min_size)
    center = np.array([cxy[0], cxy[1], z0 + size[2] / 2.0])
    return BoxFit(center=center, size=size, yaw=yaw, n_points=int(len(obj)), ground_z=z0)


def _min_area_rect(xy: np.ndarray, yaw_hint: float) -> tuple[float, float, float, np.ndarray]:
    """(length, width, yaw, centre (2,)) of the minimum-area rectangle around ``xy`` (N,2); the
    length is the long side, the yaw its direction nearest ``yaw_hint`` (mod 2 pi)."""
    import cv2

    origin = xy.mean(axis=0)  # float32 for OpenCV: keep the numbers small
    (cx, cy), (w, h), angle = cv2.minAreaRect((xy - origin).astype(np.float32))
    a = np.deg2rad(angle)
    if h > w:  # OpenCV's width runs along ``angle``; the length is the long side
        w, h, a = h, w, a + np.pi / 2
    # of the two headings a and a + pi, the one nearer the hint
    if abs(float(geometry.wrap_angle(a - yaw_hint))) > np.pi / 2:
        a += np.pi
    return float(w), float(h), float(geometry.wrap_angle(a)), origin + np.array([cx, cy])


def _connected_to_nearest(xy: np.ndarray, c: np.ndarray, gap_m: float) -> np.ndarray:
    """(N,) bool: the points of ``xy`` (N,2) joined to the one nearest ``c`` by steps under ~``gap_m``
    (a bird's-eye occupancy grid of gap_m / 3 cells, dilated by one cell, 8-connected components)."""
    import cv2

    cell = gap_m / 3.0
    lo = xy.min(axis=0)
    ij = np.floor((xy - lo) / cell).astype(np.int64) + 1  # (N,2) column, row; a border of one cell
    img = np.zeros((int(ij[:, 1].max()) + 2, int(ij[:, 0].max()) + 2), np.uint8)
    img[ij[:, 1], ij[:, 0]] = 1
    grown = cv2.dilate(img, np.ones((3, 3), np.uint8))
    _, comp = cv2.connectedComponents(grown, connectivity=8)
    seed = int(np.argmin(np.hypot(xy[:, 0] - c[0], xy[:, 1] - c[1])))
    mine: np.ndarray = comp[ij[:, 1], ij[:, 0]] == comp[ij[seed, 1], ij[seed, 0]]
    return mine
