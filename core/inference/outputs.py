"""From logits to what a viewer shows, in NumPy: probabilities, the occupancy map, candidate boxes.

:func:`core.model.decode` is the reference decoder (torch, any batch); :func:`candidates` computes
the same boxes from NumPy logits of one frame with a handful of vectorised calls on the pixels that
pass, so a caller sharing the interpreter with busy Python threads (the app's drawing) hands the GIL
over a few times instead of once per torch op. tests/core/inference/test_outputs.py pins the two together.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Sequence as Seq

import numpy as np

from core.config import Grid
from core.errors import DataError
from core.model.decode import DEFAULT_HEIGHTS, head_grid_for
from core.types import Boxes

__all__ = ["Reduced", "reduce", "candidates", "softmax"]


def softmax(logits: np.ndarray, axis: int = 0) -> np.ndarray:
    """Numerically stable softmax of f32 logits along ``axis``."""
    e = np.exp(logits - logits.max(axis=axis, keepdims=True))
    e /= e.sum(axis=axis, keepdims=True)
    return e


@dataclass(frozen=True)
class Reduced:
    """One frame's outputs as a viewer needs them (head grids: detection 1/4, free space 1/2).

    prob (C,H/4,W/4) f32: foreground class probabilities (vehicle, pedestrian, cyclist);
    heat (H/4,W/4) f32 the highest of them, heat_cls (H/4,W/4) u8 its class; p_occ (H/2,W/2) f32
    the occupied probability; candidates: boxes (rig frame) with score >= the floor.
    """

    prob: np.ndarray
    heat: np.ndarray
    heat_cls: np.ndarray
    p_occ: np.ndarray
    candidates: Boxes


def candidates(prob: np.ndarray, reg: np.ndarray, grid: Grid, thresholds: Seq[float],
               max_boxes: int = 2000) -> Boxes:
    """Boxes of one frame, as :func:`core.model.decode`: every (class, pixel) whose probability passes
    that class's threshold, at most ``max_boxes`` (highest scores).

    prob (C,h,w) foreground probabilities, reg (6,h,w) regression logits (dx, dy, log w, log l,
    sin, cos) on the detection head grid; grid the input (or head) grid.
    """
    c, h, w = prob.shape
    if len(thresholds) != c:
        raise DataError(f"{len(thresholds)} score thresholds for {c} classes")
    head = head_grid_for(grid, h)
    thr = np.asarray(thresholds, np.float32).reshape(-1, 1, 1)
    ci, ri, ki = np.nonzero(prob >= thr)  # class-major, then row, then column: decode's order
    score = prob[ci, ri, ki]
    if len(score) > max_boxes:
        top = np.argsort(-score, kind="stable")[:max_boxes]
        ci, ri, ki, score = ci[top], ri[top], ki[top], score[top]
    rg = reg[:, ri, ki].astype(np.float64)  # (6, N)
    px, py = head.rc_to_xy(ri.astype(np.float64), ki.astype(np.float64))
    height = np.asarray(DEFAULT_HEIGHTS, np.float64)[ci] if len(DEFAULT_HEIGHTS) >= c else np.full(len(ci), 1.7)
    width = np.exp(np.clip(rg[2], -5, 5))
    length = np.exp(np.clip(rg[3], -5, 5))
    center = np.stack([px + rg[0], py + rg[1], 0.5 * height], 1)
    return Boxes(center=center, size=np.stack([length, width, height], 1), yaw=np.arctan2(rg[4], rg[5]),
                 label=ci.astype(np.int8), score=score.astype(np.float32))


def reduce(out: dict[str, np.ndarray], grid: Grid, floor: float, max_boxes: int = 2000, item: int = 0) -> Reduced:
    """Batch item ``item`` of a session's outputs -> :class:`Reduced` (candidates at score >= floor).
    Uses the session's "prob" / "p_occ" when it computed them (``load_session(probs=True)``)."""
    if "prob" in out and "p_occ" in out:
        prob, p_occ = out["prob"][item], out["p_occ"][item]
    else:
        prob = softmax(out["cls"][item].astype(np.float32, copy=False))[1:]  # (C, H/4, W/4)
        occ = out["occ"][item]
        p_occ = 1.0 / (1.0 + np.exp(occ[0] - occ[1]))  # softmax over two classes, channel 1
    heat_cls = prob.argmax(0)
    heat = np.take_along_axis(prob, heat_cls[None], 0)[0]
    boxes = candidates(prob, out["reg"][item], grid, (float(floor),) * prob.shape[0], max_boxes)
    return Reduced(prob=prob, heat=heat, heat_cls=heat_cls.astype(np.uint8), p_occ=p_occ.astype(np.float32),
                   candidates=boxes)
