"""F-score tables at any score thresholds from one matching of the base pass's boxes.

``core.metrics.detection`` matches greedily in descending score order: each prediction takes the
nearest free label, and what it takes never depends on a prediction of lower score. The predictions
at or above a threshold are a prefix of that order (tied scores are all in or all out), so matching
them alone gives each of them exactly the status it has in the matching of every prediction above
the score floor. One matching per frame and class at ``EvalConfig.fscore_match_m`` therefore gives
the operating-point counts at every threshold by counting, no matching per value:

* TP: labels whose matched prediction scores at or above the threshold, binned by the label's range;
* FN: the other non-ignored labels, binned by the label's range;
* FP: predictions at or above the threshold that are false positives, binned by their own range.

These are the numbers :class:`core.metrics.detection.DetectionEvaluator` computes with
``score_thresholds`` (tests/core/sweep/test_operating.py checks equality on random frames with ties
and ignored labels). Positions in the rig frame (m), ranges ``hypot(x, y)``.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Sequence

import numpy as np

from core.config import EvalConfig
from core.metrics.detection import bin_names, match_frame, precision_recall_f
from core.types import CLASS_NAMES, Boxes

__all__ = ["MatchTable", "match_table", "operating_point"]

_FP, _TP = 0, 1


@dataclass(frozen=True)
class MatchTable:
    """One class over all frames: predictions' scores (P,) in the boxes' dtype, status (P,) int8 (1 TP, 0 FP, -1 ignored)
    and range bins (P,); labels' bins (G,) and the score of the prediction that matched each (G,),
    -inf when none did (ignored labels are left out)."""

    pred_score: np.ndarray
    pred_status: np.ndarray
    pred_bin: np.ndarray
    gt_bin: np.ndarray
    gt_matched_score: np.ndarray


def _bin(xy: np.ndarray, edges: np.ndarray) -> np.ndarray:
    r = np.hypot(xy[:, 0], xy[:, 1])
    b: np.ndarray = np.searchsorted(edges, r, side="right") - 1
    b[(r < edges[0]) | (r >= edges[-1])] = -1
    return b


def match_table(preds: Sequence[Boxes], gts: Sequence[Boxes], cfg: EvalConfig,
                n_classes: int = len(CLASS_NAMES)) -> list[MatchTable]:
    """Per class, the matching at ``cfg.fscore_match_m`` of every prediction of every frame."""
    edges = np.asarray(cfg.range_bins_m, np.float64)
    th = np.array([float(cfg.fscore_match_m)])
    cols: list[dict[str, list[np.ndarray]]] = [{k: [] for k in ("ps", "st", "pb", "gb", "gm")}
                                               for _ in range(n_classes)]
    for p, g in zip(preds, gts):
        p_lab, g_lab = np.asarray(p.label), np.asarray(g.label)
        for c in range(n_classes):
            pm, gm = p_lab == c, g_lab == c
            pxy = np.asarray(p.center)[pm, :2]
            psc = np.asarray(p.score)[pm]  # compared in its own dtype, as the evaluator does
            gxy = np.asarray(g.center)[gm, :2]
            gign = np.asarray(g.ignore)[gm].astype(bool)
            status, matched = match_frame(pxy, psc, gxy, gign, th)
            got = np.full(len(gxy), -np.inf, psc.dtype)
            hit = matched[0] >= 0
            got[matched[0][hit]] = psc[hit]
            col = cols[c]
            col["ps"].append(psc)
            col["st"].append(status[0])
            col["pb"].append(_bin(pxy, edges))
            col["gb"].append(_bin(gxy, edges)[~gign])
            col["gm"].append(got[~gign])

    def cat(a: list[np.ndarray], dtype: Any) -> np.ndarray:
        return np.concatenate(a).astype(dtype) if a else np.zeros(0, dtype)

    def score_dtype(a: list[np.ndarray]) -> Any:
        return np.result_type(*a) if a else np.float32

    return [MatchTable(pred_score=cat(col["ps"], score_dtype(col["ps"])), pred_status=cat(col["st"], np.int8),
                       pred_bin=cat(col["pb"], np.int64), gt_bin=cat(col["gb"], np.int64),
                       gt_matched_score=cat(col["gm"], score_dtype(col["ps"]))) for col in cols]


def _count(bins: np.ndarray, n: int) -> np.ndarray:
    bins = bins[bins >= 0]
    return np.bincount(bins, minlength=n)[:n]


def operating_point(tables: list[MatchTable], thresholds: Sequence[float], cfg: EvalConfig,
                    class_names: tuple[str, ...] = CLASS_NAMES) -> dict[str, Any]:
    """{"fscore", "precision", "recall", "counts"} as ``DetectionEvaluator.evaluate`` writes them, with
    class c's predictions counted at or above ``thresholds[c]``."""
    keys = bin_names(tuple(cfg.range_bins_m))
    nb = len(keys)
    out: dict[str, Any] = {"fscore": {}, "precision": {}, "recall": {}, "counts": {}}
    for c, name in enumerate(class_names):
        t = tables[c]
        th = float(thresholds[c])  # a Python float: compared in the scores' dtype (NumPy 2 promotion)
        hit = t.gt_matched_score >= th
        tp_b = _count(t.gt_bin[hit], nb)
        fn_b = _count(t.gt_bin[~hit], nb)
        fp_b = _count(t.pred_bin[(t.pred_score >= th) & (t.pred_status == _FP)], nb)
        fs: dict[str, float] = {}
        prec: dict[str, float] = {}
        rec: dict[str, float] = {}
        cc: dict[str, dict[str, int]] = {}
        for b, key in enumerate(keys):
            tp, fp, fn = int(tp_b[b]), int(fp_b[b]), int(fn_b[b])
            prec[key], rec[key], fs[key] = precision_recall_f(tp, fp, fn)
            cc[key] = {"tp": tp, "fp": fp, "fn": fn}
        out["fscore"][name], out["precision"][name], out["recall"][name] = fs, prec, rec
        out["counts"][name] = cc
    return out
