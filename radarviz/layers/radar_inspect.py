"""Asking a radar detection what it is, and drawing points at a size on the screen.

:func:`pick_detection` finds the detection a click ray points at (rig frame); :func:`detection_facts`
lists what is known about it: RCS, doppler (measured and ego-motion compensated), sensor, age,
azimuth / elevation, provenance where the source knows it (the synthetic world), and every other
numeric per-detection column the points carry (vendor extras), by name.

:func:`world_point_size` turns a size in screen pixels into viser's point size, which is in world
units: viser 1.1.1's point shader draws ``gl_PointSize = size * H / (tan(fov / 2) * depth)`` pixels
(``ThreeAssets.tsx``; H the canvas height in CSS pixels, depth the point's distance along the view), so
at the camera's distance to its look-at point a point is ``px`` pixels wide when
``size = px * tan(fov / 2) * distance / H``.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Any

import numpy as np

from core.types import PROVENANCE_NAMES, RadarPoints

__all__ = ["pick_detection", "detection_facts", "world_point_size", "PICK_RADIUS_M", "facts_markdown"]

PICK_RADIUS_M = 0.8  # a click ray passing this close (m) to a detection picks it
_KNOWN = ("xyz", "doppler", "doppler_comp", "rcs", "azimuth", "elevation", "t", "sensor", "age", "provenance")


def pick_detection(xyz: np.ndarray, origin: Any, direction: Any, radius_m: float = PICK_RADIUS_M) -> int | None:
    """Index of the detection (xyz (N, 3), rig frame) nearest to a click ray (origin, direction in the
    same frame) among those within ``radius_m`` of the ray and in front of the camera; ties go to the
    one nearest the camera. None when none is that close."""
    p = np.asarray(xyz, np.float64).reshape(-1, 3)
    if not len(p) or origin is None or direction is None:
        return None
    o, d = np.asarray(origin, np.float64), np.asarray(direction, np.float64)
    n = float(np.linalg.norm(d))
    if not n or not np.all(np.isfinite(o)) or not np.all(np.isfinite(d)):
        return None
    d = d / n
    along = (p - o) @ d  # (N,) distance along the ray
    off = np.linalg.norm(p - o - along[:, None] * d[None], axis=1)
    ok = (along > 0) & (off <= radius_m)
    if not np.any(ok):
        return None
    idx = np.flatnonzero(ok)
    return int(idx[np.lexsort((along[idx], off[idx]))[0]])


def _num(v: Any) -> str:
    f = float(v)
    return f"{f:.3g}" if abs(f) < 1e4 else f"{f:.6g}"


def detection_facts(pts: RadarPoints, i: int, sensor_names: list[str] | None = None) -> list[tuple[str, str]]:
    """(name, value with unit) of detection ``i``: the known columns first, then any other numeric
    per-detection column (a field of the points, or a mapping of columns such as ``extra``) by name."""
    out = [("position (rig)", f"x {pts.xyz[i, 0]:.2f} m, y {pts.xyz[i, 1]:.2f} m, z {pts.xyz[i, 2]:.2f} m"),
           ("range", f"{float(np.hypot(pts.xyz[i, 0], pts.xyz[i, 1])):.2f} m"),
           ("RCS", f"{float(pts.rcs[i]):.1f} dBsm"),
           ("doppler (measured)", f"{float(pts.doppler[i]):+.2f} m/s"),
           ("doppler (ego-motion compensated)", f"{float(pts.doppler_comp[i]):+.2f} m/s"),
           ("azimuth / elevation (sensor)", f"{math.degrees(float(pts.azimuth[i])):.1f}° / "
                                            f"{math.degrees(float(pts.elevation[i])):.1f}°")]
    s = int(pts.sensor[i])
    name = sensor_names[s] if sensor_names is not None and 0 <= s < len(sensor_names) else None
    out.append(("sensor", f"{s}" + (f" ({name})" if name else "")))
    if pts.age is not None:
        out.append(("age", f"{float(pts.age[i]) * 1e3:.0f} ms"))
    if pts.provenance is not None:
        code = int(pts.provenance[i])
        out.append(("provenance", PROVENANCE_NAMES[code] if 0 <= code < len(PROVENANCE_NAMES) else str(code)))
    n = len(pts.rcs)
    extras: list[tuple[str, Any]] = []
    for f in dataclasses.fields(pts):
        if f.name in _KNOWN or f.name.startswith("_"):
            continue
        v = getattr(pts, f.name)
        if isinstance(v, dict):
            extras += [(str(k), c) for k, c in v.items()]
        else:
            extras.append((f.name, v))
    for k, c in extras:
        a = np.asarray(c) if c is not None else None
        if a is not None and a.ndim == 1 and len(a) == n and np.issubdtype(a.dtype, np.number):
            out.append((k, _num(a[i])))
    return out


def facts_markdown(facts: list[tuple[str, str]], index: int) -> str:
    """The facts as a small two-column markdown table (the Radar layer's "Detection" panel)."""
    rows = [f"**Detection {index}** (click another to ask it)", "", "| | |", "|---|---|"]
    rows += [f"| {k} | {v} |" for k, v in facts]
    return "\n".join(rows)


def world_point_size(px: float, fov_rad: float, distance_m: float, height_px: float,
                     lo: float = 0.03, hi: float = 3.0) -> float:
    """Viser's point size (m) that draws ``px`` screen pixels at ``distance_m`` from a camera of vertical
    field of view ``fov_rad`` and canvas height ``height_px``, clipped to [lo, hi] m."""
    if not (height_px > 0 and 0 < fov_rad < math.pi and distance_m > 0):
        return float(np.clip(0.6, lo, hi))
    return float(np.clip(px * math.tan(fov_rad / 2) * distance_m / height_px, lo, hi))
