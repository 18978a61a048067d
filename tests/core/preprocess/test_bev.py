"""Rasterisation: equals a per-point reference (cell borders, outside, NaN), conventions, bad input."""

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from core.bench.references import rasterize_reference
from core.config import FeatureNorm, Grid
from core.errors import DataError
from core.preprocess import rasterize
from core.types import RadarPoints

NORM = FeatureNorm()


def _points(xy, feats=None, age=True):
    xy = np.asarray(xy, dtype=np.float64).reshape(-1, 2)
    n = len(xy)
    rng = np.random.default_rng(n)
    if feats is None:
        feats = rng.uniform(-1.2, 1.2, (6, n)) * np.array([[50], [50], [0.5], [80], [4], [0.6]])
    return RadarPoints(xyz=np.c_[xy, np.zeros(n)], doppler=feats[0], doppler_comp=feats[1], elevation=feats[2],
                       rcs=feats[3], azimuth=feats[4], t=np.zeros(n), sensor=np.zeros(n),
                       age=feats[5] if age else None)


def _per_point(points: RadarPoints, grid: Grid, norm: FeatureNorm, doppler="comp"):
    """Plain Python: one detection at a time."""
    n = grid.size_px
    sums = np.zeros((5, n, n))
    cnt = np.zeros((n, n), np.int64)
    for i in range(len(points)):
        x, y = float(points.xyz[i, 0]), float(points.xyz[i, 1])
        if not (math.isfinite(x) and math.isfinite(y)):
            continue
        r = math.floor((grid.extent_m - y) / grid.res)
        c = math.floor((x + grid.extent_m) / grid.res)
        if not (0 <= r < n and 0 <= c < n):
            continue
        dop = points.doppler_comp[i] if doppler == "comp" else points.doppler[i]
        age = 0.0 if points.age is None else points.age[i]
        vals = [dop, points.elevation[i], points.rcs[i], points.azimuth[i], age]
        for k, (name, v) in enumerate(zip(("doppler", "elevation", "rcs", "azimuth", "age"), vals)):
            lo, hi = getattr(norm, name)
            u = (float(v) - lo) / (hi - lo)
            u = 0.0 if math.isnan(u) else min(max(u, 0.0), 1.0)
            sums[k, r, c] += u
        cnt[r, c] += 1
    mean = np.where(cnt > 0, sums / np.maximum(cnt, 1), 0.0)
    return mean, cnt


coord = st.one_of(
    st.integers(-2, 28).map(lambda k: ("border", k)),  # exactly on a cell border (k * res), also past the edge
    st.floats(-1.3, 1.3).map(lambda u: ("frac", u)),  # anywhere incl. outside the grid
    st.sampled_from([("val", float("nan")), ("val", float("inf")), ("val", -float("inf"))]),
)


def _coord(spec, grid):
    kind, v = spec
    if kind == "border":
        return -grid.extent_m + v * grid.res
    if kind == "frac":
        return v * grid.extent_m
    return v


@settings(max_examples=60, deadline=None)
@given(size=st.sampled_from([1, 3, 7, 12, 16, 25]), extent=st.sampled_from([1.0, 2.5, 10.0, 100.0]),
       xs=st.lists(st.tuples(coord, coord), min_size=0, max_size=60), raw=st.booleans())
def test_equals_per_point_reference(size, extent, xs, raw):
    grid = Grid(size_px=size, extent_m=extent)
    xy = [(_coord(a, grid), _coord(b, grid)) for a, b in xs]
    pts = _points(np.array(xy, dtype=np.float64).reshape(-1, 2))
    dop = "raw" if raw else "comp"
    feats, count = rasterize(pts, grid, NORM, doppler=dop)
    ref, ref_cnt = _per_point(pts, grid, NORM, doppler=dop)
    assert feats.shape == (5, size, size) and feats.dtype == np.float32
    assert count.shape == (size, size) and count.dtype == np.int32
    np.testing.assert_array_equal(count, ref_cnt)
    np.testing.assert_allclose(feats, ref, atol=1e-6)
    f2, c2 = rasterize_reference(pts, grid, NORM, doppler=dop)  # the np.add.at benchmark reference too
    np.testing.assert_array_equal(c2, count)
    np.testing.assert_allclose(f2, feats, atol=1e-6)


def test_pixel_convention_and_mean():
    grid = Grid(size_px=8, extent_m=4.0)  # 1 m pixels
    x, y = grid.rc_to_xy(2, 5)  # centre of row 2, col 5
    feats = np.zeros((6, 3))
    feats[3] = [-60.0, 40.0, -10.0]  # rcs: 0, 1, 0.5 after normalisation -> mean 0.5
    pts = _points([[x, y], [x + 0.4, y - 0.4], [x - 0.5, y + 0.5]], feats=feats)
    f, c = rasterize(pts, grid, NORM)
    assert c[2, 5] == 3 and c.sum() == 3
    assert f[2, 2, 5] == pytest.approx(0.5)
    # border: x = -extent + 5 m belongs to column 5; y = extent - 2 m belongs to row 2
    f, c = rasterize(_points([[-4.0 + 5, 4.0 - 2]]), grid, NORM)
    assert c[2, 5] == 1
    # right / bottom edges are outside, left / top edges inside
    f, c = rasterize(_points([[4.0, 0.0], [0.0, -4.0], [-4.0, 4.0]]), grid, NORM)
    assert c.sum() == 1 and c[0, 0] == 1


def test_empty_pixels_zero_and_out_of_spec_clipped():
    grid = Grid(size_px=4, extent_m=2.0)
    feats = np.array([[1e3], [-1e3], [np.nan], [np.inf], [-np.inf], [0.25]])
    f, c = rasterize(_points([[0.1, 0.1]], feats=feats), grid, NORM)
    r, col = 1, 2
    np.testing.assert_allclose(f[:, r, col], [0.0, 0.0, 1.0, 0.0, 0.5])  # doppler_comp -1e3 -> 0; nan elev -> 0
    mask = np.ones((4, 4), bool)
    mask[r, col] = False
    assert np.all(f[:, mask] == 0) and c[r, col] == 1


def test_missing_age_counts_as_zero_and_empty_input():
    grid = Grid(size_px=4, extent_m=2.0)
    f, c = rasterize(_points([[0.1, 0.1]], age=False), grid, NORM)
    assert f[4].max() == 0.0 and c.sum() == 1
    f, c = rasterize(RadarPoints.empty(), grid, NORM)
    assert f.shape == (5, 4, 4) and not f.any() and not c.any()


def test_bad_input():
    grid = Grid(size_px=4, extent_m=2.0)
    pts = _points([[0.0, 0.0]])
    with pytest.raises(DataError, match="doppler must be"):
        rasterize(pts, grid, NORM, doppler="measured")
    bad = _points([[0.0, 0.0], [1.0, 1.0]])
    bad.rcs = np.zeros(3, np.float32)
    with pytest.raises(DataError, match="RadarPoints.rcs has shape"):
        rasterize(bad, grid, NORM)
    with pytest.raises(DataError, match="norm.rcs"):
        rasterize(pts, grid, FeatureNorm(rcs=(5.0, 5.0)))
    with pytest.raises(DataError, match="expects RadarPoints"):
        rasterize(np.zeros((3, 3)), grid, NORM)
