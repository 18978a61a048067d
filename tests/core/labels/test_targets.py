import numpy as np
import pytest

from core.config import Grid
from core.errors import DataError
from core.labels.targets import footprint_pixels, make_targets
from core.types import Boxes

GRID = Grid(size_px=800, extent_m=100.0)  # head grid 200 px at 1 m


def boxes(centers, sizes, yaws, labels):
    c = np.asarray(centers, float)
    return Boxes(center=np.c_[c, np.full(len(c), 0.8)], size=np.asarray(sizes, float),
                 yaw=np.asarray(yaws, float), label=np.asarray(labels))


def brute_force_inside(b, head):
    """Per-pixel reference: pixel centres inside each box footprint."""
    out = []
    for i in range(len(b)):
        hits = set()
        for r in range(head.size_px):
            for c in range(head.size_px):
                x, y = head.rc_to_xy(r, c)
                dx, dy = x - b.center[i, 0], y - b.center[i, 1]
                cs, sn = np.cos(b.yaw[i]), np.sin(b.yaw[i])
                lx, ly = cs * dx + sn * dy, -sn * dx + cs * dy
                if abs(lx) <= b.size[i, 0] / 2 and abs(ly) <= b.size[i, 1] / 2:
                    hits.add((r, c))
        out.append(hits)
    return out


def test_footprint_equals_brute_force():
    rng = np.random.default_rng(0)
    n = 6
    b = boxes(rng.uniform(-20, 20, (n, 2)), np.c_[rng.uniform(2, 8, n), rng.uniform(1, 3, n), np.ones(n)],
              rng.uniform(-np.pi, np.pi, n), rng.integers(0, 3, n))
    head = Grid(size_px=50, extent_m=25.0)
    bi, rr, cc, _ = footprint_pixels(b, head)
    ref = brute_force_inside(b, head)
    for i in range(n):
        got = set(zip(rr[bi == i].tolist(), cc[bi == i].tolist()))
        r0, c0 = (int(np.floor(v)) for v in head.xy_to_rc(b.center[i, 0], b.center[i, 1]))
        assert got == ref[i] | {(r0, c0)}


def test_class_map_regression_and_object_ids():
    b = boxes([[10.3, 5.2], [-20.0, 3.0], [30.0, -30.0]], [[4.5, 1.9, 1.6], [0.6, 0.6, 1.7], [1.8, 0.7, 1.7]],
              [0.3, 0.0, 1.0], [0, 1, 2])
    t = make_targets(b, GRID)
    head = GRID.scaled(4)
    assert t.cls.shape == (200, 200) and t.reg.shape == (6, 200, 200) and t.occ.shape == (400, 400)
    assert (t.occ == 2).all()  # no free-space states given -> unobserved
    for i in range(3):
        m = t.foreground_mask(i)
        assert m.sum() >= 1
        assert (t.cls[m] == b.label[i] + 1).all()
        r, c = np.nonzero(m)
        px, py = head.rc_to_xy(r, c)
        np.testing.assert_allclose(px + t.reg[0, r, c], b.center[i, 0], atol=1e-4)
        np.testing.assert_allclose(py + t.reg[1, r, c], b.center[i, 1], atol=1e-4)
        np.testing.assert_allclose(np.exp(t.reg[2, r, c]), b.size[i, 1], rtol=1e-5)
        np.testing.assert_allclose(np.exp(t.reg[3, r, c]), b.size[i, 0], rtol=1e-5)
        np.testing.assert_allclose(np.arctan2(t.reg[4, r, c], t.reg[5, r, c]), b.yaw[i], atol=1e-5)
    assert t.foreground_mask(0).sum() > 5  # a car covers several 1 m pixels
    assert t.foreground_mask(1).sum() == 1  # a pedestrian gets its centre pixel
    assert (t.cls > 0).sum() == (t.obj >= 0).sum()
    assert (t.reg[:, t.obj < 0] == 0).all()


def test_dropped_and_ignored_labels_become_ignore_regions():
    b = boxes([[10.0, 0.0], [-10.0, 0.0], [0.0, 20.0]], [[4.0, 2.0, 1.6]] * 3, [0.0] * 3, [0, 0, 0])
    b.ignore[2] = True
    t = make_targets(b, GRID, kept=np.array([True, False, True]))
    assert len(t.boxes) == 1
    assert t.obj.max() == 0
    assert t.ignore.sum() >= 2 * 8  # two 4x2 m footprints
    assert not (t.ignore & (t.cls > 0)).any()
    r, c = (int(v) for v in GRID.scaled(4).xy_to_rc(-10.0, 0.0))
    assert t.ignore[r, c] and t.cls[r, c] == 0


def test_overlapping_boxes_split_by_nearest_centre():
    b = boxes([[0.0, 0.0], [3.0, 0.0]], [[5.0, 2.0, 1.6], [5.0, 2.0, 1.6]], [0.0, 0.0], [0, 0])
    t = make_targets(b, GRID)
    head = GRID.scaled(4)
    both = t.obj >= 0
    r, c = np.nonzero(both)
    x, _ = head.rc_to_xy(r, c)
    assert (t.obj[r, c][x < 1.0] == 0).all() and (t.obj[r, c][x > 2.0] == 1).all()


def test_empty_and_bad_inputs():
    t = make_targets(None, GRID)
    assert (t.cls == 0).all() and (t.obj == -1).all() and not t.ignore.any()
    zero = boxes([[0.0, 0.0]], [[0.0, 0.0, 0.0]], [0.0], [0])
    assert len(make_targets(zero, GRID).boxes) == 0  # zero size: not trained on
    with pytest.raises(DataError, match="not divisible by 16"):
        make_targets(None, Grid(size_px=100, extent_m=10.0))
    with pytest.raises(DataError, match="free-space states have shape"):
        make_targets(None, GRID, freespace=np.zeros((200, 200), np.uint8))
    with pytest.raises(DataError, match="kept mask"):
        make_targets(zero, GRID, kept=np.ones(3, bool))
