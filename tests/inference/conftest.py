"""A small NVRadarNet with spread heads and batch-norm statistics of real inputs, and real frames."""

import numpy as np
import pytest
import torch

import core.evaluate as ev
from core.config import Config, Grid, ModelConfig
from core.model import NVRadarNet
from core.sources.synthetic.tiny import tiny_sequence

CFG = Config(grid=Grid(size_px=64, extent_m=32.0), model=ModelConfig(width=0.25, input_size=64))


@pytest.fixture(scope="session")
def frames() -> list[np.ndarray]:
    """Real rasterised inputs (1,5,64,64) of a tiny drive."""
    seq = tiny_sequence(1.5, seed=7, radar_points=120)
    return [f.x[None] for f in ev.prepared_frames(seq, CFG, range(len(seq)))]


@pytest.fixture(scope="session")
def model() -> NVRadarNet:
    torch.manual_seed(0)
    m = NVRadarNet(CFG.model)
    for head in (m.cls_head, m.reg_head):  # give the heads some spread (fresh ones are near constant)
        torch.nn.init.normal_(head.weight, std=0.05)
    for bn in (mod for mod in m.modules() if isinstance(mod, torch.nn.BatchNorm2d)):
        torch.nn.init.uniform_(bn.weight, 0.5, 1.5)  # affine parts that are not the identity
        torch.nn.init.uniform_(bn.bias, -0.2, 0.2)
    m.train()  # batch-norm statistics of real inputs, as a trained model has
    with torch.no_grad():
        xs = [f.x for f in ev.prepared_frames(tiny_sequence(1.0, seed=8, radar_points=120), CFG, range(8))]
        m(torch.from_numpy(np.stack(xs)))
    return m.eval()


def reference(model, x: np.ndarray) -> dict[str, np.ndarray]:
    with torch.no_grad():
        return {k: v.numpy() for k, v in model(torch.from_numpy(x)).items()}
