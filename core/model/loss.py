"""The NVRadarNet loss: end-to-end (OneNet-style) detection loss, inverse-sensor-model free-space loss,
and learned task weighting.

Targets come batched from :func:`core.model.loss.collate_targets` (or ``core.data``):
    cls (B, H4, W4) long, obj (B, H4, W4) long (-1 none; object ids unique within one item),
    reg (B, 6, H4, W4) float, ignore (B, H4, W4) bool, occ (B, H2, W2) uint8 free-space states.

Detection (paper III-G): per object, among its foreground pixels the one with the lowest
``cls_cost_weight * CE + L1`` (computed without gradient) is the only positive; the object's other
pixels are ignored. Background pixels are mined: the top-k cross-entropies among background,
k = max(hard_negative_ratio * positives, min_hard_negatives). Class CE (with class weights) is summed
over positives and mined negatives and divided by the number of positives (at least 1); L1 regression
only on positives, divided by the number of positives.

Dense positives (``train.positives = "dense"``, an ablation of the single positive): a Gaussian splat
per object on the class channel of its label (CenterNet-style), value exp(-d^2 / 2 sigma^2) on the
object's foreground pixels with d the distance (m) from the pixel centre to the box centre and
sigma = max(``SPLAT_SIGMA_MIN_M``, min(width, length) / 3); the pixel nearest the centre is 1. The class
head is trained with the penalty-reduced focal loss on its softmax probabilities (alpha 2, beta 4,
every non-ignored pixel, positive terms scaled by the class weights, divided by the number of objects),
the regression head with L1 weighted by the splat over the foreground pixels. Decode with
``model.peak_kernel`` 3 (local maxima only) to read one box per peak.

Free space (inverse sensor model): soft cross-entropy of the 2-class head against a target occupancy
q: free 0, occupied 1, unobserved 0.5 (so the net learns "don't know" there), partially observed
``PARTIAL_TARGET`` with weight ``FreespaceConfig.partial_weight``; averaged over cells by weight.

Task weighting with learned log-variances s_i (one per head):
    'uncertainty'  total = sum_i L_i exp(-s_i) + mean_i s_i      (minimum at exp(-s_i) = 1 / (K L_i))
    'paper'        total = sum_i L_i w_i + mean_i w_i, w_i = exp(-s_i)   (printed form; minimum at w -> 0)
    'fixed'        total = sum_i L_i
"""

from __future__ import annotations

from typing import Protocol, Sequence

import numpy as np
import torch
import torch.nn.functional as F
from torch import nn

from core.config import FreespaceConfig, TrainConfig


class TargetMaps(Protocol):
    """The per-frame training targets the loss reads (:class:`core.labels.targets.Targets` has them)."""

    cls: np.ndarray  # (H4, W4) class id, 0 background
    obj: np.ndarray  # (H4, W4) object index, -1 none
    reg: np.ndarray  # (6, H4, W4) regression targets
    ignore: np.ndarray  # (H4, W4) bool
    occ: np.ndarray  # (H2, W2) free-space states

__all__ = ["NVRadarNetLoss", "select_positives", "freespace_loss", "collate_targets", "gaussian_splat", "focal_loss",
           "TASKS", "PARTIAL_TARGET", "SPLAT_SIGMA_MIN_M"]

TASKS = ("cls", "reg", "occ")
PARTIAL_TARGET = 0.25  # a shadow-edge cell: partly seen free (0), partly unobserved (0.5)
_OCC_TARGET = (0.0, 1.0, 0.5, PARTIAL_TARGET)  # by free-space state 0 free, 1 occupied, 2 unobserved, 3 partial
SPLAT_SIGMA_MIN_M = 0.5  # a pedestrian's splat still reaches its neighbour pixels at 1 m
_FOCAL_ALPHA, _FOCAL_BETA = 2.0, 4.0  # CenterNet's focal exponents


def select_positives(cost: torch.Tensor, obj: torch.Tensor) -> torch.Tensor:
    """Flat indices (into cost.view(-1)) of the lowest-cost pixel of each object (ties: lowest index).

    cost (B, H, W), obj (B, H, W) long with -1 for no object. Objects are told apart per batch item.
    """
    b, h, w = obj.shape
    flat_obj = obj.reshape(b, -1)
    fg = flat_obj >= 0
    if not bool(fg.any()):
        return torch.zeros(0, dtype=torch.long, device=cost.device)
    n_obj = int(flat_obj.max()) + 1
    item = torch.arange(b, device=obj.device)[:, None].expand_as(flat_obj)
    gid = (item * n_obj + flat_obj)[fg]  # global object id per foreground pixel
    pix = torch.arange(b * h * w, device=obj.device).reshape(b, -1)[fg]
    c = cost.reshape(b, -1)[fg].float()
    g = b * n_obj
    best = torch.full((g,), float("inf"), device=cost.device).scatter_reduce(0, gid, c, "amin")
    is_best = c <= best[gid]
    big = torch.full((g,), b * h * w, dtype=torch.long, device=cost.device)
    chosen = big.scatter_reduce(0, gid[is_best], pix[is_best], "amin")
    return chosen[chosen < b * h * w]


