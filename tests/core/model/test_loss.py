import numpy as np
import pytest
import torch

from core.config import FreespaceConfig, Grid, TrainConfig
from core.labels.targets import make_targets
from core.model.loss import NVRadarNetLoss, collate_targets, freespace_loss, select_positives
from core.types import Boxes

GRID = Grid(size_px=128, extent_m=32.0)  # head 32 px at 2 m, free space 64 px


def scene_targets():
    b = Boxes(center=np.array([[5.0, 3.0, 0.8], [-12.0, -6.0, 0.8]]), size=np.array([[9.0, 5.0, 1.6], [7.0, 4.5, 1.6]]),
              yaw=np.array([0.2, 1.2]), label=np.array([0, 2]))
    return make_targets(b, GRID)


def random_outputs(seed=0, b=1):
    g = torch.Generator().manual_seed(seed)
    h = GRID.size_px // 4
    return {"cls": torch.randn(b, 4, h, h, generator=g, requires_grad=True),
            "reg": torch.randn(b, 6, h, h, generator=g, requires_grad=True),
            "occ": torch.randn(b, 2, 2 * h, 2 * h, generator=g, requires_grad=True)}


def test_select_positives_picks_the_lowest_cost_pixel_per_object_and_item():
    obj = torch.full((2, 4, 4), -1)
    obj[0, :2, :2] = 0
    obj[0, 2:, 2:] = 1
    obj[1, :2, :] = 0  # the same id in another item is another object
    cost = torch.rand(2, 4, 4)
    cost[0, 1, 0] = -1.0
    cost[0, 3, 2] = -2.0
    cost[1, 0, 3] = -3.0
    pos = select_positives(cost, obj).sort().values
    expect = torch.tensor([0 * 16 + 1 * 4 + 0, 0 * 16 + 3 * 4 + 2, 1 * 16 + 0 * 4 + 3]).sort().values
    assert torch.equal(pos, expect)
    assert select_positives(cost, torch.full((2, 4, 4), -1)).numel() == 0


def test_one_positive_per_object_and_gradient_only_at_the_chosen_pixel():
    t = scene_targets()
    assert (t.obj == 0).sum() > 3 and (t.obj == 1).sum() > 3
    tb = collate_targets([t])
    out = random_outputs()
    loss = NVRadarNetLoss(TrainConfig(hard_negative_ratio=0, min_hard_negatives=0, task_weighting="fixed"))
    cls_loss, reg_loss, pos, neg = loss.detection_terms(out["cls"], out["reg"], tb)
    assert pos.numel() == 2 and neg.numel() == 0
    assert set(tb["obj"].reshape(-1)[pos].tolist()) == {0, 1}  # exactly one per object
    # the chosen pixel has the lowest cost among its object's pixels
    ce = torch.nn.functional.cross_entropy(out["cls"], tb["cls"], reduction="none").detach()
    l1 = (out["reg"] - tb["reg"]).abs().sum(1).detach()
    cost = (ce + l1).reshape(-1)
    for p in pos.tolist():
        o = int(tb["obj"].reshape(-1)[p])
        assert cost[p] == cost[tb["obj"].reshape(-1) == o].min()
    (cls_loss + reg_loss).backward()
    g_cls = out["cls"].grad.abs().sum(1).reshape(-1)
    g_reg = out["reg"].grad.abs().sum(1).reshape(-1)
    fg = (tb["obj"].reshape(-1) >= 0)
    chosen = torch.zeros_like(fg)
    chosen[pos] = True
    assert (g_cls[chosen] > 0).all() and (g_reg[chosen] > 0).all()
    assert (g_cls[fg & ~chosen] == 0).all() and (g_reg[fg & ~chosen] == 0).all()  # other fg pixels ignored
    assert (g_cls[~fg] == 0).all()  # no negatives mined here


def test_hard_negative_mining_keeps_the_top_k_background_and_skips_ignore():
    t = scene_targets()
    t.ignore[:4, :] = True
    tb = collate_targets([t])
    out = random_outputs(1)
    loss = NVRadarNetLoss(TrainConfig(hard_negative_ratio=5, min_hard_negatives=3))
    _, _, pos, neg = loss.detection_terms(out["cls"], out["reg"], tb)
    assert neg.numel() == 10  # 5 per positive, above the minimum of 3
    bg = ((tb["cls"] == 0) & ~tb["ignore"]).reshape(-1)
    assert bg[neg].all()
    ce = torch.nn.functional.cross_entropy(out["cls"], tb["cls"], reduction="none").detach().reshape(-1)
    assert ce[neg].min() >= ce[bg].topk(10).values.min()
    # no objects: the minimum number of negatives, divided by 1
    empty = collate_targets([make_targets(None, GRID)])
    c, r, p, n = loss.detection_terms(out["cls"], out["reg"], empty)
    assert p.numel() == 0 and n.numel() == 3 and r.item() == 0.0
    assert c.item() == pytest.approx(ce.new_tensor(torch.nn.functional.cross_entropy(
        out["cls"], empty["cls"], reduction="none").detach().reshape(-1).topk(3).values.sum().item()).item(), rel=1e-5)


