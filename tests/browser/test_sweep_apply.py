"""A sweep in a real browser (fake world, fake network): "Run sweep" in the Sweep tab, then "Apply best"
moves the vehicle score slider to the best value and the frame is drawn again at it (other predicted
boxes, another metric table)."""

from __future__ import annotations

import pytest
from conftest import app_page, open_tab, slider_box
from fake_app import fake_app, fake_forward

from radarviz.panels.metrics import MetricsPanel
from radarviz.panels.sweep import SweepPanel

pytestmark = [pytest.mark.browser, pytest.mark.slow]

VALUES = "0.2,0.6,0.9"


@pytest.fixture(scope="module")
def app():
    a = fake_app()
    next(p for p in a.panels if isinstance(p, SweepPanel))._forward_factory = fake_forward
    yield a
    a.stop()


def test_apply_best_moves_the_slider_and_redraws(chromium, app):
    sweep = next(p for p in app.panels if isinstance(p, SweepPanel))
    metrics = next(p for p in app.panels if isinstance(p, MetricsPanel))
    with app_page(chromium, app) as pg:
        before = app.last_result
        table0 = metrics.gui_frame.content
        open_tab(pg, "Sweep")
        sweep.gui_values.value = VALUES
        pg.get_by_role("button", name="Run sweep").click()
        apply = pg.get_by_role("button", name="Apply best")
        pg.wait_for_function("b => !b.disabled", arg=apply.element_handle())
        best = sweep.record["best"]["value"]
        assert best in (0.2, 0.6, 0.9) and best != before.params.config.model.score_thresholds[0]
        apply.click()
        r = app.wait_drawn(lambda r: r.params.config.model.score_thresholds[0] == pytest.approx(best), timeout=60)
        assert len(r.preds) != len(before.preds) and app.layer("pred_boxes").n_drawn == len(r.preds)
        assert metrics.gui_frame.content != table0
        open_tab(pg, "Thresholds")
        box = slider_box(pg, "vehicle score")
        pg.wait_for_function("([b, v]) => Math.abs(Number(b.value) - v) < 1e-6", arg=[box.element_handle(), best])
