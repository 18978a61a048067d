"""Evaluation metrics of the paper's section IV: detection (AP, F-score by range), free space
(accuracy, IoU, RDM MAE / IoU, OccupancyNet comparison), the report tables and plots."""

from core.metrics.detection import DetectionEvaluator
from core.metrics.freespace import FreespaceEvaluator

__all__ = ["DetectionEvaluator", "FreespaceEvaluator"]
