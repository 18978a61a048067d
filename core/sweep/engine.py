"""Sweep one parameter over a whole sequence, recomputing only the stages the parameter feeds.

A sweep first makes one *base pass* with the checkpoint's config: every labelled frame is prepared
exactly as ``radarviz eval`` prepares it (``core.evaluate.prepared_frames``), run through the network
and decoded at the evaluation's low score floor. What later values need is kept per frame in a
:class:`FrameCache` (decoded boxes and labels always; the accumulated detections and the raw labels
for label clean-up; the p_occ maps for ``model.p_occ``). Then, per value (see ``core.sweep.params``):

* ``decode``: the detection evaluator runs again over the cached boxes at the new thresholds;
* ``labels``: propagation runs again on the cached detections, the evaluator on the cleaned labels;
* ``rdm``: the free-space evaluator runs again over the cached p_occ maps;
* ``input``: a whole evaluation pass with the new config (network included).

Each value's result is a run dict with the keys of a ``radarviz eval`` report run, plus ``value``
and, for label clean-up, ``labels`` = {"kept", "dropped", "total"} (labels over all frames). At the
config's own value every number equals ``radarviz eval``'s on the same frames (same preparation,
same network session, same evaluators, same frame order).
"""

from __future__ import annotations

import dataclasses
import math
import time
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Callable, Iterable, Iterator

import numpy as np

from core.config import Config
from core.errors import DataError
from core.sweep.params import Param, config_with, param, value_of
from core.types import Boxes, Sequence

if TYPE_CHECKING:
    from core.metrics.detection import DetectionEvaluator
    from core.metrics.freespace import FreespaceEvaluator

__all__ = ["Plan", "Passes", "FrameCache", "run_pass", "Cancelled", "base_pass", "base_key", "needs_of", "sweep", "best_of",
           "labels_from"]

Plan = list[tuple[Sequence, str, list[int]]]
"""(sequence, source name, labelled frame indices) per data source, as ``radarviz eval`` plans them."""

Passes = Callable[[list[Config], frozenset[str]], list["FrameCache"]]
"""(configs, what to keep) -> one finished evaluation pass (FrameCache with results) per config."""


class Cancelled(Exception):
    """Raised inside a sweep when its ``cancel()`` callable says so."""


@dataclass
class FrameCache:
    """What the base pass keeps per frame, in plan order. ``needs`` says which optional lists are filled."""

    preds: list[Boxes] = field(default_factory=list)  # decoded at the score floor, rig frame
    gts: list[Boxes] = field(default_factory=list)  # labels as eval uses them (dropped -> ignored)
    targets: list[np.ndarray] = field(default_factory=list)  # (H/2, W/2) u8 free-space states
    p_occ: list[np.ndarray] = field(default_factory=list)  # (H/2, W/2) f32, only for stage "rdm"
    points_xy: list[np.ndarray] = field(default_factory=list)  # (N, 2) f32 accumulated, only for "labels"
    raw_boxes: list[Boxes] = field(default_factory=list)  # the frame's labels before propagation, "labels"
    detection: dict | None = None  # base-config results
    freespace: dict | None = None
    latency_ms: list[float] = field(default_factory=list)
    seconds: float = 0.0
    needs: frozenset[str] = frozenset()
    session: str = ""  # the inference session that ran the pass ("torch fp32"), as reports name it
    plan_frames: list[list[int]] | None = None  # the labelled frames of each source (stored with the pass)
    # ((fscore_match_m, range bins), per-class core.sweep.operating.MatchTable): the matching every
    # score threshold reuses
    match: tuple | None = field(default=None, repr=False)

    def __len__(self) -> int:
        return len(self.preds)


def _tick(progress: Callable[[int, int], None] | None, cancel: Callable[[], bool] | None, done: int, total: int) -> None:
    if cancel is not None and cancel():
        raise Cancelled()
    if progress is not None:
        progress(done, total)


