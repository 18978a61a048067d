"""Label a new 20-frame vehicle track from scratch in a real browser, counting the user's actions and
the journal lines they write (issue 25's number; target: at most 8 actions).

A parked vehicle in view on frames 0 and 19 with LiDAR hits is chosen on a small synthetic session and
its source label deleted (setup, not counted), so the track is drawn from nothing: tick "Add box on
click", click the ground beside the vehicle on frame 0, "Fit to points", go to frame 19, "Copy track
here", F (the key for "Fit to points"), "Interpolate track" (the placed and the copied boxes are the
two keyframes).
Every frame 0..19 must then hold one box of the new track on the vehicle (centre within 0.5 m, heading
within 5 degrees of the deleted label).
"""

from __future__ import annotations

import json
import time

import numpy as np
import pytest
from browser_util import make_session, open_tab
from conftest import set_slider, wait_marker

from core import geometry

pytestmark = [pytest.mark.browser, pytest.mark.slow]

LAST = 19  # frames 0..19: a 20-frame track


@pytest.fixture(scope="module")
def track_app(tmp_path_factory):
    from radarviz.app import App
    from radarviz.session import Session

    folder = make_session(tmp_path_factory.mktemp("track") / "s", duration_s=2.5)
    app = App(Session.load(folder), port=0, keep_state=False, restart=lambda _f: None)
    app.start()
    app.wait_drawn(lambda r: r.index == 0, timeout=180)
    yield app
    app.stop()


def pick_parked_vehicle(app) -> tuple[int, dict[int, tuple[np.ndarray, float, np.ndarray]]]:
    """A vehicle track fixed in the world, within 25 m on frames 0 and LAST, well hit by the LiDAR and
    8 m from any other label: (track, {frame: (rig centre, rig yaw, size)}) of its source labels."""
    seq = app.pipeline.seq
    for t in sorted(set(np.asarray(seq[0].boxes.track_id).tolist())):
        rows = {}
        for i in range(LAST + 1):
            b = seq[i].boxes
            j = np.flatnonzero(b.track_id == t)
            if len(j) != 1:
                break
            j = int(j[0])
            near = np.delete(np.hypot(*(b.center[:, :2] - b.center[j, :2]).T), j)
            if b.label[j] != 0 or b.num_lidar_pts[j] < 150 or np.hypot(*b.center[j, :2]) > 25 or near.min() < 7:
                break
            rows[i] = (b.center[j].astype(float), float(b.yaw[j]), b.size[j].astype(float))
        if len(rows) == LAST + 1:
            w = [geometry.apply(seq[i].world_from_rig, c[None])[0] for i, (c, _, _) in rows.items()]
            if np.ptp(np.asarray(w), axis=0).max() < 0.05:
                return t, rows
    raise AssertionError("no parked, well-hit vehicle in view on frames 0 and 19")


def project(cam, canvas, xyz) -> tuple[float, float]:
    """Rig-frame point -> page pixel through the tab's camera (pinhole, vertical fov)."""
    pos, look, up = (np.asarray(v, float) for v in (cam.position, cam.look_at, cam.up_direction))
    f = (look - pos) / np.linalg.norm(look - pos)
    right = np.cross(f, up) / np.linalg.norm(np.cross(f, up))
    true_up = np.cross(right, f)
    d = np.asarray(xyz, float) - pos
    t = np.tan(cam.fov / 2)
    nx = (d @ right) / ((d @ f) * t * canvas["width"] / canvas["height"])
    ny = (d @ true_up) / ((d @ f) * t)
    return canvas["x"] + (nx + 1) / 2 * canvas["width"], canvas["y"] + (1 - ny) / 2 * canvas["height"]


def wait_applied(pg, n: int, timeout_ms: float = 60000) -> None:
    """The status line says ``n`` edits are applied, the last one durable."""
    pg.wait_for_function(
        "n => [...document.querySelectorAll('p')].some(p => p.textContent.includes('durable') && "
        "p.textContent.includes(n + ' edits applied'))", arg=str(n), timeout=timeout_ms)


