"""One synthetic frame end to end: accumulate -> rasterize, propagate, freespace_target, RDM."""

import numpy as np
import pytest

from core.config import AccumConfig, FeatureNorm, FreespaceConfig, Grid, LabelConfig
from core.geometry import points_in_boxes
from core.labels import FREE, OCCUPIED, Reason, freespace_target, propagate
from core.labels.freespace import box_mask
from core.preprocess import accumulate, accumulate_all, rasterize
from core.rdm import RadialDistanceMap

synthetic = pytest.importorskip("core.sources.synthetic")


@pytest.fixture(scope="module")
def frame():
    seq = synthetic.make_sequence("urban", seed=3, duration_s=1.5, rig="paper8", lidar_beams=32)
    i = len(seq) - 1
    return seq, i


def test_accumulate_and_rasterize(frame):
    seq, i = frame
    cfg = AccumConfig()
    allp, kept = accumulate_all(seq, i, cfg)
    pts = accumulate(seq, i, cfg)
    assert len(pts) == kept.sum() > 100
    assert np.all((pts.age >= 0) & (pts.age < cfg.window_s))
    assert np.all(pts.rcs >= cfg.rcs_min_dbsm) and np.all(allp.rcs[~kept] < cfg.rcs_min_dbsm)
    assert set(np.unique(pts.sensor)) <= set(seq.radar_sensors)
    feats, count = rasterize(pts, Grid(), FeatureNorm())
    inside = np.all(np.abs(pts.xyz[:, :2]) < 100.0, axis=1)
    assert count.sum() == inside.sum()
    assert feats.min() >= 0.0 and feats.max() <= 1.0


def test_propagate_counts_and_clean_up(frame):
    seq, i = frame
    fr = seq[i]
    pts = accumulate(seq, i, AccumConfig())
    cfg = LabelConfig()
    p = propagate(fr.boxes, pts, cfg)
    ref = points_in_boxes(pts.xyz, fr.boxes.center, fr.boxes.size, fr.boxes.yaw, use_z=False,
                          margin=cfg.box_margin_m).sum(1)
    np.testing.assert_array_equal(p.radar_count, ref)
    near = np.hypot(fr.boxes.center[:, 0], fr.boxes.center[:, 1]) <= cfg.filter_range_m
    assert np.all(p.radar_count[p.kept & near] >= cfg.min_radar_points)
    assert np.all(p.reason[~near] == Reason.KEPT_FAR)


def test_freespace_and_rdm(frame):
    seq, i = frame
    fr = seq[i]
    head = Grid().scaled(2)
    st = freespace_target(fr.lidar, fr.boxes, head, FreespaceConfig(), drivable=fr.drivable)
    assert st.shape == (head.size_px, head.size_px) and st.dtype == np.uint8
    assert np.all(st[box_mask(fr.boxes, head)] == OCCUPIED)
    c = head.size_px // 2
    assert np.mean(st[c - 4:c + 4, c - 4:c + 4] == FREE) > 0.5  # around the ego the road is seen free
    d = RadialDistanceMap(head, 360)((st == OCCUPIED).astype(np.float32), 0.5)
    assert d.shape == (360,) and np.all(d >= 0) and np.all(d <= 100 * np.sqrt(2))
