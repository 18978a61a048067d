"""The bag's label sidecar (:mod:`core.sources.labelfiles.bag_sidecar`) matched to the bag's LiDAR frames.

Boxes come back in the rig frame at each frame's time; a sidecar in the world frame is moved there with
the bag's ego poses.
"""

from __future__ import annotations

import warnings
from pathlib import Path
from typing import Callable

import numpy as np

from core import geometry
from core.errors import DataError, SkippedSweepWarning
from core.sources.bounds import BOUNDS
from core.sources.labelfiles import bag_sidecar
from core.types import Boxes

__all__ = ["frame_labels"]


def _read_checked(p: Path) -> tuple[str, float, list[tuple[float, Boxes]]]:
    try:
        with np.errstate(all="raise"):  # a number that does not fit its column is an error, not a warning
            frame_id, tol, entries = bag_sidecar.read(p)
    except DataError:
        raise
    except (TypeError, ValueError, AttributeError, FloatingPointError, OverflowError) as e:
        raise DataError(f"label sidecar is malformed ({type(e).__name__}: {e})", path=p) from None
    if not (isinstance(tol, float) and np.isfinite(tol) and tol >= 0):
        raise DataError(f"time_tolerance_s must be a finite number >= 0, got {tol!r}", path=p)
    for t, b in entries:
        if not np.isfinite(t):
            raise DataError(f"a labelled frame has time {t!r}", path=p)
        bad = [f for f in ("center", "size", "yaw", "velocity") if not np.isfinite(getattr(b, f)).all()]
        if bad or (b.size <= 0).any() or (np.abs(b.center) > BOUNDS["x"][1]).any():
            why = "non-finite " + ", ".join(bad) if bad else "a size <= 0 or a centre beyond 10 km"
            raise DataError(f"the labelled frame at t={t} has a box with {why}", path=p)
    return frame_id, tol, entries


def frame_labels(p: Path, times: np.ndarray, *, base_frame: str, world_frame: str,
                 pose_at: Callable[[float], np.ndarray]) -> list[Boxes | None]:
    """Boxes per frame time ``times`` (s): the sidecar's nearest labelled frame within its tolerance, else None.

    ``pose_at(t)`` -> world_from_rig (4,4). Labelled frames with no frame close enough are ignored with a
    :class:`SkippedSweepWarning`; a sidecar in a frame that is neither ``base_frame`` nor ``world_frame``
    is a DataError."""
    frame_id, tol, entries = _read_checked(p)
    out: list[Boxes | None] = [None] * len(times)
    if not len(times):
        return out
    unmatched = 0
    for t, b in entries:
        i = int(np.clip(np.searchsorted(times, t), 1, len(times) - 1)) if len(times) > 1 else 0
        if len(times) > 1 and abs(times[i - 1] - t) <= abs(times[i] - t):
            i -= 1
        if abs(times[i] - t) > tol:
            unmatched += 1
            continue
        if frame_id.lstrip("/") not in (base_frame, ""):
            if frame_id.lstrip("/") != world_frame:
                raise DataError(f"labels are in frame {frame_id!r}, which is neither the base frame "
                                f"{base_frame!r} nor the world frame {world_frame!r}", path=p)
            W = pose_at(float(times[i]))
            c64 = geometry.apply(geometry.se3_inv(W), b.center.astype(np.float64))
            b = b.transformed(geometry.se3_inv(W))
            b.center = c64.astype(np.float32)
        out[i] = b
    if unmatched:
        warnings.warn(f"{p}: {unmatched} labelled frame(s) have no LiDAR frame within {tol} s; ignored",
                      SkippedSweepWarning, stacklevel=3)
    return out
