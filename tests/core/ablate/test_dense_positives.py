"""The dense-positives switch (train.positives = "dense", model.peak_kernel): Gaussian splat targets,
focal loss and peak extraction; the defaults keep the paper's single positive and every-pixel decode."""

import numpy as np
import pytest
import torch

from core.config import Grid, ModelConfig, TrainConfig
from core.errors import DataError
from core.labels.targets import make_targets
from core.model.decode import decode
from core.model.loss import NVRadarNetLoss, collate_targets, gaussian_splat
from core.types import Boxes

GRID = Grid(size_px=128, extent_m=32.0)  # head 32 px at 2 m


def _targets():
    b = Boxes(center=np.array([[5.0, 3.0, 0.8], [-12.0, -6.0, 0.8]]), size=np.array([[9.0, 5.0, 1.6], [7.0, 4.5, 1.6]]),
              yaw=np.array([0.2, 1.2]), label=np.array([0, 2]))
    return collate_targets([make_targets(b, GRID)])


def test_the_splat_peaks_at_one_pixel_per_object_on_its_class_channel_and_falls_off():
    t = _targets()
    heat, peaks = gaussian_splat(t["cls"], t["obj"], t["reg"].float(), 3)
    assert heat.shape == (1, 3, 32, 32) and peaks.numel() == 2
    assert int((heat == 1.0).sum()) == 2  # exactly the two peaks
    fg = t["obj"][0] >= 0
    assert torch.all(heat[0].sum(0)[~fg] == 0)  # nothing outside the footprints
    assert float(heat[0, 1].max()) == 0.0  # no pedestrian
    veh = heat[0, 0][t["obj"][0] == 0]
    assert 0.0 < float(veh.min()) < 0.5 < float(veh.max()) == 1.0


def test_dense_loss_trains_the_splat_and_the_default_stays_the_single_positive():
    t = _targets()
    g = torch.Generator().manual_seed(0)
    out = {"cls": torch.randn(1, 4, 32, 32, generator=g, requires_grad=True),
           "reg": torch.randn(1, 6, 32, 32, generator=g, requires_grad=True),
           "occ": torch.randn(1, 2, 64, 64, generator=g)}
    dense = NVRadarNetLoss(TrainConfig(positives="dense"))
    total, info = dense(out, t)
    assert torch.isfinite(total) and info["n_pos"] == 2
    total.backward()
    grad = out["reg"].grad.abs().sum(1)[0]
    fg = t["obj"][0] >= 0
    # the regression is trained on every foreground pixel (weighted by the splat), not only one per object
    assert int((grad[fg] > 0).sum()) > 2 and float(grad[~fg].abs().sum()) == 0.0
    single = NVRadarNetLoss(TrainConfig())
    assert single.positives == "single"
    _, info_s = single({k: v.detach() for k, v in out.items()}, t)
    assert float(info_s["cls"]) != pytest.approx(float(info["cls"]))


def test_focal_loss_falls_when_the_peak_class_probability_rises():
    t = _targets()
    loss = NVRadarNetLoss(TrainConfig(positives="dense"))
    base = torch.zeros(1, 4, 32, 32)
    base[:, 0] = 4.0  # background everywhere
    better = base.clone()
    _, peaks = gaussian_splat(t["cls"], t["obj"], t["reg"].float(), 3)
    r, c = peaks // 32, peaks % 32
    better[0, 1, r[0], c[0]] = 8.0
    better[0, 3, r[1], c[1]] = 8.0
    reg = torch.zeros(1, 6, 32, 32)
    worse_cls, _, _, _ = loss.dense_terms(base, reg, t)
    good_cls, _, _, _ = loss.dense_terms(better, reg, t)
    assert float(good_cls) < 0.5 * float(worse_cls)


def test_peak_extraction_keeps_local_maxima_only():
    cls = torch.full((1, 4, 8, 8), -5.0)
    cls[0, 0] = 0.0
    cls[0, 1, 2:5, 2:5] = 3.0  # a 3x3 blob above threshold on the vehicle channel ...
    cls[0, 1, 3, 3] = 4.0  # ... peaking in its centre
    out = {"cls": cls, "reg": torch.zeros(1, 6, 8, 8)}
    grid = Grid(size_px=32, extent_m=8.0)
    assert len(decode(out, grid, (0.5, 0.5, 0.5))[0]) == 9  # default: every pixel is a box (paper)
    assert len(decode(out, grid, ModelConfig(input_size=32, peak_kernel=3))[0]) == 1
    assert len(decode(out, grid, (0.5, 0.5, 0.5), peak_kernel=3)[0]) == 1
    with pytest.raises(DataError, match="peak_kernel"):
        decode(out, grid, (0.5, 0.5, 0.5), peak_kernel=2)


def test_the_new_config_fields_are_validated():
    with pytest.raises(DataError, match="model.peak_kernel"):
        ModelConfig(peak_kernel=4)
    with pytest.raises(DataError, match="train.positives"):
        TrainConfig(positives="many")
