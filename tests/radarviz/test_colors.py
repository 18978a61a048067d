"""The palette (radarviz.colors): one colour per meaning, and a legend of exactly the layers shown."""

import itertools

import numpy as np
import pytest

from core.labels.propagate import Reason
from radarviz import colors


def test_no_two_categorical_meanings_share_a_colour():
    cat = colors.categorical()
    for (a, ca), (b, cb) in itertools.combinations(cat.items(), 2):
        d = float(np.linalg.norm(np.subtract(ca, cb, dtype=float)))
        assert d > 60, f"{a} {ca} and {b} {cb} are too close ({d:.0f})"


def test_reason_colours_follow_the_reason_codes():
    assert len(colors.REASON_COLORS) == len(Reason) == len(colors.REASON_NAMES)
    assert tuple(colors.REASON_COLORS[Reason.KEPT]) == colors.LABEL_KEPT
    assert tuple(colors.REASON_COLORS[Reason.TOO_FEW]) == colors.LABEL_TOO_FEW
    assert tuple(colors.REASON_COLORS[Reason.KEPT_FAR]) == colors.LABEL_BEYOND
    assert tuple(colors.REASON_COLORS[Reason.IGNORED]) == colors.LABEL_IGNORED


def test_doppler_map_is_dark_at_zero_and_diverging():
    lo, hi = colors.DOPPLER_RANGE_MS
    c = colors.colormap(np.array([lo, 0.0, hi]), colors.DOPPLER_MAP, lo, hi).astype(int)
    assert c[1].max() < 120  # static detections stay visible on white and on the grey rasters
    assert c[0, 2] > c[0, 1] and c[2, 1] > c[2, 2]  # indigo one side, chartreuse the other


def _hsv(rgb):
    import colorsys

    return colorsys.rgb_to_hsv(*(np.asarray(rgb, float) / 255.0))


def test_doppler_hues_are_no_class_or_label_state_hue():
    """Every colour of the doppler scale that shows a hue (saturation and value >= 0.3) is at least 20
    degrees of hue from each class and label-state colour (and the selection, checkpoint B); its
    near-greys are far in lightness from the grey label state (ignored)."""
    meanings = {**colors.LABEL_STATES, **colors.PRED_CLASSES, "selected": colors.SELECTED, "compare B": colors.COMPARE_B}
    scale = colors.lut(colors.DOPPLER_MAP)
    for k, c in enumerate(scale):
        h, s, v = _hsv(c)
        for name, m in meanings.items():
            H, S, V = _hsv(m)
            if s >= 0.3 and v >= 0.3 and S >= 0.3:
                d = abs(h - H) * 360.0
                assert min(d, 360.0 - d) >= 20.0, f"doppler colour {k} {tuple(c)} has the hue of {name} {m}"
            if s < 0.3 and S < 0.3:
                assert abs(v - V) >= 0.3, f"doppler colour {k} {tuple(c)} is the grey of {name} {m}"


@pytest.mark.parametrize("shown", [("radar", "labels", "pred_boxes", "rdm"), ("rdm",), (),
                                   ("freespace", "occupancy", "bev", "heatmap", "lidar", "ego", "rings")])
def test_legend_has_one_entry_per_visible_layer_in_order(shown):
    entries = colors.legend_entries(shown)
    assert [e.layer for e in entries] == list(shown)
    for e in entries:
        if e.layer not in ("ego", "rings"):
            assert e.swatches or e.bar, e.layer


def test_legend_follows_the_colour_mode():
    (plain,) = colors.legend_entries(["radar"])
    (dop,) = colors.legend_entries(["radar"], {"radar": "doppler"})
    assert plain.bar is None and plain.swatches
    assert dop.bar is not None and dop.bar[0] == colors.DOPPLER_MAP
    (rdm,) = colors.legend_entries(["rdm"])
    assert dict(rdm.swatches) == {"target": colors.RDM_TARGET, "predicted": colors.RDM_PRED}


def test_css_and_gradient():
    assert colors.css((255, 0, 16)) == "#ff0010"
    assert colors.gradient_css(colors.P_OCC_MAP).startswith("linear-gradient(to right, #800000")