def _frames(plan: Plan, cfg: Config) -> Iterator:
    from core.runio import prepared_frames

    for seq, src, ix in plan:
        yield from prepared_frames(seq, cfg, ix, src)


def n_frames(plan: Plan) -> int:
    return sum(len(ix) for _, _, ix in plan)


def _evaluate_pass(forward: Callable, plan: Plan, cfg: Config, min_score: float, keep: Iterable[str],
                   progress: Callable[[int, int], None] | None = None, cancel: Callable[[], bool] | None = None,
                   done0: int = 0, total: int = 0) -> FrameCache:
    """One evaluation pass over the plan (as ``core.evaluate.evaluate_frames``), keeping ``keep``."""
    t0 = time.perf_counter()
    cache, det, fs = run_pass(forward, plan, cfg, min_score, keep, progress, cancel, done0, total)
    cache.detection, cache.freespace = det.evaluate(), fs.evaluate()
    cache.seconds = time.perf_counter() - t0
    return cache


def run_pass(forward: Callable, plan: Plan, cfg: Config, min_score: float, keep: Iterable[str],
             progress: Callable[[int, int], None] | None = None, cancel: Callable[[], bool] | None = None,
             done0: int = 0, total: int = 0, mergeable: bool = False
             ) -> tuple[FrameCache, DetectionEvaluator, FreespaceEvaluator]:
    """The frames of an evaluation pass: the cache (without results) and the evaluators, not yet reduced
    (``mergeable``: with the free-space evaluator's per-frame state, for a pass split into Ray tasks)."""
    import torch

    from core.metrics.detection import DetectionEvaluator
    from core.metrics.freespace import FreespaceEvaluator
    from core.model import decode
    from core.preprocess import accumulate

    keep = frozenset(keep)
    cache = FrameCache(needs=keep)
    det = DetectionEvaluator(cfg.eval, score_thresholds=tuple(cfg.model.score_thresholds))
    fs = FreespaceEvaluator(cfg.eval, grid=cfg.grid.scaled(2), p_occ=cfg.model.p_occ,
                            free_split=cfg.model.free_split, mergeable=mergeable)
    floor = (float(min_score),) * cfg.model.num_classes
    seqs = {src: seq for seq, src, _ in plan}
    for k, f in enumerate(_frames(plan, cfg)):
        _tick(progress, cancel, done0 + k, total)
        t1 = time.perf_counter()
        out = forward(torch.from_numpy(f.x)[None])
        cache.latency_ms.append(1000.0 * (time.perf_counter() - t1))
        preds = decode(out, cfg.grid, floor)[0]
        p_occ = torch.softmax(out["occ"].float(), dim=1)[0, 1].numpy()
        det.process(preds, f.gts)
        fs.process(p_occ, f.target)
        cache.preds.append(preds)
        cache.gts.append(f.gts)
        cache.targets.append(f.target)
        if "p_occ" in keep:
            cache.p_occ.append(np.array(p_occ, np.float32))
        if "points" in keep:
            seq = seqs[f.source]
            pts = accumulate(seq, f.index, cfg.accum)
            cache.points_xy.append(np.asarray(pts.xyz[:, :2], np.float32))
            b = seq[f.index].boxes
            cache.raw_boxes.append(b if b is not None else Boxes.empty())
    _tick(progress, cancel, done0 + len(cache), total)
    return cache, det, fs


def base_key(cfg: Config) -> Config:
    """The config a base pass depends on: ``cfg`` with the score thresholds and ``model.p_occ`` set to
    their defaults (the cached boxes are decoded at the score floor; p_occ only moves the RDM)."""
    from core.config import ModelConfig

    d = ModelConfig()
    return cfg.replace(model=dataclasses.replace(cfg.model, score_thresholds=d.score_thresholds, p_occ=d.p_occ))


