"""The app's per-frame pipeline: every stage cached by (frame, the config sections it reads).

    accumulate -> rasterize -> network -> decode ------> metrics
         \\-> propagate ---------------------------------/
    ground, freespace target -> target RDM      network -> RDM (p_occ)

Stage keys (``Pipeline.keys``) hold only the frozen config sections a stage reads, and the stages
fed by a threshold hold exactly the tunables of ``core.tunables.TUNABLES`` whose ``stage`` names them,
so moving the RCS cutoff (accum) recomputes from accumulate on, moving p_occ recomputes only the RDM
and the free-space metrics, the free / occupied split only the free-space metrics, and a class score
threshold only decode and metrics. A checkpoint B (``Params.compare``) runs the same stages
under its own checkpoint and setting (``FrameResult.b``). All results share one byte-bounded LRU
(radarviz.frame_cache.ByteLRU, ``cache_mb``, sizes by its ``footprint``); ``Pipeline.counts`` counts
each stage's runs (tests read it). Thread safe: callbacks on viser's pool and the prefetch thread
may ask for the same stage at once; one computes, the others wait for its value.
"""

from __future__ import annotations

import dataclasses
import logging
import threading
import time
from collections import Counter
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from typing import Any, Callable

import numpy as np

from core.config import Config, Grid
from core.errors import DataError
from core.rdm import target_rdm
from core.tunables import stage_values
from core.types import Boxes, Frame, RadarPoints, Sequence
from radarviz import stages as default_stages
from radarviz.frame_cache import ByteLRU, SmallLRU, footprint, nbytes, return_large_frees_to_os
from radarviz.frame_scores import eval_labels, filter_scores, frame_metrics, freespace_metrics
from radarviz.inference import ModelRunner, NetResult

log = logging.getLogger("radarviz.pipeline")

__all__ = ["Params", "FrameResult", "Pipeline", "STAGES", "eval_labels", "ByteLRU", "footprint", "nbytes", "DEFAULT_CACHE_MB",
           "return_large_frees_to_os"]

STAGES = ("frame", "accumulate", "rasterize", "propagate", "ground", "target", "network", "decode",
          "rdm", "rdm_target", "metrics", "fs_metrics")


@dataclass(frozen=True)
class Params:
    """Everything a frame's result depends on besides the frame index (frozen, hashable).

    checkpoint: path of the checkpoint (None: no model); precision: the inference setting,
    "BACKEND PRECISION" ("torch fp32", "openvino int8", see radarviz.inference; a bare precision
    means torch); inference: run the network at all. compare: (checkpoint, setting) of a second
    checkpoint B run on the same inputs and thresholds (None: no comparison).
    """

    config: Config = field(default_factory=Config)
    checkpoint: str | None = None
    precision: str = "fp32"
    inference: bool = True
    compare: tuple[str, str] | None = None

    def with_config(self, **sections: Any) -> "Params":
        return dataclasses.replace(self, config=self.config.replace(**sections))

    def b_params(self) -> "Params":
        """The params of checkpoint B (its stages keyed by B's checkpoint and setting); needs ``compare``."""
        return dataclasses.replace(self, checkpoint=self.compare[0], precision=self.compare[1], compare=None)


@dataclass(frozen=True)
class FrameResult:
    """One consistent pipeline result for frame ``index`` at ``params`` (all in the rig frame at t).

    radar_all: accumulated detections before the RCS cut, kept (N,) bool the cut's mask, radar the
    kept ones. features (5,H,W) / count (H,W): the BEV input. prop: label propagation (None when the
    frame has no labels). ground (L,) bool per LiDAR point. target (H/2,W/2) u8 free-space states.
    net: network outputs (None: inference off or failed, see net_error). preds: boxes passing the
    class thresholds. rdm_pred / rdm_target (A,) metres along ``rdm_angles`` (rad, CCW from +x).
    metrics: this frame's detections scored as radarviz eval scores them (None unlabelled or unavailable);
    fs_metrics: its free space scored as radarviz eval scores it (core.metrics.freespace; None without
    the network or when the RDM was not asked for). b: checkpoint B's result.
    """

    index: int
    t: float
    frame: Frame
    params: Params
    radar_all: RadarPoints
    kept: np.ndarray
    radar: RadarPoints
    features: np.ndarray
    count: np.ndarray
    prop: Any
    ground: np.ndarray
    target: np.ndarray
    net: NetResult | None
    net_error: str | None
    preds: Boxes | None
    rdm_angles: np.ndarray
    rdm_pred: np.ndarray | None
    rdm_target: np.ndarray
    metrics: dict | None
    fs_metrics: dict | None = None
    b: "FrameResult | None" = None

    @property
    def labels(self) -> Boxes:
        return self.frame.boxes if self.frame.boxes is not None else Boxes.empty()


