"""Radial distance map: the free-space boundary as a distance per bearing (paper, "Converting ISM
Head Output to a Radial Distance Map").

The occupancy probability map is resampled into polar coordinates around a reference point by
nearest-neighbour lookup; the lookup depends only on the grid, the number of angles and the
reference point, so the flat pixel index of every polar cell is computed once (``__init__``, and
cached per (grid, angles, reference)) and a call is one gather plus a first-crossing search.

Angles: ``angles[k] = 2 pi k / n_angles`` rad, counter-clockwise from +x (0 = straight ahead).
Each ray is sampled every ``step_m = bin_m / oversample`` (default bin_m = one pixel, 8 samples
per bin); runs of consecutive samples that fall in the same pixel are merged, so the table holds
the pixels a ray passes through, in order, with the range at which it enters each. A call gathers
those pixels (about 650 per ray at 800 px) and returns, per ray, the range at which it enters the
first pixel with ``p_occ >= threshold``; a ray that never reaches it returns its last in-grid
range (``last_range``). Against a boundary drawn by pixel centres (a disc of radius R: pixels
whose centre is within R free) the error is below half a pixel diagonal plus one step,
0.71 px + 0.125 px, i.e. within one bin on every ray.

``polar(p_occ)`` gives the plain nearest-neighbour polar image (n_angles, n_bins) at ``bin_m``.
Frames: rig frame, metres; ``ref_xy`` in the rig frame.
"""

from __future__ import annotations

import functools
from typing import Callable

import numpy as np
import numpy.typing as npt

from core.config import Grid
from core.errors import DataError

__all__ = ["RadialDistanceMap", "radial_distance_map", "target_rdm", "TARGET_FREE"]

TARGET_FREE = 0  # the free-space target's "free (observed)" state (core.labels.freespace.FREE)


def _pixels_along(grid: Grid, ang: np.ndarray, ref_xy: tuple[float, float], step: float, n_steps: int
                  ) -> tuple[np.ndarray, np.ndarray]:
    """Flat pixel index (A, n_steps) int64 of the samples ``j * step`` along each ray (clipped to the
    grid) and the last in-grid sample per ray (A,)."""
    n, E, res = grid.size_px, grid.extent_m, grid.res
    r = np.arange(n_steps) * step
    x = ref_xy[0] + np.cos(ang)[:, None] * r[None]  # (A, S)
    y = ref_xy[1] + np.sin(ang)[:, None] * r[None]
    col = np.floor((x + E) / res)
    row = np.floor((E - y) / res)
    inside = (col >= 0) & (col < n) & (row >= 0) & (row < n)
    last = inside.sum(1) - 1  # rays are straight and start inside: the in-grid samples are a prefix
    flat = np.clip(row, 0, n - 1).astype(np.int64) * n + np.clip(col, 0, n - 1).astype(np.int64)
    # past the edge repeat the last in-grid pixel: the first crossing is never found there first
    j = np.minimum(np.arange(n_steps)[None], last[:, None])
    return np.take_along_axis(flat, j, axis=1), last


