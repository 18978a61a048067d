"""Evaluation report: report.md with tables laid out like the paper's Tables III-VIII and report.json.

A report combines several *runs* (one checkpoint / resolution / precision each); every table has one
column (or, for the free-space tables, one row, as in the paper) per run. A run is a dict:

    {"name": str, "checkpoint": str, "resolution": "800x800", "precision": "fp32", "data": [specs],
     "n_frames": int, "detection": core.metrics.detection.evaluate(...),
     "freespace": core.metrics.freespace.evaluate(...)}

report.json holds every number (NaN written as null); report.md the tables. Records the readers
skipped while the data was read (``meta["skipped"]`` = {"count": N, "messages": [{"message", "count"}]},
see ``core.runio.collect_skips``) are listed in both.
"""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import numpy as np

from core.fsio import atomic_write
from core.types import CLASS_NAMES

__all__ = ["to_jsonable", "render_markdown", "render_skipped", "write_report", "PAPER_OCCUPANCYNET"]

PAPER_OCCUPANCYNET = {"occupied": 0.108, "free": 0.614, "unobserved": 0.593, "miou": 0.439}
"""OccupancyNet on nuScenes as printed in the paper's Table VIII (reference row)."""

_PLURAL = {"vehicle": "vehicles", "pedestrian": "pedestrians", "cyclist": "cyclists"}