def journal(app) -> list[dict]:
    return [json.loads(x) for x in (app.session.dir / "labels.journal").read_text().splitlines()]


def test_label_a_new_twenty_frame_track_from_scratch(chromium, track_app):
    app = track_app
    track, truth = pick_parked_vehicle(app)
    app.store.flag("delete", 0, app.store.corrected(0).keys[
        int(np.flatnonzero(app.store.corrected(0).boxes.track_id == track)[0])], scope="track")  # setup
    setup_lines, applied0 = len(journal(app)), len(app.store.model.applied)
    pg = chromium.new_page(viewport={"width": 1400, "height": 900})
    pg.set_default_timeout(120_000)
    actions: list[str] = []
    try:
        pg.goto(app.url)
        wait_marker(pg, 0)
        open_tab(pg, "Labels")
        c0 = truth[0][0]
        for client in app.server.get_clients().values():  # look down at the vehicle (not a user action)
            client.camera.look_at = (float(c0[0]), float(c0[1]), 0.0)
            client.camera.position = (float(c0[0]) - 8.0, float(c0[1]) - 4.0, 22.0)
        time.sleep(1.5)
        canvas = max((c.bounding_box() for c in pg.locator("canvas").all() if c.bounding_box()),
                     key=lambda c: c["width"] * c["height"])
        cam = next(iter(app.server.get_clients().values())).camera

        pg.get_by_label("Add box on click").check()
        actions.append("tick 'Add box on click'")
        time.sleep(1.0)  # the server registers its ground-click handler
        x, y = project(cam, canvas, [c0[0] + 0.8, c0[1] + 0.5, 0.0])  # beside the centre: the fit has work
        pg.mouse.click(x, y)
        actions.append("click the ground by the vehicle (frame 0)")
        wait_applied(pg, applied0 + 1)
        pg.get_by_role("button", name="Fit to points").click()
        actions.append("Fit to points")
        wait_applied(pg, applied0 + 2)
        set_slider(pg, "Frame", LAST)
        actions.append(f"go to frame {LAST}")
        wait_marker(pg, LAST)
        pg.get_by_role("button", name="Copy track here").click()
        actions.append("Copy track here")
        wait_applied(pg, applied0 + 3)
        pg.evaluate("document.activeElement && document.activeElement.blur()")  # keys go to the page
        pg.keyboard.press("f")
        actions.append("F (Fit to points)")
        wait_applied(pg, applied0 + 4)
        pg.get_by_role("button", name="Interpolate track").click()
        actions.append("Interpolate track")
        wait_applied(pg, applied0 + 5)
    finally:
        pg.close()

    lines = journal(app)[setup_lines:]
    new_track = int(lines[0]["edit"]["track"])
    err_c, err_yaw = [], []
    for i in range(LAST + 1):
        cur = app.store.corrected(i)
        j = np.flatnonzero(cur.boxes.track_id == new_track)
        assert len(j) == 1, (i, j)
        c, yaw, size = truth[i]
        err_c.append(float(np.hypot(*(cur.boxes.center[j[0], :2] - c[:2]))))
        d = float(geometry.wrap_angle(cur.boxes.yaw[j[0]] - yaw))
        err_yaw.append(np.rad2deg(min(abs(d), np.pi - abs(d))))  # a box's heading, up to its direction
    print(f"\nlabelled a new {LAST + 1}-frame vehicle track: {len(actions)} user actions "
          f"({'; '.join(actions)}), {len(lines)} journal lines ({', '.join(e['edit']['op'] for e in lines)}); "
          f"worst centre error {max(err_c):.2f} m, worst heading error {max(err_yaw):.1f} deg")
    assert len(actions) <= 8
    assert [e["edit"]["op"] for e in lines] == ["add", "pose", "add", "pose", "interp"]
    assert max(err_c) < 0.5 and max(err_yaw) < 5.0
