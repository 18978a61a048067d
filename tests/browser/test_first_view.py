"""Issue 2's first browser view: the page loads, moving the frame slider changes the picture."""

import time

import pytest
from conftest import ARTIFACTS, canvas_png, pixels_differ, set_slider, wait_marker

pytestmark = pytest.mark.browser


def test_page_loads_with_a_topdown_view(page, app):
    wait_marker(page, 0)
    assert page.locator("canvas").count() >= 1
    from radarviz.panels.views import DEFAULT_RANGE_M, topdown_camera

    # top-down start camera over the ego at the near field (±50 m on the shorter side of the canvas)
    assert DEFAULT_RANGE_M == 50
    assert app.server.initial_camera.position[2] == pytest.approx(topdown_camera(50)[0][2])
    assert 50 < app.server.initial_camera.position[2] < 80
    names = {l.name for l in app.layers}
    assert {"radar", "lidar", "labels", "ego", "rings"} <= names


def test_frame_slider_changes_the_picture(page, app):
    time.sleep(1.0)  # let the first frame render
    before = canvas_png(page)
    set_slider(page, "Frame", 5)
    wait_marker(page, 5)
    assert app.wait_drawn(lambda r: r.index == 5).index == 5
    time.sleep(1.0)
    after = canvas_png(page)
    ARTIFACTS.mkdir(exist_ok=True)
    (ARTIFACTS / "first_view_frame0.png").write_bytes(before)
    (ARTIFACTS / "first_view_frame5.png").write_bytes(after)
    assert pixels_differ(before, after) > 0.001


def test_step_and_play_buttons(page, app):
    page.get_by_role("button", name="Step ▶").click()
    r = app.wait_drawn(lambda r: r.index == 6)
    wait_marker(page, r.index)
    page.get_by_role("button", name="Play").click()
    app.wait_drawn(lambda r: r.index >= 9, timeout=60)
    page.get_by_role("button", name="Pause").click()
    deadline = time.monotonic() + 10
    while app.playing and time.monotonic() < deadline:
        time.sleep(0.05)
    assert not app.playing
