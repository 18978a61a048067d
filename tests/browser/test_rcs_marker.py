"""The RCS histogram of the Thresholds tab in a real browser (fake world): moving the RCS cutoff slider
moves the histogram's dashed cutoff marker to the new value."""

from __future__ import annotations

import pytest
from conftest import app_page, open_tab, set_slider
from fake_app import fake_app

pytestmark = [pytest.mark.browser, pytest.mark.slow]

MARKERS_JS = """() => Array.from(document.querySelectorAll('.js-plotly-plot'))
    .flatMap(e => ((e.layout && e.layout.shapes) || []).map(s => Number(s.x0)))"""


@pytest.fixture(scope="module")
def app():
    a = fake_app()
    yield a
    a.stop()


def test_rcs_slider_moves_the_cutoff_marker(chromium, app):
    with app_page(chromium, app) as pg:
        open_tab(pg, "Thresholds")
        cut0 = app.params.config.accum.rcs_min_dbsm
        pg.wait_for_function(f"() => ({MARKERS_JS})().includes({cut0})")
        set_slider(pg, "RCS cutoff (dBsm)", -20)
        app.wait_drawn(lambda r: r.params.config.accum.rcs_min_dbsm == -20.0, timeout=60)
        pg.wait_for_function(f"() => ({MARKERS_JS})().includes(-20) && !({MARKERS_JS})().includes({cut0})")
        assert -20.0 in pg.evaluate(MARKERS_JS)
