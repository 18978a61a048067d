"""The parameters a sweep can move, which stage of the sweep each one feeds, and how to set it.

The parameters are the tunables of :mod:`core.tunables` that have sweep values (one registry for the
Thresholds panel, state.toml, the sweeps and the pipeline); this module adds what a sweep needs of
each: the metric it is judged by and which part of the sweep's cache it recomputes. Sweep stages, from
the cheapest to recompute to the dearest (the tunable's pipeline stage -> the sweep stage):

* ``decode``: the per-class score thresholds (``model.score_thresholds.<class>``). Only the F-score
  tables change; the network output decoded at the evaluation's low score floor is reused.
* ``rdm``: ``model.p_occ``, the occupancy probability at which a radial-distance-map ray stops (the
  one RDM threshold: the app draws with it and the evaluation scores with it). The cached p_occ maps
  are reused; only the RDM metrics change.
* ``labels`` (pipeline stage ``propagate``): the label clean-up (``labels.min_radar_points``,
  ``labels.filter_range_m``). Propagation is rerun on the cached accumulation; the network output is reused.
* ``input`` (pipeline stage ``accumulate``): ``accum.rcs_min_dbsm``, ``accum.window_s``. Accumulation,
  raster, labels, free-space targets and the network are rerun for every value.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Callable

from core import tunables
from core.config import Config
from core.errors import DataError
from core.sweep.curves import pooled
from core.tunables import TUNABLES, Tunable, tunable
from core.types import CLASS_NAMES

__all__ = ["Param", "PARAMS", "param", "parse_values", "config_with", "value_of", "pooled_fscore", "default_values"]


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


_SWEEP_STAGE = {"decode": "decode", "rdm": "rdm", "propagate": "labels", "accumulate": "input"}


def _map(run: dict) -> float:
    return float(run["detection"]["map"])


def _rdm_mae(run: dict) -> float:
    return float(run["freespace"]["rdm_mae"])


def _param(t: Tunable) -> Param:
    """The sweep's view of tunable ``t``: its stage, type, bounds and the metric that judges it."""
    stage = _SWEEP_STAGE[t.stage]
    if stage == "decode":
        cls = t.name.rsplit(".", 1)[1]
        return Param(t.name, stage, t.kind, f"detection.fscore_pooled.{cls}", _class_f(cls), "max", 0.0, 1.0)
    if stage == "rdm":
        return Param(t.name, stage, t.kind, "freespace.rdm_mae", _rdm_mae, "min", 0.0, 1.0)
    if stage == "labels":
        hi = 1_000_000 if t.kind is int else 100_000.0
        return Param(t.name, stage, t.kind, "detection.fscore_pooled.mean", _mean_f, "max", 0, hi)
    lo, hi = {"accum.window_s": (1e-6, 60.0)}.get(t.name, (-200.0, 200.0))
    return Param(t.name, stage, t.kind, "detection.map", _map, "max", lo, hi)


# every tunable with sweep values, in the registry's order
PARAMS: dict[str, Param] = {name: _param(t) for name, t in TUNABLES.items() if t.sweep}


def default_values(name: str) -> str:
    """The values a sweep of ``name`` tries by default, as the ``--values`` text ("0.3,0.4,0.5")."""
    return ",".join(f"{v:g}" for v in tunable(name).sweep)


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
    param(name)
    return tunables.config_with(cfg, name, value)


def value_of(cfg: Config, name: str) -> float:
    """The parameter's current value in ``cfg`` (for score thresholds the class's own entry)."""
    param(name)
    return tunables.value_of(cfg, name)