def needs_of(p: Param) -> frozenset[str]:
    return frozenset({"rdm": {"p_occ"}, "labels": {"points"}}.get(p.stage, set()))


def base_pass(forward: Callable, plan: Plan, cfg: Config, name: str, *, min_score: float,
              progress: Callable[[int, int], None] | None = None, cancel: Callable[[], bool] | None = None,
              total: int | None = None) -> FrameCache:
    """The pass with ``cfg`` itself, keeping what sweeping ``name`` needs."""
    return _evaluate_pass(forward, plan, cfg, min_score, needs_of(param(name)), progress, cancel, 0,
                          n_frames(plan) if total is None else total)


def labels_from(raw: Boxes, points_xy: np.ndarray, cfg: Config) -> tuple[Boxes, np.ndarray]:
    """Labels of one frame after clean-up with ``cfg.labels``, as ``core.evaluate.prepared_frames``
    builds them (dropped labels ignored, invalid sizes left out); and propagation's kept mask."""
    from core.labels.propagate import propagate

    prop = propagate(raw, points_xy, cfg.labels)
    moved = prop.boxes_moved if prop.boxes_moved is not None else raw
    boxes = Boxes(**{f: np.asarray(getattr(moved, f)) for f in ("center", "size", "yaw", "label", "track_id",
                                                                 "velocity", "ignore")})
    size_ok = np.all(np.isfinite(boxes.size) & (boxes.size > 0), axis=1) & np.all(np.isfinite(boxes.center), axis=1)
    boxes.ignore = boxes.ignore | ~np.asarray(prop.kept, bool)
    return boxes.select(size_ok), np.asarray(prop.kept, bool)


def _detection_at(cache: FrameCache, cfg: Config) -> dict:
    """The base pass's detection results with the operating-point tables at ``cfg``'s thresholds, from
    one matching of the cached boxes (core.sweep.operating: the boxes above a threshold are a prefix
    of the greedy matching), made on first use and kept in the cache."""
    from core.sweep.operating import match_table, operating_point

    key = (float(cfg.eval.fscore_match_m), tuple(cfg.eval.range_bins_m))  # all the matching reads
    if cache.match is None or cache.match[0] != key:
        cache.match = (key, match_table(cache.preds, cache.gts, cfg.eval, cfg.model.num_classes))
    detection = dict(cache.detection or {})
    detection.update(operating_point(cache.match[1], tuple(cfg.model.score_thresholds), cfg.eval))
    return detection


def _value_result(cache: FrameCache, cfg: Config, p: Param) -> dict:
    """{"detection", "freespace"[, "labels"]} for one value's config from the cached stages."""
    from core.metrics.detection import DetectionEvaluator
    from core.metrics.freespace import FreespaceEvaluator

    if p.stage == "decode":
        # AP and the PR curves use every prediction above the floor, so they are the base pass's; only
        # the operating-point tables change
        return {"detection": _detection_at(cache, cfg), "freespace": cache.freespace}
    if p.stage == "rdm":
        fs = FreespaceEvaluator(cfg.eval, grid=cfg.grid.scaled(2), p_occ=cfg.model.p_occ,
                                free_split=cfg.model.free_split)
        for po, t in zip(cache.p_occ, cache.targets):
            fs.process(po, t)
        # detection from the cached boxes at this config's thresholds: the cache itself never depends
        # on the score thresholds or p_occ, so one base pass serves every operating point
        return {"detection": _detection_at(cache, cfg), "freespace": fs.evaluate()}
    if p.stage == "labels":
        det = DetectionEvaluator(cfg.eval, score_thresholds=tuple(cfg.model.score_thresholds))
        kept = total = 0
        for pr, raw, xy in zip(cache.preds, cache.raw_boxes, cache.points_xy):
            gts, k = labels_from(raw, xy, cfg)
            det.process(pr, gts)
            kept += int(k.sum())
            total += len(k)
        return {"detection": det.evaluate(), "freespace": cache.freespace,
                "labels": {"kept": kept, "dropped": total - kept, "total": total}}
    raise DataError(f"stage {p.stage!r} is not computed from a cache")


