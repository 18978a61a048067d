"""Evidence panel: why a threshold move changes what it changes, for the frame on screen.

* RCS of the accumulation (every detection before the cut) with the cutoff marked, the share inside
  labels drawn over it, and per class how many detections inside labels the cutoff removes;
* detections per label (labels within the filter range) with the minimum marked, and how many fall
  below it;
* the p_occ histogram of the frame with the RDM threshold marked.

Numbers from ``core.sweep.evidence``; recomputed only when the frame or the parameters it shows change.
"""

from __future__ import annotations

import json

import numpy as np
import viser

from core.sweep.evidence import count_evidence, p_occ_evidence, points_in_labels, rcs_evidence
from core.types import CLASS_NAMES, Boxes
from radarviz.panels.wide import WIDE_PLOT_HEIGHT, WideModal

__all__ = ["EvidencePanel", "frame_evidence"]

_TITLES = {"rcs": "**RCS of the accumulation** (dBsm; cutoff dashed)",
           "count": "**Radar detections per label** (within the filter range; minimum dashed)",
           "p_occ": "**p_occ of this frame** (RDM threshold dashed)"}  # markdown


def frame_evidence(r) -> dict:
    """{"rcs", "count", "p_occ" (None without inference)} for one FrameResult."""
    return {**_label_evidence(r), "p_occ": _p_occ_evidence(r)}


def _label_evidence(r) -> dict:
    """{"rcs", "count"}: what the RCS cut and the label minimum do in this frame."""
    c = r.params.config
    moved = r.prop.boxes_moved if r.prop is not None else Boxes.empty()
    valid = np.ones(len(moved), bool) if r.prop is None else np.asarray(r.prop.reason) <= 2  # kept/too few/far
    pts = r.radar_all
    lc = points_in_labels(np.asarray(pts.xyz)[:, :2], moved.select(valid), margin_m=c.labels.box_margin_m)
    rcs = rcs_evidence(np.asarray(pts.rcs), lc, c.accum.rcs_min_dbsm)
    if r.prop is not None:
        mv = moved.select(valid)
        dist = np.hypot(np.asarray(mv.center)[:, 0], np.asarray(mv.center)[:, 1])
        count = count_evidence(np.asarray(r.prop.radar_count)[valid], dist, c.labels.min_radar_points,
                               c.labels.filter_range_m)
    else:
        count = count_evidence(np.zeros(0), np.zeros(0), c.labels.min_radar_points, c.labels.filter_range_m)
    return {"rcs": rcs, "count": count}


def _p_occ_evidence(r) -> dict | None:
    return None if r.net is None else p_occ_evidence(r.net.p_occ, r.params.config.model.p_occ)


class _PlainFigure:
    """A figure built from plain JSON types, for viser's ``figure =`` (which only calls ``to_json``):
    the JSON is ``json.dumps`` of the spec, and a ``go.Figure`` of it is made only for a reader of
    ``.layout`` / ``.data`` (tests). Building and serialising every chart through plotly's validators,
    deep copies and encoder (``add_vline`` in particular) cost ~40 ms a chart on every frame change."""

    def __init__(self, spec: dict) -> None:
        self._spec = spec
        self._fig = None

    def __getattr__(self, name: str):
        if name.startswith("_"):
            raise AttributeError(name)
        if self._fig is None:
            import plotly.graph_objects as go

            self._fig = go.Figure(data=self._spec["data"], layout=self._spec["layout"])
        return getattr(self._fig, name)

    def to_json(self) -> str:
        return json.dumps(self._spec)

    def resized(self, height: int) -> "_PlainFigure":
        """The same chart ``height`` px high (for a wide modal)."""
        return _PlainFigure({"data": self._spec["data"], "layout": {**self._spec["layout"], "height": int(height)}})


def _bar_figure(edges, series: dict, marker: float, marker_name: str, x_title: str) -> _PlainFigure:
    """Overlaid bars per series over histogram ``edges`` with a dashed red vertical line at ``marker``."""
    e = np.asarray(edges, np.float64)
    centres = (0.5 * (e[:-1] + e[1:])).tolist()
    width = float(e[1] - e[0])
    data = [{"type": "bar", "x": centres, "y": np.asarray(counts).tolist(), "name": name, "width": width}
            for name, counts in series.items()]
    x = float(marker)
    layout = {"barmode": "overlay", "height": 220, "margin": {"l": 40, "r": 10, "t": 20, "b": 35},
              "xaxis": {"title": {"text": x_title}}, "legend": {"orientation": "h"},
              "shapes": [{"type": "line", "x0": x, "x1": x, "xref": "x", "y0": 0, "y1": 1, "yref": "y domain",
                          "line": {"color": "red", "dash": "dash"}}],
              "annotations": [{"x": x, "xref": "x", "y": 1, "yref": "y domain", "text": marker_name,
                               "showarrow": False, "xanchor": "left", "yanchor": "top"}]}
    return _PlainFigure({"data": data, "layout": layout})


