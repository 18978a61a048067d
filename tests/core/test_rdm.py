"""Radial distance map: disc of radius R, equality with the per-ray loop, edges, caching, bad input."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from core.bench.references import rdm_reference
from core.config import Grid
from core.errors import DataError
from core.rdm import RadialDistanceMap, radial_distance_map


def _centres(grid):
    n = grid.size_px
    return np.broadcast_arrays(*grid.rc_to_xy(np.arange(n)[:, None], np.arange(n)[None, :]))


@settings(max_examples=40, deadline=None)
@given(size=st.sampled_from([16, 40, 64, 200]), extent=st.sampled_from([5.0, 20.0, 100.0]),
       frac=st.floats(0.05, 0.95), n_angles=st.sampled_from([8, 90, 360, 720]),
       ref=st.tuples(st.floats(-0.3, 0.3), st.floats(-0.3, 0.3)))
def test_disc_radius_on_every_ray(size, extent, frac, n_angles, ref):
    grid = Grid(size_px=size, extent_m=extent)
    ref_xy = (ref[0] * extent, ref[1] * extent)
    x, y = _centres(grid)
    room = extent - max(abs(ref_xy[0]), abs(ref_xy[1]))  # the disc must fit in the grid
    R = max(frac * room, 2 * grid.res)
    p_occ = (np.hypot(x - ref_xy[0], y - ref_xy[1]) >= R).astype(np.float32)  # free inside the disc
    rdm = RadialDistanceMap(grid, n_angles, ref_xy)
    d = rdm(p_occ, 0.5)
    assert d.shape == (n_angles,) and d.dtype == np.float32
    # within one bin (= one pixel): half a pixel diagonal (0.71 px) plus one step (1/8 px), core/rdm.py
    assert np.max(np.abs(d - R)) <= rdm.bin_m
    np.testing.assert_array_equal(d, rdm_reference(p_occ, grid, 0.5, n_angles, ref_xy))


@settings(max_examples=25, deadline=None)
@given(seed=st.integers(0, 2**31 - 1), thr=st.floats(0.05, 0.95))
def test_equals_per_ray_loop_on_random_maps(seed, thr):
    grid = Grid(size_px=48, extent_m=12.0)
    rng = np.random.default_rng(seed)
    p = rng.random((48, 48)) ** 0.3  # mostly high values: crossings everywhere
    p[rng.random((48, 48)) < 0.5] = 0.0
    d = RadialDistanceMap(grid, 180)(p, thr)
    np.testing.assert_array_equal(d, rdm_reference(p, grid, thr, 180))


def test_never_crossing_rays_return_last_in_grid_range():
    grid = Grid(size_px=100, extent_m=50.0)
    rdm = RadialDistanceMap(grid, 8)
    d = rdm(np.zeros((100, 100)), 0.5)
    np.testing.assert_allclose(d, rdm.last_range)
    np.testing.assert_array_equal(d, rdm_reference(np.zeros((100, 100)), grid, 0.5, 8))
    assert rdm.last_range[0] == pytest.approx(50.0, abs=rdm.step_m)  # ahead: to the right edge
    assert rdm.last_range[1] == pytest.approx(50 * np.sqrt(2), abs=2 * rdm.bin_m)  # 45 deg: the corner
    assert rdm.max_range >= rdm.last_range.max()
    p = np.zeros((100, 100))
    p[50, 50] = np.nan  # NaN never crosses
    np.testing.assert_allclose(rdm(p, 0.5), rdm.last_range)
    p[:] = 1.0
    np.testing.assert_array_equal(rdm(p, 0.5), 0.0)  # occupied at the reference itself


def test_angles_polar_and_batch():
    grid = Grid(size_px=64, extent_m=16.0)
    rdm = RadialDistanceMap(grid, 4)
    np.testing.assert_allclose(rdm.angles, [0, np.pi / 2, np.pi, 3 * np.pi / 2])
    p = np.zeros((64, 64), np.float32)
    p[:, 48:] = 1.0  # occupied from x = 8 m on: straight ahead only
    pol = rdm.polar(p)
    assert pol.shape == (4, rdm.n_bins) and pol.dtype == np.float32
    d = rdm(p, 0.5)
    assert d[0] == pytest.approx(8.0, abs=grid.res) and d[2] == pytest.approx(rdm.last_range[2])
    stack = np.stack([p, np.zeros_like(p)])
    ds = rdm(stack, 0.5)
    assert ds.shape == (2, 4)
    np.testing.assert_array_equal(ds[0], d)
    np.testing.assert_array_equal(ds[1], rdm.last_range.astype(np.float32))


def test_cached_instances_and_tables():
    g = Grid(size_px=32, extent_m=8.0)
    a = RadialDistanceMap.cached(g, 90)
    assert RadialDistanceMap.cached(g, 90, (0.0, 0.0)) is a
    assert RadialDistanceMap.cached(g, 91) is not a
    assert RadialDistanceMap(g, 90)._index is a._index  # the index table is computed once
    p = np.zeros((32, 32))
    np.testing.assert_array_equal(radial_distance_map(p, g, 0.5, 90), a(p, 0.5))


def test_bad_input():
    g = Grid(size_px=32, extent_m=8.0)
    rdm = RadialDistanceMap(g, 16)
    with pytest.raises(DataError, match=r"p_occ has shape \(30, 32\)"):
        rdm(np.zeros((30, 32)), 0.5)
    with pytest.raises(DataError, match="threshold"):
        rdm(np.zeros((32, 32)), float("nan"))
    with pytest.raises(DataError, match="outside the grid"):
        RadialDistanceMap(g, 16, (9.0, 0.0))
    with pytest.raises(DataError, match="n_angles"):
        RadialDistanceMap(g, 0)


def test_accepts_torch_tensors():
    torch = pytest.importorskip("torch")
    g = Grid(size_px=32, extent_m=8.0)
    p = torch.zeros(1, 32, 32, requires_grad=True)
    d = RadialDistanceMap(g, 16)(p, 0.5)
    assert d.shape == (1, 16)


def test_target_rdm_ends_at_the_first_cell_that_is_not_free():
    """The target RDM (app and evaluation): unobserved and partial cells end the free space as occupied
    ones do -- only observed-free cells are known drivable."""
    from core.rdm import target_rdm

    g = Grid(size_px=80, extent_m=20.0)
    rdm = RadialDistanceMap(g, 4)  # rays along +x, +y, -x, -y
    t = np.zeros((80, 80), np.uint8)
    r0, c0 = 40, 40  # the cell the rays along +x and +y start in (y = 0 and x = 0 are its edges)
    t[r0, c0 + 20:] = 2  # +x ray: unobserved from 10 m
    t[r0, c0 + 30] = 1  # ... occupied only at 15 m
    t[:r0 - 12, c0] = 3  # +y ray: partial from 6 m
    d = target_rdm(rdm, t)
    occupied_only = rdm((t == 1).astype(np.float32), 0.5)
    assert d[0] == pytest.approx(10.0, abs=0.5) and occupied_only[0] == pytest.approx(15.0, abs=0.5)
    assert d[1] == pytest.approx(6.0, abs=0.5)
    assert d[2] == pytest.approx(occupied_only[2]) and d[2] > 19.0  # all free: the grid's edge
