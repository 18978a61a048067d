"""Which driver field feeds which radarviz radar column: aliases matched case-insensitively.

A driver's field name is compared after lower-casing and removing underscores, and also with a one-letter
type prefix removed (ARS548's ``f_range`` / ``s_rcs`` / ``u_invalidflags``); a dotted name (a field of a
nested struct, ``general.dist_long``) is compared by its last part. ``[radar.fields]`` in the mapping
names a field for a column outright, beside the aliases.

Columns (units as radarviz stores them, in the sensor frame): x y z (m), range (m), azimuth / elevation
(rad, or degrees converted), doppler (radial velocity, m/s, positive away), vrel_long / vrel_lat (the
relative velocity's components, m/s, projected on the line of sight when there is no radial velocity),
rcs (dBsm), doppler_comp (ego-motion compensated radial velocity), count (how many entries of a
fixed-size array are valid), invalid (the sensor's invalid flags: non-zero = dropped). Every other
numeric field is an *extra* kept per detection (SNR, variances, ...).
"""

from __future__ import annotations

import re
from dataclasses import dataclass, field
from typing import Iterable, Mapping

__all__ = ["ALIASES", "POSITION", "ColumnMap", "resolve", "norm", "RCS_PROXIES"]

ALIASES: dict[str, tuple[str, ...]] = {
    "x": ("x", "posX", "pos_x", "dist_long", "distlong", "dist_x"),
    "y": ("y", "posY", "pos_y", "dist_lat", "distlat", "dist_y"),
    "z": ("z", "posZ", "pos_z", "dist_z"),
    "rcs": ("rcs", "RCS", "rcs0", "rcs_dbsm"),
    "doppler": ("doppler", "v_r", "VrelRad", "vrel_rad", "vrel", "radial_velocity", "doppler_velocity",
                "range_rate", "rangerate", "velocity", "vel", "v", "vr"),
    "doppler_comp": ("doppler_comp", "v_r_comp", "vr_comp", "doppler_compensated", "v_comp"),
    "vrel_long": ("vrel_long", "vrellong", "vrel_x"),
    "vrel_lat": ("vrel_lat", "vrellat", "vrel_y"),
    "azimuth": ("azimuth", "az", "AzAng", "azimuth_angle", "azimuthangle", "angle", "azi"),
    "elevation": ("elevation", "el", "ElAng", "elevation_angle", "elevationangle", "elev"),
    "range": ("range", "r", "distance", "dist", "rng", "radial_distance"),
    "count": ("numofdetections", "num_detections", "numdetections", "n_detections", "list_numofdetections",
              "num_of_detections", "numberofdetections", "detection_count", "num_clusters", "numofclusters",
              "n_clusters", "num_points"),
    "invalid": ("invalidflags", "invalid_flags", "invalid", "invalid_state"),
}
"""radarviz column -> driver spellings, first match wins (compared by :func:`norm`)."""

POSITION = "x / y (posX / posY, dist_long / dist_lat) or range + azimuth"
RCS_PROXIES = ("amplitude", "intensity", "power", "snr", "magnitude")
"""Fields taken as RCS (and said so) when a driver gives no RCS: TI mmWave's ``intensity`` is an SNR in dB."""

_PREFIX = re.compile(r"^[fsuib]_(?=.)")


def norm(name: str) -> tuple[str, ...]:
    """The spellings a driver field is compared by: its last dotted part lower-cased without underscores,
    and the same with a one-letter type prefix (``f_``, ``s_``, ``u_``, ``i_``, ``b_``) removed."""
    last = name.rsplit(".", 1)[-1].lower()
    out = [last.replace("_", "")]
    if _PREFIX.match(last):
        out.append(_PREFIX.sub("", last).replace("_", ""))
    return tuple(out)


_ALIAS_KEYS: dict[str, tuple[str, ...]] = {c: tuple(dict.fromkeys(a.lower().replace("_", "") for a in al))
                                           for c, al in ALIASES.items()}


@dataclass(frozen=True)
class ColumnMap:
    """radarviz column -> driver field name (None: not in the message), and the extras.

    ``proxy``: the field taken as RCS for want of one (see :data:`RCS_PROXIES`), else None."""

    fed: dict[str, str] = field(default_factory=dict)
    extras: tuple[str, ...] = ()
    proxy: str | None = None

    def get(self, column: str) -> str | None:
        return self.fed.get(column)

    @property
    def has_position(self) -> bool:
        return ("x" in self.fed and "y" in self.fed) or ("range" in self.fed and "azimuth" in self.fed)

    @property
    def has_velocity(self) -> bool:
        return "doppler" in self.fed or ("vrel_long" in self.fed and "vrel_lat" in self.fed)

    def missing(self) -> list[str]:
        """What a radar topic needs and this message lacks, in words (empty: usable)."""
        out = []
        if not self.has_position:
            out.append(f"a position ({POSITION})")
        if not self.has_velocity:
            out.append("a radial velocity (VrelRad, vrel, v_r, radial_velocity, doppler, velocity, or "
                       "vrel_long + vrel_lat)")
        if "rcs" not in self.fed:
            out.append("an RCS (rcs, RCS, rcs0; or [radar.fields] rcs = \"...\")")
        return out


def resolve(names: Iterable[str], overrides: Mapping[str, str] | None = None, *,
            numeric: Iterable[str] | None = None) -> ColumnMap:
    """Match driver field ``names`` (in message order) to radarviz columns.

    ``overrides`` ([radar.fields]) name a field per column outright; a named field the message lacks is
    ignored here (the caller reports it). ``numeric`` (default: all names) are the fields that may become
    extras."""
    names = list(names)
    overrides = dict(overrides or {})
    fed: dict[str, str] = {c: f for c, f in overrides.items() if f in names}
    used = set(fed.values())
    keyed: dict[str, list[str]] = {}
    for n in names:
        for k in norm(n):
            keyed.setdefault(k, []).append(n)
    for col, keys in _ALIAS_KEYS.items():
        if col in fed or col in overrides:
            continue
        for k in keys:
            hit = next((n for n in keyed.get(k, ()) if n not in used), None)
            if hit is not None:
                fed[col] = hit
                used.add(hit)
                break
    proxy = None
    if "rcs" not in fed and "rcs" not in overrides:
        for k in RCS_PROXIES:
            hit = next((n for n in keyed.get(k, ()) if n not in used), None)
            if hit is not None:
                fed["rcs"], proxy = hit, hit
                used.add(hit)
                break
    extras = tuple(n for n in (names if numeric is None else numeric) if n not in used)
    return ColumnMap(fed, extras, proxy)
