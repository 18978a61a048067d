"""Ground removal: adjacent-ring slope on a ray-cast sweep, the no-ring fallback, bad input."""

import numpy as np
import pytest

from core.bench.preprocess import make_lidar_sweep
from core.config import FreespaceConfig
from core.errors import DataError
from core.labels import ground_mask, ground_segmentation
from core.types import LidarSweep

CFG = FreespaceConfig()


def _truth(sweep):
    return sweep.xyz[:, 2] < 0.12  # the generator's ground: |z| <= 0.05 undulation + noise; blocks start at z=0


@pytest.mark.parametrize("beams", [32, 128])
def test_slope_method_on_ray_cast_sweep(beams):
    sweep = make_lidar_sweep(beams, n_azimuth=900, seed=beams)
    g = ground_mask(sweep, CFG)
    truth = _truth(sweep)
    assert g.shape == (len(sweep),) and g.dtype == bool
    assert np.mean(g == truth) > 0.97
    # points clearly above the road (car sides, walls) are never ground
    assert not np.any(g & (sweep.xyz[:, 2] > 0.5))


def test_pole_on_flat_ground():
    # hand-made rings: ground rings at growing range, a pole 0.5 m past the last one hit by the upper rings
    az = np.linspace(-np.pi, np.pi, 360, endpoint=False)
    pts, rings = [], []
    for k, r in enumerate([4.0, 5.0, 6.5, 8.0]):
        pts.append(np.c_[r * np.cos(az), r * np.sin(az), np.zeros_like(az)])
        rings.append(np.full(len(az), k))
    for k, z in enumerate([0.3, 0.8, 1.5], start=4):  # pole straight ahead
        pts.append([[8.5, 0.0, z]])
        rings.append([k])
    sweep = LidarSweep(xyz=np.concatenate(pts), intensity=np.zeros(sum(len(p) for p in pts)),
                       ring=np.concatenate(rings))
    g, h = ground_segmentation(sweep, CFG)
    assert g[:-3].all() and not g[-3:].any()
    np.testing.assert_allclose(h[-3:], [0.3, 0.8, 1.5], atol=1e-5)  # height above the last ground ring


def test_sparse_ring_numbering_gives_the_same_mask():
    sweep = make_lidar_sweep(32, n_azimuth=600, seed=7)
    odd = LidarSweep(xyz=sweep.xyz, intensity=sweep.intensity, ring=sweep.ring.astype(np.int32) * 1000)
    np.testing.assert_array_equal(ground_mask(odd, CFG), ground_mask(sweep, CFG))


def test_without_rings_falls_back_to_grid():
    sweep = make_lidar_sweep(32, n_azimuth=900, seed=3, rings=False)
    assert not sweep.has_rings
    g = ground_mask(sweep, CFG)
    assert np.mean(g == _truth(sweep)) > 0.9
    assert not np.any(g & (sweep.xyz[:, 2] > 0.5))


def test_empty_and_nonfinite():
    assert ground_mask(LidarSweep.empty(), CFG).shape == (0,)
    xyz = np.array([[5.0, 0.0, 0.0], [np.nan, 0.0, 0.0], [6.0, np.inf, 0.0]])
    sweep = LidarSweep(xyz=xyz, intensity=np.zeros(3), ring=np.array([0, 1, 2]))
    g = ground_mask(sweep, CFG)
    np.testing.assert_array_equal(g, [True, False, False])


def test_bad_input():
    with pytest.raises(DataError, match="expected a LidarSweep"):
        ground_mask(np.zeros((3, 3)), CFG)
    sweep = LidarSweep(xyz=np.zeros((3, 3)), intensity=np.zeros(3), ring=np.zeros(3))
    sweep.ring = np.zeros(2, np.int16)
    with pytest.raises(DataError, match="ring has shape"):
        ground_mask(sweep, CFG)


@pytest.mark.parametrize("scenario", ["urban", "highway"])
def test_against_the_synthetic_worlds_true_ground(scenario):
    synthetic = pytest.importorskip("core.sources.synthetic")
    from core import geometry

    seq = synthetic.make_sequence(scenario, seed=1, duration_s=1.0, rig="paper8", lidar_beams=32)
    road = getattr(getattr(seq, "world", None), "road", None)
    if road is None or not hasattr(road, "height"):
        pytest.skip("synthetic world does not expose its ground height")
    fr = seq[len(seq) // 2]
    w = geometry.apply(fr.world_from_rig, fr.lidar.xyz.astype(np.float64))
    truth = np.abs(w[:, 2] - road.height(w[:, 0], w[:, 1])) < 0.08
    g = ground_mask(fr.lidar, CFG)
    assert np.mean(g == truth) > 0.9  # measured 0.93-0.96 (32 beams), 0.97-0.99 (128 beams)
    fallback = ground_mask(type(fr.lidar)(xyz=fr.lidar.xyz, intensity=fr.lidar.intensity,
                                          ring=np.full(len(fr.lidar), -1)), CFG)
    assert np.mean(fallback == truth) > 0.8
