"""Label propagation: counts equal brute force, reason codes, motion over dt, bad input."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from core.config import LabelConfig
from core.errors import DataError
from core.geometry import points_in_boxes
from core.labels import Reason, closest_label_frame, propagate
from core.labels.propagate import count_in_boxes
from core.types import Boxes, RadarPoints


def _boxes(center, size, yaw, velocity=None, ignore=None):
    center = np.asarray(center, dtype=np.float64).reshape(-1, 3)
    m = len(center)
    return Boxes(center=center, size=np.asarray(size, dtype=np.float64).reshape(-1, 3), yaw=np.asarray(yaw).reshape(-1),
                 label=np.zeros(m), velocity=velocity, ignore=ignore)


def _radar(xy):
    xy = np.asarray(xy, dtype=np.float64).reshape(-1, 2)
    n = len(xy)
    z = np.zeros(n)
    return RadarPoints(xyz=np.c_[xy, np.full(n, 0.5)], doppler=z, doppler_comp=z, rcs=z, azimuth=z, elevation=z,
                       t=z, sensor=z)


@settings(max_examples=50, deadline=None)
@given(seed=st.integers(0, 2**31 - 1), n=st.integers(0, 400), m=st.integers(0, 25),
       margin=st.sampled_from([0.0, 0.25, 1.0]), spread=st.sampled_from([3.0, 30.0, 200.0]))
def test_counts_equal_brute_force(seed, n, m, margin, spread):
    rng = np.random.default_rng(seed)
    xy = rng.uniform(-spread, spread, (n, 2))
    if n:  # some points exactly on box edges and corners
        xy[: n // 4] = np.round(xy[: n // 4])
    center = np.c_[rng.uniform(-spread, spread, (m, 2)), rng.uniform(-1, 1, m)]
    center[: m // 2, :2] = np.round(center[: m // 2, :2])
    size = np.c_[rng.choice([0.5, 1.0, 2.0, 4.6, 17.0], (m, 2)), np.ones(m)]
    yaw = np.where(rng.random(m) < 0.3, 0.0, rng.uniform(-np.pi, np.pi, m))
    got = count_in_boxes(xy, center, size, yaw, margin=margin)
    pts = np.c_[xy, np.zeros(n)]
    ref = points_in_boxes(pts, center, size, yaw, use_z=False, margin=margin).sum(1)
    np.testing.assert_array_equal(got, ref)
    prop = propagate(_boxes(center, size, yaw), _radar(xy), LabelConfig(box_margin_m=margin))
    np.testing.assert_array_equal(prop.radar_count, ref)


def test_reason_codes_and_kept():
    cfg = LabelConfig()  # 4 detections within 70 m
    centers = [[10, 0, 0], [20, 0, 0], [80, 0, 0], [30, 0, 0], [40, 0, 0], [50, 0, 0], [-60, 0, 0]]
    sizes = [[4, 2, 1.5], [4, 2, 1.5], [4, 2, 1.5], [4, 2, 1.5], [0, 2, 1.5], [np.nan, 2, 1.5], [4, 2, 1.5]]
    ignore = [False, False, False, True, False, False, False]
    boxes = _boxes(centers, sizes, np.zeros(7), ignore=ignore)
    xy = [[10, 0]] * 4 + [[20, 0]] * 3 + [[30, 0]] * 9 + [[40, 0]] * 9 + [[-60, 0]] * 4
    p = propagate(boxes, _radar(xy), cfg)
    assert p.reason.dtype == np.uint8 and p.radar_count.dtype == np.int32
    assert list(p.reason) == [Reason.KEPT, Reason.TOO_FEW, Reason.KEPT_FAR, Reason.IGNORED, Reason.INVALID,
                              Reason.INVALID, Reason.KEPT]
    np.testing.assert_array_equal(p.kept, [True, False, True, False, False, False, True])
    np.testing.assert_array_equal(p.radar_count, [4, 3, 0, 9, 0, 0, 4])
    assert p.summary()["INVALID"] == 2
    kb = p.kept_boxes
    assert len(kb) == 3 and list(kb.num_radar_pts) == [4, 0, 4]


def test_labels_move_by_velocity_over_dt():
    boxes = _boxes([[10, 0, 0]], [[2, 2, 1]], [0.0], velocity=[[20.0, -5.0]])
    xy = [[12.0, -0.5]] * 5  # where the box is 0.1 s later
    cfg = LabelConfig(box_margin_m=0.0)
    p0 = propagate(boxes, _radar(xy), cfg, dt=0.0)
    p1 = propagate(boxes, _radar(xy), cfg, dt=0.1)
    np.testing.assert_allclose(p1.boxes_moved.center[0], [12.0, -0.5, 0.0], atol=1e-5)
    assert p0.radar_count[0] == 0 and p1.radar_count[0] == 5 and p1.kept[0]
    np.testing.assert_allclose(boxes.center[0], [10, 0, 0])  # input untouched


def test_margin_counts_detections_just_outside():
    boxes = _boxes([[0, 0, 0]], [[2, 2, 1]], [0.0])
    xy = [[1.2, 0.0]] * 4
    assert propagate(boxes, _radar(xy), LabelConfig(box_margin_m=0.0)).radar_count[0] == 0
    assert propagate(boxes, _radar(xy), LabelConfig(box_margin_m=0.25)).radar_count[0] == 4


def test_empty_and_nonfinite_inputs():
    p = propagate(Boxes.empty(), _radar([[1, 2]]))
    assert p.kept.shape == (0,) and p.reason.shape == (0,)
    p = propagate(None, _radar([[1, 2]]))  # unlabelled frame
    assert len(p) == 0 and len(p.boxes_moved) == 0
    boxes = _boxes([[5, 0, 0]], [[4, 2, 1]], [0.0])
    p = propagate(boxes, RadarPoints.empty())
    assert p.radar_count[0] == 0 and p.reason[0] == Reason.TOO_FEW
    p = propagate(boxes, _radar([[np.nan, 0], [5, np.inf], [5, 0]]))
    assert p.radar_count[0] == 1
    p = propagate(boxes, np.array([[5.0, 0.0, 1.0]] * 4))  # a plain (N,3) array works too
    assert p.kept[0]


def test_bad_input():
    boxes = _boxes([[5, 0, 0]], [[4, 2, 1]], [0.0])
    with pytest.raises(DataError, match="max_time_gap_s"):
        propagate(boxes, _radar([[5, 0]]), LabelConfig(max_time_gap_s=0.2), dt=0.5)
    with pytest.raises(DataError, match="not finite"):
        propagate(boxes, _radar([[5, 0]]), dt=float("nan"))
    with pytest.raises(DataError, match="radar points must be"):
        propagate(boxes, np.zeros((4,)))
    with pytest.raises(DataError, match="expects Boxes"):
        propagate(np.zeros((1, 7)), _radar([[5, 0]]))


def test_closest_label_frame():
    times = np.array([0.0, 0.1, 0.2, 0.3])
    assert closest_label_frame(times, 0.14) == 1
    assert closest_label_frame(times, 0.16) == 2
    assert closest_label_frame(times, -5.0) == 0
    assert closest_label_frame(np.zeros(0), 1.0) == -1
    with pytest.raises(DataError, match="not finite"):
        closest_label_frame(times, float("nan"))


def test_labels_for_picks_the_closest_labelled_frame():
    from core.labels.propagate import labels_for
    from core.types import Frame, LidarSweep, MemorySequence

    b = _boxes([[5, 0, 0]], [[4, 2, 1]], [0.0])
    frames = [Frame(index=k, t=0.1 * k, world_from_rig=np.eye(4), lidar=LidarSweep.empty(),
                    boxes=b if k in (0, 3) else None) for k in range(5)]
    seq = MemorySequence(name="s", sensors=[], radar=RadarPoints.empty(), frames=frames,
                         pose_times=np.zeros(1), pose_matrices=np.eye(4)[None])
    boxes, dt = labels_for(seq, 0.22)
    assert boxes is b and dt == pytest.approx(0.22 - 0.3)
    boxes, dt = labels_for(seq, 0.22, max_gap_s=0.05)
    assert boxes is None and dt == 0.0
