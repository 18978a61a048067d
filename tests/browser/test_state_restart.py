"""The saved view survives a restart, in a real browser: change the frame, two thresholds, a layer and
the camera; kill the server (kill -9, as a crash would); start it again on the same session and open
the page: the same frame, thresholds, layer and camera (the state.toml the app keeps)."""

from __future__ import annotations

import time

import pytest
from browser_util import Server, make_session, open_tab

from radarviz.bench.browser import slider_box
from radarviz.panels.views import VIEWS
from radarviz.session import state as ss

pytestmark = [pytest.mark.browser]


def _wait_state(folder, pred, timeout_s: float = 60.0) -> dict:
    t_end, st = time.time() + timeout_s, {}
    while time.time() < t_end:
        try:
            st = ss.load_state(folder)
        except Exception:  # noqa: BLE001 - being replaced this instant
            st = {}
        if st and pred(st):
            return st
        time.sleep(0.2)
    raise AssertionError(f"state.toml never matched: {st}")


def _set(pg, label: str, value) -> None:
    box = slider_box(pg, label)
    box.fill(str(value))
    box.press("Enter")


def _page(chromium, srv):
    pg = chromium.new_page(viewport={"width": 1400, "height": 900})
    pg.set_default_timeout(180_000)  # software WebGL on a loaded 2-core machine
    pg.goto(srv.url)
    slider_box(pg, "Frame").wait_for()
    return pg


def test_frame_thresholds_layers_and_camera_survive_a_restart(chromium, tmp_path):
    session = make_session(tmp_path / "sessions" / "s")
    chase_pos, chase_look = VIEWS["Chase"]
    srv = Server(session)
    try:
        pg = _page(chromium, srv)
        _set(pg, "Frame", 7)
        open_tab(pg, "Thresholds")
        _set(pg, "p_occ (RDM)", 0.3)
        _set(pg, "RCS cutoff (dBsm)", -25)
        open_tab(pg, "Layers")
        pg.get_by_text("LiDAR points", exact=True).last.click()  # its folder
        pg.get_by_label("Show LiDAR points").click()
        pg.get_by_role("button", name="Chase", exact=True).click()

        def changed(st):
            cam = st.get("camera") or {}
            return (st.get("frame") == 7 and st["thresholds"]["model.p_occ"] == pytest.approx(0.3)
                    and st["thresholds"]["accum.rcs_min_dbsm"] == -25 and st["layers"]["lidar"]["visible"]
                    and cam.get("position") == pytest.approx(list(chase_pos), abs=1e-3))
        before = _wait_state(session, changed)
        pg.close()
    finally:
        srv.kill()
    assert not list(session.glob("state.toml.bad-*"))

    srv = Server(session)  # a new process on the same session
    try:
        pg = _page(chromium, srv)
        assert float(slider_box(pg, "Frame").input_value()) == 7
        open_tab(pg, "Thresholds")
        assert float(slider_box(pg, "p_occ (RDM)").input_value()) == pytest.approx(0.3)
        assert float(slider_box(pg, "RCS cutoff (dBsm)").input_value()) == -25
        open_tab(pg, "Layers")
        pg.get_by_text("LiDAR points", exact=True).last.click()
        assert pg.get_by_label("Show LiDAR points").is_checked()
        time.sleep(3.0)  # the page reports its camera; were it the default view, the app would save that
        after = ss.load_state(session)
        assert after["camera"]["position"] == pytest.approx(before["camera"]["position"], abs=1e-3)
        assert after["camera"]["look_at"] == pytest.approx(list(chase_look), abs=1e-3)
        assert {k: after[k] for k in ("frame", "thresholds", "layers")} == \
            {k: before[k] for k in ("frame", "thresholds", "layers")}
        assert not list(session.glob("state.toml.bad-*"))
        pg.close()
    finally:
        srv.kill()
