"""A radar-only, static vendor recording (ARS430-like bag: no tf, no odometry, no LiDAR, no labels, an empty
frame_id) imported as a new user would and opened in the browser with the bundled model: the page shows
the radar points, no error, the reader's notices; the radar layer colours by the driver's SNR."""

from __future__ import annotations

import time

import pytest
from conftest import ARTIFACTS, canvas_png, pixels_differ, set_slider, wait_marker

from core.sources.ros.vendor_samples import write_vendor_bag
from radarviz.cli import main

pytestmark = [pytest.mark.browser, pytest.mark.slow]


@pytest.fixture(scope="module")
def radar_only_app(tmp_path_factory):
    from radarviz.app import App
    from radarviz.session import Session

    tmp = tmp_path_factory.mktemp("radar_only_browser")
    write_vendor_bag(tmp / "ars430.bag", "ars430", "ros1", duration_s=6.0)
    assert main(["import", "rosbag", str(tmp / "ars430.bag"), "--out", str(tmp / "s")]) == 0
    a = App(Session.load(tmp / "s"), port=0, keep_state=False).start()
    a.wait_drawn(lambda r: True, timeout=180)
    yield a
    a.stop()


def test_radar_only_session_in_the_browser(chromium, radar_only_app):
    app = radar_only_app
    assert app.problem is None
    pg = chromium.new_page(viewport={"width": 1400, "height": 900})
    pg.set_default_timeout(120_000)
    try:
        pg.goto(app.url)
        wait_marker(pg, app.frame)
        assert pg.get_by_text("taken as static", exact=False).count() >= 1  # the reader's notice, told once
        set_slider(pg, "Frame", 30)
        wait_marker(pg, 30)
        r = app.wait_drawn(lambda r: r.index == 30 and r.net is not None, timeout=180)
        assert len(r.radar) > 50 and app.layer("radar").drawn_count == len(r.radar)
        time.sleep(1.5)
        doppler = canvas_png(pg)
        app.layer("radar").gui_color.value = "SNR"  # the driver's own field, as a colour mode
        app.wait_drawn(lambda r: True, timeout=60)
        time.sleep(1.5)
        snr = canvas_png(pg)
        ARTIFACTS.mkdir(exist_ok=True)
        pg.screenshot(path=str(ARTIFACTS / "radar_only_session.png"), timeout=60000)
        (ARTIFACTS / "radar_only_snr.png").write_bytes(snr)
        assert pixels_differ(doppler, snr) > 0.0005  # the points are drawn, and recoloured
        assert pg.get_by_text("Traceback", exact=False).count() == 0
    finally:
        pg.close()
