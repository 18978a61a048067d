"""Jobs from the browser: quick training to 100 %, its checkpoint in the model dropdown with predictions
drawn from it, then an evaluation whose report table shows in the GUI and stays in the session."""

from __future__ import annotations

import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT / "tests" / "app2"))

from browser_util import Server, make_session, open_tab  # noqa: E402

pytestmark = [pytest.mark.browser, pytest.mark.slow]


def test_train_then_evaluate_from_gui(chromium, tmp_path):
    session = make_session(tmp_path / "s")
    srv = Server(session)
    try:
        pg = chromium.new_page(viewport={"width": 1280, "height": 1000})
        pg.set_default_timeout(90000)
        pg.goto(srv.url)
        open_tab(pg, "Jobs")
        pg.get_by_role("button", name="Start training").click()
        # the progress bar reaches 100 % and the run says where its checkpoint went
        pg.wait_for_function(
            "() => [...document.querySelectorAll('[role=progressbar]')].some(b => "
            "Number(b.getAttribute('aria-valuenow')) >= 100)", timeout=600000)
        pg.get_by_text("New checkpoint", exact=False).first.wait_for(timeout=60000)
        assert pg.locator(".js-plotly-plot").count() >= 1
        runs = list((session / "runs").glob("*/out/model.pt"))
        assert len(runs) == 1
        # the checkpoint is selected in the Model tab and the network runs on it
        open_tab(pg, "Model")
        pg.get_by_text("network (forward)", exact=False).first.wait_for(timeout=120000)
        ck = pg.get_by_text("Checkpoint", exact=True).first.locator("xpath=ancestor::div[.//input][1]")
        assert ck.locator("input").first.input_value().startswith("run ")

        # evaluation of that checkpoint: the report's tables show and are kept in the session
        open_tab(pg, "Jobs")
        pg.get_by_role("button", name="Start evaluation").click()
        pg.get_by_text("Obstacle detection AP by class", exact=False).first.wait_for(timeout=600000)
        assert pg.locator("table").count() >= 2
        kept = list((session / "reports").glob("*/report.md"))
        assert len(kept) == 1 and "mAP" in kept[0].read_text()
        pg.close()
    finally:
        srv.kill()
