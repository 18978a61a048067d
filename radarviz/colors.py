"""The app's one colour language: every colour the view, the panels, the polar view and the plots use
for a *meaning* is named here once, as uint8 RGB.

Categorical colours (one hue each, none used for two meanings):

  label boxes by propagation result   ``LABEL_STATES``  kept · too few detections · beyond filter range
                                                        (kept) · ignored · invalid · edited
  predicted boxes by class            ``PRED_CLASSES``  vehicle · pedestrian · cyclist
  radial distance map                 ``RDM_TARGET`` (from the free-space target) and ``RDM_PRED``
                                      (from p_occ at the threshold)
  the selected box                    ``SELECTED``
  checkpoint B (compared with A)      ``COMPARE_B``: its boxes dashed, its RDM a dashed line, in an
                                      olive gold that no other meaning uses
  plots: run A against run B          ``PLOT_A``, ``PLOT_B`` (and ``PLOT_SERIES`` for more lines)

Continuous maps (``MAPS``, sampled by :func:`colormap`): ``DOPPLER_MAP`` is diverging around 0 m/s,
indigo to a near-black centre to chartreuse, hues that no class or label state uses (so an approaching
detection never reads as a predicted vehicle, nor a static one as an ignored label), and static
detections stay visible on the white background and on every ground raster; ``P_OCC_MAP`` is the paper's red-to-yellow occupancy probability.

:func:`legend_entries` says what the legend shows for a set of visible layers; panels and plots call
:func:`css` for a colour in HTML / plotly.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Iterable, Mapping

import numpy as np

__all__ = ["RGB", "LABEL_KEPT", "LABEL_TOO_FEW", "LABEL_BEYOND", "LABEL_IGNORED", "LABEL_INVALID", "LABEL_EDITED",
           "LABEL_STATES", "REASON_COLORS", "REASON_NAMES", "PRED_VEHICLE", "PRED_PEDESTRIAN", "PRED_CYCLIST",
           "PRED_CLASSES", "CLASS_COLORS", "RDM_TARGET", "RDM_PRED", "SELECTED", "COMPARE_B", "PLOT_A", "PLOT_B", "PLOT_SERIES",
           "RADAR_PLAIN", "CUT_GREY", "LIDAR_GROUND", "LIDAR_OBJECT", "DOPPLER_MAP", "DOPPLER_RANGE_MS", "P_OCC_MAP", "MAPS", "FREESPACE_STATES",
           "FREESPACE_COLORS", "SENSOR_COLORS", "LegendEntry", "legend_entries", "lut", "colormap", "css",
           "gradient_css", "categorical", "SCENE_BACKGROUND"]

RGB = tuple[int, int, int]

# -- the scene's background: viser's (white); points and lines fade towards it, and "Export view"
# composites the browser's transparent render onto it. Every line colour below stands out from it
# (tests/radarviz/test_view_figure.py: at least 25 CIE76 delta-E; on black the RDM target is 9).
SCENE_BACKGROUND: RGB = (255, 255, 255)

# -- label boxes by propagation result (index = core.labels.Reason code; edited is the app's own) -----
LABEL_KEPT: RGB = (0, 150, 60)  # green
LABEL_TOO_FEW: RGB = (215, 25, 28)  # red: dropped, fewer radar detections than the minimum
LABEL_BEYOND: RGB = (235, 130, 0)  # orange: beyond the filter range, kept unchecked
LABEL_IGNORED: RGB = (165, 165, 165)  # light grey
LABEL_INVALID: RGB = (120, 75, 35)  # brown: degenerate box
LABEL_EDITED: RGB = (120, 190, 0)  # lime: changed in the app (journal)
LABEL_STATES: dict[str, RGB] = {"kept": LABEL_KEPT, "too few detections": LABEL_TOO_FEW,
                                "beyond range (kept)": LABEL_BEYOND, "ignored": LABEL_IGNORED,
                                "invalid": LABEL_INVALID, "edited": LABEL_EDITED}
REASON_NAMES = ("kept", "too few detections", "beyond range (kept)", "ignored", "invalid")  # by Reason code
REASON_COLORS = np.array([LABEL_STATES[n] for n in REASON_NAMES], np.uint8)  # (5,3) by Reason code

# -- predicted boxes by class (index = class id) --------------------------------------------------------
PRED_VEHICLE: RGB = (30, 90, 235)  # blue
PRED_PEDESTRIAN: RGB = (150, 50, 210)  # violet
PRED_CYCLIST: RGB = (0, 165, 175)  # teal
PRED_CLASSES: dict[str, RGB] = {"vehicle": PRED_VEHICLE, "pedestrian": PRED_PEDESTRIAN, "cyclist": PRED_CYCLIST}
CLASS_COLORS = np.array(list(PRED_CLASSES.values()), np.uint8)  # (3,3) by class id

# -- radial distance map, selection, radar ----------------------------------------------------------------
RDM_TARGET: RGB = (25, 25, 25)  # near black: the boundary the free-space target gives
RDM_PRED: RGB = (235, 0, 140)  # deep pink: the boundary p_occ gives at the threshold
SELECTED: RGB = (255, 0, 255)  # magenta, on the selected box only
COMPARE_B: RGB = (170, 150, 30)  # olive gold, dashed: checkpoint B's boxes and RDM (radarviz.layers.compare)
RADAR_PLAIN: RGB = (95, 95, 95)  # radar points in one colour
CUT_GREY: RGB = (205, 205, 205)  # detections removed by the RCS cut, when shown
LIDAR_GROUND: RGB = (150, 110, 60)  # LiDAR coloured by the ground mask
LIDAR_OBJECT: RGB = (30, 30, 200)

# -- plots ------------------------------------------------------------------------------------------------
PLOT_A: RGB = PRED_VEHICLE  # the run in use / the reference
PLOT_B: RGB = LABEL_BEYOND  # the run compared against it
PLOT_SERIES: tuple[RGB, ...] = (PRED_VEHICLE, LABEL_BEYOND, LABEL_KEPT, PRED_PEDESTRIAN, RDM_PRED, PRED_CYCLIST,
                                LABEL_INVALID, LABEL_IGNORED)

# -- free-space target states (the paper's Fig. 2), index = state code ------------------------------------
FREESPACE_STATES: dict[str, RGB] = {"free": (0, 0, 0), "occupied": (255, 255, 255), "unobserved": (200, 200, 200),
                                    "partially observed": (90, 90, 90)}
FREESPACE_COLORS = np.array(list(FREESPACE_STATES.values()), np.uint8)
SENSOR_COLORS = np.array([(228, 26, 28), (55, 126, 184), (77, 175, 74), (152, 78, 163), (255, 127, 0),
                          (166, 86, 40), (247, 129, 191), (0, 170, 170), (120, 120, 0), (60, 60, 60)], np.uint8)

# -- continuous maps: anchor colours evenly spaced over [0, 1] ----------------------------------------------
DOPPLER_MAP = "doppler"
DOPPLER_RANGE_MS = (-10.0, 10.0)  # the doppler map's ends, m/s (negative: approaching the sensor)
P_OCC_MAP = "redyellow"
MAPS: dict[str, list[RGB]] = {
    # indigo (approaching) - near black (static) - chartreuse (receding): hues 249 and 107 degrees, at
    # least 20 degrees from every class and label-state hue (the nearest: vehicle blue 222, pedestrian
    # violet 278, edited lime 82, kept green 144), and a dark centre no grey label state uses
    DOPPLER_MAP: [(75, 45, 235), (65, 50, 145), (35, 35, 40), (40, 115, 25), (70, 210, 30)],
    "turbo": [(48, 18, 59), (70, 107, 227), (40, 187, 236), (49, 242, 153), (162, 252, 60),
              (237, 208, 58), (251, 128, 34), (208, 47, 5), (122, 4, 3)],
    "viridis": [(68, 1, 84), (59, 82, 139), (33, 145, 140), (94, 201, 98), (253, 231, 37)],
    P_OCC_MAP: [(128, 0, 0), (220, 20, 0), (255, 120, 0), (255, 200, 0), (255, 255, 80)],  # the paper's p_occ
    "magma": [(0, 0, 4), (81, 18, 124), (183, 55, 121), (252, 137, 97), (252, 253, 191)],
}


def lut(name: str, n: int = 256) -> np.ndarray:
    """(n,3) uint8 table of colour map ``name`` (a key of MAPS)."""
    a = np.asarray(MAPS[name], np.float32)
    x = np.linspace(0, 1, len(a))
    t = np.linspace(0, 1, n)
    return np.stack([np.interp(t, x, a[:, k]) for k in range(3)], 1).astype(np.uint8)


_LUTS: dict[str, np.ndarray] = {}


def colormap(values: np.ndarray, name: str = "turbo", lo: float = 0.0, hi: float = 1.0) -> np.ndarray:
    """values (...) -> RGB (..., 3) uint8, linear over [lo, hi] and clipped."""
    table = _LUTS.get(name)
    if table is None:
        table = _LUTS[name] = lut(name)
    u = np.clip((np.asarray(values, np.float32) - lo) / max(hi - lo, 1e-9), 0, 1)
    return table[(u * 255).astype(np.int32)]


def css(rgb: Iterable[int]) -> str:
    """(r, g, b) -> "#rrggbb"."""
    r, g, b = (int(v) for v in rgb)
    return f"#{r:02x}{g:02x}{b:02x}"


def gradient_css(name: str) -> str:
    """A CSS linear-gradient (left = low end) of colour map ``name``."""
    return "linear-gradient(to right, " + ", ".join(css(c) for c in MAPS[name]) + ")"


def categorical() -> dict[str, RGB]:
    """Every categorical meaning -> its colour (the colours that must stay distinct from each other)."""
    out = {f"label {k}": v for k, v in LABEL_STATES.items()}
    out.update({f"predicted {k}": v for k, v in PRED_CLASSES.items()})
    out.update({"RDM target": RDM_TARGET, "RDM predicted": RDM_PRED, "selected": SELECTED,
                "radar point": RADAR_PLAIN, "checkpoint B": COMPARE_B})
    return out


@dataclass(frozen=True)
class LegendEntry:
    """One layer's key: ``swatches`` (name, RGB) for categorical colours, or ``bar`` (colour map name,
    low-end text, high-end text) for a continuous one."""

    layer: str
    title: str
    swatches: tuple[tuple[str, RGB], ...] = ()
    bar: tuple[str, str, str] | None = None


_TITLES = {"radar": "Radar points", "labels": "Label boxes", "pred_boxes": "Predicted boxes",
           "rdm": "Radial distance map", "freespace": "Free-space target", "occupancy": "Occupancy probability",
           "bev": "BEV raster", "heatmap": "Class heat map", "lidar": "LiDAR", "ego": "Ego vehicle",
           "rings": "Range rings", "compare": "Checkpoint B (dashed)"}
_BEV_BARS = {"doppler": (DOPPLER_MAP, "approaching", "receding"), "elevation": ("viridis", "low", "high"),
             "rcs": ("turbo", "low RCS", "high RCS"), "azimuth": ("turbo", "-π", "π"), "age": ("magma", "new", "old"),
             "count": ("viridis", "1 detection", "many")}


def legend_entries(visible_layers: Iterable[str], modes: Mapping[str, str | None] | None = None
                   ) -> list[LegendEntry]:
    """The legend for the layers shown, in the order given: ``visible_layers`` are layer names (scene
    roots, e.g. "radar", "labels"); ``modes`` the "colour by" choice of each (layer name -> mode; missing
    = the layer's default). Every visible layer gets exactly one entry; hidden ones get none."""
    modes = dict(modes or {})
    out: list[LegendEntry] = []
    for name in visible_layers:
        mode = modes.get(name)
        title = _TITLES.get(name, name)
        if name == "radar":
            if mode == "doppler":
                lo, hi = DOPPLER_RANGE_MS
                out.append(LegendEntry(name, title + " · doppler", bar=(DOPPLER_MAP, f"{lo:g} m/s", f"+{hi:g} m/s")))
            elif mode == "rcs":
                out.append(LegendEntry(name, title + " · RCS", bar=("turbo", "-60 dBsm", "30 dBsm")))
            elif mode == "age":
                out.append(LegendEntry(name, title + " · age", bar=("magma", "old", "new")))
            elif mode == "sensor":
                out.append(LegendEntry(name, title + " · by sensor",
                                       swatches=tuple((f"sensor {k}", tuple(int(v) for v in c))
                                                      for k, c in enumerate(SENSOR_COLORS[:8]))))
            elif mode not in (None, "plain"):  # a recording's own field (RadarPoints.extras), e.g. SNR
                out.append(LegendEntry(name, f"{title} · {mode}", bar=("viridis", "frame's 5th pct", "95th pct")))
            else:
                out.append(LegendEntry(name, title, swatches=(("detection", RADAR_PLAIN),)))
        elif name == "labels":
            if mode == "class":
                out.append(LegendEntry(name, title + " · by class", swatches=tuple(PRED_CLASSES.items())))
            else:
                out.append(LegendEntry(name, title, swatches=tuple(LABEL_STATES.items()) + (("selected", SELECTED),)))
        elif name == "pred_boxes":
            if mode == "score":
                out.append(LegendEntry(name, title + " · score", bar=("turbo", "0", "1")))
            else:
                out.append(LegendEntry(name, title, swatches=tuple(PRED_CLASSES.items())))
        elif name == "rdm":
            out.append(LegendEntry(name, title, swatches=(("target", RDM_TARGET), ("predicted", RDM_PRED))))
        elif name == "compare":
            rows = (("B boxes", COMPARE_B),) + ((("B RDM", COMPARE_B),) if mode == "boxes + RDM" else ())
            out.append(LegendEntry(name, title, swatches=rows))
        elif name == "freespace":
            out.append(LegendEntry(name, title, swatches=tuple(FREESPACE_STATES.items())))
        elif name == "occupancy":
            if mode == "3-class split":
                out.append(LegendEntry(name, title + " · split", swatches=(
                    ("free", FREESPACE_STATES["free"]), ("occupied", FREESPACE_STATES["occupied"]),
                    ("don't know", FREESPACE_STATES["unobserved"]))))
            else:
                out.append(LegendEntry(name, "p_occ", bar=(P_OCC_MAP, "0", "1")))
        elif name == "bev":
            ch = mode or "doppler"
            cmap, lo, hi = _BEV_BARS.get(ch, _BEV_BARS["doppler"])
            out.append(LegendEntry(name, f"{title} · {ch}", bar=(cmap, lo, hi)))
        elif name == "heatmap":
            if mode == "class":
                out.append(LegendEntry(name, title + " · by class", swatches=tuple(PRED_CLASSES.items())))
            else:
                out.append(LegendEntry(name, title, bar=("magma", "0", "1")))
        elif name == "lidar":
            if mode == "ground":
                out.append(LegendEntry(name, title + " · ground", swatches=(("ground", LIDAR_GROUND),
                                                                           ("not ground", LIDAR_OBJECT))))
            else:
                out.append(LegendEntry(name, title + " · height", bar=("viridis", "-1 m", "3 m")))
        else:
            out.append(LegendEntry(name, title))
    return out
