"""Detection metrics: greedy BEV centre-distance matching, nuScenes AP, F-score by range.

All positions are in the rig frame (metres); the distance from the ego is ``hypot(x, y)`` of a
box centre. Matching (nuScenes rule): within one frame and one class, predictions are taken in
descending score order (ties keep their input order); each takes the nearest still-unmatched
label, and is a true positive if that BEV centre distance is *strictly* below the threshold,
otherwise a false positive.

Ignored labels (``Boxes.ignore``) are neither misses nor do they create false positives: a
prediction that finds no free (non-ignored) label within the threshold but lies within the
threshold of an ignored label is dropped from the evaluation (any number of predictions may
fall on one ignored label).

AP (per class and threshold) as the nuScenes devkit computes it: cumulative precision and recall
down the score-sorted list, precision interpolated onto 101 recall points with
``np.interp(..., right=0)`` (no monotone envelope), AP = mean of ``max(p - min_precision, 0)`` over
the recall points above ``min_recall`` divided by ``1 - min_precision``; the class AP is the mean
over ``EvalConfig.match_thresholds_m``. Two documented choices:

* Tied scores form one step of the curve (precision/recall are taken at distinct score
  thresholds only), so AP does not depend on the input order of tied predictions. With distinct
  scores this is exactly the devkit.
* A class without any (non-ignored) label has AP = NaN ("not measurable"); the devkit writes 0.
  With labels but no predictions, AP = 0.

F-score / precision / recall per class and range bin (``EvalConfig.range_bins_m``, [lo, hi) in
metres) with matching at ``EvalConfig.fscore_match_m``: true positives and misses are binned by
the label's distance, false positives by the prediction's. Boxes beyond the last bin edge are not
binned. With ``score_thresholds`` (the decoder's per-class operating point) the F-score tables use
only predictions at or above them, while AP uses every prediction. A ratio with a zero denominator is NaN (e.g. precision of a bin without predictions);
F = 2 TP / (2 TP + FP + FN).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from core.config import EvalConfig
from core.types import CLASS_NAMES, Boxes

__all__ = ["DetectionEvaluator", "DetectionState", "evaluate", "match_frame", "average_precision", "bin_names", "precision_recall_f",
           "N_RECALL_POINTS"]

N_RECALL_POINTS = 101

# status codes of a prediction at one threshold
_FP, _TP, _IGNORED = 0, 1, -1


def bin_names(edges: tuple[float, ...]) -> list[str]:
    """Range-bin keys: (0, 10, 25) -> ["0-10", "10-25"] (integers printed without decimals)."""
    def f(v: float) -> str:
        return str(int(v)) if float(v).is_integer() else f"{v:g}"
    return [f"{f(a)}-{f(b)}" for a, b in zip(edges[:-1], edges[1:])]


def match_frame(pred_xy: np.ndarray, pred_score: np.ndarray, gt_xy: np.ndarray, gt_ignore: np.ndarray,
                thresholds: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Greedy matching of one frame and one class at several thresholds at once.

    pred_xy (P,2), pred_score (P,), gt_xy (G,2) metres; gt_ignore (G,) bool; thresholds (T,) metres.
    Returns status (T,P) int8 (1 TP, 0 FP, -1 ignored) and matched_gt (T,P) int (index into the
    labels, -1 if unmatched), in the *input* order of the predictions.
    """
    P, T = len(pred_xy), len(thresholds)
    status = np.zeros((T, P), np.int8)
    matched_gt = np.full((T, P), -1, np.int64)
    if P == 0:
        return status, matched_gt
    th = np.asarray(thresholds, np.float64)
    valid = ~np.asarray(gt_ignore, bool)
    vidx = np.flatnonzero(valid)
    d = np.linalg.norm(pred_xy[:, None, :].astype(np.float64) - gt_xy[None, :, :].astype(np.float64), axis=-1)
    d_valid = d[:, vidx]  # (P, Gv)
    d_ign = d[:, ~valid].min(axis=1) if (~valid).any() else np.full(P, np.inf)
    order = np.argsort(-np.asarray(pred_score, np.float64), kind="stable")
    if len(vidx):
        taken = np.zeros((T, len(vidx)), bool)
        rows = np.arange(T)
        max_th = th.max()
        for i in order:
            row = d_valid[i]
            if row.min() >= max_th:  # far from every label: unmatched at every threshold
                continue
            masked = np.where(taken, np.inf, row[None, :])  # (T, Gv)
            j = masked.argmin(axis=1)
            hit = masked[rows, j] < th
            if hit.any():
                taken[rows[hit], j[hit]] = True
                status[hit, i] = _TP
                matched_gt[hit, i] = vidx[j[hit]]
    ign = (status != _TP) & (d_ign[None, :] < th[:, None])
    status[ign] = _IGNORED
    return status, matched_gt


