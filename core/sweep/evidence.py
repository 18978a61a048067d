"""The evidence beside a threshold, for one frame: what the RCS cut removes, how many detections each
label has against the minimum, how p_occ is spread around its threshold. Pure numpy, rig frame.
"""

from __future__ import annotations

import numpy as np

from core.types import CLASS_NAMES, Boxes

__all__ = ["points_in_labels", "rcs_evidence", "count_evidence", "p_occ_evidence", "RCS_EDGES_DBSM"]

RCS_EDGES_DBSM = np.arange(-80.0, 60.0 + 1e-9, 2.5)  # histogram bins (dBsm)


def points_in_labels(xy: np.ndarray, boxes: Boxes, margin_m: float = 0.0) -> np.ndarray:
    """(N,) int8: the class of the first label whose BEV footprint (grown by ``margin_m``) holds each
    point, -1 for none. xy (N, 2) and boxes in the same frame (metres)."""
    xy = np.asarray(xy, np.float64).reshape(-1, 2)
    out = np.full(len(xy), -1, np.int8)
    if len(boxes) == 0 or len(xy) == 0:
        return out
    c = np.asarray(boxes.center, np.float64)[:, :2]
    s = np.asarray(boxes.size, np.float64)
    yaw = np.asarray(boxes.yaw, np.float64)
    label = np.asarray(boxes.label, np.int8)
    ok = np.all(np.isfinite(c), axis=1) & np.all(np.isfinite(s[:, :2]), axis=1) & np.isfinite(yaw)
    # each box tests only the points within its grown footprint's circle in x (points sorted by x
    # once), as (box, point) pairs in one vectorised pass: ~100 labels and thousands of detections
    order = np.argsort(xy[:, 0], kind="stable")
    xs = xy[order, 0]
    half = np.hypot(np.abs(s[:, 0]) / 2 + margin_m, np.abs(s[:, 1]) / 2 + margin_m)
    boxes_ok = np.flatnonzero(ok)
    lo = np.searchsorted(xs, c[boxes_ok, 0] - half[boxes_ok], side="left")
    hi = np.searchsorted(xs, c[boxes_ok, 0] + half[boxes_ok], side="right")
    n = np.maximum(hi - lo, 0)
    if n.sum() == 0:
        return out
    bm = np.repeat(boxes_ok, n)  # (P,) box of each pair
    start = np.repeat(lo - np.cumsum(n) + n, n)  # (P,) so that start + arange(P) walks each slice
    pi = order[start + np.arange(len(bm))]  # (P,) point of each pair
    d = xy[pi] - c[bm]
    cos, sin = np.cos(yaw[bm]), np.sin(yaw[bm])
    along = d[:, 0] * cos + d[:, 1] * sin
    across = -d[:, 0] * sin + d[:, 1] * cos
    inside = (np.abs(along) <= s[bm, 0] / 2 + margin_m) & (np.abs(across) <= s[bm, 1] / 2 + margin_m)
    bm, pi = bm[inside], pi[inside]  # box ascending
    pts, first = np.unique(pi, return_index=True)  # first pair of each point: its first label
    out[pts] = label[bm[first]]
    return out


def rcs_evidence(rcs: np.ndarray, label_class: np.ndarray, cutoff_dbsm: float,
                 edges: np.ndarray = RCS_EDGES_DBSM) -> dict:
    """Histogram of the accumulation's RCS (all detections, before the cut) and what the cut removes.

    rcs (N,) dBsm; label_class (N,) from :func:`points_in_labels`. Returns {"edges", "counts",
    "counts_in_labels", "cutoff", "removed": N below the cutoff, "removed_in_labels": {class: n}}.
    Values outside the edges are counted in the first / last bin.
    """
    r = np.asarray(rcs, np.float64)
    lc = np.asarray(label_class)
    clipped = np.clip(r, edges[0], edges[-1])
    below = r < cutoff_dbsm
    return {"edges": edges, "counts": np.histogram(clipped, edges)[0],
            "counts_in_labels": np.histogram(clipped[lc >= 0], edges)[0], "cutoff": float(cutoff_dbsm),
            "removed": int(below.sum()),
            "removed_in_labels": {c: int((below & (lc == k)).sum()) for k, c in enumerate(CLASS_NAMES)}}


def count_evidence(radar_count: np.ndarray, distance_m: np.ndarray, min_points: int, filter_range_m: float) -> dict:
    """Histogram of radar detections per label (labels within the filter range; the rest are kept
    whatever their count) and how many fall below the minimum. {"edges", "counts", "min", "below",
    "within", "beyond"}."""
    n = np.asarray(radar_count, np.int64)
    within = np.asarray(distance_m, np.float64) <= filter_range_m
    top = int(max(n[within].max() if within.any() else 0, min_points) + 2)
    edges = np.arange(0, top + 1) - 0.5
    return {"edges": edges, "counts": np.histogram(n[within], edges)[0], "min": int(min_points),
            "below": int((n[within] < min_points).sum()), "within": int(within.sum()),
            "beyond": int((~within).sum())}


def p_occ_evidence(p_occ: np.ndarray, threshold: float, n_bins: int = 50) -> dict:
    """Histogram of one frame's p_occ over [0, 1] with the threshold. {"edges", "counts", "threshold",
    "above": cells at or above it}."""
    p = np.asarray(p_occ, np.float64).ravel()
    edges = np.linspace(0.0, 1.0, n_bins + 1)
    return {"edges": edges, "counts": np.histogram(np.clip(p, 0, 1), edges)[0], "threshold": float(threshold),
            "above": int((p >= threshold).sum())}
