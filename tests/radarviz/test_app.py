"""The app object: hooks for other panels, consistent draws under concurrent slider moves, bad input."""

import dataclasses
import random
import threading

import numpy as np
import pytest
from fakes import FakeRunner, started_app


@pytest.fixture(scope="module")
def app():
    a = started_app(FakeRunner, "fake.pt", n_frames=10, timeout_s=60)
    yield a
    a.stop()


def test_every_draw_shows_one_consistent_result(app):
    seen = []
    app.on_draw(lambda r: seen.append((r, app.layer("radar").drawn_count, app.layer("labels").n_drawn,
                                       app.timeline.gui_marker.content)))
    errors = []

    def tab(seed: int) -> None:  # one browser tab moving sliders
        rng = random.Random(seed)
        try:  # at least 40 moves, and on until draws landed between them (80 moves can end before one draw)
            for k in range(4000):
                if k >= 40 and len(seen) >= 2:
                    break
                if rng.random() < 0.5:
                    app.set_frame(rng.randrange(10))
                else:
                    app.update_config("accum", rcs_min_dbsm=float(rng.choice([-50, -40, -30, -20])))
        except Exception as e:  # noqa: BLE001 - the test reports it
            errors.append(e)

    threads = [threading.Thread(target=tab, args=(s,)) for s in (1, 2)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    final = (app.frame, app.params)
    r = app.wait_drawn(lambda r: (r.index, r.params) == final, timeout=60)
    assert not errors
    assert len(seen) >= 2
    for res, n_radar, n_labels, marker in seen:
        cut = res.params.config.accum.rcs_min_dbsm
        assert n_radar == len(res.radar) and np.all(res.radar.rcs >= cut)
        assert n_labels == len(res.labels)
        assert f"Frame {res.index} /" in marker
        assert res.frame.index == res.index
    assert app.layer("radar").drawn_count == len(r.radar)


def test_on_frame_change_and_add_panel_hooks(app):
    frames = []
    app.on_frame_change(lambda r: frames.append(r.index))

    class Extra:
        def __init__(self, a):
            self.md = a.server.gui.add_markdown("extra")
            self.updates = 0

        def update(self, r):
            self.updates += 1

    panel = app.add_panel(Extra, tab="Extra")
    target = 3 if app.frame != 3 else 4
    app.set_frame(target)
    app.wait_drawn(lambda r: r.index == target)
    assert frames and frames[-1] == target
    assert panel.updates >= 1


def test_mismatched_checkpoint_notifies_and_switches_inference_off(app):
    app.set_params(dataclasses.replace(app.params, checkpoint="mismatch.pt", inference=True))
    r = app.wait_drawn(lambda r: r.params.checkpoint == "mismatch.pt")
    assert r.net is None and "does not match" in r.net_error
    assert app.params.inference is False  # switched off
    app.update_config("accum", rcs_min_dbsm=-30.0)  # the rest keeps working
    r = app.wait_drawn(lambda r: r.params.config.accum.rcs_min_dbsm == -30.0)
    assert len(r.radar) > 0
    app.set_params(dataclasses.replace(app.params, checkpoint="fake.pt", inference=True))
    app.wait_drawn(lambda r: r.net is not None)


def test_layer_toggle_hides_its_root(app):
    layer = app.layer("lidar")
    layer.gui_visible.value = False
    import time

    deadline = time.monotonic() + 10
    while layer.root.visible and time.monotonic() < deadline:
        time.sleep(0.02)
    assert layer.root.visible is False
    layer.gui_visible.value = True
