"""The ablation report: per-variant mean and spread over seeds, the difference to the baseline with
its spread, and report.md / report.json / PNG plots.

Spread is the sample standard deviation over seeds (ddof 1; NaN with one seed). The difference to the
baseline is mean(variant) - mean(baseline) and its spread the standard error of that difference,
sqrt(sd_v^2 / n_v + sd_b^2 / n_b); a difference counts as significant when it exceeds twice that
spread (about a 95 % interval; with 3 seeds a coarse test, said in the report).
"""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import numpy as np

from core.ablate.metrics import METRICS
from core.ablate.variants import BASELINE, VARIANTS
from core.fsio import atomic_path, atomic_write

__all__ = ["summarize", "write_report", "markdown", "SIGNIFICANCE"]

SIGNIFICANCE = 2.0  # a difference beyond this many spreads of the difference is significant


def _stats(values: list[float]) -> dict[str, float]:
    v = np.asarray([x for x in values if math.isfinite(x)], np.float64)
    n = int(v.size)
    mean = float(v.mean()) if n else math.nan
    sd = float(v.std(ddof=1)) if n > 1 else math.nan
    return {"mean": mean, "sd": sd, "n": n}


def summarize(runs: list[dict], variants: list[str]) -> dict[str, dict[str, dict[str, float]]]:
    """{variant: {metric: {mean, sd, n, diff, diff_sd, significant}}} over the runs that finished."""
    done = [r for r in runs if r.get("status") == "done"]
    out: dict[str, dict[str, dict[str, Any]]] = {}
    for name in variants:
        mine = [r for r in done if r["variant"] == name]
        out[name] = {m: _stats([r["metrics"][m] for r in mine]) for m in METRICS}
    base = out.get(BASELINE, {})
    for name in variants:
        for m, s in out[name].items():
            b = base.get(m)
            if name == BASELINE or b is None or not s["n"] or not b["n"]:
                s.update(diff=math.nan, diff_sd=math.nan, significant=False)
                continue
            diff = s["mean"] - b["mean"]
            se = math.sqrt(s["sd"] ** 2 / s["n"] + b["sd"] ** 2 / b["n"]) if s["n"] > 1 and b["n"] > 1 else math.nan
            s.update(diff=diff, diff_sd=se, significant=bool(math.isfinite(se) and abs(diff) > SIGNIFICANCE * se))
    return out


def _fmt(v: float, digits: int = 3) -> str:
    return "n/a" if v is None or not math.isfinite(v) else f"{v:.{digits}f}"


def _cell(s: dict[str, Any]) -> str:
    if not s["n"]:
        return "no run done"
    txt = _fmt(s["mean"]) + (f" ± {_fmt(s['sd'])}" if math.isfinite(s["sd"]) else "")
    if math.isfinite(s.get("diff", math.nan)):
        sd = f" ± {_fmt(s['diff_sd'])}" if math.isfinite(s["diff_sd"]) else ""
        txt += f" ({s['diff']:+.3f}{sd}){' **' if s['significant'] else ''}"
    return txt


def markdown(meta: dict, runs: list[dict], summary: dict, variants: list[str]) -> str:
    """report.md: what was run, the table, the failed runs, every run's metrics and times."""
    lines = ["# Ablation study", ""]
    lines += [f"- command: `{meta.get('command', '')}`",
              f"- config: {meta.get('config', '')}; steps {meta.get('steps')}, seeds {meta.get('seeds')}, "
              f"crop {meta.get('crop')} px, flip {meta.get('flip')}, frame stride {meta.get('frame_stride')} "
              f"(held-out: every {meta.get('val_stride')}th frame)",
              f"- training data: {', '.join(meta.get('data', []))}",
              f"- held-out data: {', '.join(meta.get('val', []))}",
              f"- created {meta.get('created_utc', '')}; study wall time {_fmt(meta.get('wall_s', math.nan), 0)} s "
              f"(this start); the finished runs' wall time {_fmt(meta.get('runs_wall_s_sum', math.nan), 0)} s and "
              f"CPU time {_fmt(meta.get('runs_cpu_s_sum', math.nan), 0)} s in all", ""]
    lines += ["Each cell: mean ± spread (sample sd) over seeds, then (difference to the baseline ± its spread, "
              f"the standard error of the difference); ** marks a difference beyond {SIGNIFICANCE:g}x its "
              "spread. RDM MAE: lower is better.", ""]
    keys = list(METRICS)
    lines.append("| variant | " + " | ".join(METRICS[k][0] for k in keys) + " |")
    lines.append("|---" * (len(keys) + 1) + "|")
    for name in variants:
        lines.append(f"| {name} | " + " | ".join(_cell(summary[name][k]) for k in keys) + " |")
    lines += ["", "## Variants", ""]
    for name in variants:
        lines.append(f"- `{name}`: {VARIANTS[name].description}")
    for title, rows in (("Failed runs", [r for r in runs if r.get("status") == "failed"]),
                        ("Runs not finished", [r for r in runs if r.get("status") not in ("done", "failed")])):
        if rows:
            lines += ["", f"## {title}", ""]
            lines += [f"- {r['variant']} seed {r['seed']}: {r.get('error', 'unknown error')}" for r in rows]
    lines += ["", "## Every run", "", "| variant | seed | status | " + " | ".join(METRICS[k][0] for k in keys)
              + " | train s | eval s | wall s | CPU s | resumed from step |", "|---" * (len(keys) + 8) + "|"]
    for r in runs:
        m = r.get("metrics", {})
        lines.append(f"| {r['variant']} | {r['seed']} | {r.get('status')} | "
                     + " | ".join(_fmt(m.get(k, math.nan)) for k in keys)
                     + f" | {_fmt(r.get('train_s', math.nan), 0)} | {_fmt(r.get('eval_s', math.nan), 0)} | "
                       f"{_fmt(r.get('wall_s', math.nan), 0)} | {_fmt(r.get('cpu_s', math.nan), 0)} | "
                       f"{r.get('resumed_from_step') or ''} |")
    return "\n".join(lines) + "\n"


