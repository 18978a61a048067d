"""The figure "Export view" writes: the browser's render of the view, the legend of the layers shown
(the same entries as the legend above the tabs, :func:`radarviz.colors.legend_entries`) and a stamp
(session, frame, its time, checkpoint, when it was exported), on the scene's own background.

viser's PNG render is RGBA with a *transparent* background; taking its RGB alone gives black there,
on which the near-black RDM target line and the static (near-black) doppler detections vanish. The
render is composited onto :data:`radarviz.colors.SCENE_BACKGROUND` (what the app shows behind the
scene), which every line colour of the palette stands out from (tests/radarviz/test_view_figure.py
checks the table). Swatches get a dark outline, so a white or light-grey key shows too.

GUI-free: matplotlib's object-oriented API on the Agg canvas (no pyplot state, safe on viser's
thread pool).
"""

from __future__ import annotations

import io
import time
from dataclasses import dataclass
from typing import Any

import numpy as np

from radarviz.colors import SCENE_BACKGROUND, LegendEntry, lut

__all__ = ["ViewStamp", "flatten", "legend_picture", "view_figure", "view_png"]

_OUTLINE = (0.25, 0.25, 0.25)  # swatch edges: dark grey, visible around white and black keys alike
_ROW = 0.034  # legend row height (axes fraction)


@dataclass(frozen=True)
class ViewStamp:
    """What the stamp says: the session, the frame (index of count), its time since the sequence's
    first frame (s), the checkpoint ('' without one) and the export time (UTC, seconds since the epoch)."""

    session: str
    frame: int
    frames: int
    t_s: float
    checkpoint: str = ""
    exported: float = 0.0

    def text(self) -> str:
        when = time.strftime("%Y-%m-%d %H:%M:%S UTC", time.gmtime(self.exported or time.time()))
        parts = [self.session or "no session", f"frame {self.frame} of {self.frames}", f"t = {self.t_s:.2f} s"]
        if self.checkpoint:
            parts.append(f"checkpoint {self.checkpoint}")
        return " · ".join(parts) + f" · exported {when}"


def flatten(render: np.ndarray, background: tuple[int, int, int] = SCENE_BACKGROUND) -> np.ndarray:
    """(H, W, 4) uint8 RGBA (or (H, W, 3) RGB, returned as is) -> (H, W, 3) uint8 composited onto
    ``background`` by its alpha."""
    img = np.asarray(render)
    if img.ndim != 3 or img.shape[2] not in (3, 4):
        raise ValueError(f"a render is (H, W, 3|4), got {img.shape}")
    if img.shape[2] == 3:
        return img.astype(np.uint8)
    a = img[..., 3:4].astype(np.float32) / 255.0
    out = img[..., :3].astype(np.float32) * a + np.asarray(background, np.float32) * (1.0 - a)
    return np.clip(np.rint(out), 0, 255).astype(np.uint8)


def _rows(entries: list[LegendEntry]) -> float:
    """How many rows :func:`_legend` draws for ``entries`` (a layer's title takes 1.4)."""
    return 1 + sum(1.4 + (e.bar is not None) + len(e.swatches) for e in entries) + (0 if entries else 1)


def _legend(ax: Any, entries: list[LegendEntry], row: float = _ROW) -> None:
    """The legend rows, top down, ``row`` (axes fraction) apart: a title per layer, then its swatches
    or colour bar."""
    from matplotlib.patches import Rectangle

    ax.set_axis_off()
    ax.set_xlim(0, 1)
    ax.set_ylim(0, 1)
    y = 1.0 - row
    ax.text(0.0, y, "Legend", fontsize=11, fontweight="bold", va="center")
    if not entries:
        ax.text(0.0, y - row, "no layer shown", fontsize=9, va="center", color="0.4")
    for e in entries:
        y -= 1.4 * row
        ax.text(0.0, y, e.title, fontsize=9.5, fontweight="bold", va="center")
        if e.bar is not None:
            y -= row
            cmap, lo, hi = e.bar
            ax.imshow(lut(cmap)[None], extent=(0.32, 0.72, y - 0.35 * row, y + 0.35 * row), aspect="auto",
                      interpolation="nearest", zorder=1)
            ax.add_patch(Rectangle((0.32, y - 0.35 * row), 0.40, 0.7 * row, fill=False, edgecolor=_OUTLINE,
                                   linewidth=0.8, zorder=2))
            ax.text(0.30, y, lo, fontsize=8.5, va="center", ha="right")
            ax.text(0.74, y, hi, fontsize=8.5, va="center", ha="left")
        for name, rgb in e.swatches:
            y -= row
            ax.add_patch(Rectangle((0.04, y - 0.3 * row), 0.07, 0.6 * row, facecolor=np.asarray(rgb) / 255.0,
                                   edgecolor=_OUTLINE, linewidth=0.8))
            ax.text(0.14, y, name, fontsize=8.5, va="center")
    ax.set_ylim(min(0.0, y - row), 1)  # a long legend grows downwards rather than leaving the axes


def legend_picture(entries: list[LegendEntry], *, width_px: int = 300, row_px: int = 22) -> np.ndarray:
    """(H, W, 3) uint8: the legend alone on the scene background, framed (the static demo draws it
    into the scene, where no GUI is recorded)."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    rows = _rows(entries) + 0.6
    h = int(round(rows * row_px)) + 8
    fig = Figure(figsize=(width_px / 100, h / 100), dpi=100, facecolor=np.asarray(SCENE_BACKGROUND) / 255.0,
                 edgecolor=_OUTLINE, linewidth=2)
    ax = fig.add_axes((0.05, 4 / h, 0.93, 1 - 8 / h))
    _legend(ax, entries, row=1.0 / rows)
    canvas = FigureCanvasAgg(fig)
    canvas.draw()
    return np.asarray(canvas.buffer_rgba())[..., :3].copy()


def view_figure(render: np.ndarray, entries: list[LegendEntry], stamp: ViewStamp | str, *,
                dpi: int = 100) -> Any:
    """A matplotlib Figure: the render (flattened onto the scene background) on the left, the legend
    on the right, the stamp along the bottom."""
    from matplotlib.figure import Figure

    img = flatten(render)
    h, w = img.shape[:2]
    legend_w = max(280, w // 3)
    bg = np.asarray(SCENE_BACKGROUND) / 255.0
    fig = Figure(figsize=((w + legend_w) / dpi, (h + 40) / dpi), dpi=dpi, facecolor=bg)
    ax = fig.add_axes((0.0, 40 / (h + 40), w / (w + legend_w), h / (h + 40)))
    ax.imshow(img, interpolation="nearest")
    ax.set_axis_off()
    lg = fig.add_axes((w / (w + legend_w) + 0.01, 40 / (h + 40), legend_w / (w + legend_w) - 0.02, h / (h + 40)),
                      facecolor=bg)
    _legend(lg, entries)
    text = stamp.text() if isinstance(stamp, ViewStamp) else str(stamp)
    fig.text(0.01, 20 / (h + 40), text, fontsize=10, va="center", ha="left", color="0.1")
    return fig


def view_png(render: np.ndarray, entries: list[LegendEntry], stamp: ViewStamp | str) -> bytes:
    """:func:`view_figure` as PNG bytes."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg

    fig = view_figure(render, entries, stamp)
    FigureCanvasAgg(fig)
    buf = io.BytesIO()
    fig.savefig(buf, format="png", facecolor=fig.get_facecolor())
    return buf.getvalue()
