"""The queue of one data source and one checkpoint, as ``radarviz review`` and the benchmark build it.

    items, meta = review_data("models/demo.pt", "synthetic:urban:seed=301", labels="fixed.json")

Data specs are those of ``radarviz eval`` (:func:`core.evaluate.open_data`: ``synthetic:urban:seed=3``,
``nuscenes:/path[:scene]``, ``rosbag:/path`` or a session folder); ``labels`` is a
``radarviz-label-corrections/1`` file (:mod:`core.sources.relabel`) whose frames replace the source's labels.
The checkpoint's own Config (grid, norm, accum, labels, model thresholds) is used throughout, as eval
does. The inference setting defaults to the fastest one that passes parity in the checkpoint's record
(:func:`core.inference.choice.choose`), PyTorch fp32 without one.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable, Iterable

import numpy as np

from core.config import Config
from core.errors import DataError
from core.review.compute import Forward, StageCache, model_forward, review_sequence, stage_key
from core.review.items import ReviewItem
from core.types import Sequence

__all__ = ["review_data", "open_review_data", "choose_setting", "Prepared", "ForwardSetting"]


@dataclass(frozen=True)
class ForwardSetting:
    """How the forward of a :class:`Prepared` was made: the model, the setting and the int8 calibration
    inputs (what a Ray worker needs to make the same one)."""

    model: Any
    backend: str
    precision: str
    calib: list[np.ndarray] | None


class Prepared:
    """A checkpoint on a setting over one opened source: what repeated builds share (the cache too)."""

    def __init__(self, seq: Sequence, name: str, cfg: Config, checkpoint: Path, setting: str,
                 forward: Forward, sha256: str, made: ForwardSetting | None = None) -> None:
        self.seq, self.name, self.cfg, self.checkpoint, self.setting = seq, name, cfg, checkpoint, setting
        self.forward, self.sha256, self.made = forward, sha256, made
        self.key = stage_key(cfg, sha256, setting, name)
        self.cache = StageCache()

    def build(self, *, thresholds: Iterable[float] | None = None, frames: list[int] | None = None,
              progress: Callable[[int, int], None] | None = None) -> list[ReviewItem]:
        items = review_sequence(self.seq, self.cfg, self.forward, key=self.key, cache=self.cache,
                                thresholds=thresholds, frames=frames, progress=progress)
        assert items is not None  # no cancel event given
        return items

    def labelled_frames(self, frames: list[int] | None = None) -> int:
        """How many of the built frames carry labels (from the cached stages)."""
        idx = range(len(self.seq)) if frames is None else frames
        stages = [self.cache.peek(self.key, i) for i in idx]
        return sum(1 for st in stages if st is not None and st.labels is not None)


def choose_setting(checkpoint: Path, backend: str | None, precision: str | None) -> tuple[str, str, str]:
    """(backend, precision, why): the given ones, else the checkpoint's default setting on this machine
    (core.inference.choice.default_for)."""
    from core.inference import available, checked_backends
    from core.inference.choice import default_for

    if backend or precision:
        b = (checked_backends(backend) or ["torch"])[0] if backend else "torch"
        p = (precision or "fp32").lower()
        if (b, p) not in available():
            raise DataError(f"inference setting {b} {p} is not available here (available: "
                            f"{', '.join(f'{x} {y}' for x, y in available())})")
        return b, p, "as given"
    return default_for(checkpoint)  # the one default: the app's, eval's and the sweep's


def open_review_data(checkpoint: str, data: str, labels: str | None = None, *, backend: str | None = None,
                     precision: str | None = None, sequence: Sequence | None = None) -> Prepared:
    """Open the checkpoint (or 'bundled'), the source and the labels file; DataError on bad input.
    ``sequence``: the source ``data`` names, already opened (then ``data`` is only its name)."""
    from core.inference.choice import checkpoint_digest
    from core.runio import load_model, open_data

    model, cfg, path = load_model(checkpoint)
    corrected = None
    if labels:
        from core.sources.relabel import load_corrected_labels

        corrected = load_corrected_labels(labels)
    seq, name = (sequence, data) if sequence is not None else open_data(data)
    if corrected is not None:
        from core.sources.relabel import with_labels

        seq = with_labels(seq, corrected)
    if len(seq) == 0:
        raise DataError("the data source has no frames", path=name)
    b, p, _ = choose_setting(Path(path), backend, precision)
    calib = None
    if p == "int8":
        from core.preprocess import accumulate, rasterize

        calib = []
        for i in dict.fromkeys(np.linspace(0, len(seq) - 1, 4).astype(int).tolist()):
            x, _ = rasterize(accumulate(seq, i, cfg.accum), cfg.grid, cfg.norm, doppler=cfg.accum.doppler)
            calib.append(x)
    forward, setting = model_forward(model, cfg, b, p, calib)
    return Prepared(seq, name, cfg, Path(path), setting, forward, checkpoint_digest(path),
                    ForwardSetting(model, b, p, calib))


def review_data(checkpoint: str, data: str, labels: str | None = None, *, backend: str | None = None,
                precision: str | None = None, frames: list[int] | None = None,
                progress: Callable[[int, int], None] | None = None, cluster: Any = None,
                chunk: int = 8) -> tuple[list[ReviewItem], dict]:
    """(ranked items, meta) for one source; meta names the checkpoint, its digest, the setting, the
    source, the labels file, the frame count and the seconds the build took. ``cluster``: a
    ``core.cluster.ClusterSpec``: the network stages of ``chunk`` frames per Ray task
    (``core.review.cluster``), the same queue; meta["cluster"] then names it and the task count."""
    prep = open_review_data(checkpoint, data, labels, backend=backend, precision=precision)
    if frames is not None:
        frames = [i for i in frames if 0 <= i < len(prep.seq)]
    t0 = time.perf_counter()
    where = None
    if cluster is not None:
        from core.review.cluster import stages_on_cluster

        where = stages_on_cluster(cluster, prep, frames, chunk)
    items = prep.build(frames=frames, progress=progress)
    if prep.labelled_frames(frames) == 0:
        raise DataError("none of the frames has labels (nothing to review)", path=prep.name)
    meta: dict[str, Any] = {"checkpoint": str(prep.checkpoint), "checkpoint_sha256": prep.sha256, "setting": prep.setting,
            "data": prep.name, "labels": labels, "frames": len(frames) if frames is not None else len(prep.seq),
            "score_thresholds": list(prep.cfg.model.score_thresholds), "seconds": round(time.perf_counter() - t0, 2)}
    if where is not None:
        meta["cluster"] = where
    return items, meta



