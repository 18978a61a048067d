"""The readable view in a real browser at 1400x900: default layers and camera, the legend lists exactly
the layers shown, one row of tabs with a stable panel width and no empty tab, a click selects a box (a
miss says so), the box list gives class, distance, radar count and result, nearest first, filtered."""

from __future__ import annotations

import re
import shutil
import time

import numpy as np
import pytest
from conftest import ROOT, open_tab, wait_marker

pytestmark = [pytest.mark.browser, pytest.mark.slow]

DEFAULT_ON = {"radar", "labels", "pred_boxes", "rdm", "ego"}
FRAME = 100


@pytest.fixture(scope="module")
def full_app(tmp_path_factory):
    """The demo session (a copy: the app writes its journal and state there) with every tab."""
    from radarviz.app import App
    from radarviz.session import Session

    folder = tmp_path_factory.mktemp("view") / "demo"
    folder.mkdir()
    shutil.copy(ROOT / "sessions" / "demo" / "session.toml", folder / "session.toml")
    app = App(Session.load(folder), port=0, restart=lambda _f: None)
    app.start()
    app.set_frame(FRAME)
    app.wait_drawn(lambda r: r.index == FRAME, timeout=180)
    yield app
    app.stop()


@pytest.fixture(scope="module")
def pg(chromium, full_app):
    app = full_app
    page = chromium.new_page(viewport={"width": 1400, "height": 900})
    page.set_default_timeout(120_000)
    page.goto(app.url)
    wait_marker(page, FRAME)
    time.sleep(1.0)
    yield page
    page.close()


def legend_layers(page) -> list[str]:
    return page.eval_on_selector_all("[data-rv-legend] [data-layer]", "els => els.map(e => e.dataset.layer)")


def wait_legend(page, want: set[str], timeout_s: float = 20.0) -> list[str]:
    t_end = time.time() + timeout_s
    got: list[str] = []
    while time.time() < t_end:
        got = legend_layers(page)
        if set(got) == want and len(got) == len(want):
            return got
        time.sleep(0.1)
    raise AssertionError(f"legend lists {got}, expected {sorted(want)}")


def test_default_layers_and_legend_follow_the_toggles(pg, full_app):
    app = full_app
    assert {layer.name for layer in app.layers if layer.visible} == DEFAULT_ON
    wait_legend(pg, DEFAULT_ON)
    # the legend shows the colour key of what is on
    text = pg.locator("[data-rv-legend]").inner_text()
    for word in ("kept", "too few detections", "vehicle", "target", "predicted", "m/s"):
        assert word in text, word
    open_tab(pg, "Layers")
    pg.get_by_text("LiDAR points", exact=True).last.click()  # its folder (the legend above may list it too)
    pg.get_by_label("Show LiDAR points").click()
    wait_legend(pg, DEFAULT_ON | {"lidar"})
    pg.get_by_label("Show LiDAR points").click()
    wait_legend(pg, DEFAULT_ON)
    app.layer("radar").gui_visible.value = False  # from the server: the legend follows as well
    wait_legend(pg, DEFAULT_ON - {"radar"})
    app.layer("radar").gui_visible.value = True
    wait_legend(pg, DEFAULT_ON)


def test_tab_bar_is_one_row_with_a_stable_width_and_no_empty_tab(pg, full_app):
    tabs = pg.get_by_role("tab")
    n = tabs.count()
    names = [tabs.nth(k).inner_text().strip() for k in range(n)]
    # Sweep shares the Thresholds tab, the review queue the Labels tab, the jobs the Session tab
    assert names == ["Layers", "Thresholds", "Model", "Facts", "Labels", "Session"]
    tops = [tabs.nth(k).bounding_box()["y"] for k in range(n)]
    assert max(tops) - min(tops) < 4, f"tabs wrap onto several rows: {list(zip(names, tops))}"
    # every tab visible without scrolling the tab bar sideways: nothing overflows the tablist, and each
    # tab lies inside its visible box with its whole name shown (no ellipsis)
    bar = pg.evaluate("""() => { const tl = document.querySelector('[role=tablist]'); const b = tl.getBoundingClientRect();
        return {scroll: tl.scrollWidth, client: tl.clientWidth, left: b.left, right: b.right,
                tabs: [...tl.querySelectorAll('[role=tab]')].map(t => { const r = t.getBoundingClientRect();
                  const s = t.lastElementChild; return [t.innerText.trim(), r.left, r.right, s.scrollWidth - s.clientWidth]; })}; }""")
    assert bar["scroll"] <= bar["client"], f"the tab bar scrolls: {bar}"
    for name, left, right, clipped in bar["tabs"]:
        assert bar["left"] - 1 <= left and right <= bar["right"] + 1 and clipped <= 0, f"tab {name} hidden: {bar}"
    widths = {}
    for k, name in enumerate(names):
        tabs.nth(k).click()
        time.sleep(0.4)
        content = pg.evaluate("""() => { const tl = document.querySelector('[role=tablist]');
            return tl.parentElement.innerText.replace(tl.innerText, '').trim(); }""")
        assert content, f"tab {name} is empty"
        widths[name] = round(pg.locator("[role=tablist]").first.bounding_box()["width"])
    assert max(widths.values()) - min(widths.values()) <= 2, widths
    open_tab(pg, "Layers")