def freespace_loss(occ_logits: torch.Tensor, states: torch.Tensor, partial_weight: float) -> torch.Tensor:
    """Inverse-sensor-model loss: weighted soft CE of the occupancy head against 0 / 1 / 0.5 targets."""
    states = states.long()
    q = torch.tensor(_OCC_TARGET, device=occ_logits.device)[states]  # (B, H2, W2) target p_occ
    wt = torch.tensor((1.0, 1.0, 1.0, partial_weight), device=occ_logits.device)[states]
    logp = F.log_softmax(occ_logits.float(), dim=1)  # (B, 2, H2, W2)
    ce = -((1.0 - q) * logp[:, 0] + q * logp[:, 1])
    return (ce * wt).sum() / wt.sum().clamp_min(1e-6)


def gaussian_splat(tcls: torch.Tensor, tobj: torch.Tensor, treg: torch.Tensor,
                   num_classes: int) -> tuple[torch.Tensor, torch.Tensor]:
    """(heat (B, C, H, W) in [0, 1], peak flat indices into (B, H, W)) from the single-positive targets.

    tcls (B, H, W) 0 background / 1 + label, tobj (B, H, W) object index or -1, treg (B, 6, H, W) with
    dx, dy (m, pixel centre -> box centre) and log width, log length on foreground pixels. The splat
    lives on the object's own foreground pixels; its peak (the pixel nearest the centre) is exactly 1.
    """
    b, h, w = tcls.shape
    d2 = treg[:, 0] ** 2 + treg[:, 1] ** 2  # (B, H, W) m^2
    short = torch.minimum(treg[:, 2], treg[:, 3]).clamp(-5.0, 5.0).exp()  # the box's shorter side, m
    sigma = torch.clamp(short / 3.0, min=SPLAT_SIGMA_MIN_M)
    g = torch.exp(-d2 / (2.0 * sigma ** 2))
    fg = tobj >= 0
    peaks = select_positives(d2, tobj)
    g = torch.where(fg, g, torch.zeros_like(g)).reshape(-1)
    g[peaks] = 1.0
    g = g.reshape(b, h, w)
    onehot = F.one_hot((tcls - 1).clamp_min(0), num_classes).permute(0, 3, 1, 2).to(g.dtype)  # (B, C, H, W)
    heat = onehot * g[:, None]
    return heat, peaks


def focal_loss(cls_logits: torch.Tensor, heat: torch.Tensor, valid: torch.Tensor,
               class_weights: torch.Tensor) -> torch.Tensor:
    """Penalty-reduced focal loss (CenterNet) of the softmax class probabilities against the splat,
    summed over valid pixels (B, H, W) and classes; positives (heat == 1) weighted per class (C,)."""
    p = torch.softmax(cls_logits.float(), dim=1)[:, 1:].clamp(1e-4, 1.0 - 1e-4)  # (B, C, H, W)
    pos = heat >= 1.0
    pos_term = -((1.0 - p) ** _FOCAL_ALPHA) * torch.log(p) * class_weights.view(1, -1, 1, 1)
    neg_term = -((1.0 - heat) ** _FOCAL_BETA) * (p ** _FOCAL_ALPHA) * torch.log(1.0 - p)
    per = torch.where(pos, pos_term, neg_term) * valid[:, None]
    return per.sum()