def to_jsonable(obj: Any) -> Any:
    """Nested dicts/lists/numpy -> plain JSON values; NaN/inf -> None; dict keys -> str."""
    if isinstance(obj, dict):
        return {str(k): to_jsonable(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [to_jsonable(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return to_jsonable(obj.tolist())
    if isinstance(obj, (np.floating, float)):
        v = float(obj)
        return v if math.isfinite(v) else None
    if isinstance(obj, (np.integer,)):
        return int(obj)
    if isinstance(obj, (np.bool_,)):
        return bool(obj)
    return obj


def _f(v: Any, digits: int = 3, unit: str = "") -> str:
    if v is None or (isinstance(v, float) and not math.isfinite(v)):
        return "–"
    return f"{float(v):.{digits}f}{unit}"


def _table(header: list[str], rows: list[list[str]]) -> list[str]:
    out = ["| " + " | ".join(header) + " |", "|" + "|".join("---" for _ in header) + "|"]
    out += ["| " + " | ".join(r) + " |" for r in rows]
    return out


def _range_label(key: str) -> str:
    a, b = key.split("-")
    return f"{a} – {b} m"


def render_skipped(skipped: dict[str, Any] | None) -> list[str]:
    """Markdown lines listing the skipped records (count and each distinct message with its count)."""
    if skipped is None:
        return []
    n = int(skipped.get("count", 0))
    if n == 0:
        return ["No records were skipped while reading the data.", ""]
    lines = ["## Skipped records", "",
             f"{n} record{'s were' if n > 1 else ' was'} left out while reading the data (where the reference "
             "tool skips them too):", ""]
    for m in skipped.get("messages", []):
        text = str(m.get("message", "")).replace("\n", " ").replace("`", "'")
        k = int(m.get("count", 1))
        lines.append(f"- `{text}`" + (f" ({k} times)" if k > 1 else ""))
    return lines + [""]


def render_markdown(runs: list[dict[str, Any]], title: str = "NVRadarNet evaluation", skipped: dict[str, Any] | None = None) -> str:
    """The report tables as Markdown (one column per run; free-space tables one row per run), with the
    skipped records (``skipped``, see the module docstring) listed after the runs."""
    names = [r["name"] for r in runs]
    lines = [f"# {title}", ""]
    lines += ["Runs:", ""]
    for r in runs:
        data = ", ".join(r.get("data", []))
        lines.append(f"- **{r['name']}**: checkpoint `{r.get('checkpoint', '?')}`, input {r.get('resolution', '?')}"
                     f" x 5, {r.get('precision', 'fp32')}, {r.get('n_frames', '?')} frames of {data}")
    lines.append("")
    lines += render_skipped(skipped)
    det = [r.get("detection") for r in runs]
    if any(d is not None for d in det):
        first = next(d for d in det if d is not None)
        bins = list(next(iter(first["fscore"].values())).keys())
        m = first.get("fscore_match_m", 2.0)
        lines += ["## Obstacle detection F-score by class and range (as paper Tables III and VI)", "",
                  f"Greedy matching by BEV centre distance below {m:g} m; true positives and misses binned by the "
                  "label's distance from the ego, false positives by the prediction's.", ""]
        rows = []
        for c in CLASS_NAMES:
            for b in bins:
                rows.append([_PLURAL[c], _range_label(b)] +
                            [_f(d["fscore"][c][b]) if d else "–" for d in det])
        lines += _table(["Class", "Range"] + [f"F-score, {n}" for n in names], rows) + [""]
        lines += ["## Obstacle detection AP by class (as paper Tables IV and VII)", "",
                  "nuScenes AP: 101-point interpolated precision, min recall = min precision = 0.1, mean over "
                  "centre-distance thresholds 0.5 / 1 / 2 / 4 m.", ""]
        rows = [[_PLURAL[c]] + [_f(d["ap"][c]) if d else "–" for d in det] for c in CLASS_NAMES]
        rows.append(["mean"] + [_f(d.get("map")) if d else "–" for d in det])
        lines += _table(["Class"] + [f"mAP, {n}" for n in names], rows) + [""]
        th = list(next(iter(first["ap_by_threshold"].values())).keys())
        rows = [[_PLURAL[c], f"{float(t):g} m"] + [_f(d["ap_by_threshold"][c][t]) if d else "–" for d in det]
                for c in CLASS_NAMES for t in th]
        lines += ["### AP by matching threshold", ""]
        lines += _table(["Class", "Threshold"] + names, rows) + [""]
        rows = []
        for c in CLASS_NAMES:
            for b in bins:
                cells = []
                for d in det:
                    if not d:
                        cells.append("–")
                        continue
                    k = d["counts"][c][b]
                    cells.append(f"{_f(d['precision'][c][b], 2)} / {_f(d['recall'][c][b], 2)} "
                                 f"({k['tp']}/{k['fp']}/{k['fn']})")
                rows.append([_PLURAL[c], _range_label(b)] + cells)
        lines += ["### Precision / recall by class and range (TP/FP/FN)", ""]
        lines += _table(["Class", "Range"] + names, rows) + [""]
    fs = [r.get("freespace") for r in runs]
    if any(f is not None for f in fs):
        lines += ["## Free-space regression accuracy (as paper Table V)", "",
                  "Free region p_occ < 0.4; accuracy and IoU over observed target cells (free / occupied); "
                  "RDM MAE and IoU against the RDM of the target.", ""]
        rows = [[r["name"], _f(f["accuracy"]), _f(f["iou"]), _f(f["rdm_mae"], 3, " m"), _f(f["rdm_iou"])]
                for r, f in zip(runs, fs) if f]
        lines += _table(["Resolution / model", "Accuracy", "IoU", "RDM MAE", "RDM IoU"], rows) + [""]
        lines += ["## Comparison to OccupancyNet (as paper Table VIII)", "",
                  "Box 0..86 m ahead, ±10 m sideways; occupied p_occ > 0.65, free < 0.35, otherwise unobserved. "
                  "The OccupancyNet row is the paper's number on nuScenes, for reference only.", ""]
        rows = [["OccupancyNet (paper, nuScenes)"] + [_f(PAPER_OCCUPANCYNET[k])
                                                      for k in ("occupied", "free", "unobserved", "miou")]]
        rows += [[f"Ours @ {r['name']}"] + [_f(f["occnet"][k]) for k in ("occupied", "free", "unobserved", "miou")]
                 for r, f in zip(runs, fs) if f]
        lines += _table(["Method", "Occupied", "Free", "Unobs.", "mIoU"], rows) + [""]
    return "\n".join(lines)


def write_report(out_dir: str | Path, runs: list[dict[str, Any]], *, plots: bool = True, meta: dict[str, Any] | None = None) -> list[Path]:
    """Write report.json, report.md and (plots=True) the PNGs into an existing folder; returns the files."""
    out = Path(out_dir)
    files = []
    payload = {"format": "radarviz-report-1", **(meta or {}), "runs": runs}
    atomic_write(out / "report.json", json.dumps(to_jsonable(payload), indent=1, allow_nan=False))
    files.append(out / "report.json")
    md = render_markdown(runs, skipped=(meta or {}).get("skipped"))
    if plots:
        from core.metrics import plots as _plots

        pngs = _plots.write_plots(out, runs)
        files += pngs
        if pngs:
            md += "\n## Plots\n\n" + "\n".join(f"![{p.stem}]({p.name})" for p in pngs) + "\n"
    atomic_write(out / "report.md", md)
    files.append(out / "report.md")
    return files
