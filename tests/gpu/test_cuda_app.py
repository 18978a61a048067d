"""The app on CUDA inference: the demo session drawn for 20 frames by the real App (every layer and
panel), the network on a CUDA session, each frame with predictions and no inference error."""

from __future__ import annotations

import dataclasses
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]


def test_the_app_draws_twenty_frames_with_cuda_inference():
    from radarviz.app import App
    from radarviz.session import Session

    app = App(Session.load(ROOT / "sessions" / "demo"), port=0, keep_state=False)
    try:
        p = dataclasses.replace(app.params, precision="torch bf16", inference=True)  # torch bf16 runs on CUDA here
        for i in range(20):
            r = app.draw(i, p)
            assert r.net_error is None, r.net_error
            assert r.net is not None and r.net.setting == "torch bf16" and r.preds is not None
            assert r.rdm_pred is not None and r.net.p_occ.shape == (400, 400)
        runner = app.pipeline.runner(p)
        assert runner.session.device == "cuda" and runner.session.graphed
        assert app.draw_count == 20
    finally:
        app.stop()
