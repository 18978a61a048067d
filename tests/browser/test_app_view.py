"""The app in a real browser: thresholds, p_occ, layer toggles, scrubbing, the default screenshot."""

import re
import time

import numpy as np
import pytest
from conftest import ARTIFACTS, canvas_png, open_tab, pixels_differ, set_slider, slider_box, wait_marker

pytestmark = pytest.mark.browser


def facts_count(page, what: str) -> int:
    open_tab(page, "Facts")
    text = page.get_by_text(re.compile(f"{what}:")).first.inner_text()
    return int(re.search(rf"{what}:\s*(\d+)", text).group(1))


def test_rcs_cutoff_lowers_drawn_detections_and_the_count(page, app):
    wait_marker(page, app.frame)
    before_drawn = app.layer("radar").drawn_count
    open_tab(page, "Thresholds")
    set_slider(page, "RCS cutoff (dBsm)", -40)
    app.wait_drawn(lambda r: r.params.config.accum.rcs_min_dbsm == -40.0)
    n40 = facts_count(page, "Detections after cutoff")
    drawn40 = app.layer("radar").drawn_count
    open_tab(page, "Thresholds")
    set_slider(page, "RCS cutoff (dBsm)", -20)
    r = app.wait_drawn(lambda r: r.params.config.accum.rcs_min_dbsm == -20.0)
    open_tab(page, "Facts")
    page.wait_for_function(f"() => document.body.innerText.includes('Detections after cutoff: {len(r.radar)}')")
    n20 = facts_count(page, "Detections after cutoff")
    assert app.layer("radar").drawn_count == n20 == len(r.radar)
    assert n20 < n40 and drawn40 == n40
    assert before_drawn > 0
    open_tab(page, "Thresholds")
    set_slider(page, "RCS cutoff (dBsm)", -40)
    app.wait_drawn(lambda r: r.params.config.accum.rcs_min_dbsm == -40.0)


def test_p_occ_moves_the_rdm_line_without_rerunning_the_network(page, app):
    r0 = app.wait_drawn(lambda r: r.rdm_pred is not None)
    net_runs, rdm_runs = app.pipeline.counts["network"], app.pipeline.counts["rdm"]
    line0 = app.layer("rdm").segments["pred"].copy()
    mesh0 = np.array(app.layer("rdm").pred.vertices)
    open_tab(page, "Thresholds")
    set_slider(page, "p_occ (RDM)", 0.2)
    r1 = app.wait_drawn(lambda r: r.params.config.model.p_occ == pytest.approx(0.2))
    assert app.pipeline.counts["network"] == net_runs
    assert app.pipeline.counts["rdm"] > rdm_runs
    line1 = app.layer("rdm").segments["pred"].copy()
    assert not np.array_equal(r0.rdm_pred, r1.rdm_pred) and not np.array_equal(line0, line1)
    assert not np.array_equal(mesh0, np.array(app.layer("rdm").pred.vertices))  # the ribbon sent moved too
    set_slider(page, "p_occ (RDM)", 0.5)
    app.wait_drawn(lambda r: r.params.config.model.p_occ == pytest.approx(0.5))


def test_toggling_each_layer_hides_it(page, app):
    open_tab(page, "Layers")
    for layer in app.layers:
        # open its folder (in the tab: the legend above the tabs may show the same title)
        page.get_by_text(layer.title, exact=True).last.click()
        box = page.get_by_label(f"Show {layer.title}")
        was = layer.visible
        box.click()
        deadline = time.monotonic() + 10
        while layer.root.visible == was and time.monotonic() < deadline:
            time.sleep(0.02)
        assert layer.root.visible is (not was), layer.name
        box.click()  # back as it was
        deadline = time.monotonic() + 10
        while layer.root.visible != was and time.monotonic() < deadline:
            time.sleep(0.02)
        assert layer.root.visible is was


def test_hiding_radar_and_lidar_changes_the_picture(page, app):
    open_tab(page, "Layers")
    time.sleep(0.5)
    before = canvas_png(page)
    for name in ("radar", "lidar", "labels"):
        app.layer(name).gui_visible.value = False
    app.wait_drawn(lambda r: not app.layer("radar").root.visible)
    time.sleep(1.0)
    after = canvas_png(page)
    for name in ("radar", "lidar", "labels"):
        app.layer(name).gui_visible.value = True
    assert pixels_differ(before, after) > 0.001


