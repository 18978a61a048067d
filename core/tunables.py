"""The tunable thresholds, named once: what the Thresholds panel shows, what a session's state.toml
keeps, what a sweep can move, which pipeline stage each one feeds, and the values a sweep tries.

Adding a threshold is one :class:`Tunable` in :data:`TUNABLES`: the panel grows a slider in its
folder, state.toml saves and restores it, ``radarviz sweep --param NAME`` and the Sweep panel offer it
(when it has sweep values), and the app's pipeline recomputes from ``stage`` on when it moves.

A tunable's ``name`` is its dotted place in :class:`core.config.Config` (``"accum.rcs_min_dbsm"``);
one entry of a tuple field is addressed by the entry's name (``"model.score_thresholds.vehicle"``,
``"model.free_split.occupied"``). :func:`value_of` reads and :func:`config_with` writes it (the
section's own validation applies). Stages, from the dearest to recompute to the cheapest:
``accumulate`` (accumulation, raster, network and everything after), ``propagate`` (label clean-up:
propagation and metrics), ``decode`` (the class score thresholds: decoding and metrics), ``rdm``
(the RDM on the cached p_occ map and the free-space metrics), ``metrics`` (the free-space metrics
and the colours of the p_occ layer only).
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import Any

from core.config import Config
from core.config_checks import FieldError
from core.errors import DataError
from core.types import CLASS_NAMES

__all__ = ["Tunable", "TUNABLES", "STAGES", "tunable", "value_of", "config_with", "values_of", "with_values",
           "stage_values",
           "SCORE_FLOOR"]

STAGES = ("accumulate", "propagate", "decode", "rdm", "metrics")  # dearest first
SCORE_FLOOR = 0.05  # the lowest class threshold: the app decodes its candidates once at this score
# entries of the tuple fields, by name
_ENTRIES = {"model.score_thresholds": CLASS_NAMES, "model.free_split": ("free", "occupied")}


@dataclass(frozen=True)
class Tunable:
    """One threshold. ``lo`` / ``hi`` / ``step``: the slider's range and step (in ``unit``); values
    outside the range are still valid configs (config validation decides), the slider just ends
    there. ``kind``: float or int. ``sweep``: the values a sweep tries by default (empty: not swept)."""

    name: str
    label: str
    unit: str
    lo: float
    hi: float
    step: float
    stage: str
    folder: str
    sweep: tuple[float, ...] = ()
    kind: type = float

    @property
    def field(self) -> tuple[str, str, int | None]:
        """(section, field, index into the tuple field or None)."""
        return _place(self.name)

    def slider_label(self) -> str:
        return f"{self.label} ({self.unit})" if self.unit else self.label


def _scores() -> list[Tunable]:
    return [Tunable(f"model.score_thresholds.{c}", f"{c} score", "", SCORE_FLOOR, 0.95, 0.05, "decode",
                    "Detection scores", (0.1, 0.2, 0.3, 0.4, 0.5, 0.6, 0.7, 0.8, 0.9)) for c in CLASS_NAMES]


TUNABLES: dict[str, Tunable] = {t.name: t for t in [
    Tunable("accum.rcs_min_dbsm", "RCS cutoff", "dBsm", -60.0, 10.0, 1.0, "accumulate", "Radar input",
            (-60.0, -50.0, -40.0, -30.0, -20.0, -10.0)),
    Tunable("accum.window_s", "Accumulation window", "s", 0.1, 1.0, 0.05, "accumulate", "Radar input",
            (0.1, 0.25, 0.5, 1.0)),
    Tunable("labels.min_radar_points", "Min detections per label", "", 0, 20, 1, "propagate", "Label propagation",
            (0, 1, 2, 3, 4, 6, 8, 12), kind=int),
    Tunable("labels.filter_range_m", "Filter range", "m", 10.0, 100.0, 5.0, "propagate", "Label propagation",
            (30.0, 40.0, 50.0, 60.0, 70.0, 80.0, 100.0)),
    Tunable("model.p_occ", "p_occ (RDM)", "", 0.05, 0.95, 0.05, "rdm", "Free space",
            (0.2, 0.3, 0.4, 0.5, 0.6, 0.7, 0.8)),
    Tunable("model.free_split.free", "Free below", "", 0.05, 0.5, 0.05, "metrics", "Free space"),
    Tunable("model.free_split.occupied", "Occupied above", "", 0.5, 0.95, 0.05, "metrics", "Free space"),
    *_scores(),
]}


def _place(name: str) -> tuple[str, str, int | None]:
    parts = name.split(".")
    if len(parts) == 3 and ".".join(parts[:2]) in _ENTRIES and parts[2] in _ENTRIES[".".join(parts[:2])]:
        return parts[0], parts[1], _ENTRIES[".".join(parts[:2])].index(parts[2])
    if len(parts) == 2:
        return parts[0], parts[1], None
    raise DataError(f"{name!r} is not a config key 'section.field' or 'section.field.entry'")


def tunable(name: str) -> Tunable:
    """The :class:`Tunable` called ``name``; DataError listing the names otherwise."""
    t = TUNABLES.get(name)
    if t is None:
        raise DataError(f"{name!r} is not one of the thresholds {list(TUNABLES)}")
    return t


def value_of(cfg: Config, name: str) -> Any:
    """The threshold's value in ``cfg`` (an int for int tunables)."""
    t = tunable(name)
    sec, field, k = t.field
    v = getattr(getattr(cfg, sec), field)
    v = v[k] if k is not None else v
    return t.kind(v)


