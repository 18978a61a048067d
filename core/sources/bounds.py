"""The physical range every reader holds a value to (radar and LiDAR points, label boxes).

A value outside its range (or NaN / inf) is a broken record, not a measurement: readers drop or refuse it.
"""

from __future__ import annotations

__all__ = ["BOUNDS"]

# field -> (low, high), inclusive: the physical range a value must lie in (NaN / inf never do).
BOUNDS: dict[str, tuple[float, float]] = {
    "x": (-1e4, 1e4), "y": (-1e4, 1e4), "z": (-1e4, 1e4),                          # m
    "rcs": (-1e3, 1e3),                                                             # dBsm
    "vx": (-1e3, 1e3), "vy": (-1e3, 1e3), "vx_comp": (-1e3, 1e3), "vy_comp": (-1e3, 1e3),  # m/s
    "intensity": (-1e6, 1e6), "ring": (-1, 32767),
}