def _plots(out: Path, summary: dict, runs: list[dict], variants: list[str]) -> list[str]:
    import matplotlib

    matplotlib.use("Agg", force=True)
    import matplotlib.pyplot as plt

    written = []
    keys = list(METRICS)
    ncol = 4
    nrow = int(math.ceil(len(keys) / ncol))
    fig, axes = plt.subplots(nrow, ncol, figsize=(4.2 * ncol, 3.6 * nrow), squeeze=False)
    x = np.arange(len(variants))
    for ax, k in zip(axes.ravel(), keys):
        mean = [summary[v][k]["mean"] for v in variants]
        sd = [summary[v][k]["sd"] if math.isfinite(summary[v][k]["sd"]) else 0.0 for v in variants]
        colors = ["tab:gray" if v == BASELINE else ("tab:red" if summary[v][k]["significant"] else "tab:blue")
                  for v in variants]
        ax.bar(x, mean, yerr=sd, color=colors, alpha=0.7, capsize=2)
        for i, v in enumerate(variants):
            pts = [r["metrics"][k] for r in runs if r.get("status") == "done" and r["variant"] == v]
            ax.plot([i] * len(pts), pts, "k.", ms=3)
        b = summary[BASELINE][k]["mean"]
        if math.isfinite(b):
            ax.axhline(b, color="tab:gray", lw=0.8, ls="--")
        ax.set_title(METRICS[k][0], fontsize=9)
        ax.set_xticks(x)
        ax.set_xticklabels(variants, rotation=70, fontsize=7)
        ax.tick_params(axis="y", labelsize=7)
    for ax in axes.ravel()[len(keys):]:
        ax.axis("off")
    fig.suptitle("mean ± sd over seeds (dots: seeds; red: significant difference to the baseline)", fontsize=10)
    fig.tight_layout()
    with atomic_path(out / "metrics.png") as tmp, open(tmp, "wb") as f:
        fig.savefig(f, format="png", dpi=90)
    plt.close(fig)
    written.append("metrics.png")

    others = [v for v in variants if v != BASELINE]
    if others:
        show = ["map", "ap_vehicle", "fs_iou", "rdm_mae"]
        fig, axes = plt.subplots(1, len(show), figsize=(4.0 * len(show), 0.35 * len(others) + 1.6), squeeze=False)
        y = np.arange(len(others))
        for ax, k in zip(axes[0], show):
            d = [summary[v][k]["diff"] for v in others]
            e = [SIGNIFICANCE * summary[v][k]["diff_sd"] if math.isfinite(summary[v][k]["diff_sd"]) else 0.0
                 for v in others]
            colors = ["tab:red" if summary[v][k]["significant"] else "tab:blue" for v in others]
            ax.barh(y, d, xerr=e, color=colors, alpha=0.7, capsize=2)
            ax.axvline(0.0, color="k", lw=0.8)
            ax.set_yticks(y)
            ax.set_yticklabels(others if ax is axes[0][0] else [""] * len(others), fontsize=7)
            ax.invert_yaxis()
            ax.set_title(f"{METRICS[k][0]}: variant - baseline", fontsize=9)
            ax.tick_params(axis="x", labelsize=7)
        fig.suptitle(f"difference to the baseline ± {SIGNIFICANCE:g} x its spread", fontsize=10)
        fig.tight_layout()
        with atomic_path(out / "differences.png") as tmp, open(tmp, "wb") as f:
            fig.savefig(f, format="png", dpi=90)
        plt.close(fig)
        written.append("differences.png")
    return written


def _jsonable(obj: Any) -> Any:
    if isinstance(obj, float) and not math.isfinite(obj):
        return None
    if isinstance(obj, dict):
        return {k: _jsonable(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_jsonable(v) for v in obj]
    return obj


def write_report(out: str | Path, meta: dict, runs: list[dict], variants: list[str]) -> dict:
    """Write report.json, report.md and the plots into ``out``; returns the summary."""
    out = Path(out)
    summary = summarize(runs, variants)
    plots = _plots(out, summary, runs, variants)
    doc = {"format": "radarviz-ablation/1", "meta": meta, "significance_factor": SIGNIFICANCE,
           "variants": {v: VARIANTS[v].description for v in variants}, "metrics": {k: {"label": lab,
           "higher_is_better": hb} for k, (lab, hb) in METRICS.items()}, "summary": summary, "runs": runs,
           "plots": plots}
    atomic_write(out / "report.json", json.dumps(_jsonable(doc), indent=1))
    atomic_write(out / "report.md", markdown(meta, runs, summary, variants))
    return summary
