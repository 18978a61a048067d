"""End-to-end decoding: every pixel whose class probability passes that class's threshold is a box.

No NMS or clustering (paper III-G): training makes one pixel per object fire. Boxes are read straight
from the regression head at that pixel: centre = pixel centre + (dx, dy), width / length = exp of the
log sizes, yaw = atan2(sin, cos), height from a per-class default, score = the class probability.
``peak_kernel`` k > 1 (``ModelConfig.peak_kernel``, for a model trained with dense Gaussian targets)
keeps only the pixels whose probability is the maximum of their k x k window in that class channel.
"""

from __future__ import annotations

from typing import Sequence as Seq

import numpy as np
import torch
import torch.nn.functional as F

from core.config import Grid, ModelConfig
from core.errors import DataError
from core.types import Boxes

__all__ = ["decode", "DEFAULT_HEIGHTS", "head_grid_for"]

DEFAULT_HEIGHTS = (1.6, 1.75, 1.7)  # m, vehicle / pedestrian / cyclist (typical label heights)


def head_grid_for(grid: Grid, head_px: int) -> Grid:
    """The grid of a head of head_px pixels: ``grid`` itself when it already is, else grid.scaled(k)."""
    if grid.size_px == head_px:
        return grid
    if grid.size_px % head_px == 0:
        return grid.scaled(grid.size_px // head_px)
    raise DataError(f"head of {head_px} px does not fit the grid of {grid.size_px} px")


@torch.no_grad()
def decode(outputs: dict[str, torch.Tensor], grid: Grid, thresholds: Seq[float] | ModelConfig | None = None,
           *, max_boxes: int = 2000, peak_kernel: int | None = None) -> list[Boxes]:
    """Boxes per batch item from the logits of :class:`core.model.NVRadarNet`.

    grid: the input grid (or the head grid); thresholds: one probability per class (vehicle,
    pedestrian, cyclist), a ModelConfig (its ``score_thresholds``), or None for the defaults.
    A pixel may give one box per class whose threshold it passes. At most ``max_boxes`` per item
    (highest scores) so an untrained net cannot flood the caller. peak_kernel: see the module
    docstring (None: the ModelConfig's when one is given, else 1 = every pixel).
    """
    if thresholds is None:
        thresholds = ModelConfig().score_thresholds
    elif isinstance(thresholds, ModelConfig):
        if peak_kernel is None:
            peak_kernel = thresholds.peak_kernel
        thresholds = thresholds.score_thresholds
    k_peak = int(peak_kernel or 1)
    if k_peak < 1 or k_peak % 2 == 0:
        raise DataError(f"peak_kernel must be an odd window size >= 1, got {peak_kernel}")
    cls, reg = outputs["cls"].float(), outputs["reg"].float()
    b, k, h, w = cls.shape
    if len(thresholds) != k - 1:
        raise DataError(f"{len(thresholds)} score thresholds for {k - 1} classes")
    head = head_grid_for(grid, h)
    prob = torch.softmax(cls, dim=1)[:, 1:]  # (B, C, H, W)
    thr = torch.tensor([float(x) for x in thresholds], device=prob.device).view(1, -1, 1, 1)
    hit = prob >= thr
    if k_peak > 1:
        hit &= prob >= F.max_pool2d(prob, k_peak, stride=1, padding=k_peak // 2)
    out: list[Boxes] = []
    for i in range(b):
        ci, ri, ki = torch.nonzero(hit[i], as_tuple=True)
        score = prob[i, ci, ri, ki]
        if score.numel() > max_boxes:
            top = torch.topk(score, max_boxes).indices
            ci, ri, ki, score = ci[top], ri[top], ki[top], score[top]
        rg = reg[i][:, ri, ki].double().cpu().numpy()  # (6, N)
        ci_n, ri_n, ki_n = ci.cpu().numpy(), ri.cpu().numpy(), ki.cpu().numpy()
        px, py = head.rc_to_xy(ri_n.astype(np.float64), ki_n.astype(np.float64))
        height = np.asarray(DEFAULT_HEIGHTS, np.float64)[ci_n] if len(DEFAULT_HEIGHTS) >= k - 1 \
            else np.full(len(ci_n), 1.7)
        width = np.exp(np.clip(rg[2], -5, 5))
        length = np.exp(np.clip(rg[3], -5, 5))
        center = np.stack([px + rg[0], py + rg[1], 0.5 * height], 1)
        out.append(Boxes(center=center, size=np.stack([length, width, height], 1),
                         yaw=np.arctan2(rg[4], rg[5]), label=ci_n.astype(np.int8),
                         score=score.cpu().numpy()))
    return out
