"""The Session tab in a real browser: a save-as outside the sessions root is refused with a
notification and nothing is written outside it."""

from __future__ import annotations

import time
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]

from browser_util import Server, make_session, open_tab, row_input  # noqa: E402

pytestmark = [pytest.mark.browser]


def test_save_as_outside_the_sessions_root_is_refused(chromium, tmp_path):
    root = tmp_path / "sessions"
    session = make_session(root / "s")  # the sessions root is the starting session's parent
    outside = tmp_path / "outside"
    srv = Server(session)
    try:
        pg = chromium.new_page(viewport={"width": 1280, "height": 1000})
        pg.set_default_timeout(180_000)  # software WebGL on a loaded 2-core machine: the first clicks wait for the renderer
        pg.goto(srv.url)
        open_tab(pg, "Session")
        for k, text in enumerate((str(outside), "../outside")):
            box = row_input(pg, "Folder")
            box.fill(text)
            box.press("Tab")
            time.sleep(0.5)  # the field's value reaches the server before the click
            pg.get_by_role("button", name="Save session as").click()
            pg.get_by_text("Session: refused", exact=False).nth(k).wait_for(timeout=30000)
            pg.get_by_text("outside the sessions root", exact=False).first.wait_for(timeout=30000)
        assert not outside.exists()
        assert sorted(p.name for p in tmp_path.iterdir()) == ["sessions"]
        assert not any(p.name.startswith("outside") for p in root.iterdir())
        pg.close()
    finally:
        srv.kill()
