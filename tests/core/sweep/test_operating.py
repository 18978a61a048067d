"""core.sweep.operating: the F-score tables at any thresholds from one matching equal the evaluator's."""

import math

import numpy as np
import pytest

from core.config import EvalConfig
from core.metrics.detection import DetectionEvaluator
from core.sweep.operating import match_table, operating_point
from core.types import CLASS_NAMES, Boxes


def _frame(rng: np.random.Generator, n_pred: int, n_gt: int) -> tuple[Boxes, Boxes]:
    """Predictions near labels and in clutter, scores on a coarse grid (many ties), some labels ignored."""
    gxy = rng.uniform(-90, 90, (n_gt, 2))
    near = gxy[rng.integers(0, max(n_gt, 1), n_pred)] + rng.normal(0, 1.2, (n_pred, 2)) if n_gt else np.zeros((n_pred, 2))
    far = rng.uniform(-90, 90, (n_pred, 2))
    pxy = np.where(rng.random((n_pred, 1)) < 0.6, near, far)

    def boxes(xy: np.ndarray, **kw) -> Boxes:
        n = len(xy)
        return Boxes(center=np.c_[xy, np.zeros(n)], size=np.ones((n, 3)), yaw=np.zeros(n),
                     label=rng.integers(0, len(CLASS_NAMES), n), **kw)

    preds = boxes(pxy, score=np.round(rng.uniform(0.05, 1.0, n_pred), 1))
    gts = boxes(gxy, ignore=rng.random(n_gt) < 0.15)
    return preds, gts


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_operating_point_equals_the_evaluator_at_every_threshold(seed):
    rng = np.random.default_rng(seed)
    frames = [_frame(rng, int(rng.integers(0, 60)), int(rng.integers(0, 25))) for _ in range(12)]
    frames.append((Boxes.empty(), frames[0][1]))  # a frame without predictions
    cfg = EvalConfig()
    tables = match_table([p for p, _ in frames], [g for _, g in frames], cfg)
    for th in [(0.05, 0.05, 0.05), (0.3, 0.5, 0.7), (0.5, 0.5, 0.5), (0.9, 0.1, 0.45), (1.0, 1.0, 1.0)]:
        ev = DetectionEvaluator(cfg, score_thresholds=th)
        for p, g in frames:
            ev.process(p, g)
        want = ev.evaluate()
        got = operating_point(tables, th, cfg)
        assert got["counts"] == want["counts"], th
        for k in ("fscore", "precision", "recall"):
            for c in CLASS_NAMES:
                for b, v in want[k][c].items():
                    assert (math.isnan(v) and math.isnan(got[k][c][b])) or got[k][c][b] == v, (th, k, c, b)
    # the thresholds move the counts (the test is not vacuous)
    lo, hi = operating_point(tables, (0.05,) * 3, cfg), operating_point(tables, (0.9,) * 3, cfg)
    assert lo["counts"] != hi["counts"]
