import numpy as np
import pytest
import torch

from core.config import Grid, ModelConfig
from core.errors import DataError
from core.labels.targets import make_targets
from core.model.decode import DEFAULT_HEIGHTS, decode
from core.types import Boxes

GRID = Grid(size_px=256, extent_m=32.0)  # head 64 px at 1 m


def encode_as_logits(t, pick="centre"):
    """Logits a perfect net would give: one firing pixel per object (its centre pixel), regression = targets."""
    h = t.cls.shape[0]
    cls = torch.zeros(1, 4, h, h)
    cls[0, 0] = 10.0
    head = GRID.scaled(4)
    for i in range(len(t.boxes)):
        r, c = (int(np.floor(v)) for v in head.xy_to_rc(t.boxes.center[i, 0], t.boxes.center[i, 1]))
        assert t.obj[r, c] == i
        cls[0, :, r, c] = -10.0
        cls[0, 1 + t.boxes.label[i], r, c] = 10.0
    return {"cls": cls, "reg": torch.from_numpy(t.reg)[None], "occ": torch.zeros(1, 2, 2 * h, 2 * h)}


@pytest.mark.parametrize("label", [0, 1, 2])
def test_encode_decode_round_trip_for_every_class(label):
    rng = np.random.default_rng(label)
    n = 5
    size = {0: (4.5, 1.9, 1.6), 1: (0.7, 0.7, 1.75), 2: (1.8, 0.7, 1.7)}[label]
    b = Boxes(center=np.c_[rng.uniform(-25, 25, (n, 2)), np.full(n, size[2] / 2)],
              size=np.tile(size, (n, 1)) * rng.uniform(0.8, 1.2, (n, 1)),
              yaw=rng.uniform(-np.pi, np.pi, n), label=np.full(n, label))
    t = make_targets(b, GRID)
    out = decode(encode_as_logits(t), GRID)
    assert len(out) == 1 and len(out[0]) == n
    d = out[0]
    order = [int(np.argmin(np.hypot(*(d.center[:, :2] - c[:2]).T))) for c in b.center]
    d = d.select(np.array(order))
    np.testing.assert_allclose(d.center[:, :2], b.center[:, :2], atol=1e-4)
    np.testing.assert_allclose(d.size[:, :2], b.size[:, :2], rtol=1e-4)
    np.testing.assert_allclose(np.cos(d.yaw - b.yaw), 1.0, atol=1e-6)
    assert (d.label == label).all()
    np.testing.assert_allclose(d.size[:, 2], DEFAULT_HEIGHTS[label])
    assert (d.score > 0.99).all()


def test_thresholds_are_per_class_and_no_nms():
    h = 64
    cls = torch.zeros(1, 4, h, h)
    cls[0, 0] = 5.0
    cls[0, 1, 10, 10:13] = 8.0  # three adjacent vehicle pixels: three boxes (no NMS)
    cls[0, 2, 30, 30] = 5.0  # pedestrian p ~ 0.5
    out = {"cls": cls, "reg": torch.zeros(1, 6, h, h), "occ": torch.zeros(1, 2, 2 * h, 2 * h)}
    assert len(decode(out, GRID)[0]) == 3  # default thresholds 0.5: the 0.49 pedestrian is out
    low = decode(out, GRID, thresholds=(0.5, 0.3, 0.5))[0]
    assert sorted(low.label.tolist()) == [0, 0, 0, 1]
    assert len(decode(out, GRID, ModelConfig(score_thresholds=(0.999, 0.999, 0.999)))[0]) == 0
    with pytest.raises(DataError, match="thresholds"):
        decode(out, GRID, thresholds=(0.5, 0.5))


def test_batch_gives_one_list_entry_per_item_and_head_grid_accepted():
    out = {"cls": torch.zeros(3, 4, 64, 64), "reg": torch.zeros(3, 6, 64, 64)}
    out["cls"][:, 0] = 5.0
    out["cls"][1, 3, 5, 5] = 10.0
    res = decode(out, GRID.scaled(4))
    assert [len(r) for r in res] == [0, 1, 0]
    assert res[1].label[0] == 2
