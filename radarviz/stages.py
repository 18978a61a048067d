"""The per-frame stage functions the Pipeline calls, as one swappable namespace over core.

``Pipeline(seq, stages=...)`` takes any object with these names (tests pass instrumented ones);
this module binds them to core's functions, adapting only what the app needs (an unlabelled frame
is an empty Boxes, the RDM rays start at the ego, the network input is rounded as eval's).
"""

from __future__ import annotations

import numpy as np

from core.config import FreespaceConfig, Grid
from core.labels import freespace_target as _freespace_target
from core.labels import ground_mask, propagate
from core.labels.propagate import Propagation
from core.preprocess import accumulate_all
from core.preprocess import rasterize as _rasterize
from core.rdm import RadialDistanceMap
from core.types import Boxes, LidarSweep

__all__ = ["accumulate_all", "rasterize", "propagate", "ground_mask", "freespace_target", "rdm_for",
           "Propagation"]


def rasterize(points, grid: Grid, norm, doppler: str = "comp") -> tuple[np.ndarray, np.ndarray]:
    """core.preprocess.rasterize with the features rounded to float16 (kept as float32): training and
    ``radarviz eval`` feed the network the f16 rasters of core.data.prepare_frame, so the app's network
    sees the same input and its metrics equal eval's. Only occupied pixels are non-zero, so only those
    are rounded (a few ms instead of ~50 for the whole (5,H,W) raster here)."""
    features, count = _rasterize(points, grid, norm, doppler=doppler)
    flat = features.reshape(features.shape[0], -1)  # (5, H*W) view
    occupied = np.flatnonzero(count)
    flat[:, occupied] = flat[:, occupied].astype(np.float16)
    return features, count


def freespace_target(lidar: LidarSweep, boxes: Boxes | None, grid: Grid, cfg: FreespaceConfig,
                     drivable=None) -> np.ndarray:
    """uint8 (H,W) on the head grid: 0 free, 1 occupied, 2 unobserved, 3 partial."""
    return _freespace_target(lidar, boxes if boxes is not None else Boxes.empty(), grid, cfg, drivable=drivable)


def rdm_for(grid: Grid, n_angles: int) -> RadialDistanceMap:
    """The (shared, cached) RadialDistanceMap over ``grid`` with rays from the ego origin."""
    return RadialDistanceMap.cached(grid, n_angles, ref_xy=(0.0, 0.0))