@functools.lru_cache(maxsize=16)
def _table(grid: Grid, n_angles: int, ref_xy: tuple[float, float], bin_m: float, oversample: int
           ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """(runs (A, K) int64 pixel of each run of equal pixels along a ray, start (A, K) int64 first
    sample of each run, last (A,) int64 last in-grid sample, angles (A,), polar (A, n_bins) int32)."""
    E = grid.extent_m
    ang = 2.0 * np.pi * np.arange(n_angles) / n_angles
    corners = np.array([[-E, -E], [-E, E], [E, -E], [E, E]])
    max_r = float(np.max(np.hypot(corners[:, 0] - ref_xy[0], corners[:, 1] - ref_xy[1])))
    n_bins = int(np.ceil(max_r / bin_m)) + 1
    step = bin_m / oversample
    fine, last = _pixels_along(grid, ang, ref_xy, step, n_bins * oversample)
    new = np.ones(fine.shape, bool)
    new[:, 1:] = fine[:, 1:] != fine[:, :-1]
    run = np.cumsum(new, axis=1) - 1  # (A, S) run id of each sample
    k = int(run[:, -1].max()) + 1
    a_idx, s_idx = np.nonzero(new)
    runs = np.repeat(fine[:, -1:], k, axis=1)  # pad with the last pixel (never a first crossing)
    start = np.repeat(last[:, None], k, axis=1).astype(np.int64)
    runs[a_idx, run[a_idx, s_idx]] = fine[a_idx, s_idx]
    start[a_idx, run[a_idx, s_idx]] = s_idx
    polar = fine[:, ::oversample].astype(np.int32)  # samples at j * bin_m
    last = last.astype(np.int64)
    for a in (runs, start, last, ang, polar):
        a.setflags(write=False)
    return runs, start, last, ang, polar


class RadialDistanceMap:
    """Precomputed polar resampling of an (H,W) map on ``grid`` around ``ref_xy`` (rig frame, m).

    ``rdm(p_occ, threshold)`` -> (n_angles,) metres (or (..., n_angles) for a stack (..., H, W)).
    Attributes: angles (rad), bin_m (range step of ``polar``), step_m (sampling step of the
    distance), n_bins, ranges (n_bins,), max_range, last_range (n_angles,).
    """

    def __init__(self, grid: Grid, n_angles: int = 720, ref_xy: tuple[float, float] = (0.0, 0.0),
                 bin_m: float | None = None, oversample: int = 8) -> None:
        if not isinstance(grid, Grid) or grid.size_px <= 0 or not grid.extent_m > 0:
            raise DataError(f"RadialDistanceMap needs a Grid with positive size and extent, got {grid!r}")
        if int(n_angles) != n_angles or n_angles < 1:
            raise DataError(f"RadialDistanceMap: n_angles must be a positive integer, got {n_angles!r}")
        if int(oversample) != oversample or oversample < 1:
            raise DataError(f"RadialDistanceMap: oversample must be a positive integer, got {oversample!r}")
        ref = (float(ref_xy[0]), float(ref_xy[1]))
        E = grid.extent_m
        if not (np.isfinite(ref).all() and -E <= ref[0] < E and -E < ref[1] <= E):
            raise DataError(f"RadialDistanceMap: reference point {ref} is outside the grid (+-{E} m)")
        self.bin_m = float(grid.res if bin_m is None else bin_m)
        if not (np.isfinite(self.bin_m) and self.bin_m > 0):
            raise DataError(f"RadialDistanceMap: bin_m must be positive, got {bin_m!r}")
        self.grid = grid
        self.n_angles = int(n_angles)
        self.ref_xy = ref
        self.oversample = int(oversample)
        self.step_m = self.bin_m / self.oversample
        self._index, self._start, self._last, self.angles, self._polar = _table(
            grid, self.n_angles, ref, self.bin_m, self.oversample)
        self.n_bins = self._polar.shape[1]
        self.ranges = np.arange(self.n_bins) * self.bin_m
        self.max_range = float(self.ranges[-1])
        self.last_range = (self._last * self.step_m).astype(np.float32)  # (A,) where each ray leaves the grid

    @classmethod
    def cached(cls, grid: Grid, n_angles: int = 720, ref_xy: tuple[float, float] = (0.0, 0.0),
               bin_m: float | None = None, oversample: int = 8) -> "RadialDistanceMap":
        """A shared instance per (grid, n_angles, ref_xy, bin_m, oversample)."""
        return _instance(grid, int(n_angles), (float(ref_xy[0]), float(ref_xy[1])), bin_m, int(oversample))

    def _flat(self, p_occ: npt.ArrayLike) -> np.ndarray:
        if hasattr(p_occ, "detach"):  # a torch tensor straight from the network
            p_occ = p_occ.detach().cpu().numpy()
        p = np.asarray(p_occ)
        n = self.grid.size_px
        if p.ndim < 2 or p.shape[-2:] != (n, n):
            raise DataError(f"p_occ has shape {p.shape}, expected (..., {n}, {n}) for the grid {self.grid}")
        return p.reshape(p.shape[:-2] + (n * n,))

    def polar(self, p_occ: npt.ArrayLike) -> np.ndarray:
        """p_occ (..., H, W) -> polar (..., n_angles, n_bins) nearest-neighbour image, same dtype."""
        img: np.ndarray = np.take(self._flat(p_occ), self._polar, axis=-1)
        return img

    def __call__(self, p_occ: npt.ArrayLike, threshold: float = 0.5) -> np.ndarray:
        """Distance (m, float32) per angle to the first pixel with p_occ >= threshold (see module doc)."""
        if not np.isfinite(threshold):
            raise DataError(f"RDM threshold {threshold} is not finite")
        occ = self._flat(p_occ) >= threshold  # threshold the map once, gather bytes; NaN never crosses
        hit = np.take(occ, self._index, axis=-1)  # (..., A, K) over the pixels along each ray
        k = np.argmax(hit, axis=-1)  # first pixel that crosses
        any_hit = np.take_along_axis(hit, k[..., None], axis=-1)[..., 0]
        j = np.take_along_axis(np.broadcast_to(self._start, hit.shape), k[..., None], axis=-1)[..., 0]
        return (np.where(any_hit, j, self._last) * self.step_m).astype(np.float32)


@functools.lru_cache(maxsize=16)
def _instance(grid: Grid, n_angles: int, ref_xy: tuple[float, float], bin_m: float | None,
              oversample: int) -> RadialDistanceMap:
    return RadialDistanceMap(grid, n_angles, ref_xy, bin_m, oversample)


def radial_distance_map(p_occ: npt.ArrayLike, grid: Grid, threshold: float = 0.5, n_angles: int = 720,
                        ref_xy: tuple[float, float] = (0.0, 0.0)) -> np.ndarray:
    """One-call form using the cached table."""
    return RadialDistanceMap.cached(grid, n_angles, ref_xy)(p_occ, threshold)


def target_rdm(rdm: Callable[[np.ndarray, float], np.ndarray], target: npt.ArrayLike) -> np.ndarray:
    """The target's RDM (n_angles,) metres: per ray, the range at which it enters the first cell of the
    free-space target (H,W) u8 that is *not free* -- occupied, unobserved or partially observed.

    The one definition the app (its RDM layer and polar view) and the evaluation (RDM MAE / IoU) both
    use. Why "not free" and not "occupied": the paper's RDM is the boundary of the *drivable free
    space*, and only observed-free cells are known to be drivable; the network is trained to say 0.5
    on unobserved cells (DESIGN.md, inverse sensor model), so its RDM at p_occ = 0.5 stops there too.
    ``rdm``: a :class:`RadialDistanceMap` (or any ``(map, threshold) -> distances``) on the target's grid.
    """
    blocked = (np.asarray(target) != TARGET_FREE).astype(np.float32)  # 1 ends the free space, 0 is free
    return np.asarray(rdm(blocked, 0.5))
