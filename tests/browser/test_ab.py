"""Checkpoint A/B in a real browser (fake world): picking checkpoint B in the Model tab shows both box
styles (the legend lists A's predicted boxes and B's dashed ones) and the Metrics panel a table with
the columns A, B and B - A."""

from __future__ import annotations

import time

import pytest
from conftest import app_page, open_tab
from fake_app import fake_app, legend_layers, pick

pytestmark = [pytest.mark.browser, pytest.mark.slow]


@pytest.fixture(scope="module")
def app():
    a = fake_app()
    a.model_panel.offer("run b", "b.pt")
    yield a
    a.stop()


def test_picking_b_shows_both_styles_and_the_difference_table(chromium, app):
    with app_page(chromium, app) as pg:
        assert "compare" not in legend_layers(pg) and "pred_boxes" in legend_layers(pg)
        open_tab(pg, "Model")
        pick(pg, "B checkpoint", "run b")
        r = app.wait_drawn(lambda r: r.b is not None and r.b.net is not None, timeout=60)
        assert r.params.compare[0] == "b.pt" and app.layer("compare").n_drawn > 0
        t_end = time.time() + 60
        while not {"pred_boxes", "compare"} <= set(legend_layers(pg)):
            assert time.time() < t_end, legend_layers(pg)
            time.sleep(0.1)
        legend = pg.locator("[data-rv-legend]").inner_text()
        assert "Predicted boxes" in legend and "Checkpoint B (dashed)" in legend and "B boxes" in legend
        open_tab(pg, "Facts")
        table = pg.locator("table", has_text="B − A").first
        table.wait_for()
        heads = [h.strip() for h in table.locator("th").all_inner_texts()]
        assert heads == ["metric", "A", "B", "B − A"]
        assert "mAP" in table.inner_text() and "vehicle F" in table.inner_text()
