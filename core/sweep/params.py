"""The parameters a sweep can move, which pipeline stage each one feeds, and how to set it.

Stages, from the cheapest to recompute to the dearest:

* ``decode``: the per-class score thresholds (``model.score_thresholds.<class>``). Only the F-score
  tables change; the network output decoded at the evaluation's low score floor is reused.
* ``rdm``: ``model.p_occ``, the occupancy probability at which a radial-distance-map ray stops. The
  cached p_occ maps are reused; only the RDM metrics change. The evaluation reads the RDM threshold
  from ``eval.rdm_p_occ``, so a sweep value sets both ``model.p_occ`` and ``eval.rdm_p_occ``.
* ``labels``: the label clean-up (``labels.min_radar_points``, ``labels.filter_range_m``). Propagation
  is rerun on the cached accumulation; the network output is reused.
* ``input``: the accumulation (``accum.rcs_min_dbsm``, ``accum.window_s``). Accumulation, raster,
  labels, free-space targets and the network are rerun for every value.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import Callable

from core.config import Config
from core.errors import DataError
from core.sweep.curves import pooled
from core.types import CLASS_NAMES

__all__ = ["Param", "PARAMS", "param", "parse_values", "config_with", "value_of", "pooled_fscore"]


@dataclass(frozen=True)
class Param:
    """One sweepable parameter: its dotted name, the stage it feeds, its type and the metric it is
    judged by (``metric(run) -> float``, ``goal`` "max" or "min")."""

    name: str
    stage: str
    kind: type
    metric_name: str
    metric: Callable[[dict], float]
    goal: str = "max"
    lo: float = -math.inf
    hi: float = math.inf


def pooled_fscore(detection: dict, cls: str) -> float:
    """F-score of one class over all range bins, from the TP / FP / FN counts at the operating point."""
    return pooled(detection, cls)["f"]


def _mean_f(run: dict) -> float:
    vals = [pooled_fscore(run["detection"], c) for c in CLASS_NAMES]
    vals = [v for v in vals if not math.isnan(v)]
    return sum(vals) / len(vals) if vals else math.nan


def _class_f(cls: str) -> Callable[[dict], float]:
    return lambda run: pooled_fscore(run["detection"], cls)


PARAMS: dict[str, Param] = {
    **{f"model.score_thresholds.{c}": Param(f"model.score_thresholds.{c}", "decode", float,
                                           f"detection.fscore_pooled.{c}", _class_f(c), "max", 0.0, 1.0)
       for c in CLASS_NAMES},
    "model.p_occ": Param("model.p_occ", "rdm", float, "freespace.rdm_mae",
                         lambda run: float(run["freespace"]["rdm_mae"]), "min", 0.0, 1.0),
    "labels.min_radar_points": Param("labels.min_radar_points", "labels", int, "detection.fscore_pooled.mean",
                                     _mean_f, "max", 0, 1_000_000),
    "labels.filter_range_m": Param("labels.filter_range_m", "labels", float, "detection.fscore_pooled.mean",
                                   _mean_f, "max", 0.0, 100_000.0),
    "accum.rcs_min_dbsm": Param("accum.rcs_min_dbsm", "input", float, "detection.map",
                                lambda run: float(run["detection"]["map"]), "max", -200.0, 200.0),
    "accum.window_s": Param("accum.window_s", "input", float, "detection.map",
                            lambda run: float(run["detection"]["map"]), "max", 1e-6, 60.0),
}


def param(name: str) -> Param:
    """The :class:`Param` called ``name``; DataError listing the names otherwise."""
    if name not in PARAMS:
        raise DataError(f"--param {name!r} is not one of {list(PARAMS)}")
    return PARAMS[name]


def parse_values(p: Param, text: str) -> list:
    """``"0.3,0.4,0.5"`` -> [0.3, 0.4, 0.5] of the parameter's type, checked against its bounds."""
    out = []
    for part in str(text).split(","):
        part = part.strip()
        if not part:
            continue
        try:
            v = p.kind(float(part)) if p.kind is float else p.kind(part)
        except ValueError:
            raise DataError(f"--values: {part!r} is not a valid {p.kind.__name__} for {p.name}") from None
        if isinstance(v, float) and not math.isfinite(v):
            raise DataError(f"--values: {part!r} is not finite ({p.name})")
        if not (p.lo <= v <= p.hi) or (p.stage in ("decode", "rdm") and not (0.0 < v < 1.0)):
            raise DataError(f"--values: {v} is out of range for {p.name}")
        out.append(v)
    if not out:
        raise DataError(f"--values {text!r}: give at least one value")
    if len(set(out)) != len(out):
        raise DataError(f"--values {text!r}: a value appears twice")
    return out


def config_with(cfg: Config, name: str, value: float) -> Config:
    """``cfg`` with the parameter ``name`` set to ``value`` (config validation applies: DataError)."""
    p = param(name)
    if p.stage == "decode":
        k = CLASS_NAMES.index(name.rsplit(".", 1)[1])
        th = list(cfg.model.score_thresholds)
        th[k] = float(value)
        return cfg.replace(model=dataclasses.replace(cfg.model, score_thresholds=(th[0], th[1], th[2])))
    if name == "model.p_occ":
        return cfg.replace(model=dataclasses.replace(cfg.model, p_occ=float(value)),
                           eval=dataclasses.replace(cfg.eval, rdm_p_occ=float(value)))
    section, field = name.split(".")
    return cfg.replace(**{section: dataclasses.replace(getattr(cfg, section), **{field: p.kind(value)})})


def value_of(cfg: Config, name: str) -> float:
    """The parameter's current value in ``cfg`` (for score thresholds the class's own entry; for
    ``model.p_occ`` the evaluation's ``eval.rdm_p_occ``, which is what the metrics read)."""
    p = param(name)
    if p.stage == "decode":
        return float(cfg.model.score_thresholds[CLASS_NAMES.index(name.rsplit(".", 1)[1])])
    if name == "model.p_occ":
        return float(cfg.eval.rdm_p_occ)
    section, field = name.split(".")
    return p.kind(getattr(getattr(cfg, section), field))