def sweep(forward: Callable, plan: Plan, cfg: Config, name: str, values: list, *,
          min_score: float, run_info: dict | None = None, cache: FrameCache | None = None,
          progress: Callable[[int, int], None] | None = None, cancel: Callable[[], bool] | None = None,
          passes: Passes | None = None) -> tuple[list[dict], FrameCache | None]:
    """One run dict per value (see the module docstring) and the base cache (None for stage "input").

    forward: x (1,5,H,W) tensor -> logits dict (``core.evaluate.make_forward``). run_info: the keys
    every run dict starts from (name, checkpoint, ...). cache: a base pass made earlier with the same
    ``base_key(cfg)`` and data (reused as is). progress(done, total) counts frames of network passes and values.
    passes(configs, keep): the evaluation passes with those configs, made elsewhere (``core.sweep.cluster``
    on Ray; each equal to this process's pass); None: here, frame after frame.
    """
    p = param(name)
    info = dict(run_info or {})
    nf = n_frames(plan)
    if nf == 0:
        raise DataError("no labelled frames to sweep over")
    runs: list[dict] = []
    if p.stage == "input":
        total = nf * len(values)
        cvs = [config_with(cfg, name, v) for v in values]
        caches = (passes(cvs, frozenset()) if passes is not None else
                  (_evaluate_pass(forward, plan, cv, min_score, (), progress, cancel, vi * nf, total)
                   for vi, cv in enumerate(cvs)))
        for v, cv, c in zip(values, cvs, caches):
            runs.append(_run_dict(info, cv, v, c.detection, c.freespace, c, c.seconds, min_score))
        return runs, None
    total = (0 if cache is not None else nf) + len(values)
    if cache is None or not needs_of(p) <= cache.needs:
        cache = (passes([cfg], needs_of(p))[0] if passes is not None else
                 _evaluate_pass(forward, plan, cfg, min_score, needs_of(p), progress, cancel, 0, total))
        done = nf
    else:
        done = 0
    for vi, v in enumerate(values):
        _tick(progress, cancel, done + vi, total)
        t0 = time.perf_counter()
        cv = config_with(cfg, name, v)
        res = _value_result(cache, cv, p)
        r = _run_dict(info, cv, v, res["detection"], res["freespace"], cache, time.perf_counter() - t0, min_score)
        if "labels" in res:
            r["labels"] = res["labels"]
        runs.append(r)
    _tick(progress, cancel, total, total)
    return runs, cache


def _run_dict(info: dict, cfg: Config, value: float, detection: dict | None, freespace: dict | None, cache: FrameCache,
              seconds: float, min_score: float) -> dict:
    lat = cache.latency_ms
    return {**info, "value": value, "n_frames": len(cache), "seconds": seconds,
            "latency_ms": float(np.median(lat)) if lat else math.nan,
            "score_thresholds": list(cfg.model.score_thresholds), "min_score": min_score,
            "detection": detection, "freespace": freespace}


def best_of(name: str, runs: list[dict]) -> dict:
    """{"value", "metric", "metric_name", "goal"}: the value whose metric is best (NaN never wins;
    ties go to the first value); value None when no value has a finite metric."""
    p = param(name)
    best_v, best_m = None, math.nan
    for r in runs:
        m = float(p.metric(r))
        if math.isnan(m):
            continue
        if math.isnan(best_m) or (m > best_m if p.goal == "max" else m < best_m):
            best_v, best_m = r["value"], m
    return {"value": best_v, "metric": best_m, "metric_name": p.metric_name, "goal": p.goal}


def current_value(cfg: Config, name: str) -> float:
    """The parameter's value in ``cfg`` (re-exported for callers that mark it on a plot)."""
    return value_of(cfg, name)
