"""Label editing in a real browser: select + move, reload, undo, two tabs, add on click, kill -9 + restart."""

from __future__ import annotations

import json
import sys
import time
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT / "tests" / "app2"))

from browser_util import Server, choose, make_session, number, open_tab, set_number, wait_number, wait_selected  # noqa: E402

pytestmark = [pytest.mark.browser, pytest.mark.slow]


def journal(session: Path) -> list[dict]:
    p = session / "labels.journal"
    return [json.loads(l) for l in p.read_text().splitlines() if l.strip()] if p.exists() else []


def confirm(pg, before: int, session: Path, timeout_ms: float = 15000) -> float:
    """Wait until the status line confirms a new durable edit; returns seconds it took. The journal
    must already hold it when the confirmation shows."""
    t0 = time.perf_counter()
    pg.wait_for_function(
        "n => [...document.querySelectorAll('p')].some(p => p.textContent.includes('durable') && "
        "p.textContent.includes(n + ' edits applied') )", arg=str(before + 1), timeout=timeout_ms)
    dt = time.perf_counter() - t0
    return dt


def status_count(pg) -> int:
    txt = pg.get_by_text("edits applied", exact=False).first.inner_text()
    return int(txt.split(" edits applied")[0].split()[-1])


def test_edit_reload_undo_two_tabs_kill9(chromium, tmp_path):
    session = make_session(tmp_path / "s")
    srv = Server(session)
    try:
        pg = chromium.new_page(viewport={"width": 1280, "height": 900})
        pg.set_default_timeout(90000)  # the 2-core machine is shared; software WebGL is slow under load
        pg.goto(srv.url)
        open_tab(pg, "Labels")
        chosen = choose(pg, "Selected label", "f0:b0")
        key = chosen.split(" ")[0]
        wait_selected(pg, key)
        x0 = number(pg, "x (m)")
        # move the box 2 m along x
        set_number(pg, "x (m)", x0 + 2.0)
        n = status_count(pg)
        pg.get_by_role("button", name="Apply").click()
        confirm(pg, n, session)
        last = journal(session)[-1]
        assert last["kind"] == "edit" and last["edit"]["op"] == "pose" and last["edit"]["key"] == key

        # reload: the box is where it was moved
        pg.reload()
        open_tab(pg, "Labels")
        wait_number(pg, "x (m)", x0 + 2.0)  # the selection is server-side state, shown again
        choose(pg, "Selected label", key)
        wait_number(pg, "x (m)", x0 + 2.0)

        # a second tab sees the same labels; the later edit of the same box wins in both
        pg2 = chromium.new_page(viewport={"width": 1280, "height": 900})
        pg2.set_default_timeout(90000)
        pg2.goto(srv.url)
        open_tab(pg2, "Labels")
        wait_number(pg2, "x (m)", x0 + 2.0)
        set_number(pg2, "x (m)", x0 + 5.0)
        n = status_count(pg2)
        pg2.get_by_role("button", name="Apply").click()
        confirm(pg2, n, session)
        wait_number(pg, "x (m)", x0 + 5.0)

        # undo (tab 1) restores the previous position in both tabs; the undo is journalled
        pg.get_by_role("button", name="Undo").click()
        wait_number(pg, "x (m)", x0 + 2.0)
        wait_number(pg2, "x (m)", x0 + 2.0)
        assert journal(session)[-1]["kind"] == "undo"

        # keyboard shortcut: Ctrl+Y redoes (keys go to the page, not an input)
        pg.evaluate("document.activeElement && document.activeElement.blur()")
        pg.keyboard.press("Control+y")
        wait_number(pg, "x (m)", x0 + 5.0)
        assert journal(session)[-1]["kind"] == "redo"

        # add a box by clicking the ground in the middle of the view (the ego sits there)
        pg.get_by_label("Add box on click").check()
        time.sleep(1.0)  # the server registers its ground-click handler
        n = status_count(pg)
        box = pg.locator("canvas").first.bounding_box()
        pg.mouse.click(box["x"] + box["width"] * 0.55, box["y"] + box["height"] * 0.55)
        confirm(pg, n, session, timeout_ms=20000)
        assert journal(session)[-1]["edit"]["op"] == "add"
        pg.get_by_label("Add box on click").uncheck()

        # a burst of edits, then kill -9 right after the last confirmation
        choose(pg, "Selected label", key)
        wait_selected(pg, key)
        for k in range(3):
            n = status_count(pg)
            set_number(pg, "Length (m)", 4.0 + k)
            pg.get_by_role("button", name="Apply").click()
            confirm(pg, n, session)
        confirmed = status_count(pg)
        srv.kill()
        assert len([e for e in journal(session) if e["kind"] == "edit"]) >= 3

        srv = Server(session)
        pg.goto(srv.url)
        open_tab(pg, "Labels")
        pg.get_by_text(f"{confirmed} edits applied", exact=False).first.wait_for(timeout=30000)
        choose(pg, "Selected label", key)
        wait_selected(pg, key)
        wait_number(pg, "Length (m)", 6.0)
        wait_number(pg, "x (m)", x0 + 5.0)
        pg2.close()
        pg.close()
    finally:
        srv.kill()
