"""The sweep and evidence panels on the app with a small fake world: the RCS marker follows the cutoff,
a sweep runs in the background with progress, "Apply best" moves the thresholds slider and the
frame is redrawn at the new value; a cached base pass is reused; cancel stops a sweep."""

import threading
import time

import pytest
from fakes import FakeRunner, fake_forward_factory, started_app

from radarviz.panels.evidence import EvidencePanel
from radarviz.panels.sweep import SweepPanel


@pytest.fixture(scope="module")
def app():
    a = started_app(FakeRunner, "fake.pt", n_frames=4)
    yield a
    a.stop()


def _panel(app, cls):
    return next(p for p in app.panels if isinstance(p, cls))


def test_rcs_marker_follows_the_cutoff(app):
    ev = _panel(app, EvidencePanel)
    before = None
    for cut in (-40.0, -20.0):
        app.update_config("accum", rcs_min_dbsm=cut)
        app.wait_drawn(lambda r, cut=cut: r.params.config.accum.rcs_min_dbsm == cut, timeout=60)
        assert ev.markers["rcs"] == cut
        assert ev.gui_rcs.figure.layout.shapes[0].x0 == cut
        removed = ev.evidence["rcs"]["removed"]
        assert before is None or removed > before  # the fake world has detections between -40 and -20
        before = removed
    assert "removes" in ev.gui_rcs_text.content and "inside labels" in ev.gui_rcs_text.content
    assert ev.evidence["count"]["within"] > 0 and "p_occ" in ev.markers


def test_sweep_apply_best_moves_the_slider(app):
    panel = _panel(app, SweepPanel)
    calls = []
    panel._forward_factory = fake_forward_factory(calls)
    name = "model.score_thresholds.vehicle"
    t = panel.start(name, "0.2,0.6,0.9")
    t.join(timeout=300)
    assert not t.is_alive() and panel.record is not None, panel.gui_status.content
    n_frames = len(calls)
    assert n_frames == sum(1 for i in range(len(app.sequence)) if app.sequence[i].boxes is not None)
    best = panel.record["best"]["value"]
    assert best in (0.2, 0.6, 0.9) and not panel.gui_apply.disabled and panel.gui_plot.visible
    panel.apply_best()
    assert app.thresholds_panel.slider(name).value == pytest.approx(best)  # the slider followed (THRESHOLDS_CHANGED)
    r = app.wait_drawn(lambda r: r.params.config.model.score_thresholds[0] == pytest.approx(best), timeout=60)
    assert r.preds is not None
    # another class at the same config: the cached base pass, no network
    t = panel.start("model.score_thresholds.cyclist", "0.3,0.5")
    t.join(timeout=300)
    assert panel.record["param"] == "model.score_thresholds.cyclist" and len(calls) == n_frames


def test_cancel_stops_a_sweep(app):
    panel = _panel(app, SweepPanel)
    gate = threading.Event()
    real = fake_forward_factory([])

    def slow_factory(params):
        fwd = real(params)

        def f(x):
            gate.wait(30)
            return fwd(x)
        return f
    panel._forward_factory = slow_factory
    t = panel.start("accum.window_s", "0.2,0.4")
    panel._cancel.set()
    gate.set()
    t.join(timeout=300)
    assert panel.gui_status.content == "sweep cancelled" and not panel.gui_run.disabled


def test_evidence_waits_while_no_page_shows_its_tab(app):
    ev = _panel(app, EvidencePanel)
    app.update_config("accum", rcs_min_dbsm=-40.0)
    app.wait_drawn(lambda r: r.params.config.accum.rcs_min_dbsm == -40.0, timeout=60)
    try:
        app.shown.record_tabs(99, frozenset({"Layers"}))  # a page on the Layers tab
        n = app.draw_count
        app.update_config("accum", rcs_min_dbsm=-25.0)
        app.wait_drawn(lambda r: r.params.config.accum.rcs_min_dbsm == -25.0 and app.draw_count > n, timeout=60)
        assert ev.markers["rcs"] == -40.0  # its tab is hidden: not redrawn
        app.shown.record_tabs(99, frozenset({"Thresholds"}))  # the page opens Thresholds: it catches up
        deadline = time.monotonic() + 60
        while ev.markers["rcs"] != -25.0 and time.monotonic() < deadline:
            time.sleep(0.05)
        assert ev.markers["rcs"] == -25.0
    finally:
        app.shown.forget(99)
