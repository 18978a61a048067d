"""Every threshold of core.tunables moved in a real App through its Thresholds panel: the frame's
detection and free-space metrics equal ``radarviz eval`` on that frame at the same values (the same
weights saved with that config), and the sweep's "current value" reads the same fields."""

from __future__ import annotations

import json
import math

import pytest
import torch
from fakes import serve_fake_source

from core.config import Config, Grid, ModelConfig
from core.model import NVRadarNet, save_checkpoint
from core.sweep import PARAMS
from core.sweep import value_of as sweep_value_of
from core.tunables import TUNABLES, value_of, with_values
from radarviz.cli import main as cli
from radarviz.session import create as session_create

GRID = {"size_px": 64, "extent_m": 32.0}
BASE = Config(grid=Grid(**GRID), model=ModelConfig(width=0.125, input_size=64))
# every tunable off its default (and on its slider's step)
MOVED = {"accum.rcs_min_dbsm": -30.0, "accum.window_s": 0.3, "labels.min_radar_points": 2,
         "labels.filter_range_m": 40.0, "model.p_occ": 0.6, "model.free_split.free": 0.25,
         "model.free_split.occupied": 0.75, "model.score_thresholds.vehicle": 0.2,
         "model.score_thresholds.pedestrian": 0.3, "model.score_thresholds.cyclist": 0.15}


def _close(a, b, where="") -> None:
    if isinstance(a, dict):
        bs = {str(k): v for k, v in b.items()}
        assert {str(k) for k in a} == set(bs), where
        for k, v in a.items():
            _close(v, bs[str(k)], f"{where}.{k}")
    elif isinstance(a, (list, tuple)):
        assert len(a) == len(b), where
        for i, (x, y) in enumerate(zip(a, b)):
            _close(x, y, f"{where}[{i}]")
    elif isinstance(a, float) and math.isnan(a):
        assert b is None or (isinstance(b, float) and math.isnan(b)), where
    elif isinstance(a, float):
        assert b == pytest.approx(a, abs=1e-6), where
    else:
        assert a == b, where


def test_every_threshold_moved_in_the_app_equals_radarviz_eval(tmp_path, monkeypatch):
    assert set(MOVED) == set(TUNABLES)  # a new tunable must be moved here too
    moved = with_values(BASE, MOVED)
    for name in TUNABLES:
        assert value_of(moved, name) != value_of(BASE, name), name
    torch.manual_seed(0)
    net = NVRadarNet(BASE.model)
    with torch.no_grad():  # fire on many pixels so that the class thresholds matter
        net.cls_head.weight.mul_(30.0)
    ckpt = tmp_path / "moved.pt"
    save_checkpoint(ckpt, net, moved)  # eval reads its thresholds from the checkpoint's config
    seq = serve_fake_source(monkeypatch)
    out = tmp_path / "rep"
    assert cli(["eval", "--checkpoint", str(ckpt), "--data", "fake:a", "--frames", "1", "--out", str(out)]) == 0
    run = json.loads((out / "report.json").read_text())["runs"][0]
    frame = next(i for i in range(len(seq)) if seq[i].boxes is not None)

    from radarviz.app import App
    from radarviz.session import Session

    d = session_create.new_session(tmp_path / "s", config={"grid": GRID, "model": {"input_size": 64, "width": 0.125}})
    a = App(Session.load(d), port=0, sequence=seq, restart=lambda folder: None, keep_state=False)
    try:
        a.start()
        a.set_frame(frame)
        a.model_panel.offer("moved", str(ckpt))
        a.model_panel.use("moved")
        a.wait_drawn(lambda r: r.net is not None and r.params.checkpoint == str(ckpt), timeout=120)
        assert a.params.config == BASE.replace(train=a.params.config.train)  # the session's config, not moved yet
        for name, v in MOVED.items():  # through the panel's sliders, as a user moves them
            a.thresholds_panel.slider(name).value = v
        r = a.wait_drawn(lambda r: r.params.config.model == moved.model and r.params.config.accum == moved.accum
                         and r.params.config.labels == moved.labels and r.net is not None and r.index == frame,
                         timeout=120)
        for name in TUNABLES:
            assert value_of(r.params.config, name) == value_of(moved, name), name
        for name in PARAMS:  # the sweep's "current value" is the same field the app draws with
            assert sweep_value_of(r.params.config, name) == value_of(moved, name), name
        assert r.net.setting == "torch fp32" and run["precision"] == "fp32" and run["backend"] == "torch"
        det = run["detection"]
        for k in ("ap", "ap_by_threshold", "fscore", "counts", "n_labels", "n_frames", "map"):
            _close(r.metrics[k], det[k], k)
        fs = run["freespace"]
        for k in ("accuracy", "iou", "rdm_mae", "rdm_iou", "occnet"):
            _close(r.fs_metrics[k], fs[k], k)
        # the RDMs the app draws (prediction at model.p_occ, the target's) are the ones eval scored
        import numpy as np

        drawn = float(np.mean(np.abs(r.rdm_pred.astype(np.float64) - r.rdm_target)))
        assert drawn == pytest.approx(fs["rdm_mae"], abs=1e-4)
    finally:
        a.stop()
