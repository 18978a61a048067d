"""Evidence panel: why a threshold move changes what it changes, for the frame on screen.

* RCS of the accumulation (every detection before the cut) with the cutoff marked, the share inside
  labels drawn over it, and per class how many detections inside labels the cutoff removes;
* detections per label (labels within the filter range) with the minimum marked, and how many fall
  below it;
* the p_occ histogram of the frame with the RDM threshold marked.

Numbers from ``core.sweep.evidence``; recomputed only when the frame or the parameters it shows change.
"""

from __future__ import annotations

import numpy as np

from core.sweep.evidence import count_evidence, p_occ_evidence, points_in_labels, rcs_evidence
from core.types import CLASS_NAMES, Boxes

__all__ = ["EvidencePanel", "frame_evidence"]


def frame_evidence(r) -> dict:
    """{"rcs", "count", "p_occ" (None without inference)} for one FrameResult."""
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
    p_occ = None if r.net is None else p_occ_evidence(r.net.p_occ, c.model.p_occ)
    return {"rcs": rcs, "count": count, "p_occ": p_occ}


def _bar_figure(edges, series: dict, marker: float, marker_name: str, x_title: str):
    import plotly.graph_objects as go

    centres = 0.5 * (np.asarray(edges[:-1]) + np.asarray(edges[1:]))
    fig = go.Figure()
    for name, counts in series.items():
        fig.add_trace(go.Bar(x=centres, y=np.asarray(counts).tolist(), name=name, width=float(edges[1] - edges[0])))
    fig.add_vline(x=marker, line_color="red", line_dash="dash", annotation_text=marker_name)
    fig.update_layout(barmode="overlay", height=220, margin={"l": 40, "r": 10, "t": 20, "b": 35},
                      xaxis_title=x_title, legend={"orientation": "h"})
    return fig


class EvidencePanel:
    def __init__(self, app) -> None:
        import plotly.graph_objects as go

        self.app = app
        gui = app.server.gui
        with gui.add_folder("Evidence"):
            gui.add_markdown("**RCS of the accumulation** (dBsm; cutoff dashed)")
            self.gui_rcs = gui.add_plotly(go.Figure(), aspect=1.6)
            self.gui_rcs_text = gui.add_markdown("")
            gui.add_markdown("**Radar detections per label** (within the filter range; minimum dashed)")
            self.gui_count = gui.add_plotly(go.Figure(), aspect=1.6)
            self.gui_count_text = gui.add_markdown("")
            gui.add_markdown("**p_occ of this frame** (RDM threshold dashed)")
            self.gui_p_occ = gui.add_plotly(go.Figure(), aspect=1.6)
        self._key = None
        self.evidence: dict | None = None
        self.markers: dict[str, float] = {}

    def update(self, r) -> None:
        c = r.params.config
        key = (r.index, c.accum, c.labels, c.model.p_occ, id(r.net), id(r.prop))
        if key == self._key:
            return
        self._key = key
        ev = frame_evidence(r)
        self.evidence = ev
        rc = ev["rcs"]
        self.markers = {"rcs": rc["cutoff"], "count": float(ev["count"]["min"])}
        self.gui_rcs.figure = _bar_figure(rc["edges"], {"all": rc["counts"], "inside labels": rc["counts_in_labels"]},
                                          rc["cutoff"], f"{rc['cutoff']:g}", "RCS (dBsm)")
        per = ", ".join(f"{k} {rc['removed_in_labels'][k]}" for k in CLASS_NAMES)
        self.gui_rcs_text.content = (f"the cut at {rc['cutoff']:g} dBsm removes {rc['removed']} of "
                                     f"{int(rc['counts'].sum())} detections; inside labels: {per}")
        cn = ev["count"]
        self.gui_count.figure = _bar_figure(cn["edges"], {"labels": cn["counts"]}, cn["min"] - 0.5,
                                            f"min {cn['min']}", "detections inside the label")
        self.gui_count_text.content = (f"{cn['below']} of {cn['within']} labels within "
                                       f"{c.labels.filter_range_m:g} m have fewer than {cn['min']} "
                                       f"(dropped); {cn['beyond']} beyond are kept")
        po = ev["p_occ"]
        if po is not None:
            self.markers["p_occ"] = po["threshold"]
            self.gui_p_occ.figure = _bar_figure(po["edges"], {"cells": po["counts"]}, po["threshold"],
                                                f"{po['threshold']:g}", "p_occ")
