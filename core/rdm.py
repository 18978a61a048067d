"""Radial distance map: the free-space boundary as a distance per bearing (paper, "Converting ISM
Head Output to a Radial Distance Map").

The occupancy probability map is resampled into polar coordinates around a reference point by
nearest-neighbour lookup; the lookup depends only on the grid, the number of angles and the
reference point, so the flat pixel index of every polar cell is computed once (``__init__``) and
a call is one gather plus a first-crossing search along each ray.

Angles: ``angles[k] = 2 pi k / n_angles`` rad, counter-clockwise from +x (0 = straight ahead).
Ranges: bin j samples the point at ``j * bin_m`` from the reference (default ``bin_m`` = half a
pixel). For a ray whose first bin with p_occ >= threshold is j, the distance is the midpoint
between that sample and the previous (free) one, ``(j - 0.5) * bin_m`` (0 when the reference pixel
itself is occupied): the boundary lies between them. With nearest-neighbour lookup each sample can
land in a pixel whose centre is up to half a pixel diagonal (0.71 px) away, so against a boundary
drawn by pixel centres the error is below ``0.71 px + bin_m / 2`` = 0.96 px at the default bin.
A ray that never reaches the threshold returns the range of its last in-grid sample.
Frames: rig frame, metres; ``ref_xy`` in the rig frame.
"""

from __future__ import annotations

import functools

import numpy as np

from core.config import Grid
from core.errors import DataError

__all__ = ["RadialDistanceMap", "radial_distance_map", "rdm_reference"]


