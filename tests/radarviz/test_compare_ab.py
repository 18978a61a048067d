"""Checkpoint A/B in the app (fake world, fake networks): picking B in the Model tab runs it on the same
frame, the compare layer draws its boxes dashed in the B colour and the legend lists it only then, the
Metrics panel shows A, B and B - A for the frame and for the whole sequence (running totals marked
n/N frames), and dropping B hides it all again."""

import time

import numpy as np
import pytest
from fakes import ABRunner, started_app

from radarviz import colors
from radarviz.layers.compare import CompareLayer, dashed
from radarviz.panels.metrics import MetricsPanel, compare_rows
from radarviz.panels.model import NO_B


@pytest.fixture(scope="module")
def app():
    a = started_app(ABRunner, "a.pt", n_frames=4)
    yield a
    a.stop()


def _until(cond, timeout_s: float = 60.0) -> None:
    t_end = time.time() + timeout_s
    while not cond():
        assert time.time() < t_end, "condition not met in time"
        time.sleep(0.05)


def _panel(app, cls):
    return next(p for p in app.panels if isinstance(p, cls))


def test_dashes_cover_part_of_each_edge():
    seg = np.array([[[0, 0, 0], [4.25, 0, 0]], [[0, 0, 0], [0, 0.1, 0]]], np.float32)
    d = dashed(seg, 0.5, 0.35)
    assert len(d) == 5 + 1  # 4.25 m: five periods; a short edge keeps one dash
    lengths = np.linalg.norm(d[:, 1] - d[:, 0], axis=1)
    assert np.allclose(lengths[:5], 0.5) and lengths[5] == pytest.approx(0.1 * 0.5 / 0.85, rel=1e-5)
    assert d[:5, 0, 0].tolist() == pytest.approx([0.0, 0.85, 1.7, 2.55, 3.4])


def test_b_colour_is_its_own_meaning():
    cat = colors.categorical()
    assert cat["checkpoint B"] == colors.COMPARE_B
    (e,) = colors.legend_entries(["compare"], {"compare": "boxes + RDM"})
    assert [n for n, _ in e.swatches] == ["B boxes", "B RDM"]


def test_picking_b_draws_it_and_the_metrics_compare(app):
    layer = app.layer("compare")
    assert isinstance(layer, CompareLayer) and not layer.visible and not layer.listed
    assert "compare" not in app.legend.layers_listed
    model = app.model_panel
    model.offer("run b", "b.pt")
    model.gui_b.value = "run b"
    assert app.params.compare == ("b.pt", str(model.gui_b_precision.value))
    r = app.wait_drawn(lambda r: r.b is not None and r.b.net is not None, timeout=60)
    assert layer.visible and layer.listed and layer.n_drawn == len(r.b.preds) > 0
    assert len(layer.edges.segments) > 13 * layer.n_drawn  # dashed: several dashes per edge
    assert {tuple(c) for c in layer.edges.colors} == {colors.COMPARE_B}
    assert "compare" in app.legend.layers_listed
    layer.gui_rdm.value = True
    _until(lambda: layer.ribbon is not None and "B RDM" in app.legend.gui_html.content)
    metrics = _panel(app, MetricsPanel)
    app.wait_drawn(lambda r: metrics.frame_result is not None and metrics.frame_result["B"] is not None, timeout=30)
    assert "B − A" in metrics.gui_frame_ab.content and "data-rv-compare" in metrics.gui_frame_ab.content
    fa, fb = metrics.frame_result["A"], metrics.frame_result["B"]
    rows = dict((n, (x, y, d)) for n, x, y, d in compare_rows(fa, fb))
    assert rows["mAP"][2] == pytest.approx(fb["map"] - fa["map"], nan_ok=True)


def test_whole_sequence_for_a_and_b(app):
    metrics = _panel(app, MetricsPanel)
    metrics.gui_auto.value = True
    _until(lambda: bool(metrics.sequence_result and "B" in metrics.sequence_result))
    assert metrics.sequence_result is not None and set(metrics.sequence_result) == {"A", "B"}
    assert "4/4 frames" in metrics.gui_seq.content and "B − A" in metrics.gui_seq.content
    a, b = metrics.sequence_result["A"], metrics.sequence_result["B"]
    assert a["counts"] != b["counts"]  # B's boxes are 1.5 m off: other matches


def test_dropping_b_hides_it(app):
    app.model_panel.gui_b.value = NO_B
    app.wait_drawn(lambda r: r.b is None and r.params.compare is None, timeout=30)
    layer = app.layer("compare")
    assert not layer.visible and not layer.listed and "compare" not in app.legend.layers_listed
    layer.gui_visible.value = True  # shown without a B: nothing to draw, nothing listed
    _until(lambda: layer.root.visible and layer.n_drawn == 0 and len(layer.edges.segments) == 0)
    assert "compare" not in app.legend.layers_listed
    layer.gui_visible.value = False
    assert _panel(app, MetricsPanel).gui_frame_ab.content == ""
