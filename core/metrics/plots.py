"""Report plots (matplotlib, Agg backend, PNG): precision-recall per class, F-score by range,
RDM error by angle. Each function takes the report's runs (see core.metrics.report)."""

from __future__ import annotations

import math
from pathlib import Path
from types import ModuleType
from typing import Any

import numpy as np

from core.fsio import atomic_path
from core.types import CLASS_NAMES

__all__ = ["write_plots", "plot_pr_curves", "plot_fscore_by_range", "plot_rdm_error"]

_STYLES = ("-", "--", ":", "-.")


def _plt() -> ModuleType:
    """matplotlib.pyplot on the Agg backend, imported on first use."""
    import matplotlib

    matplotlib.use("Agg", force=True)
    import matplotlib.pyplot as plt

    return plt


def plot_pr_curves(runs: list[dict[str, Any]], path: Path) -> Path | None:
    """One panel per class; a line per (run, matching threshold). Precision interpolated on 101 recall points."""
    dets = [(r["name"], r["detection"]) for r in runs if r.get("detection")]
    if not dets:
        return None
    plt = _plt()
    fig, axes = plt.subplots(1, len(CLASS_NAMES), figsize=(4.2 * len(CLASS_NAMES), 3.8), sharey=True)
    colors = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    for ax, c in zip(axes, CLASS_NAMES):
        for ri, (name, d) in enumerate(dets):
            curve = d["pr_curve"][c]
            rec = np.asarray(curve["recall"], float)
            for ti, (t, prec) in enumerate(curve["precision"].items()):
                p = np.asarray([np.nan if v is None else v for v in prec], float)
                if np.all(np.isnan(p)):
                    continue
                ax.plot(rec, p, _STYLES[ri % len(_STYLES)], color=colors[ti % len(colors)],
                        label=f"{name} @ {float(t):g} m" if len(dets) > 1 else f"{float(t):g} m")
        ap = dets[0][1]["ap"][c]
        ax.set_title(f"{c} (AP {'n/a' if ap is None or (isinstance(ap, float) and math.isnan(ap)) else f'{ap:.3f}'})")
        ax.set_xlabel("recall")
        ax.set_xlim(0, 1)
        ax.set_ylim(0, 1.02)
        ax.grid(alpha=0.3)
    axes[0].set_ylabel("precision")
    handles, labels = axes[0].get_legend_handles_labels()
    if handles:
        axes[0].legend(fontsize=7, loc="upper right")
    fig.tight_layout()
    with atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=100, format="png")
    plt.close(fig)
    return path


def plot_fscore_by_range(runs: list[dict[str, Any]], path: Path) -> Path | None:
    """Grouped bars: F-score per range bin, one panel per class, one bar per run."""
    dets = [(r["name"], r["detection"]) for r in runs if r.get("detection")]
    if not dets:
        return None
    plt = _plt()
    bins = list(dets[0][1]["fscore"][CLASS_NAMES[0]].keys())
    x = np.arange(len(bins))
    w = 0.8 / len(dets)
    fig, axes = plt.subplots(1, len(CLASS_NAMES), figsize=(4.2 * len(CLASS_NAMES), 3.6), sharey=True)
    for ax, c in zip(axes, CLASS_NAMES):
        for ri, (name, d) in enumerate(dets):
            v = np.array([np.nan if d["fscore"][c][b] is None else d["fscore"][c][b] for b in bins], float)
            ax.bar(x + (ri - (len(dets) - 1) / 2) * w, np.nan_to_num(v), w, label=name)
        ax.set_xticks(x, [f"{b} m" for b in bins], rotation=30, fontsize=8)
        ax.set_title(c)
        ax.set_ylim(0, 1)
        ax.grid(axis="y", alpha=0.3)
    axes[0].set_ylabel("F-score")
    axes[0].legend(fontsize=7)
    fig.tight_layout()
    with atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=100, format="png")
    plt.close(fig)
    return path


def plot_rdm_error(runs: list[dict[str, Any]], path: Path) -> Path | None:
    """Mean absolute RDM error (m) by angle (deg, CCW from straight ahead), one line per run."""
    fss = [(r["name"], r["freespace"]) for r in runs if r.get("freespace")]
    fss = [(n, f) for n, f in fss if f.get("rdm_error_by_angle", {}).get("mae_m")]
    if not fss:
        return None
    plt = _plt()
    fig, ax = plt.subplots(figsize=(7, 3.6))
    for name, f in fss:
        by = f["rdm_error_by_angle"]
        a = np.degrees(np.asarray(by["angles_rad"], float))
        a = (a + 180.0) % 360.0 - 180.0
        o = np.argsort(a)
        ax.plot(a[o], np.asarray(by["mae_m"], float)[o], label=name, lw=1)
    ax.set_xlabel("angle (deg, 0 = ahead, +90 = left)")
    ax.set_ylabel("RDM |error| (m)")
    ax.set_xlim(-180, 180)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    with atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=100, format="png")
    plt.close(fig)
    return path


def write_plots(out_dir: str | Path, runs: list[dict[str, Any]]) -> list[Path]:
    """pr_curves.png, fscore_by_range.png, rdm_error_by_angle.png (those with data) into out_dir."""
    out = Path(out_dir)
    made = [plot_pr_curves(runs, out / "pr_curves.png"), plot_fscore_by_range(runs, out / "fscore_by_range.png"),
            plot_rdm_error(runs, out / "rdm_error_by_angle.png")]
    return [p for p in made if p is not None]