class EvidencePanel:
    def __init__(self, app) -> None:
        import plotly.graph_objects as go

        self.app = app
        gui = app.server.gui
        with gui.add_folder("Evidence"):
            self.gui_wide = gui.add_button("Open histograms wide", icon=viser.Icon.ARROWS_MAXIMIZE)
            gui.add_markdown(_TITLES["rcs"])
            self.gui_rcs = gui.add_plotly(go.Figure(), aspect=1.6)
            self.gui_rcs_text = gui.add_markdown("")
            gui.add_markdown(_TITLES["count"])
            self.gui_count = gui.add_plotly(go.Figure(), aspect=1.6)
            self.gui_count_text = gui.add_markdown("")
            gui.add_markdown(_TITLES["p_occ"])
            self.gui_p_occ = gui.add_plotly(go.Figure(), aspect=1.6)
        self._key = None
        self._occ_key = None
        self.evidence: dict | None = None
        self.markers: dict[str, float] = {}
        self.figures: dict[str, _PlainFigure] = {}  # "rcs", "count", "p_occ": the charts shown
        self.wide = WideModal("rv-evidence")
        self.gui_wide.on_click(lambda e: self.open_wide(getattr(e, "client", None)))

    def open_wide(self, client) -> None:
        """The frame's histograms, each as wide as the window and taller, with their captions."""
        texts = {"rcs": self.gui_rcs_text.content, "count": self.gui_count_text.content, "p_occ": ""}

        def build(gui) -> None:
            for key, title in _TITLES.items():
                gui.add_markdown(title)
                fig = self.figures.get(key)
                if fig is None:
                    gui.add_markdown("(nothing to show: no network output or no labels)")
                    continue
                gui.add_plotly(fig.resized(WIDE_PLOT_HEIGHT), aspect=2.6)
                if texts[key]:
                    gui.add_markdown(texts[key])
        self.wide.open(client, f"Evidence of frame {self._key[0] if self._key else 0}", build)

    def update(self, r) -> None:
        """Redraw the charts whose inputs changed: a p_occ move redraws only the p_occ chart."""
        c = r.params.config
        key = (r.index, c.accum, c.labels, id(r.prop))
        if key != self._key:
            self._key = key
            self._show_labels(_label_evidence(r), c)
        occ_key = (r.index, c.model.p_occ, id(r.net))
        if occ_key != self._occ_key:
            self._occ_key = occ_key
            po = _p_occ_evidence(r)
            self.evidence = {**(self.evidence or {}), "p_occ": po}
            self.markers.pop("p_occ", None)
            if po is not None:
                self.markers["p_occ"] = po["threshold"]
                self.gui_p_occ.figure = self.figures["p_occ"] = _bar_figure(
                    po["edges"], {"cells": po["counts"]}, po["threshold"], f"{po['threshold']:g}", "p_occ")
            else:
                self.figures.pop("p_occ", None)

    def _show_labels(self, ev: dict, c) -> None:
        self.evidence = {**(self.evidence or {}), **ev}
        rc = ev["rcs"]
        self.markers.update(rcs=rc["cutoff"], count=float(ev["count"]["min"]))
        self.gui_rcs.figure = self.figures["rcs"] = _bar_figure(rc["edges"], {"all": rc["counts"], "inside labels": rc["counts_in_labels"]},
                                          rc["cutoff"], f"{rc['cutoff']:g}", "RCS (dBsm)")
        per = ", ".join(f"{k} {rc['removed_in_labels'][k]}" for k in CLASS_NAMES)
        self.gui_rcs_text.content = (f"the cut at {rc['cutoff']:g} dBsm removes {rc['removed']} of "
                                     f"{int(rc['counts'].sum())} detections; inside labels: {per}")
        cn = ev["count"]
        self.gui_count.figure = self.figures["count"] = _bar_figure(cn["edges"], {"labels": cn["counts"]}, cn["min"] - 0.5,
                                            f"min {cn['min']}", "detections inside the label")
        self.gui_count_text.content = (f"{cn['below']} of {cn['within']} labels within "
                                       f"{c.labels.filter_range_m:g} m have fewer than {cn['min']} "
                                       f"(dropped); {cn['beyond']} beyond are kept")
