"""A click on a radar detection in a real browser shows what it is (RCS, doppler, sensor, age), and the
points keep their size on the screen when the camera zooms (in-process app on the small fake world)."""

from __future__ import annotations

import time

import numpy as np
import pytest
from conftest import wait_marker  # noqa: E402

from tests.radarviz import fakes  # noqa: E402

pytestmark = [pytest.mark.browser, pytest.mark.slow]


@pytest.fixture(scope="module")
def served():
    from radarviz.app import App

    a = App(None, port=0, sequence=fakes.make_fake_sequence(n_frames=3))
    a.start()
    a.wait_drawn(lambda r: len(r.radar) > 0, timeout=120)
    yield a
    a.stop()


def _look_at(a, x: float, y: float, height: float) -> None:
    for c in a.server.get_clients().values():
        with c.atomic():
            c.camera.up_direction = (0.0, 0.0, 1.0)
            c.camera.position = (x - 0.01 * height, y, height)
            c.camera.look_at = (x, y, 0.0)


def _wait(cond, timeout_s: float, what: str) -> None:
    t_end = time.time() + timeout_s
    while not cond():
        assert time.time() < t_end, what
        time.sleep(0.1)


def test_a_click_on_a_detection_tells_what_it_is_and_points_follow_the_zoom(chromium, served):
    a = served
    pg = chromium.new_page(viewport={"width": 1400, "height": 900})
    pg.set_default_timeout(120_000)
    try:
        pg.goto(a.url)
        wait_marker(pg, a.frame)
        layer = a.layer("radar")
        r = a.last_result
        k = int(np.argmax(np.hypot(*r.radar.xyz[:, :2].T) < 30))  # a detection near the ego
        x, y = (float(v) for v in r.radar.xyz[k, :2])
        _look_at(a, x, y, 40.0)
        _wait(lambda: layer._camera is not None and abs(layer._camera[1] - 40.0) < 1.0, 30, "camera not reported")
        near = layer.world_size
        _look_at(a, x, y, 120.0)
        _wait(lambda: abs(layer.world_size - 3 * near) < 0.05 * near, 30, "point size did not follow the zoom")
        _look_at(a, x, y, 40.0)
        _wait(lambda: abs(layer.world_size - near) < 0.05 * near, 30, "point size did not come back")
        time.sleep(1.0)  # the browser has drawn the new view
        canvas = pg.locator("canvas").first.bounding_box()
        pg.mouse.click(canvas["x"] + canvas["width"] / 2, canvas["y"] + canvas["height"] / 2)
        _wait(lambda: layer.picked is not None, 30, "the click picked no detection")
        i = layer.picked
        assert np.hypot(*(r.radar.xyz[i, :2] - (x, y))) < 1.0
        pg.get_by_text("Radar detection", exact=False).first.wait_for(timeout=30_000)  # the notification
        assert "dBsm" in layer.md_detection.content and "m/s" in layer.md_detection.content
    finally:
        pg.close()
