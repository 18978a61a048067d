"""Free-space metrics: free-region accuracy / IoU, radial-distance-map (RDM) error and IoU, and the
OccupancyNet three-class comparison.

Inputs per frame: ``p_occ`` (H,W) occupancy probability of the free-space head and the target
states (H,W) uint8 from ``core.labels.freespace_target`` (0 free, 1 occupied, 2 unobserved,
3 partially observed) on the same grid (the head grid, ``Grid.scaled(2)``: ego at the centre,
+x to the right / columns, +y up / rows decrease).

Definitions (all accumulated over the whole dataset, i.e. one confusion count over all frames,
except RDM IoU, which is the mean of the per-frame IoUs):

* Free region: predicted free where ``p_occ < EvalConfig.free_threshold`` (paper: 0.4); target
  free = state 0. **Accuracy** = share of observed cells (states 0 and 1) where predicted free ==
  target free; **IoU** = |pred free & target free| / |pred free | target free| over observed cells.
  Partially observed (3) and unobserved (2) cells are left out of both.
* RDM: ``core.rdm.RadialDistanceMap(grid, EvalConfig.rdm_angles)`` at ``p_occ`` (the config's
  ``model.p_occ``, the threshold the app draws with), from the ego origin. The target RDM is
  :func:`core.rdm.target_rdm`, the function the app draws too: the first cell that is not free
  (occupied, unobserved and partial all end the observed free space). **RDM MAE** = mean over frames and angles of |d_pred - d_target| (m).
  **RDM IoU** = the IoU of the two star-shaped free regions the RDMs enclose, with each angle a
  circular sector of equal width: sum(min(d_p, d_t)^2) / sum(max(d_p, d_t)^2) per frame; the
  dataset value is the mean over frames (frames where both RDMs are 0 everywhere are skipped).
* OccupancyNet comparison (paper Table VIII): cells with centres 0..86 m ahead and within +-10 m
  sideways (``EvalConfig.occnet_box_m``); prediction occupied if p_occ > 0.65, free if < 0.35,
  otherwise unobserved (``free_split``: the config's ``model.free_split``); target classes: free = 0, occupied = 1,
  unobserved = 2 **and partial = 3** (a partially observed cell has no reliable state). IoU per
  class and their mean (``miou``).

NaN marks a value with nothing to measure (e.g. no observed cell at all).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Callable, Iterable

import numpy as np

from core.config import EvalConfig, Grid, ModelConfig
from core.rdm import RadialDistanceMap, target_rdm

__all__ = ["FreespaceEvaluator", "FreespaceState", "evaluate", "rdm_iou", "occnet_box_mask", "FREE", "OCCUPIED",
           "UNOBSERVED", "PARTIAL", "RdmFn"]

RdmFn = Callable[[np.ndarray, float], np.ndarray]
"""(p_occ (H,W), threshold) -> (n_angles,) free distance per bearing (m), as ``core.rdm.RadialDistanceMap``."""

FREE, OCCUPIED, UNOBSERVED, PARTIAL = 0, 1, 2, 3
_OCCNET_CLASSES = ("free", "occupied", "unobserved")


def _default_rdm_factory(grid: Grid, n_angles: int) -> RdmFn:
    return RadialDistanceMap.cached(grid, n_angles, (0.0, 0.0))


def rdm_iou(d_pred: np.ndarray, d_target: np.ndarray) -> float:
    """IoU of the free regions enclosed by two RDMs on the same equally spaced angles (NaN if both empty)."""
    lo = np.minimum(d_pred, d_target).astype(np.float64)
    hi = np.maximum(d_pred, d_target).astype(np.float64)
    den = float(np.sum(hi * hi))
    return float(np.sum(lo * lo)) / den if den > 0 else math.nan


def occnet_box_mask(grid: Grid, box_m: tuple[float, float] = (86.0, 10.0)) -> np.ndarray:
    """(H,W) bool: cell centres with 0 <= x <= box_m[0] and |y| <= box_m[1] (rig frame, metres)."""
    idx = np.arange(grid.size_px)
    x, _ = grid.rc_to_xy(0, idx)
    _, y = grid.rc_to_xy(idx, 0)
    cols = (x >= 0) & (x <= box_m[0])
    rows = np.abs(y) <= box_m[1]
    mask: np.ndarray = rows[:, None] & cols[None, :]
    return mask


@dataclass(frozen=True)
class FreespaceState:
    """What a ``mergeable`` :class:`FreespaceEvaluator` has accumulated: the integer cell counts, and per
    frame (in frame order) the RDM error (n_angles,) in metres and the RDM IoU (NaN: skipped). The float
    sums are rebuilt by ``merge`` frame by frame, so merged parts give the one-pass result bit for bit."""

    n_frames: int
    n_obs: int
    correct: int
    inter: int
    union: int
    occ_inter: np.ndarray
    occ_union: np.ndarray
    rdm_errors: list[np.ndarray]
    rdm_ious: list[float]
    shape: tuple[int, int] | None  # (H, W) of the maps, None before the first frame


class FreespaceEvaluator:
    """Streaming free-space evaluation: ``reset()``, ``process(p_occ, target)`` per frame, ``evaluate()``.

    grid: the grid of the maps (None: ``Grid(size_px=H, extent_m=100)`` from the first map).
    rdm_factory(grid, n_angles) -> callable (p_occ, threshold) -> (n_angles,) metres with
    ``.angles``; None uses ``core.rdm.RadialDistanceMap``. ``p_occ``: the RDM threshold and
    ``free_split``: the three-class split (free below, occupied above), both the model config's
    (``cfg.model.p_occ``, ``cfg.model.free_split``; defaults: ModelConfig's). ``mergeable``: also keep
    each frame's RDM error, so ``state()`` can travel and be ``merge``d (n_angles floats per frame).
    """

    def __init__(self, cfg: EvalConfig | None = None, grid: Grid | None = None,
                 rdm_factory: Callable[[Grid, int], RdmFn] | None = None, *, p_occ: float | None = None,
                 free_split: tuple[float, float] | None = None, mergeable: bool = False) -> None:
        self.cfg = cfg or EvalConfig()
        self.mergeable = bool(mergeable)
        self.p_occ = ModelConfig().p_occ if p_occ is None else float(p_occ)
        self.free_split = tuple(ModelConfig().free_split if free_split is None else free_split)
        self.grid = grid
        self._rdm_factory = rdm_factory or _default_rdm_factory
        self._rdm: RdmFn | None = None
        self._box: np.ndarray | None = None
        self.reset()

    def reset(self) -> None:
        self.n_frames = 0
        self._n_obs = self._correct = self._inter = self._union = 0
        self._occ_inter = np.zeros(3, np.int64)
        self._occ_union = np.zeros(3, np.int64)
        self._rdm_abs_sum: np.ndarray | None = None
        self._rdm_signed_sum: np.ndarray | None = None
        self._rdm_ious: list[float] = []
        self._angles: np.ndarray | None = None
        self._rdm_errors: list[np.ndarray] = []
        self._frame_ious: list[float] = []

    def state(self) -> FreespaceState:
        """The accumulated statistics (a ``mergeable`` evaluator only; see :class:`FreespaceState`)."""
        if not self.mergeable:
            raise ValueError("FreespaceEvaluator.state() needs mergeable=True (it keeps the per-frame RDM errors)")
        shape = None if self.grid is None else (self.grid.size_px, self.grid.size_px)
        return FreespaceState(self.n_frames, self._n_obs, self._correct, self._inter, self._union,
                              self._occ_inter.copy(), self._occ_union.copy(), list(self._rdm_errors),
                              list(self._frame_ious), shape)

    def merge(self, st: FreespaceState) -> None:
        """Add the frames of ``st`` after those seen so far (exactly as if this evaluator had processed them)."""
        if st.n_frames and st.shape is not None:
            self._setup(st.shape)  # the RDM's angles, as a frame of that shape sets them
        self.n_frames += st.n_frames
        self._n_obs += st.n_obs
        self._correct += st.correct
        self._inter += st.inter
        self._union += st.union
        self._occ_inter += st.occ_inter
        self._occ_union += st.occ_union
        for err, iou in zip(st.rdm_errors, st.rdm_ious):
            self._add_rdm(err, iou)

    def _add_rdm(self, err: np.ndarray, iou: float) -> None:
        """One frame's RDM error (n_angles,) m and IoU into the sums (kept per frame when mergeable)."""
        if self._rdm_abs_sum is None or self._rdm_signed_sum is None:
            self._rdm_abs_sum = np.zeros_like(err)
            self._rdm_signed_sum = np.zeros_like(err)
        self._rdm_abs_sum += np.abs(err)
        self._rdm_signed_sum += err
        if not math.isnan(iou):
            self._rdm_ious.append(iou)
        if self.mergeable:
            self._rdm_errors.append(err)
            self._frame_ious.append(float(iou))

    def _setup(self, shape: tuple[int, ...]) -> tuple[RdmFn, np.ndarray]:
        """Check the map shape against the grid; the RDM function and the OccupancyNet box mask (H,W)."""
        if len(shape) != 2 or shape[0] != shape[1]:
            raise ValueError(f"free-space maps must be square, got {shape}")
        if self.grid is None:
            self.grid = Grid(size_px=shape[0], extent_m=Grid().extent_m)
        if self.grid.size_px != shape[0]:
            raise ValueError(f"map of {shape[0]} px does not match the grid of {self.grid.size_px} px")
        if self._rdm is None or self._box is None:
            self._rdm = self._rdm_factory(self.grid, int(self.cfg.rdm_angles))
            self._angles = np.asarray(getattr(self._rdm, "angles",
                                              np.linspace(0, 2 * np.pi, self.cfg.rdm_angles, endpoint=False)))
            self._box = occnet_box_mask(self.grid, self.cfg.occnet_box_m)
        return self._rdm, self._box

    def process(self, p_occ: np.ndarray, target: np.ndarray) -> None:
        """Add one frame: p_occ (H,W) float in [0,1], target (H,W) uint8 states."""
        p = np.asarray(p_occ, np.float32)
        t = np.asarray(target)
        if p.shape != t.shape:
            raise ValueError(f"p_occ {p.shape} and target {t.shape} differ in shape")
        rdm, box = self._setup(p.shape)
        cfg = self.cfg
        self.n_frames += 1
        pred_free = p < cfg.free_threshold
        tgt_free = t == FREE
        obs = tgt_free | (t == OCCUPIED)
        self._n_obs += int(obs.sum())
        self._correct += int((obs & (pred_free == tgt_free)).sum())
        self._inter += int((obs & pred_free & tgt_free).sum())
        self._union += int((obs & (pred_free | tgt_free)).sum())
        # RDMs
        d_pred = np.asarray(rdm(p, self.p_occ), np.float64)
        d_tgt = np.asarray(target_rdm(rdm, t), np.float64)
        self._add_rdm(d_pred - d_tgt, rdm_iou(d_pred, d_tgt))
        # OccupancyNet three classes in the box
        lo, hi = self.free_split
        pb = p[box]
        pc = np.full(pb.shape, 2, np.int8)  # unobserved
        pc[pb < lo] = 0
        pc[pb > hi] = 1
        tb = t[box]
        tc = np.full(tb.shape, 2, np.int8)  # unobserved and partial
        tc[tb == FREE] = 0
        tc[tb == OCCUPIED] = 1
        for k in range(3):
            a, b = pc == k, tc == k
            self._occ_inter[k] += int((a & b).sum())
            self._occ_union[k] += int((a | b).sum())

    def evaluate(self) -> dict[str, Any]:
        """{"accuracy", "iou", "rdm_mae", "rdm_iou", "occnet": {"occupied", "free", "unobserved", "miou"},
        "rdm_error_by_angle": {"angles_rad", "mae_m", "bias_m"}, "n_frames", "n_observed_cells"}."""
        nan = math.nan
        occ: dict[str, float] = {}
        for k, name in enumerate(_OCCNET_CLASSES):
            u = int(self._occ_union[k])
            occ[name] = float(self._occ_inter[k] / u) if u else nan
        vals = [occ[n] for n in _OCCNET_CLASSES if not math.isnan(occ[n])]
        occ["miou"] = float(np.mean(vals)) if vals else nan
        by_angle: dict[str, list[float]]
        if self._rdm_abs_sum is not None and self._rdm_signed_sum is not None and self.n_frames:
            per_angle: np.ndarray = self._rdm_abs_sum / self.n_frames
            bias: np.ndarray = self._rdm_signed_sum / self.n_frames
            rdm_mae = float(per_angle.mean())
            by_angle = {"angles_rad": np.asarray(self._angles, float).tolist(), "mae_m": per_angle.tolist(),
                        "bias_m": bias.tolist()}
        else:
            rdm_mae, by_angle = nan, {"angles_rad": [], "mae_m": [], "bias_m": []}
        return {
            "accuracy": self._correct / self._n_obs if self._n_obs else nan,
            "iou": self._inter / self._union if self._union else nan,
            "rdm_mae": rdm_mae,
            "rdm_iou": float(np.mean(self._rdm_ious)) if self._rdm_ious else nan,
            "occnet": occ,
            "rdm_error_by_angle": by_angle,
            "n_frames": self.n_frames,
            "n_observed_cells": self._n_obs,
        }


def evaluate(p_occ_maps: Iterable[np.ndarray], targets: Iterable[np.ndarray], cfg: EvalConfig | None = None,
             *, grid: Grid | None = None, rdm_factory: Callable[[Grid, int], RdmFn] | None = None,
             p_occ: float | None = None, free_split: tuple[float, float] | None = None) -> dict[str, Any]:
    """Free-space metrics over a dataset (see the module docstring); maps and targets pair up per frame."""
    maps, tgts = list(p_occ_maps), list(targets)
    if len(maps) != len(tgts):
        raise ValueError(f"evaluate: {len(maps)} p_occ maps but {len(tgts)} targets")
    ev = FreespaceEvaluator(cfg, grid, rdm_factory, p_occ=p_occ, free_split=free_split)
    for p, t in zip(maps, tgts):
        ev.process(p, t)
    return ev.evaluate()
