"""The per-frame stage functions the Pipeline calls, as one swappable namespace over core.

``Pipeline(seq, stages=...)`` takes any object with these names (tests pass instrumented ones);
this module binds them to core's functions, adapting only what the app needs (an unlabelled frame
is an empty Boxes, the RDM rays start at the ego).
"""

from __future__ import annotations

import numpy as np

from core.config import FreespaceConfig, Grid
from core.labels import freespace_target as _freespace_target
from core.labels import ground_mask, propagate
from core.labels.propagate import Propagation
from core.preprocess import accumulate_all, rasterize
from core.rdm import RadialDistanceMap
from core.types import Boxes, LidarSweep

__all__ = ["accumulate_all", "rasterize", "propagate", "ground_mask", "freespace_target", "rdm_for",
           "Propagation"]


def freespace_target(lidar: LidarSweep, boxes: Boxes | None, grid: Grid, cfg: FreespaceConfig,
                     drivable=None) -> np.ndarray:
    """uint8 (H,W) on the head grid: 0 free, 1 occupied, 2 unobserved, 3 partial."""
    return _freespace_target(lidar, boxes if boxes is not None else Boxes.empty(), grid, cfg, drivable=drivable)


def rdm_for(grid: Grid, n_angles: int) -> RadialDistanceMap:
    """The (shared, cached) RadialDistanceMap over ``grid`` with rays from the ego origin."""
    return RadialDistanceMap.cached(grid, n_angles, ref_xy=(0.0, 0.0))
