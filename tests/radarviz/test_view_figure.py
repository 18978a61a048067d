"""Export view: the figure has the legend of the layers shown and the frame / time stamp, on a
background that every line of the palette stands out from."""

from __future__ import annotations

import io
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest

from radarviz.colors import (
    MAPS,
    PRED_VEHICLE,
    RDM_TARGET,
    SCENE_BACKGROUND,
    categorical,
    legend_entries,
)
from radarviz.panels.legend import shown_entries
from radarviz.panels.views import ViewsPanel
from radarviz.view_figure import ViewStamp, flatten, view_figure, view_png

MIN_DELTA_E = 25.0  # CIE76: well above what reads as "a different colour" at a glance


def _lab(rgb) -> np.ndarray:
    """sRGB (0..255) -> CIE L*a*b* (D65)."""
    c = np.asarray(rgb, float) / 255.0
    c = np.where(c > 0.04045, ((c + 0.055) / 1.055) ** 2.4, c / 12.92)
    m = np.array([[0.4124, 0.3576, 0.1805], [0.2126, 0.7152, 0.0722], [0.0193, 0.1192, 0.9505]])
    xyz = m @ c / np.array([0.95047, 1.0, 1.08883])
    f = np.where(xyz > 0.008856, np.cbrt(xyz), 7.787 * xyz + 16 / 116)
    return np.array([116 * f[1] - 16, 500 * (f[0] - f[1]), 200 * (f[1] - f[2])])


def _delta_e(a, b) -> float:
    return float(np.linalg.norm(_lab(a) - _lab(b)))


def test_every_line_and_map_colour_stands_out_from_the_background():
    colours = dict(categorical())
    colours.update({f"{name} {k}": c for name, anchors in MAPS.items() for k, c in enumerate(anchors)})
    close = {k: round(_delta_e(c, SCENE_BACKGROUND), 1) for k, c in colours.items()
             if _delta_e(c, SCENE_BACKGROUND) < MIN_DELTA_E}
    assert not close, close
    # the transparent render taken as RGB is black there: the RDM target line and static doppler vanish
    assert _delta_e(RDM_TARGET, (0, 0, 0)) < MIN_DELTA_E and _delta_e(MAPS["doppler"][2], (0, 0, 0)) < MIN_DELTA_E


def test_flatten_puts_the_transparent_render_on_the_scene_background():
    rgba = np.zeros((4, 4, 4), np.uint8)  # fully transparent, RGB 0 (what a browser's PNG render holds)
    rgba[1, 1] = (*RDM_TARGET, 255)
    rgba[2, 2] = (0, 0, 0, 128)
    out = flatten(rgba)
    assert out.shape == (4, 4, 3) and tuple(out[0, 0]) == SCENE_BACKGROUND
    assert tuple(out[1, 1]) == RDM_TARGET
    assert np.all(np.abs(out[2, 2].astype(int) - 127) <= 1)  # half way from black to white
    rgb = np.full((2, 2, 3), 7, np.uint8)
    assert np.array_equal(flatten(rgb), rgb)
    with pytest.raises(ValueError, match="render"):
        flatten(np.zeros((4, 4)))


def _render(size: int = 256) -> np.ndarray:
    """A transparent render with one near-black RDM-target line across it."""
    img = np.zeros((size, size, 4), np.uint8)
    img[size // 2 - 1: size // 2 + 2, 20:-20] = (*RDM_TARGET, 255)
    return img


def _texts(fig) -> list[str]:
    return [t.get_text() for t in fig.texts] + [t.get_text() for ax in fig.axes for t in ax.texts]


def test_the_figure_has_the_legend_and_the_stamp():
    entries = legend_entries(["radar", "labels", "pred_boxes", "rdm"], {"radar": "doppler"})
    stamp = ViewStamp("demo", 12, 200, 3.4, "demo.pt", exported=0.0)
    fig = view_figure(_render(), entries, stamp)
    texts = _texts(fig)
    assert "Legend" in texts
    for e in entries:
        assert e.title in texts
        for name, _ in e.swatches:
            assert name in texts
        if e.bar is not None:
            assert e.bar[1] in texts and e.bar[2] in texts
    assert stamp.text() in texts
    assert "frame 12 of 200" in stamp.text() and "t = 3.40 s" in stamp.text() and "demo.pt" in stamp.text()


def test_the_png_shows_the_line_the_swatches_and_no_black_background():
    import matplotlib.image as mpimg

    entries = legend_entries(["pred_boxes", "rdm"])
    png = view_png(_render(), entries, ViewStamp("demo", 0, 10, 0.0))
    img = (mpimg.imread(io.BytesIO(png))[..., :3] * 255).round().astype(int)
    h, w = img.shape[:2]
    assert h == 256 + 40 and w > 256 + 200  # the render, a legend column beside it and the stamp below
    render = img[:256, :256]
    assert np.all(render[5, 5] == SCENE_BACKGROUND)  # where the scene drew nothing
    assert np.all(render[128, 128] == RDM_TARGET)  # the near-black line is there, on white
    legend = img[:, 256:]
    assert np.any(np.all(legend == PRED_VEHICLE, axis=-1))  # a filled swatch in the palette's colour
    assert np.any(np.all(legend == RDM_TARGET, axis=-1))


class _Layer:
    def __init__(self, name, visible=True, color_by=None):
        self.name, self.visible, self.color_by = name, visible, color_by


def test_export_writes_the_figure_of_the_layers_shown(tmp_path):
    layers = [_Layer("radar", color_by="doppler"), _Layer("labels", visible=False), _Layer("rdm")]
    params = SimpleNamespace(checkpoint="/models/demo.pt", inference=True)
    app = SimpleNamespace(layers=layers, pipeline=SimpleNamespace(seq=SimpleNamespace(times=np.arange(100.0, 110.0, 0.5))),
                          session=SimpleNamespace(name="demo", reports_dir=Path(tmp_path) / "reports"),
                          last_result=SimpleNamespace(index=4, t=102.0, params=params))
    downloads = []
    client = SimpleNamespace(get_render=lambda h, w, transport_format: _render(h),
                             send_file_download=lambda name, data: downloads.append((name, data)))
    panel = object.__new__(ViewsPanel)
    panel.app, panel.gui_status = app, SimpleNamespace(content="")
    out = panel.export(client, size=128)
    assert out is not None and out.parent == tmp_path / "reports" and out.name.startswith("view_frame0004_")
    assert downloads and downloads[0][1] == out.read_bytes()
    stamp = panel.stamp(app.last_result)
    assert (stamp.session, stamp.frame, stamp.frames, stamp.t_s, stamp.checkpoint) == ("demo", 4, 20, 2.0, "demo.pt")
    assert [e.layer for e in shown_entries(layers)] == ["radar", "rdm"]  # what the legend panel lists too
    import matplotlib.image as mpimg

    img = mpimg.imread(io.BytesIO(out.read_bytes()))
    assert img.shape[1] > 128 + 200 and "saved" in panel.gui_status.content