def _project(cam, canvas, xyz) -> tuple[float, float]:
    """Rig-frame point -> page pixel through the tab's camera (pinhole, vertical fov)."""
    pos, look, up = (np.asarray(v, float) for v in (cam.position, cam.look_at, cam.up_direction))
    f = look - pos
    f /= np.linalg.norm(f)
    right = np.cross(f, up)
    right /= np.linalg.norm(right)
    true_up = np.cross(right, f)
    d = np.asarray(xyz, float) - pos
    depth = d @ f
    t = np.tan(cam.fov / 2)
    aspect = canvas["width"] / canvas["height"]
    nx, ny = (d @ right) / (depth * t * aspect), (d @ true_up) / (depth * t)
    return canvas["x"] + (nx + 1) / 2 * canvas["width"], canvas["y"] + (1 - ny) / 2 * canvas["height"]


def test_a_click_selects_a_box_and_a_miss_says_so(pg, full_app):
    app = full_app
    panel = app.labels_panel
    panel.select(None)
    cur = app.store.corrected(FRAME)
    b = cur.boxes
    dist = np.hypot(b.center[:, 0], b.center[:, 1])
    # a box well inside the view whose centre is not within reach of another box's footprint
    cand = [j for j in np.argsort(dist) if 5 < dist[j] < 35
            and np.all(np.delete(np.hypot(*(b.center[:, :2] - b.center[j, :2]).T), j) > 6)]
    assert cand, "no isolated label box in view"
    j = int(cand[0])
    boxes = [c.bounding_box() for c in pg.locator("canvas").all()]
    canvas = max((c for c in boxes if c), key=lambda c: c["width"] * c["height"])  # the 3D view
    cam = next(iter(app.server.get_clients().values())).camera
    x, y = _project(cam, canvas, b.center[j])
    pg.mouse.click(x, y)
    key = cur.keys[j]
    pg.wait_for_function(
        "k => [...document.querySelectorAll('strong')].some(s => s.textContent.trim() === k)", arg=key,
        timeout=30000)
    assert panel.selected == key and panel.last_pick == ("hit", key)
    app.wait_drawn(lambda r: app.layer("labels").selected == {j}, timeout=30)
    texts = app.layer("labels").texts
    assert len(texts) == 1 and texts[0].startswith(("vehicle", "pedestrian", "cyclist"))  # only the selected box

    # a click far from every box: nothing selected, a short notice
    grid = np.stack(np.meshgrid(np.arange(-30, 31, 3.0), np.arange(-30, 31, 3.0)), -1).reshape(-1, 2)
    clear = [p for p in grid if np.hypot(*p) > 8 and np.all(np.hypot(*(b.center[:, :2] - p).T) > 8)]
    assert clear
    mx, my = _project(cam, canvas, [clear[0][0], clear[0][1], 0.0])
    pg.mouse.click(mx, my)
    pg.get_by_text("No box there").first.wait_for(timeout=30000)
    assert panel.last_pick == ("miss", None)
    assert panel.selected == key  # a miss keeps the selection


def _options(page) -> list[str]:
    from browser_util import row_input

    row_input(page, "Selected label").click()
    opts = page.get_by_role("option")
    opts.first.wait_for(timeout=10000)
    out = [opts.nth(k).inner_text().strip() for k in range(opts.count())]
    page.keyboard.press("Escape")
    return out


_ENTRY = re.compile(r"^(f\d+:b\d+|n:\S+) (vehicle|pedestrian|cyclist) · (\d+) m · (\d+) det · (.+)$")


def _choose(page, label: str, value: str) -> None:
    from browser_util import row_input

    row_input(page, label).click()
    page.get_by_role("option", name=value, exact=True).click()


def test_box_list_sorted_by_distance_and_filtered(pg, full_app):
    app = full_app
    app.labels_panel.select(None)
    open_tab(pg, "Labels")
    entries = [o for o in _options(pg) if o != "(none)"]
    n = len(app.store.corrected(FRAME).boxes)
    assert len(entries) == n
    parsed = [_ENTRY.match(e) for e in entries]
    assert all(parsed), entries[:3]
    d = [int(m.group(3)) for m in parsed]
    assert d == sorted(d)
    reasons = {m.group(5) for m in parsed}
    assert "kept" in reasons
    _choose(pg, "List result", "kept")
    t_end = time.time() + 20
    while time.time() < t_end:
        kept = [o for o in _options(pg) if o != "(none)"]
        if len(kept) < n:
            break
        time.sleep(0.3)
    assert kept and all(o.endswith("· kept") for o in kept) and len(kept) == sum(r == "kept" for r in
                                                                                  (m.group(5) for m in parsed))
    _choose(pg, "List class", "pedestrian")
    time.sleep(1.0)
    both = [o for o in _options(pg) if o != "(none)"]
    assert all(" pedestrian · " in o and o.endswith("· kept") for o in both)
    _choose(pg, "List class", "any")
    _choose(pg, "List result", "any")


def test_select_a_key_of_another_frame_moves_there(pg, full_app):
    app = full_app
    other = FRAME + 3
    key = app.store.corrected(other).keys[0]
    app.labels_panel.select(key)
    wait_marker(pg, other)
    pg.wait_for_function(
        "k => [...document.querySelectorAll('strong')].some(s => s.textContent.trim() === k)", arg=key,
        timeout=30000)
    assert app.labels_panel.selected == key and app.frame == other
    app.labels_panel.select(None)
    app.set_frame(FRAME)
    wait_marker(pg, FRAME)
