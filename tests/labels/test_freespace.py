"""Free-space targets: a scripted wall scene with states known by construction, partial cells,
stamped boxes, drivable clean-up, the reference ray marcher, bad input."""

import numpy as np
import pytest

from core.bench.preprocess import make_lidar_sweep
from core.bench.references import freespace_reference
from core.config import FreespaceConfig, Grid
from core.errors import DataError
from core.labels import FREE, OCCUPIED, PARTIAL, UNOBSERVED, freespace_target, polygon_mask
from core.types import Boxes, LidarSweep

GRID = Grid(size_px=160, extent_m=40.0)  # 0.5 m cells like the paper's free-space head
CFG = FreespaceConfig()


def _cells():
    x, y = np.broadcast_arrays(*GRID.rc_to_xy(np.arange(GRID.size_px)[:, None], np.arange(GRID.size_px)[None, :]))
    return x, y, np.degrees(np.arctan2(y, x))


@pytest.fixture(scope="module")
def wall_scene():
    # a 2.5 m high wall 20 m ahead, 30 m wide, nothing else but ground
    sweep = make_lidar_sweep(64, n_azimuth=1440, seed=1, boxes=[(20.0, 20.4, -15.0, 15.0, 2.5)])
    return sweep, freespace_target(sweep, None, GRID, CFG)


def test_wall_free_before_occupied_at_unobserved_behind(wall_scene):
    _, st = wall_scene
    assert st.shape == (GRID.size_px, GRID.size_px) and st.dtype == np.uint8
    x, y, ang = _cells()
    cone = np.abs(ang) < 30.0  # well inside the wall's +-36.9 degrees
    before = cone & (x > 1.0) & (x < 19.0)
    at = (x > 20.0) & (x < 20.5) & (np.abs(y) < 14.5)
    behind = cone & (x > 21.5)
    assert np.all(st[before] == FREE)
    assert np.all(st[at] == OCCUPIED)
    assert np.all(st[behind] == UNOBSERVED)
    # sideways the LiDAR sees the ground far past 20 m: free there
    side = (np.abs(ang) > 60.0) & (np.abs(ang) < 120.0) & (np.hypot(x, y) < 15.0) & (np.hypot(x, y) > 2.0)
    assert np.mean(st[side] == FREE) > 0.99


def test_partial_cells_on_shadow_edges(wall_scene):
    _, st = wall_scene
    x, y, ang = _cells()
    edge = (x > 21.5) & (np.abs(np.abs(ang) - np.degrees(np.arctan2(15.0, 20.4))) < 1.0)
    assert np.any(st[edge] == PARTIAL)
    assert np.all(np.isin(st, [FREE, OCCUPIED, UNOBSERVED, PARTIAL]))
    # partial only where free and unobserved meet: every partial cell has a non-free neighbour
    pad = np.pad(st, 1, constant_values=UNOBSERVED)
    nb = np.stack([pad[1 + dr:1 + dr + st.shape[0], 1 + dc:1 + dc + st.shape[1]]
                   for dr in (-1, 0, 1) for dc in (-1, 0, 1)])
    part = st == PARTIAL
    assert np.all(np.any(nb[:, part] != FREE, axis=0))


def test_matches_per_point_ray_marching_reference(wall_scene):
    sweep, st = wall_scene
    ref = freespace_reference(sweep, GRID, CFG)
    marched_free = ref == FREE
    # every cell the plain marcher saw through is free or partial here (never unobserved)
    assert np.mean(np.isin(st[marched_free], [FREE, PARTIAL])) > 0.98
    assert np.all(st[ref == OCCUPIED] == OCCUPIED)


def test_boxes_stamped_occupied(wall_scene):
    sweep, _ = wall_scene
    boxes = Boxes(center=[[10.0, -5.0, 0.8], [0, 0, 0], [5, 5, 0]], size=[[4.0, 2.0, 1.5], [0, 0, 0], [np.nan, 1, 1]],
                  yaw=[0.3, 0.0, 0.0], label=[0, 0, 0])
    st = freespace_target(sweep, boxes, GRID, CFG)
    x, y, _ = _cells()
    c, s = np.cos(0.3), np.sin(0.3)
    lx, ly = c * (x - 10) + s * (y + 5), -s * (x - 10) + c * (y + 5)
    inside = (np.abs(lx) <= 2.0) & (np.abs(ly) <= 1.0)
    assert inside.sum() > 20 and np.all(st[inside] == OCCUPIED)