def test_scrubbing_twenty_frames_leaves_no_stale_boxes(page, app):
    from radarviz.layers.draw import box_segments

    start = app.frame
    box = slider_box(page, "Frame")
    target = min(start + 20, len(app.pipeline) - 1)
    for k in range(start + 1, target + 1):  # one frame after the other, as fast as the page takes them
        box.fill(str(k))
        box.press("Enter")
    wait_marker(page, target)
    r = app.wait_drawn(lambda r: r.index == target, timeout=60)
    time.sleep(0.3)
    labels = app.layer("labels")
    expect, _ = box_segments(r.labels, np.zeros((len(r.labels), 3), np.uint8))
    drawn = labels.edges.segments
    np.testing.assert_allclose(drawn, expect.reshape(-1, 2, 3), atol=1e-4)
    # one visible mesh per colour drawn, 8 prism vertices per edge: nothing left from earlier frames
    visible = [h for h in labels.edges.handles if h.visible]
    assert len(visible) == len(np.unique(labels.edges.colors, axis=0))
    assert sum(len(h.vertices) for h in visible) == 8 * len(expect)
    assert labels.pool.n_visible == len(labels.text_rows(r))
    pred = app.layer("pred_boxes")
    assert pred.n_drawn == (0 if r.preds is None else len(r.preds))


def test_default_view_screenshot(chromium, app):
    import dataclasses

    real_model = app.session.checkpoint_path() is not None
    if not real_model:  # never show the test's fake network in the README
        app.set_params(dataclasses.replace(app.params, inference=False))
        app.wait_drawn(lambda r: not r.params.inference)
    app.set_frame(100)
    app.wait_drawn(lambda r: r.index == 100, timeout=120)
    pg = chromium.new_page(viewport={"width": 1400, "height": 900})
    pg.set_default_timeout(120_000)
    try:
        pg.goto(app.url)
        wait_marker(pg, app.frame)
        time.sleep(2.0)
        close = pg.locator(".mantine-Notification-closeButton")
        for _ in range(close.count()):
            close.nth(0).click()
        time.sleep(0.5)
        ARTIFACTS.mkdir(exist_ok=True)
        out = ARTIFACTS / "default_view.png"
        pg.screenshot(path=str(out))
        assert out.stat().st_size > 10_000  # `make screenshot` copies it to docs/ (tests never write tracked files)
    finally:
        pg.close()


def test_two_tabs_moving_sliders_at_once(chromium, page, app):
    """Two tabs: one scrubs frames, the other moves the RCS cutoff; no crash, every draw one frame."""
    seen = []
    app.on_draw(lambda r: seen.append((r.index, r.params.config.accum.rcs_min_dbsm, app.layer("radar").drawn_count,
                                       len(r.radar), app.layer("labels").n_drawn, len(r.labels))))
    other = chromium.new_page(viewport={"width": 1280, "height": 860})
    other.set_default_timeout(120_000)
    try:
        other.goto(app.url)
        wait_marker(other, app.frame)
        open_tab(other, "Thresholds")
        for v in (-30, -20, -35, -25):
            set_slider(page, "Frame", (app.frame + 1) % len(app.pipeline))
            set_slider(other, "RCS cutoff (dBsm)", v)
        r = app.wait_drawn(lambda r: r.params.config.accum.rcs_min_dbsm == -25.0, timeout=120)
        wait_marker(other, r.index)
        wait_marker(page, r.index)
    finally:
        other.close()
    assert seen
    for _index, _cut, n_drawn, n_radar, n_boxes, n_labels in seen:
        assert n_drawn == n_radar and n_boxes == n_labels
    app.update_config("accum", rcs_min_dbsm=-40.0)


def test_the_page_acknowledges_shown_frames_and_playback_waits_for_it(page, app):
    """radarviz/shown.py: the tab reports each frame it has rendered; the field it uses is hidden."""
    app.set_frame(3)
    wait_marker(page, 3)
    deadline = time.time() + 30
    while 3 not in app.shown.active().values() and time.time() < deadline:
        time.sleep(0.05)
    assert 3 in app.shown.active().values()
    assert not page.get_by_text("radarviz-shown", exact=True).first.is_visible()
    # a patient player: a loaded 2-core machine's software renderer may take longer than WAIT_S per
    # frame and go silent for longer than ACTIVE_S; here only the tab's acknowledgements pace playback
    wait_s, active_s = app.shown.wait_s, app.shown.active_s
    app.shown.wait_s, app.shown.active_s = 60.0, 120.0
    try:
        app.set_playing(True, 1000.0)  # as fast as it can
        deadline = time.time() + 120
        while time.time() < deadline and not (  # played restarts at set_playing(True)
                len(app.player.played) >= 4 and any(f in app.player.played for f in app.shown.active().values())):
            time.sleep(0.1)
        app.set_playing(False)
        played, shown = list(app.player.played), app.shown.active()
    finally:
        app.shown.wait_s, app.shown.active_s = wait_s, active_s
    assert len(played) >= 3 and shown
    from radarviz.shown import MAX_LAG, lag
    # the player never ran more than MAX_LAG + 1 frames ahead of this tab (one more is in flight)
    assert all(lag(played, f) <= MAX_LAG + 2 for f in shown.values())