def test_cross_entropy_is_divided_by_the_number_of_positives_with_class_weights():
    t = scene_targets()
    tb = collate_targets([t])
    out = random_outputs(2)
    w = (1.0, 1.0, 1.0, 4.0)
    loss = NVRadarNetLoss(TrainConfig(hard_negative_ratio=0, min_hard_negatives=0, class_weights=w))
    c, _, pos, _ = loss.detection_terms(out["cls"], out["reg"], tb)
    ce = torch.nn.functional.cross_entropy(out["cls"], tb["cls"], reduction="none").reshape(-1)
    tc = tb["cls"].reshape(-1)
    ref = sum(ce[p] * w[tc[p]] for p in pos.tolist()) / 2
    assert c.item() == pytest.approx(ref.item(), rel=1e-5)


def test_freespace_loss_soft_targets_and_partial_weight():
    states = torch.tensor([[[0, 1, 2, 3]]])
    logits = torch.zeros(1, 2, 1, 4)  # p_occ = 0.5 everywhere
    ln2 = np.log(2.0)  # p_occ = 0.5 vs targets 0, 1, 0.5, 0.25
    assert freespace_loss(logits, states, 0.5).item() == pytest.approx(ln2, rel=1e-5)
    # the unobserved cell's loss is minimal at p_occ = 0.5
    def cell(p):
        lg = torch.zeros(1, 2, 1, 1)
        lg[0, 1] = float(np.log(p / (1 - p)))
        return freespace_loss(lg, torch.tensor([[[2]]]), 1.0).item()
    assert cell(0.5) < cell(0.3) and cell(0.5) < cell(0.7)
    # partial weight 0 removes the partial cell from the loss
    lg = torch.zeros(1, 2, 1, 2)
    lg[0, 1, 0, 1] = -5.0  # confident free on a partial (occupied-target) cell
    s = torch.tensor([[[0, 3]]])
    assert freespace_loss(lg, s, 0.0).item() == pytest.approx(ln2, rel=1e-5)
    assert freespace_loss(lg, s, 1.0).item() > freespace_loss(lg, s, 0.5).item() > ln2


def optimise_log_vars(mode, losses=(2.0, 0.5, 0.1), steps=3000):
    crit = NVRadarNetLoss(TrainConfig(task_weighting=mode))
    opt = torch.optim.Adam([crit.log_vars], lr=0.05)
    L = torch.tensor(losses)
    for _ in range(steps):
        opt.zero_grad()
        crit.combine(L).backward()
        opt.step()
    return crit.task_weights().detach()


def test_uncertainty_weighting_converges_while_the_printed_form_drives_weights_to_zero():
    losses = (2.0, 0.5, 0.1)
    w_unc = optimise_log_vars("uncertainty", losses)
    expect = 1.0 / (3 * torch.tensor(losses))  # d/ds [L exp(-s) + s / K] = 0
    assert torch.isfinite(w_unc).all()
    torch.testing.assert_close(w_unc, expect, rtol=0.02, atol=1e-3)
    w_paper = optimise_log_vars("paper", losses)
    assert (w_paper < 0.02).all()  # heading to 0: every task switched off
    assert (w_paper < 0.1 * expect).all()
    fixed = NVRadarNetLoss(TrainConfig(task_weighting="fixed"))
    assert torch.equal(fixed.task_weights(), torch.ones(3))
    assert fixed.combine(torch.tensor(losses)).item() == pytest.approx(sum(losses))


def test_forward_returns_total_and_per_head_losses_and_weights():
    t = scene_targets()
    t.occ[:] = np.random.default_rng(0).integers(0, 4, t.occ.shape)
    tb = collate_targets([t, t])
    out = random_outputs(3, b=2)
    total, info = NVRadarNetLoss(TrainConfig(), FreespaceConfig())(out, tb)
    assert set(info) >= {"cls", "reg", "occ", "w_cls", "w_reg", "w_occ", "n_pos"}
    assert info["n_pos"].item() == 4
    assert torch.isfinite(total)
    total.backward()
    assert out["occ"].grad is not None and out["occ"].grad.abs().sum() > 0