@functools.lru_cache(maxsize=16)
def _table(grid: Grid, n_angles: int, ref_xy: tuple[float, float], bin_m: float
           ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """(pixel (A, K) int64 flat index of each run of equal pixels along a ray, start (A, K) int64 the
    first sample of each run, last in-grid sample (A,), angles (A,), per-sample pixel (A, n_bins) int32)."""
    n = grid.size_px
    rx, ry = ref_xy
    E = grid.extent_m
    ang = 2.0 * np.pi * np.arange(n_angles) / n_angles
    corners = np.array([[-E, -E], [-E, E], [E, -E], [E, E]])
    max_r = float(np.max(np.hypot(corners[:, 0] - rx, corners[:, 1] - ry)))
    n_bins = int(np.ceil(max_r / bin_m)) + 1
    r = np.arange(n_bins) * bin_m
    x = rx + np.cos(ang)[:, None] * r[None]  # (A, B)
    y = ry + np.sin(ang)[:, None] * r[None]
    col = np.floor((x + E) / grid.res)
    row = np.floor((E - y) / grid.res)
    inside = (col >= 0) & (col < n) & (row >= 0) & (row < n)
    # Rays are straight, so the in-grid bins of a ray are one prefix (the reference is in the grid).
    last = inside.sum(1) - 1  # (A,) -1 if the reference itself is outside
    flat = (np.clip(row, 0, n - 1) * n + np.clip(col, 0, n - 1)).astype(np.int32)
    # Past the edge repeat the last in-grid pixel: the first crossing can never be found there first.
    j = np.minimum(np.arange(n_bins)[None], np.maximum(last, 0)[:, None])
    flat = np.take_along_axis(flat, j, axis=1)
    # Consecutive samples often fall in the same pixel (bins are finer than pixels): keep one entry per
    # run of equal pixels and the sample index where the run starts. The first crossing over runs is
    # the first crossing over samples, with ~40 % fewer gathers.
    new = np.ones(flat.shape, bool)
    new[:, 1:] = flat[:, 1:] != flat[:, :-1]
    run = np.cumsum(new, axis=1) - 1  # (A, B) run id per sample
    k = int(run[:, -1].max()) + 1
    a_idx, s_idx = np.nonzero(new)
    runs = np.repeat(flat[:, -1:], k, axis=1).astype(np.int64)  # pad with the last pixel
    start = np.repeat(np.maximum(last, 0)[:, None], k, axis=1).astype(np.int64)
    runs[a_idx, run[a_idx, s_idx]] = flat[a_idx, s_idx]
    start[a_idx, run[a_idx, s_idx]] = s_idx
    samples = flat.astype(np.int32)
    for a in (runs, start, last, ang, samples):
        a.setflags(write=False)
    return runs, start, last.astype(np.int64), ang, samples


class RadialDistanceMap:
    """Precomputed polar resampling of an (H,W) map on ``grid`` around ``ref_xy`` (rig frame, m).

    ``rdm(p_occ, threshold)`` -> (n_angles,) metres (or (..., n_angles) for a stack (..., H, W)).
    """

    def __init__(self, grid: Grid, n_angles: int = 720, ref_xy: tuple[float, float] = (0.0, 0.0),
                 bin_m: float | None = None) -> None:
        if not isinstance(grid, Grid) or grid.size_px <= 0 or not grid.extent_m > 0:
            raise DataError(f"RadialDistanceMap needs a Grid with positive size and extent, got {grid!r}")
        if int(n_angles) != n_angles or n_angles < 1:
            raise DataError(f"RadialDistanceMap: n_angles must be a positive integer, got {n_angles!r}")
        ref = (float(ref_xy[0]), float(ref_xy[1]))
        E = grid.extent_m
        if not (np.isfinite(ref).all() and -E <= ref[0] < E and -E < ref[1] <= E):
            raise DataError(f"RadialDistanceMap: reference point {ref} is outside the grid (+-{E} m)")
        self.grid = grid
        self.n_angles = int(n_angles)
        self.ref_xy = ref
        self.bin_m = float(grid.res / 2 if bin_m is None else bin_m)
        if not (np.isfinite(self.bin_m) and self.bin_m > 0):
            raise DataError(f"RadialDistanceMap: bin_m must be positive, got {bin_m!r}")
        self._index, self._start, self._last, self.angles, self._samples = _table(grid, self.n_angles, ref, self.bin_m)
        self.n_bins = self._samples.shape[1]
        self.ranges = np.arange(self.n_bins) * self.bin_m
        self.max_range = float(self.ranges[-1])
        self.last_range = self._last * self.bin_m  # (A,) where each ray leaves the grid

    @classmethod
    def cached(cls, grid: Grid, n_angles: int = 720, ref_xy: tuple[float, float] = (0.0, 0.0),
               bin_m: float | None = None) -> "RadialDistanceMap":
        """A shared instance per (grid, n_angles, ref_xy, bin_m)."""
        return _instance(grid, int(n_angles), (float(ref_xy[0]), float(ref_xy[1])), bin_m)

    def _flat(self, p_occ) -> np.ndarray:
        if hasattr(p_occ, "detach"):  # a torch tensor straight from the network
            p_occ = p_occ.detach().cpu().numpy()
        p = np.asarray(p_occ)
        n = self.grid.size_px
        if p.ndim < 2 or p.shape[-2:] != (n, n):
            raise DataError(f"p_occ has shape {p.shape}, expected (..., {n}, {n}) for the grid {self.grid}")
        return p.reshape(p.shape[:-2] + (n * n,))

    def polar(self, p_occ) -> np.ndarray:
        """p_occ (..., H, W) -> polar (..., n_angles, n_bins), same dtype (nearest neighbour)."""
        flat = self._flat(p_occ)
        return np.take(flat, self._samples, axis=-1)

    def __call__(self, p_occ, threshold: float = 0.5) -> np.ndarray:
        """Distance (m, float32) per angle to the boundary: see the module docstring."""
        if not np.isfinite(threshold):
            raise DataError(f"RDM threshold {threshold} is not finite")
        occ = self._flat(p_occ) >= threshold  # threshold the map once, gather bytes; NaN never crosses
        hit = np.take(occ, self._index, axis=-1)  # (..., A, K) over runs of equal pixels
        k = np.argmax(hit, axis=-1)  # first run that crosses
        any_hit = np.take_along_axis(hit, k[..., None], axis=-1)[..., 0]
        j = np.take_along_axis(np.broadcast_to(self._start, hit.shape), k[..., None], axis=-1)[..., 0]
        d = np.where(any_hit, np.maximum(j - 0.5, 0.0), self._last)
        return (d * self.bin_m).astype(np.float32)


@functools.lru_cache(maxsize=16)
def _instance(grid: Grid, n_angles: int, ref_xy: tuple[float, float], bin_m: float | None) -> RadialDistanceMap:
    return RadialDistanceMap(grid, n_angles, ref_xy, bin_m)


def radial_distance_map(p_occ, grid: Grid, threshold: float = 0.5, n_angles: int = 720,
                        ref_xy: tuple[float, float] = (0.0, 0.0), bin_m: float | None = None) -> np.ndarray:
    """One-call form using the cached table."""
    return RadialDistanceMap.cached(grid, n_angles, ref_xy, bin_m)(p_occ, threshold)


def rdm_reference(p_occ: np.ndarray, grid: Grid, threshold: float = 0.5, n_angles: int = 720,
                  ref_xy: tuple[float, float] = (0.0, 0.0), bin_m: float | None = None) -> np.ndarray:
    """Plain per-ray Python loop (the benchmark's and tests' reference): march bin by bin until the
    pixel under the sample reaches the threshold or the ray leaves the grid."""
    p = np.asarray(p_occ)
    n = grid.size_px
    E, res = grid.extent_m, grid.res
    step = grid.res / 2 if bin_m is None else float(bin_m)
    out = np.zeros(n_angles, np.float32)
    for k in range(n_angles):
        a = 2.0 * np.pi * k / n_angles
        ca, sa = np.cos(a), np.sin(a)
        j, last = 0, -1
        while True:
            r = j * step
            x, y = ref_xy[0] + ca * r, ref_xy[1] + sa * r
            c, rr = int(np.floor((x + E) / res)), int(np.floor((E - y) / res))
            if not (0 <= c < n and 0 <= rr < n):
                out[k] = max(last, 0) * step
                break
            if p[rr, c] >= threshold:
                out[k] = max(j - 0.5, 0.0) * step
                break
            last = j
            j += 1
    return out
