"""A frame scored as ``radarviz eval`` scores it, for the app's pipeline and the sequence metrics: the
labels as the evaluation sees them, the boxes that pass the class thresholds, the frame's detection
and free-space metrics (rig frame; metres)."""

from __future__ import annotations

import importlib
from typing import Any

import numpy as np

from core.config import Config
from core.types import Boxes
from radarviz.inference import SCORE_FLOOR

__all__ = ["filter_scores", "eval_labels", "freespace_metrics", "frame_metrics"]


def filter_scores(cands: Boxes, thresholds: tuple[float, ...]) -> Boxes:
    """The candidates at or above their class's score threshold (and the decoder's floor)."""
    th = np.asarray(thresholds, np.float32)
    lab = np.clip(cands.label.astype(int), 0, len(th) - 1)
    return cands.select(cands.score >= np.maximum(th[lab], SCORE_FLOOR))


def eval_labels(boxes: Boxes | None, prop: Any) -> Boxes | None:
    """A frame's labels as ``radarviz eval`` scores them (None for an unlabelled frame): the boxes
    propagation (``prop``) moved to the radar time, labels it dropped (or marked ignore) ignored, boxes
    of invalid size left out (``core.runio.prepared_frames``)."""
    if boxes is None:
        return None
    moved = prop.boxes_moved if prop is not None and prop.boxes_moved is not None else boxes
    b = Boxes(**{f: np.asarray(getattr(moved, f)) for f in ("center", "size", "yaw", "label", "track_id",
                                                            "velocity", "ignore")})
    kept = np.asarray(prop.kept, bool) if prop is not None else np.ones(len(b), bool)
    b.ignore = np.asarray(b.ignore, bool) | ~kept
    ok = np.all(np.isfinite(b.size) & (b.size > 0), axis=1) & np.all(np.isfinite(b.center), axis=1)
    return b.select(ok)


def _detection_evaluate():
    try:
        return importlib.import_module("core.metrics.detection").evaluate
    except (ImportError, AttributeError):
        return None


def freespace_metrics(p_occ: np.ndarray, target: np.ndarray, c: Config) -> dict:
    """The frame's free space scored as ``radarviz eval`` scores it (core.runio's FreespaceEvaluator)."""
    from core.metrics.freespace import FreespaceEvaluator

    ev = FreespaceEvaluator(c.eval, grid=c.grid.scaled(2), p_occ=c.model.p_occ, free_split=c.model.free_split)
    ev.process(p_occ, target)
    return ev.evaluate()


def frame_metrics(candidates: Boxes, gts: Boxes | None, c: Config) -> dict | None:
    """The frame scored as ``radarviz eval`` scores it: AP over every candidate, F at the thresholds."""
    evaluate = _detection_evaluate()
    if evaluate is None or gts is None:
        return None
    return evaluate([candidates], [gts], c.eval, score_thresholds=tuple(c.model.score_thresholds))
