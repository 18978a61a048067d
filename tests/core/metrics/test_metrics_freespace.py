"""Free-space metrics on crafted maps with values worked out by hand."""

import math

import numpy as np
import pytest

from core.config import EvalConfig, Grid
from core.metrics.freespace import FreespaceEvaluator, evaluate, occnet_box_mask, rdm_iou
from core.rdm import RadialDistanceMap

CFG = EvalConfig(rdm_angles=90)


def test_free_region_accuracy_and_iou_on_observed_cells():
    g = Grid(size_px=8, extent_m=4.0)
    t = np.zeros((8, 8), np.uint8)
    t[:, 4:] = 1  # occupied right half
    t[0, :] = 2  # unobserved row: not counted
    t[7, :] = 3  # partial row: not counted
    p = np.full((8, 8), 0.9, np.float32)
    p[:, :6] = 0.1  # predicted free: columns 0..5
    p[0, :] = 0.0  # whatever is predicted on unobserved cells is ignored
    p[7, 6:] = 0.0
    r = evaluate([p], [t], CFG, grid=g, rdm_factory=RadialDistanceMap)
    # 6 observed rows: target free 6*4 = 24, predicted free 6*6 = 36, intersection 24
    assert r["iou"] == pytest.approx(24 / 36)
    assert r["accuracy"] == pytest.approx((48 - 12) / 48)
    assert r["n_observed_cells"] == 48


def test_free_threshold_is_strict():
    g = Grid(size_px=4, extent_m=2.0)
    t = np.zeros((4, 4), np.uint8)
    p = np.full((4, 4), 0.4, np.float32)  # exactly the threshold: not free
    r = evaluate([p], [t], CFG, grid=g, rdm_factory=RadialDistanceMap)
    assert r["accuracy"] == 0.0 and r["iou"] == 0.0
    r = evaluate([p - 1e-3], [t], CFG, grid=g, rdm_factory=RadialDistanceMap)
    assert r["accuracy"] == 1.0 and r["iou"] == 1.0


def test_counts_accumulate_over_frames():
    g = Grid(size_px=4, extent_m=2.0)
    t1 = np.zeros((4, 4), np.uint8)
    t2 = np.ones((4, 4), np.uint8)
    p = np.zeros((4, 4), np.float32)  # all free
    r = evaluate([p, p], [t1, t2], CFG, grid=g, rdm_factory=RadialDistanceMap)
    assert r["accuracy"] == pytest.approx(0.5)
    assert r["iou"] == pytest.approx(16 / 32)
    assert r["n_frames"] == 2


def test_rdm_iou_of_sectors():
    assert rdm_iou(np.array([1.0, 2.0]), np.array([2.0, 2.0])) == pytest.approx(5 / 8)
    assert math.isnan(rdm_iou(np.zeros(3), np.zeros(3)))


def test_rdm_mae_and_iou_on_discs():
    g = Grid(size_px=80, extent_m=20.0)  # 0.5 m cells
    x, y = g.rc_to_xy(*np.meshgrid(np.arange(80), np.arange(80), indexing="ij"))
    rad = np.hypot(x, y)
    t = np.where(rad < 10.0, 0, 1).astype(np.uint8)  # free disc of 10 m
    p = np.where(rad < 6.0, 0.0, 1.0).astype(np.float32)  # predicted 6 m
    r = evaluate([p], [t], CFG, grid=g, rdm_factory=RadialDistanceMap)
    assert r["rdm_mae"] == pytest.approx(4.0, abs=0.5)
    assert r["rdm_iou"] == pytest.approx(36 / 100, abs=0.05)
    by = r["rdm_error_by_angle"]
    assert len(by["mae_m"]) == 90 and len(by["angles_rad"]) == 90
    assert np.mean(by["bias_m"]) == pytest.approx(-4.0, abs=0.5)  # prediction short
    # a perfect prediction: zero error, IoU 1
    r = evaluate([t.astype(np.float32)], [t], CFG, grid=g, rdm_factory=RadialDistanceMap)
    assert r["rdm_mae"] == pytest.approx(0.0, abs=1e-6) and r["rdm_iou"] == pytest.approx(1.0)


def test_unobserved_target_ends_the_target_rdm():
    g = Grid(size_px=40, extent_m=10.0)
    x, y = g.rc_to_xy(*np.meshgrid(np.arange(40), np.arange(40), indexing="ij"))
    t = np.where(np.hypot(x, y) < 4.0, 0, 2).astype(np.uint8)  # free, then unobserved
    p = np.where(np.hypot(x, y) < 8.0, 0.0, 1.0).astype(np.float32)  # predicted free out to 8 m
    r = evaluate([p], [t], CFG, grid=g, rdm_factory=RadialDistanceMap)
    assert r["rdm_mae"] == pytest.approx(4.0, abs=0.5)  # the target's free space ends at 4 m


def test_occnet_box_mask():
    m = occnet_box_mask(Grid(size_px=20, extent_m=10.0), (5.0, 2.0))
    assert m.sum() == 20  # x centres 0.5..4.5 (5 columns) by y centres -1.5..1.5 (4 rows)
    assert m[8:12, 10:15].all()


def test_occnet_three_class_iou_partial_counts_as_unobserved():
    g = Grid(size_px=20, extent_m=10.0)
    cfg = EvalConfig(rdm_angles=36, occnet_box_m=(5.0, 2.0))
    t = np.full((20, 20), 1, np.uint8)
    p = np.full((20, 20), 0.9, np.float32)
    rows = slice(8, 12)
    t[rows, 10:12] = 0  # free
    t[rows, 12:14] = 1  # occupied
    t[rows, 14] = 3  # partial -> unobserved
    p[rows, 10:13] = 0.1  # free (one column too many)
    p[rows, 13] = 0.9  # occupied
    p[rows, 14] = 0.5  # unobserved
    r = evaluate([p], [t], cfg, grid=g, rdm_factory=RadialDistanceMap)["occnet"]
    assert r["free"] == pytest.approx(8 / 12)
    assert r["occupied"] == pytest.approx(4 / 8)
    assert r["unobserved"] == pytest.approx(1.0)
    assert r["miou"] == pytest.approx((8 / 12 + 0.5 + 1.0) / 3)


def test_empty_and_mismatched_inputs():
    r = evaluate([], [], CFG, rdm_factory=RadialDistanceMap)
    assert math.isnan(r["accuracy"]) and math.isnan(r["rdm_mae"]) and math.isnan(r["occnet"]["miou"])
    ev = FreespaceEvaluator(CFG, rdm_factory=RadialDistanceMap)
    with pytest.raises(ValueError, match="differ in shape"):
        ev.process(np.zeros((4, 4)), np.zeros((8, 8), np.uint8))
    with pytest.raises(ValueError, match="targets"):
        evaluate([np.zeros((4, 4))], [], CFG)
