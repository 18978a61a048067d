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
inside the radius is not part of the box; the footprint is the rectangle around them whose angle
is the minimum-area rectangle's (``cv2.minAreaRect``) or, where a 1-degree search finds one whose edges
the points hug more closely (an L-shaped view of two faces), that one: its long side is the length and
gives the yaw (of the two headings that differ by pi, the one nearer ``yaw_hint``); a side shorter
than ``prior_size`` (only one face seen) grows away from the sensor; the height runs from the ground to the highest point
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
            default_height: float = 1.6, gap_m: float | None = 0.6, prior_size: npt.ArrayLike | None = None,
            viewpoint_xy: npt.ArrayLike = (0.0, 0.0)) -> BoxFit:
    """The box around the points of ``xyz`` (N,3) within ``radius_m`` (m, bird's-eye) of ``center_xy``.

    ``ground``: "estimate" (from the disc's points), a height in metres, or None (keep every point; the
    box's height is ``default_height`` and it sits on the lowest point). Sides shorter than
    ``min_size`` m are raised to it; ``gap_m`` None keeps every point, not only the connected ones.
    ``prior_size`` (length, width[, height]) m: a footprint side shorter than the prior's (one face
    seen) is grown to it away from the sensor at ``viewpoint_xy`` (the rig origin by default).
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
    length, width, yaw, cxy = _rectangle(obj[:, :2], yaw_hint)
    if ground is None:
        height = float(default_height)
    else:
        height = float(np.quantile(obj[:, 2], 0.98)) - z0
    size = np.array([length, width, max(height, min_size)])
    center = np.array([cxy[0], cxy[1], z0 + size[2] / 2.0])
    if prior_size is not None:
        center, size = _grow_to_prior(center, yaw, size, np.asarray(prior_size, np.float64).reshape(-1)[:2],
                                      np.asarray(viewpoint_xy, np.float64).reshape(2))
    size = np.maximum(size, min_size)
    return BoxFit(center=center, size=size, yaw=yaw, n_points=int(len(obj)), ground_z=z0)


def _closeness(u: np.ndarray, d0: float = 0.05) -> float:
    """L-shape closeness of points' coordinates ``u`` (N,) along one rectangle axis: each point's distance
    to the nearer of the two edges, scored 1 / max(d, d0) (Zhang et al., "Efficient L-shape fitting for
    vehicle detection using laser scanners", 2017)."""
    d = np.minimum(u - u.min(), u.max() - u)
    return float(np.sum(1.0 / np.maximum(d, d0)))


def _rectangle(xy: np.ndarray, yaw_hint: float) -> tuple[float, float, float, np.ndarray]:
    """(length, width, yaw, centre (2,)) of the rectangle around ``xy`` (N,2): the length is the long
    side, the yaw its direction nearest ``yaw_hint`` (mod 2 pi).

    The minimum-area rectangle (``cv2.minAreaRect``) alone cannot tell the heading of an L-shaped view
    (two faces of a car seen from a corner: the convex hull is a triangle, and the rectangle along its
    diagonal has the same area as the true one), so its angle competes with a 1-degree search over
    [0, 90) degrees by the L-shape closeness of the points to the rectangle's edges."""
    import cv2

    origin = xy.mean(axis=0)  # float32 for OpenCV: keep the numbers small
    p = xy - origin
    (_, _), (_, _), angle = cv2.minAreaRect(p.astype(np.float32))
    cands = np.r_[np.deg2rad(np.arange(0.0, 90.0, 1.0)), np.deg2rad(angle) % (np.pi / 2)]  # (91,)
    best, best_score = 0.0, -np.inf
    for a in cands:
        e1, e2 = np.array([np.cos(a), np.sin(a)]), np.array([-np.sin(a), np.cos(a)])
        score = _closeness(p @ e1) + _closeness(p @ e2)
        if score > best_score:
            best, best_score = float(a), score
    e1, e2 = np.array([np.cos(best), np.sin(best)]), np.array([-np.sin(best), np.cos(best)])
    u, v = p @ e1, p @ e2
    w, h = float(np.ptp(u)), float(np.ptp(v))
    mid = origin + e1 * (u.max() + u.min()) / 2 + e2 * (v.max() + v.min()) / 2
    if h > w:  # the length is the long side
        w, h, best = h, w, best + np.pi / 2
    if abs(float(geometry.wrap_angle(best - yaw_hint))) > np.pi / 2:  # of a and a + pi, the one nearer the hint
        best += np.pi
    return w, h, float(geometry.wrap_angle(best)), mid


def _grow_to_prior(center: np.ndarray, yaw: float, size: np.ndarray, prior: np.ndarray,
                   viewpoint: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """A side shorter than the prior's is grown to it away from ``viewpoint`` (the far faces of an
    object are not seen: its visible faces stay where they are)."""
    center, size = center.copy(), size.copy()
    for k, axis in enumerate((np.array([np.cos(yaw), np.sin(yaw)]), np.array([-np.sin(yaw), np.cos(yaw)]))):
        if size[k] < prior[k]:
            away = 1.0 if float((center[:2] - viewpoint) @ axis) >= 0 else -1.0
            center[:2] += away * axis * (prior[k] - size[k]) / 2
            size[k] = prior[k]
    return center, size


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
