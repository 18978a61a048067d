"""Detection metrics on small crafted cases, against values worked out by hand."""

import math

import numpy as np
import pytest

from core.config import EvalConfig
from core.metrics.detection import DetectionEvaluator, average_precision, evaluate, match_frame
from core.types import Boxes


def boxes(xy, label=0, score=None, ignore=None):
    xy = np.asarray(xy, float).reshape(-1, 2)
    n = len(xy)
    lab = np.broadcast_to(np.asarray(label), (n,)).copy()
    return Boxes(center=np.c_[xy, np.zeros(n)], size=np.tile([4.0, 2.0, 1.5], (n, 1)), yaw=np.zeros(n),
                 label=lab, score=None if score is None else np.asarray(score, float),
                 ignore=None if ignore is None else np.asarray(ignore, bool))


def ap_by_hand(levels):
    """levels: list of (last recall index reached, precision) pieces over 101 recall points.

    Written out independently of the module: value at recall point k (k/100) is given per piece,
    AP = sum over k in 11..100 of max(p_k - 0.1, 0) / 90 / 0.9.
    """
    p = np.zeros(101)
    lo = 0
    for hi, prec in levels:
        p[lo:hi + 1] = prec
        lo = hi + 1
    return float(sum(max(v - 0.1, 0.0) for v in p[11:]) / 90 / 0.9)


def test_one_miss_one_false_positive_hand_value():
    # two vehicles at 5 m and 20 m; a confident hit on the first, a weaker FP far away, the second missed
    gts = [boxes([[5, 0], [20, 0]])]
    preds = [boxes([[5.1, 0], [50, 30]], score=[0.9, 0.8])]
    res = evaluate(preds, gts, EvalConfig())
    # curve points: (recall .5, precision 1) then (recall .5, precision .5). np.interp with the repeated
    # recall value returns the later point at exactly 0.5 -> p = 1 on recall 0..0.49, 0.5 at 0.50, 0 above.
    expected = ap_by_hand([(49, 1.0), (50, 0.5)])
    assert expected == pytest.approx((39 * 0.9 + 0.4) / 90 / 0.9)
    for t in (0.5, 1.0, 2.0, 4.0):
        assert res["ap_by_threshold"]["vehicle"][t] == pytest.approx(expected)
    assert res["ap"]["vehicle"] == pytest.approx(expected)
    assert math.isnan(res["ap"]["pedestrian"]) and math.isnan(res["ap"]["cyclist"])


def test_threshold_is_strict_and_ap_means_over_thresholds():
    # the only prediction is exactly 1.0 m off: FP at 0.5 and 1.0 (strictly below), TP at 2 and 4
    res = evaluate([boxes([[11, 0]], score=[0.7])], [boxes([[10, 0]])], EvalConfig())
    by = res["ap_by_threshold"]["vehicle"]
    assert by[0.5] == 0.0 and by[1.0] == 0.0
    assert by[2.0] == pytest.approx(1.0) and by[4.0] == pytest.approx(1.0)
    assert res["ap"]["vehicle"] == pytest.approx(0.5)


def test_ties_in_score_form_one_step_independent_of_order():
    gts = [boxes([[5, 0], [20, 0]])]
    a = boxes([[5, 0], [60, 10]], score=[0.5, 0.5])
    b = boxes([[60, 10], [5, 0]], score=[0.5, 0.5])
    ra, rb = evaluate([a], gts), evaluate([b], gts)
    # one curve point (recall .5, precision .5) for both orders
    expected = ap_by_hand([(50, 0.5)])
    assert expected == pytest.approx(40 * 0.4 / 90 / 0.9)
    assert ra["ap"]["vehicle"] == pytest.approx(expected)
    assert rb["ap"]["vehicle"] == pytest.approx(expected)


def test_greedy_highest_score_first_takes_the_label():
    # two predictions near one label: the higher score wins even though the other is closer
    st, mg = match_frame(np.array([[10.0, 0.3], [10.0, 0.05]]), np.array([0.9, 0.6]),
                         np.array([[10.0, 0.0]]), np.array([False]), np.array([0.5, 1.0]))
    assert st.tolist() == [[1, 0], [1, 0]]
    assert mg.tolist() == [[0, -1], [0, -1]]


def test_perfect_detection_is_ap_one_and_classes_do_not_mix():
    gts = [boxes([[5, 0], [30, 3]], label=[0, 1])]
    preds = [boxes([[5, 0], [30, 3], [30, 3]], label=[0, 1, 2], score=[0.9, 0.8, 0.7])]
    res = evaluate(preds, gts)
    assert res["ap"]["vehicle"] == pytest.approx(1.0)
    assert res["ap"]["pedestrian"] == pytest.approx(1.0)
    assert math.isnan(res["ap"]["cyclist"])  # no cyclist labels
    assert res["counts"]["cyclist"]["25-40"]["fp"] == 1