def average_precision(scores: np.ndarray, is_tp: np.ndarray, n_pos: int, min_recall: float = 0.1,
                      min_precision: float = 0.1) -> tuple[float, np.ndarray, np.ndarray]:
    """nuScenes AP of one class at one threshold.

    scores (P,), is_tp (P,) bool for the counted (non-ignored) predictions; n_pos = number of labels.
    Returns (ap, recall (101,), precision (101,)); NaN and empty curves when n_pos == 0.
    """
    recall_pts = np.linspace(0.0, 1.0, N_RECALL_POINTS)
    if n_pos == 0:
        return math.nan, recall_pts, np.full(N_RECALL_POINTS, np.nan)
    if len(scores) == 0:
        return 0.0, recall_pts, np.zeros(N_RECALL_POINTS)
    order = np.argsort(-np.asarray(scores, np.float64), kind="stable")
    s = np.asarray(scores, np.float64)[order]
    tp = np.asarray(is_tp, bool)[order]
    ctp = np.cumsum(tp).astype(np.float64)
    cfp = np.cumsum(~tp).astype(np.float64)
    ends = np.flatnonzero(np.append(s[1:] != s[:-1], True))  # last index of each distinct score
    prec = ctp[ends] / (ctp[ends] + cfp[ends])
    rec = ctp[ends] / float(n_pos)
    p_interp = np.interp(recall_pts, rec, prec, right=0)
    first = int(round(100 * min_recall)) + 1  # the devkit excludes the min-recall point itself
    clipped = np.maximum(p_interp[first:] - min_precision, 0.0)
    ap = float(np.mean(clipped)) / (1.0 - min_precision)
    return ap, recall_pts, p_interp


@dataclass
class _ClassAcc:
    scores: list[np.ndarray] = field(default_factory=list)
    status: list[np.ndarray] = field(default_factory=list)  # (T,P) per frame
    n_pos: int = 0


@dataclass(frozen=True)
class DetectionState:
    """What :class:`DetectionEvaluator` has accumulated (``state()``), per class index: the frames' score
    and match-status arrays (in frame order), the label count and the TP / FP / FN counts per range bin.
    Plain data, so a part of a dataset can be evaluated elsewhere (a Ray task) and ``merge``d exactly."""

    scores: dict[int, list[np.ndarray]]
    status: dict[int, list[np.ndarray]]
    n_pos: dict[int, int]
    counts: dict[int, dict[str, np.ndarray]]
    n_frames: int


def precision_recall_f(tp: int, fp: int, fn: int) -> tuple[float, float, float]:
    """(precision, recall, F-score) of match counts; nan where a ratio has no denominator."""
    return (tp / (tp + fp) if tp + fp else math.nan, tp / (tp + fn) if tp + fn else math.nan,
            2 * tp / (2 * tp + fp + fn) if tp + fp + fn else math.nan)