class NVRadarNetLoss(nn.Module):
    """Loss of the three heads plus learned task weights (``self.log_vars``, one per head in TASKS)."""

    class_weights: torch.Tensor  # (num_classes + 1,) buffer: cross-entropy weight per class, background first

    def __init__(self, train: TrainConfig | None = None, freespace: FreespaceConfig | None = None) -> None:
        super().__init__()
        train = TrainConfig() if train is None else train
        freespace = FreespaceConfig() if freespace is None else freespace
        self.register_buffer("class_weights", torch.tensor(train.class_weights, dtype=torch.float32))
        self.cls_cost_weight = float(train.cls_cost_weight)
        self.hard_negative_ratio = int(train.hard_negative_ratio)
        self.min_hard_negatives = int(train.min_hard_negatives)
        self.task_weighting = train.task_weighting
        self.positives = train.positives
        self.partial_weight = float(freespace.partial_weight)
        self.log_vars = nn.Parameter(torch.zeros(len(TASKS)))

    def task_weights(self) -> torch.Tensor:
        """exp(-s_i) per head (1 for 'fixed')."""
        if self.task_weighting == "fixed":
            return torch.ones_like(self.log_vars)
        return torch.exp(-self.log_vars)

    def combine(self, losses: torch.Tensor) -> torch.Tensor:
        """Total from the per-head losses (K,) under the configured task weighting."""
        w = torch.exp(-self.log_vars)
        if self.task_weighting == "uncertainty":
            return (losses * w).sum() + self.log_vars.mean()
        if self.task_weighting == "paper":
            return (losses * w).sum() + w.mean()
        return losses.sum()

    def detection_terms(self, cls_logits: torch.Tensor, reg: torch.Tensor, t: dict[str, torch.Tensor]
                        ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor]:
        """(cls loss, reg loss, positive flat indices, mined negative flat indices)."""
        cls_logits, reg = cls_logits.float(), reg.float()
        tcls, tobj, treg, tign = t["cls"].long(), t["obj"].long(), t["reg"].float(), t["ignore"].bool()
        ce = F.cross_entropy(cls_logits, tcls, reduction="none")  # (B, H, W)
        l1 = (reg - treg).abs().sum(1)  # (B, H, W)
        with torch.no_grad():
            pos = select_positives(self.cls_cost_weight * ce + l1, tobj)
            n_pos = int(pos.numel())
            bg = ((tcls == 0) & ~tign).reshape(-1)
            n_bg = int(bg.sum())
            k = min(max(self.hard_negative_ratio * n_pos, self.min_hard_negatives), n_bg)
            ce_bg = torch.where(bg, ce.detach().reshape(-1), torch.full_like(ce.reshape(-1), -1.0))
            neg = torch.topk(ce_bg, k).indices if k > 0 else pos[:0]
        wts = self.class_weights[tcls.reshape(-1)]
        ce_flat = ce.reshape(-1) * wts
        denom = max(n_pos, 1)
        cls_loss = (ce_flat[pos].sum() + ce_flat[neg].sum()) / denom
        reg_loss = l1.reshape(-1)[pos].sum() / denom
        return cls_loss, reg_loss, pos, neg

    def dense_terms(self, cls_logits: torch.Tensor, reg: torch.Tensor, t: dict[str, torch.Tensor]
                    ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor]:
        """(focal cls loss, splat-weighted reg loss, peak flat indices, no mined negatives)."""
        reg = reg.float()
        tcls, tobj, treg, tign = t["cls"].long(), t["obj"].long(), t["reg"].float(), t["ignore"].bool()
        with torch.no_grad():
            heat, peaks = gaussian_splat(tcls, tobj, treg, cls_logits.shape[1] - 1)
        denom = max(int(peaks.numel()), 1)
        cls_loss = focal_loss(cls_logits, heat, (~tign).float(), self.class_weights[1:]) / denom
        g = heat.sum(1)  # (B, H, W): the splat of each foreground pixel's own object
        l1 = (reg - treg).abs().sum(1)
        reg_loss = (l1 * g).sum() / g.sum().clamp_min(1.0)
        return cls_loss, reg_loss, peaks, peaks[:0]

    def forward(self, outputs: dict[str, torch.Tensor], targets: dict[str, torch.Tensor]
                ) -> tuple[torch.Tensor, dict[str, torch.Tensor]]:
        """-> (total, {"cls","reg","occ": loss, "w_cls","w_reg","w_occ": task weight, "n_pos": count})."""
        terms = self.dense_terms if self.positives == "dense" else self.detection_terms
        cls_loss, reg_loss, pos, _ = terms(outputs["cls"], outputs["reg"], targets)
        occ_loss = freespace_loss(outputs["occ"], targets["occ"], self.partial_weight)
        losses = torch.stack([cls_loss, reg_loss, occ_loss])
        total = self.combine(losses)
        w = self.task_weights().detach()
        info = {name: losses[i].detach() for i, name in enumerate(TASKS)}
        info.update({f"w_{name}": w[i] for i, name in enumerate(TASKS)})
        info["n_pos"] = torch.tensor(float(pos.numel()))
        return total, info


def collate_targets(items: Sequence[TargetMaps]) -> dict[str, torch.Tensor]:
    """Stack a list of :class:`core.labels.targets.Targets` into the batch dict the loss takes."""
    return {
        "cls": torch.from_numpy(np.stack([t.cls for t in items])),
        "obj": torch.from_numpy(np.stack([t.obj for t in items])),
        "reg": torch.from_numpy(np.stack([t.reg for t in items])),
        "ignore": torch.from_numpy(np.stack([t.ignore for t in items])),
        "occ": torch.from_numpy(np.stack([t.occ for t in items]).astype(np.int64)),
    }
