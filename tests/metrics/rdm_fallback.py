"""A minimal RadialDistanceMap with helper B's interface, for these tests only (core.rdm may not exist yet).

Nearest-neighbour polar sampling from ref_xy; distance = centre of the first radial bin whose p_occ
reaches the threshold, max_range when none does.
"""

import numpy as np


class FallbackRDM:
    def __init__(self, grid, n_angles, ref_xy=(0.0, 0.0)):
        self.grid = grid
        self.angles = np.arange(n_angles) * (2 * np.pi / n_angles)
        self.bin_m = grid.res / 2
        self.max_range = grid.extent_m
        r = (np.arange(int(self.max_range / self.bin_m)) + 0.5) * self.bin_m
        x = ref_xy[0] + np.cos(self.angles)[:, None] * r[None, :]
        y = ref_xy[1] + np.sin(self.angles)[:, None] * r[None, :]
        row, col = grid.xy_to_rc(x, y)
        self._r = np.clip(np.floor(row).astype(int), 0, grid.size_px - 1)
        self._c = np.clip(np.floor(col).astype(int), 0, grid.size_px - 1)
        self._radii = r

    def polar(self, p_occ):
        return np.asarray(p_occ)[self._r, self._c]

    def __call__(self, p_occ, threshold):
        hit = self.polar(p_occ) >= threshold
        first = hit.argmax(axis=1)
        return np.where(hit.any(axis=1), self._radii[first], self.max_range)


def rdm_factory(grid, n_angles):
    try:
        from core.rdm import RadialDistanceMap
    except ImportError:
        return FallbackRDM(grid, n_angles)
    return RadialDistanceMap(grid, n_angles, (0.0, 0.0))
