"""Whole-sequence detection metrics for the app, incremental at the metric level.

Per labelled frame and checkpoint the pass keeps what the metrics need (small, independent of the
pipeline's byte-bounded frame cache): the candidate boxes above the score floor, the labels as
``radarviz eval`` scores them, and their AP part (:mod:`core.metrics.frame_stats`), keyed by the
pipeline stage keys they came from (network + propagation + eval config). A second, smaller entry
holds the frame's counts at the operating point, keyed also by the class score thresholds. So:

* moving a score threshold reruns only the operating-point matching of each frame (no pipeline call,
  no network, no AP matching);
* moving p_occ changes no key: the detection numbers come straight from the entries;
* anything upstream (RCS cut, accumulation window, labels, checkpoint) changes the key, and that
  frame goes through ``Pipeline.result`` again (cached stages reused as usual).

The partial results after n of N frames are exact for those n frames (``SequenceStats`` reduces the
frames added so far). Frames are scored as ``radarviz eval`` scores them: only labelled frames,
labels moved to the radar time by propagation, dropped or ignored labels evaluated as ignored, boxes of
invalid size left out (``radarviz.frame_scores.eval_labels``), AP over every candidate, F-score at the
class thresholds: the definitions of the pipeline's own per-frame ``metrics`` stage.
"""

from __future__ import annotations

import dataclasses
import threading
import time
from dataclasses import dataclass
from typing import Any, Callable

from core.metrics.frame_stats import ApPart, OpPart, SequenceStats, ap_part, op_part
from core.types import Boxes
from radarviz.frame_scores import eval_labels

__all__ = ["SequenceMetrics", "FrameInputs", "Partial", "runs_of", "with_thresholds"]


@dataclass(frozen=True)
class FrameInputs:
    """What one frame of one checkpoint contributes: ``key`` (the stage keys it came from), the
    candidates (rig frame, score >= the floor), the labels as eval uses them and their AP part."""

    key: tuple
    preds: Boxes
    gts: Boxes
    ap: ApPart


@dataclass(frozen=True)
class Partial:
    """The metrics over the first ``done`` of ``total`` labelled frames, per run name ("A", "B")."""

    done: int
    total: int
    metrics: dict[str, dict]
    seconds: float

    @property
    def final(self) -> bool:
        return self.done == self.total


def _run_id(p: Any) -> tuple:
    return (p.checkpoint, p.precision)


class SequenceMetrics:
    """The incremental whole-sequence pass over one Pipeline (thread safe; one pass at a time is the
    caller's affair, entries are shared). ``pipeline_calls`` counts the frames that had to go through
    the pipeline (tests read it)."""

    def __init__(self, pipeline: Any) -> None:
        self.pipeline = pipeline
        self._lock = threading.Lock()
        self._inputs: dict[tuple, FrameInputs] = {}
        self._ops: dict[tuple, tuple[tuple, OpPart]] = {}
        self.pipeline_calls = 0

    def labelled(self) -> list[int]:
        """Indices of the frames with labels (the ones eval scores)."""
        return [i for i in range(len(self.pipeline)) if self.pipeline.frame(i).boxes is not None]

    def _key(self, i: int, p: Any) -> tuple:
        k = self.pipeline.keys(i, p)
        return (k["network"], k["propagate"], p.config.eval)

    def inputs(self, i: int, p: Any) -> FrameInputs | None:
        """Frame i's entry at params p (None: no network output or no labels)."""
        key = self._key(i, p)
        with self._lock:
            e = self._inputs.get((_run_id(p), i))
        if e is not None and e.key == key:
            return e
        # only the stages detection reads (no free-space target, no RDM), cached by the pipeline
        frame, prop, net = self.pipeline.detection_inputs(i, p)
        with self._lock:
            self.pipeline_calls += 1
        gts = eval_labels(frame.boxes, prop)
        if net is None or gts is None:
            return None
        preds = net.candidates
        e = FrameInputs(key=key, preds=preds, gts=gts, ap=ap_part(preds, gts, p.config.eval))
        with self._lock:
            self._inputs[(_run_id(p), i)] = e
        return e

    def parts(self, i: int, p: Any) -> tuple[ApPart, OpPart] | None:
        """Frame i's (AP part, operating-point part) at p, computed only where their keys changed."""
        e = self.inputs(i, p)
        if e is None:
            return None
        th = tuple(float(t) for t in p.config.model.score_thresholds)
        okey = e.key + (th,)
        with self._lock:
            o = self._ops.get((_run_id(p), i))
        if o is None or o[0] != okey:
            o = (okey, op_part(e.preds, e.gts, p.config.eval, th))
            with self._lock:
                self._ops[(_run_id(p), i)] = o
        return e.ap, o[1]

    def run(self, runs: dict[str, Any], *, cancel: threading.Event | None = None, every: int = 10,
            min_interval_s: float = 0.5, on_partial: Callable[[Partial], None] | None = None,
            indices: list[int] | None = None, progress: Callable[[int, int], None] | None = None) -> Partial | None:
        """Metrics over every labelled frame (or the labelled ones of ``indices``) for each run (name ->
        Params), in frame order, every run per frame. ``on_partial`` gets the running totals every
        ``every`` frames (at most every ``min_interval_s``) and at the end, ``progress(done, total)``
        every frame. Returns the final Partial (None when cancelled or when a run has no network output)."""
        t0 = time.perf_counter()
        idx = self.labelled() if indices is None else [i for i in indices if self.pipeline.frame(i).boxes is not None]
        stats = {name: SequenceStats(p.config.eval, score_thresholds=tuple(p.config.model.score_thresholds))
                 for name, p in runs.items()}
        last = 0.0
        for n, i in enumerate(idx, 1):
            if cancel is not None and cancel.is_set():
                return None
            for name, p in runs.items():
                parts = self.parts(i, p)
                if parts is None:
                    return None
                stats[name].add(*parts)
            if progress is not None:
                progress(n, len(idx))
            now = time.perf_counter()
            if on_partial is not None and n < len(idx) and n % every == 0 and now - last >= min_interval_s:
                last = now
                on_partial(Partial(n, len(idx), {k: s.evaluate() for k, s in stats.items()}, now - t0))
        out = Partial(len(idx), len(idx), {k: s.evaluate() for k, s in stats.items()}, time.perf_counter() - t0)
        if on_partial is not None:
            on_partial(out)
        return out


def runs_of(p: Any) -> dict[str, Any]:
    """{"A": p} or, with a checkpoint B to compare (``p.compare``), {"A": p, "B": B's params}."""
    out = {"A": p}
    if getattr(p, "compare", None):
        out["B"] = p.b_params()
    return out


def with_thresholds(p: Any, thresholds: tuple[float, ...]) -> Any:
    """p with other class score thresholds (what a slider move changes)."""
    return p.with_config(model=dataclasses.replace(p.config.model, score_thresholds=tuple(thresholds)))
