"""BEV rasterisation of accumulated radar peaks into the network input (paper III-A).

Output channels, in the order of DESIGN.md: doppler, elevation, rcs, azimuth, age.
Each detection's features are first normalised to [0, 1] with ``FeatureNorm`` (min, max) and
clipped, then averaged per pixel. Because normalisation is affine and clipping only moves
out-of-spec values to the spec's edge, "normalise then average" equals "average then
normalise" whenever all values are inside the spec; when some are outside it keeps one wild
detection from dragging a whole pixel past the edge. Non-finite feature values count as the
feature's minimum (0) after normalisation (NaN) or clip to the edge (+-inf).

Pixel convention (``core.config.Grid``): column ``c = floor((x + extent) / res)``, row
``r = floor((extent - y) / res)``; a point exactly on a cell border belongs to the cell with the
larger column / larger row, so the grid covers ``-extent <= x < extent`` and
``-extent < y <= extent``. Points outside, or with NaN / inf x or y, are dropped.
Empty pixels are 0 in every channel; ``count`` (H,W) i32 holds the detections per pixel.
"""

from __future__ import annotations

from typing import Literal

import numpy as np

from core.config import FeatureNorm, Grid
from core.errors import DataError
from core.types import RadarPoints

__all__ = ["CHANNELS", "pixel_index", "normalized_features", "rasterize"]

CHANNELS: tuple[str, ...] = ("doppler", "elevation", "rcs", "azimuth", "age")


def pixel_index(xy: np.ndarray, grid: Grid) -> tuple[np.ndarray, np.ndarray]:
    """Flat pixel index ``r * W + c`` (int64) of each (x, y) (N,2) rig-frame metres, and the valid mask.

    Invalid entries (outside the grid or non-finite) get index -1.
    """
    xy = np.asarray(xy, dtype=np.float64).reshape(-1, 2)
    n = grid.size_px
    with np.errstate(invalid="ignore"):
        cf = np.floor((xy[:, 0] + grid.extent_m) / grid.res)
        rf = np.floor((grid.extent_m - xy[:, 1]) / grid.res)
        valid = (cf >= 0) & (cf < n) & (rf >= 0) & (rf < n)  # NaN compares False -> dropped
    flat = np.full(len(xy), -1, dtype=np.int64)
    flat[valid] = rf[valid].astype(np.int64) * n + cf[valid].astype(np.int64)
    return flat, valid


def _check(points: RadarPoints, doppler: str) -> None:
    if doppler not in ("comp", "raw"):
        raise DataError(f"doppler must be 'comp' or 'raw', got {doppler!r}")
    if not isinstance(points, RadarPoints):
        raise DataError(f"rasterize expects RadarPoints, got {type(points).__name__}")
    n = len(points.xyz)
    for name in ("doppler", "doppler_comp", "rcs", "azimuth", "elevation"):
        v = getattr(points, name)
        if v.shape != (n,):
            raise DataError(f"RadarPoints.{name} has shape {v.shape}, expected ({n},) like xyz")
    if points.age is not None and points.age.shape != (n,):
        raise DataError(f"RadarPoints.age has shape {points.age.shape}, expected ({n},) like xyz")


def normalized_features(points: RadarPoints, norm: FeatureNorm, doppler: Literal["comp", "raw"] = "comp") -> np.ndarray:
    """(5, N) float64 per-detection features in CHANNELS order, normalised to [0, 1] and clipped.

    A missing ``age`` (points not accumulated) counts as age 0.
    """
    n = len(points.xyz)
    age = points.age if points.age is not None else np.zeros(n, np.float32)
    dop = points.doppler_comp if doppler == "comp" else points.doppler
    cols = (dop, points.elevation, points.rcs, points.azimuth, age)
    feats = np.empty((5, n), dtype=np.float64)
    for k, (name, v) in enumerate(zip(CHANNELS, cols)):
        lo, hi = getattr(norm, name)
        span = float(hi) - float(lo)
        if not span > 0:
            raise DataError(f"norm.{name} = ({lo}, {hi}): max must be greater than min")
        np.subtract(v, lo, out=feats[k])
        feats[k] /= span
    np.clip(feats, 0.0, 1.0, out=feats)
    np.nan_to_num(feats, copy=False, nan=0.0)
    return feats


def rasterize(points: RadarPoints, grid: Grid, norm: FeatureNorm = FeatureNorm(),
              doppler: Literal["comp", "raw"] = "comp") -> tuple[np.ndarray, np.ndarray]:
    """Mean-feature BEV tensor of the paper and the count map.

    points: RadarPoints, xyz in the rig frame (output of ``accumulate``). Returns
    ``features`` (5, H, W) float32 in [0, 1] (channels doppler, elevation, rcs, azimuth, age;
    ``doppler="comp"`` uses doppler_comp, ``"raw"`` the measured doppler) and ``count`` (H, W)
    int32. H = W = grid.size_px.

    Implementation: one sort of the flat pixel indices of the valid detections, then
    ``np.add.reduceat`` over the runs; the work is O(N log N) plus one write of the output.
    """
    _check(points, doppler)
    n = grid.size_px
    out = np.zeros((5, n * n), dtype=np.float32)
    count = np.zeros(n * n, dtype=np.int32)
    if len(points.xyz):
        flat, valid = pixel_index(points.xyz[:, :2], grid)
        if valid.any():
            feats = normalized_features(points, norm, doppler)
            if not valid.all():
                flat, feats = flat[valid], feats[:, valid]
            order = np.argsort(flat)  # introsort; summation order inside a pixel is immaterial
            fs = flat[order]
            starts = np.flatnonzero(np.concatenate(([True], fs[1:] != fs[:-1])))
            uniq = fs[starts]
            cnt = np.diff(np.append(starts, len(fs)))
            sums = np.add.reduceat(feats[:, order], starts, axis=1)  # (5, U)
            out[:, uniq] = sums / cnt
            count[uniq] = cnt
    return out.reshape(5, n, n), count.reshape(n, n)
