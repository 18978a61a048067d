"""The Review tab in a real browser: a row pick changes the frame and selects the object in the Labels
tab; accepting a row's prediction writes a journal line. In-process app on a small fake world with a
stand-in network (one confident vehicle where no label is), so the queue builds in seconds."""

from __future__ import annotations

import dataclasses
import json
import time
from pathlib import Path

import numpy as np
import pytest
from browser_util import choose, open_tab, wait_selected  # noqa: E402
from conftest import wait_marker  # noqa: E402

from core.types import Boxes  # noqa: E402
from radarviz.session import create as session_state  # noqa: E402
from tests.radarviz import fakes  # noqa: E402

pytestmark = [pytest.mark.browser, pytest.mark.slow]


class Runner(fakes.FakeRunner):
    """The fake network plus one confident vehicle at rig (0, 45), away from every label."""

    def run(self, features):
        r = super().run(features)
        extra = Boxes(center=np.array([[0.0, 45.0, 0.8]]), size=np.array([[4.5, 1.9, 1.6]]), yaw=np.zeros(1),
                      label=np.zeros(1), score=np.array([0.9]))
        return dataclasses.replace(r, candidates=Boxes.concat([r.candidates, extra]))


@pytest.fixture(scope="module")
def served(tmp_path_factory):
    from radarviz.app import App
    from radarviz.session import Session

    folder = tmp_path_factory.mktemp("review") / "s"
    session_state.new_session(folder, source={"kind": "synthetic", "scenario": "urban", "seed": 1},
                              model={"checkpoint": "bundled"})
    a = App(Session.load(folder), port=0, sequence=fakes.make_fake_sequence(n_frames=6), runner_factory=Runner, restart=lambda folder: None)
    a.start()
    a.wait_drawn(lambda r: True, timeout=120)
    yield a
    a.stop()


@pytest.fixture(scope="module")
def page(chromium, served):
    a = served
    pg = chromium.new_page(viewport={"width": 1400, "height": 900})
    pg.set_default_timeout(120_000)
    pg.goto(a.url)
    wait_marker(pg, a.frame)
    open_tab(pg, "Review")
    pg.get_by_role("button", name="Compute review queue").click()
    pg.wait_for_function("() => document.body.innerText.includes('rows over 6 frames')", timeout=120_000)
    yield pg
    pg.close()


def journal(folder: Path) -> list[dict]:
    p = folder / "labels.journal"
    return [json.loads(line) for line in p.read_text().splitlines() if line.strip()] if p.exists() else []


def test_row_click_changes_the_frame_and_selects_the_object(page, served):
    a = served
    row = next(it for it in a.review_panel.items if it.key is not None and it.frame != a.frame)
    open_tab(page, "Review")
    choose(page, "Review row", f"#{row.rank} ")
    wait_marker(page, row.frame)  # the timeline shows the row's frame
    a.wait_drawn(lambda r: r.index == row.frame, timeout=60)
    assert a.labels_panel.selected == row.key
    open_tab(page, "Labels")
    wait_selected(page, row.key)  # the Labels tab says the row's label is selected
    # the next row, by the button the "]" key clicks
    open_tab(page, "Review")
    nxt = a.review_panel.shown[a.review_panel.shown.index(a.review_panel.selected) + 1]
    page.keyboard.press("]")
    t_end = time.time() + 30
    while a.review_panel.selected is not nxt:
        assert time.time() < t_end, "']' did not step to the next row"
        time.sleep(0.1)
    wait_marker(page, nxt.frame)


def test_accepting_a_prediction_writes_a_journal_line(page, served):
    a = served
    row = next(it for it in a.review_panel.items if it.key is None and it.box is not None)
    open_tab(page, "Review")
    choose(page, "Review row", f"#{row.rank} ")
    wait_marker(page, row.frame)
    before = journal(a.session.dir)
    page.get_by_role("button", name="Accept row's prediction").click()
    page.wait_for_function("() => document.body.innerText.includes('accepted 1 prediction')", timeout=60_000)
    after = journal(a.session.dir)
    assert len(after) == len(before) + 1
    e = after[-1]
    assert e["kind"] == "edit" and e["edit"]["op"] == "add" and e["edit"]["frame"] == row.frame
    assert e["edit"]["label"] == 0 and e["edit"]["size"] == pytest.approx(list(row.box[1]))
    # the queue follows the edit: that prediction now has a label
    t_end = time.time() + 60
    while any(it.key is None and it.frame == row.frame and abs(it.center[1] - 45.0) < 1 for it in a.review_panel.items):
        assert time.time() < t_end, "the queue did not follow the accepted label"
        time.sleep(0.2)


def test_the_queue_opens_full_width_with_readable_rows_and_a_row_jumps(page, served, tmp_path):
    """At 1400x900 the queue's modal spans the window, each group is one or two lines (no word-a-line
    wrapping), and a row's button shows the group's worst frame."""
    import os

    a = served
    open_tab(page, "Review")
    page.get_by_role("button", name="Open queue (full width)").click()
    first = a.review_panel.shown[0]
    btn = page.get_by_role("button", name=f"#{first.rank} · ")
    btn.first.wait_for(timeout=60_000)
    modal = page.locator(".mantine-Modal-content")
    box = modal.bounding_box()
    assert box is not None and box["width"] >= 1100, box  # as wide as the window, not the 440 px side panel
    rows = [page.get_by_role("button", name=f"#{it.rank} · ").first.bounding_box()
            for it in a.review_panel.shown[:5]]
    assert all(r is not None and r["height"] <= 60 and r["width"] >= 1000 for r in rows), rows
    page.screenshot(path=str(os.environ.get("RADARVIZ_QUEUE_SHOT") or tmp_path / "queue.png"))
    target = next((it for it in a.review_panel.shown[:20] if it.frame != a.frame), first)
    page.get_by_role("button", name=f"#{target.rank} · ").first.click()
    wait_marker(page, target.frame)
    a.wait_drawn(lambda r: r.index == target.frame, timeout=60)
    assert a.review_panel.selected is target
    page.locator(".mantine-Modal-content").wait_for(state="detached", timeout=30_000)
