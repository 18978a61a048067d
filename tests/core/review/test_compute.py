"""The whole-sequence build: network stage cached per key, thresholds and labels recomputed from it."""

from __future__ import annotations

import threading

import numpy as np
import pytest

from core.config import Config
from core.review import StageCache, review_sequence, stage_key
from core.sources.synthetic.tiny import tiny_sequence
from core.types import Boxes


class CountingForward:
    """A stand-in network: one vehicle at (15, 5) with score 0.6, and a count of its calls."""

    def __init__(self) -> None:
        self.calls = 0

    def __call__(self, features: np.ndarray) -> Boxes:
        assert features.shape[0] == 5
        self.calls += 1
        return Boxes(center=np.array([[15.0, 5.0, 0.8]]), size=np.array([[4.5, 1.9, 1.6]]), yaw=np.zeros(1),
                     label=np.zeros(1), score=np.array([0.6]))


@pytest.fixture(scope="module")
def seq():
    return tiny_sequence(1.0, n_boxes=3)


def test_threshold_and_label_changes_reuse_the_network_stage(seq):
    cfg, fwd, cache = Config(), CountingForward(), StageCache()
    key = stage_key(cfg, "0" * 64, "torch fp32", seq.name)
    seen = []
    items = review_sequence(seq, cfg, fwd, key=key, cache=cache, progress=lambda i, n: seen.append((i, n)))
    n = len(seq)
    assert fwd.calls == n and seen[-1] == (n, n) and len(seen) == n
    assert any(it.key is None and it.cls == "vehicle" for it in items)  # the stand-in's box is unlabelled
    # a higher threshold: the prediction is no longer confident; the network does not run again
    strict = review_sequence(seq, cfg, fwd, key=key, cache=cache, thresholds=(0.7, 0.5, 0.5))
    assert fwd.calls == n
    assert not any(it.key is None for it in strict)
    # corrected labels (a label where the prediction is): re-propagated from the cached detections
    add = Boxes(center=np.array([[15.0, 5.0, 0.8]]), size=np.array([[4.5, 1.9, 1.6]]), yaw=np.zeros(1),
                label=np.zeros(1))

    def labels_for(i, st):
        b = st.labels if st.labels is not None else Boxes.empty()
        return Boxes.concat([b, add]), None

    fixed = review_sequence(seq, cfg, fwd, key=key, cache=cache, labels_for=labels_for)
    assert fwd.calls == n
    assert not any(it.key is None and it.kind.value == "unlabelled_prediction" for it in fixed)


def test_other_config_or_checkpoint_is_another_key():
    cfg = Config()
    k = stage_key(cfg, "a" * 64, "torch fp32", "s")
    assert k != stage_key(cfg, "b" * 64, "torch fp32", "s")
    assert k != stage_key(cfg.replace(accum=cfg.accum.__class__(rcs_min_dbsm=-20.0)), "a" * 64, "torch fp32", "s")
    assert k == stage_key(cfg.replace(model=cfg.model.__class__(score_thresholds=(0.9, 0.9, 0.9))), "a" * 64,
                          "torch fp32", "s")  # thresholds do not feed the network stage


def test_cancel_stops_the_build(seq):
    cancel = threading.Event()
    cancel.set()
    fwd = CountingForward()
    assert review_sequence(seq, Config(), fwd, key="k", cancel=cancel) is None
    assert fwd.calls == 0


def test_unchanged_labels_are_not_propagated_again(seq, monkeypatch):
    import core.review.compute as compute

    calls = []
    real = compute.propagate
    monkeypatch.setattr(compute, "propagate", lambda *a, **k: calls.append(1) or real(*a, **k))
    cfg, fwd, cache = Config(), CountingForward(), StageCache()
    review_sequence(seq, cfg, fwd, key="k", cache=cache)
    n = len(calls)
    assert n == sum(1 for i in range(len(seq)) if seq[i].boxes is not None)
    review_sequence(seq, cfg, fwd, key="k", cache=cache, thresholds=(0.9, 0.9, 0.9))
    assert len(calls) == n  # same label objects, same clean-up rules: the evidence is reused
    stricter = cfg.replace(labels=cfg.labels.__class__(min_radar_points=8))
    review_sequence(seq, stricter, fwd, key="k", cache=cache)
    assert len(calls) == 2 * n  # another clean-up rule: propagated again, the network still not run
    assert fwd.calls == len(seq)
