"""Per-frame detection statistics that add up: the whole-sequence metrics of any prefix of frames,
exact, without matching a frame twice.

:class:`core.metrics.detection.DetectionEvaluator` keeps, per frame and class, the scores and match
flags of every prediction (what AP needs) and the TP / FP / FN counts per range bin at the
operating point (what the F-score tables need). Here the two are split so that each can be cached
on its own:

* :func:`ap_part` — matching at every threshold of ``EvalConfig.match_thresholds_m`` over every
  prediction (above the decoder's score floor). It does not depend on the class score thresholds.
* :func:`op_part` — the counts at ``EvalConfig.fscore_match_m`` with only the predictions at or above
  the per-class score thresholds. Moving a threshold recomputes only this part (one matching, one
  threshold).

:class:`SequenceStats` adds frames (``add(ap, op)``) and ``evaluate()`` returns, at any point, the
dict of ``core.metrics.detection.evaluate`` over the frames added so far, with the same code doing the
reduction, so the numbers after the last frame equal ``radarviz eval``'s on the same inputs. Positions
in the rig frame (metres); pure NumPy.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Any

import numpy as np

from core.config import EvalConfig
from core.metrics.detection import DetectionEvaluator
from core.types import Boxes

__all__ = ["ApPart", "OpPart", "ap_part", "op_part", "SequenceStats", "frame_metrics"]


@dataclass(frozen=True)
class ApPart:
    """One frame's AP inputs, per class (index = class id): ``scores`` (P,) f64, ``status`` (T,P) int8
    (1 TP, 0 FP, -1 ignored at each match threshold, sorted ascending with the F-score threshold
    included, as DetectionEvaluator holds them) and ``n_pos`` the labels that count."""

    scores: tuple[np.ndarray, ...]
    status: tuple[np.ndarray, ...]
    n_pos: tuple[int, ...]


@dataclass(frozen=True)
class OpPart:
    """One frame's counts at the operating point, per class: ``tp`` / ``fp`` / ``fn`` (B,) int64 per
    range bin (``EvalConfig.range_bins_m``)."""

    tp: tuple[np.ndarray, ...]
    fp: tuple[np.ndarray, ...]
    fn: tuple[np.ndarray, ...]


class SequenceStats(DetectionEvaluator):
    """A DetectionEvaluator fed with cached per-frame parts instead of boxes (``add``), or with boxes
    (``process``, inherited). ``evaluate()`` works after any number of frames."""

    def add(self, ap: ApPart, op: OpPart) -> None:
        """Add one frame from its two parts (made with the same EvalConfig)."""
        self.n_frames += 1
        for c in range(len(self.class_names)):
            acc = self._acc[c]
            acc.scores.append(ap.scores[c])
            acc.status.append(ap.status[c])
            acc.n_pos += ap.n_pos[c]
            cnt = self._counts[c]
            cnt["tp"] += op.tp[c]
            cnt["fp"] += op.fp[c]
            cnt["fn"] += op.fn[c]

    def parts(self) -> tuple[ApPart, OpPart]:
        """What this evaluator holds as one frame's parts (it must have processed exactly one frame)."""
        if self.n_frames != 1:
            raise ValueError(f"parts() needs exactly one processed frame, got {self.n_frames}")
        n = range(len(self.class_names))
        ap = ApPart(scores=tuple(self._acc[c].scores[0] for c in n), status=tuple(self._acc[c].status[0] for c in n),
                    n_pos=tuple(self._acc[c].n_pos for c in n))
        op = OpPart(*(tuple(self._counts[c][k].copy() for c in n) for k in ("tp", "fp", "fn")))
        return ap, op


def ap_part(preds: Boxes, gts: Boxes, cfg: EvalConfig) -> ApPart:
    """AP inputs of one frame: ``preds`` every decoded box above the score floor (with scores), ``gts``
    the labels (``ignore`` set where they count neither way); rig frame."""
    ev = SequenceStats(cfg)
    ev.process(preds, gts)
    return ev.parts()[0]


def op_part(preds: Boxes, gts: Boxes, cfg: EvalConfig, score_thresholds: tuple[float, ...]) -> OpPart:
    """TP / FP / FN per class and range bin of one frame at the operating point ``score_thresholds``
    (per class), matched at ``cfg.fscore_match_m``."""
    # matching only the boxes at the operating point at the F-score threshold is what
    # DetectionEvaluator does for its tables (the others count neither way), without matching every box first
    th = np.asarray(score_thresholds, np.float64)
    lab = np.asarray(preds.label, np.int64)
    known = (lab >= 0) & (lab < len(th))
    keep = ~known | (np.asarray(preds.score, np.float64) >= th[np.clip(lab, 0, len(th) - 1)])
    ev = SequenceStats(dataclasses.replace(cfg, match_thresholds_m=(cfg.fscore_match_m,)))
    ev.process(preds.select(keep), gts)
    return ev.parts()[1]


def frame_metrics(ap: ApPart, op: OpPart, cfg: EvalConfig) -> dict[str, Any]:
    """The metrics dict of one frame from its parts (as ``evaluate([preds], [gts], cfg)``)."""
    ev = SequenceStats(cfg)
    ev.add(ap, op)
    return ev.evaluate()