def test_fscore_binning_miss_at_12m_and_false_positive_at_30m():
    gts = [boxes([[12, 0], [5, 1]])]  # miss at 12 m, hit at ~5 m
    preds = [boxes([[5, 1], [0, 30]], score=[0.9, 0.8])]  # TP, FP at 30 m
    res = evaluate(preds, gts, EvalConfig())
    c = res["counts"]["vehicle"]
    assert c["10-25"] == {"tp": 0, "fp": 0, "fn": 1}
    assert c["25-40"] == {"tp": 0, "fp": 1, "fn": 0}
    assert c["0-10"] == {"tp": 1, "fp": 0, "fn": 0}
    assert res["fscore"]["vehicle"]["0-10"] == pytest.approx(1.0)
    assert res["fscore"]["vehicle"]["10-25"] == 0.0
    assert res["recall"]["vehicle"]["10-25"] == 0.0
    assert math.isnan(res["precision"]["vehicle"]["10-25"])  # no prediction in that bin
    assert res["precision"]["vehicle"]["25-40"] == 0.0
    assert math.isnan(res["fscore"]["vehicle"]["70-100"])


def test_tp_binned_by_label_distance_not_prediction():
    # label at 9.5 m, prediction at 10.5 m (1 m off, inside the 2 m F-score threshold)
    res = evaluate([boxes([[10.5, 0]], score=[0.9])], [boxes([[9.5, 0]])])
    assert res["counts"]["vehicle"]["0-10"]["tp"] == 1
    assert res["counts"]["vehicle"]["10-25"] == {"tp": 0, "fp": 0, "fn": 0}


def test_ignored_labels_are_neither_misses_nor_false_positives():
    gts = [boxes([[10, 0], [30, 0]], ignore=[False, True])]
    preds = [boxes([[10, 0], [30.2, 0], [30.1, 0]], score=[0.9, 0.8, 0.7])]
    res = evaluate(preds, gts)
    assert res["ap"]["vehicle"] == pytest.approx(1.0)
    assert res["n_labels"]["vehicle"] == 1
    assert res["counts"]["vehicle"]["25-40"] == {"tp": 0, "fp": 0, "fn": 0}
    # without the ignore mark the second label is hit once and the third prediction is a FP
    res2 = evaluate(preds, [boxes([[10, 0], [30, 0]])])
    assert res2["counts"]["vehicle"]["25-40"] == {"tp": 1, "fp": 1, "fn": 0}


def test_empty_inputs_do_not_crash():
    res = evaluate([], [])
    assert all(math.isnan(v) for v in res["ap"].values())
    res = evaluate([Boxes.empty()], [boxes([[3, 0]])])
    assert res["ap"]["vehicle"] == 0.0
    assert res["counts"]["vehicle"]["0-10"]["fn"] == 1
    res = evaluate([boxes([[3, 0]], score=[0.5])], [Boxes.empty()])
    assert math.isnan(res["ap"]["vehicle"]) and res["fscore"]["vehicle"]["0-10"] == 0.0
    with pytest.raises(ValueError, match="prediction frames"):
        evaluate([Boxes.empty()], [])


def test_streaming_equals_batch_and_matching_is_per_frame():
    rng = np.random.default_rng(0)
    preds, gts = [], []
    for _ in range(6):
        g = rng.uniform(-60, 60, (8, 2))
        p = np.r_[g[:5] + rng.normal(0, 0.7, (5, 2)), rng.uniform(-60, 60, (4, 2))]
        gts.append(boxes(g, label=rng.integers(0, 3, 8)))
        preds.append(boxes(p, label=np.r_[gts[-1].label[:5], rng.integers(0, 3, 4)], score=rng.uniform(0, 1, 9)))
    batch = evaluate(preds, gts)
    ev = DetectionEvaluator(EvalConfig())
    for p, g in zip(preds, gts):
        ev.process(p, g)
    stream = ev.evaluate()
    np.testing.assert_equal(batch["ap"], stream["ap"])
    # one frame's prediction cannot match another frame's label
    r = evaluate([boxes([[5, 0]], score=[1]), Boxes.empty()], [Boxes.empty(), boxes([[5, 0]])])
    assert r["ap"]["vehicle"] == 0.0


def test_average_precision_matches_devkit_formula_on_distinct_scores():
    # written as the devkit does it (no tie handling needed: scores distinct)
    rng = np.random.default_rng(1)
    s = rng.permutation(50) / 50.0
    tp = rng.uniform(size=50) < 0.6
    n_pos = 40
    o = np.argsort(-s)
    ctp, cfp = np.cumsum(tp[o]), np.cumsum(~tp[o])
    prec = ctp / (ctp + cfp)
    rec = ctp / n_pos
    p = np.interp(np.linspace(0, 1, 101), rec, prec, right=0)[11:] - 0.1
    p[p < 0] = 0
    ap, _, _ = average_precision(s, tp, n_pos)
    assert ap == pytest.approx(float(np.mean(p)) / 0.9)


def test_fscore_uses_operating_threshold_ap_uses_all():
    gts = [boxes([[5, 0], [20, 0]])]
    preds = [boxes([[5, 0], [20, 0], [40, 0]], score=[0.9, 0.3, 0.6])]
    full = evaluate(preds, gts)
    op = evaluate(preds, gts, score_thresholds=(0.5, 0.5, 0.5))
    assert op["ap"] == full["ap"]
    assert full["counts"]["vehicle"]["10-25"] == {"tp": 1, "fp": 0, "fn": 0}
    assert op["counts"]["vehicle"]["10-25"] == {"tp": 0, "fp": 0, "fn": 1}  # 0.3 is below the operating point
    assert op["counts"]["vehicle"]["40-70"] == {"tp": 0, "fp": 1, "fn": 0}
