"""Room for evidence in a real browser at 1400x900: the evaluation report (columns named by run id,
its plots) and the Evidence histograms open in a modal as wide as the window, the report's table
one line a row. In-process app on a small fake world with a stand-in network."""

from __future__ import annotations

import numpy as np
import pytest
from browser_util import open_tab  # noqa: E402
from conftest import wait_marker  # noqa: E402

from core.metrics.report import render_markdown  # noqa: E402
from radarviz.session import create as session_state  # noqa: E402
from tests.radarviz import fakes  # noqa: E402

pytestmark = [pytest.mark.browser, pytest.mark.slow]

RUNS = ("20261224-101500-train 64x64", "20261224-113000-train 64x64")


def _run(name: str, k: int) -> dict:
    """A report run with the fields render_markdown reads (made-up numbers: only the layout is tested)."""
    bins = ("0-10", "10-25", "25-40", "40-70", "70-100")
    classes = ("vehicle", "pedestrian", "cyclist")
    per = {c: {b: 0.1 * k + 0.01 * i for i, b in enumerate(bins)} for c in classes}
    return {"name": name, "checkpoint": f"runs/{name.split()[0]}/out/model.pt", "resolution": "64x64",
            "precision": "fp32", "data": ["fake:a"], "n_frames": 6,
            "detection": {"ap": {c: 0.2 * k for c in classes}, "map": 0.2 * k,
                          "ap_by_threshold": {c: {0.5: 0.1, 1.0: 0.2, 2.0: 0.3, 4.0: 0.4} for c in classes},
                          "fscore": per, "precision": per, "recall": per,
                          "counts": {c: {b: {"tp": 3, "fp": 1, "fn": 2} for b in bins} for c in classes}},
            "freespace": {"accuracy": 0.9, "iou": 0.8, "rdm_mae": 1.5, "rdm_iou": 0.7,
                          "occnet": {"occupied": 0.5, "free": 0.6, "unobserved": 0.4, "miou": 0.5}}}


@pytest.fixture(scope="module")
def served(tmp_path_factory):
    import matplotlib.image as mpimg

    from radarviz.app import App
    from radarviz.session import Session

    folder = tmp_path_factory.mktemp("wide") / "s"
    session_state.new_session(folder, source={"kind": "synthetic", "scenario": "urban", "seed": 1},
                              model={"checkpoint": "bundled"})
    rep = folder / "reports" / "eval-1"
    rep.mkdir(parents=True)
    (rep / "report.md").write_text(render_markdown([_run(n, k + 1) for k, n in enumerate(RUNS)]))
    mpimg.imsave(rep / "pr_vehicle.png", np.linspace(0, 1, 300 * 500).reshape(300, 500), cmap="viridis")
    a = App(Session.load(folder), port=0, sequence=fakes.make_fake_sequence(n_frames=4),
            runner_factory=fakes.FakeRunner, restart=lambda folder: None)
    a.start()
    a.wait_drawn(lambda r: True, timeout=120)
    yield a
    a.stop()


@pytest.fixture(scope="module")
def page(chromium, served):
    pg = chromium.new_page(viewport={"width": 1400, "height": 900})
    pg.set_default_timeout(120_000)
    pg.goto(served.url)
    wait_marker(pg, served.frame)
    yield pg
    pg.close()


def _close(page) -> None:
    page.locator(".mantine-Modal-content").get_by_role("button", name="Close").click()
    page.locator(".mantine-Modal-content").wait_for(state="detached", timeout=30_000)


def test_the_report_opens_wide_with_run_id_columns_one_line_a_row(page):
    open_tab(page, "Session")
    page.get_by_role("button", name="Open report wide").click()
    modal = page.locator(".mantine-Modal-content")
    modal.wait_for(timeout=60_000)
    box = modal.bounding_box()
    assert box is not None and box["width"] >= 1100, box  # the window's width, not the 440 px modal
    header = modal.locator("th", has_text=f"F-score, {RUNS[1]}").first
    header.wait_for(timeout=30_000)
    rows = modal.locator("table").first.locator("tr")
    heights = [rows.nth(i).bounding_box()["height"] for i in range(min(rows.count(), 6))]
    assert heights and max(heights) <= 40, heights  # one line a row, not a word a line
    img = modal.locator("img").first
    img.wait_for(timeout=30_000)
    assert img.bounding_box()["width"] >= 495  # the report's 500 px plot at its own size (the side panel: < 380)
    _close(page)


def test_the_histograms_open_wide(page):
    open_tab(page, "Thresholds")
    page.get_by_role("button", name="Open histograms wide").click()
    modal = page.locator(".mantine-Modal-content")
    modal.wait_for(timeout=60_000)
    assert modal.bounding_box()["width"] >= 1100
    plots = modal.locator(".js-plotly-plot")
    plots.first.wait_for(timeout=60_000)
    assert plots.count() == 3
    assert all(plots.nth(i).bounding_box()["width"] >= 1000 for i in range(3))
    _close(page)