def config_with(cfg: Config, name: str, value: float) -> Config:
    """``cfg`` with threshold ``name`` set to ``value``; DataError when the section refuses it
    (out of its bounds, not finite, or the split's order broken)."""
    t = tunable(name)
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise DataError(f"{name}: expected a number, got {value!r}")
    if not math.isfinite(float(value)):
        raise DataError(f"{name}: must be finite (got {value})")
    if t.kind is int and float(value) != int(value):
        raise DataError(f"{name}: expected a whole number, got {value!r}")
    sec, field, k = t.field
    section = getattr(cfg, sec)
    v: Any = t.kind(value)
    if k is not None:
        old = list(getattr(section, field))
        old[k] = float(v)
        v = tuple(old)
    try:
        new = dataclasses.replace(section, **{field: v})
    except FieldError as e:
        raise DataError(f"{name}: {e.reason}") from None
    return cfg.replace(**{sec: new})


def stage_values(cfg: Config, *stages: str) -> tuple:
    """The values of the tunables that feed any of ``stages``, in the registry's order (cache keys)."""
    for st in stages:
        if st not in STAGES:
            raise DataError(f"stage {st!r} is not one of {list(STAGES)}")
    return tuple(value_of(cfg, name) for name, t in TUNABLES.items() if t.stage in stages)


def values_of(cfg: Config) -> dict[str, Any]:
    """Every threshold's value in ``cfg``, by name (what state.toml keeps)."""
    return {name: value_of(cfg, name) for name in TUNABLES}


def with_values(cfg: Config, values: dict[str, Any]) -> Config:
    """``cfg`` with each named threshold set (applied in :data:`TUNABLES` order, so a split's two
    entries are checked together at the end: free below occupied)."""
    for name in values:
        tunable(name)
    pairs: dict[tuple[str, str], list[str]] = {}
    for name in TUNABLES:
        if name in values:
            sec, field, k = TUNABLES[name].field
            pairs.setdefault((sec, field), []).append(name)
    for (sec, field), names in pairs.items():
        section = getattr(cfg, sec)
        if len(names) == 1 and TUNABLES[names[0]].field[2] is None:
            cfg = config_with(cfg, names[0], values[names[0]])
            continue
        cur = list(getattr(section, field))
        for n in names:
            val = values[n]
            if isinstance(val, bool) or not isinstance(val, (int, float)) or not math.isfinite(float(val)):
                raise DataError(f"{n}: expected a finite number, got {val!r}")
            k = TUNABLES[n].field[2]
            if k is None:  # a tuple field is addressed by its entries only
                raise DataError(f"{n}: not an entry of {sec}.{field}")
            cur[k] = float(val)
        try:
            cfg = cfg.replace(**{sec: dataclasses.replace(section, **{field: tuple(cur)})})
        except FieldError as e:
            raise DataError(f"{names[0].rsplit('.', 1)[0]}: {e.reason}") from None
    return cfg
