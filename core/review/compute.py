"""Building the review queue over a sequence, with the network stage cached.

Per frame, the expensive part (accumulate the radar, rasterise, run the network, reduce its outputs
to candidate boxes above a low score floor) is a :class:`NetStage`, cached in a :class:`StageCache`
under a key made of the config sections that feed it (grid, norm, accum), the inference setting,
the source's name and the checkpoint's SHA-256 (:func:`stage_key`). Everything after it is cheap and
recomputed on every build: propagation of the (possibly corrected) labels against the cached
detections, and the queue itself (:func:`core.review.queue.build_queue`). So a changed class threshold,
a changed clean-up rule (``labels`` section) or an edited label never reruns the network.

:func:`review_sequence` reports progress ``progress(done, total)`` and stops (returns None) when its
``cancel`` event is set; callers run it in a background thread (the app) or in the foreground (CLI).
"""

from __future__ import annotations

import hashlib
import json
import threading
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Callable, Iterable

import numpy as np

from core.config import Config, to_dict
from core.errors import DataError
from core.labels.propagate import propagate
from core.review.items import ReviewItem
from core.review.queue import FrameEvidence, ReviewConfig, build_queue
from core.types import Boxes, Sequence

if TYPE_CHECKING:
    from core.model.net import NVRadarNet

__all__ = ["NetStage", "StageCache", "stage_key", "compute_stage", "evidence", "review_sequence",
           "checkpoint_forward", "model_forward", "SCORE_FLOOR", "MAX_CANDIDATES", "Forward", "source_keys"]

SCORE_FLOOR = 0.05  # candidates kept per class probability (thresholds then only filter)
MAX_CANDIDATES = 4000

Forward = Callable[[np.ndarray], Boxes]
"""features (5, H, W) f32 -> candidate boxes (rig frame, score set, every class above the floor)."""


@dataclass(frozen=True)
class NetStage:
    """One frame's cached part: t (s), world_from_rig (4,4), the source's labels (rig frame, None when
    the frame is unlabelled), radar_xy (N,2) f32 detections after the RCS cut, and the candidates."""

    t: float
    world_from_rig: np.ndarray
    labels: Boxes | None
    radar_xy: np.ndarray
    candidates: Boxes


def stage_key(cfg: Config, checkpoint_sha256: str, setting: str, source: str) -> str:
    """Hex key of the network stage: the sections it reads (grid, norm, accum), the checkpoint's digest,
    the inference setting ("torch fp32") and the source's name."""
    doc = {"grid": to_dict(cfg.grid), "norm": to_dict(cfg.norm), "accum": to_dict(cfg.accum),
           "checkpoint_sha256": checkpoint_sha256, "setting": setting, "source": source}
    return hashlib.sha256(json.dumps(doc, sort_keys=True, default=str).encode()).hexdigest()[:24]


class StageCache:
    """NetStages by (key, frame index), in memory, thread safe; ``hits`` / ``misses`` count lookups."""

    def __init__(self) -> None:
        self._data: dict[tuple[str, int], NetStage] = {}
        # (key, frame) -> (labels object, keys, labels config, FrameEvidence): propagation of unchanged labels
        self._evidence: dict[tuple[str, int], tuple] = {}
        self._lock = threading.Lock()
        self.hits = 0
        self.misses = 0

    def get(self, key: str, i: int) -> NetStage | None:
        with self._lock:
            v = self._data.get((key, i))
            if v is None:
                self.misses += 1
            else:
                self.hits += 1
            return v

    def peek(self, key: str, i: int) -> NetStage | None:
        """Like get, not counted."""
        with self._lock:
            return self._data.get((key, i))

    def put(self, key: str, i: int, v: NetStage) -> None:
        with self._lock:
            self._data[(key, i)] = v

    def __len__(self) -> int:
        return len(self._data)

    def drop_other_keys(self, key: str) -> None:
        """Forget stages of every other key (a new checkpoint or preprocessing)."""
        with self._lock:
            self._data = {k: v for k, v in self._data.items() if k[0] == key}
            self._evidence = {k: v for k, v in self._evidence.items() if k[0] == key}

    def evidence(self, key: str, i: int, stage: NetStage, labels: Boxes | None, keys: list[str] | None,
                 cfg: Config) -> FrameEvidence | None:
        """:func:`evidence` of frame i, reused while the labels are the same object (a label source
        hands out a new Boxes when a frame's labels change), the keys equal and cfg.labels unchanged."""
        with self._lock:
            hit = self._evidence.get((key, i))
        if hit is not None and hit[0] is labels and hit[1] == keys and hit[2] == cfg.labels:
            return hit[3]
        ev = evidence(i, stage, labels, keys, cfg)
        with self._lock:
            self._evidence[(key, i)] = (labels, None if keys is None else list(keys), cfg.labels, ev)
        return ev


