import numpy as np
import pytest
import torch
from torch.utils.data import DataLoader

from core.config import Config, Grid, ModelConfig
from core.data import FrameDataset, collate, prepare_frame
from core.errors import DataError
from core.sources.synthetic.tiny import tiny_sequence

CFG = Config(grid=Grid(size_px=128, extent_m=32.0), model=ModelConfig(width=0.125, input_size=128))


def test_prepare_frame_runs_the_real_pipeline():
    seq = tiny_sequence(1.0, seed=1)
    d = prepare_frame(seq, len(seq) - 1, CFG)
    assert d["features"].shape == (5, 128, 128) and d["features"].dtype == np.float16
    assert d["occ"].shape == (64, 64) and set(np.unique(d["occ"])) <= {0, 1, 2, 3}
    assert d["kept"].shape == (len(seq[len(seq) - 1].boxes),)
    assert (d["features"] >= 0).all() and (d["features"] <= 1).all()


def test_cache_is_written_once_and_reused(tmp_path):
    seq = tiny_sequence(1.0, seed=2)
    calls = []

    def counting(s, i, cfg):
        calls.append(i)
        return prepare_frame(s, i, cfg)

    ds = FrameDataset([seq], CFG, cache_dir=tmp_path, frame_stride=2, prepare=counting)
    assert len(ds) == (len(seq) + 1) // 2
    ds.prepare_all()
    assert len(calls) == len(ds) and len(list((tmp_path / "frames").glob("*.npz"))) == len(ds)
    first = ds[0]
    ds2 = FrameDataset([seq], CFG, cache_dir=tmp_path, frame_stride=2, prepare=counting)
    again = ds2[0]
    assert len(calls) == len(ds)  # read from the cache, not prepared again
    assert torch.equal(first["features"], again["features"])
    assert np.array_equal(first["targets"].cls, again["targets"].cls)
    # another config section that the preparation reads -> another cache entry
    other = FrameDataset([seq], CFG.replace(accum=CFG.accum.__class__(window_s=0.25)), cache_dir=tmp_path,
                         frame_stride=2, prepare=counting)
    other[0]
    assert len(calls) == len(ds) + 1
    # a damaged cache file is prepared again instead of failing
    path = ds.cache_path(1)
    path.write_bytes(b"garbage")
    ds[1]
    assert len(calls) == len(ds) + 2


def test_dataloader_with_worker_processes(tmp_path):
    seq = tiny_sequence(1.0, seed=3)
    ds = FrameDataset([seq], CFG, cache_dir=tmp_path, frame_stride=3)
    loader = DataLoader(ds, batch_size=2, num_workers=2, collate_fn=collate)
    batches = list(loader)
    b = batches[0]
    assert b["features"].shape == (2, 5, 128, 128)
    assert b["targets"]["cls"].shape == (2, 32, 32) and b["targets"]["occ"].shape == (2, 64, 64)
    assert len(b["boxes"]) == 2
    assert sum(x["features"].shape[0] for x in batches) == len(ds)


def test_no_sources_is_refused():
    with pytest.raises(DataError, match="no training sources"):
        FrameDataset([], CFG)


def test_mirror_is_an_involution_and_matches_mirrored_labels():
    from core.data import mirror_y
    from core.labels.targets import make_targets
    from core.types import Boxes

    seq = tiny_sequence(1.0, seed=4)
    d = prepare_frame(seq, len(seq) - 1, CFG)
    twice = mirror_y(mirror_y(d, CFG.norm), CFG.norm)
    for k in d:
        np.testing.assert_allclose(np.asarray(twice[k], np.float64), np.asarray(d[k], np.float64), atol=2e-3)
    m = mirror_y(d, CFG.norm)
    assert np.array_equal(m["occ"], d["occ"][::-1])
    b = Boxes(center=d["boxes_center"], size=d["boxes_size"], yaw=d["boxes_yaw"], label=d["boxes_label"])
    bm = Boxes(center=m["boxes_center"], size=m["boxes_size"], yaw=m["boxes_yaw"], label=m["boxes_label"])
    t, tm = make_targets(b, CFG.grid), make_targets(bm, CFG.grid)
    assert np.array_equal(tm.cls, t.cls[::-1])


def test_random_crops_are_aligned_windows_of_the_full_targets(tmp_path):
    seq = tiny_sequence(1.0, seed=5)
    full = FrameDataset([seq], CFG, cache_dir=tmp_path)
    crop = FrameDataset([seq], CFG, cache_dir=tmp_path, crop=64)
    i = len(full) - 1
    a = full[i]
    torch.manual_seed(0)
    for _ in range(3):
        b = crop[i]
        assert b["features"].shape == (5, 64, 64)
        assert b["targets"].cls.shape == (16, 16) and b["targets"].occ.shape == (32, 32)
        # find the window: features must equal a 16-aligned window of the full frame
        hits = [(r, c) for r in range(0, 65, 16) for c in range(0, 65, 16)
                if torch.equal(a["features"][:, r:r + 64, c:c + 64], b["features"])
                and np.array_equal(a["targets"].cls[r // 4:r // 4 + 16, c // 4:c // 4 + 16], b["targets"].cls)
                and np.array_equal(a["targets"].occ[r // 2:r // 2 + 32, c // 2:c // 2 + 32], b["targets"].occ)]
        assert hits
    with pytest.raises(DataError, match="multiple of 16"):
        FrameDataset([seq], CFG, crop=40)


def test_synthetic_frames_are_keyed_by_the_world_code():
    from core.data import _code_version

    v = _code_version({"kind": "synthetic", "scenario": "urban", "seed": 1})
    assert len(v) == 12 and v == _code_version({"kind": "synthetic", "scenario": "highway", "seed": 2})
    assert _code_version({"kind": "nuscenes", "dataroot": "/x"}) == ""