def test_drivable_cleanup(wall_scene):
    sweep, st0 = wall_scene
    road = [np.array([[-30.0, -4.0], [30.0, -4.0], [30.0, 4.0], [-30.0, 4.0]])]
    st = freespace_target(sweep, None, GRID, CFG, drivable=road)
    x, y, _ = _cells()
    inroad = (np.abs(y) < 3.9) & (np.abs(x) < 29.9)
    off = (np.abs(y) > 4.1)
    assert np.all(st[(st0 == FREE) & off] == OCCUPIED)  # free but not drivable
    assert np.all(st[(st0 == FREE) & inroad] == FREE)
    assert np.all(st[st0 == OCCUPIED] == OCCUPIED)
    # behind the wall the LiDAR saw nothing (no reach) -> stays unobserved even inside the road
    assert np.all(st[inroad & (x > 21.5)] == UNOBSERVED)
    off_cfg = FreespaceConfig(use_drivable=False)
    np.testing.assert_array_equal(freespace_target(sweep, None, GRID, off_cfg, drivable=road), st0)


def test_drivable_fills_shadow_within_reach():
    # a car-sized block 10 m ahead; tall buildings far behind it keep the rays' reach long
    sweep = make_lidar_sweep(64, n_azimuth=1440, seed=2, boxes=[(10.0, 14.5, -1.0, 1.0, 1.5), (35.0, 36.0, -30, 30, 10.0)])
    st0 = freespace_target(sweep, None, GRID, CFG)
    x, y, _ = _cells()
    shadow = (x > 16.0) & (x < 30.0) & (np.abs(y) < 0.3)
    assert np.all(st0[shadow] != FREE)
    road = [np.array([[-30.0, -4.0], [34.0, -4.0], [34.0, 4.0], [-30.0, 4.0]])]
    st = freespace_target(sweep, None, GRID, CFG, drivable=road)
    assert np.all(st[shadow] == FREE)


def test_no_rings_and_empty_and_nan():
    sweep = make_lidar_sweep(32, n_azimuth=1440, seed=4, rings=False, boxes=[(20.0, 20.4, -15.0, 15.0, 2.5)])
    st = freespace_target(sweep, None, GRID, CFG)
    x, y, _ = _cells()
    assert np.mean(st[(x > 20.0) & (x < 20.5) & (np.abs(y) < 14.5)] == OCCUPIED) > 0.95
    st = freespace_target(LidarSweep.empty(), None, GRID, CFG)
    assert np.all(st == UNOBSERVED)
    boxes = Boxes(center=[[5.0, 0.0, 0.0]], size=[[4.0, 2.0, 1.5]], yaw=[0.0], label=[0])
    st = freespace_target(LidarSweep.empty(), boxes, GRID, CFG)
    assert np.any(st == OCCUPIED) and np.all(np.isin(st, [UNOBSERVED, OCCUPIED]))
    bad = LidarSweep(xyz=np.full((10, 3), np.nan), intensity=np.zeros(10), ring=np.arange(10))
    assert np.all(freespace_target(bad, None, GRID, CFG) == UNOBSERVED)


def test_polygon_mask_matches_point_in_polygon():
    grid = Grid(size_px=40, extent_m=10.0)
    tri = np.array([[-8.0, -7.0], [9.0, -3.0], [0.5, 8.3]])
    concave = np.array([[-9, -9], [9, -9], [9, 9], [0, 0.2], [-9, 9]], dtype=float)
    for poly in (tri, concave):
        m = polygon_mask([poly], grid)
        x, y = np.broadcast_arrays(*grid.rc_to_xy(np.arange(40)[:, None], np.arange(40)[None, :]))
        ref = np.zeros_like(m)
        for i in range(40):  # plain even-odd ray test per cell
            for j in range(40):
                px, py, inside = x[i, j], y[i, j], False
                for (ax, ay), (bx, by) in zip(poly, np.roll(poly, -1, 0)):
                    if (ay <= py < by) or (by <= py < ay):
                        if px < ax + (py - ay) * (bx - ax) / (by - ay):
                            inside = not inside
                ref[i, j] = inside
        assert np.mean(m == ref) > 0.995  # may differ only for centres exactly on an edge
    # several polygons: their union (overlaps stay inside, not even-odd across polygons)
    a = np.array([[-5.0, -5.0], [5.0, -5.0], [5.0, 5.0], [-5.0, 5.0]])
    b = a + 3.0
    both = polygon_mask([a, b], grid)
    np.testing.assert_array_equal(both, polygon_mask([a], grid) | polygon_mask([b], grid))
    assert both.sum() > polygon_mask([a], grid).sum()


def test_bad_input():
    sweep = make_lidar_sweep(32, n_azimuth=360, seed=5)
    with pytest.raises(DataError, match="partial_min_fraction"):
        freespace_target(sweep, None, GRID, FreespaceConfig(partial_min_fraction=0.9))
    with pytest.raises(DataError, match="n_rays"):
        freespace_target(sweep, None, GRID, FreespaceConfig(n_rays=0))
    with pytest.raises(DataError, match="expects a LidarSweep"):
        freespace_target(np.zeros((5, 3)), None, GRID, CFG)
    with pytest.raises(DataError, match="Boxes or None"):
        freespace_target(sweep, np.zeros((2, 7)), GRID, CFG)
    with pytest.raises(DataError, match="drivable polygon 0"):
        freespace_target(sweep, None, GRID, CFG, drivable=[np.zeros((2, 2))])