def compute_stage(seq: Sequence, i: int, cfg: Config, forward: Forward) -> NetStage:
    """Frame i's NetStage: accumulate (cfg.accum), rasterise (grid, norm), forward."""
    from core.preprocess import accumulate, rasterize

    frame = seq[i]
    pts = accumulate(seq, i, cfg.accum)
    features, _ = rasterize(pts, cfg.grid, cfg.norm, doppler=cfg.accum.doppler)
    cands = forward(features)
    return NetStage(t=float(frame.t), world_from_rig=np.asarray(frame.world_from_rig, np.float64),
                    labels=frame.boxes, radar_xy=np.asarray(pts.xyz[:, :2], np.float32), candidates=cands)


def source_keys(i: int, n: int) -> list[str]:
    """Keys of the n source labels of frame i ("f{i}:b{j}")."""
    return [f"f{int(i)}:b{j}" for j in range(n)]


def evidence(i: int, stage: NetStage, labels: Boxes | None, keys: list[str] | None, cfg: Config) -> FrameEvidence | None:
    """FrameEvidence of frame i from its stage and labels (None: unlabelled); propagation with cfg.labels."""
    if labels is None:
        return None
    keys = source_keys(i, len(labels)) if keys is None else list(keys)
    if len(keys) != len(labels):
        raise DataError(f"frame {i}: {len(keys)} label keys for {len(labels)} labels")
    prop = propagate(labels, stage.radar_xy, cfg.labels)
    return FrameEvidence(index=int(i), t=stage.t, world_from_rig=stage.world_from_rig, labels=prop.boxes_moved,
                         keys=keys, reason=np.asarray(prop.reason), radar_count=np.asarray(prop.radar_count),
                         candidates=stage.candidates, radar_xy=stage.radar_xy)


LabelsFor = Callable[[int, NetStage], "tuple[Boxes | None, list[str] | None]"]


def review_sequence(seq: Sequence, cfg: Config, forward: Forward, *, key: str, cache: StageCache | None = None,
                    labels_for: LabelsFor | None = None, thresholds: Iterable[float] | None = None, review_cfg: ReviewConfig | None = None,
                    frames: list[int] | None = None, progress: Callable[[int, int], None] | None = None,
                    cancel: threading.Event | None = None) -> list[ReviewItem] | None:
    """The ranked queue over ``frames`` (default: all) of ``seq``; None when cancelled.

    forward: the network (see :data:`Forward`); key: :func:`stage_key` of this setting; labels_for(i,
    stage) -> (labels, keys): the labels to review (default: the source's, keys "f{i}:b{j}");
    thresholds: per class (default cfg.model.score_thresholds); review_cfg default takes the clean-up
    range and box margin from cfg.labels.
    """
    cache = StageCache() if cache is None else cache
    idx = list(range(len(seq))) if frames is None else list(frames)
    th = tuple(cfg.model.score_thresholds) if thresholds is None else tuple(thresholds)
    rcfg = review_cfg or ReviewConfig(box_margin_m=cfg.labels.box_margin_m, filter_range_m=cfg.labels.filter_range_m)
    evs: list[FrameEvidence] = []
    for n, i in enumerate(idx, 1):
        if cancel is not None and cancel.is_set():
            return None
        st = cache.get(key, i)
        if st is None:
            st = compute_stage(seq, i, cfg, forward)
            cache.put(key, i, st)
        labels, keys = labels_for(i, st) if labels_for is not None else (st.labels, None)
        ev = cache.evidence(key, i, st, labels, keys, cfg)
        if ev is not None:
            evs.append(ev)
        if progress is not None:
            progress(n, len(idx))
    return build_queue(evs, th, rcfg)


def checkpoint_forward(path: str | Path, cfg: Config, backend: str = "torch", precision: str = "fp32",
                       calib: list[np.ndarray] | None = None) -> tuple[Forward, str]:
    """(forward, setting label) for a checkpoint on one backend / precision (core.inference); the
    candidates are its class probabilities above :data:`SCORE_FLOOR` (at most MAX_CANDIDATES)."""
    from core.runio import load_model

    model, _, _ = load_model(str(path))
    return model_forward(model, cfg, backend, precision, calib)


def model_forward(model: NVRadarNet, cfg: Config, backend: str = "torch", precision: str = "fp32",
                  calib: list[np.ndarray] | None = None) -> tuple[Forward, str]:
    """:func:`checkpoint_forward` of a loaded model (a Ray worker's, from the object store)."""
    from core.inference import load_session
    from core.inference.outputs import reduce

    model.eval()
    session = load_session(model, backend=backend, precision=precision, calib=calib, probs=True)
    lock = threading.Lock()

    def forward(features: np.ndarray) -> Boxes:
        x = np.ascontiguousarray(features, np.float32)[None]  # (1, 5, H, W)
        with lock:
            out = session.run(x)
        return reduce(out, cfg.grid, SCORE_FLOOR, MAX_CANDIDATES).candidates

    return forward, f"{backend} {precision}"
