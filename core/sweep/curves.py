"""The curves a sweep plots, from its runs: {panel title: {line label: [y per value]}}.

Detection thresholds and the accumulation: F-score, precision and recall pooled over range bins (the
swept class only for a score threshold, else every class) and AP; label clean-up: kept / dropped
labels and the mean F-score against the cleaned labels; p_occ: RDM MAE (m) and RDM IoU.
"""

from __future__ import annotations

import math

from core.types import CLASS_NAMES

__all__ = ["curves", "pooled", "fscore_by_range"]


def pooled(detection: dict, cls: str) -> dict[str, float]:
    """{"f", "precision", "recall"} of one class over all range bins (NaN where not measurable)."""
    c = detection["counts"][cls]
    tp = sum(v["tp"] for v in c.values())
    fp = sum(v["fp"] for v in c.values())
    fn = sum(v["fn"] for v in c.values())
    nan = math.nan
    return {"f": 2 * tp / (2 * tp + fp + fn) if tp + fp + fn else nan,
            "precision": tp / (tp + fp) if tp + fp else nan, "recall": tp / (tp + fn) if tp + fn else nan}


def fscore_by_range(record: dict, cls: str) -> dict[str, list]:
    """{range bin: [F per value]} of one class (the "by range bin on demand" view)."""
    bins = list(record["metrics"][0]["detection"]["fscore"][cls]) if record["metrics"] else []
    return {b: [r["detection"]["fscore"][cls][b] for r in record["metrics"]] for b in bins}


def curves(record: dict) -> dict[str, dict[str, list]]:
    runs, name = record["metrics"], record["param"]
    if name == "model.p_occ":
        return {"RDM MAE (m)": {"RDM MAE": [r["freespace"]["rdm_mae"] for r in runs]},
                "RDM IoU": {"RDM IoU": [r["freespace"]["rdm_iou"] for r in runs]}}
    classes = [name.rsplit(".", 1)[1]] if name.startswith("model.score_thresholds.") else list(CLASS_NAMES)
    out: dict[str, dict[str, list]] = {}
    out["F-score (all ranges)"] = {c: [pooled(r["detection"], c)["f"] for r in runs] for c in classes}
    if name.startswith("labels."):
        out["labels over the sequence"] = {k: [r["labels"][k] for r in runs] for k in ("kept", "dropped")}
        return out
    pr: dict[str, list] = {}
    for c in classes:
        pr[f"{c} precision"] = [pooled(r["detection"], c)["precision"] for r in runs]
        pr[f"{c} recall"] = [pooled(r["detection"], c)["recall"] for r in runs]
    out["precision / recall"] = pr
    if name.startswith("accum."):
        out["AP"] = {"mAP": [r["detection"]["map"] for r in runs],
                     **{c: [r["detection"]["ap"][c] for r in runs] for c in classes}}
    return out
