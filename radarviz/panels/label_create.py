"""Boxes from scratch and by hand: "Fit to points" and the nudge buttons of the labelling panel.

A box is placed by a click on the ground ("Add box on click", :mod:`radarviz.panels.label_scene`);
"Fit to points" then fits the selected box to the LiDAR points around it (the radar detections when the
session has no LiDAR) within *Search radius (m)* by :func:`core.labels.fit.fit_box`: yaw and footprint
from a minimum-area rectangle (or the L-shape of two seen faces), height from the points, ground returns
and other objects in the radius left out, a side of which only one face is seen grown to the class's
default size away from the ego. The fit is one journal
record (a ``pose`` with its ``size``), undone like any edit; a refusal (no points, only ground) says why.

Nudge buttons sit beside the numeric fields (viser orders GUI elements by ``order``): x and y by
0.1 m, yaw by 1 degree, length / width / height by 0.1 m; each press is one edit of the selected box
(or its whole track, as *Apply to* says).

The panel takes the app and the :class:`radarviz.panels.labels.LabelsPanel` as parameters and uses
``app.server``, ``app.pipeline``, ``app.last_result`` and the labels panel's public methods only.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import viser

from core.labels.fit import FitError, fit_box
from radarviz.labelling.journal import LabelStore
from radarviz.panels.label_scene import DEFAULT_SIZE

__all__ = ["LabelCreatePanel", "NUDGE_M", "NUDGE_DEG", "FIT_RADIUS_M", "points_for_fit"]

NUDGE_M = 0.1  # one nudge of x, y, length, width or height (m)
NUDGE_DEG = 1.0  # one nudge of the yaw (degrees)
FIT_RADIUS_M = 4.0  # default search radius: a van's half-length (3 m) plus a metre for a rough placement
STEPS = {"x": NUDGE_M, "y": NUDGE_M, "yaw": NUDGE_DEG, "l": NUDGE_M, "w": NUDGE_M, "h": NUDGE_M}


def points_for_fit(app: Any, frame: int) -> tuple[np.ndarray, str]:
    """(points (N,3) in the rig frame of ``frame``, "lidar" | "radar"): the frame's LiDAR sweep, or the
    accumulated radar detections of the last drawn result when the sweep is missing or empty."""
    f = app.pipeline.frame(frame)
    lidar = getattr(f, "lidar", None)
    if lidar is not None and len(lidar.xyz):
        return np.asarray(lidar.xyz, np.float64), "lidar"
    r = app.last_result
    if r is not None and r.index == frame and len(r.radar.xyz):
        return np.asarray(r.radar.xyz, np.float64), "radar"
    return np.zeros((0, 3)), "radar"


class LabelCreatePanel:
    """Fit to points and the nudges; ``labels`` is the LabelsPanel (selection, fields, commit)."""

    def __init__(self, app: Any, store: LabelStore, labels: Any) -> None:
        self.app, self.store, self.labels = app, store, labels
        gui = app.server.gui
        self.nudges: dict[str, Any] = {}
        fields = labels.field_handles()
        for name, step in STEPS.items():
            unit = "°" if name == "yaw" else " m"
            h = gui.add_button_group(f"{fields[name].label} ±", (f"-{step:g}{unit}", f"+{step:g}{unit}"),
                                     order=fields[name].order + 0.5,
                                     hint=f"move the selected box by {step:g}{unit}")
            h.on_click(lambda e, n=name: self.nudge(n, -1 if str(e.target.value).startswith("-") else 1, e))
            self.nudges[name] = h
        self.num_radius = gui.add_number("Search radius (m)", FIT_RADIUS_M, min=0.5, max=20.0, step=0.5,
                                         order=labels.btn_apply.order - 0.6,
                                         hint="points this far (bird's-eye) from the box centre are fitted")
        self.btn_fit = gui.add_button("Fit to points", icon=viser.Icon.BOX_MODEL, order=labels.btn_apply.order - 0.5,
                                      hint="yaw, footprint and height of the selected box from the points around it")
        self.btn_fit.on_click(lambda e: self.fit(e))
        self.last_fit: Any = None  # core.labels.fit.BoxFit of the last fit (tests, status)
        if store.readonly:  # the journal cannot be written (button groups cannot be disabled: hidden)
            self.btn_fit.disabled = True
            for h in self.nudges.values():
                h.visible = False

    def _selected_box(self, event: Any):
        key, frame = self.labels.selected, self.labels.frame
        if key is None:
            self.labels.error(event, "select a label first (click a box, or add one on the ground)")
            return None
        cur = self.store.corrected(frame)
        j = cur.index_of(key)
        if j is None:
            self.labels.error(event, f"label {key} is not on frame {frame}")
            return None
        return frame, key, cur.boxes, j

    def nudge(self, name: str, sign: int, event: Any = None) -> None:
        """Move / turn / resize the selected box by one step (STEPS) in direction ``sign`` (+1 / -1)."""
        hit = self._selected_box(event)
        if hit is None:
            return
        frame, key, b, j = hit
        scope = self.labels.scope()
        step = sign * STEPS[name]
        if name in ("l", "w", "h"):
            size = b.size[j].astype(np.float64).copy()
            size["lwh".index(name)] = max(size["lwh".index(name)] + step, 0.05)
            self.labels.commit(event, lambda m: m.make_size(frame, key, size, scope))
            return
        c = b.center[j].astype(np.float64).copy()
        yaw = float(b.yaw[j])
        if name == "yaw":
            yaw += math.radians(step)
        else:
            c["xy".index(name)] += step
        self.labels.commit(event, lambda m: m.make_pose(frame, key, c, yaw, scope))

    def fit(self, event: Any = None) -> None:
        """Fit the selected box to the points within the search radius (one journal record)."""
        hit = self._selected_box(event)
        if hit is None:
            return
        frame, key, b, j = hit
        pts, kind = points_for_fit(self.app, frame)
        radius = float(self.num_radius.value or 0.0)
        try:
            f = fit_box(pts, b.center[j, :2], radius, ground="estimate" if kind == "lidar" else None,
                        yaw_hint=float(b.yaw[j]), default_height=float(b.size[j, 2]),
                        prior_size=DEFAULT_SIZE.get(int(b.label[j])))  # one face seen: grow to the class's size
        except FitError as err:
            self.labels.error(event, f"cannot fit to the {kind} points: {err}")
            return
        self.last_fit = f
        self.labels.commit(event, lambda m: m.make_pose(frame, key, f.center, f.yaw, "box", size=f.size))