class DetectionEvaluator:
    """Streaming detection evaluation: ``reset()``, ``process(preds, gts)`` per frame, ``evaluate()``.

    ``process`` does the per-frame matching (distance matrix per frame and class) and keeps only
    scores, match flags and per-bin counts; ``evaluate`` sorts each class once by score.
    """

    def __init__(self, cfg: EvalConfig | None = None, class_names: tuple[str, ...] = CLASS_NAMES,
                 score_thresholds: tuple[float, ...] | None = None) -> None:
        self.cfg = cfg or EvalConfig()
        # F-score / precision / recall count only predictions at or above the class's operating
        # threshold (decode thresholds); AP always uses every prediction (the whole score range).
        self.score_thresholds = None if score_thresholds is None else tuple(float(t) for t in score_thresholds)
        self.class_names = tuple(class_names)
        ap_th = [float(t) for t in self.cfg.match_thresholds_m]
        f_th = float(self.cfg.fscore_match_m)
        self._thresholds = np.array(sorted(set(ap_th) | {f_th}), np.float64)
        self._ap_idx = [int(np.flatnonzero(self._thresholds == t)[0]) for t in ap_th]
        self._f_idx = int(np.flatnonzero(self._thresholds == f_th)[0])
        self._edges = np.asarray(self.cfg.range_bins_m, np.float64)
        self._bins = bin_names(tuple(self.cfg.range_bins_m))
        self.reset()

    def reset(self) -> None:
        self._acc = {c: _ClassAcc() for c in range(len(self.class_names))}
        nb = len(self._bins)
        self._counts = {c: {k: np.zeros(nb, np.int64) for k in ("tp", "fp", "fn")}
                        for c in range(len(self.class_names))}
        self.n_frames = 0

    def state(self) -> DetectionState:
        """The accumulated statistics as plain data (see :class:`DetectionState`)."""
        return DetectionState(scores={c: list(a.scores) for c, a in self._acc.items()},
                              status={c: list(a.status) for c, a in self._acc.items()},
                              n_pos={c: a.n_pos for c, a in self._acc.items()},
                              counts={c: {k: v.copy() for k, v in cnt.items()} for c, cnt in self._counts.items()},
                              n_frames=self.n_frames)

    def merge(self, st: DetectionState) -> None:
        """Add the frames of ``st`` after the frames seen so far: merging the states of consecutive parts
        of a dataset in order gives exactly the evaluator that processed every frame (integer counts,
        per-frame arrays concatenated in the same order)."""
        for c, acc in self._acc.items():
            acc.scores.extend(st.scores[c])
            acc.status.extend(st.status[c])
            acc.n_pos += int(st.n_pos[c])
            for k, v in st.counts[c].items():
                self._counts[c][k] += v
        self.n_frames += int(st.n_frames)

    def _bin(self, xy: np.ndarray) -> np.ndarray:
        """Bin index of each position's distance from the ego (-1 outside the bins)."""
        r = np.hypot(xy[:, 0], xy[:, 1])
        b: np.ndarray = np.searchsorted(self._edges, r, side="right") - 1
        b[(r < self._edges[0]) | (r >= self._edges[-1])] = -1
        return b

    def _add(self, arr: np.ndarray, bins: np.ndarray) -> None:
        bins = bins[bins >= 0]
        arr += np.bincount(bins, minlength=len(arr))[: len(arr)]

    def process(self, preds: Boxes, gts: Boxes) -> None:
        """Add one frame: predictions (with scores) and labels, both in the rig frame."""
        self.n_frames += 1
        p_lab = np.asarray(preds.label)
        g_lab = np.asarray(gts.label)
        for c in range(len(self.class_names)):
            pm = p_lab == c
            gm = g_lab == c
            pxy = np.asarray(preds.center)[pm, :2]
            psc = np.asarray(preds.score)[pm]
            gxy = np.asarray(gts.center)[gm, :2]
            gign = np.asarray(gts.ignore)[gm]
            status, matched = match_frame(pxy, psc, gxy, gign, self._thresholds)
            acc = self._acc[c]
            acc.scores.append(psc.astype(np.float64))
            acc.status.append(status)
            acc.n_pos += int((~gign).sum())
            # F-score counts at fscore_match_m
            st = status[self._f_idx]
            mg = matched[self._f_idx]
            if self.score_thresholds is not None and c < len(self.score_thresholds):
                # match again with the operating point's predictions only
                op = psc >= self.score_thresholds[c]
                st_op, mg_op = match_frame(pxy[op], psc[op], gxy, gign, self._thresholds[self._f_idx:self._f_idx + 1])
                st = np.full(len(psc), _IGNORED, np.int8)
                st[op] = st_op[0]
                mg = np.full(len(psc), -1, np.int64)
                mg[op] = mg_op[0]
            cnt = self._counts[c]
            g_bins = self._bin(gxy)
            hit = np.zeros(len(gxy), bool)
            hit[mg[mg >= 0]] = True
            self._add(cnt["tp"], g_bins[hit])
            self._add(cnt["fn"], g_bins[~hit & ~gign])
            self._add(cnt["fp"], self._bin(pxy)[st == _FP])

    def evaluate(self) -> dict[str, Any]:
        """The metrics dict (see the module docstring). Floats; NaN where not measurable."""
        cfg = self.cfg
        out: dict[str, Any] = {"ap": {}, "ap_by_threshold": {}, "fscore": {}, "precision": {}, "recall": {},
                     "pr_curve": {}, "counts": {}, "n_labels": {}, "n_frames": self.n_frames,
                     "fscore_match_m": float(cfg.fscore_match_m)}
        for c, name in enumerate(self.class_names):
            acc = self._acc[c]
            scores = np.concatenate(acc.scores) if acc.scores else np.zeros(0)
            status = (np.concatenate(acc.status, axis=1) if acc.status
                      else np.zeros((len(self._thresholds), 0), np.int8))
            by_th: dict[float, float] = {}
            curve: dict[str, Any] = {"recall": np.linspace(0, 1, N_RECALL_POINTS).tolist(), "precision": {}}
            for t_i, t in zip(self._ap_idx, cfg.match_thresholds_m):
                keep = status[t_i] != _IGNORED
                ap, _, p = average_precision(scores[keep], status[t_i][keep] == _TP, acc.n_pos,
                                             cfg.min_recall, cfg.min_precision)
                by_th[float(t)] = ap
                curve["precision"][float(t)] = p.tolist()
            vals = list(by_th.values())
            out["ap"][name] = math.nan if acc.n_pos == 0 else float(np.mean(vals))
            out["ap_by_threshold"][name] = by_th
            out["pr_curve"][name] = curve
            out["n_labels"][name] = acc.n_pos
            cnt = self._counts[c]
            fs: dict[str, float] = {}
            prec: dict[str, float] = {}
            rec: dict[str, float] = {}
            cc: dict[str, dict[str, int]] = {}
            for b, key in enumerate(self._bins):
                tp, fp, fn = (int(cnt[k][b]) for k in ("tp", "fp", "fn"))
                prec[key], rec[key], fs[key] = precision_recall_f(tp, fp, fn)
                cc[key] = {"tp": tp, "fp": fp, "fn": fn}
            out["fscore"][name], out["precision"][name], out["recall"][name] = fs, prec, rec
            out["counts"][name] = cc
        present = [v for v in out["ap"].values() if not math.isnan(v)]
        out["map"] = float(np.mean(present)) if present else math.nan
        return out


def evaluate(preds: list[Boxes], gts: list[Boxes], cfg: EvalConfig | None = None, *,
             score_thresholds: tuple[float, ...] | None = None) -> dict[str, Any]:
    """Detection metrics over a dataset: one Boxes of predictions and one of labels per frame.

    Returns {"ap": {cls: float}, "ap_by_threshold": {cls: {0.5: .., 1.0: .., 2.0: .., 4.0: ..}},
    "fscore" / "precision" / "recall": {cls: {"0-10": .., ...}}, "pr_curve": {cls: {"recall": [101],
    "precision": {threshold: [101]}}}, "counts": {cls: {bin: {"tp", "fp", "fn"}}}, "n_labels",
    "n_frames", "map"} with cls in "vehicle", "pedestrian", "cyclist".
    score_thresholds: per-class operating thresholds for the F-score tables (None: every prediction).
    """
    if len(preds) != len(gts):
        raise ValueError(f"evaluate: {len(preds)} prediction frames but {len(gts)} label frames")
    ev = DetectionEvaluator(cfg, score_thresholds=score_thresholds)
    for p, g in zip(preds, gts):
        ev.process(p, g)
    return ev.evaluate()