DEFAULT_CACHE_MB = 1500.0  # every frame cache of one app together (`radarviz serve --cache-mb`)
SEQUENCE_FRAMES_IN_MEMORY = 4  # what a sequence's own frame LRU keeps under a Pipeline


class Pipeline:
    """Cached per-frame computation over one Sequence.

    ``result(i, params)`` computes (or finds) every stage of frame i; ``prefetch(indices, params)``
    prepares frames in a background thread; ``counts`` says how often each stage ran;
    ``latency_ms`` the last time each stage took.
    """

    def __init__(self, seq: Sequence, *, stages: Any = default_stages, runner_factory: Callable[..., Any] = ModelRunner,
                 cache_mb: float = DEFAULT_CACHE_MB) -> None:
        self.seq = seq
        self.stages = stages
        self.runner_factory = runner_factory
        self._lock = threading.RLock()
        # every stage's results and the source frames share one budget in bytes
        self.cache = ByteLRU(int(cache_mb * 2**20))
        self._tables = SmallLRU(4)  # precomputed polar index tables per (grid, angles), shared by all frames
        if hasattr(seq, "max_frames_in_memory"):
            # the sequence's own frame LRU (entries, not bytes) would hold frames this budget let go:
            # keep only the few being built; evicted frames come back from its disk cache or are rebuilt
            seq.max_frames_in_memory = min(int(seq.max_frames_in_memory), SEQUENCE_FRAMES_IN_MEMORY)
        self._pending: dict[tuple, threading.Event] = {}
        self._closed = False
        self._runners: dict[tuple, Any] = {}
        self._failed: dict[tuple, DataError] = {}  # load failures until the next selection (forget_failures)
        self.counts: Counter = Counter()
        self.latency_ms: dict[str, float] = {}
        self._prefetcher = ThreadPoolExecutor(1, thread_name_prefix="radarviz-prefetch")
        self._prefetch_gen = 0
        self._boxes_for: Callable | None = None
        self._labels_version: Callable[[int], Any] = lambda i: 0

    def __len__(self) -> int:
        return len(self.seq)

    # -- caching -------------------------------------------------------------------------------
    def _memo(self, stage: str, key: tuple, fn: Callable[[], Any]) -> Any:
        if stage == "_rdm_tables":
            get, put = self._tables.get, self._tables.put
        else:
            get, put = (lambda k: self.cache.get(stage, k)), (lambda k, v: self.cache.put(stage, k, v))
        while True:
            with self._lock:
                hit, value = get(key)
                if hit:
                    return value
                if self._closed:
                    raise RuntimeError("the pipeline is closed")
                ev = self._pending.get((stage, key))
                if ev is None:
                    ev = threading.Event()
                    self._pending[(stage, key)] = ev
                    break
            ev.wait()  # someone else computes it; then look again
        try:
            t0 = time.perf_counter()
            value = fn()
            dt = (time.perf_counter() - t0) * 1e3
            with self._lock:
                put(key, value)
                self.counts[stage] += 1
                self.latency_ms[stage] = dt
            return value
        finally:
            with self._lock:
                self._pending.pop((stage, key), None)
            ev.set()

    def reset_counts(self) -> None:
        with self._lock:
            self.counts.clear()

    def clear(self) -> None:
        with self._lock:
            self.cache.clear()
            self._tables.data.clear()

    @property
    def cache_bytes(self) -> int:
        """Estimated bytes the frame caches hold now (at most ``cache_limit``)."""
        with self._lock:
            return self.cache.bytes

    @property
    def cache_limit(self) -> int:
        return self.cache.max_bytes

    # -- keys: the frame plus exactly the config a stage reads ------------------------------
    def set_label_source(self, boxes_for: Callable[[int, Frame], Boxes | None] | None,
                         version: Callable[[int], Any] = lambda i: 0) -> None:
        """Labels from elsewhere (e.g. the labelling tools' corrected boxes): ``boxes_for(i, frame)``
        replaces frame i's boxes (``frame`` is the source's); ``version(i)`` changes whenever frame i's
        corrections change, so that frame's label stages (frame, propagate, target, metrics)
        recompute and nothing else does."""
        with self._lock:
            self._boxes_for, self._labels_version = boxes_for, version

    def keys(self, i: int, p: Params) -> dict[str, tuple]:
        c = p.config
        lv = (self._labels_version(i),) if self._boxes_for is not None else ()
        acc = (i, c.accum)
        ras = acc + (c.grid, c.norm)
        net = ras + (p.checkpoint, p.precision)
        tgt = (i, c.freespace, c.grid) + lv
        prop = acc + (c.labels,) + lv
        dec = net + stage_values(c, "decode")
        rdm = net + stage_values(c, "rdm") + (c.eval.rdm_angles,)
        return {"frame": (i,) + lv, "accumulate": acc, "rasterize": ras, "propagate": prop, "ground": (i, c.freespace),
                "target": tgt, "network": net, "decode": dec, "rdm": rdm,
                "rdm_target": tgt + (c.eval.rdm_angles,), "metrics": dec + prop + (c.eval,),
                "fs_metrics": rdm + tgt + stage_values(c, "metrics") + (c.eval,)}

    # -- stages ------------------------------------------------------------------------------
    def source_frame(self, i: int) -> Frame:
        """Frame i as the sequence gives it (the labels before any correction), cached."""
        return self._memo("_source_frame", (i,), lambda: self.seq[i])

    def frame(self, i: int) -> Frame:
        """Frame i of the sequence, its boxes replaced by the label source when one is set."""
        boxes_for = self._boxes_for
        if boxes_for is None:
            return self._memo("frame", (i,), lambda: self.source_frame(i))

        def load() -> Frame:
            f = self.source_frame(i)
            return dataclasses.replace(f, boxes=boxes_for(i, f))

        return self._memo("frame", (i, self._labels_version(i)), load)

    def runner(self, p: Params):
        """The ModelRunner for (checkpoint, precision); raises DataError when it cannot load.

        A failure is logged (the terminal) and remembered only until :meth:`forget_failures` (the
        Model panel calls it on every selection), so the next selection of that checkpoint and setting
        tries again instead of repeating an old error; between selections the app has switched
        inference off, so nothing retries in a loop."""
        key = (p.checkpoint, p.precision, p.config.grid)
        with self._lock:
            r = self._runners.get(key)
            if r is None:
                r = self._failed.get(key)
        if r is None:
            try:
                calib = (lambda: self.calibration_inputs(p)) if "int8" in p.precision.lower() else None
                r = self.runner_factory(p.checkpoint, p.config.grid, p.precision, calib=calib)
            except DataError as e:
                log.error("cannot load %s on %s: %s", p.checkpoint, p.precision, e)
                r = e
            except Exception as e:  # a broken checkpoint file or a backend bug: say so, keep the app alive
                log.exception("cannot load %s on %s", p.checkpoint, p.precision)
                r = DataError(f"cannot load checkpoint: {type(e).__name__}: {e}", path=p.checkpoint)
            with self._lock:
                if isinstance(r, DataError):
                    self._failed[key] = r
                else:
                    self._runners[key] = r
        if isinstance(r, DataError):
            raise r
        return r

    def forget_failures(self) -> None:
        """Forget the checkpoints that failed to load: the next request tries each again."""
        with self._lock:
            self._failed.clear()

    def calibration_inputs(self, p: Params, n: int = 4) -> list[np.ndarray]:
        """Input rasters of n frames spread over the sequence (INT8 calibration)."""
        idx = np.linspace(0, len(self.seq) - 1, n).astype(int)
        out = []
        for i in dict.fromkeys(idx.tolist()):
            k = self.keys(i, p)
            radar_all, kept = self._memo("accumulate", k["accumulate"],
                                         lambda i=i: self.stages.accumulate_all(self.seq, i, p.config.accum))
            feats, _ = self._memo("rasterize", k["rasterize"], lambda radar_all=radar_all, kept=kept: self.stages.rasterize(
                radar_all.select(kept), p.config.grid, p.config.norm, doppler=p.config.accum.doppler))
            out.append(feats)
        return out

    def _detection_stages(self, i: int, p: Params, k: dict[str, tuple]) -> tuple:
        """(frame, radar_all, kept, radar, features, count, prop, net, net_error): the stages up to the
        network, under the stage keys ``k`` (``keys(i, p)``)."""
        if not 0 <= i < len(self.seq):
            raise IndexError(f"frame {i} out of range 0..{len(self.seq) - 1}")
        c, st = p.config, self.stages
        frame = self.frame(i)
        radar_all, kept = self._memo("accumulate", k["accumulate"], lambda: st.accumulate_all(self.seq, i, c.accum))
        radar = radar_all.select(kept)
        features, count = self._memo("rasterize", k["rasterize"],
                                     lambda: st.rasterize(radar, c.grid, c.norm, doppler=c.accum.doppler))
        prop = None
        if frame.boxes is not None:
            prop = self._memo("propagate", k["propagate"], lambda: st.propagate(frame.boxes, radar, c.labels))
        net = net_error = None
        if p.inference and p.checkpoint:
            try:
                runner = self.runner(p)
                net = self._memo("network", k["network"], lambda: runner.run(features))
            except DataError as e:
                net_error = str(e)
        return frame, radar_all, kept, radar, features, count, prop, net, net_error

    def detection_inputs(self, i: int, p: Params) -> tuple[Frame, Any, NetResult | None]:
        """(frame, propagation, network result or None) of frame i at p: only the stages detection
        metrics read (no ground, free-space target or RDM); cached as in ``result``."""
        frame, *_, prop, net, _err = self._detection_stages(i, p, self.keys(i, p))
        return frame, prop, net

    def result(self, i: int, p: Params, *, need_rdm: bool = True) -> FrameResult:
        """Every stage of frame i at params p (cached)."""
        c, k, st = p.config, self.keys(i, p), self.stages  # one set of keys for every stage of this result
        frame, radar_all, kept, radar, features, count, prop, net, net_error = self._detection_stages(i, p, k)
        ground = self._memo("ground", k["ground"], lambda: st.ground_mask(frame.lidar, c.freespace))
        head = c.grid.scaled(2)
        target = self._memo("target", k["target"], lambda: st.freespace_target(
            frame.lidar, frame.boxes, head, c.freespace, drivable=frame.drivable))
        def rdm_target_fn() -> tuple[np.ndarray, np.ndarray]:  # core.rdm.target_rdm: as the evaluation's
            rdm = self._rdm_table(head, c.eval.rdm_angles)
            return np.asarray(rdm.angles, np.float32), np.asarray(target_rdm(rdm, target), np.float32)
        angles, rdm_target = self._memo("rdm_target", k["rdm_target"], rdm_target_fn)
        preds = rdm_pred = metrics = fs_metrics = None
        if net is not None:
            th = c.model.score_thresholds
            preds = self._memo("decode", k["decode"], lambda: filter_scores(net.candidates, th))
            if need_rdm:
                _, rdm_pred = self._memo("rdm", k["rdm"], lambda: self._rdm(head, c.eval.rdm_angles, net.p_occ, c.model.p_occ))
                fs_metrics = self._memo("fs_metrics", k["fs_metrics"], lambda: freespace_metrics(net.p_occ, target, c))
            gts = eval_labels(frame.boxes, prop)
            metrics = self._memo("metrics", k["metrics"], lambda: frame_metrics(net.candidates, gts, c))
        b = self.result(i, p.b_params(), need_rdm=need_rdm) if p.compare and p.inference else None
        return FrameResult(index=i, t=float(frame.t), frame=frame, params=p, radar_all=radar_all, kept=kept,
                           radar=radar, features=features, count=count, prop=prop, ground=ground, target=target,
                           net=net, net_error=net_error, preds=preds, rdm_angles=angles, rdm_pred=rdm_pred,
                           rdm_target=rdm_target, metrics=metrics, fs_metrics=fs_metrics, b=b)

    def _rdm_table(self, grid: Grid, n_angles: int) -> Any:
        return self._memo("_rdm_tables", (grid, n_angles), lambda: self.stages.rdm_for(grid, n_angles))

    def _rdm(self, grid: Grid, n_angles: int, p_occ: np.ndarray, threshold: float) -> Any:
        rdm = self._rdm_table(grid, n_angles)
        return np.asarray(rdm.angles, np.float32), np.asarray(rdm(p_occ, threshold), np.float32)

    def polar(self, r: FrameResult) -> tuple[np.ndarray, np.ndarray, float] | None:
        """(polar p_occ (A, bins), angles (A,), bin_m) of a result's occupancy map (None: no network)."""
        if r.net is None:
            return None
        head = r.params.config.grid.scaled(2)
        n = r.params.config.eval.rdm_angles
        rdm = self._memo("_rdm_tables", (head, n), lambda: self.stages.rdm_for(head, n))
        return np.asarray(rdm.polar(r.net.p_occ)), np.asarray(rdm.angles), float(rdm.bin_m)

    # -- background work ----------------------------------------------------------------------
    def prefetch(self, indices: list[int], p: Params) -> None:
        """Prepare these frames in the background (a newer call supersedes an older one)."""
        with self._lock:
            self._prefetch_gen += 1
            gen = self._prefetch_gen

        def work() -> None:
            for i in indices:
                if self._prefetch_gen != gen:
                    return
                if 0 <= i < len(self.seq):
                    try:
                        self.result(i, p)
                    except Exception:  # surfaced when the frame is shown; never kill the thread
                        return

        self._prefetcher.submit(work)

    def close(self, timeout_s: float = 10.0) -> None:
        """Refuse new computations (``result`` then raises RuntimeError) and wait up to ``timeout_s``
        for those under way: a thread still inside the network when the process exits can abort it."""
        self._closed = True
        self._prefetcher.shutdown(wait=False, cancel_futures=True)
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            with self._lock:
                pending = list(self._pending.values())
            if not pending:
                return
            pending[0].wait(max(0.0, deadline - time.monotonic()))
