"""Jobs from the browser: quick training to 100 %, its checkpoint offered in the model dropdown without
replacing the one in use, "Use this checkpoint" runs the network on it, then an evaluation of the
checkpoint in use whose report names it, shows in the GUI and stays in the session."""

from __future__ import annotations

from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]

from browser_util import Server, make_session, open_tab, row_input  # noqa: E402

pytestmark = [pytest.mark.browser, pytest.mark.slow]

# generous for a machine twice as slow as this one: a wait that passes early costs nothing
TRAIN_MS = 1_200_000
STAGE_MS = 240_000
EVAL_MS = 1_200_000


def _model_tab_text(pg) -> str:
    """What the Model tab says (status, setting, latency table), for a failure message."""
    try:
        open_tab(pg, "Model")
        return pg.locator("body").inner_text(timeout=10000)[-3000:]
    except Exception as e:  # the message is only a diagnosis
        return f"(could not read the Model tab: {e})"


def test_train_then_evaluate_from_gui(chromium, tmp_path):
    session = make_session(tmp_path / "s")
    srv = Server(session)
    try:
        pg = chromium.new_page(viewport={"width": 1280, "height": 1000})
        pg.set_default_timeout(180_000)
        pg.goto(srv.url)
        open_tab(pg, "Model")
        before = row_input(pg, "Checkpoint").input_value()
        assert not before.startswith("run ")
        open_tab(pg, "Jobs")
        pg.get_by_role("button", name="Start training").click()
        # the progress bar reaches 100 % and the run offers its checkpoint
        pg.wait_for_function(
            "() => [...document.querySelectorAll('[role=progressbar]')].some(b => "
            "Number(b.getAttribute('aria-valuenow')) >= 100)", timeout=TRAIN_MS)
        pg.get_by_text("New checkpoint", exact=False).first.wait_for(timeout=STAGE_MS)
        assert pg.locator(".js-plotly-plot").count() >= 1
        assert "PROGRESS {" not in pg.locator("body").inner_text()
        runs = list((session / "runs").glob("*/out/model.pt"))
        assert len(runs) == 1
        run_name = f"run {runs[0].parents[1].name}"

        # nothing switched by itself: the Model tab still uses the checkpoint it had
        open_tab(pg, "Model")
        assert row_input(pg, "Checkpoint").input_value() == before

        # "Use this checkpoint": selected, and the network runs on it (the latency table names it)
        open_tab(pg, "Jobs")
        pg.get_by_role("button", name="Use this checkpoint").click()
        open_tab(pg, "Model")
        try:
            pg.wait_for_function(
                "name => [...document.querySelectorAll('table')].some(t => t.innerText.includes(name) && "
                "t.innerText.includes('network (forward)'))", arg=run_name, timeout=STAGE_MS)
        except Exception:
            pytest.fail(f"no network stage for {run_name}; the Model tab shows:\n{_model_tab_text(pg)}")
        assert row_input(pg, "Checkpoint").input_value() == run_name

        # evaluation of the checkpoint in use: the report names it, its tables show, it stays in the session
        open_tab(pg, "Jobs")
        pg.wait_for_function(
            "rid => [...document.querySelectorAll('p')].some(p => p.innerText.includes('checkpoint in use') && "
            "p.innerText.includes(rid))", arg=runs[0].parents[1].name, timeout=STAGE_MS)
        pg.get_by_role("button", name="Start evaluation").click()
        pg.get_by_text("Obstacle detection AP by class", exact=False).first.wait_for(timeout=EVAL_MS)
        assert pg.locator("table").count() >= 2
        kept = list((session / "reports").glob("*/report.md"))
        assert len(kept) == 1
        text = kept[0].read_text()
        assert "mAP" in text and str(runs[0]) in text
        assert pg.get_by_text("of checkpoint", exact=False).first.inner_text().count(runs[0].parents[1].name) == 1
        pg.close()
    finally:
        srv.kill()
