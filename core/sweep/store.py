"""A base pass on disk, so a later sweep of a decode-level or label parameter skips the network.

One ``<key>.npz`` per (checkpoint bytes, data, frames, config, score floor, precision): the decoded
boxes and labels per frame (concatenated columns + per-frame counts), the accumulated detections
(x, y) and raw labels when the pass kept them, the matching the score thresholds are counted from
(``core.sweep.operating``) when a sweep made it, and the base results as JSON. The p_occ maps are not
stored (``model.p_occ`` sweeps keep them in memory only). Files are written with
``core.fsio.atomic_write``; a file that does not read back is ignored (the pass is recomputed).
"""

from __future__ import annotations

import hashlib
import io
import json
from pathlib import Path

import numpy as np

from core.config import Config, to_dict
from core.fsio import atomic_write
from core.sweep.engine import FrameCache
from core.sweep.operating import MatchTable
from core.types import Boxes

__all__ = ["cache_key", "save_cache", "load_cache"]

_BOX_FIELDS = ("center", "size", "yaw", "label", "track_id", "velocity", "score", "ignore")
_MATCH_FIELDS = ("pred_score", "pred_status", "pred_bin", "gt_bin", "gt_matched_score")


def cache_key(checkpoint: Path, data: list[str], frames: list[list[int]], cfg: Config, min_score: float,
              precision: str, backend: str) -> str:
    """Hex digest of everything the base pass reads (the swept score thresholds excluded); ``frames``:
    the frames asked for per source (the pass stores which of them are labelled)."""
    h = hashlib.sha256()
    h.update(Path(checkpoint).read_bytes())
    c = to_dict(cfg)
    c["model"].pop("score_thresholds", None)
    c["model"].pop("p_occ", None)
    h.update(json.dumps({"data": data, "frames": frames, "cfg": c, "min_score": float(min_score),
                         "precision": precision, "backend": backend, "v": 2}, sort_keys=True).encode())
    return h.hexdigest()[:32]


def _pack(prefix: str, boxes: list[Boxes], out: dict) -> None:
    out[f"{prefix}_n"] = np.asarray([len(b) for b in boxes], np.int64)
    for f in _BOX_FIELDS:
        vals = [getattr(b, f) for b in boxes]
        if all(isinstance(v, np.ndarray) for v in vals):
            out[f"{prefix}_{f}"] = np.concatenate(vals, axis=0) if vals else np.zeros(0)


def _unpack(prefix: str, z: np.lib.npyio.NpzFile) -> list[Boxes]:
    n = z[f"{prefix}_n"]
    cut = np.cumsum(n)[:-1]
    cols = {f: np.split(z[f"{prefix}_{f}"], cut) for f in _BOX_FIELDS if f"{prefix}_{f}" in z}
    return [Boxes(**{f: cols[f][i] for f in cols}) for i in range(len(n))]


def save_cache(folder: Path, key: str, cache: FrameCache) -> Path:
    arrays: dict[str, np.ndarray] = {}
    _pack("preds", cache.preds, arrays)
    _pack("gts", cache.gts, arrays)
    if "points" in cache.needs:
        _pack("raw", cache.raw_boxes, arrays)
        arrays["points_n"] = np.asarray([len(p) for p in cache.points_xy], np.int64)
        arrays["points_xy"] = (np.concatenate(cache.points_xy) if cache.points_xy else np.zeros((0, 2), np.float32))
    meta = {"detection": cache.detection, "freespace": cache.freespace, "latency_ms": cache.latency_ms,
            "seconds": cache.seconds, "needs": sorted(cache.needs - {"p_occ"}), "session": cache.session,
            "plan_frames": cache.plan_frames}
    if cache.match is not None:  # the matching the score thresholds are counted from
        meta["match_key"] = [cache.match[0][0], list(cache.match[0][1])]
        for c, t in enumerate(cache.match[1]):
            for f in _MATCH_FIELDS:
                arrays[f"match{c}_{f}"] = getattr(t, f)
    arrays["meta"] = np.frombuffer(json.dumps(meta).encode(), np.uint8)
    buf = io.BytesIO()
    np.savez(buf, allow_pickle=True, **arrays)
    Path(folder).mkdir(parents=True, exist_ok=True)
    return atomic_write(Path(folder) / f"{key}.npz", buf.getvalue())


def load_cache(folder: Path, key: str, needs: frozenset[str]) -> FrameCache | None:
    """The stored pass, or None when absent, unreadable, or lacking what ``needs`` asks for."""
    path = Path(folder) / f"{key}.npz"
    if not path.is_file():
        return None
    try:
        with np.load(path, allow_pickle=False) as z:
            meta = json.loads(bytes(z["meta"]).decode())
            have = frozenset(meta["needs"])
            if not needs <= have:
                return None
            c = FrameCache(preds=_unpack("preds", z), gts=_unpack("gts", z), detection=meta["detection"],
                           freespace=meta["freespace"], latency_ms=list(meta["latency_ms"]),
                           seconds=float(meta["seconds"]), needs=have, session=str(meta.get("session") or ""),
                           plan_frames=meta.get("plan_frames"))
            if meta.get("match_key") is not None:
                mk = meta["match_key"]
                n = sum(1 for k in z.files if k.startswith("match") and k.endswith("_pred_score"))
                c.match = ((float(mk[0]), tuple(float(v) for v in mk[1])),
                           [MatchTable(**{f: z[f"match{i}_{f}"] for f in _MATCH_FIELDS}) for i in range(n)])
            if "points" in have:
                c.raw_boxes = _unpack("raw", z)
                c.points_xy = np.split(z["points_xy"], np.cumsum(z["points_n"])[:-1])
    except (OSError, ValueError, KeyError) as e:
        import warnings

        warnings.warn(f"sweep cache {path} does not read back ({type(e).__name__}: {e}); recomputing",
                      stacklevel=2)
        return None
    return c
