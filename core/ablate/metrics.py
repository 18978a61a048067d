"""The metrics an ablation reports per run, read from a ``core.evaluate.evaluate_frames`` result."""

from __future__ import annotations

import math

__all__ = ["METRICS", "run_metrics"]

# metric key -> (label, True when higher is better)
METRICS: dict[str, tuple[str, bool]] = {
    "map": ("mAP", True),
    "ap_vehicle": ("vehicle AP", True),
    "ap_pedestrian": ("pedestrian AP", True),
    "ap_cyclist": ("cyclist AP", True),
    "f_vehicle": ("vehicle F", True),
    "f_pedestrian": ("pedestrian F", True),
    "fs_iou": ("free-space IoU", True),
    "rdm_mae": ("RDM MAE (m)", False),
}


def _pooled_f(det: dict, cls: str) -> float:
    c = det["counts"][cls]
    tp = sum(v["tp"] for v in c.values())
    fp = sum(v["fp"] for v in c.values())
    fn = sum(v["fn"] for v in c.values())
    return 2 * tp / (2 * tp + fp + fn) if tp + fp + fn else math.nan


def run_metrics(result: dict) -> dict[str, float]:
    """The report's metrics (:data:`METRICS`) from an ``evaluate_frames`` result."""
    det, fs = result["detection"], result["freespace"]
    out = {"map": det["map"], "f_vehicle": _pooled_f(det, "vehicle"), "f_pedestrian": _pooled_f(det, "pedestrian"),
           "fs_iou": fs["iou"], "rdm_mae": fs["rdm_mae"]}
    for cls in ("vehicle", "pedestrian", "cyclist"):
        out[f"ap_{cls}"] = det["ap"][cls]
    return {k: float(out[k]) for k in METRICS}
