"""core.sweep.evidence: points in labels, what the RCS cut removes per class, counts per label, p_occ."""

import numpy as np

from core.sweep.evidence import count_evidence, p_occ_evidence, points_in_labels, rcs_evidence
from core.types import Boxes


def _boxes():
    # a car at (10, 0) heading +y (length along y), a pedestrian at (0, 5)
    return Boxes(center=np.array([[10, 0, 0], [0, 5, 0]], np.float32), size=np.array([[4, 2, 1.5], [1, 1, 1.8]], np.float32),
                 yaw=np.array([np.pi / 2, 0], np.float32), label=np.array([0, 1], np.int8))


def test_points_in_labels_respects_heading_and_margin():
    xy = np.array([[10, 1.9], [11.5, 0], [0.2, 5.2], [30, 30], [10, 2.2]])
    assert points_in_labels(xy, _boxes()).tolist() == [0, -1, 1, -1, -1]
    assert points_in_labels(xy, _boxes(), margin_m=0.3).tolist() == [0, -1, 1, -1, 0]
    assert points_in_labels(np.zeros((0, 2)), _boxes()).tolist() == []


def test_rcs_evidence_counts_what_the_cut_removes():
    rcs = np.array([-50.0, -35.0, -20.0, 5.0, -45.0, -100.0])
    lc = np.array([0, 0, 1, 1, 1, -1])
    ev = rcs_evidence(rcs, lc, -40.0)
    assert ev["removed"] == 3 and ev["removed_in_labels"] == {"vehicle": 1, "pedestrian": 1, "cyclist": 0}
    assert ev["counts"].sum() == 6 and ev["counts_in_labels"].sum() == 5  # -100 lands in the first bin
    moved = rcs_evidence(rcs, lc, -10.0)
    assert moved["removed_in_labels"]["pedestrian"] == 2 and moved["cutoff"] == -10.0


def test_count_and_p_occ_evidence():
    ev = count_evidence(np.array([0, 3, 4, 10, 1]), np.array([5, 20, 30, 60, 90.0]), 4, 70.0)
    assert ev["within"] == 4 and ev["beyond"] == 1 and ev["below"] == 2 and ev["counts"].sum() == 4
    assert ev["counts"][3] == 1  # bin centred on 3 detections
    p = p_occ_evidence(np.array([[0.1, 0.6], [0.5, 0.9]]), 0.5)
    assert p["above"] == 3 and p["counts"].sum() == 4


def test_points_in_labels_matches_every_pair_tested():
    """The x-range pruning gives what testing every (label, point) pair gives: first label wins."""
    rng = np.random.default_rng(3)
    m, n = 60, 3000
    boxes = Boxes(center=np.c_[rng.uniform(-30, 30, (m, 2)), np.zeros(m)].astype(np.float32),
                  size=rng.uniform(0.5, 12, (m, 3)).astype(np.float32), yaw=rng.uniform(-4, 4, m).astype(np.float32),
                  label=rng.integers(0, 3, m).astype(np.int8))
    xy = rng.uniform(-35, 35, (n, 2))
    for margin in (0.0, 1.5):
        d = xy[None] - boxes.center[None, :, :2].transpose(1, 0, 2)  # (M,N,2)
        c, s = np.cos(boxes.yaw)[:, None], np.sin(boxes.yaw)[:, None]
        inside = ((np.abs(d[..., 0] * c + d[..., 1] * s) <= boxes.size[:, :1] / 2 + margin)
                  & (np.abs(-d[..., 0] * s + d[..., 1] * c) <= boxes.size[:, 1:2] / 2 + margin))
        want = np.where(inside.any(0), boxes.label[inside.argmax(0)], -1)
        got = points_in_labels(xy, boxes, margin_m=margin)
        assert (got == want).all() and (got >= 0).sum() > 100
