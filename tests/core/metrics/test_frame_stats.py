"""core.metrics.frame_stats: per-frame parts that add up to core.metrics.detection.evaluate exactly, for
every prefix of the frames, and an operating-point part that alone follows the score thresholds."""

import math

import numpy as np
import pytest

from core.config import EvalConfig
from core.metrics.detection import evaluate
from core.metrics.frame_stats import SequenceStats, ap_part, frame_metrics, op_part
from core.types import Boxes


def _frames(n: int, seed: int = 0) -> tuple[list[Boxes], list[Boxes]]:
    rng = np.random.default_rng(seed)
    preds, gts = [], []
    for _ in range(n):
        g = int(rng.integers(0, 8))
        gc = np.c_[rng.uniform(-90, 90, (g, 2)), np.zeros(g)]
        gl = rng.integers(0, 3, g)
        ign = rng.random(g) < 0.2
        gts.append(Boxes(center=gc, size=np.ones((g, 3)), yaw=np.zeros(g), label=gl, ignore=ign))
        found = gc[rng.random(g) < 0.7]
        hits = found + np.c_[rng.normal(0, 1.2, (len(found), 2)), np.zeros(len(found))]
        k = int(rng.integers(0, 10))
        clutter = np.c_[rng.uniform(-90, 90, (k, 2)), np.zeros(k)]
        pc = np.r_[hits, clutter]
        m = len(pc)
        score = np.round(rng.uniform(0.05, 1.0, m), 2).astype(np.float32)  # rounded: ties occur
        preds.append(Boxes(center=pc, size=np.ones((m, 3)), yaw=np.zeros(m), label=rng.integers(0, 3, m),
                           score=score))
    return preds, gts


def _same(a, b) -> None:
    """Equal metric dicts, NaN equal to NaN."""
    if isinstance(a, dict):
        assert a.keys() == b.keys()
        for k in a:
            _same(a[k], b[k])
    elif isinstance(a, list):
        assert len(a) == len(b)
        for x, y in zip(a, b):
            _same(x, y)
    elif isinstance(a, float) and math.isnan(a):
        assert isinstance(b, float) and math.isnan(b)
    else:
        assert a == b


@pytest.mark.parametrize("th", [(0.3, 0.5, 0.7), (0.05, 0.05, 0.05)])
def test_parts_add_up_to_evaluate_at_every_prefix(th):
    cfg = EvalConfig()
    preds, gts = _frames(9)
    stats = SequenceStats(cfg, score_thresholds=th)
    assert sum(len(p) for p in preds) > 20
    for n, (p, g) in enumerate(zip(preds, gts), 1):
        stats.add(ap_part(p, g, cfg), op_part(p, g, cfg, th))
        _same(stats.evaluate(), evaluate(preds[:n], gts[:n], cfg, score_thresholds=th))


def test_only_the_operating_point_part_follows_the_thresholds():
    cfg = EvalConfig()
    preds, gts = _frames(6, seed=1)
    aps = [ap_part(p, g, cfg) for p, g in zip(preds, gts)]
    for th in [(0.2, 0.2, 0.2), (0.9, 0.1, 0.6)]:
        stats = SequenceStats(cfg, score_thresholds=th)
        for a, p, g in zip(aps, preds, gts):
            stats.add(a, op_part(p, g, cfg, th))
        want = evaluate(preds, gts, cfg, score_thresholds=th)
        _same(stats.evaluate(), want)
    lo = evaluate(preds, gts, cfg, score_thresholds=(0.2,) * 3)
    hi = evaluate(preds, gts, cfg, score_thresholds=(0.9, 0.1, 0.6))
    assert lo["counts"] != hi["counts"] and lo["ap"] == hi["ap"]


def test_frame_metrics_is_one_frame_evaluated():
    cfg = EvalConfig()
    preds, gts = _frames(3, seed=2)
    for p, g in zip(preds, gts):
        _same(frame_metrics(ap_part(p, g, cfg), op_part(p, g, cfg, (0.5,) * 3), cfg),
              evaluate([p], [g], cfg, score_thresholds=(0.5,) * 3))


def test_parts_need_exactly_one_frame():
    ev = SequenceStats(EvalConfig())
    with pytest.raises(ValueError, match="exactly one"):
        ev.parts()
