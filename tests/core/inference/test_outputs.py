"""The NumPy reduction the app runs gives what core.model.decode and torch's softmax give."""

import numpy as np
import pytest
import torch

from core.config import Grid
from core.errors import DataError
from core.inference.outputs import candidates, reduce, softmax
from core.model import decode


def _logits(seed: int, h: int = 50):
    rng = np.random.default_rng(seed)
    return {"cls": rng.normal(0, 2, (1, 4, h, h)).astype(np.float32),
            "reg": rng.normal(0, 1, (1, 6, h, h)).astype(np.float32),
            "occ": rng.normal(0, 2, (1, 2, 2 * h, 2 * h)).astype(np.float32)}


def _sorted(b):
    key = np.lexsort((b.center[:, 1], b.center[:, 0], b.label))
    return b.select(key)


@pytest.mark.parametrize("thresholds,max_boxes", [((0.3, 0.5, 0.6), 2000), ((0.05, 0.05, 0.05), 300)])
def test_candidates_equal_core_decode(thresholds, max_boxes):
    out = _logits(0)
    grid = Grid(size_px=200, extent_m=25.0)
    ref = decode({k: torch.from_numpy(v) for k, v in out.items()}, grid, thresholds, max_boxes=max_boxes)[0]
    prob = softmax(out["cls"][0])[1:]
    got = candidates(prob, out["reg"][0], grid, thresholds, max_boxes)
    assert len(got) == len(ref) > 0
    a, b = _sorted(got), _sorted(ref)
    for f in ("center", "size", "yaw", "score"):
        assert np.allclose(getattr(a, f), getattr(b, f), atol=1e-5), f
    assert np.array_equal(a.label, b.label)


def test_reduce_gives_heat_and_p_occ():
    out = _logits(1)
    r = reduce(out, Grid(size_px=200, extent_m=25.0), 0.05, 4000)
    p = torch.softmax(torch.from_numpy(out["cls"][0]), 0)[1:]
    heat, cls = p.max(0)
    assert np.allclose(r.heat, heat.numpy(), atol=1e-6) and np.array_equal(r.heat_cls, cls.numpy().astype(np.uint8))
    p_occ = torch.softmax(torch.from_numpy(out["occ"][0]), 0)[1].numpy()
    assert r.p_occ.dtype == np.float32 and np.allclose(r.p_occ, p_occ, atol=1e-6)
    assert len(r.candidates) and r.candidates.score.min() >= 0.05
    with pytest.raises(DataError, match="2 score thresholds for 3 classes"):
        candidates(r.prob, out["reg"][0], Grid(size_px=200, extent_m=25.0), (0.1, 0.2))
