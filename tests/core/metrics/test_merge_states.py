"""Evaluator states of consecutive parts of a dataset, merged in order, equal the one-pass evaluator
exactly (what a Ray task returns and the driver merges; core.evaluate_ray, core.sweep.cluster)."""

from __future__ import annotations

import json
import pickle

import numpy as np
import pytest

from core.config import EvalConfig, Grid
from core.inference.parity import ParityAccumulator
from core.metrics.detection import DetectionEvaluator
from core.metrics.freespace import FreespaceEvaluator
from core.types import Boxes

GRID = Grid(size_px=64, extent_m=32.0)


def _boxes(rng, n, score=True):
    return Boxes(center=rng.uniform(-30, 30, (n, 3)), size=np.tile([4.0, 2.0, 1.5], (n, 1)),
                 yaw=rng.uniform(-3, 3, n), label=rng.integers(0, 3, n),
                 score=rng.uniform(0.05, 1, n) if score else None, ignore=rng.random(n) < 0.1)


def _frames(n=7, seed=0):
    rng = np.random.default_rng(seed)
    out = []
    for _ in range(n):
        gts = _boxes(rng, int(rng.integers(0, 8)), score=False)
        preds = _boxes(rng, int(rng.integers(0, 12)))
        p_occ = rng.random((64, 64)).astype(np.float32)
        target = rng.integers(0, 4, (64, 64)).astype(np.uint8)
        out.append((preds, gts, p_occ, target))
    return out


def _dump(d):
    return json.dumps(d, sort_keys=True, default=float)


@pytest.mark.parametrize("cuts", [[3], [1, 2, 6], [0, 7]])
def test_merged_parts_equal_one_pass(cuts):
    frames, cfg = _frames(), EvalConfig()
    det1, fs1 = DetectionEvaluator(cfg, score_thresholds=(0.3, 0.3, 0.3)), FreespaceEvaluator(cfg, grid=GRID)
    for preds, gts, p, t in frames:
        det1.process(preds, gts)
        fs1.process(p, t)
    det, fs = DetectionEvaluator(cfg, score_thresholds=(0.3, 0.3, 0.3)), FreespaceEvaluator(cfg, grid=GRID)
    for a, b in zip([0, *cuts], [*cuts, len(frames)]):
        dp, fp = DetectionEvaluator(cfg, score_thresholds=(0.3, 0.3, 0.3)), FreespaceEvaluator(cfg, grid=GRID,
                                                                                              mergeable=True)
        for preds, gts, p, t in frames[a:b]:
            dp.process(preds, gts)
            fp.process(p, t)
        det.merge(pickle.loads(pickle.dumps(dp.state())))  # as it travels from a worker
        fs.merge(pickle.loads(pickle.dumps(fp.state())))
    assert det1.evaluate()["n_frames"] == 7 and fs1.evaluate()["n_frames"] == 7
    assert _dump(det.evaluate()) == _dump(det1.evaluate())
    assert _dump(fs.evaluate()) == _dump(fs1.evaluate())


def test_parity_accumulators_merge_exactly():
    rng = np.random.default_rng(1)
    outs = [({k: rng.normal(size=(1, c, 8, 8)).astype(np.float32) for k, c in (("cls", 4), ("reg", 6), ("occ", 2))},
             {k: rng.normal(size=(1, c, 8, 8)).astype(np.float32) for k, c in (("cls", 4), ("reg", 6), ("occ", 2))})
            for _ in range(5)]
    one, a, b = ParityAccumulator(), ParityAccumulator(), ParityAccumulator()
    for i, (r, g) in enumerate(outs):
        one.process(r, g)
        (a if i < 2 else b).process(r, g)
    merged = ParityAccumulator()
    merged.merge(a)
    merged.merge(b)
    assert merged.result() == one.result() and merged.result()["n_frames"] == 5


def test_state_needs_a_mergeable_evaluator():
    with pytest.raises(ValueError, match="mergeable"):
        FreespaceEvaluator(EvalConfig(), grid=GRID).state()
